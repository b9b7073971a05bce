//! The messages the rig exchanges and the transports that carry them: the state layout, State
//! and RotorCommand (`#[repr(C)]`, written in place into loaned iceoryx2 samples), the topic
//! names of a run, the contract a peer of any language signs, the iceoryx2 ports that enforce
//! it, the [`link::Link`] trait with its socket and Zenoh implementations, and how a loop waits
//! on a link.
//!
//! Owns: everything on the wire between two processes of the rig. May touch the clock, the
//! shutdown flag and the allocation counter of `hil-loop`; never the record of a flight (events,
//! logs), which sits above it. What a transport may do is what [`link::Link`] says.
//!
//! ```
//! use hil_link::messages::{BadSample, RotorCommand};
//!
//! // A command from another process is checked before it is applied.
//! let mut c = RotorCommand {
//!     seq: 0, session: 1, sim_time: 0.0, publish_ns: 0, flags: 0, _reserved: 0,
//!     omega: [400.0; 4], state_seq: 0, state_session: 7, state_publish_ns: 0, compute_ns: 0,
//! };
//! assert!(c.check().is_ok());
//! c.omega[2] = f64::NAN;
//! assert_eq!(c.check(), Err(BadSample::NotFinite("w3")));
//! ```

pub mod contract;
pub mod ipc;
pub mod link;
pub mod messages;
pub mod signals;
pub mod state;
#[cfg(test)]
mod test_support;
pub mod topics;
pub mod waiting;
#[cfg(feature = "zenoh")]
pub mod zenoh_link;
