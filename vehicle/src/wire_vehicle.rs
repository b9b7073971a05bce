//! `hil vehicle`: our plant behind a wire, playing the simulator's side of either protocol, so
//! that controller ↔ bridge ↔ UDP or serial ↔ vehicle is a whole rig on one machine.
//!
//! In lockstep the vehicle sends state k and waits for the command answering it (MAVLink: the
//! same time stamp; ArduPilot JSON: the next servo packet, the first one only starting the
//! physics), applies it, logs, and integrates one step, as `hil sim` does.

use std::time::Duration;

use hil_loop::clock::monotonic_ns;
use hil_loop::histogram::LatencyHistogram;
use hil_loop::pacer::{Pacer, PacerConfig};
use hil_loop::shutdown::Shutdown;
use hil_loop::sync::SyncMode;
use hil_plant::plant::Plant;
use hil_record::events::{EventSink, LoopEvent, Status};
use hil_record::flight_channels::StepFigures;
use hil_record::flight_stats::FlightStats;
use hil_record::report::histogram_map;

use hil_bridge::codec::{Protocol, Received, VehicleCodec};
use hil_bridge::wire::{self, Wire, WireError};

use hil_node::drive::{Flow, Turn, Turns, drive};
use hil_node::recorder::Recorder;
use hil_node::status::StatusTimer;
use hil_plant::body;

use crate::options::VehicleOptions;
use crate::report::{VehicleError, VehicleReport};

struct Vehicle<'a> {
    opts: &'a VehicleOptions,
    shutdown: &'a Shutdown,
    wire: Box<dyn Wire>,
    codec: VehicleCodec,
    plant: Plant,
    stats: FlightStats,
    rows: Option<hil_record::log_writer::RowSink>,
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
    status: StatusTimer,
    /// For the recording: how late this tick woke (free), the last round trip (lockstep).
    tick_late_ns: Option<u64>,
    round_trip_ns: Option<u64>,
    /// Lockstep over ArduPilot JSON: the frame count of the servo packet applied last.
    last_frame: Option<u32>,
}

/// How often a vehicle waiting for its first command sends its state again (ns).
const RESEND_NS: u64 = 20_000_000;

/// The vehicle over MAVLink HIL or ArduPilot JSON, until the flight ends, a signal arrives or
/// the bridge is lost.
pub fn run(opts: &VehicleOptions, shutdown: &Shutdown) -> Result<VehicleReport, VehicleError> {
    let wire = wire::open(&opts.link, opts.bind)?;
    tracing::info!("vehicle: {} over {}", opts.protocol.name(), wire.describe());
    let plant = body::at_start(&opts.body)?;
    let (recorder, events, rows) = Recorder::start(
        "vehicle",
        opts.log.as_ref(),
        opts.recording.as_ref(),
        opts.sync == SyncMode::Lockstep,
    )?;
    let mut v = Vehicle {
        opts,
        shutdown,
        codec: VehicleCodec::new(opts.protocol, opts.origin, opts.odometry),
        wire,
        plant,
        stats: FlightStats::new(opts.body.timing.duration_s),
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
        status: StatusTimer::default(),
        tick_late_ns: None,
        round_trip_ns: None,
        last_frame: None,
    };
    let started = monotonic_ns();
    let ended = v.fly();
    let wall = (monotonic_ns() - started) as f64 / 1e9;
    // A failed flight drops its record unfinished (its threads still write what they have).
    let ended = ended?;
    let recorded = recorder.finish(&v.events, v.rows.take(), ended)?;
    Ok(VehicleReport {
        summary: opts.body.summary(&v.plant, &v.stats, wall),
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
        log_rows: recorded.log_rows,
        round_trip_ns: v.round_trip.summary(),
        overruns: v.overruns,
        events: recorded.events,
        ended,
        histograms: opts
            .export_histograms
            .then(|| histogram_map(&[("round_trip_ns", &v.round_trip)])),
        recording: recorded.recording,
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
        let r = self.opts.body.reference.sample(self.plant.time());
        if let Some(rows) = &mut self.rows {
            let free = self.opts.sync != SyncMode::Lockstep;
            rows.note(
                if self.armed {
                    0
                } else {
                    hil_link::messages::flags::FAILSAFE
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
        let diverged = body::record_step(&self.plant, &r, &mut self.stats, self.rows.as_mut());
        self.status();
        diverged
    }

    /// Every 100 ms ([`StatusTimer`]): the flight so far (the commands applied to the body, the
    /// tracking error), for whoever watches the events.
    fn status(&mut self) {
        if !self.status.due(monotonic_ns()) {
            return;
        }
        self.events.emit(LoopEvent::Status(Status {
            overruns: self.overruns,
            failsafe: !self.armed,
            commands_applied: self.commands - self.disarmed,
            ..body::status(&self.plant, &self.stats)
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
        let omega_max = self.opts.body.params.omega_max;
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

    /// The flight: the first exchange with the bridge, then the loop; how it ended.
    fn fly(&mut self) -> Result<&'static str, VehicleError> {
        let shutdown = self.shutdown;
        if self.opts.sync == SyncMode::Lockstep {
            if let Some(how) = self.start_lockstep()? {
                return Ok(how);
            }
            return Ok(drive(self, None, shutdown)?.how);
        }
        let mut pacer = Pacer::new(PacerConfig::new(
            self.opts.body.timing.period_ns(),
            self.opts.wait,
        ))?;
        if !self.start_free()? {
            return Ok("signal");
        }
        let grant = hil_loop::rt::apply(&self.opts.rt)?;
        grant.log();
        Ok(drive(self, Some(&mut pacer), shutdown)?.how)
    }

    /// Lockstep, before the loop: the first exchange with the bridge, which differs by protocol.
    /// The end of the flight if it ended there (a signal, or at once).
    fn start_lockstep(&mut self) -> Result<Option<&'static str>, VehicleError> {
        if self.opts.protocol == Protocol::ArdupilotJson {
            // The bridge's first packet only starts the physics: answer it with state 0.
            let Some(first) = self.wait_command(&|_| true, false)? else {
                return Ok(Some("signal"));
            };
            self.last_frame = first.frame_count;
            self.send_state()?;
            return Ok(None);
        }
        // State 0 again and again until the bridge answers it: a listening vehicle learns
        // where the bridge is only from the bridge's first datagram.
        let start = monotonic_ns();
        let limit = self.opts.peer_timeout.as_nanos() as u64;
        let omega_max = self.opts.body.params.omega_max;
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
                return Ok(Some("signal"));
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
        Ok(match self.step_on()? {
            Flow::End(how) => Some(how),
            Flow::Go => None,
        })
    }

    /// The lockstep turn: the command answering the state sent, one step, the next state.
    fn lockstep(&mut self) -> Result<Flow, VehicleError> {
        let t = self.time_usec();
        let lf = self.last_frame;
        let wanted = move |r: &Received| match (r.time_usec, r.frame_count) {
            (Some(ts), _) => ts == t,
            (None, Some(fc)) => lf.is_none_or(|l| fc != l),
            _ => false,
        };
        let Some(cmd) = self.wait_command(&wanted, false)? else {
            return Ok(Flow::End("signal"));
        };
        let round_trip = monotonic_ns() - self.sent_ns;
        self.round_trip.record(round_trip);
        self.round_trip_ns = Some(round_trip);
        self.last_frame = cmd.frame_count.or(self.last_frame);
        self.apply(&cmd);
        self.step_on()
    }

    /// Free, before the loop: announce ourselves, then fly once the bridge answers. False if a
    /// signal came first.
    fn start_free(&mut self) -> Result<bool, VehicleError> {
        self.send_state()?;
        let Some(first) = self.wait_command(&|_| true, true)? else {
            return Ok(false);
        };
        self.apply(&first);
        Ok(true)
    }

    /// The free turn: the newest command in, the state out, one step.
    fn free(&mut self, turn: Turn) -> Result<Flow, VehicleError> {
        self.tick_late_ns = turn.late_ns;
        self.overruns = turn.overruns.unwrap_or(0);
        let omega_max = self.opts.body.params.omega_max;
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
            return Ok(Flow::End("diverged"));
        }
        self.send_state()?;
        if self.plant.steps() >= self.opts.body.timing.steps {
            return Ok(Flow::End("completed"));
        }
        self.plant.step();
        Ok(Flow::Go)
    }

    /// Lockstep, a command applied: the step logged, taken, and the next state sent.
    fn step_on(&mut self) -> Result<Flow, VehicleError> {
        if self.record() {
            return Ok(Flow::End("diverged"));
        }
        if self.plant.steps() >= self.opts.body.timing.steps {
            return Ok(Flow::End("completed"));
        }
        self.plant.step();
        self.send_state()?;
        Ok(Flow::Go)
    }
}

/// The vehicle's turn: one step of the body, in lockstep with the bridge or on its own clock.
impl Turns for Vehicle<'_> {
    type Error = VehicleError;

    fn turn(&mut self, turn: Turn) -> Result<Flow, VehicleError> {
        match self.opts.sync {
            SyncMode::Lockstep => self.lockstep(),
            _ => self.free(turn),
        }
    }

    fn stopped(&mut self) -> Result<(), VehicleError> {
        if self.opts.sync != SyncMode::Lockstep {
            // The state the last step reached is logged too: the log ends where the body is.
            self.record();
        }
        Ok(())
    }
}
