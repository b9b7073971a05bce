//! What the controller process runs: any [`Controller`]. The paper's four laws are one
//! ([`crate::PaperController`]); a user's own law is another, in its own crate, run by the same
//! process loop with the same options (see `examples/pid-controller/`).
//!
//! ```
//! use hil_controller::{Command, Controller, RefSample};
//! use hil_plant::{RotorSpeeds, State};
//!
//! /// Holds the rotors at one speed: the smallest controller there is.
//! struct Constant(f64);
//!
//! impl Controller for Constant {
//!     fn name(&self) -> &str {
//!         "constant"
//!     }
//!     fn step(&mut self, _t: f64, _x: &State, _omega: &RotorSpeeds) -> Command {
//!         Command::rotor_speeds([self.0; 4])
//!     }
//! }
//!
//! let mut c = Constant(212.0);
//! assert_eq!(c.step(0.0, &[0.0; 12], &[0.0; 4]).omega, [212.0; 4]);
//! assert!(c.reference(0.0).is_none());
//! ```

use hil_plant::{Inputs, RotorSpeeds, State};

use crate::reference::RefSample;

/// What one controller step produces.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Command {
    /// Rotor speeds to apply (rad/s), within [0, Ω_max].
    pub omega: RotorSpeeds,
    /// The thrust and moments the law asked for, before the rotor limits.
    pub requested: Inputs,
    /// Some rotor speed was clamped to its limits (or the request was not finite).
    pub saturated: bool,
}

impl Command {
    /// Just these rotor speeds: the thrust and moments asked for are not known (NaN in the log),
    /// nothing saturated.
    pub fn rotor_speeds(omega: RotorSpeeds) -> Self {
        Self {
            omega,
            requested: [f64::NAN; 4],
            saturated: false,
        }
    }
}

/// A controller: the rotor speeds answering each State. It may keep state between calls (an
/// integrator, a filter, the last time): [`Controller::step`] is called once per answered State,
/// in order, from one thread. It runs in the loop, so it must not allocate, lock, block or log.
pub trait Controller {
    /// A short name for the reports (`lqr`, `pid`, ...).
    fn name(&self) -> &str;

    /// The command answering the state `x` measured at simulated time `t` (s), with the rotors
    /// turning at `omega` (rad/s). The rotor speeds must be finite and within
    /// [0, [`hil_link::messages::MAX_ROTOR_SPEED`]]: the plant refuses anything else (and
    /// counts it).
    fn step(&mut self, t: f64, x: &State, omega: &RotorSpeeds) -> Command;

    /// What the controller tracks at `t`, for its run log (`x_ref, y_ref, z_ref, psi_ref`);
    /// `None` (the default) logs NaN there.
    fn reference(&self, _t: f64) -> Option<RefSample> {
        None
    }
}
