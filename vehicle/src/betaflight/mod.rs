//! Betaflight's SITL as the flight controller of our plant: `hil vehicle --protocol betaflight`.
//!
//! * [`packets`]: its three UDP packets (state in, RC in, motors out) and every frame
//!   conversion, as Betaflight 4.6.0's `sitl.c` defines them.
//! * [`msp`]: a small MSP v1 client, to know it is up, whether it may arm, what it believes.
//! * [`monitor`]: the thread that asks it over MSP, off the real-time loop.
//! * [`pilot`]: who moves its sticks: a stick script or the hover pilot.
//! * [`fly`]: the real-time loop.
//! * [`options`], [`report`]: what a flight is given, and how it ends.
//!
//! How to fly it and what each conversion is: `docs/betaflight.md`.

pub mod fly;
pub mod monitor;
pub mod msp;
pub mod options;
pub mod packets;
pub mod pilot;
pub mod report;
