//! How the plant and the controller keep time with each other.

use std::fmt;
use std::str::FromStr;

use serde::Serialize;
use thiserror::Error;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum SyncMode {
    /// The plant is the clock: it publishes State k, waits for the command answering it,
    /// integrates one step. Deterministic: the trajectory of `hil sim`, bit for bit.
    Lockstep,
    /// Two independent real-time loops; the controller uses the newest State, the plant holds
    /// the newest command.
    #[default]
    Free,
    /// The plant runs in real time; the controller wakes on each requested State and answers
    /// at once.
    Triggered,
}

impl SyncMode {
    pub fn name(self) -> &'static str {
        match self {
            SyncMode::Lockstep => "lockstep",
            SyncMode::Free => "free",
            SyncMode::Triggered => "triggered",
        }
    }
}

impl fmt::Display for SyncMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("unknown sync mode `{0}`: expected lockstep, free or triggered")]
pub struct UnknownSyncMode(pub String);

impl FromStr for SyncMode {
    type Err = UnknownSyncMode;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        [SyncMode::Lockstep, SyncMode::Free, SyncMode::Triggered]
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| UnknownSyncMode(s.to_owned()))
    }
}
