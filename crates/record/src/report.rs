//! What a flight and a process report at the end, in the JSON every subcommand prints.

use serde::{Deserialize, Serialize};

use crate::flight_stats::FlightFigures;
use hil_loop::histogram::LatencySummary;
use hil_loop::rt::RtItem;

/// The flight summary of `hil sim` (and of the plant process).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FlightSummary {
    pub law: String,
    pub reference: String,
    pub duration_s: f64,
    pub plant_rate_hz: f64,
    pub control_rate_hz: f64,
    /// Plant integration steps taken.
    pub steps: u64,
    #[serde(flatten)]
    pub figures: FlightFigures,
    /// Plant steps per second of wall time of the stepping loop alone.
    pub steps_per_s: f64,
    pub loop_wall_time_s: f64,
}

/// How a process loop went: the same figures for the plant, the controller and the bridge.
#[derive(Debug, Clone, Serialize)]
pub struct ProcessFigures {
    pub pid: u32,
    pub sync: String,
    pub wait: String,
    /// Loop iterations (plant: steps; controller: commands published).
    pub steps: u64,
    /// Missed deadlines, one per missed tick.
    pub overruns: u64,
    pub wake_late_ns: LatencySummary,
    pub period_ns: LatencySummary,
    pub step_ns: LatencySummary,
    /// Controller: State read → RotorCommand written.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub compute_ns: Option<LatencySummary>,
    /// Plant: State published → the RotorCommand answering it received.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub latency_ns: Option<LatencySummary>,
    /// Plant: the `compute_ns` of the commands it took, as the controller measured it (any
    /// controller, in any language, fills it in).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub controller_compute_ns: Option<LatencySummary>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stale_commands: Option<u64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stale_states: Option<u64>,
    /// Plant: control ticks at which no fresh command had come (the last one held).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub late_commands: Option<u64>,
    /// Controller: ticks (free) with no new State, or requested States skipped unanswered
    /// because a newer one had come (triggered).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub late_states: Option<u64>,
    /// Time between two fresh samples from the peer (plant: commands; controller: States).
    pub gap_ns: LatencySummary,
    /// The longest time without a fresh sample from the peer (ns).
    pub longest_gap_ns: u64,
    /// The watchdog: a silence longer than this is a lost peer (ns).
    pub lost_timeout_ns: u64,
    /// Controller: times the plant was lost (silent past the timeout). The plant's is its
    /// failsafe entries.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub peer_lost: Option<u64>,
    /// How many events of each kind the process had (`failsafe_entered`, `stale`, ...): the
    /// same as its events output holds, and its human log told at most once a second.
    pub events: std::collections::BTreeMap<String, u64>,
    /// Samples from another process refused (non-finite or out of range).
    pub rejected_samples: u64,
    /// Samples lost, found by gaps in the sequence numbers.
    pub dropped_samples: u64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub failsafe_entries: Option<u64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub failsafe_exits: Option<u64>,
    /// Plant: the longest failsafe (ns).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub longest_failsafe_ns: Option<u64>,
    /// Allocations made by the loop thread after start-up, outside iceoryx2 calls; `None` if
    /// not counted (the counting allocator is not installed).
    pub loop_allocations: Option<u64>,
    /// Allocations made inside iceoryx2 calls by the loop thread (iceoryx2 0.10 allocates a
    /// reference count per loaned sample: eclipse-iceoryx/iceoryx2#101).
    pub ipc_allocations: Option<u64>,
    /// Context switches of the loop thread during the loop: (voluntary, involuntary).
    pub context_switches: (u64, u64),
    /// Log rows or events the loop had to drop because a helper thread fell behind.
    pub dropped_log_rows: u64,
    /// The real-time settings asked for and what was granted.
    pub rt: Vec<RtItem>,
    /// How the loop ended: `completed`, `end-of-run`, `signal`, `diverged`, `peer-lost`.
    pub ended: String,
    /// The transport: `iceoryx2`, `udp`, `uds`.
    pub transport: String,
    /// Every histogram whole (base64 V2), when asked for (`--histograms`): for `hil bench`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub histograms: Option<std::collections::BTreeMap<String, String>>,
    /// What the recording (`--mcap`, `--foxglove`) wrote and streamed, if there is one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub recording: Option<crate::recording::RecordingFigures>,
}

/// `{name: base64 V2 histogram}` for [`ProcessFigures::histograms`].
pub fn histogram_map(
    pairs: &[(&str, &hil_loop::histogram::LatencyHistogram)],
) -> std::collections::BTreeMap<String, String> {
    pairs
        .iter()
        .map(|(name, h)| ((*name).to_owned(), h.to_base64()))
        .collect()
}
