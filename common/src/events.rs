//! Events of the hot loop (failsafe entered, a peer lost, a sample refused), handed over a
//! wait-free ring to a thread that logs them, so the loop itself never logs.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use crate::messages::BadSample;

/// Something worth a log line, raised inside a loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LoopEvent {
    /// No fresh command for `silent_ns`: the plant applies its failsafe.
    FailsafeEntered {
        sim_time: f64,
        silent_ns: u64,
        zero: bool,
    },
    FailsafeLeft {
        sim_time: f64,
        lasted_ns: u64,
    },
    /// The peer (`plant` or `controller`) has been silent for `silent_ns`.
    PeerLost {
        peer: &'static str,
        silent_ns: u64,
        last_step: u64,
    },
    PeerBack {
        peer: &'static str,
        silent_ns: u64,
    },
    /// A new session of the peer (it was restarted).
    PeerRestarted {
        peer: &'static str,
    },
    /// A sample from another process was refused.
    Rejected {
        what: &'static str,
        why: BadSample,
        total: u64,
    },
    /// A command answering no State of this session, or older than one already applied.
    Stale {
        what: &'static str,
        total: u64,
    },
    /// Once a second of a real-time loop: its figures so far, so that a process killed with no
    /// report still leaves them in its log (at most a second old).
    Status {
        steps: u64,
        overruns: u64,
        /// The plant's; the controller has no failsafe.
        failsafe_entries: Option<u64>,
    },
}

/// The loop's end of the ring.
pub struct EventSink {
    producer: rtrb::Producer<LoopEvent>,
    dropped: u64,
}

impl EventSink {
    /// Queues `e` for the logger; when the ring is full the event is counted, not blocked on.
    #[inline]
    pub fn emit(&mut self, e: LoopEvent) {
        if self.producer.push(e).is_err() {
            self.dropped += 1;
        }
    }

    pub fn dropped(&self) -> u64 {
        self.dropped
    }
}

/// The thread that logs events for `role` (`plant`, `controller`, ...).
pub struct EventLogger {
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<()>>,
}

/// Rejections are logged one by one up to this many, then one line per this many more, so a
/// flood of garbage cannot flood the log.
const REJECT_LOG_FIRST: u64 = 10;
const REJECT_LOG_EVERY: u64 = 1000;

/// A ring of `capacity` events and its logger thread.
pub fn spawn_logger(role: &'static str, capacity: usize) -> (EventSink, EventLogger) {
    let (producer, mut consumer) = rtrb::RingBuffer::new(capacity);
    let stop = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&stop);
    let handle = std::thread::Builder::new()
        .name(format!("{role}-events"))
        .spawn(move || {
            loop {
                let stopping = flag.load(Ordering::Acquire);
                while let Ok(e) = consumer.pop() {
                    log(role, &e);
                }
                if stopping {
                    break;
                }
                std::thread::sleep(Duration::from_millis(20));
            }
        })
        .ok();
    (
        EventSink {
            producer,
            dropped: 0,
        },
        EventLogger { stop, handle },
    )
}

impl EventLogger {
    /// Logs what is left and stops the thread.
    pub fn finish(mut self) {
        self.stop_and_join();
    }

    fn stop_and_join(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

impl Drop for EventLogger {
    fn drop(&mut self) {
        self.stop_and_join();
    }
}

fn ms(ns: u64) -> f64 {
    ns as f64 / 1e6
}

fn log(role: &str, e: &LoopEvent) {
    match *e {
        LoopEvent::FailsafeEntered {
            sim_time,
            silent_ns,
            zero,
        } => tracing::warn!(
            "{role}: FAILSAFE entered at t = {sim_time:.3} s: no fresh RotorCommand for {:.1} ms; rotors {}",
            ms(silent_ns),
            if zero {
                "stopped (--failsafe zero)"
            } else {
                "held at the last command (--failsafe hold)"
            }
        ),
        LoopEvent::FailsafeLeft {
            sim_time,
            lasted_ns,
        } => tracing::warn!(
            "{role}: failsafe left at t = {sim_time:.3} s: fresh commands again after {:.1} ms",
            ms(lasted_ns)
        ),
        LoopEvent::PeerLost {
            peer,
            silent_ns,
            last_step,
        } => tracing::error!(
            "{role}: no message from the {peer} for {:.1} ms (last plant step {last_step}): it has stalled or died",
            ms(silent_ns)
        ),
        LoopEvent::PeerBack { peer, silent_ns } => {
            tracing::warn!(
                "{role}: the {peer} is back after {:.1} ms of silence",
                ms(silent_ns)
            )
        }
        LoopEvent::PeerRestarted { peer } => {
            tracing::warn!("{role}: a new {peer} session (the {peer} was restarted)")
        }
        LoopEvent::Rejected { what, why, total } => {
            if total <= REJECT_LOG_FIRST || total % REJECT_LOG_EVERY == 0 {
                tracing::warn!("{role}: {what} refused ({why}); {total} refused so far");
            }
        }
        LoopEvent::Stale { what, total } => {
            if total <= REJECT_LOG_FIRST || total % REJECT_LOG_EVERY == 0 {
                tracing::warn!("{role}: stale {what} ignored; {total} so far");
            }
        }
        LoopEvent::Status {
            steps,
            overruns,
            failsafe_entries,
        } => match failsafe_entries {
            Some(f) => tracing::info!(
                "{role}: status: steps={steps} overruns={overruns} failsafe_entries={f}"
            ),
            None => tracing::info!("{role}: status: steps={steps} overruns={overruns}"),
        },
    }
}
