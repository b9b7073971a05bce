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

use hil_link::link::Link;
use hil_link::messages::{RotorCommand, State as StateMsg, flags, new_session};
use hil_link::waiting::{Schedule, Waited, wait_for_due};
use hil_loop::clock::monotonic_ns;
use hil_loop::histogram::LatencyHistogram;
use hil_loop::pacer::DEFAULT_SPIN_MARGIN_NS;
use hil_loop::pacer::{Pacer, PacerConfig, WaitStrategy};
use hil_loop::rt::{self};
use hil_loop::shutdown::Shutdown;
use hil_loop::sync::SyncMode;
use hil_loop::timing::Timing;
use hil_record::events::{EventSink, LoopEvent};
use hil_record::flight_channels::StepFigures;
use hil_record::log_writer::RowSink;
use hil_record::report::ProcessFigures;
use hil_record::runlog::RunRow;
use thiserror::Error;

use hil_node::connect::{ControllerSide, OnLink};
use hil_node::drive::{Ended, Flow, Turn, Turns, drive};
use hil_node::error::NodeError;
use hil_node::figures::{LoopEnd, LoopMeter, LoopTimes};
use hil_node::options::NodeOptions;
use hil_node::peer::{PeerBook, PeerWait, Seen, wait_for_peer};
use hil_node::recorder::Recorder;
use hil_node::silence::Silence;
use hil_node::status::StatusTimer;

use crate::Controller;

/// Everything the controller process is run with.
#[derive(Debug, Clone)]
pub struct ControllerNodeOptions {
    /// Where it meets the plant, how it keeps time, what it records (its log: each State as it
    /// was received, and the command sent). Its peer timeout is also the longest silence of the
    /// plant tolerated once it has come.
    pub node: NodeOptions,
    pub timing: Timing,
    /// No fresh State for this long: the plant is lost; a State older than this is stale (free
    /// and triggered).
    pub state_timeout: Duration,
}

#[derive(Debug, Error)]
pub enum ControllerNodeError {
    #[error(transparent)]
    Node(NodeError),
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

hil_node::node_error!(ControllerNodeError);

/// What the controller reports at the end.
#[derive(Debug, Clone)]
pub struct ControllerReport {
    pub process: ProcessFigures,
    /// Simulated time of the last State answered.
    pub last_sim_time: f64,
    /// Rows written to the controller's log, if it keeps one.
    pub log_rows: Option<u64>,
}

/// Refuses bad States; follows the plant's session and counts sequence gaps. Apart from the
/// loop, so that a port's wait may admit what it takes.
#[inline]
fn admit(p: &mut PeerBook, s: &StateMsg, events: &mut EventSink) -> bool {
    if s.flags & flags::INVALID != 0 {
        // A bridge saying its vehicle went silent: not a state to control on.
        return p.refuse_stale("State (marked invalid)", events);
    }
    if let Err(why) = s.check() {
        return p.refuse_broken("State", why, events);
    }
    if p.see(s.session, s.seq, "plant", events) == Seen::Replayed {
        // A replay (history on reconnect) or a rogue publisher: not news.
        return p.refuse_stale("State", events);
    }
    true
}

struct Loop<'a, C: Controller, L: Link<RotorCommand, StateMsg>> {
    ctl: &'a mut C,
    opts: &'a ControllerNodeOptions,
    shutdown: &'a Shutdown,
    link: L,
    events: EventSink,
    rows: Option<RowSink>,
    /// The plant's States: their sequence, those refused.
    peer: PeerBook,
    session: u64,
    seq: u64,
    compute: LatencyHistogram,
    /// Without a pacer (lockstep, triggered): State published → read, between answers, read →
    /// sent.
    times: LoopTimes,
    last_answer_ns: Option<u64>,
    last_sim_time: f64,
    /// The plant's samples and silences.
    watch: Silence,
    status: StatusTimer,
    /// Lockstep and triggered: when the next asking State is due (on the plant's grid), and in
    /// how many plant ticks from the last State.
    schedule: Schedule,
    next_request: Option<u64>,
    /// Free: the State answered last (session, sequence number).
    answered: Option<(u64, u64)>,
}

/// Runs the controller process until the plant ends the run, a signal arrives or the plant is
/// lost.
pub fn run<C: Controller>(
    ctl: &mut C,
    opts: &ControllerNodeOptions,
    shutdown: &Shutdown,
) -> Result<ControllerReport, ControllerNodeError> {
    opts.node.connect::<ControllerSide, _>(
        "controller",
        OnControllerLink {
            ctl,
            opts,
            shutdown,
        },
    )?
}

/// The controller's loop, handed whichever link the transport gave.
struct OnControllerLink<'a, C: Controller> {
    ctl: &'a mut C,
    opts: &'a ControllerNodeOptions,
    shutdown: &'a Shutdown,
}

impl<C: Controller> OnLink<RotorCommand, StateMsg> for OnControllerLink<'_, C> {
    type Output = Result<ControllerReport, ControllerNodeError>;
    fn on<L: Link<RotorCommand, StateMsg>>(self, link: L) -> Self::Output {
        run_on(link, self.ctl, self.opts, self.shutdown)
    }
}

/// The controller process on one link.
fn run_on<C: Controller, L: Link<RotorCommand, StateMsg>>(
    link: L,
    ctl: &mut C,
    opts: &ControllerNodeOptions,
    shutdown: &Shutdown,
) -> Result<ControllerReport, ControllerNodeError> {
    // Lockstep has no deadline: wait for the writer rather than lose a row.
    let (recorder, events, rows) = Recorder::start(
        "controller",
        opts.node.log.as_ref(),
        opts.node.recording.as_ref(),
        opts.node.sync == SyncMode::Lockstep,
    )?;
    let mut lp = Loop {
        ctl,
        opts,
        shutdown,
        link,
        events,
        rows,
        peer: PeerBook::default(),
        session: new_session(),
        seq: 0,
        compute: LatencyHistogram::new(),
        times: LoopTimes::default(),
        last_answer_ns: None,
        last_sim_time: f64::NAN,
        watch: Silence::default(),
        status: StatusTimer::default(),
        schedule: Schedule::new(opts.timing.period_ns()),
        next_request: None,
        answered: None,
    };
    let waited = lp.wait_for_plant()?;
    if waited {
        lp.events.emit(LoopEvent::PeerFound { peer: "plant" });
    }
    let grant = rt::apply(&opts.node.rt)?;
    grant.log();
    let mut pacer = Pacer::new(PacerConfig::new(
        opts.timing.control_period_ns(),
        opts.node.wait,
    ))?;
    let paced = opts.node.sync == SyncMode::Free;
    let meter = LoopMeter::start();
    let ended = if waited {
        lp.watch.start(monotonic_ns());
        drive(&mut lp, paced.then_some(&mut pacer), shutdown)?
    } else {
        Ended::before_loop("signal")
    };
    let recorded = recorder.finish(&lp.events, lp.rows.take(), ended.how)?;
    let log_rows = recorded.log_rows;
    let mut process = LoopEnd {
        node: &opts.node,
        ended,
        steps: lp.seq,
        pacer: pacer.stats(),
        paced,
        times: &lp.times,
        peer: &lp.watch.samples,
        lost_timeout: opts.state_timeout,
        rejected: lp.peer.rejected(&lp.link),
        dropped: lp.peer.dropped(),
        meter,
        rt: &grant.items,
        transport: lp.link.transport(),
        recorded,
        histograms: &[("compute_ns", &lp.compute)],
    }
    .figures();
    process.compute_ns = Some(lp.compute.summary());
    process.stale_states = Some(lp.peer.stale());
    process.late_states = Some(lp.watch.samples.late());
    process.peer_lost = Some(lp.watch.lost_count());
    let last_sim_time = lp.last_sim_time;
    drop(lp);
    drop(grant);
    Ok(ControllerReport {
        process,
        last_sim_time,
        log_rows,
    })
}

/// The controller's turn: the next State answered, as the plant asks (lockstep, triggered) or
/// on the controller's own clock (free).
impl<C: Controller, L: Link<RotorCommand, StateMsg>> Turns for Loop<'_, C, L> {
    type Error = ControllerNodeError;

    #[inline]
    fn turn(&mut self, turn: Turn) -> Result<Flow, ControllerNodeError> {
        match self.opts.node.sync {
            SyncMode::Free => self.free(turn),
            SyncMode::Lockstep | SyncMode::Triggered => self.on_state(),
        }
    }
}

impl<C: Controller, L: Link<RotorCommand, StateMsg>> Loop<'_, C, L> {
    /// Waits until a plant publishes States; false if a signal came first.
    fn wait_for_plant(&mut self) -> Result<bool, ControllerNodeError> {
        let topic = self.opts.node.topics.state();
        match wait_for_peer(
            &self.link,
            self.shutdown,
            self.opts.node.peer_timeout,
            "controller",
            "plant",
            &topic,
        ) {
            PeerWait::Present => Ok(true),
            PeerWait::Signal => Ok(false),
            PeerWait::TimedOut { waited_s } => Err(ControllerNodeError::NoPlant {
                waited: waited_s,
                topic,
                run_id: self.opts.node.topics.run_id.to_string(),
            }),
        }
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
                late: self.watch.samples.late(),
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
        if self.opts.node.sync != SyncMode::Free && self.opts.node.wait != WaitStrategy::Spin {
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
        self.watch.heard(now, s.step, "plant", &mut self.events);
    }

    /// Silence from the plant: lost past `state_timeout` (once it has sent a State), an error
    /// past `peer_timeout`.
    #[inline]
    fn check_silence(&mut self, now: u64) -> Result<(), ControllerNodeError> {
        self.watch
            .check(
                now,
                self.opts.node.peer_timeout.as_nanos() as u64,
                self.opts.state_timeout.as_nanos() as u64,
                "plant",
                &mut self.events,
            )
            .map_err(|t| ControllerNodeError::PlantLost {
                silent_s: t.silent_ns as f64 / 1e9,
                last_step: t.last_step,
            })
    }

    /// Every 100 ms ([`StatusTimer`]): the loop's figures so far, for whoever watches the events.
    #[inline]
    fn status(&mut self, now: u64, overruns: u64) {
        if !self.status.due(now) {
            return;
        }
        // Frames the link refused since the last look (garbage on the key expression): one event.
        self.peer.tell_frames(&self.link, &mut self.events);
        let status = self.watch.status(
            &self.peer,
            &self.link,
            self.last_sim_time,
            self.seq,
            overruns,
            now,
        );
        self.events.emit(LoopEvent::Status(status));
    }

    /// A State that is not answered because it is older than `state_timeout`.
    #[inline]
    fn too_old(&mut self) {
        self.peer.refuse_stale("State (too old)", &mut self.events);
    }

    /// Whether `s` ends the run, and how.
    fn done(&self, s: &StateMsg) -> Option<&'static str> {
        if s.flags & flags::END_OF_RUN != 0 {
            Some("end-of-run")
        } else if s.sim_time >= self.opts.timing.duration_s - 0.5 * self.opts.timing.dt() {
            Some("completed")
        } else {
            None
        }
    }

    /// Lockstep and triggered: the next requested State answered as it comes.
    #[inline]
    fn on_state(&mut self) -> Result<Flow, ControllerNodeError> {
        let lockstep = self.opts.node.sync == SyncMode::Lockstep;
        // Lockstep answers every request in order; triggered only the newest one it has.
        let (window, timeout) = if lockstep {
            (0, self.opts.node.peer_timeout)
        } else {
            (
                self.opts.state_timeout.as_nanos() as u64,
                self.opts.state_timeout,
            )
        };
        // Triggered: the plant asks on its own grid (State k at its tick k·T, every `ratio`-th
        // step), so a hybrid wait sleeps until just before the next asking State and polls from
        // there. Lockstep's next State comes right after the answer: polling covers it.
        let (link, peer, events) = (&self.link, &mut self.peer, &mut self.events);
        let due = self
            .next_request
            .and_then(|ticks| self.schedule.due_ns(ticks));
        let got = wait_for_due(
            link,
            self.opts.node.wait,
            due,
            DEFAULT_SPIN_MARGIN_NS,
            timeout.as_nanos() as u64,
            self.shutdown,
            |s| admit(peer, s, events),
        )?;
        let mut s = match got {
            Waited::Got(s) => s,
            Waited::TimedOut => {
                let now = monotonic_ns();
                self.check_silence(now)?;
                self.status(now, 0);
                return Ok(Flow::Go);
            }
            Waited::Interrupted => return Ok(Flow::End("signal")),
        };
        if !lockstep {
            // Triggered: skip to the newest State already there (newest-sample semantics).
            // A requested State skipped unanswered missed its tick: late, or stale if it
            // was already too old to answer.
            while let Some(next) = self.link.receive()? {
                if admit(&mut self.peer, &next, &mut self.events) {
                    let skipped = std::mem::replace(&mut s, next);
                    if monotonic_ns().saturating_sub(skipped.publish_ns) > window {
                        self.too_old();
                    } else if skipped.flags & flags::REQUEST != 0 {
                        self.watch.samples.late_tick();
                    }
                }
            }
        }
        let read_ns = monotonic_ns();
        self.heard_from_plant(&s, read_ns);
        if !lockstep {
            self.schedule.observe(
                s.session,
                s.publish_ns,
                read_ns,
                due.map(|d| (d, DEFAULT_SPIN_MARGIN_NS)),
            );
            let ratio = self.opts.timing.ratio.max(1);
            self.next_request = Some(ratio - s.step % ratio);
        }
        let fresh = window == 0 || read_ns.saturating_sub(s.publish_ns) <= window;
        if s.flags & flags::REQUEST != 0 && fresh {
            // Answer first: the bookkeeping is off the plant's critical path.
            self.answer(&s, read_ns)?;
            self.times
                .wake_late
                .record(read_ns.saturating_sub(s.publish_ns));
            if let Some(prev) = self.last_answer_ns {
                self.times.period.record(read_ns - prev);
            }
            self.last_answer_ns = Some(read_ns);
            self.times.step.record(monotonic_ns() - read_ns);
        } else if !fresh {
            self.too_old();
        }
        if let Some(how) = self.done(&s) {
            return Ok(Flow::End(how));
        }
        self.status(read_ns, 0);
        Ok(Flow::Go)
    }

    /// Free: a tick of the controller's own real-time loop, on the newest State.
    #[inline]
    fn free(&mut self, turn: Turn) -> Result<Flow, ControllerNodeError> {
        let stale_ns = self.opts.state_timeout.as_nanos() as u64;
        let now = turn.woke_ns;
        let mut newest: Option<StateMsg> = None;
        while let Some(s) = self.link.receive()? {
            if admit(&mut self.peer, &s, &mut self.events) {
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
            } else if self.answered != Some((s.session, s.seq)) {
                self.answer(&s, read_ns)?;
                self.answered = Some((s.session, s.seq));
            }
            if let Some(how) = self.done(&s) {
                return Ok(Flow::End(how));
            }
        } else {
            // No new State this tick: the plant holds the last command.
            if self.watch.samples.started() {
                self.watch.samples.late_tick();
            }
            self.check_silence(now)?;
        }
        self.status(now, turn.overruns.unwrap_or(0));
        Ok(Flow::Go)
    }
}

/// The default state timeout: the free and triggered loops' watchdog
/// ([`hil_loop::sync::default_lost_timeout`]), so the controller's "plant lost" follows the
/// same rule as the plant's failsafe.
pub fn default_state_timeout(timing: &Timing) -> Duration {
    hil_loop::sync::default_lost_timeout(timing.control_period_ns())
}
