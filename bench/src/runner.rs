//! Runs one case: `hil plant` pinned to one core and `hil controller` to the other, as two
//! processes of the real binary, and collects their reports and whole histograms.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::{Command, Stdio};

use hdrhistogram::Histogram;
use hil_common::histogram::LatencyHistogram;
use serde_json::Value;

use crate::BenchError;
use crate::case::Case;

/// How every case runs.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// The `hil` binary.
    pub exe: PathBuf,
    pub rate_hz: f64,
    pub duration_s: f64,
    /// (plant, controller).
    pub cpus: (usize, usize),
    pub rt_priority: Option<i32>,
    pub cpu_dma_latency: Option<i32>,
    /// The iceoryx2 domain of the benchmark.
    pub prefix: String,
    /// UDP ports from here, two per case.
    pub udp_base_port: u16,
}

/// What one case measured.
#[derive(Debug, Clone)]
pub struct CaseResult {
    pub case: Case,
    pub plant: Value,
    pub controller: Value,
    /// `latency_ns` (plant), `compute_ns`, `wake_late_ns`, `period_ns` (controller), and the
    /// plant's `plant_wake_late_ns`, `plant_period_ns`.
    pub hist: BTreeMap<String, Histogram<u64>>,
    /// Whether SCHED_FIFO was asked for (never for a spinning case while RT throttling is on).
    pub fifo: bool,
}

fn histograms(
    report: &Value,
    role: &str,
    into: &mut BTreeMap<String, Histogram<u64>>,
    prefix: &str,
) {
    if let Some(map) = report["processes"][role]["histograms"].as_object() {
        for (name, text) in map {
            if let Some(h) = text.as_str().and_then(LatencyHistogram::from_base64) {
                into.insert(format!("{prefix}{name}"), h);
            }
        }
    }
}

/// Runs `case` (the `index`-th of the benchmark).
pub fn run_case(opts: &RunOptions, case: &Case, index: usize) -> Result<CaseResult, BenchError> {
    let spin = case.wait == "spin";
    // Spinning under SCHED_FIFO with RT throttling on stalls 50 ms a second: the processes
    // would refuse it, so a spinning case runs without the priority.
    let fifo = opts.rt_priority.is_some() && !(spin && hil_common::rt::rt_throttling_enabled());
    let port = opts.udp_base_port.saturating_add((2 * index) as u16);
    let common: Vec<String> = vec![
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
        "--transport".into(),
        case.transport.clone(),
        "--run-id".into(),
        format!("bench-{index}"),
        "--udp-port".into(),
        port.to_string(),
        "--iox2-prefix".into(),
        opts.prefix.clone(),
        "--peer-timeout".into(),
        "20".into(),
        "--histograms".into(),
        "--json".into(),
    ];
    let mut rt: Vec<String> = Vec::new();
    if let (true, Some(p)) = (fifo, opts.rt_priority) {
        rt.extend(["--rt-priority".into(), p.to_string()]);
    }
    if let Some(d) = opts.cpu_dma_latency {
        rt.extend(["--cpu-dma-latency".into(), d.to_string()]);
    }
    let spawn = |role: &str, cpu: usize| {
        Command::new(&opts.exe)
            .arg(role)
            .args(&common)
            .args(&rt)
            .args(["--cpu", &cpu.to_string()])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|source| BenchError::Spawn {
                role: role.to_owned(),
                source,
            })
    };
    let plant = spawn("plant", opts.cpus.0)?;
    let controller = spawn("controller", opts.cpus.1)?;
    let (p, c) = (plant.wait_with_output(), controller.wait_with_output());
    let parse =
        |role: &str, out: std::io::Result<std::process::Output>| -> Result<Value, BenchError> {
            let out = out.map_err(|source| BenchError::Spawn {
                role: role.to_owned(),
                source,
            })?;
            let stderr = String::from_utf8_lossy(&out.stderr);
            if !out.status.success() {
                let last = stderr
                    .lines()
                    .rev()
                    .find(|l| l.contains("error"))
                    .unwrap_or("")
                    .to_owned();
                return Err(BenchError::Case {
                    case: case.name(),
                    role: role.to_owned(),
                    message: last,
                });
            }
            serde_json::from_slice(&out.stdout).map_err(|e| BenchError::Case {
                case: case.name(),
                role: role.to_owned(),
                message: format!("its report is not JSON: {e}"),
            })
        };
    let plant = parse("plant", p)?;
    let controller = parse("controller", c)?;
    let mut hist = BTreeMap::new();
    histograms(&controller, "controller", &mut hist, "");
    histograms(&plant, "plant", &mut hist, "plant_");
    // The plant's latency is the case's latency.
    if let Some(h) = hist.remove("plant_latency_ns") {
        hist.insert("latency_ns".into(), h);
    }
    Ok(CaseResult {
        case: case.clone(),
        plant,
        controller,
        hist,
        fifo,
    })
}
