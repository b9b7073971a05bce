//! The floor the framework is measured against, in the same run: the raw iceoryx2 round trip
//! of the same payloads with no work, and a bare timer loop (what cyclictest measures).

use std::time::Duration;

use hdrhistogram::Histogram;
use hil_common::clock::monotonic_ns;
use hil_common::histogram::LatencyHistogram;
use hil_common::ipc::{Inbox, IpcOptions, Outbox, leave_domain, open_node};
use hil_common::messages::{RotorCommand, State};
use hil_common::pacer::{Pacer, PacerConfig, WaitStrategy};
use hil_common::rt::{self, RtRequest};

use crate::BenchError;

/// Round trips not recorded while the caches and the connection warm up.
const WARM_UP: u64 = 1_000;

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

/// Ping (a State) from `cpus.0` and pong (a RotorCommand) from `cpus.1`, busy-polling both
/// ways, `n` round trips; the round-trip times in ns. Both ends run on threads of their own, so
/// that the caller's CPU affinity (which the cases' processes inherit) is left alone.
pub fn iceoryx2_round_trip(
    ipc: &IpcOptions,
    cpus: (usize, usize),
    n: u64,
) -> Result<Histogram<u64>, BenchError> {
    let ipc = ipc.clone();
    std::thread::spawn(move || ping_pong(&ipc, cpus, n))
        .join()
        .map_err(|_| BenchError::Floor("the ping thread panicked".into()))?
}

fn ping_pong(ipc: &IpcOptions, cpus: (usize, usize), n: u64) -> Result<Histogram<u64>, BenchError> {
    let config = ipc.config().map_err(floor_err)?;
    let (ping, pong) = ("hil/bench-floor/ping", "hil/bench-floor/pong");
    let (ping_ev, pong_ev) = ("hil/bench-floor/ping/event", "hil/bench-floor/pong/event");
    let cfg = config.clone();
    let echo = std::thread::spawn(move || -> Result<(), String> {
        pin(cpus.1);
        let node = open_node("hil-bench-pong", &cfg).map_err(|e| e.to_string())?;
        let inbox: Inbox<State> = Inbox::open(&node, ping, ping_ev).map_err(|e| e.to_string())?;
        let out: Outbox<RotorCommand> =
            Outbox::open(&node, pong, pong_ev).map_err(|e| e.to_string())?;
        let mut answered = 0;
        let deadline = monotonic_ns() + 120_000_000_000;
        while answered < n + WARM_UP && monotonic_ns() < deadline {
            if let Some(s) = inbox.receive().map_err(|e| e.to_string())? {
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
                answered += 1;
            } else {
                std::hint::spin_loop();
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
    let mut h = LatencyHistogram::new();
    for i in 0..n + WARM_UP {
        let t0 = monotonic_ns();
        out.send(state(i)).map_err(floor_err)?;
        // Lost, not late: a loaded machine can hold a spinning thread off its core for a while.
        let give_up = t0 + 10_000_000_000;
        loop {
            match inbox.receive().map_err(floor_err)? {
                Some(c) if c.state_seq == i => break,
                Some(_) => {}
                None if monotonic_ns() > give_up => {
                    return Err(BenchError::Floor(format!("round trip {i} never came back")));
                }
                None => std::hint::spin_loop(),
            }
        }
        if i >= WARM_UP {
            h.record(monotonic_ns() - t0);
        }
    }
    echo.join()
        .map_err(|_| BenchError::Floor("the echo thread panicked".into()))?
        .map_err(BenchError::Floor)?;
    drop(inbox);
    drop(out);
    drop(node);
    leave_domain(&config);
    Ok(h.inner().clone())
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
