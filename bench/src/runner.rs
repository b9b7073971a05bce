//! Runs one case: `hil plant` pinned to one core and `hil controller` to the other, as two
//! processes of the real binary, and collects their reports and whole histograms. A bridge case
//! runs three: `hil vehicle` (our plant behind a wire) and `hil bridge` in the plant's place,
//! MAVLink over UDP on 127.0.0.1 between them, and the same `hil controller`.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use hdrhistogram::Histogram;
use hil_link::ipc::IpcOptions;
use hil_loop::histogram::LatencyHistogram;
use hil_supervisor::{ChildId, ChildSpec, Finished, Supervisor, Usage};
use serde_json::Value;

use crate::case::Case;
use crate::error::BenchError;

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
    /// The iceoryx2 domain of the benchmark: its prefix, and its folder if not iceoryx2's own.
    pub ipc: IpcOptions,
    /// UDP ports from here, two per case.
    pub udp_base_port: u16,
    /// The model of the cases that fly one (`hil bench --fmu`).
    pub model: Option<ModelRun>,
}

/// How a case flies a model instead of the quadrotor.
#[derive(Debug, Clone, Default)]
pub struct ModelRun {
    /// What `hil plant` is given (`--fmu MODEL.fmu`, its options).
    pub plant_args: Vec<String>,
    /// What the controller program is told (`HIL_MODEL_OUTPUTS`, `HIL_MODEL_INPUTS`).
    pub env: Vec<(String, String)>,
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
    /// What each process cost over the case, by role (`plant`, `controller`; a bridge case's
    /// `vehicle` and `bridge`), from its start to its end.
    pub usage: BTreeMap<String, Usage>,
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

/// Waits for every child of `case`; their JSON reports, in order. The first one to fail (or
/// the deadline) ends the others: a bridge with no vehicle, say, would wait forever.
fn supervise(
    case: &Case,
    sup: &mut Supervisor,
    ids: &[ChildId],
    limit: Duration,
) -> Result<Reports, BenchError> {
    supervise_reports(case, sup, ids, limit, &[])
}

/// The children's JSON reports, in order, and what each cost by role.
struct Reports {
    json: Vec<Value>,
    usage: BTreeMap<String, Usage>,
}

/// [`supervise`], where the children in `optional` may print no JSON report (a program of the
/// user's): theirs is `null` then.
fn supervise_reports(
    case: &Case,
    sup: &mut Supervisor,
    ids: &[ChildId],
    limit: Duration,
    optional: &[ChildId],
) -> Result<Reports, BenchError> {
    let deadline = Instant::now() + limit;
    let mut failed: Option<(String, String)> = None;
    while failed.is_none() && ids.iter().any(|&id| sup.alive(id)) {
        for &id in ids {
            if let Some(status) = sup.status(id)
                && !status.success()
                && failed.is_none()
            {
                failed = Some((sup.role(id).to_owned(), sup.failure(id)));
            }
        }
        if failed.is_none() && Instant::now() > deadline {
            failed = Some((
                "supervisor".into(),
                format!("the processes did not finish within {} s", limit.as_secs()),
            ));
        }
        if failed.is_none() {
            std::thread::sleep(Duration::from_millis(5));
        }
    }
    // The others are stopped as on a signal (SIGTERM, then SIGKILL after 5 s), so that they
    // leave their domain clean: a process killed outright leaves its iceoryx2 files.
    for &id in ids {
        sup.stop(id, Duration::ZERO);
    }
    let finished: Vec<Finished> = ids.iter().map(|&id| sup.finish(id)).collect();
    if let Some((role, message)) = failed {
        return Err(BenchError::Case {
            case: case.name(),
            role,
            message,
        });
    }
    let usage = finished
        .iter()
        .filter_map(|f| f.usage.map(|u| (f.role.clone(), u)))
        .collect();
    let json = finished
        .iter()
        .zip(ids)
        .map(|(f, id)| match serde_json::from_slice(&f.stdout) {
            Ok(v) => Ok(v),
            Err(_) if optional.contains(id) => Ok(Value::Null),
            Err(e) => Err(BenchError::Case {
                case: case.name(),
                role: f.role.clone(),
                message: format!("its report is not JSON: {e}"),
            }),
        })
        .collect::<Result<_, _>>()?;
    Ok(Reports { json, usage })
}

fn spawn(sup: &mut Supervisor, spec: ChildSpec) -> Result<ChildId, BenchError> {
    Ok(sup.spawn(spec)?)
}

/// How long a case may take before it is stopped: the peers' start-up, then the flight (free and
/// triggered fly in real time; lockstep flat out, faster unless it stalls).
fn limit(opts: &RunOptions) -> Duration {
    Duration::from_secs_f64(60.0 + 3.0 * opts.duration_s)
}

/// The options every process of a case takes: the flight and the loop.
fn common_args(opts: &RunOptions, case: &Case) -> Vec<String> {
    // The plant only names the law in its summary; an external case's controller is not ours.
    let law = if case.controller_cmd.is_some() {
        "lqr".to_owned()
    } else {
        case.law.clone()
    };
    vec![
        "--law".into(),
        law,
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

/// Where the processes of a case that speak iceoryx2 meet: the run id and the domain.
fn domain_args(opts: &RunOptions, index: usize) -> Vec<String> {
    let mut args: Vec<String> = vec![
        "--run-id".into(),
        format!("bench-{index}"),
        "--iox2-prefix".into(),
        opts.ipc.prefix.clone(),
    ];
    if let Some(root) = &opts.ipc.root {
        args.extend(["--iox2-root".into(), root.clone()]);
    }
    args
}

/// Whether SCHED_FIFO is asked for in `case`: spinning under SCHED_FIFO with RT throttling on
/// stalls 50 ms a second, and the processes would refuse it, so a spinning case runs without.
fn fifo(opts: &RunOptions, case: &Case) -> bool {
    opts.rt_priority.is_some() && !(case.wait == "spin" && hil_loop::rt::rt_throttling_enabled())
}

/// The real-time options of `hil plant` and `hil controller` in `case`, but the CPU.
fn rt_args(opts: &RunOptions, fifo: bool) -> Vec<String> {
    // The processes ask for SCHED_FIFO by default (`auto`): a case asks for it by name or not
    // at all, so that every case runs as its settings say.
    let mut rt: Vec<String> = match (fifo, opts.rt_priority) {
        (true, Some(p)) => vec!["--rt-priority".into(), p.to_string()],
        _ => vec!["--rt-priority".into(), "off".into()],
    };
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
    // `zenoh-netns`: Zenoh between two network namespaces (two hosts on one machine, root).
    let hosts = match case.transport.as_str() {
        "zenoh-netns" => Some(crate::netns::HostPair::new().map_err(|e| BenchError::Case {
            case: case.name(),
            role: "namespaces".into(),
            message: e.to_string(),
        })?),
        _ => None,
    };
    let transport = case
        .transport
        .strip_suffix("-netns")
        .unwrap_or(&case.transport);
    let mut common = common_args(opts, case);
    common.extend(domain_args(opts, index));
    common.extend([
        "--transport".into(),
        transport.into(),
        "--udp-port".into(),
        port.to_string(),
    ]);
    let rt = rt_args(opts, fifo);
    // Zenoh: the plant listens, the controller connects (each on its host's address).
    let zenoh_at = format!(
        "tcp/{}:{port}",
        hosts.as_ref().map_or("127.0.0.1", |h| h.a.addr.as_str())
    );
    let model = opts.model.as_ref().filter(|_| case.model.is_some());
    let command = |role: &str, cpu: usize| {
        let mut args = vec![role.to_owned()];
        args.extend(common.iter().cloned());
        if let (Some(m), "plant") = (model, role) {
            args.extend(m.plant_args.iter().cloned());
        }
        args.extend(rt.iter().cloned());
        args.extend(["--cpu".into(), cpu.to_string()]);
        if transport == "zenoh" {
            let side = if role == "plant" {
                "--zenoh-listen"
            } else {
                "--zenoh-connect"
            };
            args.extend([side.into(), zenoh_at.clone()]);
        }
        match &hosts {
            Some(h) => {
                let host = if role == "plant" { &h.a } else { &h.b };
                let root = opts.ipc.root.as_deref().unwrap_or("/tmp/iceoryx2");
                let argv: Vec<&str> = args.iter().map(String::as_str).collect();
                let (program, wrapped) = host.command(root, &opts.exe.to_string_lossy(), &argv);
                ChildSpec::new(role, program, wrapped)
            }
            None => ChildSpec::new(role, &opts.exe, args),
        }
    };
    let mut sup = Supervisor::new();
    let plant = spawn(&mut sup, command("plant", opts.cpus.0))?;
    let controller = match &case.controller_cmd {
        Some(cmd) => spawn(&mut sup, external(opts, case, index, cmd, fifo))?,
        None => spawn(&mut sup, command("controller", opts.cpus.1))?,
    };
    let optional = if case.controller_cmd.is_some() {
        vec![controller]
    } else {
        vec![]
    };
    let reports = supervise_reports(case, &mut sup, &[plant, controller], limit(opts), &optional);
    // A program of the user's may leave last without removing the domain's file.
    if let Ok(config) = opts.ipc.config() {
        hil_link::ipc::leave_domain(&config);
    }
    let Reports { json, usage } = reports?;
    let mut reports = json.into_iter();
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
    // A program that exports no histogram of its own: its compute as its commands said it.
    if !hist.contains_key("compute_ns")
        && let Some(h) = hist.get("plant_controller_compute_ns").cloned()
    {
        hist.insert("compute_ns".into(), h);
    }
    Ok(CaseResult {
        case: case.clone(),
        plant,
        controller,
        bridge: None,
        hist,
        fifo,
        usage,
    })
}

/// The user's controller program of an external case: its own command line, pinned to the
/// controller's CPU (and SCHED_FIFO as ours would get it) by the supervisor, told the run
/// through the environment of docs/contract.md.
fn external(
    opts: &RunOptions,
    case: &Case,
    index: usize,
    cmd: &crate::case::ExternalCmd,
    fifo: bool,
) -> ChildSpec {
    let mut spec = ChildSpec::new("controller", &cmd.program, &cmd.args)
        .pinned(opts.cpus.1, opts.rt_priority.filter(|_| fifo));
    let mut env: Vec<(&str, String)> = vec![
        ("HIL_RUN_ID", format!("bench-{index}")),
        ("HIL_IOX2_PREFIX", opts.ipc.prefix.clone()),
        ("HIL_SYNC", case.sync.clone()),
        ("HIL_WAIT", case.wait.clone()),
        ("HIL_DURATION", opts.duration_s.to_string()),
        ("HIL_PLANT_RATE", opts.rate_hz.to_string()),
        ("HIL_CONTROL_RATE", opts.rate_hz.to_string()),
        ("HIL_PEER_TIMEOUT", PEER_TIMEOUT_S.into()),
        ("HIL_HISTOGRAMS", "1".into()),
        ("HIL_JSON", "1".into()),
        ("HIL_EXE", opts.exe.display().to_string()),
    ];
    if let Some(root) = &opts.ipc.root {
        env.push(("HIL_IOX2_ROOT", root.clone()));
    }
    for (k, v) in env {
        spec = spec.env(k, v);
    }
    if let (Some(m), Some(_)) = (&opts.model, &case.model) {
        for (k, v) in &m.env {
            spec = spec.env(k, v);
        }
    }
    spec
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
    // `hil bridge` and `hil vehicle` have no real-time options: the supervisor pins them and
    // sets their priority before they start. The vehicle speaks no iceoryx2.
    let peer = |role: &str, link: String, cpu: usize, in_domain: bool| {
        let mut args = vec![role.to_owned()];
        args.extend(common.iter().cloned());
        if in_domain {
            args.extend(domain.iter().cloned());
        }
        // Pinned and given their priority from outside, before they start: they must not
        // change it themselves.
        args.extend(["--link".into(), link, "--rt-priority".into(), "off".into()]);
        ChildSpec::new(role, &opts.exe, args).pinned(cpu, opts.rt_priority.filter(|_| fifo))
    };
    let (bridge_cpu, vehicle_cpu) = opts.bridge_cpus;
    let mut sup = Supervisor::new();
    let vehicle = spawn(
        &mut sup,
        peer(
            "vehicle",
            format!("udp-listen://127.0.0.1:{port}"),
            vehicle_cpu,
            false,
        ),
    )?;
    let bridge = spawn(
        &mut sup,
        peer(
            "bridge",
            format!("udp://127.0.0.1:{port}"),
            bridge_cpu,
            true,
        ),
    )?;
    if fifo {
        for id in [vehicle, bridge] {
            if !sup.fifo_granted(id) {
                tracing::warn!("bench: SCHED_FIFO refused to `hil {}`", sup.role(id));
            }
        }
    }
    let mut args = vec!["controller".to_owned()];
    args.extend(common.iter().cloned());
    args.extend(domain.iter().cloned());
    args.extend(rt_args(opts, fifo));
    args.extend(["--cpu".into(), opts.cpus.1.to_string()]);
    let controller = spawn(&mut sup, ChildSpec::new("controller", &opts.exe, args))?;
    let Reports { json, usage } =
        supervise(case, &mut sup, &[vehicle, bridge, controller], limit(opts))?;
    let mut reports = json.into_iter();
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
        usage,
    })
}
