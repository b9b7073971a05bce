//! What every node is run with, whatever it steps: where it meets its peer, how it keeps time,
//! how long it waits for the peer, what it records.

use std::time::Duration;

use hil_link::ipc::IpcOptions;
use hil_link::link::Transport;
use hil_link::topics::Topics;
use hil_loop::pacer::WaitStrategy;
use hil_loop::rt::RtRequest;
use hil_loop::sync::SyncMode;
use hil_record::log_writer::LogOptions;
use hil_record::recording::Recording;

use crate::connect::{OnLink, Side, connect};
use crate::error::NodeError;

/// The options every node shares; each node's own options hold one beside what only it needs.
#[derive(Debug, Clone)]
pub struct NodeOptions {
    pub topics: Topics,
    pub ipc: IpcOptions,
    /// iceoryx2 (the framework), a socket baseline, or Zenoh.
    pub transport: Transport,
    pub sync: SyncMode,
    pub wait: WaitStrategy,
    pub rt: RtRequest,
    /// How long to wait for the peer to appear (and, for a controller, the longest silence
    /// tolerated after).
    pub peer_timeout: Duration,
    /// Put every histogram whole into the report (for `hil bench`).
    pub export_histograms: bool,
    /// The node's run log (CSV), if it keeps one.
    pub log: Option<LogOptions>,
    /// The MCAP file and the live view, opened by the caller before the flight.
    pub recording: Option<Recording>,
}

impl NodeOptions {
    /// Opens `role`'s link to its peer as side `S` of the run, on the node's transport, and runs
    /// `body` on it (see [`connect`]). Lockstep's link is lossless.
    pub fn connect<S: Side, B: OnLink<S::Out, S::In>>(
        &self,
        role: &str,
        body: B,
    ) -> Result<B::Output, NodeError> {
        connect::<S, B>(
            role,
            &self.transport,
            &self.topics,
            &self.ipc,
            self.sync == SyncMode::Lockstep,
            body,
        )
    }
}
