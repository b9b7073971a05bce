//! Writes the run log off the hot path: the loop pushes rows into a wait-free ring, a thread
//! writes them out and flushes at least every [`FLUSH_EVERY`], so a killed plant loses at most
//! that much of its log.
//!
//! The writer thread runs under `SCHED_IDLE`: it formats the CSV on whatever CPU time the loops
//! leave, and never preempts a loop. A real-time loop (which sleeps most of its period) leaves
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
    handle: Option<JoinHandle<Result<u64, RunLogError>>>,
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
            let mut last_flush = Instant::now();
            loop {
                let stopping = flag.load(Ordering::Acquire);
                if !stopping
                    && batch_mode.load(Ordering::Acquire)
                    && consumer.slots() < capacity / 2
                {
                    std::thread::sleep(Duration::from_millis(5));
                    continue;
                }
                let mut wrote = false;
                while let Ok(row) = consumer.pop() {
                    write_row(&mut out, &row).map_err(err)?;
                    rows += 1;
                    wrote = true;
                }
                if wrote && last_flush.elapsed() >= FLUSH_EVERY {
                    out.flush().map_err(err)?;
                    last_flush = Instant::now();
                }
                if stopping {
                    break;
                }
                std::thread::sleep(Duration::from_millis(5));
            }
            out.flush().map_err(err)?;
            Ok(rows)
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

/// SCHED_IDLE for the calling thread: it runs only on time no other thread wants. Any user may
/// ask for it; if refused the thread simply keeps its normal priority.
fn set_idle_priority() {
    let param = libc::sched_param { sched_priority: 0 };
    // Safety: sched_setscheduler on the calling thread (pid 0) with a valid parameter.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_IDLE, &param) };
    if rc != 0 {
        tracing::debug!(
            "run-log writer: SCHED_IDLE refused: {}",
            std::io::Error::last_os_error()
        );
    }
}

impl LogWriter {
    /// Writes what is left, flushes, and returns the rows written.
    pub fn finish(mut self) -> Result<u64, RunLogError> {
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
