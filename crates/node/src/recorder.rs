//! The record of a node's flight, started before its loop and closed after it: the events
//! thread (`--events`, the human log) and, where the node keeps one, the writer of its run log
//! and recording (CSV, MCAP, the live view).

use std::collections::BTreeMap;

use hil_record::events::{EventLogger, EventSink, spawn_logger};
use hil_record::log_writer::{LogOptions, LogWriter, RowSink, spawn_for};
use hil_record::recording::{Recording, RecordingFigures};
use hil_record::runlog::RunLogError;

/// Events a loop may have in flight before the logger thread takes them.
const EVENT_RING: usize = 1024;
/// Rows the log ring holds: 60 s at 1 kHz, so a writer stalled by the disk loses nothing.
const LOG_RING_ROWS: usize = 60_000;

/// The threads that write a node's record, off its loop.
pub struct Recorder {
    logger: EventLogger,
    writer: Option<LogWriter>,
}

/// What a node's record says at its end.
#[derive(Debug, Clone)]
pub struct Recorded {
    /// How many events of each kind the node had.
    pub events: BTreeMap<String, u64>,
    /// Rows and events the loop had to drop because a thread of the record fell behind.
    pub dropped_rows: u64,
    /// Rows written to the CSV log, if the node keeps one.
    pub log_rows: Option<u64>,
    /// What the recording wrote and streamed, if there is one.
    pub recording: Option<RecordingFigures>,
}

impl Recorder {
    /// Starts the record of node `role`: its events, and its rows where it keeps a log or a
    /// recording. `wait_when_full`: a loop with no deadline to keep (lockstep flat out) waits for
    /// the writer rather than drop a row.
    pub fn start(
        role: &'static str,
        log: Option<&LogOptions>,
        recording: Option<&Recording>,
        wait_when_full: bool,
    ) -> Result<(Self, EventSink, Option<RowSink>), RunLogError> {
        let (rows, writer) = match spawn_for(log, recording, LOG_RING_ROWS)? {
            Some((mut sink, writer)) => {
                sink.wait_when_full(wait_when_full);
                (Some(sink), Some(writer))
            }
            None => (None, None),
        };
        let (events, logger) = spawn_logger(role, EVENT_RING);
        Ok((Self { logger, writer }, events, rows))
    }

    /// Closes the record once the loop `ended` (`completed`, `signal`, ...): the events first,
    /// so that the last of them still reach the recording, then the rows.
    pub fn finish(
        self,
        events: &EventSink,
        rows: Option<RowSink>,
        ended: &str,
    ) -> Result<Recorded, RunLogError> {
        let dropped_rows = rows.as_ref().map_or(0, RowSink::dropped) + events.dropped();
        drop(rows);
        let counted = self.logger.finish();
        let end = self
            .writer
            .map(|w| w.finish_all(ended, dropped_rows))
            .transpose()?;
        Ok(Recorded {
            events: counted,
            dropped_rows,
            log_rows: end.as_ref().and_then(|e| e.csv_rows),
            recording: end.and_then(|e| e.recording),
        })
    }
}
