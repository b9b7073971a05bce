//! How the plant and the controller keep time with each other.

use std::fmt;
use std::str::FromStr;
use std::time::Duration;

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

/// How long a free or triggered loop goes without a fresh sample from its peer before the peer
/// counts as lost (the plant's failsafe, the controller's "plant lost", the bridge's motors
/// off): 100 ms.
///
/// A sample that merely misses its tick is *late*, not lost: the plant holds the last command
/// (zero-order hold) and the controller the last State, as they would anyway between ticks. What
/// separates the two is what a non-real-time Linux does to a loop. Measured on the 2-core VM
/// (`hil run`, 30 s, 1 kHz; docs/two-processes.md, "Late and lost"): the gap between two fresh
/// commands is one period at p99; the host's stalls, which SCHED_FIFO does not prevent (the
/// vCPU itself is descheduled), reach 4 to 30 ms a few times a minute; without SCHED_FIFO, with
/// builds on both cores, a gap of 62 ms was seen. 100 ms is above all of them, and still ten
/// times shorter than the quadrotor's slowest closed-loop time constant (about 1 s), so that a
/// dead peer is found long before the body drifts.
pub const LOST_TIMEOUT: Duration = Duration::from_millis(100);

/// The watchdog of a free or triggered loop when none is given: [`LOST_TIMEOUT`], or three
/// control periods if they are longer (a slow control rate).
pub fn default_lost_timeout(control_period_ns: u64) -> Duration {
    LOST_TIMEOUT.max(Duration::from_nanos(3 * control_period_ns))
}
