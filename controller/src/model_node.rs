//! The controller process of any model: a [`ModelController`] stepped on every Signals the
//! model's plant publishes (its outputs), answered with Signals of its inputs, by the protocol
//! of the quadrotor's controller (docs/contract.md, docs/fmu.md).
//!
//! * `lockstep`: answers every requested Signals, in order; the plant waits for it.
//! * `free`: its own real-time loop at the control rate, answering the newest Signals.
//!
//! The names of the signals are the run's (`HIL_MODEL_OUTPUTS`, `HIL_MODEL_INPUTS`); a sample
//! of other names (its layout hash), count or a value that is not a number is refused and
//! counted, never answered.

use std::time::Duration;

use hil_link::link::Link;
use hil_link::messages::{flags, new_session};
use hil_link::signals::{SignalNames, Signals};
use hil_link::waiting::{Waited, wait_for};
use hil_loop::clock::monotonic_ns;
use hil_loop::histogram::LatencyHistogram;
use hil_loop::pacer::{Pacer, PacerConfig, WaitStrategy};
use hil_loop::rt;
use hil_loop::shutdown::Shutdown;
use hil_loop::sync::SyncMode;
use hil_loop::timing::Timing;
use hil_model::ModelController;
use hil_node::connect::{ModelControllerSide, OnLink};
use hil_node::drive::{Ended, Flow, Turn, Turns, drive};
use hil_node::error::NodeError;
use hil_node::figures::{LoopEnd, LoopMeter, LoopTimes};
use hil_node::options::NodeOptions;
use hil_node::peer::{PeerBook, PeerWait, Seen, wait_for_peer};
use hil_node::recorder::Recorder;
use hil_node::silence::Silence;
use hil_node::status::StatusTimer;
use hil_record::events::{EventSink, LoopEvent};
use thiserror::Error;

use crate::node::ControllerReport;

/// Everything a model's controller process is run with.
#[derive(Debug, Clone)]
pub struct ModelControllerOptions {
    pub node: NodeOptions,
    pub timing: Timing,
    /// No fresh Signals for this long: the plant is lost; older ones are stale (free).
    pub state_timeout: Duration,
    /// The run's signals, in message order.
    pub names: SignalNames,
}

#[derive(Debug, Error)]
pub enum ModelControllerError {
    #[error(transparent)]
    Node(NodeError),
    #[error(
        "--sync triggered is not built for a model's controller yet: use lockstep or free \
         (docs/fmu.md)"
    )]
    Triggered,
    #[error(
        "no plant after {waited:.1} s: nothing publishes on `{topic}` (start `hil plant --fmu \
         MODEL.fmu --run-id {run_id}` with the same --iox2-prefix)"
    )]
    NoPlant {
        waited: f64,
        topic: String,
        run_id: String,
    },
    #[error(
        "the plant has been silent for {silent_s:.1} s (--peer-timeout; last plant step \
         {last_step}): it stalled or died, or publishes signals of other names (see the \
         rejected samples)"
    )]
    PlantLost { silent_s: f64, last_step: u64 },
    #[error("the controller's answer at t = {t} s: input `{name}` = {value} is not finite{why}")]
    BadAnswer {
        t: f64,
        name: String,
        value: f64,
        /// The controller's own account, if it has one (`: ...`).
        why: String,
    },
}

hil_node::node_error!(ModelControllerError);

/// Runs the controller `ctl` of a model until the plant ends the run, a signal arrives or the
/// plant is lost.
pub fn run<C: ModelController>(
    ctl: &mut C,
    opts: &ModelControllerOptions,
    shutdown: &Shutdown,
) -> Result<ControllerReport, ModelControllerError> {
    if opts.node.sync == SyncMode::Triggered {
        return Err(ModelControllerError::Triggered);
    }
    opts.node.connect::<ModelControllerSide, _>(
        "controller",
        OnModelControllerLink {
            ctl,
            opts,
            shutdown,
        },
    )?
}

struct OnModelControllerLink<'a, C: ModelController> {
    ctl: &'a mut C,
    opts: &'a ModelControllerOptions,
    shutdown: &'a Shutdown,
}

impl<C: ModelController> OnLink<Signals, Signals> for OnModelControllerLink<'_, C> {
    type Output = Result<ControllerReport, ModelControllerError>;
    fn on<L: Link<Signals, Signals>>(self, link: L) -> Self::Output {
        run_on(link, self.ctl, self.opts, self.shutdown)
    }
}

struct Loop<'a, C: ModelController, L: Link<Signals, Signals>> {
    ctl: &'a mut C,
    opts: &'a ModelControllerOptions,
    shutdown: &'a Shutdown,
    link: L,
    events: EventSink,
    peer: PeerBook,
    session: u64,
    seq: u64,
    /// The answer being written (the model's inputs).
    u: Vec<f64>,
    compute: LatencyHistogram,
    times: LoopTimes,
    last_answer_ns: Option<u64>,
    last_sim_time: f64,
    /// The plant's samples and silences.
    watch: Silence,
    status: StatusTimer,
    answered: Option<(u64, u64)>,
}

/// Refuses a broken, marked-invalid or replayed Signals; follows the plant's session.
#[inline]
fn admit(p: &mut PeerBook, s: &Signals, names: &SignalNames, events: &mut EventSink) -> bool {
    if s.flags & flags::INVALID != 0 {
        return p.refuse_stale("Signals (marked invalid)", events);
    }
    if let Err(why) = s.check(names.outputs().len(), names.layout()) {
        return p.refuse_broken("Signals", why, events);
    }
    if p.see(s.session, s.seq, "plant", events) == Seen::Replayed {
        return p.refuse_stale("Signals", events);
    }
    true
}

fn run_on<C: ModelController, L: Link<Signals, Signals>>(
    link: L,
    ctl: &mut C,
    opts: &ModelControllerOptions,
    shutdown: &Shutdown,
) -> Result<ControllerReport, ModelControllerError> {
    let (recorder, events, _) = Recorder::start("controller", None, None, false)?;
    let mut lp = Loop {
        ctl,
        opts,
        shutdown,
        link,
        events,
        peer: PeerBook::default(),
        session: new_session(),
        seq: 0,
        u: vec![0.0; opts.names.inputs().len()],
        compute: LatencyHistogram::new(),
        times: LoopTimes::default(),
        last_answer_ns: None,
        last_sim_time: f64::NAN,
        watch: Silence::default(),
        status: StatusTimer::default(),
        answered: None,
    };
    let topic = opts.node.topics.signals();
    let waited = match wait_for_peer(
        &lp.link,
        shutdown,
        opts.node.peer_timeout,
        "controller",
        "plant",
        &topic,
    ) {
        PeerWait::Present => true,
        PeerWait::Signal => false,
        PeerWait::TimedOut { waited_s } => {
            return Err(ModelControllerError::NoPlant {
                waited: waited_s,
                topic,
                run_id: opts.node.topics.run_id.to_string(),
            });
        }
    };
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
    let flown = if waited {
        lp.watch.start(monotonic_ns());
        drive(&mut lp, paced.then_some(&mut pacer), shutdown)
    } else {
        Ok(Ended::before_loop("signal"))
    };
    let ended = match flown {
        Ok(e) => e,
        Err(e) => {
            let _ = recorder.finish(&lp.events, None, "error");
            return Err(e);
        }
    };
    let recorded = recorder.finish(&lp.events, None, ended.how)?;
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
        log_rows: None,
    })
}

impl<C: ModelController, L: Link<Signals, Signals>> Turns for Loop<'_, C, L> {
    type Error = ModelControllerError;

    #[inline]
    fn turn(&mut self, turn: Turn) -> Result<Flow, ModelControllerError> {
        match self.opts.node.sync {
            SyncMode::Free => self.free(turn),
            _ => self.lockstep(),
        }
    }
}

impl<C: ModelController, L: Link<Signals, Signals>> Loop<'_, C, L> {
    /// Computes and sends the answer to `s`, read at `read_ns`.
    #[inline]
    fn answer(&mut self, s: &Signals, read_ns: u64) -> Result<(), ModelControllerError> {
        let saturated = self.ctl.step(s.sim_time, s.values(), &mut self.u);
        if let Some(i) = self.u.iter().position(|v| !v.is_finite()) {
            return Err(ModelControllerError::BadAnswer {
                t: s.sim_time,
                name: self.opts.names.inputs()[i].clone(),
                value: self.u[i],
                why: self
                    .ctl
                    .failure()
                    .map(|w| format!(": {w}"))
                    .unwrap_or_default(),
            });
        }
        let mut a = Signals::empty(self.opts.names.layout());
        a.seq = self.seq;
        a.session = self.session;
        a.step = s.step;
        a.sim_time = s.sim_time;
        a.flags = if saturated { flags::SATURATED } else { 0 };
        a.set_values(&self.u);
        a.answer_seq = s.seq;
        a.answer_session = s.session;
        a.answer_publish_ns = s.publish_ns;
        let written_ns = monotonic_ns();
        a.compute_ns = written_ns - read_ns;
        a.publish_ns = written_ns;
        self.link.send(a)?;
        if self.opts.node.sync != SyncMode::Free && self.opts.node.wait != WaitStrategy::Spin {
            self.link.wake_peer()?;
        }
        self.seq += 1;
        self.compute.record(written_ns - read_ns);
        self.last_sim_time = s.sim_time;
        Ok(())
    }

    #[inline]
    fn heard_from_plant(&mut self, s: &Signals, now: u64) {
        self.watch.heard(now, s.step, "plant", &mut self.events);
    }

    #[inline]
    fn check_silence(&mut self, now: u64) -> Result<(), ModelControllerError> {
        self.watch
            .check(
                now,
                self.opts.node.peer_timeout.as_nanos() as u64,
                self.opts.state_timeout.as_nanos() as u64,
                "plant",
                &mut self.events,
            )
            .map_err(|t| ModelControllerError::PlantLost {
                silent_s: t.silent_ns as f64 / 1e9,
                last_step: t.last_step,
            })
    }

    #[inline]
    fn status(&mut self, now: u64, overruns: u64) {
        if !self.status.due(now) {
            return;
        }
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

    fn done(&self, s: &Signals) -> Option<&'static str> {
        if s.flags & flags::END_OF_RUN != 0 {
            Some("end-of-run")
        } else if s.sim_time >= self.opts.timing.duration_s - 0.5 * self.opts.timing.dt() {
            Some("completed")
        } else {
            None
        }
    }

    /// Lockstep: every requested Signals answered, in order, as it comes.
    #[inline]
    fn lockstep(&mut self) -> Result<Flow, ModelControllerError> {
        let (link, peer, events, names) = (
            &self.link,
            &mut self.peer,
            &mut self.events,
            &self.opts.names,
        );
        let got = wait_for(
            link,
            self.opts.node.wait,
            self.opts.node.peer_timeout.as_nanos() as u64,
            self.shutdown,
            |s| admit(peer, s, names, events),
        )?;
        let s = match got {
            Waited::Got(s) => s,
            Waited::TimedOut => {
                let now = monotonic_ns();
                self.check_silence(now)?;
                self.status(now, 0);
                return Ok(Flow::Go);
            }
            Waited::Interrupted => return Ok(Flow::End("signal")),
        };
        let read_ns = monotonic_ns();
        self.heard_from_plant(&s, read_ns);
        if s.flags & flags::REQUEST != 0 {
            self.answer(&s, read_ns)?;
            self.times
                .wake_late
                .record(read_ns.saturating_sub(s.publish_ns));
            if let Some(prev) = self.last_answer_ns {
                self.times.period.record(read_ns - prev);
            }
            self.last_answer_ns = Some(read_ns);
            self.times.step.record(monotonic_ns() - read_ns);
        }
        if let Some(how) = self.done(&s) {
            return Ok(Flow::End(how));
        }
        self.status(read_ns, 0);
        Ok(Flow::Go)
    }

    /// Free: a tick of the controller's own loop, on the newest Signals.
    #[inline]
    fn free(&mut self, turn: Turn) -> Result<Flow, ModelControllerError> {
        let stale_ns = self.opts.state_timeout.as_nanos() as u64;
        let now = turn.woke_ns;
        let mut newest: Option<Signals> = None;
        while let Some(s) = self.link.receive()? {
            if admit(&mut self.peer, &s, &self.opts.names, &mut self.events)
                && let Some(old) = newest.replace(s)
                && monotonic_ns().saturating_sub(old.publish_ns) > stale_ns
            {
                self.peer
                    .refuse_stale("Signals (too old)", &mut self.events);
            }
        }
        if let Some(s) = newest {
            let read_ns = monotonic_ns();
            self.heard_from_plant(&s, read_ns);
            if read_ns.saturating_sub(s.publish_ns) > stale_ns {
                self.peer
                    .refuse_stale("Signals (too old)", &mut self.events);
            } else if self.answered != Some((s.session, s.seq)) {
                self.answer(&s, read_ns)?;
                self.answered = Some((s.session, s.seq));
            }
            if let Some(how) = self.done(&s) {
                return Ok(Flow::End(how));
            }
        } else {
            if self.watch.samples.started() {
                self.watch.samples.late_tick();
            }
            self.check_silence(now)?;
        }
        self.status(now, turn.overruns.unwrap_or(0));
        Ok(Flow::Go)
    }
}
