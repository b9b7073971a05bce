//! Runs one case: `hil plant` pinned to one core and `hil controller` to the other, as two
//! processes of the real binary, and collects their reports and whole histograms. A bridge case
//! runs three: `hil vehicle` (our plant behind a wire) and `hil bridge` in the plant's place,
//! MAVLink over UDP on 127.0.0.1 between them, and the same `hil controller`.

use std::collections::BTreeMap;
use std::io::Read;
use std::os::unix::process::CommandExt as _;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use hdrhistogram::Histogram;
use hil_common::histogram::LatencyHistogram;
use serde_json::Value;

use crate::BenchError;
use crate::case::Case;

/// How long the processes of a case wait for each other to appear (s).
const PEER_TIMEOUT_S: &str = "20";

/// How every case runs.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// The `hil` binary.
    pub exe: PathBuf,
    pub rate_hz: f64,
    pub duration_s: f64,
    /// (plant, controller).
    pub cpus: (usize, usize),
    /// Bridge cases: (bridge, vehicle); the controller stays on `cpus.1`.
    pub bridge_cpus: (usize, usize),
    pub rt_priority: Option<i32>,
    pub cpu_dma_latency: Option<i32>,
    /// The iceoryx2 domain of the benchmark.
    pub prefix: String,
    /// Its iceoryx2 folder (default: iceoryx2's own).
    pub root: Option<String>,
    /// UDP ports from here, two per case.
    pub udp_base_port: u16,
}

/// What one case measured.
#[derive(Debug, Clone)]
pub struct CaseResult {
    pub case: Case,
    /// The plant's report; in a bridge case the vehicle's.
    pub plant: Value,
    pub controller: Value,
    /// The bridge's report, in a bridge case.
    pub bridge: Option<Value>,
    /// `latency_ns` (plant; bridge case: the vehicle's round trip), `compute_ns`,
    /// `wake_late_ns`, `period_ns`, `step_ns` (controller), the plant's `plant_wake_late_ns`,
    /// `plant_period_ns`, `plant_step_ns`, and in a bridge case `bridge_latency_ns`.
    pub hist: BTreeMap<String, Histogram<u64>>,
    /// Whether SCHED_FIFO was asked for (never for a spinning case while RT throttling is on).
    pub fifo: bool,
}

/// The whole histograms of one process's report (`figures` holds its `histograms`).
fn histograms(figures: &Value, into: &mut BTreeMap<String, Histogram<u64>>, prefix: &str) {
    if let Some(map) = figures["histograms"].as_object() {
        for (name, text) in map {
            if let Some(h) = text.as_str().and_then(LatencyHistogram::from_base64) {
                into.insert(format!("{prefix}{name}"), h);
            }
        }
    }
}

/// A process of a case, its stdout and stderr read on threads of their own (so that no pipe
/// fills while another process is waited for).
struct Running {
    role: &'static str,
    child: Child,
    stdout: Option<JoinHandle<Vec<u8>>>,
    stderr: Option<JoinHandle<Vec<u8>>>,
    exited: Option<std::process::ExitStatus>,
}

fn drain(pipe: Option<impl Read + Send + 'static>) -> Option<JoinHandle<Vec<u8>>> {
    pipe.map(|mut p| {
        std::thread::spawn(move || {
            let mut v = Vec::new();
            let _ = p.read_to_end(&mut v);
            v
        })
    })
}

fn start(role: &'static str, mut cmd: Command) -> Result<Running, BenchError> {
    let mut child = cmd
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|source| BenchError::Spawn {
            role: role.to_owned(),
            source,
        })?;
    Ok(Running {
        role,
        stdout: drain(child.stdout.take()),
        stderr: drain(child.stderr.take()),
        child,
        exited: None,
    })
}

/// The last line of `stderr` that names an error.
fn last_error(stderr: &[u8]) -> String {
    String::from_utf8_lossy(stderr)
        .lines()
        .rev()
        .find(|l| l.contains("error"))
        .unwrap_or("")
        .to_owned()
}

/// How long a process told to stop may take before it is killed.
const STOP_GRACE: Duration = Duration::from_secs(5);

/// Stops the processes still running, only those this case started, by their own handles:
/// SIGTERM first, which they take as SIGINT (they leave their iceoryx2 domain clean), SIGKILL
/// after [`STOP_GRACE`]. A killed process leaves its iceoryx2 files behind, and one killed while
/// it joins the domain leaves some that not even iceoryx2 can tell are its.
fn stop(procs: &mut [Running]) {
    for p in procs.iter().filter(|p| p.exited.is_none()) {
        // SAFETY: kill(2) of our own child's pid, which it keeps until we wait for it.
        unsafe {
            libc::kill(p.child.id() as libc::pid_t, libc::SIGTERM);
        }
    }
    let deadline = Instant::now() + STOP_GRACE;
    for p in procs.iter_mut() {
        while p.exited.is_none() {
            match p.child.try_wait() {
                Ok(Some(status)) => p.exited = Some(status),
                Ok(None) if Instant::now() < deadline => {
                    std::thread::sleep(Duration::from_millis(5));
                }
                _ => {
                    let _ = p.child.kill();
                    p.exited = p.child.wait().ok();
                }
            }
        }
    }
}

/// Waits for every process of `case`; their JSON reports, in order. The first one to fail (or
/// the deadline) ends the others: a bridge with no vehicle, say, would wait forever.
fn supervise(
    case: &Case,
    mut procs: Vec<Running>,
    limit: Duration,
) -> Result<Vec<Value>, BenchError> {
    let deadline = Instant::now() + limit;
    let mut failed: Option<(usize, String)> = None;
    while failed.is_none() && procs.iter().any(|p| p.exited.is_none()) {
        for (i, p) in procs.iter_mut().enumerate() {
            if p.exited.is_none()
                && let Ok(Some(status)) = p.child.try_wait()
            {
                p.exited = Some(status);
                if !status.success() && failed.is_none() {
                    failed = Some((i, String::new()));
                }
            }
        }
        if failed.is_none() && Instant::now() > deadline {
            failed = Some((
                usize::MAX,
                format!("the processes did not finish within {} s", limit.as_secs()),
            ));
        }
        if failed.is_none() {
            std::thread::sleep(Duration::from_millis(5));
        }
    }
    stop(&mut procs);
    let outputs: Vec<(Vec<u8>, Vec<u8>)> = procs
        .iter_mut()
        .map(|p| {
            let join = |h: Option<JoinHandle<Vec<u8>>>| h.and_then(|h| h.join().ok());
            (
                join(p.stdout.take()).unwrap_or_default(),
                join(p.stderr.take()).unwrap_or_default(),
            )
        })
        .collect();
    if let Some((i, message)) = failed {
        let (role, message) = match procs.get(i) {
            Some(p) => (p.role, last_error(&outputs[i].1)),
            None => ("supervisor", message),
        };
        return Err(BenchError::Case {
            case: case.name(),
            role: role.to_owned(),
            message,
        });
    }
    procs
        .iter()
        .zip(&outputs)
        .map(|(p, (out, _))| {
            serde_json::from_slice(out).map_err(|e| BenchError::Case {
                case: case.name(),
                role: p.role.to_owned(),
                message: format!("its report is not JSON: {e}"),
            })
        })
        .collect()
}

/// `cmd` runs on `cpu` only, with SCHED_FIFO at `fifo` if given, set between fork and exec (so
/// every thread of the process inherits them): for `hil bridge` and `hil vehicle`, which have no
/// real-time options of their own. A refused priority is not fatal (as in the other
/// processes); [`fifo_granted`] tells.
fn pin_before_exec(cmd: &mut Command, cpu: usize, fifo: Option<i32>) {
    // SAFETY: a zeroed cpu_set_t is an empty set; CPU_SET only writes inside it.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    unsafe { libc::CPU_SET(cpu, &mut set) };
    let param = libc::sched_param {
        sched_priority: fifo.unwrap_or(0),
    };
    // SAFETY: the closure only makes two system calls on values copied in before the fork;
    // it neither allocates nor locks.
    unsafe {
        cmd.pre_exec(move || {
            if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            if fifo.is_some() {
                libc::sched_setscheduler(0, libc::SCHED_FIFO, &param);
            }
            Ok(())
        });
    }
}

/// Whether the process `pid` runs under SCHED_FIFO.
fn fifo_granted(pid: u32) -> bool {
    // SAFETY: a plain query of another process's policy.
    unsafe { libc::sched_getscheduler(pid as libc::pid_t) == libc::SCHED_FIFO }
}

/// How long a case may take before it is stopped: the peers' start-up, then the flight (free and
/// triggered fly in real time; lockstep flat out, faster unless it stalls).
fn limit(opts: &RunOptions) -> Duration {
    Duration::from_secs_f64(60.0 + 3.0 * opts.duration_s)
}

/// The options every process of a case takes, the vehicle's iceoryx2-free loop included.
fn common_args(opts: &RunOptions, case: &Case) -> Vec<String> {
    vec![
        "--law".into(),
        case.law.clone(),
        "--duration".into(),
        opts.duration_s.to_string(),
        "--plant-rate".into(),
        opts.rate_hz.to_string(),
        "--control-rate".into(),
        opts.rate_hz.to_string(),
        "--sync".into(),
        case.sync.clone(),
        "--wait".into(),
        case.wait.clone(),
        "--peer-timeout".into(),
        PEER_TIMEOUT_S.into(),
        "--histograms".into(),
        "--json".into(),
    ]
}

/// The iceoryx2 domain of the `index`-th case, for every process of it but the vehicle.
fn domain_args(opts: &RunOptions, index: usize) -> Vec<String> {
    let mut v: Vec<String> = vec![
        "--run-id".into(),
        format!("bench-{index}"),
        "--iox2-prefix".into(),
        opts.prefix.clone(),
    ];
    if let Some(root) = &opts.root {
        v.extend(["--iox2-root".into(), root.clone()]);
    }
    v
}

/// Whether SCHED_FIFO is asked for in `case`: spinning under SCHED_FIFO with RT throttling on
/// stalls 50 ms a second, and the processes would refuse it, so a spinning case runs without.
fn fifo(opts: &RunOptions, case: &Case) -> bool {
    opts.rt_priority.is_some() && !(case.wait == "spin" && hil_common::rt::rt_throttling_enabled())
}

/// The real-time options of `hil plant` and `hil controller` in `case`, but the CPU.
fn rt_args(opts: &RunOptions, fifo: bool) -> Vec<String> {
    let mut rt: Vec<String> = Vec::new();
    if let (true, Some(p)) = (fifo, opts.rt_priority) {
        rt.extend(["--rt-priority".into(), p.to_string()]);
    }
    if let Some(d) = opts.cpu_dma_latency {
        rt.extend(["--cpu-dma-latency".into(), d.to_string()]);
    }
    rt
}

/// Runs `case` (the `index`-th of the benchmark).
pub fn run_case(opts: &RunOptions, case: &Case, index: usize) -> Result<CaseResult, BenchError> {
    if case.transport == "bridge" {
        return run_bridge_case(opts, case, index);
    }
    let fifo = fifo(opts, case);
    let port = opts.udp_base_port.saturating_add((2 * index) as u16);
    let mut common = common_args(opts, case);
    common.extend(domain_args(opts, index));
    common.extend([
        "--transport".into(),
        case.transport.clone(),
        "--udp-port".into(),
        port.to_string(),
    ]);
    let rt = rt_args(opts, fifo);
    let command = |role: &str, cpu: usize| {
        let mut c = Command::new(&opts.exe);
        c.arg(role)
            .args(&common)
            .args(&rt)
            .args(["--cpu", &cpu.to_string()]);
        c
    };
    let plant = start("plant", command("plant", opts.cpus.0))?;
    let controller = start("controller", command("controller", opts.cpus.1))?;
    let mut reports = supervise(case, vec![plant, controller], limit(opts))?.into_iter();
    let (plant, controller) = (
        reports.next().unwrap_or_default(),
        reports.next().unwrap_or_default(),
    );
    let mut hist = BTreeMap::new();
    histograms(&controller["processes"]["controller"], &mut hist, "");
    histograms(&plant["processes"]["plant"], &mut hist, "plant_");
    // The plant's latency is the case's latency.
    if let Some(h) = hist.remove("plant_latency_ns") {
        hist.insert("latency_ns".into(), h);
    }
    Ok(CaseResult {
        case: case.clone(),
        plant,
        controller,
        bridge: None,
        hist,
        fifo,
    })
}

/// A bridge case: `hil vehicle` listening on UDP 127.0.0.1, `hil bridge` speaking MAVLink to it
/// and taking the plant's place on the iceoryx2 topics, and `hil controller`, in lockstep. The
/// bridge on `bridge_cpus.0`, the vehicle on `bridge_cpus.1` (both the plant's CPU unless told:
/// in lockstep only one of the two has work at a time), the controller on `cpus.1`.
fn run_bridge_case(opts: &RunOptions, case: &Case, index: usize) -> Result<CaseResult, BenchError> {
    let fifo = fifo(opts, case);
    let port = opts.udp_base_port.saturating_add((2 * index) as u16);
    let common = common_args(opts, case);
    let domain = domain_args(opts, index);
    let peer = |role: &str, link: String, cpu: usize| {
        let mut c = Command::new(&opts.exe);
        c.arg(role).args(&common).args(["--link", &link]);
        if role != "vehicle" {
            c.args(&domain);
        }
        pin_before_exec(&mut c, cpu, opts.rt_priority.filter(|_| fifo));
        c
    };
    let (bridge_cpu, vehicle_cpu) = opts.bridge_cpus;
    let vehicle = start(
        "vehicle",
        peer(
            "vehicle",
            format!("udp-listen://127.0.0.1:{port}"),
            vehicle_cpu,
        ),
    )?;
    let bridge = start(
        "bridge",
        peer("bridge", format!("udp://127.0.0.1:{port}"), bridge_cpu),
    )?;
    if fifo {
        for p in [&vehicle, &bridge] {
            if !fifo_granted(p.child.id()) {
                tracing::warn!("bench: SCHED_FIFO refused to `hil {}`", p.role);
            }
        }
    }
    let mut controller = Command::new(&opts.exe);
    controller
        .arg("controller")
        .args(&common)
        .args(&domain)
        .args(rt_args(opts, fifo))
        .args(["--cpu", &opts.cpus.1.to_string()]);
    let controller = start("controller", controller)?;
    let mut reports = supervise(case, vec![vehicle, bridge, controller], limit(opts))?.into_iter();
    let (vehicle, bridge, controller) = (
        reports.next().unwrap_or_default(),
        reports.next().unwrap_or_default(),
        reports.next().unwrap_or_default(),
    );
    let mut hist = BTreeMap::new();
    histograms(&controller["processes"]["controller"], &mut hist, "");
    histograms(&vehicle, &mut hist, "vehicle_");
    histograms(&bridge, &mut hist, "bridge_");
    // The vehicle's round trip is the case's latency: what the plant measures in the others.
    if let Some(h) = hist.remove("vehicle_round_trip_ns") {
        hist.insert("latency_ns".into(), h);
    }
    Ok(CaseResult {
        case: case.clone(),
        plant: vehicle,
        controller,
        bridge: Some(bridge),
        hist,
        fifo,
    })
}
