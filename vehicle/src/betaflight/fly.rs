//! `hil vehicle --protocol betaflight`: our plant as Betaflight SITL's simulator, paced in real
//! time at the plant rate, with a pilot on its sticks.
//!
//! 1. **Wait for Betaflight**: until it answers MSP (its init is done and its sensors exist: a
//!    state packet before that dereferences a null device) nothing goes to it; RC neither
//!    (RC during its start-up can leave it in RX failsafe, upstream issue 12401).
//! 2. **Prepare**: states of the body at rest on the ground at the plant rate, RC at 100 Hz with
//!    the sticks idle, until its arming-disable flags have been clear for a second (boot grace
//!    time, gyro and barometer calibration, RX; the second zeroes its altitude estimate on the
//!    ground). That moment is t = 0 of the flight.
//! 3. **Fly**: each tick, the newest motor packet sets the rotors, the body is logged, the pilot
//!    moves the sticks (every 10 ms), the state goes out, the plant steps. A state left
//!    unanswered for the command timeout is a lost controller: `peer_lost` and
//!    `failsafe_entered`, rotors stopped, the body falls and lands, and the run ends
//!    `controller-lost`.
//!
//! Betaflight answers each state packet it accepts with one motor packet (its PID loop sends at
//! most once per state). `fdm_to_motor_ns` pairs each motor packet with the oldest state sent
//! since the previous motor packet; states sent in between are taken as answered by the same
//! packet (Betaflight read them all before its PID loop ran). A motor packet with no state
//! waiting (the answer to a state it had already been paired past) is counted unpaired.

use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr};
use std::time::Duration;

use hil_loop::clock::monotonic_ns;
use hil_loop::histogram::{LatencyHistogram, LatencySummary};
use hil_loop::pacer::{Pacer, PacerConfig};
use hil_loop::shutdown::Shutdown;
use hil_node::drive::{Flow, Turn, Turns, drive};
use hil_node::recorder::Recorder;
use hil_node::status::StatusTimer;
use hil_plant::body;
use hil_plant::plant::{Plant, PlantOptions};
use hil_plant::state;
use hil_record::events::{EventSink, LoopEvent, Status};
use hil_record::flight_channels::StepFigures;
use hil_record::flight_stats::FlightStats;
use hil_record::log_writer::RowSink;

use super::monitor::Monitor;
use super::msp;
use super::options::BetaflightOptions;
use super::packets::{
    MOTOR_PORT, MSP_PORT, RC_LEN, STATE_LEN, Sticks, decode_motors, encode_rc, encode_state,
    rotor_speeds,
};
use super::pilot::Pilot;
use super::report::{BetaflightError, BetaflightFigures};
use crate::options::VehicleOptions;
use crate::report::{VehicleError, VehicleReport};
use hil_bridge::observation::DropCounts;
use hil_bridge::wire::{self, Wire, WireError};

/// How far apart consecutive state time stamps are (s). Betaflight uses the time stamp for one
/// thing: the ratio of its step to the arrival spacing of each pair of packets scales its clock
/// (`simRate`), but only for steps under 20 ms. We run in real time, so that ratio must stay 1,
/// its initial value: measured from arrivals, one pair of states read 5 µs apart after a
/// scheduling hiccup makes it 200, and Betaflight's clock jumps 200 ms before the next packet
/// (RX loss, failsafe, a disarm in the air: seen on this machine under load). A step of 25 ms
/// leaves it untouched, and Betaflight's clock is the wall clock.
pub const STAMP_STEP_S: f64 = 0.025;

/// The RC rate (Hz): a real receiver's order of magnitude.
pub const RC_RATE_HZ: f64 = 100.0;
/// The body counts as having taken off once it is within this of the hover altitude (m).
pub const TAKEOFF_BAND_M: f64 = 0.05;
/// Betaflight must have had RC for this long before its flags are believed (ns): it needs a
/// few RX task runs to see the link.
const RC_SETTLE_NS: u64 = 500_000_000;
/// Its arming-disable flags must have stayed clear for this long before t = 0 (ns). They clear
/// the moment its barometer calibration ends, but its altitude estimate takes its ground only
/// while disarmed after that (position.c: a 0.2/0.8 average of the barometer, taken as the
/// ground on arming).
const FLAGS_CLEAR_NS: u64 = 1_000_000_000;

/// The states waiting for a motor packet: only the send time of the oldest matters (a motor
/// packet answers it, and the states after it are taken as answered with it).
#[derive(Default)]
struct Pending {
    oldest: Option<u64>,
}

impl Pending {
    fn push(&mut self, t: u64) {
        self.oldest.get_or_insert(t);
    }

    /// When the oldest state still waiting for its answer was sent.
    fn oldest(&self) -> Option<u64> {
        self.oldest
    }

    /// The oldest waiting, and none waiting any more.
    fn take_oldest(&mut self) -> Option<u64> {
        self.oldest.take()
    }
}

struct Fly<'a> {
    opts: &'a VehicleOptions,
    bf: &'a BetaflightOptions,
    shutdown: &'a Shutdown,
    wire: Box<dyn Wire>,
    rc_wire: Box<dyn Wire>,
    monitor: Monitor,
    /// Where the monitor asks Betaflight over MSP.
    msp_at: SocketAddr,
    plant: Plant,
    pilot: Pilot,
    stats: FlightStats,
    rows: Option<RowSink>,
    events: EventSink,
    buf: Vec<u8>,
    state_out: [u8; STATE_LEN],
    rc_out: [u8; RC_LEN],
    /// The vehicle's start: time stamps count from here.
    t0_ns: u64,
    pending: Pending,
    latency: LatencyHistogram,
    state_packets: u64,
    motor_packets: u64,
    rc_packets: u64,
    motor_unpaired: u64,
    motor_refused: u64,
    oversized: u64,
    commands: u64,
    disarmed_commands: u64,
    motors_on: bool,
    ever_armed: bool,
    lost: bool,
    lost_at: Option<f64>,
    lost_since_ns: u64,
    failsafe_entries: u64,
    status: StatusTimer,
    overruns: u64,
    /// Preparing: since when RC has gone out and the arming-disable flags have been clear.
    /// The moment Betaflight was ready (t = 0): until then the turns prepare, from then on they
    /// fly. Flying: the plant steps so far.
    rc_since: Option<u64>,
    clear_since: Option<u64>,
    ready_ns: Option<u64>,
    k: u64,
    // Flight figures.
    max_tilt: f64,
    takeoff_s: Option<f64>,
    alt_sum_sq: f64,
    alt_n: u64,
    alt_max: f64,
    drift_max: f64,
    drift_last: f64,
}

/// Where Betaflight is: its state port (the link), RC port (the next) and MSP (UART1).
fn endpoints(
    opts: &VehicleOptions,
) -> Result<(SocketAddr, SocketAddr, SocketAddr, SocketAddr), WireError> {
    let state_to = wire::udp_peer(&opts.link)?;
    let host = state_to.ip();
    let rc_to = SocketAddr::new(host, state_to.port().wrapping_add(1));
    let msp_at = SocketAddr::new(host, MSP_PORT);
    let bind = opts.bind.unwrap_or_else(|| {
        let local: IpAddr = if host.is_ipv4() {
            Ipv4Addr::LOCALHOST.into()
        } else {
            Ipv6Addr::LOCALHOST.into()
        };
        SocketAddr::new(local, MOTOR_PORT)
    });
    Ok((state_to, rc_to, msp_at, bind))
}

pub fn run(
    opts: &VehicleOptions,
    bf: &BetaflightOptions,
    shutdown: &Shutdown,
) -> Result<VehicleReport, VehicleError> {
    let (state_to, rc_to, msp_at, bind) = endpoints(opts)?;
    let wire = wire::open_to_host(bind, state_to)?;
    let rc_wire = wire::open(&format!("udp://{rc_to}"), None)?;
    tracing::info!(
        "vehicle: Betaflight SITL: states to {state_to}, RC to {rc_to}, motors at {bind}, MSP at \
         {msp_at}; pilot {}",
        bf.pilot
    );
    let initial = state::at_rest(0.0, 0.0, 0.0, 0.0);
    let plant = Plant::new(
        opts.body.params,
        PlantOptions {
            dt: opts.body.timing.dt(),
            initial,
            disturbance: opts.body.disturbance,
            ground: true,
        },
    )?;
    // Real time: a row the writer has no room for is dropped and counted, never waited for.
    let (recorder, events, rows) =
        Recorder::start("vehicle", opts.log.as_ref(), opts.recording.as_ref(), false)?;
    let mut f = Fly {
        opts,
        bf,
        shutdown,
        wire,
        rc_wire,
        monitor: Monitor::spawn(msp_at),
        msp_at,
        pilot: Pilot::new(&bf.pilot, &opts.body.params, initial),
        plant,
        stats: FlightStats::new(opts.body.timing.duration_s),
        rows,
        events,
        buf: vec![0; 2048],
        state_out: [0; STATE_LEN],
        rc_out: [0; RC_LEN],
        t0_ns: monotonic_ns(),
        pending: Pending::default(),
        latency: LatencyHistogram::new(),
        state_packets: 0,
        motor_packets: 0,
        rc_packets: 0,
        motor_unpaired: 0,
        motor_refused: 0,
        oversized: 0,
        commands: 0,
        disarmed_commands: 0,
        motors_on: false,
        ever_armed: false,
        lost: false,
        lost_at: None,
        lost_since_ns: 0,
        failsafe_entries: 0,
        status: StatusTimer::default(),
        overruns: 0,
        rc_since: None,
        clear_since: None,
        ready_ns: None,
        k: 0,
        max_tilt: 0.0,
        takeoff_s: None,
        alt_sum_sq: 0.0,
        alt_n: 0,
        alt_max: 0.0,
        drift_max: 0.0,
        drift_last: 0.0,
    };
    let mut pacer = Pacer::new(PacerConfig::new(opts.body.timing.period_ns(), opts.wait))?;
    // The loop paces itself in real time, as `hil vehicle --sync free` does.
    let grant = hil_loop::rt::apply(&opts.rt)?;
    grant.log();
    let result = f.prepare_then_fly(&mut pacer);
    // Whatever happened, leave Betaflight disarmed: switches low, throttle down.
    f.send_rc(&Sticks::IDLE);
    let msp_view = f.monitor.finish();
    let (ended, ready_ns) = result?;
    let recorded = recorder.finish(&f.events, f.rows.take(), ended)?;
    let wall = (monotonic_ns().saturating_sub(ready_ns)) as f64 / 1e9;
    let alt = f.pilot.hover_altitude();
    let figures = BetaflightFigures {
        pilot: bf.pilot.to_string(),
        armed: f.ever_armed,
        attitude_max_deg: f.max_tilt.to_degrees(),
        takeoff_s: f.takeoff_s,
        altitude_rms_error_m: (alt.is_some() && f.alt_n > 0)
            .then(|| (f.alt_sum_sq / f.alt_n as f64).sqrt()),
        altitude_max_error_m: (alt.is_some() && f.alt_n > 0).then_some(f.alt_max),
        horizontal_drift_m: f.drift_max,
        horizontal_final_m: f.drift_last,
        fdm_to_motor_ns: f.latency.summary(),
        state_packets: f.state_packets,
        motor_packets: f.motor_packets,
        rc_packets: f.rc_packets,
        motor_unpaired: f.motor_unpaired,
        motor_refused: f.motor_refused,
        ready_after_s: ready_ns.saturating_sub(f.t0_ns) as f64 / 1e9,
        controller_lost_at_s: f.lost_at,
        msp: msp_view,
    };
    Ok(VehicleReport {
        summary: body::summary(
            "betaflight".into(),
            format!("pilot {}", bf.pilot),
            &opts.body.timing,
            RC_RATE_HZ,
            &f.plant,
            &f.stats,
            wall,
        ),
        protocol: "betaflight",
        link: f.wire.describe(),
        sync: "free".into(),
        commands: f.commands,
        // Every motor packet is applied as it comes.
        commands_received: f.commands,
        disarmed_commands: f.disarmed_commands,
        drops: DropCounts {
            malformed: f.motor_refused,
            too_long: f.oversized,
            ..DropCounts::default()
        },
        foreign_datagrams: f.wire.foreign(),
        log_rows: recorded.log_rows,
        round_trip_ns: LatencySummary::default(),
        overruns: f.overruns,
        events: recorded.events,
        ended,
        histograms: None,
        recording: recorded.recording,
        betaflight: Some(figures),
    })
}

impl Fly<'_> {
    /// The wall time since the vehicle started (s), for RC packets (Betaflight only prints it).
    fn stamp(&self) -> f64 {
        monotonic_ns().saturating_sub(self.t0_ns) as f64 / 1e9
    }

    fn send_state(&mut self) -> Result<(), VehicleError> {
        // What the flight controller's sensors measure: with a measurement delay or noise
        // (`[disturbance]`), not the truth.
        let s = *self.plant.measured_state();
        let f = self.plant.specific_force();
        // The barometer's datum is the start point at sea level, not `--origin`'s altitude:
        // Betaflight's barometer calibration also averages its virtual barometer's default
        // 101325 Pa, read before our first state packet, so a ground at any other pressure
        // leaves it a ground between the two (23 m off with 488 m), which its altitude
        // estimate removes only as fast as its starved low-priority altitude task runs.
        let alt = s[state::Z];
        let stamp = self.state_packets as f64 * STAMP_STEP_S;
        encode_state(stamp, &s, f, alt, &mut self.state_out);
        // The realtime clock: that of the kernel's receive time stamps of the answers.
        let now = wire::realtime_ns();
        self.wire.send(&self.state_out)?;
        self.pending.push(now);
        self.state_packets += 1;
        Ok(())
    }

    /// Sends RC; a failure (Betaflight gone) loses the packet, as a radio link would.
    fn send_rc(&mut self, s: &Sticks) {
        encode_rc(self.stamp(), s, &mut self.rc_out);
        if self.rc_wire.send(&self.rc_out).is_ok() {
            self.rc_packets += 1;
        }
    }

    /// Every motor packet waiting; the newest one's values.
    fn drain(&mut self) -> Result<Option<[f32; 4]>, VehicleError> {
        let mut newest = None;
        loop {
            let n = match self.wire.recv(&mut self.buf, Duration::ZERO) {
                Ok(Some(n)) => n,
                Ok(None) => return Ok(newest),
                Err(WireError::Truncated { .. }) => {
                    self.oversized += 1;
                    continue;
                }
                Err(e) => return Err(e.into()),
            };
            // When it arrived, not when this loop came round to read it (up to a period later).
            let now = self
                .wire
                .arrival_realtime_ns()
                .unwrap_or_else(wire::realtime_ns);
            match decode_motors(&self.buf[..n]) {
                Ok(m) => {
                    self.motor_packets += 1;
                    match self.pending.take_oldest() {
                        Some(sent) => self.latency.record(now.saturating_sub(sent)),
                        None => self.motor_unpaired += 1,
                    }
                    newest = Some(m);
                }
                Err(_) => self.motor_refused += 1,
            }
        }
    }

    /// Both phases on one pacer: the ns Betaflight was ready at and how the flight ended.
    fn prepare_then_fly(&mut self, pacer: &mut Pacer) -> Result<(&'static str, u64), VehicleError> {
        let shutdown = self.shutdown;
        drive(self, Some(pacer), shutdown)?;
        let Some(ready_ns) = self.ready_ns else {
            return Ok(("signal", monotonic_ns()));
        };
        pacer.reset_stats();
        self.monitor.shared().set_flying();
        let how = drive(self, Some(pacer), shutdown)?.how;
        Ok((how, ready_ns))
    }

    /// A turn until Betaflight allows arming: [`Flow::End`] once it does.
    fn prepare(&mut self, turn: Turn) -> Result<Flow, VehicleError> {
        let limit = self.opts.peer_timeout.as_nanos() as u64;
        let rc_every = rc_every(self.opts.body.timing.plant_rate_hz);
        let now = monotonic_ns();
        self.drain()?;
        self.plant_publish();
        if self.monitor.shared().answered() {
            if turn.index.is_multiple_of(rc_every) {
                self.send_rc(&Sticks::IDLE);
                self.rc_since.get_or_insert(now);
            }
            self.send_state()?;
        }
        let waited = now.saturating_sub(self.t0_ns);
        let settled = self
            .rc_since
            .is_some_and(|t| now.saturating_sub(t) >= RC_SETTLE_NS);
        let flags = self.monitor.shared().arming_disabled();
        if settled && flags == Some(0) {
            self.clear_since.get_or_insert(now);
        } else {
            self.clear_since = None;
        }
        if self
            .clear_since
            .is_some_and(|t| now.saturating_sub(t) >= FLAGS_CLEAR_NS)
        {
            self.ready_ns = Some(now);
            return Ok(Flow::End("ready"));
        }
        if waited > limit {
            let waited_s = waited as f64 / 1e9;
            let shared = self.monitor.shared();
            return Err(if shared.answered() {
                let mut flags =
                    flags.map_or_else(|| "no status came".to_owned(), msp::arming_disable_names);
                if shared.pid_cycle_us() == 0 {
                    flags.push_str(
                        "; its PID loop has never run (a SITL boot whose scheduler never \
                         starts it: start it again, as scripts/betaflight-sitl.sh does)",
                    );
                }
                BetaflightError::ArmingRefused { waited_s, flags }
            } else {
                BetaflightError::NotAnswering {
                    addr: self.msp_at,
                    waited_s,
                    last: "no answer".into(),
                }
            }
            .into());
        }
        Ok(Flow::Go)
    }

    fn plant_publish(&self) {
        let s = self.plant.state();
        self.monitor.shared().publish(
            s[state::PHI],
            s[state::THETA],
            s[state::PSI],
            s[state::Z],
            self.plant.on_ground(),
        );
    }

    fn apply(&mut self, m: [f32; 4]) {
        let omega = rotor_speeds(m, self.opts.body.params.omega_max);
        let on = omega.iter().any(|w| *w > 0.0);
        let t = self.plant.time();
        if on && !self.motors_on {
            self.events.emit(LoopEvent::Armed { sim_time: t });
            self.ever_armed = true;
        } else if !on && self.motors_on {
            self.events.emit(LoopEvent::Disarmed { sim_time: t });
        }
        self.motors_on = on;
        self.commands += 1;
        if !on {
            self.disarmed_commands += 1;
        }
        let _ = self.plant.set_rotor_command(omega);
        self.stats.control_update(false);
    }

    /// A turn of the flight: the newest motor packet in, the body logged, the sticks moved, the
    /// state out, one step.
    fn fly(&mut self, turn: Turn) -> Result<Flow, VehicleError> {
        let rc_every = rc_every(self.opts.body.timing.plant_rate_hz);
        let timeout = self.bf.cmd_timeout.as_nanos() as u64;
        let alt = self.pilot.hover_altitude();
        self.overruns = turn.overruns.unwrap_or(0);
        let newest = self.drain()?;
        let now = wire::realtime_ns();
        // Lost: a state went out that long ago and nothing answered it. Silence while we
        // sent nothing (this process stalled) is not Betaflight's.
        let silent = self.pending.oldest().map_or(0, |t| now.saturating_sub(t));
        match newest {
            Some(m) => {
                if self.lost {
                    self.lost = false;
                    self.events.emit(LoopEvent::PeerBack {
                        peer: "betaflight",
                        silent_ns: now.saturating_sub(self.lost_since_ns),
                    });
                    self.events.emit(LoopEvent::FailsafeLeft {
                        sim_time: self.plant.time(),
                        lasted_ns: now.saturating_sub(self.lost_since_ns),
                    });
                }
                self.apply(m);
            }
            None if !self.lost && silent > timeout => {
                self.lost = true;
                self.lost_since_ns = now.saturating_sub(silent);
                self.lost_at.get_or_insert(self.plant.time());
                self.failsafe_entries += 1;
                self.events.emit(LoopEvent::PeerLost {
                    peer: "betaflight",
                    silent_ns: silent,
                    last_step: self.plant.steps(),
                });
                self.events.emit(LoopEvent::FailsafeEntered {
                    sim_time: self.plant.time(),
                    silent_ns: silent,
                    zero: true,
                });
                // The ESCs get no signal: the motors stop.
                let _ = self.plant.set_rotor_command([0.0; 4]);
                self.motors_on = false;
            }
            None => {}
        }
        let setpoint = self.pilot.setpoint();
        if let Some(rows) = &mut self.rows {
            let flags = if self.motors_on {
                0
            } else {
                hil_link::messages::flags::FAILSAFE
            };
            let figures = StepFigures {
                wake_late_ns: turn.late_ns,
                overruns: Some(self.overruns),
                ..StepFigures::default()
            };
            rows.note(flags, None, figures);
        }
        if body::record_step(&self.plant, &setpoint, &mut self.stats, self.rows.as_mut()) {
            return Ok(Flow::End("diverged"));
        }
        self.figures(alt);
        self.plant_publish();
        self.status();
        if self.lost && self.plant.on_ground() {
            return Ok(Flow::End("controller-lost"));
        }
        if self.k.is_multiple_of(rc_every) {
            let s = *self.plant.state();
            let sticks = self.pilot.sticks(self.plant.time(), &s, self.motors_on);
            self.send_rc(&sticks);
        }
        self.send_state()?;
        if self.plant.steps() >= self.opts.body.timing.steps {
            return Ok(Flow::End("completed"));
        }
        self.plant.step();
        self.k += 1;
        Ok(Flow::Go)
    }

    /// The flight figures of this step.
    fn figures(&mut self, alt: Option<f64>) {
        use state::*;
        let s = self.plant.state();
        self.max_tilt = self.max_tilt.max(s[PHI].abs()).max(s[THETA].abs());
        let d = s[X].hypot(s[Y]);
        self.drift_max = self.drift_max.max(d);
        self.drift_last = d;
        if let Some(a) = alt {
            let e = s[Z] - a;
            if self.takeoff_s.is_none() && e.abs() < TAKEOFF_BAND_M {
                self.takeoff_s = Some(self.plant.time());
            }
            if self.takeoff_s.is_some() {
                self.alt_sum_sq += e * e;
                self.alt_n += 1;
                self.alt_max = self.alt_max.max(e.abs());
            }
        }
    }

    fn status(&mut self) {
        if !self.status.due(monotonic_ns()) {
            return;
        }
        self.events.emit(LoopEvent::Status(Status {
            overruns: self.overruns,
            rejected: self.motor_refused,
            failsafe: self.lost,
            failsafe_entries: self.failsafe_entries,
            commands_applied: self.commands - self.disarmed_commands,
            ..body::status(&self.plant, &self.stats)
        }));
    }
}

/// The Betaflight flight's turn: preparing until Betaflight was ready, then flying.
impl Turns for Fly<'_> {
    type Error = VehicleError;

    fn turn(&mut self, turn: Turn) -> Result<Flow, VehicleError> {
        match self.ready_ns {
            None => self.prepare(turn),
            Some(_) => self.fly(turn),
        }
    }
}

/// Plant steps between RC packets.
fn rc_every(plant_rate_hz: f64) -> u64 {
    ((plant_rate_hz / RC_RATE_HZ).round() as u64).max(1)
}
