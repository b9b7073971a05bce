//! The two messages of the rig, as they sit in shared memory: `#[repr(C)]`, fixed size, no
//! pointers, written in place into a loaned sample and never serialized.
//!
//! Both carry a sequence number, the simulated time, the CLOCK_MONOTONIC time of publication and
//! status flags, so that every latency, drop and stale sample can be found from the messages
//! themselves. `session` tells two runs of the same process apart (a restarted plant starts its
//! sequence numbers again).

use iceoryx2::prelude::ZeroCopySend;
use thiserror::Error;

use crate::state::{self, RotorSpeeds};

/// Status flags of [`State`] and [`RotorCommand`].
pub mod flags {
    /// The plant asks for a command answering this State (a control tick).
    pub const REQUEST: u32 = 1 << 0;
    /// The last State of the run: the controller answers it if asked, then stops.
    pub const END_OF_RUN: u32 = 1 << 1;
    /// The plant is in failsafe (no fresh command within its timeout).
    pub const FAILSAFE: u32 = 1 << 2;
    /// The run is in lockstep: one command per requested State.
    pub const LOCKSTEP: u32 = 1 << 3;
    /// The flight left every physical range and was stopped.
    pub const DIVERGED: u32 = 1 << 4;
    /// The State is not a valid measurement (the bridge heard nothing from its vehicle for its
    /// state timeout): the values are the last known ones, and must not be controlled on.
    pub const INVALID: u32 = 1 << 5;
    /// RotorCommand: a rotor speed was clamped to its limits.
    pub const SATURATED: u32 = 1 << 8;
    /// RotorCommand: computed from a State older than the controller's timeout.
    pub const STALE_INPUT: u32 = 1 << 9;
}

/// Published by the plant (or the bridge) every plant step.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("hil::State/v1")]
pub struct State {
    /// Publication counter of this session, from 0.
    pub seq: u64,
    /// Identifies the publishing process instance.
    pub session: u64,
    /// The plant step k this state belongs to (t = k / plant rate).
    pub step: u64,
    /// Simulated time (s).
    pub sim_time: f64,
    /// CLOCK_MONOTONIC at publication (ns).
    pub publish_ns: u64,
    pub flags: u32,
    pub _reserved: u32,
    /// `[x, y, z, vx, vy, vz, phi, theta, psi, dphi, dtheta, dpsi]`.
    pub x: state::State,
    /// The rotor speeds acting on the body (rad/s).
    pub omega: RotorSpeeds,
}

/// Published by the controller in answer to a State.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("hil::RotorCommand/v1")]
pub struct RotorCommand {
    /// Publication counter of this session, from 0.
    pub seq: u64,
    pub session: u64,
    /// The simulated time of the State this answers (s).
    pub sim_time: f64,
    /// CLOCK_MONOTONIC at publication (ns).
    pub publish_ns: u64,
    pub flags: u32,
    pub _reserved: u32,
    /// Rotor speeds to apply (rad/s).
    pub omega: RotorSpeeds,
    /// `seq`, `session` and `publish_ns` of the State this answers.
    pub state_seq: u64,
    pub state_session: u64,
    pub state_publish_ns: u64,
    /// State read → this command written, inside the controller (ns).
    pub compute_ns: u64,
}

/// Why a sample from another process was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum BadSample {
    #[error("the value `{0}` is not finite")]
    NotFinite(&'static str),
    #[error("the value `{0}` is out of range")]
    OutOfRange(&'static str),
    /// Not a frame of this contract: another header, version or size (the Zenoh link).
    #[error("not a frame of this contract (magic, version or size)")]
    NotAFrame,
    /// Signals: the value at this index is not finite.
    #[error("the signal at index {0} is not finite")]
    SignalNotFinite(u32),
    /// Signals of another model's names (their layout hash differs).
    #[error("Signals of other names (their layout hash is not this run's)")]
    WrongLayout,
    #[error("Signals with {got} values where this run has {want}")]
    WrongCount { got: u32, want: u32 },
}

/// Beyond these a state is not a quadrotor any more (the same limits as a diverged flight).
const MAX_POSITION: f64 = 1e4;
const MAX_RATE: f64 = 1e4;
/// No rotor of this framework turns faster (rad/s); a command beyond it is garbage.
pub const MAX_ROTOR_SPEED: f64 = 1e4;

impl State {
    /// Refuses a state with a non-finite or non-physical value; names the first bad one.
    pub fn check(&self) -> Result<(), BadSample> {
        if !self.sim_time.is_finite() {
            return Err(BadSample::NotFinite("sim_time"));
        }
        if self.sim_time < 0.0 {
            return Err(BadSample::OutOfRange("sim_time"));
        }
        for (i, v) in self.x.iter().enumerate() {
            let name = state::STATE_NAMES[i];
            if !v.is_finite() {
                return Err(BadSample::NotFinite(name));
            }
            let limit = match i {
                state::PHI | state::THETA | state::PSI => f64::MAX,
                state::DPHI | state::DTHETA | state::DPSI => MAX_RATE,
                _ => MAX_POSITION,
            };
            if v.abs() > limit {
                return Err(BadSample::OutOfRange(name));
            }
        }
        check_rotors(&self.omega)
    }
}

impl RotorCommand {
    /// Refuses a command with a non-finite or impossible rotor speed.
    pub fn check(&self) -> Result<(), BadSample> {
        check_rotors(&self.omega)
    }
}

const ROTOR_NAMES: [&str; 4] = ["w1", "w2", "w3", "w4"];

fn check_rotors(omega: &RotorSpeeds) -> Result<(), BadSample> {
    for (i, w) in omega.iter().enumerate() {
        if !w.is_finite() {
            return Err(BadSample::NotFinite(ROTOR_NAMES[i]));
        }
        if *w < 0.0 || *w > MAX_ROTOR_SPEED {
            return Err(BadSample::OutOfRange(ROTOR_NAMES[i]));
        }
    }
    Ok(())
}

/// A session id for this process: its pid and the monotonic time it started, so that a
/// restarted process (same pid reused or not) gets a new one.
pub fn new_session() -> u64 {
    let pid = u64::from(std::process::id());
    (pid << 40) ^ hil_loop::clock::monotonic_ns()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state() -> State {
        State {
            seq: 0,
            session: 1,
            step: 0,
            sim_time: 0.0,
            publish_ns: 0,
            flags: 0,
            _reserved: 0,
            x: [0.0; 12],
            omega: [212.0; 4],
        }
    }

    #[test]
    fn non_finite_and_out_of_range_samples_are_refused_with_the_value_named() {
        assert_eq!(state().check(), Ok(()));
        let mut s = state();
        s.x[state::VY] = f64::NAN;
        assert_eq!(s.check(), Err(BadSample::NotFinite("vy")));
        let mut s = state();
        s.x[state::Z] = 1e300;
        assert_eq!(s.check(), Err(BadSample::OutOfRange("z")));
        let mut s = state();
        s.omega[2] = f64::NEG_INFINITY;
        assert_eq!(s.check(), Err(BadSample::NotFinite("w3")));
        let mut s = state();
        s.sim_time = -1.0;
        assert_eq!(s.check(), Err(BadSample::OutOfRange("sim_time")));
        let mut c = RotorCommand {
            seq: 0,
            session: 0,
            sim_time: 0.0,
            publish_ns: 0,
            flags: 0,
            _reserved: 0,
            omega: [100.0; 4],
            state_seq: 0,
            state_session: 0,
            state_publish_ns: 0,
            compute_ns: 0,
        };
        assert_eq!(c.check(), Ok(()));
        c.omega[0] = -5.0;
        assert_eq!(c.check(), Err(BadSample::OutOfRange("w1")));
        c.omega[0] = 1e12;
        assert_eq!(c.check(), Err(BadSample::OutOfRange("w1")));
    }

    #[test]
    fn messages_have_a_fixed_layout_without_padding_surprises() {
        assert_eq!(std::mem::size_of::<State>(), 8 * 5 + 4 * 2 + 8 * 16);
        assert_eq!(
            std::mem::size_of::<RotorCommand>(),
            8 * 4 + 4 * 2 + 8 * 4 + 8 * 4
        );
    }
}
