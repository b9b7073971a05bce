//! `hil vehicle`: our plant behind a wire, playing the simulator's side of either protocol, so
//! that controller ↔ bridge ↔ UDP or serial ↔ vehicle is a whole rig on one machine.
//!
//! In lockstep the vehicle sends state k and waits for the command answering it (MAVLink: the
//! same time stamp; ArduPilot JSON: the next servo packet, the first one only starting the
//! physics), applies it, logs, and integrates one step, as `hil sim` does.

use std::net::SocketAddr;
use std::time::Duration;

use hil_common::clock::monotonic_ns;
use hil_common::events::{EventSink, LoopEvent, STATUS_EVERY_NS, Status, spawn_logger};
use hil_common::flight_channels::StepFigures;
use hil_common::flight_stats::FlightStats;
use hil_common::histogram::{LatencyHistogram, LatencySummary};
use hil_common::log_writer::spawn_for;
use hil_common::pacer::{Pacer, PacerConfig, PacerError, WaitStrategy};
use hil_common::recording::{Recording, RecordingFigures};
use hil_common::reference::Reference;
use hil_common::report::{FlightSummary, histogram_map};
use hil_common::runlog::RunLogError;
use hil_common::shutdown::Shutdown;
use hil_common::sync::SyncMode;
use hil_common::timing::Timing;
use hil_plant::node::{LogOptions, record_step};
use hil_plant::plant::{Plant, PlantError, PlantOptions};
use hil_plant::{Disturbance, Params, state};
use serde::Serialize;
use thiserror::Error;

use crate::betaflight::fly::{self, BetaflightError, BetaflightFigures, BetaflightOptions};
use crate::codec::{Protocol, Received, VehicleCodec};
use crate::frames::Origin;
use crate::observation::DropCounts;
use crate::wire::{self, Wire, WireError};

#[derive(Debug, Clone)]
pub struct VehicleOptions {
    pub link: String,
    pub bind: Option<SocketAddr>,
    pub protocol: Protocol,
    pub sync: SyncMode,
    pub wait: WaitStrategy,
    pub params: Params,
    pub disturbance: Disturbance,
    /// A floor at z = 0 ([`hil_plant::plant::PlantOptions::ground`]).
    pub ground: bool,
    pub reference: Reference,
    pub timing: Timing,
    pub law: String,
    pub origin: Origin,
    /// MAVLink: send ODOMETRY instead of HIL_STATE_QUATERNION.
    pub odometry: bool,
    pub log: Option<LogOptions>,
    /// How long to wait for the bridge's first command, and for each one in lockstep.
    pub peer_timeout: Duration,
    /// Put the round-trip histogram whole into the report (for `hil bench`).
    pub export_histograms: bool,
    /// Real-time setup of the loop thread (free: the vehicle paces itself).
    pub rt: hil_common::rt::RtRequest,
    /// The MCAP file and the live view, opened by the caller before the flight.
    pub recording: Option<Recording>,
    /// Betaflight's SITL is the peer (`--protocol betaflight`): `protocol` is not used.
    pub betaflight: Option<BetaflightOptions>,
}

#[derive(Debug, Error)]
pub enum VehicleError {
    #[error(transparent)]
    Wire(#[from] WireError),
    #[error(transparent)]
    Plant(#[from] PlantError),
    #[error(transparent)]
    Log(#[from] RunLogError),
    #[error(transparent)]
    Pacer(#[from] PacerError),
    #[error(transparent)]
    Rt(#[from] hil_common::rt::RtError),
    #[error(transparent)]
    Betaflight(#[from] BetaflightError),
    #[error("no command from the bridge over {link} for {waited_ms} ms (at t = {sim_time:.3} s)")]
    NoCommand {
        link: String,
        waited_ms: u64,
        sim_time: f64,
    },
}

#[derive(Debug, Clone, Serialize)]
pub struct VehicleReport {
    #[serde(flatten)]
    pub summary: FlightSummary,
    pub protocol: &'static str,
    pub link: String,
    pub sync: String,
    /// Commands applied: in free mode the newest of those that came since the last tick.
    pub commands: u64,
    /// Commands received whole, applied or not (free: an older one that came in the same tick
    /// as a newer one is superseded, not lost).
    pub commands_received: u64,
    pub disarmed_commands: u64,
    pub drops: DropCounts,
    pub foreign_datagrams: u64,
    pub log_rows: Option<u64>,
    /// Lockstep: state sent → the command answering it received and decoded, ns (the whole
    /// loop through the bridge and the controller, on this side of the wire). State 0, sent
    /// until the bridge first answers, is not counted.
    pub round_trip_ns: LatencySummary,
    /// Missed ticks of the real-time loop (free).
    pub overruns: u64,
    /// How many events of each kind the vehicle had (`armed`, ...).
    pub events: std::collections::BTreeMap<String, u64>,
    pub ended: &'static str,
    /// Every histogram whole (base64 V2), when asked for (`--histograms`): for `hil bench`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub histograms: Option<std::collections::BTreeMap<String, String>>,
    /// What the recording (`--mcap`, `--foxglove`) wrote and streamed, if there is one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub recording: Option<RecordingFigures>,
    /// `--protocol betaflight`: the flight's figures.
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    pub betaflight: Option<BetaflightFigures>,
}

struct Vehicle<'a> {
    opts: &'a VehicleOptions,
    shutdown: &'a Shutdown,
    wire: Box<dyn Wire>,
    codec: VehicleCodec,
    plant: Plant,
    stats: FlightStats,
    rows: Option<hil_common::log_writer::RowSink>,
    out: Vec<u8>,
    buf: Vec<u8>,
    commands: u64,
    received: u64,
    disarmed: u64,
    oversized: u64,
    /// When the last state went onto the wire.
    sent_ns: u64,
    round_trip: LatencyHistogram,
    events: EventSink,
    armed: bool,
    overruns: u64,
    next_status_ns: u64,
    /// For the recording: how late this tick woke (free), the last round trip (lockstep).
    tick_late_ns: Option<u64>,
    round_trip_ns: Option<u64>,
}

/// How often a vehicle waiting for its first command sends its state again (ns).
const RESEND_NS: u64 = 20_000_000;

pub fn run(opts: &VehicleOptions, shutdown: &Shutdown) -> Result<VehicleReport, VehicleError> {
    if let Some(bf) = &opts.betaflight {
        return fly::run(opts, bf, shutdown);
    }
    let wire = wire::open(&opts.link, opts.bind)?;
    tracing::info!("vehicle: {} over {}", opts.protocol.name(), wire.describe());
    let start = opts.reference.start();
    let plant = Plant::new(
        opts.params,
        PlantOptions {
            dt: opts.timing.dt(),
            initial: state::at_rest(start.p[0], start.p[1], start.p[2], start.psi),
            disturbance: opts.disturbance,
            ground: opts.ground,
        },
    )?;
    let (rows, writer) = match spawn_for(opts.log.as_ref(), opts.recording.as_ref(), 60_000)? {
        Some((mut sink, w)) => {
            sink.wait_when_full(opts.sync == SyncMode::Lockstep);
            (Some(sink), Some(w))
        }
        None => (None, None),
    };
    let (events, logger) = spawn_logger("vehicle", 1024);
    let mut v = Vehicle {
        opts,
        shutdown,
        codec: VehicleCodec::new(opts.protocol, opts.origin, opts.odometry),
        wire,
        plant,
        stats: FlightStats::new(opts.timing.duration_s),
        rows,
        out: Vec::with_capacity(1024),
        buf: vec![0; 4096],
        commands: 0,
        received: 0,
        disarmed: 0,
        oversized: 0,
        sent_ns: 0,
        round_trip: LatencyHistogram::new(),
        events,
        armed: false,
        overruns: 0,
        next_status_ns: 0,
        tick_late_ns: None,
        round_trip_ns: None,
    };
    let started = monotonic_ns();
    let ended = match opts.sync {
        SyncMode::Lockstep => v.lockstep(),
        _ => v.free(),
    };
    let events = logger.finish();
    let ended = ended?;
    let wall = (monotonic_ns() - started) as f64 / 1e9;
    let dropped_rows = v.rows.as_ref().map_or(0, |r| r.dropped());
    drop(v.rows.take());
    let log_end = writer
        .map(|w| w.finish_all(ended, dropped_rows))
        .transpose()?;
    let log_rows = log_end.as_ref().and_then(|e| e.csv_rows);
    let steps = v.plant.steps();
    Ok(VehicleReport {
        summary: FlightSummary {
            law: opts.law.clone(),
            reference: opts.reference.name().to_owned(),
            duration_s: opts.timing.duration_s,
            plant_rate_hz: opts.timing.plant_rate_hz,
            control_rate_hz: opts.timing.control_rate_hz,
            steps,
            figures: v.stats.figures(),
            steps_per_s: steps as f64 / wall,
            loop_wall_time_s: wall,
        },
        protocol: opts.protocol.name(),
        link: v.wire.describe(),
        sync: opts.sync.to_string(),
        commands: v.commands,
        commands_received: v.received,
        disarmed_commands: v.disarmed,
        drops: {
            let mut d = v.codec.drops();
            d.too_long += v.oversized;
            d
        },
        foreign_datagrams: v.wire.foreign(),
        log_rows,
        round_trip_ns: v.round_trip.summary(),
        overruns: v.overruns,
        events,
        ended,
        histograms: opts
            .export_histograms
            .then(|| histogram_map(&[("round_trip_ns", &v.round_trip)])),
        recording: log_end.and_then(|e| e.recording),
        betaflight: None,
    })
}

impl Vehicle<'_> {
    fn time_usec(&self) -> u64 {
        (self.plant.time() * 1e6).round() as u64
    }

    /// The specific force in body FRD, for ArduPilot's IMU (standing on the ground: −g along
    /// D, the floor's reaction).
    fn accel_body_frd(&self) -> [f64; 3] {
        let [x, y, z] = self.plant.specific_force();
        [x, -y, -z]
    }

    /// One read of the wire; an oversized datagram is dropped whole and counted.
    fn recv(&mut self, timeout: Duration) -> Result<Option<usize>, VehicleError> {
        // What is read now is decoded at the vehicle's present time.
        let now = self.time_usec();
        self.codec.set_clock(now);
        match self.wire.recv(&mut self.buf, timeout) {
            Ok(n) => Ok(n),
            Err(WireError::Truncated { .. }) => {
                self.oversized += 1;
                Ok(None)
            }
            Err(e) => Err(e.into()),
        }
    }

    fn send_state(&mut self) -> Result<(), VehicleError> {
        // What the controller measures: with a measurement delay or noise, not the truth.
        let (t, s, a) = (
            self.time_usec(),
            *self.plant.measured_state(),
            self.accel_body_frd(),
        );
        self.codec.state(t, &s, a, &mut self.out);
        self.sent_ns = monotonic_ns();
        self.wire.send(&self.out)?;
        Ok(())
    }

    fn apply(&mut self, r: &Received) {
        self.commands += 1;
        if r.armed && !self.armed {
            self.events.emit(LoopEvent::Armed {
                sim_time: self.plant.time(),
            });
        }
        self.armed = r.armed;
        let omega = if r.armed {
            r.omega
        } else {
            self.disarmed += 1;
            [0.0; 4]
        };
        let _ = self.plant.set_rotor_command(omega);
        self.stats.control_update(false);
    }

    fn record(&mut self) -> bool {
        let r = self.opts.reference.sample(self.plant.time());
        if let Some(rows) = &mut self.rows {
            let free = self.opts.sync != SyncMode::Lockstep;
            rows.note(
                if self.armed {
                    0
                } else {
                    hil_common::messages::flags::FAILSAFE
                },
                None,
                StepFigures {
                    wake_late_ns: self.tick_late_ns,
                    latency_ns: self.round_trip_ns.take(),
                    compute_ns: None,
                    overruns: free.then_some(self.overruns),
                    late: 0,
                },
            );
        }
        let diverged = record_step(&self.plant, &r, &mut self.stats, self.rows.as_mut());
        self.status();
        diverged
    }

    /// Every [`STATUS_EVERY_NS`]: the flight so far (the commands applied to the body, the
    /// tracking error), for whoever watches the events.
    fn status(&mut self) {
        let now = monotonic_ns();
        if now < self.next_status_ns {
            return;
        }
        self.next_status_ns = now + STATUS_EVERY_NS;
        self.events.emit(LoopEvent::Status(Status {
            sim_time: self.plant.time(),
            steps: self.plant.steps(),
            overruns: self.overruns,
            late: 0,
            longest_gap_ns: 0,
            stale: 0,
            rejected: 0,
            failsafe: !self.armed,
            failsafe_entries: 0,
            commands_applied: self.commands - self.disarmed,
            position_error_m: Some(self.stats.last_error()),
            z_m: Some(self.plant.state()[state::Z]),
        }));
    }

    /// Waits for a command `wanted` accepts, up to the peer timeout.
    /// With `resend`, the current state goes out again every [`RESEND_NS`] meanwhile: a
    /// vehicle behind `udp-listen` learns where the bridge is only from the bridge's first
    /// datagram, so its first state may have gone nowhere.
    fn wait_command(
        &mut self,
        wanted: &dyn Fn(&Received) -> bool,
        resend: bool,
    ) -> Result<Option<Received>, VehicleError> {
        let start = monotonic_ns();
        let limit = self.opts.peer_timeout.as_nanos() as u64;
        let omega_max = self.opts.params.omega_max;
        loop {
            if self.shutdown.requested() {
                return Ok(None);
            }
            if resend && monotonic_ns().saturating_sub(self.sent_ns) > RESEND_NS {
                self.send_state()?;
            }
            let mut got = None;
            if let Some(n) = self.recv(Duration::from_millis(1))? {
                self.codec.feed(&self.buf[..n], omega_max, &mut |r| {
                    if wanted(&r) {
                        got = Some(r);
                    }
                });
            }
            if got.is_some() {
                return Ok(got);
            }
            if monotonic_ns() - start > limit {
                return Err(VehicleError::NoCommand {
                    link: self.wire.describe(),
                    waited_ms: limit / 1_000_000,
                    sim_time: self.plant.time(),
                });
            }
        }
    }

    fn lockstep(&mut self) -> Result<&'static str, VehicleError> {
        let json = self.opts.protocol == Protocol::ArdupilotJson;
        let mut last_frame: Option<u32> = None;
        if json {
            // The bridge's first packet only starts the physics: answer it with state 0.
            let Some(first) = self.wait_command(&|_| true, false)? else {
                return Ok("signal");
            };
            last_frame = first.frame_count;
            self.send_state()?;
        } else {
            // State 0 again and again until the bridge answers it: a listening vehicle learns
            // where the bridge is only from the bridge's first datagram.
            let start = monotonic_ns();
            let limit = self.opts.peer_timeout.as_nanos() as u64;
            let omega_max = self.opts.params.omega_max;
            let first = loop {
                self.send_state()?;
                let mut got = None;
                let until = monotonic_ns() + 20_000_000;
                while got.is_none() && monotonic_ns() < until {
                    if let Some(n) = self.recv(Duration::from_millis(5))? {
                        self.codec.feed(&self.buf[..n], omega_max, &mut |r| {
                            if r.time_usec == Some(0) {
                                got = Some(r);
                            }
                        });
                    }
                }
                if let Some(r) = got {
                    break r;
                }
                if self.shutdown.requested() {
                    return Ok("signal");
                }
                if monotonic_ns() - start > limit {
                    return Err(VehicleError::NoCommand {
                        link: self.wire.describe(),
                        waited_ms: limit / 1_000_000,
                        sim_time: 0.0,
                    });
                }
            };
            self.apply(&first);
            if self.record() {
                return Ok("diverged");
            }
            self.plant.step();
            self.send_state()?;
        }
        loop {
            let t = self.time_usec();
            let lf = last_frame;
            let wanted = move |r: &Received| match (r.time_usec, r.frame_count) {
                (Some(ts), _) => ts == t,
                (None, Some(fc)) => lf.is_none_or(|l| fc != l),
                _ => false,
            };
            let Some(cmd) = self.wait_command(&wanted, false)? else {
                return Ok("signal");
            };
            let round_trip = monotonic_ns() - self.sent_ns;
            self.round_trip.record(round_trip);
            self.round_trip_ns = Some(round_trip);
            last_frame = cmd.frame_count.or(last_frame);
            self.apply(&cmd);
            if self.record() {
                return Ok("diverged");
            }
            if self.plant.steps() >= self.opts.timing.steps {
                return Ok("completed");
            }
            self.plant.step();
            self.send_state()?;
        }
    }

    fn free(&mut self) -> Result<&'static str, VehicleError> {
        let mut pacer = Pacer::new(PacerConfig::new(
            self.opts.timing.period_ns(),
            self.opts.wait,
        ))?;
        // Announce ourselves, then fly once the bridge answers.
        self.send_state()?;
        let Some(first) = self.wait_command(&|_| true, true)? else {
            return Ok("signal");
        };
        self.apply(&first);
        let omega_max = self.opts.params.omega_max;
        let grant = hil_common::rt::apply(&self.opts.rt)?;
        grant.log();
        pacer.start();
        loop {
            let tick = pacer.wait();
            self.tick_late_ns = Some(tick.woke_ns.saturating_sub(tick.deadline_ns));
            let mut newest = None;
            let mut came = 0;
            while let Some(n) = self.recv(Duration::ZERO)? {
                self.codec.feed(&self.buf[..n], omega_max, &mut |r| {
                    came += 1;
                    newest = Some(r);
                });
            }
            self.received += came;
            if let Some(r) = newest {
                self.apply(&r);
            }
            if self.record() {
                return Ok("diverged");
            }
            self.send_state()?;
            if self.plant.steps() >= self.opts.timing.steps {
                return Ok("completed");
            }
            self.plant.step();
            pacer.finish_step();
            self.overruns = pacer.stats().overruns;
            if self.shutdown.requested() {
                // The state the last step reached is logged too: the log ends where the body is.
                self.record();
                return Ok("signal");
            }
        }
    }
}
