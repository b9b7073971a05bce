//! `hil bridge` and `hil vehicle`.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;

use clap::{Args, ValueEnum};
use hil_bridge::codec::Protocol;
use hil_bridge::frames::Origin;
use hil_bridge::node::{self, BridgeOptions};
use hil_bridge::vehicle::{self, VehicleOptions};
use hil_bridge::wire::WireError;
use hil_common::shutdown::Shutdown;
use hil_common::sync::SyncMode;
use hil_plant::node::LogOptions;

use super::flight_args::FlightArgs;
use super::process_args::{DomainArgs, EventsArgs, LoopArgs, RecordArgs, RtArgs, recording_meta};
use super::{Failure, input, runtime};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ProtocolArg {
    /// MAVLink v2 HIL (PX4's): HIL_ACTUATOR_CONTROLS out, HIL_STATE_QUATERNION or ODOMETRY in.
    Mavlink,
    /// ArduPilot's SITL JSON interface: servo packets out, JSON states in.
    ArdupilotJson,
}

impl From<ProtocolArg> for Protocol {
    fn from(p: ProtocolArg) -> Self {
        match p {
            ProtocolArg::Mavlink => Protocol::Mavlink,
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
    hil bridge --link udp://127.0.0.1:9002 --protocol ardupilot-json")]
pub struct BridgeArgs {
    #[command(flatten)]
    pub flight: FlightArgs,
    #[command(flatten)]
    pub domain: DomainArgs,
    // The bridge speaks its own wire (`--link`), so it has no `--transport`.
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
    let flight = args.flight.flight()?;
    args.domain.ipc().config().map_err(input)?;
    let sync: SyncMode = args.pace.sync.into();
    let control_rate = flight.timing.control_rate_hz;
    let cmd_timeout = args.cmd_timeout.unwrap_or(match sync {
        SyncMode::Lockstep => Duration::from_millis(100),
        _ => hil_common::sync::default_lost_timeout(flight.timing.control_period_ns()),
    });
    let opts = BridgeOptions {
        topics: args.domain.topics(),
        ipc: args.domain.ipc(),
        link: args.wire.link.clone(),
        bind: args.wire.bind,
        protocol: args.wire.protocol.into(),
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
    hil controller --sync lockstep")]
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
    /// Write the run log (the CSV of `hil sim`) here.
    #[arg(long, value_parser = super::output_file, value_name = "FILE.csv")]
    pub out: Option<PathBuf>,
    #[arg(long, default_value_t = 1, value_name = "N", value_parser = clap::value_parser!(u64).range(1..), allow_hyphen_values = true)]
    pub decimate: u64,
    /// Print only the report, as one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// Runs the vehicle; how its run ended.
pub fn run_vehicle(args: VehicleArgs) -> Result<String, Failure> {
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
        protocol: args.wire.protocol.into(),
        sync: args.pace.sync.into(),
        wait: args.pace.wait.into(),
        params: flight.config.params,
        disturbance: flight.config.disturbance,
        // As `hil plant`: a floor in the real-time rigs, the paper's free space in lockstep.
        ground: flight
            .config
            .ground
            .unwrap_or(args.pace.sync != super::process_args::SyncArg::Lockstep),
        reference: flight.reference,
        timing: flight.timing,
        law: flight.law.to_string(),
        origin: args.wire.origin,
        odometry: args.odometry,
        log: args.out.clone().map(|path| LogOptions {
            path,
            decimate: args.decimate,
        }),
        peer_timeout: args.pace.peer_timeout(),
        export_histograms: args.pace.histograms,
        // Free: the vehicle's own real-time loop; lockstep runs as fast as the bridge answers.
        rt: args.rt.request(
            args.pace.wait.into(),
            args.pace.sync != super::process_args::SyncArg::Lockstep,
        ),
        recording,
    };
    let shutdown = Shutdown::on_signals().map_err(runtime)?;
    let report = vehicle::run(&opts, &shutdown).map_err(|e| match e {
        hil_bridge::vehicle::VehicleError::Wire(w) => link_failure(w),
        other => runtime(other),
    })?;
    if args.json {
        super::stdout::json(&report)?;
    } else {
        super::stdout::print(&super::sim::summary_table_titled(
            "hil vehicle",
            &report.summary,
        ))?;
    }
    Ok(report.ended.to_owned())
}
