//! The plant process: the plant stepped in a fixed-rate loop, publishing State and taking
//! RotorCommand over iceoryx2, with a watchdog on the commands.
//!
//! * `lockstep`: the plant is the clock. It publishes State k, waits for the command answering
//!   it (control ticks only), integrates one step: the trajectory of `hil sim`, bit for bit.
//!   Flat out, or paced at real time.
//! * `free`, `triggered`: a real-time loop at the plant rate that holds the newest command. No
//!   fresh command for `cmd_timeout` puts the plant in failsafe (`hold` the last command, or
//!   `zero` the rotors) until fresh commands come back.
//!
//! The loop allocates nothing, locks nothing and logs nothing: events go to a logger thread and
//! log rows to a writer thread, through wait-free rings.

use std::str::FromStr;
use std::time::Duration;

use hil_link::link::Link;
use hil_link::messages::{RotorCommand, State as StateMsg, flags, new_session};
use hil_link::waiting::{Waited, wait_for};
use hil_loop::clock::monotonic_ns;
use hil_loop::freshness::Freshness;
use hil_loop::histogram::LatencyHistogram;
use hil_loop::pacer::{Pacer, PacerConfig, WaitStrategy};
use hil_loop::rt::{self};
use hil_loop::shutdown::Shutdown;
use hil_loop::sync::SyncMode;
use hil_record::events::{EventSink, LoopEvent, Status};
use hil_record::flight_channels::StepFigures;
use hil_record::flight_stats::FlightStats;
pub use hil_record::log_writer::LogOptions;
use hil_record::log_writer::RowSink;
use hil_record::report::{FlightSummary, ProcessFigures};
use hil_reference::RefSample;
use thiserror::Error;

use hil_node::connect::{BodySide, OnLink};
use hil_node::drive::{Ended, Flow, Turn, Turns, drive};
use hil_node::error::NodeError;
use hil_node::failsafe::Failsafe;
use hil_node::figures::{LoopEnd, LoopMeter, LoopTimes};
use hil_node::options::NodeOptions;
use hil_node::peer::{PeerBook, PeerWait, Seen, wait_for_peer};
use hil_node::recorder::Recorder;
use hil_node::status::StatusTimer;
use hil_node::step_flags::step_flags;

use crate::body::{self, BodyOptions};
use crate::plant::{Plant, PlantError};

/// What the plant does without fresh commands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FailsafeMode {
    /// Keep the last command (zero-order hold).
    #[default]
    Hold,
    /// Stop the rotors.
    Zero,
}

#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("unknown failsafe `{0}`: expected hold or zero")]
pub struct UnknownFailsafe(pub String);

impl FromStr for FailsafeMode {
    type Err = UnknownFailsafe;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "hold" => Ok(Self::Hold),
            "zero" => Ok(Self::Zero),
            other => Err(UnknownFailsafe(other.to_owned())),
        }
    }
}

/// Everything the plant process is run with.
#[derive(Debug, Clone)]
pub struct PlantNodeOptions {
    /// Where it meets the controller, how it keeps time, what it records.
    pub node: NodeOptions,
    /// Lockstep only: pace the steps at the plant rate instead of flat out.
    pub realtime: bool,
    /// The body, its reference and rates, and the law flying it.
    pub body: BodyOptions,
    /// No fresh command for this long: the controller is lost, failsafe (free, triggered), or an
    /// error (lockstep). A command that only misses its tick is late, held, and counted.
    pub cmd_timeout: Duration,
    pub failsafe: FailsafeMode,
}

#[derive(Debug, Error)]
pub enum PlantNodeError {
    #[error(transparent)]
    Node(NodeError),
    #[error(transparent)]
    Plant(#[from] PlantError),
    #[error(
        "no controller after {waited:.1} s: nothing publishes on `{topic}` (start `hil controller \
         --run-id {run_id}` with the same --iox2-prefix)"
    )]
    NoController {
        waited: f64,
        topic: String,
        run_id: String,
    },
    #[error(
        "no first RotorCommand on `{topic}` after {waited:.1} s: a controller is connected but \
         does not answer (or has died)"
    )]
    NoFirstCommand { waited: f64, topic: String },
    #[error(
        "lockstep: no RotorCommand answering State {seq} (plant step {step}, t = {sim_time:.3} s) \
         within {waited_ms} ms (--cmd-timeout): the controller stalled or died"
    )]
    LockstepTimeout {
        seq: u64,
        step: u64,
        sim_time: f64,
        waited_ms: u64,
    },
}

hil_node::node_error!(PlantNodeError);

/// What the plant reports at the end of its run.
#[derive(Debug, Clone)]
pub struct PlantReport {
    pub summary: FlightSummary,
    pub process: ProcessFigures,
    /// Rows written to the run log.
    pub log_rows: Option<u64>,
}

/// How often the unarmed plant republishes State 0 while it waits for the first command.
const ARMING_REPUBLISH: Duration = Duration::from_millis(10);

/// Counters of the loop, apart from the ports so that a closure may count while a port waits.
#[derive(Debug, Default)]
struct Counters {
    /// The controller's commands: their sequence, those refused.
    peer: PeerBook,
    /// Fresh commands applied to the body.
    applied: u64,
}

impl Counters {
    /// Refuses bad or stale commands; counts gaps in a controller session's sequence.
    /// `awaited`: the States of this session a command may still answer (from the one applied
    /// or awaited to the newest published); one answering any other is stale, and so is one
    /// whose sequence number does not increase within its controller session (a replay). Both
    /// are refused before the sequence bookkeeping, which they must not move.
    #[inline]
    fn admit(
        &mut self,
        c: &RotorCommand,
        session: u64,
        awaited: std::ops::Range<u64>,
        events: &mut EventSink,
    ) -> bool {
        let p = &mut self.peer;
        if let Err(why) = c.check() {
            return p.refuse_broken("RotorCommand", why, events);
        }
        if c.state_session != session {
            return p.refuse_stale("RotorCommand (another plant's)", events);
        }
        if !awaited.contains(&c.state_seq) {
            return p.refuse_stale("RotorCommand (answering no State awaited)", events);
        }
        if p.see(c.session, c.seq, "controller", events) == Seen::Replayed {
            return p.refuse_stale("RotorCommand (replayed sequence number)", events);
        }
        true
    }
}

struct Loop<'a, L: Link<StateMsg, RotorCommand>> {
    opts: &'a PlantNodeOptions,
    shutdown: &'a Shutdown,
    link: L,
    plant: Plant,
    stats: FlightStats,
    rows: Option<RowSink>,
    events: EventSink,
    c: Counters,
    session: u64,
    seq: u64,
    /// `--cmd-timeout` (ns).
    timeout_ns: u64,
    latency: LatencyHistogram,
    /// The `compute_ns` each applied command says it took: the controller's compute, whatever
    /// its language, seen from the plant.
    controller_compute: LatencyHistogram,
    /// Used when no pacer runs (lockstep flat out).
    times: LoopTimes,
    /// Lockstep: when the last turn started.
    last_start: Option<u64>,
    /// Fresh commands: late ticks, gaps.
    commands: Freshness,
    /// Free, triggered: the State the last command applied answered, since when the plant is
    /// in failsafe, and whether a fresh command came since the last control tick.
    last_applied_state: u64,
    failsafe: Failsafe,
    fresh_since_tick: bool,
    status: StatusTimer,
    /// For the recording: how late this tick woke, the pacer's overruns so far, and the latency
    /// and the controller's compute of the command applied last.
    tick_late_ns: Option<u64>,
    overruns: Option<u64>,
    applied_figures: Option<(u64, u64)>,
}

/// Runs the plant process until the flight ends, a signal arrives or the peer fails.
pub fn run(opts: &PlantNodeOptions, shutdown: &Shutdown) -> Result<PlantReport, PlantNodeError> {
    opts.node
        .connect::<BodySide, _>("plant", OnPlantLink { opts, shutdown })?
}

/// The plant's loop, handed whichever link the transport gave.
struct OnPlantLink<'a> {
    opts: &'a PlantNodeOptions,
    shutdown: &'a Shutdown,
}

impl OnLink<StateMsg, RotorCommand> for OnPlantLink<'_> {
    type Output = Result<PlantReport, PlantNodeError>;
    fn on<L: Link<StateMsg, RotorCommand>>(self, link: L) -> Self::Output {
        run_on(link, self.opts, self.shutdown)
    }
}

/// The plant process on one link.
fn run_on<L: Link<StateMsg, RotorCommand>>(
    link: L,
    opts: &PlantNodeOptions,
    shutdown: &Shutdown,
) -> Result<PlantReport, PlantNodeError> {
    let plant = body::at_start(&opts.body)?;
    let lockstep = opts.node.sync == SyncMode::Lockstep;
    // Flat out, the loop has no deadline to keep and may wait for the writer.
    let paced = !lockstep || opts.realtime;
    let (recorder, mut events, rows) = Recorder::start(
        "plant",
        opts.node.log.as_ref(),
        opts.node.recording.as_ref(),
        !paced,
    )?;

    let waited = match wait_for_peer(
        &link,
        shutdown,
        opts.node.peer_timeout,
        "plant",
        "controller",
        &opts.node.topics.rotor_cmd(),
    ) {
        PeerWait::Present => true,
        PeerWait::Signal => false,
        PeerWait::TimedOut { waited_s } => {
            return Err(PlantNodeError::NoController {
                waited: waited_s,
                topic: opts.node.topics.rotor_cmd(),
                run_id: opts.node.topics.run_id.to_string(),
            });
        }
    };
    if waited {
        events.emit(LoopEvent::PeerFound { peer: "controller" });
    } else {
        tracing::info!("plant: stopped by a signal before the controller came");
    }
    let grant = rt::apply(&opts.node.rt)?;
    grant.log();

    let mut lp = Loop {
        opts,
        shutdown,
        link,
        plant,
        stats: FlightStats::new(opts.body.timing.duration_s),
        rows,
        events,
        c: Counters::default(),
        session: new_session(),
        seq: 0,
        timeout_ns: opts.cmd_timeout.as_nanos() as u64,
        latency: LatencyHistogram::new(),
        controller_compute: LatencyHistogram::new(),
        times: LoopTimes::default(),
        last_start: None,
        commands: Freshness::new(),
        last_applied_state: 0,
        failsafe: Failsafe::default(),
        fresh_since_tick: true,
        status: StatusTimer::default(),
        tick_late_ns: None,
        overruns: None,
        applied_figures: None,
    };
    let mut pacer = Pacer::new(PacerConfig::new(
        opts.body.timing.period_ns(),
        opts.node.wait,
    ))?;
    let started = monotonic_ns();
    let meter = LoopMeter::start();
    let ended = if waited && (lockstep || lp.arm()?) {
        tracing::info!(
            "plant: flying ({}{}, {} Hz, {} s)",
            opts.node.sync,
            match (lockstep, paced) {
                (true, true) => ", real time",
                (true, false) => ", flat out",
                _ => "",
            },
            opts.body.timing.plant_rate_hz,
            opts.body.timing.duration_s
        );
        let ended = drive(&mut lp, paced.then_some(&mut pacer), shutdown)?;
        lp.failsafe.finish(monotonic_ns());
        ended
    } else {
        Ended::before_loop("signal")
    };
    let wall = (monotonic_ns() - started) as f64 / 1e9;

    let recorded = recorder.finish(&lp.events, lp.rows.take(), ended.how)?;
    let log_rows = recorded.log_rows;
    let mut process = LoopEnd {
        node: &opts.node,
        ended,
        steps: lp.plant.steps(),
        pacer: pacer.stats(),
        paced,
        times: &lp.times,
        peer: &lp.commands,
        lost_timeout: opts.cmd_timeout,
        rejected: lp.c.peer.rejected(&lp.link),
        dropped: lp.c.peer.dropped(),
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
    process.stale_commands = Some(lp.c.peer.stale());
    process.late_commands = Some(lp.commands.late());
    process.failsafe_entries = Some(lp.failsafe.entries());
    process.failsafe_exits = Some(lp.failsafe.exits());
    process.longest_failsafe_ns = Some(lp.failsafe.longest_ns());
    let summary = opts.body.summary(&lp.plant, &lp.stats, wall);
    drop(lp);
    drop(grant);
    Ok(PlantReport {
        summary,
        process,
        log_rows,
    })
}

/// The plant's turn: one step of the body, in lockstep with the controller or on the plant's
/// own clock.
impl<L: Link<StateMsg, RotorCommand>> Turns for Loop<'_, L> {
    type Error = PlantNodeError;

    #[inline]
    fn turn(&mut self, turn: Turn) -> Result<Flow, PlantNodeError> {
        self.tick_late_ns = turn.late_ns;
        self.overruns = turn.overruns;
        match self.opts.node.sync {
            SyncMode::Lockstep => self.lockstep(turn),
            SyncMode::Free | SyncMode::Triggered => self.free(turn),
        }
    }

    fn stopped(&mut self) -> Result<(), PlantNodeError> {
        if self.opts.node.sync != SyncMode::Lockstep {
            // The state the last step reached is logged too: the log ends where the body is.
            self.record();
        }
        self.publish(self.failsafe_flag() | flags::END_OF_RUN)?;
        Ok(())
    }
}

impl<L: Link<StateMsg, RotorCommand>> Loop<'_, L> {
    /// Publishes the State of the current step, written in place into a loaned sample.
    #[inline]
    fn publish(&mut self, extra_flags: u32) -> Result<u64, PlantNodeError> {
        let k = self.plant.steps();
        let f = self.state_flags(extra_flags);
        let seq = self.seq;
        self.link.send(StateMsg {
            seq,
            session: self.session,
            step: k,
            sim_time: self.plant.time(),
            publish_ns: monotonic_ns(),
            flags: f,
            _reserved: 0,
            // What the controller measures: with a measurement delay or noise, not the truth.
            x: *self.plant.measured_state(),
            omega: *self.plant.rotor_speeds(),
        })?;
        // The event (a syscall) is for a controller that sleeps until the State comes: in
        // lockstep and triggered, unless both spin. A free controller reads on its own clock.
        if self.opts.node.sync != SyncMode::Free && self.opts.node.wait != WaitStrategy::Spin {
            self.link.wake_peer()?;
        }
        self.seq += 1;
        Ok(seq)
    }

    /// The flags of the State of the current step, with `extra`.
    #[inline]
    fn state_flags(&self, extra: u32) -> u32 {
        step_flags(
            &self.opts.body.timing,
            self.opts.node.sync,
            self.plant.steps(),
            extra,
        )
    }

    /// `FAILSAFE` while the plant is in failsafe.
    #[inline]
    fn failsafe_flag(&self) -> u32 {
        self.failsafe.flag()
    }

    #[inline]
    fn apply(&mut self, c: &RotorCommand) {
        // Checked by `admit`: finite and in range, so the plant takes it.
        let _ = self.plant.set_rotor_command(c.omega);
        self.stats.control_update(c.flags & flags::SATURATED != 0);
        self.c.applied += 1;
        if self.rows.is_some() {
            self.applied_figures = Some((
                monotonic_ns().saturating_sub(c.state_publish_ns),
                c.compute_ns,
            ));
        }
    }

    /// A command taken at `now`: its latency and the controller's compute go in the histograms.
    #[inline]
    fn took(&mut self, c: &RotorCommand, now: u64) {
        self.latency.record(now.saturating_sub(c.state_publish_ns));
        self.controller_compute.record(c.compute_ns);
    }

    /// Every 100 ms ([`StatusTimer`]): the loop's figures so far, for whoever watches the events.
    #[inline]
    fn status(&mut self, now: u64) {
        if !self.status.due(now) {
            return;
        }
        // Frames the link refused since the last look (garbage on the key expression): one event.
        self.c.peer.tell_frames(&self.link, &mut self.events);
        self.events.emit(LoopEvent::Status(Status {
            overruns: self.overruns.unwrap_or(0),
            late: self.commands.late(),
            longest_gap_ns: self.commands.longest_gap(now),
            stale: self.c.peer.stale(),
            rejected: self.c.peer.rejected(&self.link),
            failsafe: self.failsafe.active(),
            failsafe_entries: self.failsafe.entries(),
            commands_applied: self.c.applied,
            ..body::status(&self.plant, &self.stats)
        }));
    }

    /// The figures and the log row of the current step; true if the flight has blown up.
    #[inline]
    fn record(&mut self) -> bool {
        let r = self.opts.body.reference.sample(self.plant.time());
        self.record_with(&r)
    }

    /// [`Loop::record`] with the reference at the current time already sampled.
    #[inline]
    fn record_with(&mut self, r: &RefSample) -> bool {
        let flags = self.state_flags(self.failsafe_flag());
        if let Some(rows) = &mut self.rows {
            let applied = self.applied_figures.take();
            rows.note(
                flags,
                None,
                StepFigures {
                    wake_late_ns: self.tick_late_ns,
                    latency_ns: applied.map(|a| a.0),
                    compute_ns: applied.map(|a| a.1),
                    overruns: self.overruns,
                    late: self.commands.late(),
                },
            );
        }
        body::record_step(&self.plant, r, &mut self.stats, self.rows.as_mut())
    }

    /// The lockstep turn: State k out, the command answering it in (control ticks only), one
    /// step.
    #[inline]
    fn lockstep(&mut self, turn: Turn) -> Result<Flow, PlantNodeError> {
        let iter_start = turn.woke_ns;
        let k = self.plant.steps();
        let seq = self.publish(0)?;
        // Bookkeeping while the controller computes, off the round trip's critical path.
        if let Some(prev) = self.last_start {
            self.times.period.record(iter_start - prev);
        }
        self.last_start = Some(iter_start);
        let r = self.opts.body.reference.sample(self.plant.time());
        if k.is_multiple_of(self.opts.body.timing.ratio) {
            let (session, link, c, events) =
                (self.session, &self.link, &mut self.c, &mut self.events);
            let got = wait_for(
                link,
                self.opts.node.wait,
                self.timeout_ns,
                self.shutdown,
                |m| c.admit(m, session, seq..seq + 1, events) && m.state_seq == seq,
            )?;
            match got {
                Waited::Got(cmd) => {
                    let now = monotonic_ns();
                    self.took(&cmd, now);
                    self.commands.fresh(now);
                    self.apply(&cmd);
                }
                Waited::TimedOut => {
                    return Err(PlantNodeError::LockstepTimeout {
                        seq,
                        step: k,
                        sim_time: self.plant.time(),
                        waited_ms: self.timeout_ns / 1_000_000,
                    });
                }
                Waited::Interrupted => {
                    self.publish(flags::END_OF_RUN)?;
                    return Ok(Flow::End("signal"));
                }
            }
        }
        if self.record_with(&r) {
            self.publish(flags::END_OF_RUN | flags::DIVERGED)?;
            return Ok(Flow::End("diverged"));
        }
        if k >= self.opts.body.timing.steps {
            return Ok(Flow::End("completed"));
        }
        self.status(iter_start);
        self.plant.step();
        self.times.step.record(monotonic_ns() - iter_start);
        Ok(Flow::Go)
    }

    /// Free and triggered, before the loop: unarmed until the controller answers, State 0 is
    /// published again and again until a command comes. False if a signal came first.
    fn arm(&mut self) -> Result<bool, PlantNodeError> {
        let arming_since = monotonic_ns();
        let first = loop {
            let seq = self.publish(0)?;
            let (session, link, c, events) =
                (self.session, &self.link, &mut self.c, &mut self.events);
            let got = wait_for(
                link,
                WaitStrategy::Sleep,
                ARMING_REPUBLISH.as_nanos() as u64,
                self.shutdown,
                |m| c.admit(m, session, 0..seq + 1, events),
            )?;
            match got {
                Waited::Got(cmd) => break cmd,
                Waited::Interrupted => return Ok(false),
                Waited::TimedOut => {
                    let waited = (monotonic_ns() - arming_since) as f64 / 1e9;
                    if !self.link.peer_present()
                        || waited > self.opts.node.peer_timeout.as_secs_f64()
                    {
                        return Err(PlantNodeError::NoFirstCommand {
                            waited,
                            topic: self.opts.node.topics.rotor_cmd(),
                        });
                    }
                }
            }
        };
        self.apply(&first);
        self.commands.fresh(monotonic_ns());
        self.last_applied_state = first.state_seq;
        self.events.emit(LoopEvent::Armed {
            sim_time: self.plant.time(),
        });
        Ok(true)
    }

    /// Drains the commands that arrived: the newest fresh one, or none. Foreign, older and
    /// too-old commands are counted as stale and not applied.
    #[inline]
    fn take_fresh(&mut self, now: u64) -> Result<Option<RotorCommand>, PlantNodeError> {
        let mut fresh: Option<RotorCommand> = None;
        let awaited = self.last_applied_state..self.seq;
        while let Some(cmd) = self.link.receive()? {
            if !self
                .c
                .admit(&cmd, self.session, awaited.clone(), &mut self.events)
            {
                continue;
            }
            if now.saturating_sub(cmd.publish_ns) > self.timeout_ns {
                self.c.peer.refuse_stale("RotorCommand", &mut self.events);
                continue;
            }
            self.took(&cmd, now);
            fresh = Some(cmd);
        }
        Ok(fresh)
    }

    /// The turn of `free` and `triggered`, on the plant's clock.
    ///
    /// A control tick with no fresh command since the one before is *late*: the plant holds the
    /// last command (as it does between ticks anyway) and counts it. Only a silence longer than
    /// `cmd_timeout` means the controller is lost: failsafe, until fresh commands come back.
    #[inline]
    fn free(&mut self, turn: Turn) -> Result<Flow, PlantNodeError> {
        let now = turn.woke_ns;
        let k = self.plant.steps();
        let ratio = self.opts.body.timing.ratio;
        // The newest fresh command wins; older and foreign ones are counted, not applied.
        let mut fresh = self.take_fresh(now)?;
        let mut published = false;
        if self.opts.node.sync == SyncMode::Triggered && k.is_multiple_of(ratio) {
            // Ask, and apply the answer in this very step if it comes within half a step.
            let seq = self.publish(self.failsafe_flag())?;
            published = true;
            let answer_budget = self.opts.body.timing.period_ns() / 2;
            let (session, link, c, events, from) = (
                self.session,
                &self.link,
                &mut self.c,
                &mut self.events,
                self.last_applied_state,
            );
            let got = wait_for(
                link,
                self.opts.node.wait,
                answer_budget,
                self.shutdown,
                |m| c.admit(m, session, from..seq + 1, events) && m.state_seq == seq,
            )?;
            if let Waited::Got(cmd) = got {
                self.took(&cmd, monotonic_ns());
                fresh = Some(cmd);
            }
        }
        let now = if published { monotonic_ns() } else { now };
        match fresh {
            Some(cmd) => {
                self.failsafe
                    .fresh(now, self.plant.time(), &mut self.events);
                self.commands.fresh(now);
                self.fresh_since_tick = true;
                self.last_applied_state = cmd.state_seq;
                self.apply(&cmd);
            }
            None => {
                let zero = self.opts.failsafe == FailsafeMode::Zero;
                let gap = self.commands.gap(now);
                let t = self.plant.time();
                if self
                    .failsafe
                    .silent(now, gap, self.timeout_ns, zero, t, &mut self.events)
                    && zero
                {
                    let _ = self.plant.set_rotor_command([0.0; 4]);
                }
            }
        }
        if k.is_multiple_of(ratio) {
            if !self.fresh_since_tick {
                self.commands.late_tick();
            }
            self.fresh_since_tick = false;
        }
        let diverged = self.record();
        let fs = self.failsafe_flag();
        if diverged {
            self.publish(fs | flags::END_OF_RUN | flags::DIVERGED)?;
            return Ok(Flow::End("diverged"));
        }
        if !published {
            self.publish(fs)?;
        } else if k >= self.opts.body.timing.steps {
            // The asking State was the last: say so once more, with the end flag set.
            self.publish(fs | flags::END_OF_RUN)?;
        }
        if k >= self.opts.body.timing.steps {
            return Ok(Flow::End("completed"));
        }
        self.status(now);
        self.plant.step();
        Ok(Flow::Go)
    }
}
