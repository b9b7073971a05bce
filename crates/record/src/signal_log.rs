//! The run log of a model's flight, written off the loop: the loop pushes each step's row (t,
//! the outputs, the inputs applied) into a wait-free ring and a thread writes it as the CSV of
//! `hil sim --fmu` (`runlog::write_signal_row`), so that the two logs can be compared byte for
//! byte.
//!
//! ```
//! use hil_record::signal_log;
//!
//! let dir = tempfile::tempdir().unwrap();
//! let path = dir.path().join("model.csv");
//! let (mut rows, writer) = signal_log::spawn(&path, &["theta", "u"], 1, true).unwrap();
//! rows.push(0, 0.0, &[0.3, 1.5]);
//! rows.push(1, 0.001, &[0.31, 1.5]);
//! drop(rows);
//! assert_eq!(writer.finish().unwrap(), 2);
//! let text = std::fs::read_to_string(&path).unwrap();
//! assert_eq!(text, "t,theta,u\n0.0,0.3,1.5\n0.001,0.31,1.5\n");
//! ```

use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::thread::JoinHandle;
use std::time::Duration;

use crate::runlog::{self, RunLogError};

/// Values the ring holds: at the widest rows (97 values) over 10 000 rows, about 8 MB.
const RING_VALUES: usize = 1 << 20;

/// The loop's end of the log: allocation-free.
pub struct SignalRows {
    ring: rtrb::Producer<f64>,
    /// Values per row after `t`.
    width: usize,
    decimate: u64,
    wait_when_full: bool,
    dropped: u64,
}

impl SignalRows {
    /// The row of step `k` at `t` (`values`: the outputs, then the inputs), if the decimation
    /// keeps it. A full ring drops the row (counted) unless the loop said it may wait.
    #[inline]
    pub fn push(&mut self, k: u64, t: f64, values: &[f64]) {
        if !k.is_multiple_of(self.decimate) {
            return;
        }
        let need = 1 + self.width;
        while self.ring.slots() < need {
            if !self.wait_when_full {
                self.dropped += 1;
                return;
            }
            std::thread::yield_now();
        }
        let _ = self.ring.push(t);
        for i in 0..self.width {
            let _ = self.ring.push(values.get(i).copied().unwrap_or(f64::NAN));
        }
    }

    /// Rows the loop could not hand over (the writer fell behind).
    pub fn dropped(&self) -> u64 {
        self.dropped
    }
}

/// The thread that writes the log.
pub struct SignalLogWriter {
    thread: JoinHandle<Result<u64, RunLogError>>,
}

impl SignalLogWriter {
    /// Waits for the rows pushed before the [`SignalRows`] was dropped to be written; how many.
    pub fn finish(self) -> Result<u64, RunLogError> {
        self.thread.join().unwrap_or_else(|_| {
            Err(RunLogError::Write {
                path: PathBuf::new(),
                source: std::io::Error::other("the log writer thread panicked"),
            })
        })
    }
}

/// Creates the log at `path` with the columns `t` and `names`, and the thread that writes it.
/// Every `decimate`-th step is kept; `wait_when_full`: a loop with no deadline (lockstep flat
/// out) waits for the writer instead of dropping a row.
pub fn spawn(
    path: &Path,
    names: &[&str],
    decimate: u64,
    wait_when_full: bool,
) -> Result<(SignalRows, SignalLogWriter), RunLogError> {
    let write = |source| RunLogError::Write {
        path: path.to_owned(),
        source,
    };
    let mut out = BufWriter::new(std::fs::File::create(path).map_err(write)?);
    runlog::write_signal_header(&mut out, names).map_err(write)?;
    let (producer, mut consumer) = rtrb::RingBuffer::new(RING_VALUES);
    let width = names.len();
    let path = path.to_owned();
    let thread = std::thread::Builder::new()
        .name("signal-log".into())
        .spawn(move || {
            let write = |source| RunLogError::Write {
                path: path.clone(),
                source,
            };
            let mut row = vec![0.0; width];
            let mut rows = 0u64;
            loop {
                if consumer.slots() > width {
                    let t = consumer.pop().unwrap_or(f64::NAN);
                    for v in row.iter_mut() {
                        *v = consumer.pop().unwrap_or(f64::NAN);
                    }
                    runlog::write_signal_row(&mut out, t, &row).map_err(write)?;
                    rows += 1;
                } else if consumer.is_abandoned() {
                    // Abandoned after the look at the slots: a last row may have come since.
                    if consumer.slots() < 1 + width {
                        break;
                    }
                } else {
                    std::thread::sleep(Duration::from_millis(1));
                }
            }
            out.flush().map_err(write)?;
            Ok(rows)
        })
        .map_err(write)?;
    Ok((
        SignalRows {
            ring: producer,
            width,
            decimate: decimate.max(1),
            wait_when_full,
            dropped: 0,
        },
        SignalLogWriter { thread },
    ))
}
