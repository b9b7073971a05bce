//! Writes the run log off the hot path: the loop pushes rows into a wait-free ring, a thread
//! writes them out and flushes at least every [`FLUSH_EVERY`], so a killed plant loses at most
//! that much of its log.
//!
//! The writer thread runs at nice 19: it formats the CSV on the CPU time the loops leave, and
//! yields to them (a `SCHED_FIFO` loop it never preempts at all). A real-time loop (which sleeps most of its period) leaves
//! plenty. A flat-out lockstep loop leaves none: there the writer waits until the ring is half
//! full and then writes it out in one burst (so it interrupts the loop once per half ring, not
//! every few milliseconds), and a loop that finds the ring full waits for room (losing no row)
//! instead of dropping, since it is bound to no deadline.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::runlog::{RunLogError, RunRow, write_header, write_row};

/// The longest a written row waits in the writer's buffer.
pub const FLUSH_EVERY: Duration = Duration::from_millis(50);

/// Where a process writes its run log, and which rows it keeps.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LogOptions {
    pub path: PathBuf,
    pub decimate: u64,
}

/// The loop's end: keeps every `decimate`-th row it is given.
pub struct RowSink {
    producer: rtrb::Producer<RunRow>,
    decimate: u64,
    dropped: u64,
    wait_when_full: bool,
    batch: Arc<AtomicBool>,
}

impl RowSink {
    /// Queues the row of plant step `step` if it is kept. A full ring drops (and counts) it, or,
    /// for a loop with no deadline ([`RowSink::wait_when_full`]), waits for room.
    #[inline]
    pub fn push(&mut self, step: u64, row: RunRow) {
        if !step.is_multiple_of(self.decimate) {
            return;
        }
        let mut row = row;
        loop {
            match self.producer.push(row) {
                Ok(()) => return,
                Err(rtrb::PushError::Full(back)) if self.wait_when_full => {
                    row = back;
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
    path: PathBuf,
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<Result<Written, RunLogError>>>,
}

/// Creates `path` with its header now (so a bad path fails before the flight) and starts the
/// writer thread with a ring of `capacity` rows.
pub fn spawn_writer(
    path: &Path,
    decimate: u64,
    capacity: usize,
) -> Result<(RowSink, LogWriter), RunLogError> {
    let err = |source| RunLogError::Write {
        path: path.to_owned(),
        source,
    };
    let file = std::fs::File::create(path).map_err(err)?;
    let mut out = std::io::BufWriter::new(file);
    write_header(&mut out).map_err(err)?;
    out.flush().map_err(err)?;
    let (producer, mut consumer) = rtrb::RingBuffer::<RunRow>::new(capacity);
    let stop = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&stop);
    let batch = Arc::new(AtomicBool::new(false));
    let batch_mode = Arc::clone(&batch);
    let owned = path.to_owned();
    let handle = std::thread::Builder::new()
        .name("run-log".into())
        .spawn(move || {
            set_idle_priority();
            let err = |source| RunLogError::Write {
                path: owned.clone(),
                source,
            };
            let mut rows = 0u64;
            let mut last_t = None;
            let mut last_flush = Instant::now();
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
                while let Ok(row) = consumer.pop() {
                    write_row(&mut out, &row).map_err(err)?;
                    rows += 1;
                    last_t = Some(row.t);
                    unflushed = true;
                }
                if unflushed && due {
                    out.flush().map_err(err)?;
                    unflushed = false;
                    last_flush = Instant::now();
                } else if !unflushed && due {
                    last_flush = Instant::now();
                }
                if stopping {
                    break;
                }
                std::thread::sleep(Duration::from_millis(5));
            }
            out.flush().map_err(err)?;
            Ok(Written { rows, last_t })
        })
        .map_err(err)?;
    Ok((
        RowSink {
            producer,
            decimate: decimate.max(1),
            dropped: 0,
            wait_when_full: false,
            batch,
        },
        LogWriter {
            path: path.to_owned(),
            stop,
            handle: Some(handle),
        },
    ))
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
#[derive(Debug, Clone, Copy, PartialEq)]
struct Written {
    rows: u64,
    last_t: Option<f64>,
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
    /// Writes what is left, flushes, and returns the rows written.
    pub fn finish(mut self) -> Result<u64, RunLogError> {
        self.join().map(|w| w.rows)
    }

    /// [`LogWriter::finish`], then the [`EndRecord`] saying the run ended as `ended`.
    pub fn finish_with_end(mut self, ended: &str, dropped_rows: u64) -> Result<u64, RunLogError> {
        let w = self.join()?;
        EndRecord {
            ended: ended.into(),
            rows: w.rows,
            last_t: w.last_t,
            dropped_rows,
            pid: std::process::id(),
        }
        .write(&self.path)?;
        Ok(w.rows)
    }

    fn join(&mut self) -> Result<Written, RunLogError> {
        self.stop.store(true, Ordering::Release);
        match self.handle.take().map(JoinHandle::join) {
            Some(Ok(result)) => result,
            Some(Err(_)) | None => Err(RunLogError::Write {
                path: self.path.clone(),
                source: std::io::Error::other("the run-log writer thread panicked"),
            }),
        }
    }
}

impl Drop for LogWriter {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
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
