//! A flight recorded as MCAP: the channels of [`crate::flight_channels`], zstd-compressed
//! chunks, log time = simulated time, publish time = CLOCK_MONOTONIC; metadata `hil` (what was
//! flown) at the start and `hil.end` (how it ended) at the end.
//!
//! A chunk is closed at least every [`CHUNK_EVERY`], so a process killed in flight leaves a file
//! whose every closed chunk a reader recovers ([`read_rows`] does, and so do `mcap recover` and
//! a streaming reader).
//!
//! ```
//! use hil_record::flight_channels::Sample;
//! use hil_record::mcap_log::{McapLog, read_rows};
//!
//! let dir = tempfile::tempdir().unwrap();
//! let path = dir.path().join("f.mcap");
//! let mut log = McapLog::create(&path, &Default::default()).unwrap();
//! let mut s = Sample::default();
//! for k in 0..3 {
//!     s.step = k;
//!     s.row.t = k as f64 * 0.001;
//!     log.write_sample(&s, k as u32).unwrap();
//! }
//! log.finish(&Default::default()).unwrap();
//! let (rows, cut) = read_rows(&path).unwrap();
//! assert_eq!((rows.len(), cut), (3, None));
//! ```

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek};
use std::path::{Path, PathBuf};
use std::time::Duration;

use thiserror::Error;

use crate::events::EventRecord;
use crate::flight_channels::{Channel, Encoder, Sample, log_time};
use crate::runlog::RunRow;

/// The longest a written message waits in an open chunk (a kill loses at most this much).
pub const CHUNK_EVERY: Duration = Duration::from_millis(200);
/// A chunk is closed earlier once it holds this many bytes (uncompressed).
const CHUNK_BYTES: u64 = 1024 * 1024;

/// The first bytes of every MCAP file.
pub const MAGIC: &[u8] = b"\x89MCAP0\r\n";

#[derive(Debug, Error)]
pub enum McapError {
    #[error("cannot write the MCAP file {path}: {message}")]
    Write { path: PathBuf, message: String },
    #[error("cannot read the MCAP file {path}: {message}")]
    Read { path: PathBuf, message: String },
}

/// An MCAP file being written.
pub struct McapLog {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    ids: [u16; Channel::ALL.len()],
    enc: Encoder,
    messages: u64,
    /// Messages written since the last chunk was closed.
    unchunked: u64,
}

/// What an MCAP file holds at its end.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct McapFigures {
    pub messages: u64,
    pub bytes: u64,
}

impl McapLog {
    /// Creates `path` with its header, schemas, channels and the metadata `hil` (`meta`), and
    /// puts them on disk now: a path that cannot be written fails here, before any flight.
    pub fn create(path: &Path, meta: &BTreeMap<String, String>) -> Result<Self, McapError> {
        let err = |e: &dyn std::fmt::Display| McapError::Write {
            path: path.to_owned(),
            message: e.to_string(),
        };
        let file = File::create(path).map_err(|e| err(&e))?;
        let mut writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            // Compress on the writer's own thread (at its low priority), not on a pool.
            .compression_threads(0)
            .chunk_size(Some(CHUNK_BYTES))
            .library(concat!("hil ", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(file))
            .map_err(|e| err(&e))?;
        let mut ids = [0u16; Channel::ALL.len()];
        for c in Channel::ALL {
            let schema = writer
                .add_schema(c.schema_name(), "jsonschema", c.schema().as_bytes())
                .map_err(|e| err(&e))?;
            ids[c.index()] = writer
                .add_channel(schema, c.topic(), "json", &BTreeMap::new())
                .map_err(|e| err(&e))?;
        }
        writer
            .write_metadata(&mcap::records::Metadata {
                name: "hil".into(),
                metadata: meta.clone(),
            })
            .map_err(|e| err(&e))?;
        writer.flush().map_err(|e| err(&e))?;
        Ok(Self {
            path: path.to_owned(),
            writer,
            ids,
            enc: Encoder::default(),
            messages: 0,
            unchunked: 0,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    fn err(&self, e: impl std::fmt::Display) -> McapError {
        McapError::Write {
            path: self.path.clone(),
            message: e.to_string(),
        }
    }

    /// Writes one message of `channel`, already encoded.
    pub fn write_raw(
        &mut self,
        channel: Channel,
        sequence: u32,
        log_time: u64,
        publish_time: u64,
        data: &[u8],
    ) -> Result<(), McapError> {
        let header = mcap::records::MessageHeader {
            channel_id: self.ids[channel.index()],
            sequence,
            log_time,
            publish_time,
        };
        self.writer
            .write_to_known_channel(&header, data)
            .map_err(|e| McapError::Write {
                path: self.path.clone(),
                message: e.to_string(),
            })?;
        self.messages += 1;
        self.unchunked += 1;
        Ok(())
    }

    /// Writes the per-step channels of `s`, numbered `sequence`.
    pub fn write_sample(&mut self, s: &Sample, sequence: u32) -> Result<(), McapError> {
        let t = log_time(s.row.t);
        for c in Channel::PER_STEP {
            let mut enc = std::mem::take(&mut self.enc);
            let r = self.write_raw(c, sequence, t, s.mono_ns, enc.encode(c, s));
            self.enc = enc;
            r?;
        }
        Ok(())
    }

    /// Writes an event record on `/events` (or `/status`), at simulated time `sim_time`.
    pub fn write_event(
        &mut self,
        rec: &EventRecord,
        sequence: u32,
        sim_time: f64,
    ) -> Result<(), McapError> {
        let channel = if rec.kind.name() == "status" {
            Channel::Status
        } else {
            Channel::Events
        };
        let mut enc = std::mem::take(&mut self.enc);
        let r = self.write_raw(
            channel,
            sequence,
            log_time(sim_time),
            rec.t_ns,
            enc.event(rec),
        );
        self.enc = enc;
        r
    }

    /// Closes the open chunk and puts it on disk, if it holds anything.
    pub fn end_chunk(&mut self) -> Result<(), McapError> {
        if self.unchunked > 0 {
            self.writer.flush().map_err(|e| self.err(e))?;
            self.unchunked = 0;
        }
        Ok(())
    }

    /// Writes the metadata `hil.end`, the summary and the footer.
    pub fn finish(mut self, end: &BTreeMap<String, String>) -> Result<McapFigures, McapError> {
        self.writer
            .write_metadata(&mcap::records::Metadata {
                name: "hil.end".into(),
                metadata: end.clone(),
            })
            .map_err(|e| self.err(e))?;
        self.writer.finish().map_err(|e| self.err(e))?;
        let mut file = self.writer.into_inner();
        let bytes = file.stream_position().map_err(|e| McapError::Write {
            path: self.path.clone(),
            message: e.to_string(),
        })?;
        std::io::Write::flush(&mut file).map_err(|e| McapError::Write {
            path: self.path.clone(),
            message: e.to_string(),
        })?;
        Ok(McapFigures {
            messages: self.messages,
            bytes,
        })
    }
}

/// Whether `bytes` begin as an MCAP file does.
pub fn is_mcap(bytes: &[u8]) -> bool {
    bytes.starts_with(MAGIC)
}

/// The run log rows of a recording: `/state`, `/reference` and `/command` joined by their
/// sequence number, in order. A file cut short (a killed process) gives the rows of its whole
/// chunks and says where it stopped (`Some(why)`).
pub fn read_rows(path: &Path) -> Result<(Vec<RunRow>, Option<String>), McapError> {
    let bad = |message: String| McapError::Read {
        path: path.to_owned(),
        message,
    };
    let bytes = std::fs::read(path).map_err(|e| bad(e.to_string()))?;
    if !is_mcap(&bytes) {
        return Err(bad("not an MCAP file (no MCAP magic at its start)".into()));
    }
    let stream =
        mcap::MessageStream::new_with_options(&bytes, mcap::read::Options::IgnoreEndMagic.into())
            .map_err(|e| bad(e.to_string()))?;
    // Per sequence number: its /state, /reference and /command messages.
    let mut parts: BTreeMap<u32, [Option<serde_json::Value>; 3]> = BTreeMap::new();
    let mut cut = None;
    for m in stream {
        let m = match m {
            Ok(m) => m,
            Err(e) => {
                cut = Some(format!(
                    "cut short ({e}): the rows of its whole chunks are read"
                ));
                break;
            }
        };
        let slot = match m.channel.topic.as_str() {
            "/state" => 0,
            "/reference" => 1,
            "/command" => 2,
            _ => continue,
        };
        let v: serde_json::Value = serde_json::from_slice(&m.data).map_err(|e| {
            bad(format!(
                "message {} on {} is not JSON: {e}",
                m.sequence, m.channel.topic
            ))
        })?;
        parts.entry(m.sequence).or_default()[slot] = Some(v);
    }
    let num =
        |v: &serde_json::Value, k: &str| v.get(k).and_then(|x| x.as_f64()).unwrap_or(f64::NAN);
    let mut rows = Vec::with_capacity(parts.len());
    for (_, parts) in parts {
        let [Some(s), Some(r), Some(c)] = parts else {
            continue;
        };
        let mut row = RunRow {
            t: num(&s, "t"),
            ..Default::default()
        };
        for (i, name) in hil_link::state::STATE_NAMES.iter().enumerate() {
            row.state[i] = num(&s, name);
        }
        for (i, name) in ["x", "y", "z", "psi"].iter().enumerate() {
            row.reference[i] = num(&r, name);
        }
        for i in 0..4 {
            row.u[i] = num(&c, &format!("u{}", i + 1));
            row.w[i] = num(&c, &format!("w{}", i + 1));
        }
        rows.push(row);
    }
    if rows.is_empty() {
        return Err(bad(match cut {
            Some(c) => format!("no whole step recorded: {c}"),
            None => "no step recorded (no /state, /reference and /command messages)".into(),
        }));
    }
    Ok((rows, cut))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(k: u64) -> Sample {
        let mut s = Sample {
            step: k,
            mono_ns: 1000 + k,
            ..Sample::default()
        };
        s.row.t = k as f64 / 1000.0;
        s.row.state[2] = 1.0 + k as f64 / 7.0;
        s.row.u[0] = 9.81 + 1.0 / (k as f64 + 3.0);
        s.row.w[3] = 212.0 + k as f64 / 3.0;
        s
    }

    #[test]
    fn a_finished_file_reads_back_to_the_same_rows() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.mcap");
        let mut log = McapLog::create(&path, &BTreeMap::new()).unwrap();
        let written: Vec<RunRow> = (0..2500).map(|k| sample(k).row).collect();
        for k in 0..2500u64 {
            log.write_sample(&sample(k), k as u32).unwrap();
            if k % 700 == 0 {
                log.end_chunk().unwrap();
            }
        }
        let figures = log.finish(&BTreeMap::new()).unwrap();
        assert_eq!(figures.messages, 2500 * Channel::PER_STEP.len() as u64);
        assert_eq!(figures.bytes, std::fs::metadata(&path).unwrap().len());
        let (rows, cut) = read_rows(&path).unwrap();
        assert_eq!(cut, None);
        assert_eq!(rows.len(), written.len());
        for (a, b) in rows.iter().zip(&written) {
            for (x, y) in a.values().iter().zip(b.values()) {
                assert_eq!(x.to_bits(), y.to_bits());
            }
        }
    }

    #[test]
    fn a_file_cut_in_its_last_chunk_gives_the_rows_of_its_whole_chunks() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("cut.mcap");
        let mut log = McapLog::create(&path, &BTreeMap::new()).unwrap();
        for k in 0..200u64 {
            log.write_sample(&sample(k), k as u32).unwrap();
        }
        log.end_chunk().unwrap();
        let first_chunk_end = std::fs::metadata(&path).unwrap().len() as usize;
        for k in 200..300u64 {
            log.write_sample(&sample(k), k as u32).unwrap();
        }
        log.end_chunk().unwrap();
        log.finish(&BTreeMap::new()).unwrap();
        // What a kill in the middle of writing the second chunk leaves.
        let full = std::fs::read(&path).unwrap();
        std::fs::write(&path, &full[..first_chunk_end + 40]).unwrap();
        let (rows, cut) = read_rows(&path).unwrap();
        assert_eq!(rows.len(), 200);
        assert!(cut.is_some());
    }

    #[test]
    fn a_file_that_is_not_mcap_is_refused_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.mcap");
        std::fs::write(&path, "t,x\n1,2\n").unwrap();
        let e = read_rows(&path).unwrap_err().to_string();
        assert!(e.contains("x.mcap") && e.contains("not an MCAP"), "{e}");
    }
}
