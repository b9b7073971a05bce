//! The simulated body's side of a wire: our plant where a real vehicle or an outside flight stack
//! would be, so that a whole rig (controller ↔ bridge ↔ UDP or serial ↔ vehicle, or Betaflight's
//! SITL flying our plant) runs on one machine.
//!
//! * [`wire_vehicle`]: `hil vehicle` over MAVLink HIL or ArduPilot JSON (the simulator's side of
//!   the protocols in `hil-bridge`).
//! * [`betaflight`]: `hil vehicle --protocol betaflight`: our plant as Betaflight SITL's
//!   simulator, with a pilot on its sticks.
//! * [`options`], [`report`]: what a vehicle is run with and how its flight ends, the same for both.
//!
//! Owns: the plant behind a wire. It sits above both the plant and the bridge, so that the
//! bridge (the hardware side of the rig) does not depend on the simulated body it replaces.

pub mod betaflight;
pub mod options;
pub mod report;
pub mod wire_vehicle;

pub use options::VehicleOptions;
pub use report::{VehicleError, VehicleReport};

use hil_loop::shutdown::Shutdown;

/// Flies the vehicle until the flight ends, a signal arrives or its peer is lost: Betaflight's
/// SITL when `opts.betaflight` is set, else the bridge over `opts.protocol`.
pub fn run(opts: &VehicleOptions, shutdown: &Shutdown) -> Result<VehicleReport, VehicleError> {
    match &opts.betaflight {
        Some(bf) => betaflight::fly::run(opts, bf, shutdown),
        None => wire_vehicle::run(opts, shutdown),
    }
}
