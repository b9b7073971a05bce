//! Options of the processes (`hil plant`, `hil controller`, `hil bridge`, `hil vehicle`) and of
//! `hil run`, which passes them on, in groups so that each command takes only those it uses:
//! where the run lives, how the loops keep time, what carries the messages, what real-time
//! settings to ask for.

use std::time::Duration;

use clap::{Args, ValueEnum};
use hil_link::ipc::{DEFAULT_PREFIX, IpcOptions};
use hil_link::link::{Transport, ZenohEndpoints, parse_zenoh_endpoint};
use hil_link::topics::{RunId, Topics};
use hil_loop::pacer::WaitStrategy;
use hil_loop::rt::RtRequest;
use hil_loop::sync::SyncMode;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SyncArg {
    /// The plant is the clock: bit for bit the trajectory of `hil sim`.
    Lockstep,
    /// Two independent real-time loops, newest-sample semantics.
    Free,
    /// The controller wakes on each State and answers at once.
    Triggered,
}

impl From<SyncArg> for SyncMode {
    fn from(s: SyncArg) -> Self {
        match s {
            SyncArg::Lockstep => SyncMode::Lockstep,
            SyncArg::Free => SyncMode::Free,
            SyncArg::Triggered => SyncMode::Triggered,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum WaitArg {
    /// clock_nanosleep to each deadline.
    Sleep,
    /// clock_nanosleep to the deadline minus a margin, then spin.
    Hybrid,
    /// Busy-wait (refused under SCHED_FIFO while RT throttling is on).
    Spin,
}

impl From<WaitArg> for WaitStrategy {
    fn from(w: WaitArg) -> Self {
        match w {
            WaitArg::Sleep => WaitStrategy::Sleep,
            WaitArg::Hybrid => WaitStrategy::Hybrid,
            WaitArg::Spin => WaitStrategy::Spin,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum TransportArg {
    /// iceoryx2 shared memory, zero-copy: the framework.
    Iceoryx2,
    /// UDP on 127.0.0.1 (a baseline for `hil bench`).
    Udp,
    /// Unix datagram sockets (a baseline for `hil bench`).
    Uds,
    /// Zenoh in peer mode: the plant and the controller on two hosts (a build with the cargo
    /// feature `zenoh`; docs/two-hosts.md).
    Zenoh,
}

/// What carries the bridge's messages to the controller: shared memory on one host, or Zenoh
/// (the controller on another host). The bridge's own wire is `--link`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum BridgeTransportArg {
    /// iceoryx2 shared memory, zero-copy.
    Iceoryx2,
    /// Zenoh in peer mode (a build with the cargo feature `zenoh`).
    Zenoh,
}

/// The bridge's side of the controller: `--transport iceoryx2|zenoh` and Zenoh's endpoints.
#[derive(Debug, Clone, Args)]
pub struct BridgeTransportArgs {
    /// What carries State and RotorCommand to the controller (the bridge's own wire is --link).
    #[arg(long, value_enum, default_value = "iceoryx2")]
    pub transport: BridgeTransportArg,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

impl BridgeTransportArgs {
    /// Zenoh's endpoints, or `None` for iceoryx2; refused (exit code 2) if not built.
    pub fn zenoh(&self) -> Result<Option<ZenohEndpoints>, super::failure::Failure> {
        match self.transport {
            BridgeTransportArg::Iceoryx2 => Ok(None),
            BridgeTransportArg::Zenoh => {
                refuse_unbuilt_zenoh(TransportArg::Zenoh)?;
                Ok(Some(self.zenoh.endpoints()))
            }
        }
    }
}

/// Whether this binary has the Zenoh link (the cargo feature `zenoh`).
pub const ZENOH_BUILT: bool = cfg!(feature = "zenoh");

/// `--transport zenoh` in a build without the feature: a clear refusal, exit code 2.
pub fn refuse_unbuilt_zenoh(t: TransportArg) -> Result<(), super::failure::Failure> {
    if t == TransportArg::Zenoh && !ZENOH_BUILT {
        return Err(super::failure::input(anyhow::anyhow!(
            "--transport zenoh: this `hil` was built without Zenoh (the cargo feature `zenoh`); \
             build it with `cargo build --release --features zenoh` (docs/two-hosts.md)"
        )));
    }
    Ok(())
}

fn run_id(s: &str) -> Result<RunId, String> {
    s.parse()
        .map_err(|e: hil_link::topics::BadRunId| e.to_string())
}

/// An absolute folder (iceoryx2 creates it when missing), not a file.
pub fn iox2_root(s: &str) -> Result<String, String> {
    let path = std::path::Path::new(s);
    if !path.is_absolute() {
        Err(format!("`{s}` is not an absolute path"))
    } else if path.exists() && !path.is_dir() {
        Err(format!("`{s}` is a file, not a folder"))
    } else {
        Ok(s.to_owned())
    }
}

/// A positive, finite number of seconds.
pub fn seconds(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .parse()
        .map_err(|_| format!("`{s}` is not a number of seconds"))?;
    if v.is_finite() && v > 0.0 && v < 1e7 {
        Ok(v)
    } else {
        Err(format!("`{s}` must be a finite number of seconds > 0"))
    }
}

/// Where a run lives: the same for every process of a run that speaks iceoryx2.
#[derive(Debug, Clone, Args)]
pub struct DomainArgs {
    /// The run's topics are `hil/<RUN_ID>/state` and `hil/<RUN_ID>/rotor_cmd`.
    #[arg(long, default_value = "default", value_parser = run_id, env = "HIL_RUN_ID")]
    pub run_id: RunId,
    /// iceoryx2 file prefix (its domain): runs with different prefixes never meet.
    #[arg(long, default_value = DEFAULT_PREFIX, value_name = "PREFIX", env = "HIL_IOX2_PREFIX")]
    pub iox2_prefix: String,
    /// iceoryx2 folder (default: iceoryx2's own, /tmp/iceoryx2).
    #[arg(long, value_name = "DIR", value_parser = iox2_root, env = "HIL_IOX2_ROOT")]
    pub iox2_root: Option<String>,
}

impl DomainArgs {
    pub fn topics(&self) -> Topics {
        Topics::new(self.run_id.clone())
    }
    pub fn ipc(&self) -> IpcOptions {
        IpcOptions {
            prefix: self.iox2_prefix.clone(),
            root: self.iox2_root.clone(),
        }
    }
    /// The same options as arguments, for a supervisor to pass on.
    pub fn to_args(&self) -> Vec<String> {
        let mut v: Vec<String> = vec![
            "--run-id".into(),
            self.run_id.to_string(),
            "--iox2-prefix".into(),
            self.iox2_prefix.clone(),
        ];
        if let Some(root) = &self.iox2_root {
            v.extend(["--iox2-root".into(), root.clone()]);
        }
        v
    }
    /// The same options as the environment variables they may come from.
    pub fn to_env(&self) -> Vec<(&'static str, String)> {
        let mut v = vec![
            ("HIL_RUN_ID", self.run_id.to_string()),
            ("HIL_IOX2_PREFIX", self.iox2_prefix.clone()),
        ];
        if let Some(root) = &self.iox2_root {
            v.push(("HIL_IOX2_ROOT", root.clone()));
        }
        v
    }
}

/// How a process's loop keeps time with its peer: the same for both ends of a run, whatever
/// carries the messages.
#[derive(Debug, Clone, Args)]
pub struct LoopArgs {
    /// How the plant and the controller keep time with each other.
    #[arg(long, value_enum, default_value = "free", env = "HIL_SYNC")]
    pub sync: SyncArg,
    /// How a loop waits for its next deadline (and, in lockstep, for its peer).
    #[arg(long, value_enum, default_value = "hybrid", env = "HIL_WAIT")]
    pub wait: WaitArg,
    /// Put every histogram whole (HdrHistogram V2, base64) into the JSON report, for `hil bench`.
    #[arg(long, hide = true, env = "HIL_HISTOGRAMS", value_parser = clap::builder::FalseyValueParser::new())]
    pub histograms: bool,
    /// How long to wait for the peer process to appear (s).
    #[arg(long, default_value = "30", value_name = "S", value_parser = seconds, allow_hyphen_values = true, env = "HIL_PEER_TIMEOUT")]
    pub peer_timeout: f64,
}

impl LoopArgs {
    pub fn sync_name(&self) -> &'static str {
        SyncMode::from(self.sync).name()
    }
    pub fn peer_timeout(&self) -> Duration {
        Duration::from_secs_f64(self.peer_timeout)
    }
    /// The same options as arguments, for a supervisor to pass on.
    pub fn to_args(&self) -> Vec<String> {
        let mut v: Vec<String> = vec![
            "--sync".into(),
            self.sync_name().into(),
            "--wait".into(),
            WaitStrategy::from(self.wait).to_string(),
            "--peer-timeout".into(),
            self.peer_timeout.to_string(),
        ];
        if self.histograms {
            v.push("--histograms".into());
        }
        v
    }
    /// The same options as the environment variables they may come from.
    pub fn to_env(&self) -> Vec<(&'static str, String)> {
        vec![
            ("HIL_SYNC", self.sync_name().into()),
            ("HIL_WAIT", WaitStrategy::from(self.wait).to_string()),
            ("HIL_PEER_TIMEOUT", self.peer_timeout.to_string()),
            (
                "HIL_HISTOGRAMS",
                if self.histograms { "1" } else { "0" }.into(),
            ),
        ]
    }
}

/// What carries the messages between the plant and the controller.
#[derive(Debug, Clone, Args)]
pub struct TransportArgs {
    /// What carries the messages. The sockets are the baselines the framework is measured
    /// against.
    #[arg(long, value_enum, default_value = "iceoryx2")]
    pub transport: TransportArg,
    /// `--transport udp`: the plant's port on 127.0.0.1; the controller's is the next one.
    #[arg(long, default_value_t = 47800, value_name = "PORT", value_parser = clap::value_parser!(u16).range(1..65535), allow_hyphen_values = true)]
    pub udp_port: u16,
    /// `--transport uds`: the folder of the two socket files (default: the temp folder).
    #[arg(long, value_name = "DIR", value_parser = super::paths::existing_dir)]
    pub uds_dir: Option<std::path::PathBuf>,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

/// Where a Zenoh peer listens and what it connects to (`--transport zenoh`).
#[derive(Debug, Clone, Args)]
pub struct ZenohArgs {
    /// `--transport zenoh`: listen here, e.g. `tcp/0.0.0.0:7447` (repeat, or comma-separated).
    /// With neither this nor --zenoh-connect: the plant listens on tcp/127.0.0.1:7447 and the
    /// controller connects to it.
    #[arg(long, value_name = "ENDPOINT", value_delimiter = ',', value_parser = parse_zenoh_endpoint)]
    pub zenoh_listen: Vec<String>,
    /// `--transport zenoh`: connect to the peer there, e.g. `tcp/10.0.0.1:7447`.
    #[arg(long, value_name = "ENDPOINT", value_delimiter = ',', value_parser = parse_zenoh_endpoint)]
    pub zenoh_connect: Vec<String>,
    /// `--transport zenoh`: find peers by multicast scouting too (off: only the named ones).
    #[arg(long)]
    pub zenoh_scouting: bool,
    /// `--transport zenoh`: Zenoh's low-latency transport (no QoS lanes); give it to both sides.
    #[arg(long)]
    pub zenoh_lowlatency: bool,
}

impl ZenohArgs {
    pub fn endpoints(&self) -> ZenohEndpoints {
        ZenohEndpoints {
            listen: self.zenoh_listen.clone(),
            connect: self.zenoh_connect.clone(),
            scouting: self.zenoh_scouting,
            lowlatency: self.zenoh_lowlatency,
        }
    }

    /// The options but the endpoints, for a supervisor that gives each process its own.
    pub fn flags(&self) -> Vec<String> {
        let mut v = Vec::new();
        if self.zenoh_scouting {
            v.push("--zenoh-scouting".into());
        }
        if self.zenoh_lowlatency {
            v.push("--zenoh-lowlatency".into());
        }
        v
    }
}

impl TransportArgs {
    /// The transport of the run `run_id` (its socket files are named after it).
    pub fn transport(&self, run_id: &RunId) -> Transport {
        match self.transport {
            TransportArg::Iceoryx2 => Transport::Iceoryx2,
            TransportArg::Udp => {
                let at = |port: u16| std::net::SocketAddr::from(([127, 0, 0, 1], port));
                Transport::Udp {
                    plant: at(self.udp_port),
                    controller: at(self.udp_port + 1),
                }
            }
            TransportArg::Uds => {
                let dir = self.uds_dir.clone().unwrap_or_else(std::env::temp_dir);
                Transport::Uds {
                    plant: dir.join(format!("hil-{run_id}-plant.sock")),
                    controller: dir.join(format!("hil-{run_id}-controller.sock")),
                }
            }
            TransportArg::Zenoh => Transport::Zenoh(self.zenoh.endpoints()),
        }
    }

    /// The same options as arguments, for a supervisor to pass on.
    pub fn to_args(&self, run_id: &RunId) -> Vec<String> {
        let mut v: Vec<String> = vec![
            "--transport".into(),
            Transport::name(&self.transport(run_id)).into(),
            "--udp-port".into(),
            self.udp_port.to_string(),
        ];
        if let Some(dir) = &self.uds_dir {
            v.extend(["--uds-dir".into(), dir.display().to_string()]);
        }
        // The endpoints are each process's own (one listens, the other connects): a supervisor
        // adds them per process.
        v.extend(self.zenoh.flags());
        v
    }
}

/// Every option of a run, for the processes that take them all (`hil plant`, `hil controller`)
/// and `hil run`, which passes them on. `hil bridge` takes the domain and the loop (it speaks
/// its own wire, not a transport); `hil vehicle` the loop alone (it speaks no iceoryx2).
#[derive(Debug, Clone, Args)]
pub struct RunArgs {
    #[command(flatten)]
    pub domain: DomainArgs,
    #[command(flatten)]
    pub pace: LoopArgs,
    #[command(flatten)]
    pub carrier: TransportArgs,
}

impl RunArgs {
    pub fn topics(&self) -> Topics {
        self.domain.topics()
    }
    pub fn ipc(&self) -> IpcOptions {
        self.domain.ipc()
    }
    /// The transport, refused (exit code 2) if this build cannot carry it.
    pub fn transport(&self) -> Result<Transport, super::failure::Failure> {
        refuse_unbuilt_zenoh(self.carrier.transport)?;
        Ok(self.carrier.transport(&self.domain.run_id))
    }

    /// What a node of this run is run with: these options, the real-time request `rt`, and
    /// what it records.
    pub fn node(
        &self,
        rt: hil_loop::rt::RtRequest,
        log: Option<hil_record::log_writer::LogOptions>,
        recording: Option<hil_record::recording::Recording>,
    ) -> Result<hil_node::options::NodeOptions, super::failure::Failure> {
        Ok(hil_node::options::NodeOptions {
            topics: self.topics(),
            ipc: self.ipc(),
            transport: self.transport()?,
            sync: self.pace.sync.into(),
            wait: self.pace.wait.into(),
            rt,
            peer_timeout: self.pace.peer_timeout(),
            export_histograms: self.pace.histograms,
            log,
            recording,
        })
    }

    /// The same options as arguments, for a supervisor to pass on.
    pub fn to_args(&self) -> Vec<String> {
        let mut v = self.domain.to_args();
        v.extend(self.pace.to_args());
        v.extend(self.carrier.to_args(&self.domain.run_id));
        v
    }
}

/// Where a process writes its events (one JSON object per line: failsafe entered, peer lost,
/// status, ended, ...): what tools read instead of the human log. A supervisor sets
/// `HIL_EVENTS` to a descriptor of its own.
#[derive(Debug, Clone, Args)]
pub struct EventsArgs {
    /// Append the process's events here, one JSON object per line (see docs/events.md).
    #[arg(long, value_name = "FILE.jsonl", env = hil_record::events::EVENTS_ENV, value_parser = super::paths::output_file)]
    pub events: Option<std::path::PathBuf>,
}

impl EventsArgs {
    /// Opens the events output of process `role`.
    pub fn open(&self, role: &'static str) -> Result<(), super::failure::Failure> {
        hil_record::events::init_output(role, self.events.as_deref())
            .map_err(|e| super::failure::input(anyhow::Error::new(e).context("--events")))
    }
}

/// Real-time settings of one process; each is reported at start and none is fatal when refused.
#[derive(Debug, Clone, Args)]
pub struct RtArgs {
    /// Pin the loop to this CPU.
    #[arg(long, value_name = "N", allow_hyphen_values = true)]
    pub cpu: Option<usize>,
    /// SCHED_FIFO: `auto` (the default) asks for it at priority 40 where the loop is paced
    /// (free, triggered, lockstep --realtime) and waits by sleep or hybrid, and runs at normal
    /// priority if refused (no root, CAP_SYS_NICE or RLIMIT_RTPRIO); `off` never asks; `N`
    /// (1-99) asks for that priority in every mode.
    #[arg(long, value_name = "auto|off|N", default_value = "auto", value_parser = rt_priority, allow_hyphen_values = true)]
    pub rt_priority: RtPriority,
    /// Hold /dev/cpu_dma_latency open with this value (µs), as cyclictest does: 0 keeps the
    /// core out of deep idle states.
    #[arg(long, value_name = "US", value_parser = clap::value_parser!(i32).range(0..), allow_hyphen_values = true)]
    pub cpu_dma_latency: Option<i32>,
    /// Do not lock the process's memory (mlockall is asked for by default).
    #[arg(long)]
    pub no_mlockall: bool,
}

/// `--rt-priority`: whether and at what priority a loop asks for SCHED_FIFO.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RtPriority {
    Auto,
    Off,
    Fixed(i32),
}

/// The priority `--rt-priority auto` asks for: above every normal thread, below the kernel's
/// threaded interrupt handlers (50), so that the machine's devices are still served.
pub const AUTO_RT_PRIORITY: i32 = 40;

impl std::fmt::Display for RtPriority {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RtPriority::Auto => f.write_str("auto"),
            RtPriority::Off => f.write_str("off"),
            RtPriority::Fixed(p) => write!(f, "{p}"),
        }
    }
}

pub fn rt_priority(s: &str) -> Result<RtPriority, String> {
    match s {
        "auto" => Ok(RtPriority::Auto),
        "off" => Ok(RtPriority::Off),
        _ => match s.parse::<i32>() {
            Ok(p) if (1..=99).contains(&p) => Ok(RtPriority::Fixed(p)),
            _ => Err(format!("`{s}` is not auto, off or a priority from 1 to 99")),
        },
    }
}

/// Bytes of stack the loop pre-faults before it starts.
const PREFAULT_STACK: usize = 256 * 1024;

impl RtArgs {
    /// What to ask for, for a loop that waits with `wait` and is `paced` (runs on deadlines or
    /// on its peer's, not flat out: flat out, two SCHED_FIFO processes would take both cores
    /// from everything else until the kernel's RT throttling stops them).
    pub fn request(&self, wait: WaitStrategy, paced: bool) -> RtRequest {
        let (rt_priority, rt_priority_auto) = match self.rt_priority {
            RtPriority::Fixed(p) => (Some(p), false),
            RtPriority::Off => (None, false),
            RtPriority::Auto if paced && wait != WaitStrategy::Spin => {
                (Some(AUTO_RT_PRIORITY), true)
            }
            RtPriority::Auto => (None, false),
        };
        RtRequest {
            cpu: self.cpu,
            rt_priority,
            rt_priority_auto,
            mlockall: !self.no_mlockall,
            timer_slack_ns: Some(1),
            cpu_dma_latency_us: self.cpu_dma_latency,
            prefault_stack_bytes: PREFAULT_STACK,
            wait,
        }
    }
}

/// The Foxglove live view's rate: messages per second per channel, more than 0 and at most
/// 10 000 (a loop's rate; the view sends a channel's message at most once per step anyway).
pub fn live_rate(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .parse()
        .map_err(|_| format!("`{s}` is not a number of messages per second"))?;
    if v.is_finite() && v > 0.0 && v <= 10_000.0 {
        Ok(v)
    } else {
        Err(format!("`{s}` must be a rate > 0 and at most 10000 Hz"))
    }
}

/// An address to listen on: `IP:PORT` (a name such as `localhost` is not taken, so that what
/// is exposed is what is written).
pub fn listen_addr(s: &str) -> Result<std::net::SocketAddr, String> {
    s.parse()
        .map_err(|_| format!("`{s}` is not an address IP:PORT (e.g. 127.0.0.1:8765)"))
}

/// What a process records of its flight beside the CSV log: an MCAP file, a live Foxglove view
/// (docs/viewing.md).
#[derive(Debug, Clone, Args)]
pub struct RecordArgs {
    /// Record the flight into this MCAP file (Foxglove, PlotJuggler, any MCAP reader): the state,
    /// the reference, the rotor command, the loop's figures of every step and the events,
    /// written off the loop; every `--decimate`-th step.
    #[arg(long, value_parser = super::paths::output_file, value_name = "FILE.mcap")]
    pub mcap: Option<std::path::PathBuf>,
    /// Serve the flight live to Foxglove (WebSocket, foxglove.websocket.v1) on ADDR; without a
    /// value 127.0.0.1:8765. Loopback unless another address is given.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = hil_record::foxglove_live::DEFAULT_ADDR, value_parser = listen_addr)]
    pub foxglove: Option<std::net::SocketAddr>,
    /// Messages per second per channel of the live view (decimated from the loop's rate).
    #[arg(long, value_name = "HZ", default_value_t = 50.0, value_parser = live_rate, requires = "foxglove", allow_hyphen_values = true)]
    pub foxglove_rate: f64,
}

impl RecordArgs {
    /// Opens the recording of process `role` now, before any flight: a path that cannot be
    /// written or an address that cannot be listened on is bad input.
    pub fn open(
        &self,
        role: &str,
        decimate: u64,
        meta: &std::collections::BTreeMap<String, String>,
    ) -> Result<Option<hil_record::recording::Recording>, super::failure::Failure> {
        let live = self
            .foxglove
            .map(|addr| hil_record::recording::LiveOptions {
                addr,
                rate_hz: self.foxglove_rate,
            });
        hil_record::recording::Recording::open(self.mcap.as_deref(), decimate, live, role, meta)
            .map_err(|e| {
                let what = if matches!(e, hil_record::recording::RecordingError::Listen { .. }) {
                    "--foxglove"
                } else {
                    "--mcap"
                };
                super::failure::input(anyhow::Error::new(e).context(what))
            })
    }

    /// The same options as arguments, for a supervisor to pass on.
    pub fn to_args(&self) -> Vec<String> {
        let mut v = Vec::new();
        if let Some(p) = &self.mcap {
            v.extend(["--mcap".into(), p.display().to_string()]);
        }
        if let Some(a) = self.foxglove {
            v.extend([
                "--foxglove".into(),
                a.to_string(),
                "--foxglove-rate".into(),
                self.foxglove_rate.to_string(),
            ]);
        }
        v
    }
}

/// The `hil` metadata of a recording: who recorded what flight.
pub fn recording_meta(
    role: &str,
    law: &str,
    reference: &hil_controller::Reference,
    t: &crate::sim::Timing,
    sync: &str,
) -> std::collections::BTreeMap<String, String> {
    [
        ("role", role.to_owned()),
        ("law", law.to_owned()),
        ("reference", reference.name().to_owned()),
        ("duration_s", t.duration_s.to_string()),
        ("plant_rate_hz", t.plant_rate_hz.to_string()),
        ("control_rate_hz", t.control_rate_hz.to_string()),
        ("sync", sync.to_owned()),
        ("hil_version", env!("CARGO_PKG_VERSION").to_owned()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_owned(), v))
    .collect()
}
