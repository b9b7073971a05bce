//! Writes the run log off the hot path: the loop pushes rows into a wait-free ring, a thread
//! writes them out and flushes at least every [`FLUSH_EVERY`] it runs, so a killed plant loses
//! that much of its log when the machine leaves the writer CPU time (on one whose cores are all
//! busy at normal priority, the nice-19 writer lags: seen 0.3 s behind with four busy loops on
//! two cores). What reached the file is whole and without a gap either way. The same thread feeds the process's [`Recording`] when it has one: the
//! MCAP file (every kept row, with its step's figures, and the process's events) and the live
//! view (a row every period of its rate), so the loop pays one push per step whatever it records.
//!
//! The writer thread runs at nice 19: it formats the CSV on the CPU time the loops leave, and
//! yields to them (a `SCHED_FIFO` loop it never preempts at all). A real-time loop (which sleeps most of its period) leaves
//! plenty. A flat-out lockstep loop leaves none: there the writer waits until the ring is half
//! full and then writes it out in one burst (so it interrupts the loop once per half ring, not
//! every few milliseconds), and a loop that finds the ring full waits for room (losing no row)
//! instead of dropping, since it is bound to no deadline.

use std::collections::{BTreeMap, VecDeque};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, sync_channel};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::events::{EventKind, EventRecord};
use crate::flight_channels::{Channel, Encoder, Sample, StepFigures, log_time};
use crate::foxglove_live::LiveServer;
use crate::mcap_log::{CHUNK_EVERY, McapLog};
use crate::recording::{McapFileFigures, Recording, RecordingFigures};
use crate::runlog::{RunLogError, RunRow, write_header, write_row};
use hil_loop::clock::monotonic_ns;

/// The longest a written row waits in the writer's buffer.
pub const FLUSH_EVERY: Duration = Duration::from_millis(50);
/// Event records the writer may hold before the events thread's are dropped.
const EVENT_QUEUE: usize = 4096;
/// Recent (monotonic, simulated) times, to give each event its simulated time.
const TIME_HISTORY: usize = 16_384;

/// Where a process writes its run log, and which rows it keeps.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LogOptions {
    pub path: PathBuf,
    pub decimate: u64,
}

/// What a step pushes beside its CSV row ([`RowSink::note`]).
#[derive(Debug, Clone, Copy, Default)]
struct Note {
    flags: u32,
    omega: Option<[f64; 4]>,
    figures: StepFigures,
}

/// A row in the ring, and where it goes.
#[derive(Debug, Clone, Copy)]
struct Queued {
    sample: Sample,
    /// To the CSV and the MCAP file (a kept row).
    files: bool,
    /// To the live view (due by its rate).
    live: bool,
}

/// The loop's end: keeps every `decimate`-th row it is given for the files, and a row every
/// period of the live view's rate for the live view.
pub struct RowSink {
    producer: rtrb::Producer<Queued>,
    decimate: u64,
    files: bool,
    live_period_ns: Option<u64>,
    next_live_ns: u64,
    note: Note,
    dropped: u64,
    wait_when_full: bool,
    batch: Arc<AtomicBool>,
}

impl RowSink {
    /// What the next row pushed carries besides its CSV columns, for the recording: the State's
    /// flags, the rotor speeds the State says act on the body (`None`: the row's `w`), and the
    /// step's loop figures.
    #[inline]
    pub fn note(&mut self, flags: u32, omega: Option<[f64; 4]>, figures: StepFigures) {
        self.note = Note {
            flags,
            omega,
            figures,
        };
    }

    /// Queues the row of plant step `step` if it is kept. A full ring drops (and counts) it, or,
    /// for a loop with no deadline ([`RowSink::wait_when_full`]), waits for room.
    #[inline]
    pub fn push(&mut self, step: u64, row: RunRow) {
        let note = std::mem::take(&mut self.note);
        let files = self.files && step.is_multiple_of(self.decimate);
        if !files && self.live_period_ns.is_none() {
            return;
        }
        let now = monotonic_ns();
        let mut live = false;
        if let Some(p) = self.live_period_ns
            && now >= self.next_live_ns
        {
            live = true;
            // Keep the rate on average; after a stall, start again from now.
            self.next_live_ns = if now - self.next_live_ns > p {
                now + p
            } else {
                self.next_live_ns + p
            };
        }
        if !files && !live {
            return;
        }
        let mut item = Queued {
            sample: Sample {
                row,
                step,
                mono_ns: now,
                flags: note.flags,
                omega: note.omega.unwrap_or(row.w),
                figures: note.figures,
            },
            files,
            live,
        };
        loop {
            match self.producer.push(item) {
                Ok(()) => return,
                // Only the files' rows are waited for: the live view may always lose one.
                Err(rtrb::PushError::Full(back)) if self.wait_when_full && back.files => {
                    item = back;
                    std::thread::yield_now();
                }
                Err(_) => {
                    self.dropped += 1;
                    return;
                }
            }
        }
    }

    /// For a loop with no deadline (flat-out lockstep): [`RowSink::push`] waits for room
    /// instead of dropping, and the writer writes in half-ring bursts.
    pub fn wait_when_full(&mut self, wait: bool) {
        self.wait_when_full = wait;
        self.batch.store(wait, Ordering::Release);
    }

    /// Rows lost because the writer fell behind (never expected: the ring holds seconds).
    pub fn dropped(&self) -> u64 {
        self.dropped
    }
}

pub struct LogWriter {
    path: Option<PathBuf>,
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<Result<Written, RunLogError>>>,
    live: Option<LiveServer>,
}

/// Creates the CSV log `path` with its header now (so a bad path fails before the flight) and
/// starts the writer thread with a ring of `capacity` rows.
pub fn spawn_writer(
    path: &Path,
    decimate: u64,
    capacity: usize,
) -> Result<(RowSink, LogWriter), RunLogError> {
    spawn(Some(path), None, decimate, capacity)
}

/// The writer of a process that keeps the CSV log `log`, the recording `recording`, both, or
/// neither (`None`): what every node starts before its loop.
pub fn spawn_for(
    log: Option<&LogOptions>,
    recording: Option<&Recording>,
    capacity: usize,
) -> Result<Option<(RowSink, LogWriter)>, RunLogError> {
    if log.is_none() && recording.is_none() {
        return Ok(None);
    }
    let decimate = log.map_or_else(|| recording.map_or(1, Recording::decimate), |l| l.decimate);
    spawn(log.map(|l| l.path.as_path()), recording, decimate, capacity).map(Some)
}

/// [`spawn_writer`] for what a process keeps: the CSV log (`csv`), the recording, or both (at
/// least one). The recording's MCAP file is taken by this writer.
pub fn spawn(
    csv: Option<&Path>,
    recording: Option<&Recording>,
    decimate: u64,
    capacity: usize,
) -> Result<(RowSink, LogWriter), RunLogError> {
    let csv_out = match csv {
        Some(path) => {
            let err = |source| RunLogError::Write {
                path: path.to_owned(),
                source,
            };
            let file = std::fs::File::create(path).map_err(err)?;
            let mut out = std::io::BufWriter::new(file);
            write_header(&mut out).map_err(err)?;
            out.flush().map_err(err)?;
            Some((path.to_owned(), out))
        }
        None => None,
    };
    let mcap = recording.and_then(Recording::take_mcap);
    let live = recording.and_then(|r| r.live().cloned());
    let live_period_ns = recording.and_then(Recording::live_period_ns);
    let files = csv_out.is_some() || mcap.is_some();
    // The events go where the steps go, once this writer runs.
    let tap = (mcap.is_some() || live.is_some()).then(|| {
        let (tx, rx) = sync_channel(EVENT_QUEUE);
        crate::events::set_tap(Some(tx));
        rx
    });
    let (producer, consumer) = rtrb::RingBuffer::<Queued>::new(capacity);
    let stop = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&stop);
    let batch = Arc::new(AtomicBool::new(false));
    let batch_mode = Arc::clone(&batch);
    let thread_live = live.clone();
    let name = csv
        .or(recording.and_then(Recording::mcap_path))
        .map(Path::to_path_buf);
    let handle = std::thread::Builder::new()
        .name("run-log".into())
        .spawn(move || {
            set_idle_priority();
            let mut w = Writer {
                csv: csv_out,
                mcap,
                live: thread_live,
                tap,
                pending: VecDeque::new(),
                enc: Encoder::default(),
                history: VecDeque::with_capacity(TIME_HISTORY),
                written: Written::default(),
                samples: 0,
                events: 0,
            };
            w.run(consumer, &flag, &batch_mode, capacity)?;
            Ok(w.written)
        })
        .map_err(|source| RunLogError::Write {
            path: name.clone().unwrap_or_default(),
            source,
        })?;
    Ok((
        RowSink {
            producer,
            decimate: decimate.max(1),
            files,
            live_period_ns,
            next_live_ns: 0,
            note: Note::default(),
            dropped: 0,
            wait_when_full: false,
            batch,
        },
        LogWriter {
            path: csv.map(Path::to_path_buf),
            stop,
            handle: Some(handle),
            live,
        },
    ))
}

/// The writer thread's outputs.
struct Writer {
    csv: Option<(PathBuf, std::io::BufWriter<std::fs::File>)>,
    mcap: Option<McapLog>,
    live: Option<LiveServer>,
    tap: Option<Receiver<EventRecord>>,
    /// Events taken from the tap, not yet written: newer than the rows seen so far.
    pending: VecDeque<EventRecord>,
    enc: Encoder,
    history: VecDeque<(u64, f64)>,
    written: Written,
    /// Rows written to the MCAP file (its per-step sequence numbers).
    samples: u32,
    events: u32,
}

fn mcap_err(e: crate::mcap_log::McapError) -> RunLogError {
    let path = match &e {
        crate::mcap_log::McapError::Write { path, .. }
        | crate::mcap_log::McapError::Read { path, .. } => path.clone(),
    };
    RunLogError::Write {
        path,
        source: std::io::Error::other(e.to_string()),
    }
}

impl Writer {
    fn run(
        &mut self,
        mut consumer: rtrb::Consumer<Queued>,
        flag: &AtomicBool,
        batch_mode: &AtomicBool,
        capacity: usize,
    ) -> Result<(), RunLogError> {
        let mut last_flush = Instant::now();
        let mut last_chunk = Instant::now();
        let mut unflushed = false;
        loop {
            let stopping = flag.load(Ordering::Acquire);
            // Even in bursts, nothing waits longer than FLUSH_EVERY to reach the file, so a
            // killed process loses at most that much of its log.
            let due = last_flush.elapsed() >= FLUSH_EVERY;
            if !stopping
                && !due
                && batch_mode.load(Ordering::Acquire)
                && consumer.slots() < capacity / 2
            {
                std::thread::sleep(Duration::from_millis(5));
                continue;
            }
            while let Ok(q) = consumer.pop() {
                unflushed |= self.sample(&q)?;
                // A writer behind its loop may drain for seconds: its chunks still close on
                // time, with the events so far, so that a kill loses at most CHUNK_EVERY of
                // what it wrote.
                if self.mcap.is_some() && last_chunk.elapsed() >= CHUNK_EVERY {
                    self.drain_events(false)?;
                    self.end_chunk()?;
                    last_chunk = Instant::now();
                }
            }
            // Caught up with the loop: every event so far (at the newest row's time).
            self.drain_events(true)?;
            if let Some((path, out)) = &mut self.csv
                && unflushed
                && due
            {
                out.flush().map_err(|source| RunLogError::Write {
                    path: path.clone(),
                    source,
                })?;
            }
            if due {
                unflushed = false;
                last_flush = Instant::now();
            }
            if last_chunk.elapsed() >= CHUNK_EVERY {
                self.end_chunk()?;
                last_chunk = Instant::now();
            }
            if stopping {
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        self.drain_events(true)?;
        if let Some((path, out)) = &mut self.csv {
            out.flush().map_err(|source| RunLogError::Write {
                path: path.clone(),
                source,
            })?;
        }
        self.written.mcap = self.mcap.take();
        self.written.events = self.events;
        Ok(())
    }

    /// Closes the MCAP file's open chunk and puts it on disk, if there is a file.
    fn end_chunk(&mut self) -> Result<(), RunLogError> {
        match &mut self.mcap {
            Some(m) => m.end_chunk().map_err(mcap_err),
            None => Ok(()),
        }
    }

    /// One row from the ring; true if the CSV got it.
    fn sample(&mut self, q: &Queued) -> Result<bool, RunLogError> {
        let s = &q.sample;
        if self.history.len() == TIME_HISTORY {
            self.history.pop_front();
        }
        self.history.push_back((s.mono_ns, s.row.t));
        let mut to_csv = false;
        if q.files {
            if let Some((path, out)) = &mut self.csv {
                write_row(out, &s.row).map_err(|source| RunLogError::Write {
                    path: path.clone(),
                    source,
                })?;
                self.written.rows += 1;
                self.written.last_t = Some(s.row.t);
                to_csv = true;
            }
            if let Some(m) = &mut self.mcap {
                m.write_sample(s, self.samples).map_err(mcap_err)?;
                self.samples = self.samples.wrapping_add(1);
            }
        }
        if q.live
            && let Some(live) = &self.live
        {
            let t = log_time(s.row.t);
            for c in Channel::PER_STEP {
                if live.wants(c) {
                    live.publish(c, t, self.enc.encode(c, s));
                }
            }
        }
        Ok(to_csv)
    }

    /// The simulated time of the newest row recorded at or before `t_ns` (CLOCK_MONOTONIC).
    fn sim_time_at(&self, t_ns: u64) -> f64 {
        let i = self.history.partition_point(|(mono, _)| *mono <= t_ns);
        match (i, self.history.front()) {
            (0, Some((_, t))) => *t,
            (0, None) => 0.0,
            (i, _) => self.history[i - 1].1,
        }
    }

    /// Writes the events taken so far: all of them, or (`everything` false: a writer behind its
    /// loop) those no newer than the newest row, which are the ones whose simulated time it
    /// knows.
    fn drain_events(&mut self, everything: bool) -> Result<(), RunLogError> {
        let Some(rx) = &self.tap else { return Ok(()) };
        self.pending.extend(rx.try_iter());
        let newest = self.history.back().map(|(mono, _)| *mono);
        while let Some(rec) = self.pending.front() {
            if !everything && newest.is_none_or(|m| rec.t_ns > m) {
                break;
            }
            if let Some(rec) = self.pending.pop_front() {
                self.event(&rec)?;
            }
        }
        Ok(())
    }

    fn event(&mut self, rec: &EventRecord) -> Result<(), RunLogError> {
        let sim = self.sim_time_at(rec.t_ns);
        if let Some(m) = &mut self.mcap {
            m.write_event(rec, self.events, sim).map_err(mcap_err)?;
        }
        self.events = self.events.wrapping_add(1);
        if let Some(live) = &self.live {
            let c = if rec.kind.name() == "status" {
                Channel::Status
            } else {
                Channel::Events
            };
            if live.wants(c) {
                live.publish(c, log_time(sim), self.enc.event(rec));
            }
        }
        Ok(())
    }
}

/// Nice 19 for the calling thread: the lowest share of the CPU a normal thread can have, so it
/// yields to the loops, yet a share it always gets (under `SCHED_IDLE` a machine loaded with
/// other work could starve it for long and a killed process would lose more of its log). Any
/// user may lower a thread's priority; if refused it simply keeps its own.
fn set_idle_priority() {
    // Safety: gettid has no preconditions; setpriority on this thread's own id.
    let rc = unsafe {
        let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
        libc::setpriority(libc::PRIO_PROCESS, tid, 19)
    };
    if rc != 0 {
        tracing::debug!(
            "run-log writer: nice 19 refused: {}",
            std::io::Error::last_os_error()
        );
    }
}

/// What the writer thread wrote.
#[derive(Default)]
struct Written {
    /// CSV rows.
    rows: u64,
    last_t: Option<f64>,
    /// The MCAP file, to finish with how the run ended.
    mcap: Option<McapLog>,
    /// Events recorded.
    events: u32,
}

/// What a finished writer wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct LogEnd {
    /// Rows in the CSV log, if it keeps one.
    pub csv_rows: Option<u64>,
    /// What the recording wrote and streamed, if there is one.
    pub recording: Option<RecordingFigures>,
}

/// The companion of a run log that says how the run ended: `run.csv` → `run.csv.end.json`.
/// A log without one was cut short by a kill (it holds every row up to the last flush).
pub fn end_record_path(log: &Path) -> PathBuf {
    let mut p = log.as_os_str().to_owned();
    p.push(".end.json");
    PathBuf::from(p)
}

/// How a run ended, written next to its log once the last row is on disk.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EndRecord {
    /// `completed`, `signal`, `diverged`, ... (the process's `ended`), or `killed (signal N)`
    /// when a supervisor writes it for a process that could not.
    pub ended: String,
    /// Rows in the log.
    pub rows: u64,
    /// Time of the last row (s).
    pub last_t: Option<f64>,
    /// Rows the loop could not hand to the writer (never expected).
    pub dropped_rows: u64,
    pub pid: u32,
}

impl EndRecord {
    /// The record a supervisor writes for the log of a process killed by `signal`: the rows
    /// that reached the file whole (a row cut by the kill is not counted).
    pub fn of_killed(log: &Path, pid: u32, signal: i32) -> Result<Self, RunLogError> {
        let bytes = std::fs::read(log).map_err(|source| RunLogError::Write {
            path: log.to_owned(),
            source,
        })?;
        let whole = bytes.iter().rposition(|b| *b == b'\n').map_or(0, |i| i + 1);
        let lines: Vec<&[u8]> = bytes[..whole]
            .split(|b| *b == b'\n')
            .filter(|l| !l.is_empty())
            .collect();
        let last_t = lines
            .iter()
            .skip(1)
            .next_back()
            .and_then(|l| l.split(|b| *b == b',').next())
            .and_then(|t| std::str::from_utf8(t).ok()?.parse().ok());
        Ok(Self {
            ended: format!("killed (signal {signal})"),
            rows: lines.len().saturating_sub(1) as u64,
            last_t,
            dropped_rows: 0,
            pid,
        })
    }

    pub fn write(&self, log: &Path) -> Result<(), RunLogError> {
        let path = end_record_path(log);
        let text = serde_json::to_string_pretty(self).map_err(std::io::Error::other);
        text.and_then(|t| std::fs::write(&path, t + "\n"))
            .map_err(|source| RunLogError::Write { path, source })
    }
}

impl LogWriter {
    /// Writes what is left, flushes, and returns the CSV rows written.
    pub fn finish(mut self) -> Result<u64, RunLogError> {
        self.join().map(|w| w.rows)
    }

    /// Writes what is left; ends the CSV log with its [`EndRecord`] and the MCAP file with an
    /// `ended` event and its `hil.end` metadata (how the run ended, rows, drops); stops the
    /// live view.
    pub fn finish_all(mut self, ended: &str, dropped_rows: u64) -> Result<LogEnd, RunLogError> {
        crate::events::set_tap(None);
        let w = self.join();
        let live = self.live.take().map(|l| {
            // The last word to the viewers, before the server stops.
            let rec = end_event(ended);
            let mut enc = Encoder::default();
            l.publish(Channel::Events, 0, enc.event(&rec));
            std::thread::sleep(Duration::from_millis(20));
            l.stop()
        });
        let mut w = w?;
        let mcap = match w.mcap.take() {
            Some(mut m) => {
                let rec = end_event(ended);
                let last_t = w.last_t.unwrap_or(0.0);
                m.write_event(&rec, w.events, last_t).map_err(mcap_err)?;
                let path = m.path().display().to_string();
                let mut end = BTreeMap::new();
                end.insert("ended".to_owned(), ended.to_owned());
                end.insert("dropped_rows".to_owned(), dropped_rows.to_string());
                end.insert("pid".to_owned(), std::process::id().to_string());
                let figures = m.finish(&end).map_err(mcap_err)?;
                Some(McapFileFigures { path, figures })
            }
            None => None,
        };
        if let Some(path) = &self.path {
            EndRecord {
                ended: ended.into(),
                rows: w.rows,
                last_t: w.last_t,
                dropped_rows,
                pid: std::process::id(),
            }
            .write(path)?;
        }
        let recording =
            (mcap.is_some() || live.is_some()).then_some(RecordingFigures { mcap, live });
        Ok(LogEnd {
            csv_rows: self.path.is_some().then_some(w.rows),
            recording,
        })
    }

    fn join(&mut self) -> Result<Written, RunLogError> {
        self.stop.store(true, Ordering::Release);
        match self.handle.take().map(JoinHandle::join) {
            Some(Ok(result)) => result,
            Some(Err(_)) | None => Err(RunLogError::Write {
                path: self.path.clone().unwrap_or_default(),
                source: std::io::Error::other("the run-log writer thread panicked"),
            }),
        }
    }
}

/// The `ended` record a recording closes with.
fn end_event(ended: &str) -> EventRecord {
    EventRecord {
        t_ns: monotonic_ns(),
        role: crate::events::role().into(),
        pid: std::process::id(),
        kind: EventKind::Ended {
            how: ended.into(),
            error: None,
        },
    }
}

impl Drop for LogWriter {
    fn drop(&mut self) {
        if self.live.is_some() || self.handle.is_some() {
            crate::events::set_tap(None);
        }
        self.stop.store(true, Ordering::Release);
        if let Some(h) = self.handle.take() {
            // An MCAP file dropped unfinished still gets its summary and footer.
            let _ = h.join();
        }
        if let Some(l) = self.live.take() {
            l.stop();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_loop_that_waits_when_full_loses_no_row() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("log.csv");
        let (mut sink, writer) = spawn_writer(&path, 1, 8).unwrap();
        sink.wait_when_full(true);
        for k in 0..2000u64 {
            sink.push(
                k,
                RunRow {
                    t: k as f64,
                    ..Default::default()
                },
            );
        }
        assert_eq!(sink.dropped(), 0);
        assert_eq!(writer.finish().unwrap(), 2000);
        assert_eq!(crate::runlog::read_file(&path).unwrap().len(), 2000);
    }

    #[test]
    fn every_kept_row_reaches_the_file_in_order() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("log.csv");
        let (mut sink, writer) = spawn_writer(&path, 2, 64).unwrap();
        assert_eq!(sink.dropped(), 0);
        for k in 0..1000u64 {
            sink.push(
                k,
                RunRow {
                    t: k as f64,
                    ..Default::default()
                },
            );
            if k % 50 == 0 {
                std::thread::sleep(Duration::from_millis(2));
            }
        }
        // The small ring may overflow while the writer sleeps; whatever it drops is counted.
        let written = writer.finish().unwrap();
        assert_eq!(written + sink.dropped(), 500);
        let rows = crate::runlog::read_file(&path).unwrap();
        assert_eq!(rows.len() as u64, written);
        assert!(rows.windows(2).all(|w| w[0].t < w[1].t));
        assert!(rows.iter().all(|r| (r.t as u64).is_multiple_of(2)));
    }
}
