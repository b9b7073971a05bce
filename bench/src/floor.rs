//! The floor the framework is measured against, in the same run: the raw iceoryx2 round trip
//! of the same payloads with no work, and a bare timer loop (what cyclictest measures).

use std::time::Duration;

use hdrhistogram::Histogram;
use hil_link::ipc::{Inbox, IpcOptions, Outbox, leave_domain, open_node};
use hil_link::messages::{RotorCommand, State};
use hil_link::waiting::HYBRID_POLL_NS;
use hil_loop::clock::monotonic_ns;
use hil_loop::clock::sleep_until_ns;
use hil_loop::histogram::LatencyHistogram;
use hil_loop::pacer::{DEFAULT_SPIN_MARGIN_NS, Pacer, PacerConfig, WaitStrategy};
use hil_loop::rt::{self, RtRequest};

use crate::error::BenchError;

/// Round trips not recorded while the caches and the connection warm up.
const WARM_UP: u64 = 1_000;
/// The same for a paced floor (a tenth of a second at 1 kHz).
const PACED_WARM_UP: u64 = 100;

fn state(seq: u64) -> State {
    State {
        seq,
        session: 0,
        step: seq,
        sim_time: 0.0,
        publish_ns: monotonic_ns(),
        flags: 0,
        _reserved: 0,
        x: [0.0; 12],
        omega: [0.0; 4],
    }
}

fn pin(cpu: usize) {
    let req = RtRequest {
        cpu: Some(cpu),
        ..RtRequest::default()
    };
    let _ = rt::apply(&req);
}

fn floor_err(e: impl std::fmt::Display) -> BenchError {
    BenchError::Floor(e.to_string())
}

/// How a paced floor runs: at the case's rate, idling as the case's wait strategy idles.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pace {
    pub period_ns: u64,
    pub wait: WaitStrategy,
    pub round_trips: u64,
}

/// What a floor measured: the round-trip times (ns) and, flat out, how many per second.
pub struct RoundTrips {
    pub hist: Histogram<u64>,
    /// Round trips per second over the recorded ones (flat out: back to back).
    pub per_s: f64,
}

/// Ping (a State) from `cpus.0` and pong (a RotorCommand) from `cpus.1`, busy-polling both
/// ways, `n` round trips back to back. Both ends run on threads of their own, so that the
/// caller's CPU affinity (which the cases' processes inherit) is left alone.
pub fn iceoryx2_round_trip(
    ipc: &IpcOptions,
    cpus: (usize, usize),
    n: u64,
) -> Result<RoundTrips, BenchError> {
    on_thread(ipc, cpus, n, None)
}

/// The same round trip paced as a triggered case is: the ping sends on its `k·T` grid (the
/// plant's [`Pacer`] with the case's wait) and waits for the pong as the plant waits for its
/// answer; the pong idles between pings as the controller does (`spin` polls, `sleep` sleeps on
/// the event, `hybrid` sleeps on the clock until just before the ping is due, then polls: it
/// knows the grid exactly, the best a controller's estimate of it can do). What is left of a
/// case's latency above this is the loops' own.
pub fn iceoryx2_paced_round_trip(
    ipc: &IpcOptions,
    cpus: (usize, usize),
    pace: Pace,
) -> Result<Histogram<u64>, BenchError> {
    on_thread(ipc, cpus, pace.round_trips, Some(pace)).map(|r| r.hist)
}

fn on_thread(
    ipc: &IpcOptions,
    cpus: (usize, usize),
    n: u64,
    pace: Option<Pace>,
) -> Result<RoundTrips, BenchError> {
    let ipc = ipc.clone();
    std::thread::spawn(move || ping_pong(&ipc, cpus, n, pace))
        .join()
        .map_err(|_| BenchError::Floor("the ping thread panicked".into()))?
}

/// Polls `inbox` for a message `wanted` accepts, as `wait` waits: `spin` polls, `hybrid` polls
/// for [`HYBRID_POLL_NS`] and then sleeps on the event, `sleep` sleeps on the event; gives up at
/// `give_up` (ns).
fn take<T: Copy + std::fmt::Debug + iceoryx2::prelude::ZeroCopySend>(
    inbox: &Inbox<T>,
    wait: WaitStrategy,
    give_up: u64,
    wanted: impl Fn(&T) -> bool,
) -> Result<Option<T>, String> {
    let start = monotonic_ns();
    loop {
        while let Some(m) = inbox.receive().map_err(|e| e.to_string())? {
            if wanted(&m) {
                return Ok(Some(m));
            }
        }
        let now = monotonic_ns();
        if now > give_up {
            return Ok(None);
        }
        let sleep = match wait {
            WaitStrategy::Spin => false,
            WaitStrategy::Hybrid => now - start >= HYBRID_POLL_NS,
            WaitStrategy::Sleep => true,
        };
        if sleep {
            inbox
                .wait(Duration::from_millis(10))
                .map_err(|e| e.to_string())?;
        } else {
            std::hint::spin_loop();
        }
    }
}

fn ping_pong(
    ipc: &IpcOptions,
    cpus: (usize, usize),
    n: u64,
    pace: Option<Pace>,
) -> Result<RoundTrips, BenchError> {
    let config = ipc.config().map_err(floor_err)?;
    let (ping, pong) = ("hil/bench-floor/ping", "hil/bench-floor/pong");
    let (ping_ev, pong_ev) = ("hil/bench-floor/ping/event", "hil/bench-floor/pong/event");
    let warm_up = if pace.is_some() {
        PACED_WARM_UP
    } else {
        WARM_UP
    };
    // The ping's grid, for a hybrid pong: tick 0 (ns), once the ping has started it.
    let grid = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
    let wait = pace.map_or(WaitStrategy::Spin, |p| p.wait);
    let notify = wait != WaitStrategy::Spin;
    let cfg = config.clone();
    let echo_grid = grid.clone();
    let echo = std::thread::spawn(move || -> Result<(), String> {
        pin(cpus.1);
        let node = open_node("hil-bench-pong", &cfg).map_err(|e| e.to_string())?;
        let inbox: Inbox<State> = Inbox::open(&node, ping, ping_ev).map_err(|e| e.to_string())?;
        let out: Outbox<RotorCommand> =
            Outbox::open(&node, pong, pong_ev).map_err(|e| e.to_string())?;
        let deadline = monotonic_ns() + 120_000_000_000;
        for i in 0..n + warm_up {
            if let Some(p) = pace.filter(|p| p.wait == WaitStrategy::Hybrid) {
                let t0 = echo_grid.load(std::sync::atomic::Ordering::Acquire);
                if t0 != 0 {
                    let due = t0 + i * p.period_ns;
                    sleep_until_ns(due.saturating_sub(DEFAULT_SPIN_MARGIN_NS));
                }
            }
            // Hybrid polls from its wake-up (the ping is due), the others as they wait.
            let how = match wait {
                WaitStrategy::Hybrid => WaitStrategy::Spin,
                w => w,
            };
            let Some(s) = take(&inbox, how, deadline, |_| true)? else {
                return Err(format!("ping {i} never came"));
            };
            out.send(RotorCommand {
                seq: s.seq,
                session: 0,
                sim_time: 0.0,
                publish_ns: 0,
                flags: 0,
                _reserved: 0,
                omega: [0.0; 4],
                state_seq: s.seq,
                state_session: 0,
                state_publish_ns: s.publish_ns,
                compute_ns: 0,
            })
            .map_err(|e| e.to_string())?;
            if notify {
                out.notify().map_err(|e| e.to_string())?;
            }
        }
        Ok(())
    });
    pin(cpus.0);
    let node = open_node("hil-bench-ping", &config).map_err(floor_err)?;
    let out: Outbox<State> = Outbox::open(&node, ping, ping_ev).map_err(floor_err)?;
    let inbox: Inbox<RotorCommand> = Inbox::open(&node, pong, pong_ev).map_err(floor_err)?;
    // The echo must be subscribed before the first ping, or the ping is lost.
    let start = monotonic_ns();
    while out.readers() == 0 || inbox.writers() == 0 {
        if monotonic_ns() - start > 10_000_000_000 {
            return Err(BenchError::Floor("the echo thread never connected".into()));
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let mut pacer = match pace {
        Some(p) => Some(Pacer::new(PacerConfig::new(p.period_ns, p.wait)).map_err(floor_err)?),
        None => None,
    };
    if let Some(p) = &mut pacer {
        p.start();
        grid.store(p.start_ns(), std::sync::atomic::Ordering::Release);
    }
    let mut h = LatencyHistogram::new();
    let mut measured_from = monotonic_ns();
    for i in 0..n + warm_up {
        if let Some(p) = &mut pacer {
            p.wait();
        }
        if i == warm_up {
            measured_from = monotonic_ns();
        }
        let t0 = monotonic_ns();
        out.send(state(i)).map_err(floor_err)?;
        if notify {
            out.notify().map_err(floor_err)?;
        }
        // Lost, not late: a loaded machine can hold a spinning thread off its core for a while.
        let got = take(&inbox, wait, t0 + 10_000_000_000, |c| c.state_seq == i)
            .map_err(BenchError::Floor)?;
        if got.is_none() {
            return Err(BenchError::Floor(format!("round trip {i} never came back")));
        }
        if i >= warm_up {
            h.record(monotonic_ns() - t0);
        }
        if let Some(p) = &mut pacer {
            p.finish_step();
        }
    }
    let elapsed = monotonic_ns() - measured_from;
    echo.join()
        .map_err(|_| BenchError::Floor("the echo thread panicked".into()))?
        .map_err(BenchError::Floor)?;
    drop(inbox);
    drop(out);
    drop(node);
    leave_domain(&config);
    Ok(RoundTrips {
        hist: h.inner().clone(),
        per_s: n as f64 / (elapsed.max(1) as f64 / 1e9),
    })
}

/// A bare loop on `cpu` sleeping to absolute deadlines at `rate_hz` for `duration_s`, with
/// SCHED_FIFO at `rt_priority` if given: its wake-up lateness in ns.
pub fn timer_loop(
    cpu: usize,
    rate_hz: f64,
    duration_s: f64,
    rt_priority: Option<i32>,
) -> Histogram<u64> {
    let empty = || LatencyHistogram::new().inner().clone();
    let handle = std::thread::spawn(move || {
        let req = RtRequest {
            cpu: Some(cpu),
            rt_priority,
            timer_slack_ns: Some(1),
            wait: WaitStrategy::Sleep,
            ..RtRequest::default()
        };
        let _grant = rt::apply(&req).ok();
        let period = (1e9 / rate_hz).round() as u64;
        let Ok(mut pacer) = Pacer::new(PacerConfig::new(period, WaitStrategy::Sleep)) else {
            return None;
        };
        let ticks = (duration_s * rate_hz) as u64;
        pacer.start();
        for _ in 0..ticks {
            pacer.wait();
            pacer.finish_step();
        }
        Some(pacer.stats().wake_late.inner().clone())
    });
    handle.join().ok().flatten().unwrap_or_else(empty)
}

/// The key of a paced floor: `RATE/WAIT`, the rate in Hz as written (`1000/hybrid`).
pub fn paced_key(rate_hz: f64, wait: &str) -> String {
    format!("{rate_hz}/{wait}")
}
