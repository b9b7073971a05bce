//! The controller process: any [`Controller`] (the paper's laws, or a user's own) stepped on
//! every State the plant publishes, answered with a RotorCommand over iceoryx2.
//!
//! * `lockstep`: answers every requested State, in order; the plant waits for it.
//! * `triggered`: wakes on each State (the plant's event, or polling with `--wait spin`) and
//!   answers the newest requested one at once.
//! * `free`: its own real-time loop at the control rate, answering the newest State.
//!
//! A tick (free) with no new State is *late*: counted, nothing is sent, the plant holds the last
//! command. Only no fresh State for `state_timeout` makes the plant *lost* (never before its
//! first State); a State older than that is stale: counted, not answered. The controller stops
//! on the plant's end of run, once it has answered a State at or past its own `--duration`, on a
//! signal, or with an error when the plant stays silent longer than `peer_timeout`.

use std::time::Duration;

use hil_common::alloc_count;
use hil_common::clock::monotonic_ns;
use hil_common::events::{EventSink, LoopEvent, STATUS_EVERY_NS, Status, spawn_logger};
use hil_common::flight_channels::StepFigures;
use hil_common::freshness::Freshness;
use hil_common::histogram::LatencyHistogram;
use hil_common::ipc::{IpcError, IpcOptions, join_domain};
use hil_common::link::{IpcLink, Link, LinkError, SocketLink, Transport};
use hil_common::log_writer::{LogOptions, RowSink, spawn_for};
use hil_common::messages::{BadSample, RotorCommand, State as StateMsg, flags, new_session};
use hil_common::pacer::DEFAULT_SPIN_MARGIN_NS;
use hil_common::pacer::{Pacer, PacerConfig, PacerError, WaitStrategy};
use hil_common::recording::Recording;
use hil_common::report::{ProcessFigures, histogram_map};
use hil_common::rt::{self, RtError, RtRequest};
use hil_common::runlog::{RunLogError, RunRow};
use hil_common::shutdown::Shutdown;
use hil_common::sync::SyncMode;
use hil_common::timing::Timing;
use hil_common::topics::Topics;
use hil_common::waiting::{Schedule, Waited, wait_for_due};
use thiserror::Error;

use crate::Controller;

/// Everything the controller process is run with.
#[derive(Debug, Clone)]
pub struct ControllerNodeOptions {
    pub topics: Topics,
    pub ipc: IpcOptions,
    /// iceoryx2 (the framework), or a socket baseline.
    pub transport: Transport,
    pub sync: SyncMode,
    pub wait: WaitStrategy,
    pub rt: RtRequest,
    pub timing: Timing,
    /// No fresh State for this long: the plant is lost; a State older than this is stale (free
    /// and triggered).
    pub state_timeout: Duration,
    /// How long to wait for the plant to appear, and the longest silence tolerated after.
    pub peer_timeout: Duration,
    /// Put every histogram whole into the report (for `hil bench`).
    pub export_histograms: bool,
    /// The controller's own run log: each State as it was received, and the command sent.
    pub log: Option<LogOptions>,
    /// The MCAP file and the live view, opened by the caller before the flight.
    pub recording: Option<Recording>,
}

#[derive(Debug, Error)]
pub enum ControllerNodeError {
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error(transparent)]
    Link(#[from] LinkError),
    #[error(transparent)]
    Rt(#[from] RtError),
    #[error(transparent)]
    Pacer(#[from] PacerError),
    #[error(transparent)]
    Log(#[from] RunLogError),
    #[error(
        "no plant after {waited:.1} s: nothing publishes on `{topic}` (start `hil plant --run-id \
         {run_id}` with the same --iox2-prefix)"
    )]
    NoPlant {
        waited: f64,
        topic: String,
        run_id: String,
    },
    #[error(
        "the plant has been silent for {silent_s:.1} s (--peer-timeout; last plant step \
         {last_step}): it stalled or died"
    )]
    PlantLost { silent_s: f64, last_step: u64 },
}

impl hil_common::ipc::ContractBreach for ControllerNodeError {
    fn breaks_contract(&self) -> bool {
        match self {
            ControllerNodeError::Ipc(e) => e.breaks_contract(),
            ControllerNodeError::Link(e) => e.breaks_contract(),
            _ => false,
        }
    }
}

/// What the controller reports at the end.
#[derive(Debug, Clone)]
pub struct ControllerReport {
    pub process: ProcessFigures,
    /// Simulated time of the last State answered.
    pub last_sim_time: f64,
    /// Rows written to the controller's log, if it keeps one.
    pub log_rows: Option<u64>,
}

const EVENT_RING: usize = 1024;
/// Rows the log ring holds: seconds of a 1 kHz loop, so the writer may fall far behind.
const LOG_RING_ROWS: usize = 60_000;

#[derive(Debug, Default)]
struct Counters {
    rejected: u64,
    /// The link's refused frames already told as events.
    refused_frames: u64,
    stale: u64,
    dropped: u64,
    plant_session: u64,
    last_state_seq: Option<u64>,
}

impl Counters {
    /// Refuses bad States; follows the plant's session and counts sequence gaps.
    #[inline]
    fn admit(&mut self, s: &StateMsg, events: &mut EventSink) -> bool {
        if s.flags & flags::INVALID != 0 {
            // A bridge saying its vehicle went silent: not a state to control on.
            self.stale += 1;
            events.emit(LoopEvent::Stale {
                what: "State (marked invalid)",
                total: self.stale,
            });
            return false;
        }
        if let Err(why) = s.check() {
            self.rejected += 1;
            events.emit(LoopEvent::Rejected {
                what: "State",
                why,
                total: self.rejected,
            });
            return false;
        }
        if s.session != self.plant_session {
            if self.last_state_seq.is_some() {
                events.emit(LoopEvent::PeerRestarted { peer: "plant" });
            }
            self.plant_session = s.session;
            self.last_state_seq = None;
        }
        if let Some(last) = self.last_state_seq {
            if s.seq <= last {
                // A replay (history on reconnect) or a rogue publisher: not news.
                self.stale += 1;
                events.emit(LoopEvent::Stale {
                    what: "State",
                    total: self.stale,
                });
                return false;
            }
            self.dropped += s.seq - last - 1;
        }
        self.last_state_seq = Some(s.seq);
        true
    }
}

struct Loop<'a, C: Controller, L: Link<RotorCommand, StateMsg>> {
    ctl: &'a mut C,
    opts: &'a ControllerNodeOptions,
    shutdown: &'a Shutdown,
    link: L,
    events: EventSink,
    rows: Option<RowSink>,
    c: Counters,
    session: u64,
    seq: u64,
    compute: LatencyHistogram,
    /// Without a pacer (lockstep, triggered): State published → read, between answers, read →
    /// sent.
    wake_late: LatencyHistogram,
    period: LatencyHistogram,
    step_time: LatencyHistogram,
    last_answer_ns: Option<u64>,
    last_sim_time: f64,
    /// Fresh States: late ticks, gaps, and when the last one was read.
    states: Freshness,
    /// When the loop started waiting for States (the peer timeout before the first one).
    waiting_since_ns: u64,
    last_step: u64,
    lost: bool,
    lost_count: u64,
    next_status_ns: u64,
}

/// Runs the controller process until the plant ends the run, a signal arrives or the plant is
/// lost.
pub fn run<C: Controller>(
    ctl: &mut C,
    opts: &ControllerNodeOptions,
    shutdown: &Shutdown,
) -> Result<ControllerReport, ControllerNodeError> {
    match &opts.transport {
        Transport::Iceoryx2 => {
            // `_domain` outlives the node (moved into the link, dropped in `run_on`).
            let (_domain, node) =
                join_domain("controller", &opts.topics.run_id.to_string(), &opts.ipc)?;
            let t = &opts.topics;
            let link = IpcLink::open(
                node,
                (&t.rotor_cmd(), &t.rotor_cmd_event()),
                (&t.state(), &t.state_event()),
            )?;
            run_on(link, ctl, opts, shutdown)
        }
        Transport::Udp { plant, controller } => {
            run_on(SocketLink::udp(*controller, *plant)?, ctl, opts, shutdown)
        }
        Transport::Uds { plant, controller } => run_on(
            SocketLink::uds(controller.clone(), plant.clone())?,
            ctl,
            opts,
            shutdown,
        ),
        #[cfg(feature = "zenoh")]
        Transport::Zenoh(ends) => {
            let t = &opts.topics;
            let link = hil_common::zenoh_link::ZenohLink::open(
                &ends.for_role("controller"),
                &t.rotor_cmd(),
                &t.state(),
                opts.sync == SyncMode::Lockstep,
            )?;
            run_on(link, ctl, opts, shutdown)
        }
        #[cfg(not(feature = "zenoh"))]
        Transport::Zenoh(_) => Err(LinkError::ZenohNotBuilt.into()),
    }
}

/// The controller process on one link.
fn run_on<C: Controller, L: Link<RotorCommand, StateMsg>>(
    link: L,
    ctl: &mut C,
    opts: &ControllerNodeOptions,
    shutdown: &Shutdown,
) -> Result<ControllerReport, ControllerNodeError> {
    let (events, logger) = spawn_logger("controller", EVENT_RING);
    let (rows, writer) = match spawn_for(opts.log.as_ref(), opts.recording.as_ref(), LOG_RING_ROWS)?
    {
        Some((mut sink, writer)) => {
            // Lockstep has no deadline: wait for the writer rather than lose a row.
            sink.wait_when_full(opts.sync == SyncMode::Lockstep);
            (Some(sink), Some(writer))
        }
        None => (None, None),
    };
    let mut lp = Loop {
        ctl,
        opts,
        shutdown,
        link,
        events,
        rows,
        c: Counters::default(),
        session: new_session(),
        seq: 0,
        compute: LatencyHistogram::new(),
        wake_late: LatencyHistogram::new(),
        period: LatencyHistogram::new(),
        step_time: LatencyHistogram::new(),
        last_answer_ns: None,
        last_sim_time: f64::NAN,
        states: Freshness::new(),
        waiting_since_ns: 0,
        last_step: 0,
        lost: false,
        lost_count: 0,
        next_status_ns: 0,
    };
    let waited = lp.wait_for_plant()?;
    if waited {
        lp.events.emit(LoopEvent::PeerFound { peer: "plant" });
    }
    let grant = rt::apply(&opts.rt)?;
    grant.log();
    let mut pacer = Pacer::new(PacerConfig::new(opts.timing.control_period_ns(), opts.wait))?;
    let switches_before = hil_common::clock::thread_context_switches();
    let outcome = if waited {
        lp.waiting_since_ns = monotonic_ns();
        match opts.sync {
            SyncMode::Free => lp.free(&mut pacer),
            SyncMode::Lockstep | SyncMode::Triggered => lp.on_states(),
        }
    } else {
        Ok(("signal", None))
    };
    let (ended, allocations) = outcome?;
    let events = logger.finish();
    let paced = opts.sync == SyncMode::Free;
    let ps = pacer.stats();
    let (wake, period, step) = if paced {
        (&ps.wake_late, &ps.period, &ps.step)
    } else {
        (&lp.wake_late, &lp.period, &lp.step_time)
    };
    let process = ProcessFigures {
        pid: std::process::id(),
        sync: opts.sync.to_string(),
        wait: opts.wait.to_string(),
        steps: lp.seq,
        overruns: ps.overruns,
        wake_late_ns: wake.summary(),
        period_ns: period.summary(),
        step_ns: step.summary(),
        compute_ns: Some(lp.compute.summary()),
        latency_ns: None,
        controller_compute_ns: None,
        stale_commands: None,
        stale_states: Some(lp.c.stale),
        late_commands: None,
        late_states: Some(lp.states.late()),
        gap_ns: lp.states.gaps().summary(),
        longest_gap_ns: lp.states.longest_gap(monotonic_ns()),
        lost_timeout_ns: opts.state_timeout.as_nanos() as u64,
        peer_lost: Some(lp.lost_count),
        events,
        rejected_samples: lp.c.rejected + lp.link.refused(),
        dropped_samples: lp.c.dropped,
        failsafe_entries: None,
        failsafe_exits: None,
        longest_failsafe_ns: None,
        loop_allocations: allocations.filter(|_| alloc_count::installed()),
        ipc_allocations: allocations
            .filter(|_| alloc_count::installed())
            .map(|_| alloc_count::ipc_allocations()),
        context_switches: {
            let after = hil_common::clock::thread_context_switches();
            (after.0 - switches_before.0, after.1 - switches_before.1)
        },
        dropped_log_rows: lp.events.dropped() + lp.rows.as_ref().map_or(0, RowSink::dropped),
        rt: grant.items.clone(),
        ended: ended.into(),
        transport: lp.link.transport().into(),
        histograms: opts.export_histograms.then(|| {
            histogram_map(&[
                ("compute_ns", &lp.compute),
                ("gap_ns", lp.states.gaps()),
                ("wake_late_ns", wake),
                ("period_ns", period),
                ("step_ns", step),
            ])
        }),
        recording: None,
    };
    let last_sim_time = lp.last_sim_time;
    drop(lp.rows.take());
    drop(lp);
    drop(grant);
    let log_end = writer
        .map(|w| w.finish_all(&process.ended, process.dropped_log_rows))
        .transpose()?;
    let mut process = process;
    process.recording = log_end.as_ref().and_then(|e| e.recording.clone());
    let log_rows = log_end.and_then(|e| e.csv_rows);
    Ok(ControllerReport {
        process,
        last_sim_time,
        log_rows,
    })
}

impl<C: Controller, L: Link<RotorCommand, StateMsg>> Loop<'_, C, L> {
    /// Waits until a plant publishes States; false if a signal came first.
    fn wait_for_plant(&mut self) -> Result<bool, ControllerNodeError> {
        let start = monotonic_ns();
        let mut told = false;
        while !self.link.peer_present() {
            if self.shutdown.requested() {
                return Ok(false);
            }
            let waited = (monotonic_ns() - start) as f64 / 1e9;
            if waited > self.opts.peer_timeout.as_secs_f64() {
                return Err(ControllerNodeError::NoPlant {
                    waited,
                    topic: self.opts.topics.state(),
                    run_id: self.opts.topics.run_id.to_string(),
                });
            }
            if !told {
                tracing::info!(
                    "controller: waiting for the plant on `{}` (up to {:.0} s)",
                    self.opts.topics.state(),
                    self.opts.peer_timeout.as_secs_f64()
                );
                told = true;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        Ok(true)
    }

    /// Computes and sends the command answering `s`, read at `read_ns`.
    #[inline]
    fn answer(&mut self, s: &StateMsg, read_ns: u64) -> Result<(), ControllerNodeError> {
        let cmd = self.ctl.step(s.sim_time, &s.x, &s.omega);
        let written_ns = monotonic_ns();
        let compute_ns = written_ns - read_ns;
        // For the recording: the State's flags and rotor speeds, and this step's figures.
        if let Some(rows) = &mut self.rows {
            let figures = StepFigures {
                wake_late_ns: None,
                latency_ns: Some(read_ns.saturating_sub(s.publish_ns)),
                compute_ns: Some(compute_ns),
                overruns: None,
                late: self.states.late(),
            };
            rows.note(s.flags, Some(s.omega), figures);
        }
        let mut f = 0;
        if cmd.saturated {
            f |= flags::SATURATED;
        }
        self.link.send(RotorCommand {
            seq: self.seq,
            session: self.session,
            sim_time: s.sim_time,
            publish_ns: written_ns,
            flags: f,
            _reserved: 0,
            omega: cmd.omega,
            state_seq: s.seq,
            state_session: s.session,
            state_publish_ns: s.publish_ns,
            compute_ns,
        })?;
        // Lockstep and triggered plants wait for the answer (sleeping, unless both spin); a free
        // plant reads it on its own clock.
        if self.opts.sync != SyncMode::Free && self.opts.wait != WaitStrategy::Spin {
            self.link.wake_peer()?;
        }
        if let Some(rows) = &mut self.rows {
            let reference = self
                .ctl
                .reference(s.sim_time)
                .map_or([f64::NAN; 4], |r| [r.p[0], r.p[1], r.p[2], r.psi]);
            rows.push(
                self.seq,
                RunRow {
                    t: s.sim_time,
                    state: s.x,
                    reference,
                    u: cmd.requested,
                    w: cmd.omega,
                },
            );
        }
        self.seq += 1;
        self.compute.record(compute_ns);
        self.last_sim_time = s.sim_time;
        Ok(())
    }

    /// A fresh State from the plant, read at `now`.
    #[inline]
    fn heard_from_plant(&mut self, s: &StateMsg, now: u64) {
        if self.lost {
            self.events.emit(LoopEvent::PeerBack {
                peer: "plant",
                silent_ns: self.states.gap(now),
            });
            self.lost = false;
        }
        self.states.fresh(now);
        self.last_step = s.step;
    }

    /// Silence from the plant: lost past `state_timeout` (once it has sent a State), an error
    /// past `peer_timeout`.
    #[inline]
    fn check_silence(&mut self, now: u64) -> Result<(), ControllerNodeError> {
        let silent = if self.states.started() {
            self.states.gap(now)
        } else {
            now.saturating_sub(self.waiting_since_ns)
        };
        if silent > self.opts.peer_timeout.as_nanos() as u64 {
            return Err(ControllerNodeError::PlantLost {
                silent_s: silent as f64 / 1e9,
                last_step: self.last_step,
            });
        }
        if self.states.started() && !self.lost && silent > self.opts.state_timeout.as_nanos() as u64
        {
            self.lost = true;
            self.lost_count += 1;
            self.events.emit(LoopEvent::PeerLost {
                peer: "plant",
                silent_ns: silent,
                last_step: self.last_step,
            });
        }
        Ok(())
    }

    /// Frames the link refused since the last look (garbage on the key expression): told as
    /// one event, counted with the rejected samples.
    #[inline]
    fn frames_refused(&mut self) {
        let refused = self.link.refused();
        if refused > self.c.refused_frames {
            self.c.refused_frames = refused;
            self.events.emit(LoopEvent::Rejected {
                what: "frame",
                why: BadSample::NotAFrame,
                total: self.c.rejected + refused,
            });
        }
    }

    /// Every [`STATUS_EVERY_NS`]: the loop's figures so far, for whoever watches the events.
    #[inline]
    fn status(&mut self, now: u64, overruns: u64) {
        if now < self.next_status_ns {
            return;
        }
        self.next_status_ns = now + STATUS_EVERY_NS;
        self.frames_refused();
        self.events.emit(LoopEvent::Status(Status {
            sim_time: self.last_sim_time,
            steps: self.seq,
            overruns,
            late: self.states.late(),
            longest_gap_ns: self.states.longest_gap(now),
            stale: self.c.stale,
            rejected: self.c.rejected + self.link.refused(),
            failsafe: self.lost,
            failsafe_entries: self.lost_count,
            commands_applied: 0,
            position_error_m: None,
            z_m: None,
        }));
    }

    /// A State that is not answered because it is older than `state_timeout`.
    #[inline]
    fn too_old(&mut self) {
        self.c.stale += 1;
        self.events.emit(LoopEvent::Stale {
            what: "State (too old)",
            total: self.c.stale,
        });
    }

    fn done(&self, s: &StateMsg) -> bool {
        s.flags & flags::END_OF_RUN != 0
            || s.sim_time >= self.opts.timing.duration_s - 0.5 * self.opts.timing.dt()
    }

    /// Lockstep and triggered: answer requested States as they come.
    fn on_states(&mut self) -> Result<(&'static str, Option<u64>), ControllerNodeError> {
        let lockstep = self.opts.sync == SyncMode::Lockstep;
        // Lockstep answers every request in order; triggered only the newest one it has.
        let window = if lockstep {
            0
        } else {
            self.opts.state_timeout.as_nanos() as u64
        };
        let timeout = if lockstep {
            self.opts.peer_timeout
        } else {
            self.opts.state_timeout
        };
        // Triggered: the plant asks on its own grid (State k at its tick k·T, every `ratio`-th
        // step), so a hybrid wait sleeps until just before the next asking State and polls from
        // there. Lockstep's next State comes right after the answer: polling covers it.
        let ratio = self.opts.timing.ratio.max(1);
        let mut schedule = Schedule::new(self.opts.timing.period_ns());
        // Plant ticks from the last State to the next asking one.
        let mut next_request: Option<u64> = None;
        alloc_count::arm();
        loop {
            let (link, c, events) = (&self.link, &mut self.c, &mut self.events);
            let due = next_request.and_then(|ticks| schedule.due_ns(ticks));
            let got = wait_for_due(
                link,
                self.opts.wait,
                due,
                DEFAULT_SPIN_MARGIN_NS,
                timeout.as_nanos() as u64,
                self.shutdown,
                |s| c.admit(s, events),
            )?;
            let mut s = match got {
                Waited::Got(s) => s,
                Waited::TimedOut => {
                    let now = monotonic_ns();
                    self.check_silence(now)?;
                    self.status(now, 0);
                    continue;
                }
                Waited::Interrupted => return Ok(("signal", Some(alloc_count::disarm()))),
            };
            if !lockstep {
                // Triggered: skip to the newest State already there (newest-sample semantics).
                // A requested State skipped unanswered missed its tick: late, or stale if it
                // was already too old to answer.
                while let Some(next) = self.link.receive()? {
                    if self.c.admit(&next, &mut self.events) {
                        let skipped = std::mem::replace(&mut s, next);
                        if monotonic_ns().saturating_sub(skipped.publish_ns) > window {
                            self.too_old();
                        } else if skipped.flags & flags::REQUEST != 0 {
                            self.states.late_tick();
                        }
                    }
                }
            }
            let read_ns = monotonic_ns();
            self.heard_from_plant(&s, read_ns);
            if !lockstep {
                schedule.observe(
                    s.session,
                    s.publish_ns,
                    read_ns,
                    due.map(|d| (d, DEFAULT_SPIN_MARGIN_NS)),
                );
                next_request = Some(ratio - s.step % ratio);
            }
            let fresh = window == 0 || read_ns.saturating_sub(s.publish_ns) <= window;
            if s.flags & flags::REQUEST != 0 && fresh {
                // Answer first: the bookkeeping is off the plant's critical path.
                self.answer(&s, read_ns)?;
                self.wake_late.record(read_ns.saturating_sub(s.publish_ns));
                if let Some(prev) = self.last_answer_ns {
                    self.period.record(read_ns - prev);
                }
                self.last_answer_ns = Some(read_ns);
                self.step_time.record(monotonic_ns() - read_ns);
            } else if !fresh {
                self.too_old();
            }
            if self.done(&s) {
                let ended = if s.flags & flags::END_OF_RUN != 0 {
                    "end-of-run"
                } else {
                    "completed"
                };
                return Ok((ended, Some(alloc_count::disarm())));
            }
            self.status(read_ns, 0);
        }
    }

    /// Free: a real-time loop at the control rate on the newest State.
    fn free(
        &mut self,
        pacer: &mut Pacer,
    ) -> Result<(&'static str, Option<u64>), ControllerNodeError> {
        let stale_ns = self.opts.state_timeout.as_nanos() as u64;
        let mut answered: Option<(u64, u64)> = None;
        pacer.start();
        alloc_count::arm();
        loop {
            let now = pacer.wait().woke_ns;
            let mut newest: Option<StateMsg> = None;
            while let Some(s) = self.link.receive()? {
                if self.c.admit(&s, &mut self.events) {
                    // A superseded State is not answered; older than the timeout it is stale
                    // like the newest would be (the States found on waking from a stall).
                    if let Some(old) = newest.replace(s)
                        && monotonic_ns().saturating_sub(old.publish_ns) > stale_ns
                    {
                        self.too_old();
                    }
                }
            }
            if let Some(s) = newest {
                let read_ns = monotonic_ns();
                self.heard_from_plant(&s, read_ns);
                if read_ns.saturating_sub(s.publish_ns) > stale_ns {
                    self.too_old();
                } else if answered != Some((s.session, s.seq)) {
                    self.answer(&s, read_ns)?;
                    answered = Some((s.session, s.seq));
                }
                if self.done(&s) {
                    let ended = if s.flags & flags::END_OF_RUN != 0 {
                        "end-of-run"
                    } else {
                        "completed"
                    };
                    pacer.finish_step();
                    return Ok((ended, Some(alloc_count::disarm())));
                }
            } else {
                // No new State this tick: the plant holds the last command.
                if self.states.started() {
                    self.states.late_tick();
                }
                self.check_silence(now)?;
            }
            self.status(now, pacer.stats().overruns);
            pacer.finish_step();
            if self.shutdown.requested() {
                return Ok(("signal", Some(alloc_count::disarm())));
            }
        }
    }
}

/// The default state timeout: the free and triggered loops' watchdog
/// ([`hil_common::sync::default_lost_timeout`]), so the controller's "plant lost" follows the
/// same rule as the plant's failsafe.
pub fn default_state_timeout(timing: &Timing) -> Duration {
    hil_common::sync::default_lost_timeout(timing.control_period_ns())
}
