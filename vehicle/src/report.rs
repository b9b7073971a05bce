//! How a vehicle's flight ends, whichever peer flew it: its report, or the error that stopped it.

use hil_bridge::observation::DropCounts;
use hil_bridge::wire::WireError;
use hil_loop::histogram::LatencySummary;
use hil_node::error::NodeError;
use hil_plant::plant::PlantError;
use hil_record::recording::RecordingFigures;
use hil_record::report::FlightSummary;
use serde::Serialize;
use thiserror::Error;

use crate::betaflight::report::{BetaflightError, BetaflightFigures};

#[derive(Debug, Error)]
pub enum VehicleError {
    #[error(transparent)]
    Node(NodeError),
    #[error(transparent)]
    Wire(#[from] WireError),
    #[error(transparent)]
    Plant(#[from] PlantError),
    #[error(transparent)]
    Betaflight(#[from] BetaflightError),
    #[error("no command from the bridge over {link} for {waited_ms} ms (at t = {sim_time:.3} s)")]
    NoCommand {
        link: String,
        waited_ms: u64,
        sim_time: f64,
    },
}

hil_node::node_error!(VehicleError);

#[derive(Debug, Clone, Serialize)]
pub struct VehicleReport {
    #[serde(flatten)]
    pub summary: FlightSummary,
    pub protocol: &'static str,
    pub link: String,
    pub sync: String,
    /// Commands applied: in free mode the newest of those that came since the last tick.
    pub commands: u64,
    /// Commands received whole, applied or not (free: an older one that came in the same tick
    /// as a newer one is superseded, not lost).
    pub commands_received: u64,
    pub disarmed_commands: u64,
    pub drops: DropCounts,
    pub foreign_datagrams: u64,
    pub log_rows: Option<u64>,
    /// Lockstep: state sent → the command answering it received and decoded, ns (the whole
    /// loop through the bridge and the controller, on this side of the wire). State 0, sent
    /// until the bridge first answers, is not counted.
    pub round_trip_ns: LatencySummary,
    /// Missed ticks of the real-time loop (free).
    pub overruns: u64,
    /// How many events of each kind the vehicle had (`armed`, ...).
    pub events: std::collections::BTreeMap<String, u64>,
    pub ended: &'static str,
    /// Every histogram whole (base64 V2), when asked for (`--histograms`): for `hil bench`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub histograms: Option<std::collections::BTreeMap<String, String>>,
    /// What the recording (`--mcap`, `--foxglove`) wrote and streamed, if there is one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub recording: Option<RecordingFigures>,
    /// `--protocol betaflight`: the flight's figures.
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    pub betaflight: Option<BetaflightFigures>,
}
