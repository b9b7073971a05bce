//! `hil bridge` and `hil vehicle`.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;

use clap::{Args, ValueEnum};
use hil_bridge::codec::Protocol;
use hil_bridge::frames::Origin;
use hil_bridge::node::{self, BridgeOptions};
use hil_bridge::wire::WireError;
use hil_loop::shutdown::Shutdown;
use hil_loop::sync::SyncMode;
use hil_plant::node::LogOptions;
use hil_vehicle::betaflight::options::BetaflightOptions;
use hil_vehicle::betaflight::pilot::PilotSpec;
use hil_vehicle::betaflight::report::BetaflightFigures;
use hil_vehicle::{self as vehicle, VehicleOptions};

use super::failure::{Failure, input, runtime};
use super::flight_args::FlightArgs;
use super::process_args::{
    BridgeTransportArgs, DomainArgs, EventsArgs, LoopArgs, RecordArgs, RtArgs, recording_meta,
};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ProtocolArg {
    /// MAVLink v2 HIL (PX4's): HIL_ACTUATOR_CONTROLS out, HIL_STATE_QUATERNION or ODOMETRY in.
    Mavlink,
    /// ArduPilot's SITL JSON interface: servo packets out, JSON states in.
    ArdupilotJson,
    /// (hil vehicle only) Betaflight's SITL flies our plant: states to its UDP 9003, RC to
    /// 9004, motors back on 9002, MSP on TCP 5761; needs --pilot.
    Betaflight,
}

impl ProtocolArg {
    /// The codec of a MAVLink or ArduPilot wire (Betaflight's is not one codec, see
    /// `hil_vehicle::betaflight`).
    fn codec(self) -> Protocol {
        match self {
            ProtocolArg::Mavlink | ProtocolArg::Betaflight => Protocol::Mavlink,
            ProtocolArg::ArdupilotJson => Protocol::ArdupilotJson,
        }
    }
}

/// A duration written like `100ms`, `2s`, `1500us`: longer than 0, shorter than the 1e7 s
/// that [`super::process_args::seconds`] allows.
pub fn duration(s: &str) -> Result<Duration, String> {
    let d = humantime::parse_duration(s).map_err(|e| format!("`{s}`: {e} (write e.g. 100ms)"))?;
    if d.is_zero() {
        Err(format!("`{s}` must be longer than 0"))
    } else if d.as_secs_f64() >= 1e7 {
        Err(format!("`{s}` must be shorter than 1e7 s"))
    } else {
        Ok(d)
    }
}

/// A link that failed to open or run, named `--link`: bad input when the URL is wrong or names a
/// serial device that does not exist, a failure while running otherwise.
fn link_failure(w: WireError) -> Failure {
    let bad_input =
        w.is_input() || matches!(&w, WireError::Serial { path, .. } if !Path::new(path).exists());
    let e = anyhow::Error::new(w).context("--link");
    if bad_input { input(e) } else { runtime(e) }
}

fn origin(s: &str) -> Result<Origin, String> {
    s.parse::<Origin>().map_err(|e| e.to_string())
}

/// The wire both ends of a bridge speak over, and how.
#[derive(Debug, Args)]
pub struct WireArgs {
    /// `udp://HOST:PORT` (the peer listens), `udp-listen://HOST:PORT` (we listen),
    /// `serial:///dev/ttyX?baud=921600`.
    #[arg(long, value_name = "URL")]
    pub link: String,
    /// Local address for `udp://` (only 127.0.0.1 unless told).
    #[arg(long, value_name = "ADDR")]
    pub bind: Option<SocketAddr>,
    #[arg(long, value_enum, default_value = "mavlink")]
    pub protocol: ProtocolArg,
    /// Flat-earth origin of HIL_STATE_QUATERNION positions: `LAT,LON,ALT`.
    #[arg(long, value_name = "LAT,LON,ALT", value_parser = origin, default_value = "47.397742,8.545594,488.0", allow_hyphen_values = true)]
    pub origin: Origin,
}

/// Take the plant's place on the iceoryx2 topics and connect them to a real vehicle or an
/// external simulator over MAVLink HIL or ArduPilot's SITL JSON, by UDP or a serial port.
#[derive(Debug, Args)]
#[command(after_help = "Examples:\n  \
    hil bridge --link udp://127.0.0.1:14560 --sync lockstep     # a MAVLink simulator listening there\n  \
    hil bridge --link serial:///dev/ttyACM0?baud=921600\n  \
    hil bridge --link udp://127.0.0.1:9002 --protocol ardupilot-json\n  \
    hil bridge --link udp://127.0.0.1:14560 --transport zenoh --zenoh-listen tcp/0.0.0.0:7447   # controller on another host")]
pub struct BridgeArgs {
    #[command(flatten)]
    pub flight: FlightArgs,
    #[command(flatten)]
    pub domain: DomainArgs,
    // The bridge speaks its own wire (`--link`); `--transport` is only the controller's side:
    // iceoryx2, or Zenoh to a controller on another host (no socket baselines).
    #[command(flatten)]
    pub carrier: BridgeTransportArgs,
    #[command(flatten)]
    pub pace: LoopArgs,
    #[command(flatten)]
    pub wire: WireArgs,
    #[command(flatten)]
    pub rt: RtArgs,
    #[command(flatten)]
    pub events: EventsArgs,
    /// No fresh RotorCommand for this long: motors off, disarmed. Default: 100ms, or 3 control
    /// periods if longer (free), 100ms (lockstep).
    #[arg(long, value_name = "DURATION", value_parser = duration, allow_hyphen_values = true)]
    pub cmd_timeout: Option<Duration>,
    /// No vehicle state for this long: State published invalid, motors off.
    #[arg(long, value_name = "DURATION", value_parser = duration, default_value = "100ms", allow_hyphen_values = true)]
    pub state_timeout: Duration,
    /// Accept only this MAVLink system id, 1-255 (default: the first one heard).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u8).range(1..), allow_hyphen_values = true)]
    pub peer_sysid: Option<u8>,
    /// Print only the report, as one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// Runs the bridge; how its run ended.
pub fn run_bridge(args: BridgeArgs) -> Result<String, Failure> {
    if args.wire.protocol == ProtocolArg::Betaflight {
        return Err(input(anyhow::anyhow!(
            "--protocol betaflight: Betaflight is a flight controller, the bridge's own part; \
             fly it with `hil vehicle --protocol betaflight` (scripts/betaflight-sitl.sh fly)"
        )));
    }
    let flight = args.flight.flight()?;
    args.domain.ipc().config().map_err(input)?;
    let sync: SyncMode = args.pace.sync.into();
    let control_rate = flight.timing.control_rate_hz;
    let cmd_timeout = args.cmd_timeout.unwrap_or(match sync {
        SyncMode::Lockstep => Duration::from_millis(100),
        _ => hil_loop::sync::default_lost_timeout(flight.timing.control_period_ns()),
    });
    let opts = BridgeOptions {
        topics: args.domain.topics(),
        ipc: args.domain.ipc(),
        zenoh: args.carrier.zenoh()?,
        link: args.wire.link.clone(),
        bind: args.wire.bind,
        protocol: args.wire.protocol.codec(),
        sync,
        wait: args.pace.wait.into(),
        control_rate_hz: control_rate,
        omega_max: flight.config.params.omega_max,
        cmd_timeout,
        state_timeout: args.state_timeout,
        peer_sysid: args.peer_sysid,
        origin: args.wire.origin,
        duration_s: Some(flight.timing.duration_s),
        peer_timeout: args.pace.peer_timeout(),
        export_histograms: args.pace.histograms,
        // Free: a real-time loop at the control rate; lockstep runs as fast as the vehicle.
        rt: args
            .rt
            .request(args.pace.wait.into(), sync != SyncMode::Lockstep),
    };
    let shutdown = Shutdown::on_signals().map_err(runtime)?;
    let report = node::run(&opts, &shutdown).map_err(|e| match e {
        hil_bridge::node::BridgeError::Wire(w) => link_failure(w),
        other => runtime(other),
    })?;
    let text = serde_json::to_string_pretty(&report).map_err(runtime)?;
    if args.json {
        super::stdout::println(&text)?;
    } else {
        eprintln!("{text}");
    }
    Ok(report.ended)
}

/// Our plant behind a wire: the simulator's side of MAVLink HIL or ArduPilot's JSON, so that
/// controller ↔ bridge ↔ UDP or serial ↔ vehicle is a whole rig on one machine.
#[derive(Debug, Args)]
#[command(after_help = "Example (three shells):\n  \
    hil vehicle --link udp-listen://127.0.0.1:14560 --sync lockstep --out rig.csv --mcap rig.mcap\n  \
    hil bridge --link udp://127.0.0.1:14560 --sync lockstep\n  \
    hil controller --sync lockstep\n\
    Betaflight's SITL as the flight controller (scripts/betaflight-sitl.sh fly starts it):\n  \
    hil vehicle --protocol betaflight --link udp://127.0.0.1:9003 --pilot hover:1 --out bf.csv")]
pub struct VehicleArgs {
    #[command(flatten)]
    pub flight: FlightArgs,
    // The vehicle speaks no iceoryx2: no run id, no domain, no transport.
    #[command(flatten)]
    pub pace: LoopArgs,
    #[command(flatten)]
    pub wire: WireArgs,
    #[command(flatten)]
    pub rt: RtArgs,
    #[command(flatten)]
    pub events: EventsArgs,
    #[command(flatten)]
    pub record: RecordArgs,
    /// MAVLink: send ODOMETRY (LOCAL_NED / BODY_FRD) instead of HIL_STATE_QUATERNION.
    #[arg(long)]
    pub odometry: bool,
    /// Betaflight: who moves the sticks: a stick script (columns t,roll,pitch,throttle,yaw,
    /// aux1,aux2; s, then µs) or `hover:ALT` (arm, take off, hold ALT metres and the start
    /// point). Betaflight is the controller: no --law, --reference or --control-rate.
    #[arg(long, value_name = "FILE.csv|hover:ALT", value_parser = pilot, conflicts_with_all = ["law", "reference", "control_rate", "odometry"])]
    pub pilot: Option<PilotSpec>,
    /// Betaflight: no motor packet for this long is a lost controller (motors stopped, the
    /// body falls). Default: 100ms.
    #[arg(long, value_name = "DURATION", value_parser = duration, allow_hyphen_values = true)]
    pub cmd_timeout: Option<Duration>,
    /// Write the run log (the CSV of `hil sim`) here.
    #[arg(long, value_parser = super::paths::output_file, value_name = "FILE.csv")]
    pub out: Option<PathBuf>,
    #[arg(long, default_value_t = 1, value_name = "N", value_parser = clap::value_parser!(u64).range(1..), allow_hyphen_values = true)]
    pub decimate: u64,
    /// Print only the report, as one JSON object.
    #[arg(long)]
    pub json: bool,
}

fn pilot(s: &str) -> Result<PilotSpec, String> {
    s.parse::<PilotSpec>().map_err(|e| e.to_string())
}

/// The plant rates Betaflight can take: it adapts its clock only to states less than 20 ms
/// apart (sitl.c), and a faster one than its 8 kHz gyro loop buys nothing.
const BETAFLIGHT_RATES_HZ: std::ops::RangeInclusive<f64> = 100.0..=8000.0;

/// `--protocol betaflight` and the options that go with it only: what is wrong, or Betaflight's
/// options.
fn betaflight_options(args: &VehicleArgs) -> Result<Option<BetaflightOptions>, Failure> {
    let refuse = |m: String| Err(input(anyhow::anyhow!(m)));
    if args.wire.protocol != ProtocolArg::Betaflight {
        if args.pilot.is_some() {
            return refuse("--pilot: only Betaflight has sticks (--protocol betaflight)".into());
        }
        if args.cmd_timeout.is_some() {
            return refuse("--cmd-timeout: only for --protocol betaflight".into());
        }
        return Ok(None);
    }
    let Some(pilot) = args.pilot.clone() else {
        return refuse(
            "--protocol betaflight needs --pilot FILE.csv or --pilot hover:ALT: Betaflight \
             flies angles and rates, someone must move its sticks"
                .into(),
        );
    };
    if args.pace.sync != super::process_args::SyncArg::Free {
        return refuse(format!(
            "--sync {}: Betaflight's SITL runs on its own clock, in real time; it has no \
             lockstep (use --sync free, the default)",
            args.pace.sync_name()
        ));
    }
    if !BETAFLIGHT_RATES_HZ.contains(&args.flight.course.plant_rate) {
        return refuse(format!(
            "--plant-rate {}: Betaflight takes states at {} to {} Hz",
            args.flight.course.plant_rate,
            BETAFLIGHT_RATES_HZ.start(),
            BETAFLIGHT_RATES_HZ.end()
        ));
    }
    Ok(Some(BetaflightOptions {
        pilot,
        cmd_timeout: args.cmd_timeout.unwrap_or(Duration::from_millis(100)),
    }))
}

/// Runs the vehicle; how its run ended.
pub fn run_vehicle(args: VehicleArgs) -> Result<String, Failure> {
    let betaflight = betaflight_options(&args)?;
    let flight = args.flight.flight()?;
    let meta = recording_meta(
        "vehicle",
        &flight.law.to_string(),
        &flight.reference,
        &flight.timing,
        args.pace.sync_name(),
    );
    let recording = args.record.open("vehicle", args.decimate, &meta)?;
    let opts = VehicleOptions {
        link: args.wire.link.clone(),
        bind: args.wire.bind,
        protocol: args.wire.protocol.codec(),
        sync: args.pace.sync.into(),
        wait: args.pace.wait.into(),
        // As `hil plant`: a floor in the real-time rigs, the paper's free space in lockstep.
        body: flight.body(args.pace.sync != super::process_args::SyncArg::Lockstep),
        origin: args.wire.origin,
        odometry: args.odometry,
        log: args.out.clone().map(|path| LogOptions {
            path,
            decimate: args.decimate,
        }),
        peer_timeout: args.pace.peer_timeout(),
        export_histograms: args.pace.histograms,
        // Free: the vehicle's own real-time loop; lockstep runs as fast as the bridge answers.
        // Beside Betaflight's SITL, which runs at normal priority on the same two cores, `auto`
        // asks for no SCHED_FIFO: a real-time simulator starved it once in nine flights here
        // (its arming flags never stayed clear for a second); `--rt-priority N` still does.
        rt: args.rt.request(
            args.pace.wait.into(),
            args.pace.sync != super::process_args::SyncArg::Lockstep && betaflight.is_none(),
        ),
        recording,
        betaflight,
    };
    let shutdown = Shutdown::on_signals().map_err(runtime)?;
    let report = vehicle::run(&opts, &shutdown).map_err(|e| match e {
        hil_vehicle::VehicleError::Wire(w) => link_failure(w),
        other => runtime(other),
    })?;
    if args.json {
        super::stdout::json(&report)?;
    } else {
        super::stdout::print(&super::sim::summary_table_titled(
            "hil vehicle",
            &report.summary,
        ))?;
        if let Some(bf) = &report.betaflight {
            super::stdout::print(&betaflight_summary(bf))?;
        }
    }
    if report.ended == "controller-lost" {
        let at = report
            .betaflight
            .as_ref()
            .and_then(|b| b.controller_lost_at_s)
            .unwrap_or(f64::NAN);
        return Err(Failure::Ended {
            how: report.ended.to_owned(),
            error: anyhow::anyhow!(
                "Betaflight was lost at t = {at:.3} s (no motor packet for {} ms): the motors \
                 stopped and the body fell; the run ended when it landed",
                opts.betaflight
                    .as_ref()
                    .map_or(0, |b| b.cmd_timeout.as_millis())
            ),
        });
    }
    Ok(report.ended.to_owned())
}

/// The Betaflight figures, for people.
fn betaflight_summary(b: &BetaflightFigures) -> String {
    let opt = |v: Option<f64>, unit: &str| v.map_or("-".to_owned(), |v| format!("{v:.4} {unit}"));
    let l = &b.fdm_to_motor_ns;
    format!(
        "  Betaflight armed           {}\n  \
         max tilt                   {:.2} deg\n  \
         take-off done at           {}\n  \
         altitude error rms / max   {} / {}\n  \
         horizontal drift max/final {:.4} m / {:.4} m\n  \
         state → motor packet       {:.1} / {:.1} / {:.1} µs (p50 / p99 / max, {} pairs)\n  \
         packets state/motor/rc     {} / {} / {}\n  \
         Betaflight lost at         {}\n",
        if b.armed { "yes" } else { "no" },
        b.attitude_max_deg,
        opt(b.takeoff_s, "s"),
        opt(b.altitude_rms_error_m, "m"),
        opt(b.altitude_max_error_m, "m"),
        b.horizontal_drift_m,
        b.horizontal_final_m,
        l.p50 as f64 / 1e3,
        l.p99 as f64 / 1e3,
        l.max as f64 / 1e3,
        l.count,
        b.state_packets,
        b.motor_packets,
        b.rc_packets,
        opt(b.controller_lost_at_s, "s"),
    )
}
