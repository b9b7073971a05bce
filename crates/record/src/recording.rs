//! What a process records of its flight beside the CSV log: an MCAP file
//! ([`crate::mcap_log`]), a live Foxglove view ([`crate::foxglove_live`]), or both. Both are
//! opened before the flight, so that a path that cannot be written or an address that cannot be
//! listened on is refused up front; then the process's log writer thread feeds them from its
//! ring, off the loop ([`crate::log_writer::spawn`]). See docs/viewing.md.

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use thiserror::Error;

use crate::foxglove_live::{LiveFigures, LiveServer};
use crate::mcap_log::{McapError, McapFigures, McapLog};

#[derive(Debug, Error)]
pub enum RecordingError {
    #[error(transparent)]
    Mcap(#[from] McapError),
    #[error("cannot serve the live view on {addr}: {source}")]
    Listen {
        addr: SocketAddr,
        source: std::io::Error,
    },
}

/// The live view asked for: where, and how many messages a second per channel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LiveOptions {
    pub addr: SocketAddr,
    pub rate_hz: f64,
}

/// An open recording; cheap to clone (the clones share it), so that a process's options can
/// carry it into its node. The node's log writer takes the MCAP file once.
#[derive(Clone)]
pub struct Recording {
    inner: Arc<Inner>,
}

struct Inner {
    mcap_path: Option<PathBuf>,
    mcap: Mutex<Option<McapLog>>,
    live: Option<LiveServer>,
    live_period_ns: u64,
    decimate: u64,
}

impl std::fmt::Debug for Recording {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recording")
            .field("mcap", &self.inner.mcap_path)
            .field("live", &self.inner.live.as_ref().map(LiveServer::addr))
            .finish()
    }
}

/// What the recording wrote and streamed, for the report.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct RecordingFigures {
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mcap: Option<McapFileFigures>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub live: Option<LiveFigures>,
}

#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct McapFileFigures {
    pub path: String,
    #[serde(flatten)]
    pub figures: McapFigures,
}

impl Recording {
    /// Opens what is asked for: the MCAP file `mcap`, keeping every `decimate`-th step (with
    /// `meta`, what is flown, as its `hil` metadata), and the live view `live` (its `serverInfo`
    /// naming `role`); `None` if neither.
    pub fn open(
        mcap: Option<&Path>,
        decimate: u64,
        live: Option<LiveOptions>,
        role: &str,
        meta: &BTreeMap<String, String>,
    ) -> Result<Option<Self>, RecordingError> {
        if mcap.is_none() && live.is_none() {
            return Ok(None);
        }
        let log = mcap.map(|p| McapLog::create(p, meta)).transpose()?;
        let server = match live {
            Some(l) => {
                let s = LiveServer::start(l.addr, &format!("hil {role}")).map_err(|source| {
                    RecordingError::Listen {
                        addr: l.addr,
                        source,
                    }
                })?;
                if !s.addr().ip().is_loopback() {
                    tracing::info!(
                        "{role}: the live view listens on {}, beyond this machine",
                        s.addr()
                    );
                }
                tracing::info!(
                    "{role}: live view for Foxglove on ws://{} ({} messages/s per channel)",
                    s.addr(),
                    l.rate_hz
                );
                Some(s)
            }
            None => None,
        };
        Ok(Some(Self {
            inner: Arc::new(Inner {
                mcap_path: mcap.map(Path::to_path_buf),
                mcap: Mutex::new(log),
                live: server,
                live_period_ns: live.map_or(0, |l| (1e9 / l.rate_hz).round().max(1.0) as u64),
                decimate: decimate.max(1),
            }),
        }))
    }

    /// The MCAP file keeps every `decimate`-th step.
    pub fn decimate(&self) -> u64 {
        self.inner.decimate
    }

    /// The MCAP file, for the one writer that writes it.
    pub fn take_mcap(&self) -> Option<McapLog> {
        self.inner.mcap.lock().ok().and_then(|mut m| m.take())
    }

    pub fn has_mcap(&self) -> bool {
        self.inner.mcap_path.is_some()
    }

    pub fn mcap_path(&self) -> Option<&Path> {
        self.inner.mcap_path.as_deref()
    }

    pub fn live(&self) -> Option<&LiveServer> {
        self.inner.live.as_ref()
    }

    /// The live view's period between two messages of a channel (ns), if it streams.
    pub fn live_period_ns(&self) -> Option<u64> {
        self.inner.live.as_ref().map(|_| self.inner.live_period_ns)
    }
}
