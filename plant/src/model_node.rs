//! The plant process of any model ([`hil_model::Model`]: an FMU, the quadrotor, a user's Rust
//! model): the model stepped in the same fixed-rate loop as the quadrotor's, publishing its
//! outputs and taking its inputs as Signals (docs/fmu.md), with the same peer book, watchdog,
//! failsafe, events and figures.
//!
//! * `lockstep`: the plant is the clock. It publishes Signals k, waits for the answer (control
//!   ticks only), steps once: the model open loop in `hil sim --fmu` with the same inputs gives
//!   the same log, byte for byte. Flat out, or paced at real time.
//! * `free`: a real-time loop at the plant rate that holds the newest inputs. No fresh answer
//!   for `cmd_timeout` puts the plant in failsafe (`hold` the last inputs, or `zero` them to
//!   their start values) until answers come back.
//!
//! Triggered is the quadrotor's only so far: refused here with the reason.

use std::time::Duration;

use hil_link::link::Link;
use hil_link::messages::{flags, new_session};
use hil_link::signals::{MAX_SIGNALS, SignalNames, Signals};
use hil_link::waiting::{Waited, wait_for};
use hil_loop::clock::monotonic_ns;
use hil_loop::freshness::Freshness;
use hil_loop::histogram::LatencyHistogram;
use hil_loop::pacer::{Pacer, PacerConfig, WaitStrategy};
use hil_loop::rt;
use hil_loop::shutdown::Shutdown;
use hil_loop::sync::SyncMode;
use hil_loop::timing::Timing;
use hil_model::Model;
use hil_node::connect::{ModelSide, OnLink};
use hil_node::drive::{Ended, Flow, Turn, Turns, drive};
use hil_node::error::NodeError;
use hil_node::failsafe::Failsafe;
use hil_node::figures::{LoopEnd, LoopMeter, LoopTimes};
use hil_node::options::NodeOptions;
use hil_node::peer::{PeerBook, PeerWait, Seen, wait_for_peer};
use hil_node::recorder::Recorder;
use hil_node::status::StatusTimer;
use hil_node::step_flags::step_flags;
use hil_record::events::{EventSink, LoopEvent, Status};
use hil_record::log_writer::LogOptions;
use hil_record::report::ProcessFigures;
use hil_record::signal_log::{self, SignalRows};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::node::FailsafeMode;

/// Everything the model's plant process is run with.
#[derive(Debug, Clone)]
pub struct ModelNodeOptions {
    /// Where it meets the controller, how it keeps time; its `log` is unused (the model's log
    /// is `log` below, of the model's own columns).
    pub node: NodeOptions,
    /// Lockstep only: pace the steps at the plant rate instead of flat out.
    pub realtime: bool,
    /// The plant rate (the model's step), the control ratio, the flight's length.
    pub timing: Timing,
    pub cmd_timeout: Duration,
    pub failsafe: FailsafeMode,
    /// The run log: `t`, the outputs, the inputs applied, by name (the log of `hil sim --fmu`).
    pub log: Option<LogOptions>,
}

#[derive(Debug, Error)]
pub enum ModelNodeError {
    #[error(transparent)]
    Node(NodeError),
    /// The model failed at a step (its own error names the call or the variable).
    #[error("{model}: {source}")]
    Model {
        model: String,
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    #[error("the model's signals: {0}")]
    Names(#[from] hil_link::signals::BadNames),
    #[error(
        "--sync triggered is not built for a model's plant yet: use lockstep or free (docs/fmu.md)"
    )]
    Triggered,
    #[error(
        "no controller after {waited:.1} s: nothing publishes on `{topic}` (start a controller of \
         the model with --run-id {run_id} and the same --iox2-prefix; docs/fmu.md)"
    )]
    NoController {
        waited: f64,
        topic: String,
        run_id: String,
    },
    #[error(
        "no first answer on `{topic}` after {waited:.1} s: a controller is connected but does not \
         answer (or has died, or was given other signal names: see its rejected samples)"
    )]
    NoFirstCommand { waited: f64, topic: String },
    #[error(
        "lockstep: no answer to Signals {seq} (plant step {step}, t = {sim_time:.3} s) within \
         {waited_ms} ms (--cmd-timeout): the controller stalled or died"
    )]
    LockstepTimeout {
        seq: u64,
        step: u64,
        sim_time: f64,
        waited_ms: u64,
    },
}

hil_node::node_error!(ModelNodeError);

/// What a model's flight came to.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ModelSummary {
    pub model: String,
    pub outputs: Vec<String>,
    pub inputs: Vec<String>,
    pub sync: String,
    pub steps: u64,
    pub sim_time_s: f64,
    pub wall_s: f64,
    /// Steps per second of wall time (lockstep flat out: as fast as the round trips go).
    pub steps_per_s: f64,
    /// The outputs and the inputs at the last step, in the order of their names.
    pub final_outputs: Vec<f64>,
    pub final_inputs: Vec<f64>,
    /// Answers applied to the model.
    pub commands_applied: u64,
}

/// What the plant reports at the end of its run.
#[derive(Debug, Clone)]
pub struct ModelReport {
    pub summary: ModelSummary,
    pub process: ProcessFigures,
    pub log_rows: Option<u64>,
}

/// How often the unarmed plant republishes its first Signals while it waits for an answer.
const ARMING_REPUBLISH: Duration = Duration::from_millis(10);

/// Runs the plant process of `model` until the flight ends, a signal arrives or the peer
/// fails. The model must be at its start (t = 0), stepped at the plant rate.
pub fn run<M: Model>(
    model: &mut M,
    opts: &ModelNodeOptions,
    shutdown: &Shutdown,
) -> Result<ModelReport, ModelNodeError> {
    if opts.node.sync == SyncMode::Triggered {
        return Err(ModelNodeError::Triggered);
    }
    let names = SignalNames::new(model.outputs().to_vec(), model.inputs().to_vec())?;
    opts.node.connect::<ModelSide, _>(
        "plant",
        OnModelLink {
            model,
            names: &names,
            opts,
            shutdown,
        },
    )?
}

struct OnModelLink<'a, M: Model> {
    model: &'a mut M,
    names: &'a SignalNames,
    opts: &'a ModelNodeOptions,
    shutdown: &'a Shutdown,
}

impl<M: Model> OnLink<Signals, Signals> for OnModelLink<'_, M> {
    type Output = Result<ModelReport, ModelNodeError>;
    fn on<L: Link<Signals, Signals>>(self, link: L) -> Self::Output {
        run_on(link, self.model, self.names, self.opts, self.shutdown)
    }
}

struct Loop<'a, M: Model, L: Link<Signals, Signals>> {
    model: &'a mut M,
    opts: &'a ModelNodeOptions,
    shutdown: &'a Shutdown,
    link: L,
    layout: u64,
    events: EventSink,
    rows: Option<SignalRows>,
    peer: PeerBook,
    session: u64,
    seq: u64,
    timeout_ns: u64,
    /// The outputs at the current step, the inputs held, their starts (the zero failsafe), and
    /// the log row (outputs then inputs).
    y: Vec<f64>,
    u: Vec<f64>,
    u_start: Vec<f64>,
    row: Vec<f64>,
    applied: u64,
    latency: LatencyHistogram,
    controller_compute: LatencyHistogram,
    times: LoopTimes,
    last_start: Option<u64>,
    commands: Freshness,
    last_applied: u64,
    failsafe: Failsafe,
    fresh_since_tick: bool,
    status: StatusTimer,
    overruns: Option<u64>,
}

fn run_on<M: Model, L: Link<Signals, Signals>>(
    link: L,
    model: &mut M,
    names: &SignalNames,
    opts: &ModelNodeOptions,
    shutdown: &Shutdown,
) -> Result<ModelReport, ModelNodeError> {
    let lockstep = opts.node.sync == SyncMode::Lockstep;
    let paced = !lockstep || opts.realtime;
    let (recorder, mut events, _) = Recorder::start("plant", None, None, !paced)?;
    let (rows, writer) = match &opts.log {
        Some(l) => {
            let cols: Vec<&str> = names
                .outputs()
                .iter()
                .chain(names.inputs())
                .map(String::as_str)
                .collect();
            let (rows, writer) = signal_log::spawn(&l.path, &cols, l.decimate, !paced)?;
            (Some(rows), Some(writer))
        }
        None => (None, None),
    };
    let topic = opts.node.topics.inputs();
    let waited = match wait_for_peer(
        &link,
        shutdown,
        opts.node.peer_timeout,
        "plant",
        "controller",
        &topic,
    ) {
        PeerWait::Present => true,
        PeerWait::Signal => false,
        PeerWait::TimedOut { waited_s } => {
            return Err(ModelNodeError::NoController {
                waited: waited_s,
                topic,
                run_id: opts.node.topics.run_id.to_string(),
            });
        }
    };
    if waited {
        events.emit(LoopEvent::PeerFound { peer: "controller" });
    }
    let grant = rt::apply(&opts.node.rt)?;
    grant.log();
    let mut y = vec![0.0; names.outputs().len()];
    let model_name = model.name().to_owned();
    let model_error = |e: M::Error| ModelNodeError::Model {
        model: model_name.clone(),
        source: Box::new(e),
    };
    model.read_outputs(&mut y).map_err(model_error)?;
    let u_start = model.input_starts();
    let mut lp = Loop {
        model,
        opts,
        shutdown,
        link,
        layout: names.layout(),
        events,
        rows,
        peer: PeerBook::default(),
        session: new_session(),
        seq: 0,
        timeout_ns: opts.cmd_timeout.as_nanos() as u64,
        row: vec![0.0; y.len() + u_start.len()],
        y,
        u: u_start.clone(),
        u_start,
        applied: 0,
        latency: LatencyHistogram::new(),
        controller_compute: LatencyHistogram::new(),
        times: LoopTimes::default(),
        last_start: None,
        commands: Freshness::new(),
        last_applied: 0,
        failsafe: Failsafe::default(),
        fresh_since_tick: true,
        status: StatusTimer::default(),
        overruns: None,
    };
    let mut pacer = Pacer::new(PacerConfig::new(opts.timing.period_ns(), opts.node.wait))?;
    let started = monotonic_ns();
    let meter = LoopMeter::start();
    let flown = if waited && (lockstep || lp.arm()?) {
        tracing::info!(
            "plant: flying {} ({}, {} Hz, {} s)",
            model_name,
            opts.node.sync,
            opts.timing.plant_rate_hz,
            opts.timing.duration_s
        );
        drive(&mut lp, paced.then_some(&mut pacer), shutdown)
    } else {
        Ok(Ended::before_loop("signal"))
    };
    let wall = (monotonic_ns() - started) as f64 / 1e9;
    // However the loop ended, the rows before it are written out.
    let dropped_rows = lp.rows.as_ref().map_or(0, SignalRows::dropped);
    drop(lp.rows.take());
    let log_rows = writer.map(|w| w.finish()).transpose();
    let ended = match flown {
        Ok(e) => e,
        Err(e) => {
            let _ = recorder.finish(&lp.events, None, "error");
            return Err(e);
        }
    };
    let log_rows = log_rows?;
    lp.failsafe.finish(monotonic_ns());
    let mut recorded = recorder.finish(&lp.events, None, ended.how)?;
    recorded.dropped_rows += dropped_rows;
    recorded.log_rows = log_rows;
    let mut process = LoopEnd {
        node: &opts.node,
        ended,
        steps: lp.model.steps(),
        pacer: pacer.stats(),
        paced,
        times: &lp.times,
        peer: &lp.commands,
        lost_timeout: opts.cmd_timeout,
        rejected: lp.peer.rejected(&lp.link),
        dropped: lp.peer.dropped(),
        meter,
        rt: &grant.items,
        transport: lp.link.transport(),
        recorded,
        histograms: &[
            ("latency_ns", &lp.latency),
            ("controller_compute_ns", &lp.controller_compute),
        ],
    }
    .figures();
    process.latency_ns = Some(lp.latency.summary());
    process.controller_compute_ns = Some(lp.controller_compute.summary());
    process.stale_commands = Some(lp.peer.stale());
    process.late_commands = Some(lp.commands.late());
    process.failsafe_entries = Some(lp.failsafe.entries());
    process.failsafe_exits = Some(lp.failsafe.exits());
    process.longest_failsafe_ns = Some(lp.failsafe.longest_ns());
    let summary = ModelSummary {
        model: model_name.clone(),
        outputs: names.outputs().to_vec(),
        inputs: names.inputs().to_vec(),
        sync: opts.node.sync.to_string(),
        steps: lp.model.steps(),
        sim_time_s: lp.model.time(),
        wall_s: wall,
        steps_per_s: lp.model.steps() as f64 / wall.max(1e-9),
        final_outputs: lp.y.clone(),
        final_inputs: lp.u.clone(),
        commands_applied: lp.applied,
    };
    drop(lp);
    drop(grant);
    Ok(ModelReport {
        summary,
        process,
        log_rows,
    })
}

impl<M: Model, L: Link<Signals, Signals>> Turns for Loop<'_, M, L> {
    type Error = ModelNodeError;

    #[inline]
    fn turn(&mut self, turn: Turn) -> Result<Flow, ModelNodeError> {
        self.overruns = turn.overruns;
        match self.opts.node.sync {
            SyncMode::Lockstep => self.lockstep(turn),
            _ => self.free(turn),
        }
    }

    fn stopped(&mut self) -> Result<(), ModelNodeError> {
        if self.opts.node.sync != SyncMode::Lockstep {
            self.record();
        }
        self.publish(self.failsafe_flag() | flags::END_OF_RUN)?;
        Ok(())
    }
}

impl<M: Model, L: Link<Signals, Signals>> Loop<'_, M, L> {
    /// Refuses a broken, foreign, stale or replayed answer; counts gaps in its sequence.
    #[inline]
    fn admit(
        peer: &mut PeerBook,
        c: &Signals,
        (count, layout, session): (usize, u64, u64),
        awaited: std::ops::Range<u64>,
        events: &mut EventSink,
    ) -> bool {
        if let Err(why) = c.check(count, layout) {
            return peer.refuse_broken("Signals (inputs)", why, events);
        }
        if c.answer_session != session {
            return peer.refuse_stale("Signals (inputs answering another plant)", events);
        }
        if !awaited.contains(&c.answer_seq) {
            return peer.refuse_stale("Signals (inputs answering nothing awaited)", events);
        }
        if peer.see(c.session, c.seq, "controller", events) == Seen::Replayed {
            return peer.refuse_stale("Signals (inputs replayed)", events);
        }
        true
    }

    #[inline]
    fn expect(&self) -> (usize, u64, u64) {
        (self.u.len(), self.layout, self.session)
    }

    #[inline]
    fn publish(&mut self, extra: u32) -> Result<u64, ModelNodeError> {
        let seq = self.seq;
        let mut s = Signals::empty(self.layout);
        s.seq = seq;
        s.session = self.session;
        s.step = self.model.steps();
        s.sim_time = self.model.time();
        s.flags = self.flags(extra);
        s.set_values(&self.y[..self.y.len().min(MAX_SIGNALS)]);
        s.publish_ns = monotonic_ns();
        self.link.send(s)?;
        if self.opts.node.sync != SyncMode::Free && self.opts.node.wait != WaitStrategy::Spin {
            self.link.wake_peer()?;
        }
        self.seq += 1;
        Ok(seq)
    }

    #[inline]
    fn flags(&self, extra: u32) -> u32 {
        step_flags(
            &self.opts.timing,
            self.opts.node.sync,
            self.model.steps(),
            extra,
        )
    }

    #[inline]
    fn failsafe_flag(&self) -> u32 {
        self.failsafe.flag()
    }

    /// Takes an admitted answer's inputs, received at `now`.
    #[inline]
    fn apply(&mut self, c: &Signals, now: u64) {
        self.u.copy_from_slice(c.values());
        self.applied += 1;
        self.latency.record(now.saturating_sub(c.answer_publish_ns));
        self.controller_compute.record(c.compute_ns);
        self.commands.fresh(now);
        self.last_applied = c.answer_seq;
    }

    /// The log row of the current step: the outputs at t, the inputs applied from t.
    #[inline]
    fn record(&mut self) {
        if let Some(rows) = &mut self.rows {
            let n = self.y.len();
            self.row[..n].copy_from_slice(&self.y);
            self.row[n..].copy_from_slice(&self.u);
            rows.push(self.model.steps(), self.model.time(), &self.row);
        }
    }

    /// One step of the model with the inputs held.
    #[inline]
    fn step(&mut self) -> Result<(), ModelNodeError> {
        self.model
            .step(&self.u, &mut self.y)
            .map_err(|e| ModelNodeError::Model {
                model: self.model.name().to_owned(),
                source: Box::new(e),
            })
    }

    #[inline]
    fn status(&mut self, now: u64) {
        if !self.status.due(now) {
            return;
        }
        self.peer.tell_frames(&self.link, &mut self.events);
        self.events.emit(LoopEvent::Status(Status {
            sim_time: self.model.time(),
            steps: self.model.steps(),
            overruns: self.overruns.unwrap_or(0),
            late: self.commands.late(),
            longest_gap_ns: self.commands.longest_gap(now),
            stale: self.peer.stale(),
            rejected: self.peer.rejected(&self.link),
            failsafe: self.failsafe.active(),
            failsafe_entries: self.failsafe.entries(),
            commands_applied: self.applied,
            position_error_m: None,
            z_m: None,
        }));
    }

    /// Signals k out, the answer in (control ticks only), one step.
    #[inline]
    fn lockstep(&mut self, turn: Turn) -> Result<Flow, ModelNodeError> {
        let k = self.model.steps();
        let seq = self.publish(0)?;
        if let Some(prev) = self.last_start {
            self.times.period.record(turn.woke_ns - prev);
        }
        self.last_start = Some(turn.woke_ns);
        if k.is_multiple_of(self.opts.timing.ratio) {
            let expect = self.expect();
            let (link, peer, events) = (&self.link, &mut self.peer, &mut self.events);
            let got = wait_for(
                link,
                self.opts.node.wait,
                self.timeout_ns,
                self.shutdown,
                |m| Self::admit(peer, m, expect, seq..seq + 1, events),
            )?;
            match got {
                Waited::Got(c) => self.apply(&c, monotonic_ns()),
                Waited::TimedOut => {
                    return Err(ModelNodeError::LockstepTimeout {
                        seq,
                        step: k,
                        sim_time: self.model.time(),
                        waited_ms: self.timeout_ns / 1_000_000,
                    });
                }
                Waited::Interrupted => {
                    self.publish(flags::END_OF_RUN)?;
                    return Ok(Flow::End("signal"));
                }
            }
        }
        self.record();
        if k >= self.opts.timing.steps {
            return Ok(Flow::End("completed"));
        }
        self.status(turn.woke_ns);
        self.step()?;
        self.times.step.record(monotonic_ns() - turn.woke_ns);
        Ok(Flow::Go)
    }

    /// Free, before the loop: the first Signals again and again until an answer comes. False
    /// if a signal came first.
    fn arm(&mut self) -> Result<bool, ModelNodeError> {
        let since = monotonic_ns();
        let first = loop {
            let seq = self.publish(0)?;
            let expect = self.expect();
            let (link, peer, events) = (&self.link, &mut self.peer, &mut self.events);
            let got = wait_for(
                link,
                WaitStrategy::Sleep,
                ARMING_REPUBLISH.as_nanos() as u64,
                self.shutdown,
                |m| Self::admit(peer, m, expect, 0..seq + 1, events),
            )?;
            match got {
                Waited::Got(c) => break c,
                Waited::Interrupted => return Ok(false),
                Waited::TimedOut => {
                    let waited = (monotonic_ns() - since) as f64 / 1e9;
                    if !self.link.peer_present()
                        || waited > self.opts.node.peer_timeout.as_secs_f64()
                    {
                        return Err(ModelNodeError::NoFirstCommand {
                            waited,
                            topic: self.opts.node.topics.inputs(),
                        });
                    }
                }
            }
        };
        self.apply(&first, monotonic_ns());
        self.events.emit(LoopEvent::Armed {
            sim_time: self.model.time(),
        });
        Ok(true)
    }

    /// Free: the newest fresh answer wins; older, foreign and too-old ones are counted.
    #[inline]
    fn free(&mut self, turn: Turn) -> Result<Flow, ModelNodeError> {
        let now = turn.woke_ns;
        let k = self.model.steps();
        let ratio = self.opts.timing.ratio;
        let mut fresh: Option<Signals> = None;
        let awaited = self.last_applied..self.seq;
        let expect = self.expect();
        while let Some(c) = self.link.receive()? {
            if !Self::admit(
                &mut self.peer,
                &c,
                expect,
                awaited.clone(),
                &mut self.events,
            ) {
                continue;
            }
            if now.saturating_sub(c.publish_ns) > self.timeout_ns {
                self.peer
                    .refuse_stale("Signals (inputs too old)", &mut self.events);
                continue;
            }
            fresh = Some(c);
        }
        match fresh {
            Some(c) => {
                self.failsafe
                    .fresh(now, self.model.time(), &mut self.events);
                self.fresh_since_tick = true;
                self.apply(&c, now);
            }
            None => {
                let zero = self.opts.failsafe == FailsafeMode::Zero;
                let gap = self.commands.gap(now);
                let t = self.model.time();
                if self
                    .failsafe
                    .silent(now, gap, self.timeout_ns, zero, t, &mut self.events)
                    && zero
                {
                    self.u.copy_from_slice(&self.u_start);
                }
            }
        }
        if k.is_multiple_of(ratio) {
            if !self.fresh_since_tick {
                self.commands.late_tick();
            }
            self.fresh_since_tick = false;
        }
        self.record();
        self.publish(self.failsafe_flag())?;
        if k >= self.opts.timing.steps {
            return Ok(Flow::End("completed"));
        }
        self.status(now);
        self.step()?;
        Ok(Flow::Go)
    }
}
