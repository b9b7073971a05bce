//! Service names: every run lives under `hil/<run-id>/`, so that two runs on one machine never
//! see each other.

use std::fmt;
use std::str::FromStr;

use thiserror::Error;

/// A run id: 1 to 64 of `[A-Za-z0-9_-]`.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct RunId(String);

#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("--run-id `{0}` must be 1 to 64 characters of A-Z, a-z, 0-9, `_` and `-`")]
pub struct BadRunId(pub String);

impl FromStr for RunId {
    type Err = BadRunId;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let ok = !s.is_empty()
            && s.len() <= 64
            && s.bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
        if ok {
            Ok(Self(s.to_owned()))
        } else {
            Err(BadRunId(s.to_owned()))
        }
    }
}

impl Default for RunId {
    fn default() -> Self {
        Self("default".into())
    }
}

impl fmt::Display for RunId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

/// The services of one run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Topics {
    pub run_id: RunId,
}

impl Topics {
    pub fn new(run_id: RunId) -> Self {
        Self { run_id }
    }
    /// `hil/<run-id>/state`: State, publish-subscribe, every plant step.
    pub fn state(&self) -> String {
        format!("hil/{}/state", self.run_id)
    }
    /// `hil/<run-id>/rotor_cmd`: RotorCommand, publish-subscribe.
    pub fn rotor_cmd(&self) -> String {
        format!("hil/{}/rotor_cmd", self.run_id)
    }
    /// The event the plant signals after each State (wakes a triggered or lockstep controller).
    pub fn state_event(&self) -> String {
        format!("hil/{}/state/event", self.run_id)
    }
    /// The event the controller signals after each RotorCommand (wakes a lockstep plant).
    pub fn rotor_cmd_event(&self) -> String {
        format!("hil/{}/rotor_cmd/event", self.run_id)
    }
    /// `hil/<run-id>/signals`: a model's outputs (Signals), every plant step.
    pub fn signals(&self) -> String {
        format!("hil/{}/signals", self.run_id)
    }
    pub fn signals_event(&self) -> String {
        format!("hil/{}/signals/event", self.run_id)
    }
    /// `hil/<run-id>/inputs`: a model's inputs (Signals), answering.
    pub fn inputs(&self) -> String {
        format!("hil/{}/inputs", self.run_id)
    }
    pub fn inputs_event(&self) -> String {
        format!("hil/{}/inputs/event", self.run_id)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_ids_name_the_topics_and_bad_ones_are_refused() {
        let t = Topics::new("bench-1".parse().unwrap());
        assert_eq!(t.state(), "hil/bench-1/state");
        assert_eq!(t.rotor_cmd(), "hil/bench-1/rotor_cmd");
        for bad in ["", "a/b", "has space", &"x".repeat(65)] {
            assert!(bad.parse::<RunId>().is_err(), "{bad:?}");
        }
        assert_eq!(RunId::default().to_string(), "default");
    }
}
