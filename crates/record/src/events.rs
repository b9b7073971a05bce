//! Events: what happened in a loop (failsafe entered, a peer lost, a sample refused, a status
//! every 100 ms), as data.
//!
//! The loop stamps each event with CLOCK_MONOTONIC and pushes it into a wait-free ring
//! ([`EventSink::emit`]); a thread of its own ([`spawn_logger`]) turns it into
//!
//! * a structured record, one JSON object per line ([`EventRecord`]), written to the events
//!   output of the process (`--events PATH`, or the descriptor a supervisor passes through the
//!   `HIL_EVENTS` environment variable): this is what tools read (`hil run`, `hil soak`,
//!   `hil bench`, a test), never the human log;
//! * a human log line, for people: at most one line per kind of event per second, saying how
//!   many of that kind came since the line before.
//!
//! The loop itself never formats, allocates or logs.
//!
//! ```
//! use hil_record::events::{EventKind, EventRecord};
//!
//! let line = r#"{"t_ns":5,"role":"plant","pid":7,"event":"failsafe_entered","sim_time":1.5,"silent_ns":60000000,"zero":false}"#;
//! let r: EventRecord = serde_json::from_str(line).unwrap();
//! assert!(matches!(r.kind, EventKind::FailsafeEntered { zero: false, .. }));
//! assert_eq!(r.kind.name(), "failsafe_entered");
//! ```

use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::io::{self, BufWriter, Write};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::SyncSender;
use std::sync::{Arc, Mutex, OnceLock};
use std::thread::JoinHandle;
use std::time::Duration;

use serde::{Deserialize, Serialize};

use hil_link::messages::BadSample;
use hil_loop::clock::monotonic_ns;

/// The environment variable a supervisor sets to the path its child writes events to.
pub const EVENTS_ENV: &str = "HIL_EVENTS";

/// A status event comes this often (ns) from every real-time loop.
pub const STATUS_EVERY_NS: u64 = 100_000_000;

/// A loop's figures so far, sent every [`STATUS_EVERY_NS`]: a process killed with no report
/// still leaves them, at most 100 ms old.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Status {
    /// Simulated time of the loop's newest step (s).
    pub sim_time: f64,
    /// Loop iterations (plant: steps; controller: commands sent; bridge: states published).
    pub steps: u64,
    /// Missed ticks.
    pub overruns: u64,
    /// Ticks that missed their sample (held by the zero-order hold): the plant's commands, the
    /// controller's States.
    pub late: u64,
    /// The longest time without a fresh sample (ns).
    pub longest_gap_ns: u64,
    pub stale: u64,
    pub rejected: u64,
    /// Whether the process is in its failsafe now (plant, bridge), or has lost its peer.
    pub failsafe: bool,
    pub failsafe_entries: u64,
    /// Fresh commands applied to the body (plant, vehicle, bridge: forwarded armed).
    pub commands_applied: u64,
    /// ‖p − p_ref‖ now (m), where the process integrates or sees the body.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub position_error_m: Option<f64>,
    /// Height of the body now (m).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub z_m: Option<f64>,
}

/// Something that happened, raised inside a loop (`Copy`, so the ring needs no allocation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LoopEvent {
    /// The peer appeared on the topics (its publisher is there): the loop starts.
    PeerFound {
        peer: &'static str,
    },
    /// The first fresh command came: the plant (or the bridge) flies on it.
    Armed {
        sim_time: f64,
    },
    /// The flight controller stopped every motor after it had armed (the vehicle behind
    /// Betaflight): the body falls.
    Disarmed {
        sim_time: f64,
    },
    /// No fresh command for `silent_ns`: the plant applies its failsafe (the bridge: motors off).
    FailsafeEntered {
        sim_time: f64,
        silent_ns: u64,
        zero: bool,
    },
    FailsafeLeft {
        sim_time: f64,
        lasted_ns: u64,
    },
    /// The peer (`plant`, `controller`, `vehicle`) has been silent for `silent_ns`.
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
    /// The bridge armed again after a failsafe.
    Rearmed {
        fresh_commands: u32,
    },
    /// A sample from another process was refused.
    Rejected {
        what: &'static str,
        why: BadSample,
        total: u64,
    },
    /// A sample that answers nothing awaited, repeats an older one, or is too old.
    Stale {
        what: &'static str,
        total: u64,
    },
    Status(Status),
}

/// What a line of the events output says: [`EventRecord::kind`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum EventKind {
    PeerFound {
        peer: String,
    },
    Armed {
        sim_time: f64,
    },
    Disarmed {
        sim_time: f64,
    },
    FailsafeEntered {
        sim_time: f64,
        silent_ns: u64,
        zero: bool,
    },
    FailsafeLeft {
        sim_time: f64,
        lasted_ns: u64,
    },
    PeerLost {
        peer: String,
        silent_ns: u64,
        last_step: u64,
    },
    PeerBack {
        peer: String,
        silent_ns: u64,
    },
    PeerRestarted {
        peer: String,
    },
    Rearmed {
        fresh_commands: u32,
    },
    Rejected {
        what: String,
        why: String,
        total: u64,
    },
    Stale {
        what: String,
        total: u64,
    },
    Status(Status),
    /// The process's last record: how its run ended (`completed`, `end-of-run`, `signal`,
    /// `diverged`, `error`, ...), and the error if it failed.
    Ended {
        how: String,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        error: Option<String>,
    },
}

impl EventKind {
    /// The `event` field of the record.
    pub fn name(&self) -> &'static str {
        match self {
            EventKind::PeerFound { .. } => "peer_found",
            EventKind::Armed { .. } => "armed",
            EventKind::Disarmed { .. } => "disarmed",
            EventKind::FailsafeEntered { .. } => "failsafe_entered",
            EventKind::FailsafeLeft { .. } => "failsafe_left",
            EventKind::PeerLost { .. } => "peer_lost",
            EventKind::PeerBack { .. } => "peer_back",
            EventKind::PeerRestarted { .. } => "peer_restarted",
            EventKind::Rearmed { .. } => "rearmed",
            EventKind::Rejected { .. } => "rejected",
            EventKind::Stale { .. } => "stale",
            EventKind::Status(_) => "status",
            EventKind::Ended { .. } => "ended",
        }
    }
}

impl From<LoopEvent> for EventKind {
    fn from(e: LoopEvent) -> Self {
        match e {
            LoopEvent::PeerFound { peer } => EventKind::PeerFound { peer: peer.into() },
            LoopEvent::Armed { sim_time } => EventKind::Armed { sim_time },
            LoopEvent::Disarmed { sim_time } => EventKind::Disarmed { sim_time },
            LoopEvent::FailsafeEntered {
                sim_time,
                silent_ns,
                zero,
            } => EventKind::FailsafeEntered {
                sim_time,
                silent_ns,
                zero,
            },
            LoopEvent::FailsafeLeft {
                sim_time,
                lasted_ns,
            } => EventKind::FailsafeLeft {
                sim_time,
                lasted_ns,
            },
            LoopEvent::PeerLost {
                peer,
                silent_ns,
                last_step,
            } => EventKind::PeerLost {
                peer: peer.into(),
                silent_ns,
                last_step,
            },
            LoopEvent::PeerBack { peer, silent_ns } => EventKind::PeerBack {
                peer: peer.into(),
                silent_ns,
            },
            LoopEvent::PeerRestarted { peer } => EventKind::PeerRestarted { peer: peer.into() },
            LoopEvent::Rearmed { fresh_commands } => EventKind::Rearmed { fresh_commands },
            LoopEvent::Rejected { what, why, total } => EventKind::Rejected {
                what: what.into(),
                why: why.to_string(),
                total,
            },
            LoopEvent::Stale { what, total } => EventKind::Stale {
                what: what.into(),
                total,
            },
            LoopEvent::Status(s) => EventKind::Status(s),
        }
    }
}

/// One line of the events output.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EventRecord {
    /// CLOCK_MONOTONIC when it happened (ns): one clock for every process of a host.
    pub t_ns: u64,
    /// `plant`, `controller`, `bridge`, `vehicle`.
    pub role: String,
    pub pid: u32,
    #[serde(flatten)]
    pub kind: EventKind,
}

/// The process's events output: a file, a pipe a supervisor passed, or nothing.
struct Output {
    role: &'static str,
    file: Mutex<Option<BufWriter<File>>>,
}

static OUTPUT: OnceLock<Output> = OnceLock::new();

/// Opens the events output of this process, once, at its start: `path`, else the path in
/// [`EVENTS_ENV`], else none (events then only reach the human log).
pub fn init_output(role: &'static str, path: Option<&Path>) -> io::Result<()> {
    let from_env = std::env::var_os(EVENTS_ENV).filter(|p| !p.is_empty());
    let path = path.map(Path::to_path_buf).or(from_env.map(Into::into));
    let file = match path {
        Some(p) => Some(BufWriter::new(
            OpenOptions::new()
                .create(true)
                .append(true)
                .open(&p)
                .map_err(|e| io::Error::new(e.kind(), format!("{}: {e}", p.display())))?,
        )),
        None => None,
    };
    let _ = OUTPUT.set(Output {
        role,
        file: Mutex::new(file),
    });
    Ok(())
}

/// Where the records also go, beside the events output: the recording of the process (its MCAP
/// file and live view), when it has one ([`set_tap`]).
static TAP: Mutex<Option<SyncSender<EventRecord>>> = Mutex::new(None);

/// Sends every record from now on also to `tap` (`None`: no longer); a record the tap has no
/// room for is not waited for.
pub fn set_tap(tap: Option<SyncSender<EventRecord>>) {
    if let Ok(mut t) = TAP.lock() {
        *t = tap;
    }
}

/// The role of this process's events (`plant`, `controller`, ...), once its output is open.
pub fn role() -> &'static str {
    OUTPUT.get().map_or("", |o| o.role)
}

/// Writes one record now, from any thread but a loop's (it locks and does I/O).
pub fn record_at(t_ns: u64, kind: EventKind) {
    let tap = TAP.lock().ok().and_then(|t| t.clone());
    let out = OUTPUT.get();
    let rec = EventRecord {
        t_ns,
        role: role().into(),
        pid: std::process::id(),
        kind,
    };
    if let Some(tap) = tap {
        let _ = tap.try_send(rec.clone());
    }
    let Some(out) = out else { return };
    let Ok(mut file) = out.file.lock() else {
        return;
    };
    let Some(f) = file.as_mut() else { return };
    // A reader that went away (a supervisor killed) must not stop the process: the write is
    // best effort.
    if let Ok(line) = serde_json::to_string(&rec) {
        let _ = writeln!(f, "{line}").and_then(|()| f.flush());
    }
}

/// Writes the process's last record: how it ended.
pub fn record_end(how: &str, error: Option<String>) {
    record_at(
        monotonic_ns(),
        EventKind::Ended {
            how: how.into(),
            error,
        },
    );
}

/// Reads the records of an events output (a file written by `--events`): the lines that parse,
/// in order; a line that does not parse (a process killed mid-line) is skipped.
pub fn read_records(text: &str) -> Vec<EventRecord> {
    text.lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect()
}

/// The loop's end of the ring.
pub struct EventSink {
    producer: rtrb::Producer<(u64, LoopEvent)>,
    dropped: u64,
}

impl EventSink {
    /// Stamps `e` and queues it for the logger; when the ring is full the event is counted, not
    /// blocked on.
    #[inline]
    pub fn emit(&mut self, e: LoopEvent) {
        if self.producer.push((monotonic_ns(), e)).is_err() {
            self.dropped += 1;
        }
    }

    pub fn dropped(&self) -> u64 {
        self.dropped
    }
}

/// The thread that records and logs the events of `role` (`plant`, `controller`, ...).
pub struct EventLogger {
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<BTreeMap<&'static str, u64>>>,
}

/// The human log says at most this often (ns) what happened of one kind.
const LOG_EVERY_NS: u64 = 1_000_000_000;

/// Per kind: when the last line was written, and how many came since.
#[derive(Default)]
struct RateLimit {
    last_line_ns: Option<u64>,
    since: u64,
}

/// A ring of `capacity` events and its logger thread.
pub fn spawn_logger(role: &'static str, capacity: usize) -> (EventSink, EventLogger) {
    let (producer, mut consumer) = rtrb::RingBuffer::<(u64, LoopEvent)>::new(capacity);
    let stop = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&stop);
    let handle = std::thread::Builder::new()
        .name(format!("{role}-events"))
        .spawn(move || {
            let mut counts: BTreeMap<&'static str, u64> = BTreeMap::new();
            let mut limits: BTreeMap<&'static str, RateLimit> = BTreeMap::new();
            loop {
                let stopping = flag.load(Ordering::Acquire);
                while let Ok((t_ns, e)) = consumer.pop() {
                    let kind = EventKind::from(e);
                    let name = kind.name();
                    if name != "status" {
                        *counts.entry(name).or_default() += 1;
                    }
                    log(role, t_ns, &kind, limits.entry(name).or_default());
                    record_at(t_ns, kind);
                }
                if stopping {
                    break;
                }
                std::thread::sleep(Duration::from_millis(10));
            }
            // What was held back by the rate limit is said once, at the end.
            for (name, l) in &limits {
                if l.since > 0 && *name != "status" {
                    tracing::info!("{role}: {} more `{name}` event(s) not logged", l.since);
                }
            }
            counts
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
    /// Logs and records what is left, stops the thread, and returns how many events of each
    /// kind there were (status records aside).
    pub fn finish(mut self) -> BTreeMap<String, u64> {
        self.stop_and_join()
            .into_iter()
            .map(|(k, v)| (k.to_owned(), v))
            .collect()
    }

    fn stop_and_join(&mut self) -> BTreeMap<&'static str, u64> {
        self.stop.store(true, Ordering::Release);
        self.handle
            .take()
            .and_then(|h| h.join().ok())
            .unwrap_or_default()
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

/// The human line of `e`, unless a line of its kind was written less than a second ago.
fn log(role: &str, t_ns: u64, e: &EventKind, limit: &mut RateLimit) {
    if matches!(e, EventKind::Status(_)) {
        // Status is for tools; people see the summary.
        if let EventKind::Status(s) = e {
            tracing::debug!(
                "{role}: status: steps={} overruns={} late={} stale={} failsafe_entries={}",
                s.steps,
                s.overruns,
                s.late,
                s.stale,
                s.failsafe_entries
            );
        }
        return;
    }
    if limit
        .last_line_ns
        .is_some_and(|last| t_ns.saturating_sub(last) < LOG_EVERY_NS)
    {
        limit.since += 1;
        return;
    }
    let more = match std::mem::take(&mut limit.since) {
        0 => String::new(),
        n => format!(" ({n} more like it in the last second, not logged)"),
    };
    limit.last_line_ns = Some(t_ns);
    match e {
        EventKind::PeerFound { peer } => tracing::info!("{role}: the {peer} is there{more}"),
        EventKind::Armed { sim_time } => {
            tracing::info!("{role}: armed by the first command at t = {sim_time:.3} s{more}")
        }
        EventKind::Disarmed { sim_time } => {
            tracing::info!("{role}: disarmed at t = {sim_time:.3} s: every motor stopped{more}")
        }
        EventKind::FailsafeEntered {
            sim_time,
            silent_ns,
            zero,
        } => tracing::warn!(
            "{role}: FAILSAFE entered at t = {sim_time:.3} s: no fresh RotorCommand for {:.1} ms; \
             rotors {}{more}",
            ms(*silent_ns),
            if *zero {
                "stopped"
            } else {
                "held at the last command"
            }
        ),
        EventKind::FailsafeLeft {
            sim_time,
            lasted_ns,
        } => tracing::info!(
            "{role}: failsafe left at t = {sim_time:.3} s: fresh commands again after {:.1} ms{more}",
            ms(*lasted_ns)
        ),
        EventKind::PeerLost {
            peer,
            silent_ns,
            last_step,
        } => tracing::warn!(
            "{role}: the {peer} is lost: nothing from it for {:.1} ms (last plant step \
             {last_step}){more}",
            ms(*silent_ns)
        ),
        EventKind::PeerBack { peer, silent_ns } => tracing::info!(
            "{role}: the {peer} is back after {:.1} ms of silence{more}",
            ms(*silent_ns)
        ),
        EventKind::PeerRestarted { peer } => {
            tracing::info!("{role}: a new {peer} session (the {peer} was restarted){more}")
        }
        EventKind::Rearmed { fresh_commands } => {
            tracing::info!("{role}: re-armed after {fresh_commands} fresh commands{more}")
        }
        EventKind::Rejected { what, why, total } => {
            tracing::warn!("{role}: {what} refused ({why}); {total} refused so far{more}")
        }
        EventKind::Stale { what, total } => {
            tracing::warn!("{role}: stale {what} ignored; {total} so far{more}")
        }
        EventKind::Status(_) => {}
        EventKind::Ended { how, error } => match error {
            Some(e) => tracing::error!("{role}: ended ({how}): {e}"),
            None => tracing::info!("{role}: ended ({how})"),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_loop_event_becomes_a_record_that_reads_back_the_same() {
        let events = [
            LoopEvent::PeerFound { peer: "plant" },
            LoopEvent::Armed { sim_time: 0.0 },
            LoopEvent::Disarmed { sim_time: 0.5 },
            LoopEvent::FailsafeEntered {
                sim_time: 1.0,
                silent_ns: 2,
                zero: true,
            },
            LoopEvent::FailsafeLeft {
                sim_time: 1.5,
                lasted_ns: 3,
            },
            LoopEvent::PeerLost {
                peer: "plant",
                silent_ns: 4,
                last_step: 5,
            },
            LoopEvent::PeerBack {
                peer: "plant",
                silent_ns: 6,
            },
            LoopEvent::PeerRestarted { peer: "controller" },
            LoopEvent::Rearmed { fresh_commands: 3 },
            LoopEvent::Rejected {
                what: "State",
                why: BadSample::NotFinite("z"),
                total: 1,
            },
            LoopEvent::Stale {
                what: "RotorCommand",
                total: 2,
            },
            LoopEvent::Status(Status {
                steps: 10,
                position_error_m: Some(0.25),
                ..Status::default()
            }),
        ];
        for e in events {
            let rec = EventRecord {
                t_ns: 1,
                role: "plant".into(),
                pid: 2,
                kind: e.into(),
            };
            let line = serde_json::to_string(&rec).unwrap();
            assert!(
                line.contains(&format!("\"event\":\"{}\"", rec.kind.name())),
                "{line}"
            );
            let back: EventRecord = serde_json::from_str(&line).unwrap();
            assert_eq!(back, rec);
        }
        let end = EventKind::Ended {
            how: "error".into(),
            error: Some("boom".into()),
        };
        let line = serde_json::to_string(&end).unwrap();
        assert_eq!(line, r#"{"event":"ended","how":"error","error":"boom"}"#);
    }

    #[test]
    fn the_human_log_says_one_line_per_kind_per_second_and_counts_the_rest() {
        let mut l = RateLimit::default();
        let e = EventKind::Stale {
            what: "State".into(),
            total: 1,
        };
        log("t", 0, &e, &mut l);
        assert_eq!((l.last_line_ns, l.since), (Some(0), 0));
        for k in 1..=5 {
            log("t", k * 100_000_000, &e, &mut l);
        }
        assert_eq!((l.last_line_ns, l.since), (Some(0), 5));
        log("t", 1_000_000_001, &e, &mut l);
        assert_eq!((l.last_line_ns, l.since), (Some(1_000_000_001), 0));
    }

    #[test]
    fn lines_that_do_not_parse_are_skipped_when_reading_records() {
        let text = "{\"t_ns\":1,\"role\":\"plant\",\"pid\":3,\"event\":\"armed\",\"sim_time\":0.0}\n{\"t_ns\":2,\"ro";
        let r = read_records(text);
        assert_eq!(r.len(), 1);
        assert_eq!(r[0].kind, EventKind::Armed { sim_time: 0.0 });
    }
}
