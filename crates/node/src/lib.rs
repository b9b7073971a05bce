//! The node loop written once: what every process of the rig (the plant, the controller, the
//! bridge, `hil vehicle`, the Betaflight flight) does the same way around its own step.
//!
//! A node's loop has one shape: open the link to its peer on whatever transport
//! ([`connect`]), start the record of the flight ([`recorder`]), wait for the peer
//! ([`peer::wait_for_peer`]), ask for real time, then tick (paced by `hil_loop::pacer`, or driven
//! by the peer in lockstep): receive, admit what the peer sent ([`peer::PeerBook`]: its
//! session, replays, gaps), step, publish (a plant's flags: [`step_flags`]), watch the peer's
//! silence ([`silence`], [`failsafe`]), say how it goes every 100 ms ([`status::StatusTimer`];
//! a controller's figures: [`silence::Silence::status`]), and at the end measure the loop
//! the same way for every node ([`figures`]) and close the record. Each node supplies only what
//! differs: what it steps, what it publishes, what it admits. What every node is run with is
//! one [`options::NodeOptions`].
//!
//! Owns: the shape. May import the loop's parts, the messages and transports, and the record;
//! never a plant, a law or a wire protocol, which sit above it.
//!
//! ```
//! use hil_node::status::StatusTimer;
//!
//! // A status every 100 ms of the loop's clock, whatever the tick rate.
//! let mut status = StatusTimer::default();
//! assert!(status.due(0));
//! assert!(!status.due(50_000_000));
//! assert!(status.due(100_000_000));
//! ```

pub mod connect;
pub mod drive;
pub mod error;
pub mod failsafe;
pub mod figures;
pub mod options;
pub mod peer;
pub mod recorder;
pub mod silence;
pub mod status;
pub mod step_flags;
