//! The bridge process: it takes the plant's place on the iceoryx2 topics, so `hil controller`
//! cannot tell the difference, and speaks MAVLink HIL or ArduPilot's SITL JSON to a real vehicle
//! or an external simulator over UDP or a serial port.
//!
//! * `free`: each vehicle state is published as it arrives, stamped with the peer's time; the
//!   newest command goes out at the control rate.
//! * `lockstep`: one state in, one command out; the peer's time stamps drive simulated time, as
//!   PX4's lockstep does.
//!
//! Safety: the bridge starts disarmed (motors off until the controller's first command). No
//! fresh command for `cmd_timeout` → motors off, and disarmed until fresh commands have flowed
//! again for [`REARM_COMMANDS`] in a row. No vehicle state for `state_timeout` → a State marked
//! [`flags::INVALID`] is published and the motors go off. Every malformed, foreign or stale frame
//! is dropped and counted, never forwarded.

use std::net::SocketAddr;
use std::time::Duration;

use hil_link::ipc::IpcOptions;
use hil_link::link::{Link, Transport, ZenohEndpoints};
use hil_link::messages::{RotorCommand, State as StateMsg, flags, new_session};
use hil_link::topics::Topics;
use hil_link::waiting::{Waited, wait_for};
use hil_loop::alloc_count;
use hil_loop::clock::monotonic_ns;
use hil_loop::histogram::LatencyHistogram;
use hil_loop::pacer::WaitStrategy;
use hil_loop::shutdown::Shutdown;
use hil_loop::sync::SyncMode;
use hil_node::connect::{BodySide, OnLink, connect};
use hil_node::drive::{Flow, Turn, Turns, drive};
use hil_node::error::NodeError;
use hil_node::status::StatusTimer;
use hil_record::events::{EventSink, LoopEvent, Status, spawn_logger};
use serde::Serialize;
use thiserror::Error;

use crate::codec::{BridgeCodec, Protocol};
use crate::frames::Origin;
use crate::observation::{Actuation, DropCounts, Observation};
use crate::wire::{self, Wire, WireError};

/// Consecutive fresh commands that re-arm the bridge after a command failsafe.
pub const REARM_COMMANDS: u32 = 3;
/// While the vehicle is silent (free), motors off are resent this often (ns).
const LOST_RESEND_NS: u64 = 50_000_000;
/// Datagrams read at most between two looks for the controller while it has not come.
const PRE_CONTROLLER_READS: usize = 1024;
/// Largest datagram or serial chunk read at once.
const READ_BUF: usize = 4096;

#[derive(Debug, Clone)]
pub struct BridgeOptions {
    pub topics: Topics,
    pub ipc: IpcOptions,
    /// Where the controller is: iceoryx2 on this host (`None`), or Zenoh (two hosts).
    pub zenoh: Option<ZenohEndpoints>,
    /// `udp://HOST:PORT`, `udp-listen://HOST:PORT` or `serial:///dev/ttyX?baud=N`.
    pub link: String,
    pub bind: Option<SocketAddr>,
    pub protocol: Protocol,
    pub sync: SyncMode,
    pub wait: WaitStrategy,
    pub control_rate_hz: f64,
    pub omega_max: f64,
    pub cmd_timeout: Duration,
    pub state_timeout: Duration,
    pub peer_sysid: Option<u8>,
    pub origin: Origin,
    /// Stop once a state at or past this simulated time has been answered.
    pub duration_s: Option<f64>,
    /// How long to wait for the controller to appear.
    pub peer_timeout: Duration,
    /// Put the latency histogram whole into the report (for `hil bench`).
    pub export_histograms: bool,
    /// Real-time setup of the loop thread.
    pub rt: hil_loop::rt::RtRequest,
}

#[derive(Debug, Error)]
pub enum BridgeError {
    #[error(transparent)]
    Node(NodeError),
    #[error(transparent)]
    Wire(#[from] WireError),
}

hil_node::node_error!(BridgeError);

/// What the bridge reports at the end (`hil bridge --json`).
#[derive(Debug, Clone, Serialize)]
pub struct BridgeReport {
    pub pid: u32,
    pub protocol: &'static str,
    pub link: String,
    pub sync: String,
    /// Vehicle states accepted and published as State.
    pub states: u64,
    /// Commands sent to the vehicle (armed or not).
    pub actuations: u64,
    pub commands: u64,
    /// Frames or lines dropped by the decoder, by reason.
    pub drops: DropCounts,
    /// Datagrams from another address than the peer's.
    pub foreign_datagrams: u64,
    pub rejected_commands: u64,
    pub stale_commands: u64,
    /// Command failsafes (motors off, disarmed) and re-arms.
    pub failsafe_entries: u64,
    pub rearms: u64,
    /// Times the vehicle went silent for `state_timeout` (State published invalid).
    pub state_timeouts: u64,
    /// Vehicle states that came while no controller was there yet and were superseded by a
    /// newer one before it came: read (so that the wire is drained and its garbage counted
    /// from the start), dropped and counted here. The newest is kept for the controller: a
    /// lockstep simulator sends its first state once and waits for the answer.
    pub states_before_controller: u64,
    /// How many events of each kind the bridge had (`failsafe_entered`, `rearmed`, ...).
    pub events: std::collections::BTreeMap<String, u64>,
    /// Vehicle state received → the command answering it sent (lockstep), ns.
    pub latency_ns: hil_loop::histogram::LatencySummary,
    pub loop_allocations: Option<u64>,
    pub ended: String,
    /// Every histogram whole (base64 V2), when asked for (`--histograms`): for `hil bench`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub histograms: Option<std::collections::BTreeMap<String, String>>,
}

/// Motor state of the bridge.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Arming {
    /// No command yet, or a failsafe: motors off; `fresh` counts commands toward re-arming.
    Disarmed {
        fresh: u32,
        ever_armed: bool,
    },
    Armed,
}

struct Bridge<'a, L: Link<StateMsg, RotorCommand>> {
    opts: &'a BridgeOptions,
    shutdown: &'a Shutdown,
    link: L,
    wire: Box<dyn Wire>,
    codec: BridgeCodec,
    out: Vec<u8>,
    session: u64,
    seq: u64,
    last_obs: Option<Observation>,
    last_obs_ns: u64,
    state_lost: bool,
    arming: Arming,
    last_cmd: Option<RotorCommand>,
    last_fresh_cmd_ns: u64,
    last_cmd_seq: Option<(u64, u64)>,
    sent_omega: [f64; 4],
    latency: LatencyHistogram,
    oversized: u64,
    events: EventSink,
    /// When the bridge went into its failsafe (disarmed after having been armed).
    failsafe_since: Option<u64>,
    status: StatusTimer,
    /// What the wire is read into.
    buf: Vec<u8>,
    /// The newest vehicle state read before the controller came, for its first turn.
    pending: Option<Observation>,
    due: Due,
    r: BridgeReport,
}

/// When the bridge next says what it says on its own clock (`CLOCK_MONOTONIC` ns).
#[derive(Debug, Clone, Copy, Default)]
struct Due {
    /// ArduPilot's physics waits for a first (idle) servo packet; it is sent again until the
    /// first state comes, in case the physics started after us.
    start: u64,
    /// Free: the next command to the vehicle, at the control rate.
    send: u64,
    heartbeat: u64,
    /// While the vehicle is silent (free): the next motors-off.
    lost_send: u64,
    /// What the last HEARTBEAT said: a change of arming is told at once, not up to 1 s late.
    told_armed: bool,
}

const EVENT_RING: usize = 1024;

/// Runs the bridge until a signal, its duration, or a failure of a link.
pub fn run(opts: &BridgeOptions, shutdown: &Shutdown) -> Result<BridgeReport, BridgeError> {
    let wire = wire::open(&opts.link, opts.bind)?;
    tracing::info!("bridge: {} over {}", opts.protocol.name(), wire.describe());
    let transport = match &opts.zenoh {
        None => Transport::Iceoryx2,
        Some(ends) => Transport::Zenoh(ends.clone()),
    };
    connect::<BodySide, _>(
        "bridge",
        &transport,
        &opts.topics,
        &opts.ipc,
        opts.sync == SyncMode::Lockstep,
        OnBridgeLink {
            wire,
            opts,
            shutdown,
        },
    )?
}

/// The bridge's loop, handed whichever link the transport gave.
struct OnBridgeLink<'a> {
    wire: Box<dyn Wire>,
    opts: &'a BridgeOptions,
    shutdown: &'a Shutdown,
}

impl OnLink<StateMsg, RotorCommand> for OnBridgeLink<'_> {
    type Output = Result<BridgeReport, BridgeError>;
    fn on<L: Link<StateMsg, RotorCommand>>(self, link: L) -> Self::Output {
        run_on(link, self.wire, self.opts, self.shutdown)
    }
}

/// The bridge on one link to the controller.
fn run_on<L: Link<StateMsg, RotorCommand>>(
    link: L,
    wire: Box<dyn Wire>,
    opts: &BridgeOptions,
    shutdown: &Shutdown,
) -> Result<BridgeReport, BridgeError> {
    let (events, logger) = spawn_logger("bridge", EVENT_RING);
    let mut b = Bridge {
        opts,
        shutdown,
        link,
        codec: BridgeCodec::new(
            opts.protocol,
            opts.peer_sysid,
            opts.origin,
            opts.control_rate_hz,
        ),
        out: Vec::with_capacity(READ_BUF),
        session: new_session(),
        seq: 0,
        last_obs: None,
        last_obs_ns: monotonic_ns(),
        state_lost: false,
        arming: Arming::Disarmed {
            fresh: 0,
            ever_armed: false,
        },
        last_cmd: None,
        last_fresh_cmd_ns: 0,
        last_cmd_seq: None,
        sent_omega: [0.0; 4],
        latency: LatencyHistogram::new(),
        oversized: 0,
        events,
        failsafe_since: None,
        status: StatusTimer::default(),
        buf: vec![0; READ_BUF],
        pending: None,
        due: Due::default(),
        r: BridgeReport {
            pid: std::process::id(),
            protocol: opts.protocol.name(),
            link: wire.describe(),
            sync: opts.sync.to_string(),
            states: 0,
            actuations: 0,
            commands: 0,
            drops: DropCounts::default(),
            foreign_datagrams: 0,
            rejected_commands: 0,
            stale_commands: 0,
            failsafe_entries: 0,
            rearms: 0,
            state_timeouts: 0,
            states_before_controller: 0,
            events: Default::default(),
            latency_ns: Default::default(),
            loop_allocations: None,
            ended: String::new(),
            histograms: None,
        },
        wire,
    };
    let ended = b.main_loop();
    b.r.events = logger.finish();
    b.r.ended = ended?.into();
    b.r.drops = b.codec.drops();
    b.r.drops.too_long += b.oversized;
    b.r.foreign_datagrams = b.wire.foreign();
    b.r.latency_ns = b.latency.summary();
    if opts.export_histograms {
        b.r.histograms = Some(hil_record::report::histogram_map(&[(
            "latency_ns",
            &b.latency,
        )]));
    }
    Ok(b.r)
}

impl<L: Link<StateMsg, RotorCommand>> Bridge<'_, L> {
    fn armed(&self) -> bool {
        self.arming == Arming::Armed
    }

    /// Takes a command from the controller into account: freshness, arming.
    #[inline]
    fn take_command(&mut self, c: &RotorCommand, now: u64) -> bool {
        if c.check().is_err() {
            self.r.rejected_commands += 1;
            return false;
        }
        if c.state_session != self.session {
            self.r.stale_commands += 1;
            return false;
        }
        if let Some((session, seq)) = self.last_cmd_seq {
            if session == c.session && c.seq <= seq {
                self.r.stale_commands += 1;
                return false;
            }
            if session != c.session {
                self.events
                    .emit(LoopEvent::PeerRestarted { peer: "controller" });
            }
        }
        self.last_cmd_seq = Some((c.session, c.seq));
        self.r.commands += 1;
        self.last_cmd = Some(*c);
        self.last_fresh_cmd_ns = now;
        self.arming = match self.arming {
            Arming::Armed => Arming::Armed,
            // The controller's first command arms at once.
            Arming::Disarmed {
                ever_armed: false, ..
            } => {
                self.events.emit(LoopEvent::Armed {
                    sim_time: c.sim_time,
                });
                Arming::Armed
            }
            Arming::Disarmed {
                fresh,
                ever_armed: true,
            } => {
                if fresh + 1 >= REARM_COMMANDS {
                    self.r.rearms += 1;
                    if let Some(since) = self.failsafe_since.take() {
                        self.events.emit(LoopEvent::FailsafeLeft {
                            sim_time: c.sim_time,
                            lasted_ns: now.saturating_sub(since),
                        });
                    }
                    self.events.emit(LoopEvent::Rearmed {
                        fresh_commands: REARM_COMMANDS,
                    });
                    Arming::Armed
                } else {
                    Arming::Disarmed {
                        fresh: fresh + 1,
                        ever_armed: true,
                    }
                }
            }
        };
        true
    }

    /// Command silence: motors off and disarmed until commands flow again.
    #[inline]
    fn check_command_silence(&mut self, now: u64) {
        let silent = now.saturating_sub(self.last_fresh_cmd_ns);
        if self.armed() && silent > self.opts.cmd_timeout.as_nanos() as u64 {
            self.disarm(now, silent);
        }
    }

    /// Motors off and disarmed, after having flown: the bridge's failsafe.
    #[inline]
    fn disarm(&mut self, now: u64, silent_ns: u64) {
        self.arming = Arming::Disarmed {
            fresh: 0,
            ever_armed: true,
        };
        self.r.failsafe_entries += 1;
        self.failsafe_since = Some(now);
        self.events.emit(LoopEvent::FailsafeEntered {
            sim_time: self.last_obs.map_or(0.0, |o| o.time_usec as f64 / 1e6),
            silent_ns,
            zero: true,
        });
    }

    /// Every 100 ms ([`StatusTimer`]): the bridge's figures so far, for whoever watches the events.
    #[inline]
    fn status(&mut self, now: u64) {
        if !self.status.due(now) {
            return;
        }
        self.events.emit(LoopEvent::Status(Status {
            sim_time: self.last_obs.map_or(0.0, |o| o.time_usec as f64 / 1e6),
            steps: self.r.states,
            overruns: 0,
            late: 0,
            longest_gap_ns: 0,
            stale: self.r.stale_commands,
            rejected: self.r.rejected_commands,
            failsafe: !self.armed() || self.state_lost,
            failsafe_entries: self.r.failsafe_entries,
            commands_applied: self.r.commands,
            position_error_m: None,
            z_m: self.last_obs.map(|o| o.state[hil_link::state::Z]),
        }));
    }

    /// Sends the command answering `time_usec`: the controller's if armed, motors off if not.
    #[inline]
    fn actuate(&mut self, time_usec: u64) -> Result<(), BridgeError> {
        let omega = match (self.armed(), self.last_cmd) {
            (true, Some(c)) => c.omega.map(|w| w.clamp(0.0, self.opts.omega_max)),
            _ => [0.0; 4],
        };
        let a = Actuation {
            time_usec,
            omega,
            omega_max: self.opts.omega_max,
            armed: self.armed(),
            lockstep: self.opts.sync == SyncMode::Lockstep,
        };
        self.codec.actuation(&a, &mut self.out);
        self.wire.send(&self.out)?;
        self.sent_omega = omega;
        self.r.actuations += 1;
        Ok(())
    }

    /// Publishes the State of `obs` (or the last one, marked invalid).
    #[inline]
    fn publish(&mut self, obs: &Observation, extra: u32) -> Result<u64, BridgeError> {
        // The peer's clock is the simulated time (as in PX4's lockstep): the controller's
        // reference starts at the peer's t = 0.
        let sim_time = obs.time_usec as f64 / 1e6;
        let mut f = extra | flags::REQUEST;
        if self.opts.sync == SyncMode::Lockstep {
            f |= flags::LOCKSTEP;
        }
        if self.opts.duration_s.is_some_and(|d| sim_time >= d) {
            f |= flags::END_OF_RUN;
        }
        let seq = self.seq;
        self.link.send(StateMsg {
            seq,
            session: self.session,
            step: seq,
            sim_time,
            publish_ns: monotonic_ns(),
            flags: f,
            _reserved: 0,
            x: obs.state,
            omega: self.sent_omega,
        })?;
        if self.opts.wait != WaitStrategy::Spin {
            self.link.wake_peer()?;
        }
        self.seq += 1;
        Ok(seq)
    }

    fn done(&self, obs: &Observation) -> bool {
        self.opts
            .duration_s
            .is_some_and(|d| obs.time_usec as f64 / 1e6 >= d)
    }

    /// Reads the wire for up to `timeout`; the newest accepted observation, if any.
    #[inline]
    fn read_wire(&mut self, timeout: Duration) -> Result<Option<Observation>, BridgeError> {
        let mut newest = None;
        match self.wire.recv(&mut self.buf, timeout) {
            Ok(Some(n)) => {
                let mut keep = |o| newest = Some(o);
                self.codec.feed(&self.buf[..n], &mut keep);
                // A datagram carries whole frames: what it left incomplete is dropped now rather
                // than joined to the next datagram, where it would hold back or swallow a state.
                if !self.wire.is_stream() {
                    self.codec.end_datagram(&mut keep);
                }
            }
            Ok(None) => {}
            // An oversized datagram is dropped whole, counted, and the bridge goes on.
            Err(WireError::Truncated { .. }) => self.oversized += 1,
            Err(e) => return Err(e.into()),
        }
        Ok(newest)
    }

    /// Waits for a controller on the topics, reading the wire meanwhile: its garbage is counted
    /// from the start, and the states the vehicle sends before there is anyone to control it
    /// are not queued in the kernel to be decoded late: each is dropped and counted once a
    /// newer one comes, and the newest is handed back, for the controller; `None` if the peer
    /// timeout or a signal came first.
    fn wait_for_controller(&mut self) -> Result<Option<Option<Observation>>, BridgeError> {
        let start = monotonic_ns();
        let mut told = false;
        let mut newest: Option<Observation> = None;
        while !self.link.peer_present() {
            if self.shutdown.requested()
                || monotonic_ns() - start > self.opts.peer_timeout.as_nanos() as u64
            {
                return Ok(None);
            }
            if !told {
                tracing::info!(
                    "bridge: waiting for the controller on `{}` (motors off meanwhile)",
                    self.opts.topics.rotor_cmd()
                );
                told = true;
            }
            // Everything queued, then a short sleep on the wire.
            let mut wait = Duration::from_millis(2);
            for _ in 0..PRE_CONTROLLER_READS {
                let before = self.codec.drops().total() + self.codec.drops().bytes_skipped;
                let got = self.read_wire(wait)?;
                let after = self.codec.drops().total() + self.codec.drops().bytes_skipped;
                if let Some(obs) = got {
                    if newest.replace(obs).is_some() {
                        self.r.states_before_controller += 1;
                    }
                } else if after == before {
                    break;
                }
                wait = Duration::ZERO;
            }
        }
        self.events
            .emit(LoopEvent::PeerFound { peer: "controller" });
        Ok(Some(newest))
    }

    fn main_loop(&mut self) -> Result<&'static str, BridgeError> {
        let Some(pending) = self.wait_for_controller()? else {
            return Ok(if self.shutdown.requested() {
                "signal"
            } else {
                "no-controller"
            });
        };
        self.pending = pending;
        // Held until the loop ends: it holds /dev/cpu_dma_latency when asked for.
        let grant = hil_loop::rt::apply(&self.opts.rt)?;
        grant.log();
        let now = monotonic_ns();
        self.due = Due {
            start: now,
            send: now + self.control_period_ns(),
            heartbeat: now,
            lost_send: 0,
            told_armed: false,
        };
        let shutdown = self.shutdown;
        let ended = drive(self, None, shutdown)?;
        self.r.loop_allocations = ended.allocations.filter(|_| alloc_count::installed());
        let ended = ended.how;
        // Motors off on the way out, and tell the controller the run is over.
        self.arming = Arming::Disarmed {
            fresh: 0,
            ever_armed: true,
        };
        let t = self.last_obs.map_or(0, |o| o.time_usec);
        self.actuate(t)?;
        if let Some(last) = self.last_obs {
            self.publish(&last, flags::END_OF_RUN)?;
        }
        Ok(ended)
    }

    /// The command period at `--control-rate` (ns).
    fn control_period_ns(&self) -> u64 {
        (1e9 / self.opts.control_rate_hz).round() as u64
    }

    /// Lockstep: the state just published answered by the controller, and its answer sent.
    #[inline]
    fn answer_in_lockstep(&mut self, obs: &Observation, seq: u64) -> Result<Flow, BridgeError> {
        let cmd_timeout = self.opts.cmd_timeout.as_nanos() as u64;
        let (session, link) = (self.session, &self.link);
        let got = wait_for(link, self.opts.wait, cmd_timeout, self.shutdown, |c| {
            c.state_session == session && c.state_seq == seq
        })?;
        let now = monotonic_ns();
        match got {
            Waited::Got(c) => {
                self.take_command(&c, now);
            }
            Waited::TimedOut => {}
            Waited::Interrupted => return Ok(Flow::End("signal")),
        }
        self.check_command_silence(now);
        self.actuate(obs.time_usec)?;
        self.latency
            .record(monotonic_ns() - now.min(self.last_obs_ns));
        Ok(Flow::Go)
    }

    /// The vehicle silent for `state_timeout`: a State marked invalid, motors off.
    fn vehicle_lost(&mut self, now: u64) -> Result<(), BridgeError> {
        self.state_lost = true;
        self.r.state_timeouts += 1;
        // A vehicle restarted meanwhile counts its time from 0 again.
        self.codec.restart_clock();
        let silent = now.saturating_sub(self.last_obs_ns);
        self.events.emit(LoopEvent::PeerLost {
            peer: "vehicle",
            silent_ns: silent,
            last_step: self.seq,
        });
        if let Some(last) = self.last_obs {
            self.publish(&last, flags::INVALID)?;
        }
        if self.armed() {
            self.disarm(now, silent);
        }
        let t = self.last_obs.map_or(0, |o| o.time_usec);
        self.actuate(t)
    }

    /// A vehicle state read at `now`: back from silence (a restart?), published.
    #[inline]
    fn observed(&mut self, obs: Observation, now: u64) -> Result<u64, BridgeError> {
        if self.state_lost {
            self.state_lost = false;
            self.events.emit(LoopEvent::PeerBack {
                peer: "vehicle",
                silent_ns: now.saturating_sub(self.last_obs_ns),
            });
            let went_back = self.last_obs.is_some_and(|l| obs.time_usec < l.time_usec);
            if went_back {
                // A restarted vehicle: a new session, so that the controller starts
                // afresh on it as on a restarted plant.
                self.session = new_session();
                self.events
                    .emit(LoopEvent::PeerRestarted { peer: "vehicle" });
            }
        }
        self.last_obs = Some(obs);
        self.last_obs_ns = now;
        self.r.states += 1;
        self.publish(&obs, 0)
    }

    /// Free: the controller's newest command to the vehicle at the control rate.
    #[inline]
    fn send_on_time(&mut self) -> Result<(), BridgeError> {
        while let Some(c) = self.link.receive()? {
            self.take_command(&c, monotonic_ns());
        }
        let now = monotonic_ns();
        self.check_command_silence(now);
        if now >= self.due.send {
            // Keep the deadlines absolute; skip the ones missed rather than bursting.
            let period = self.control_period_ns();
            self.due.send += period * (1 + (now - self.due.send) / period);
            let t = self.last_obs.map_or(0, |o| o.time_usec);
            if !self.state_lost {
                self.actuate(t)?;
            } else if now >= self.due.lost_send {
                // Motors off, repeated now and then: a vehicle restarted behind a
                // `udp-listen` link learns from it where the bridge is.
                self.actuate(t)?;
                self.due.lost_send = now + LOST_RESEND_NS;
            }
        }
        Ok(())
    }
}

/// The bridge's turn, driven by the wire: what the vehicle sent read and published, the
/// controller's answer sent on (lockstep: at once; free: at the control rate), and the
/// bridge's own messages when they are due.
impl<L: Link<StateMsg, RotorCommand>> Turns for Bridge<'_, L> {
    type Error = BridgeError;

    fn turn(&mut self, _: Turn) -> Result<Flow, BridgeError> {
        let lockstep = self.opts.sync == SyncMode::Lockstep;
        let now = monotonic_ns();
        self.status(now);
        if self.last_obs.is_none() && now >= self.due.start {
            self.codec.start(&mut self.out);
            if !self.out.is_empty() {
                self.wire.send(&self.out)?;
            }
            self.due.start = now + 50_000_000;
        }
        if now >= self.due.heartbeat || self.armed() != self.due.told_armed {
            self.due.told_armed = self.armed();
            self.codec.heartbeat(self.due.told_armed, &mut self.out);
            if !self.out.is_empty() {
                self.wire.send(&self.out)?;
            }
            self.due.heartbeat = now + 1_000_000_000;
        }
        // Free: sleep on the wire until the next send; lockstep: until the next state.
        let wait_ns = if lockstep {
            1_000_000
        } else {
            self.due.send.saturating_sub(now)
        };
        let obs = match self.pending.take() {
            Some(o) => Some(o),
            None => self.read_wire(Duration::from_nanos(wait_ns))?,
        };
        let now = monotonic_ns();
        if let Some(obs) = obs {
            let seq = self.observed(obs, now)?;
            if lockstep && let Flow::End(how) = self.answer_in_lockstep(&obs, seq)? {
                return Ok(Flow::End(how));
            }
            if self.done(&obs) {
                return Ok(Flow::End("duration"));
            }
        } else if self.last_obs.is_some()
            && !self.state_lost
            && now.saturating_sub(self.last_obs_ns) > self.opts.state_timeout.as_nanos() as u64
        {
            self.vehicle_lost(now)?;
        }
        if !lockstep {
            self.send_on_time()?;
        }
        Ok(Flow::Go)
    }
}
