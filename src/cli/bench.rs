//! `hil bench`.

use std::path::PathBuf;

use anyhow::anyhow;
use clap::Args;
use hil_bench::case::{ExternalCmd, matrix, with_bridge, with_external};
use hil_bench::runner::{ModelRun, RunOptions};
use hil_bench::{BenchOptions, report};
use hil_link::ipc::IpcOptions;
use indicatif::{ProgressBar, ProgressStyle};

use super::failure::{Failure, input, runtime};

const LAWS: [&str; 4] = ["lqr", "dlqr", "fl", "lqi"];
const SYNCS: [&str; 2] = ["free", "triggered"];
const WAITS: [&str; 3] = ["sleep", "hybrid", "spin"];
const BASELINES: [&str; 2] = ["udp", "uds"];

/// Measure the latency and jitter of every controller step: plant and controller pinned to two
/// cores as two processes, for each law × sync × wait, beside the same loops over UDP and Unix
/// sockets and the floor (raw iceoryx2 round trip, bare timer loop); with `--bridge`, the round
/// trip through `hil bridge` and `hil vehicle` (MAVLink over UDP) beside the iceoryx2 lockstep
/// loop.
///
/// A case that fails (a peer that does not start, a port in use) is reported in the table and
/// in the JSON (`cases[i].error`, no figures) and the others run on; the command then exits
/// with 1, after printing and writing everything.
#[derive(Debug, Args)]
#[command(after_help = "Examples:\n  \
    hil bench --quick\n  \
    hil bench --json bench.json --hgrm hgrm/ --plot bench.png\n  \
    hil bench --laws lqr --syncs triggered --waits spin --duration 30 --rt-priority 80\n  \
    hil bench --bridge --laws lqr --syncs lockstep --waits spin,hybrid --baselines none --duration 100\n  \
    hil bench --laws lqr --syncs triggered --waits spin,sleep --baselines none \\\n    \
      --controller-cmd \"target/venv/bin/python examples/python/lqr.py\" --controller-cmd ./hover\n  \
    hil bench --laws lqr --syncs lockstep,free --waits hybrid --baselines none \\\n    \
      --fmu Pendulum.fmu --param theta0=2.84 --fmu-preload \"$LIBPYTHON\" --controller-cmd target/release/pendulum-lqr")]
pub struct BenchArgs {
    /// Laws to measure (comma-separated).
    #[arg(long, value_delimiter = ',', default_values_t = LAWS.map(String::from), value_parser = one_of(&LAWS))]
    pub laws: Vec<String>,
    /// Sync modes to measure (`lockstep` too if asked: flat out, as fast as the round trips go).
    #[arg(long, value_delimiter = ',', default_values_t = SYNCS.map(String::from), value_parser = one_of(&["free", "triggered", "lockstep"]))]
    pub syncs: Vec<String>,
    /// Wait strategies to measure.
    #[arg(long, value_delimiter = ',', default_values_t = WAITS.map(String::from), value_parser = one_of(&WAITS))]
    pub waits: Vec<String>,
    /// Baselines of the first law (`none` for none): `udp`, `uds`, `zenoh` (loopback, a build
    /// with --features zenoh), `zenoh-netns` (Zenoh between two network namespaces, root).
    #[arg(long, value_delimiter = ',', default_values_t = BASELINES.map(String::from), value_parser = one_of(&["udp", "uds", "zenoh", "zenoh-netns", "none"]))]
    pub baselines: Vec<String>,
    /// Add the bridge rows: for the first law and each wait, `LAW/lockstep/WAIT/bridge`, the
    /// plant replaced by `hil bridge` + `hil vehicle` with MAVLink over UDP on 127.0.0.1
    /// (controller → bridge → UDP → vehicle → UDP → bridge → controller), each right after the
    /// same loop on iceoryx2 alone (`LAW/lockstep/WAIT/iceoryx2`, added if not in the matrix).
    #[arg(long)]
    pub bridge: bool,
    /// `BRIDGE,VEHICLE` CPUs of the bridge rows (default: both on the plant's CPU; the
    /// controller keeps its own).
    #[arg(long, value_name = "B,V", value_parser = bridge_cpus, allow_hyphen_values = true)]
    pub bridge_cpus: Option<(usize, usize)>,
    /// Loop rate of both processes (Hz).
    #[arg(long, default_value_t = 1000.0, value_name = "HZ", value_parser = rate, allow_hyphen_values = true)]
    pub rate: f64,
    /// Seconds per case.
    #[arg(long, default_value_t = 10.0, value_name = "S", value_parser = super::process_args::seconds, allow_hyphen_values = true)]
    pub duration: f64,
    /// A short pass: 2 s per case.
    #[arg(long)]
    pub quick: bool,
    /// `PLANT,CONTROLLER` CPUs.
    #[arg(long, default_value = "0,1", value_name = "P,C", value_parser = super::run::cpus, allow_hyphen_values = true)]
    pub cpus: (usize, usize),
    /// SCHED_FIFO at this priority (not for spinning cases while RT throttling is on).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(i32).range(1..=99), allow_hyphen_values = true)]
    pub rt_priority: Option<i32>,
    /// Hold /dev/cpu_dma_latency open with this value (µs) in both processes.
    #[arg(long, value_name = "US", value_parser = clap::value_parser!(i32).range(0..), allow_hyphen_values = true)]
    pub cpu_dma_latency: Option<i32>,
    /// Write every histogram's percentiles and the machine description here.
    #[arg(long, value_parser = super::paths::output_file, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// Write one HdrHistogram percentile-distribution file (.hgrm, µs) per histogram here.
    #[arg(long, value_name = "DIR", value_parser = super::paths::output_dir)]
    pub hgrm: Option<PathBuf>,
    /// Draw latency against percentile, one line per case.
    #[arg(long, value_parser = super::paths::output_file, value_name = "FILE.png")]
    pub plot: Option<PathBuf>,
    /// The iceoryx2 domain of the benchmark.
    #[arg(long, default_value = "hil_bench_", value_name = "PREFIX")]
    pub iox2_prefix: String,
    /// iceoryx2 folder (default: iceoryx2's own, /tmp/iceoryx2).
    #[arg(long, value_name = "DIR", value_parser = super::process_args::iox2_root)]
    pub iox2_root: Option<String>,
    /// Measure this program (a command line, split as a shell would) in the controller's place
    /// too, as `hil run --controller-cmd` runs it: cases `external/SYNC/WAIT/iceoryx2` for each
    /// sync and wait (`external-N/...` for the N-th when given several times), `"law":
    /// "external"` and `"controller_cmd"` in the JSON; their compute is what their commands say.
    #[arg(long, value_name = "CMD", value_parser = super::controller_cmd::controller_cmd)]
    pub controller_cmd: Vec<super::controller_cmd::ControllerCmd>,
    /// A model (an FMU) flown by the --controller-cmd programs in the quadrotor's place:
    /// their cases are `external@MODEL/SYNC/WAIT/iceoryx2` (lockstep and free), measured beside
    /// the quadrotor's own (docs/fmu.md).
    #[command(flatten)]
    pub fmu: super::fmu_args::FmuArgs,
    /// UDP ports used from here (two per case).
    #[arg(long, default_value_t = 47900, value_name = "PORT", value_parser = clap::value_parser!(u16).range(1..65535), allow_hyphen_values = true)]
    pub udp_port: u16,
}

fn one_of(allowed: &'static [&'static str]) -> impl Fn(&str) -> Result<String, String> + Clone {
    move |s: &str| {
        if allowed.contains(&s) {
            Ok(s.to_owned())
        } else {
            Err(format!("`{s}` is not one of {}", allowed.join(", ")))
        }
    }
}

fn bridge_cpus(s: &str) -> Result<(usize, usize), String> {
    super::run::cpus(s)
        .map_err(|_| format!("`{s}` is not `BRIDGE,VEHICLE` (two CPU numbers, e.g. 0,0)"))
}

fn rate(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .parse()
        .map_err(|_| format!("`{s}` is not a rate in Hz"))?;
    if v.is_finite() && v > 0.0 && v <= 100_000.0 {
        Ok(v)
    } else {
        Err(format!("`{s}` must be a rate in (0, 100000] Hz"))
    }
}

/// `hil bench --fmu`: the model opened once here (a bad one is refused before any case runs),
/// its name, and how its cases' plant and controllers are told of it.
fn model_cases(
    args: &BenchArgs,
    fmu: &std::path::Path,
    duration: f64,
) -> Result<(String, ModelRun), Failure> {
    if args.controller_cmd.is_empty() {
        return Err(input(anyhow!(
            "--fmu {}: a model is flown by a controller of the user's: give --controller-cmd \
             (docs/fmu.md)",
            fmu.display()
        )));
    }
    if !args.syncs.iter().any(|s| s != "triggered") {
        return Err(input(anyhow!(
            "--fmu: a model's run is lockstep or free; add one of them to --syncs"
        )));
    }
    let timing = hil_loop::timing::Timing::new(args.rate, args.rate, duration).map_err(input)?;
    let model = super::model_plant::open(&args.fmu, fmu, &timing)?;
    let run = ModelRun {
        plant_args: args.fmu.to_args(),
        env: super::model_plant::names_env(&model)
            .into_iter()
            .map(|(k, v)| (k.to_owned(), v))
            .collect(),
    };
    Ok((model.description().model_name.clone(), run))
}

pub fn run(args: BenchArgs) -> Result<(), Failure> {
    let ipc = IpcOptions {
        prefix: args.iox2_prefix.clone(),
        root: args.iox2_root.clone(),
    };
    ipc.config().map_err(input)?;
    let duration = if args.quick { 2.0 } else { args.duration };
    let baselines: Vec<String> = args
        .baselines
        .iter()
        .filter(|b| *b != "none")
        .cloned()
        .collect();
    if baselines.iter().any(|b| b.starts_with("zenoh")) {
        super::process_args::refuse_unbuilt_zenoh(super::process_args::TransportArg::Zenoh)
            .map_err(|_| {
                input(anyhow!(
                    "--baselines zenoh: this `hil` was built without Zenoh (the cargo feature \
                     `zenoh`); build it with `cargo build --release --features zenoh`"
                ))
            })?;
    }
    if baselines.iter().any(|b| b == "zenoh-netns") {
        // Safety: geteuid has no preconditions.
        if unsafe { libc::geteuid() } != 0 {
            return Err(input(anyhow!(
                "--baselines zenoh-netns: two network namespaces need root; run as root"
            )));
        }
    }
    let mut cases = matrix(&args.laws, &args.syncs, &args.waits, &baselines);
    let programs: Vec<ExternalCmd> = args
        .controller_cmd
        .iter()
        .map(|c| ExternalCmd {
            line: c.line.clone(),
            program: c.program.clone(),
            args: c.args.clone(),
        })
        .collect();
    let model = match &args.fmu.fmu {
        Some(fmu) => Some(model_cases(&args, fmu, duration)?),
        None => None,
    };
    cases = match &model {
        // With a model, the programs are its controllers: they fly it, not the quadrotor, in
        // the sync modes a model's run has.
        Some((name, _)) => {
            let syncs: Vec<String> = args
                .syncs
                .iter()
                .filter(|s| *s != "triggered")
                .cloned()
                .collect();
            with_external(cases, &programs, Some(name), &syncs, &args.waits)
        }
        None => with_external(cases, &programs, None, &args.syncs, &args.waits),
    };
    let bridge_cpus = args.bridge_cpus.unwrap_or((args.cpus.0, args.cpus.0));
    if args.bridge
        && let Some(law) = args.laws.first()
    {
        // The bridge waits for each command with --wait as the controller waits for each State:
        // two spinners on one core hand over only when the scheduler preempts one (ms).
        if bridge_cpus.0 == args.cpus.1 && args.waits.iter().any(|w| w == "spin") {
            return Err(input(anyhow!(
                "--bridge-cpus {},{}: the bridge on the controller's CPU with --waits spin: both \
                 would spin on one core; give the bridge another CPU",
                bridge_cpus.0,
                bridge_cpus.1
            )));
        }
        cases = with_bridge(cases, law, &args.waits);
    }
    let last_port = usize::from(args.udp_port) + 2 * cases.len().max(1) - 1;
    if last_port > usize::from(u16::MAX) {
        return Err(input(anyhow!(
            "--udp-port {}: {} cases need ports up to {last_port}, past 65535",
            args.udp_port,
            cases.len()
        )));
    }
    let exe = std::env::current_exe().map_err(runtime)?;
    let opts = BenchOptions {
        run: RunOptions {
            exe,
            rate_hz: args.rate,
            duration_s: duration,
            cpus: args.cpus,
            bridge_cpus,
            rt_priority: args.rt_priority,
            cpu_dma_latency: args.cpu_dma_latency,
            ipc,
            udp_base_port: args.udp_port,
            model: model.map(|(_, run)| run),
        },
        floor_round_trips: if args.quick { 20_000 } else { 200_000 },
        cases,
    };
    let bar = ProgressBar::new((opts.cases.len() + 2) as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} cases, {elapsed} (eta {eta}): {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let bench = hil_bench::run(&opts, &mut |done, _, what| {
        bar.set_position(done as u64);
        bar.set_message(what.to_owned());
    })
    .map_err(runtime)?;
    bar.finish_and_clear();
    super::stdout::print(&report::table(&bench.report))?;
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&bench.report).map_err(runtime)?;
        std::fs::write(path, text)
            .map_err(|e| runtime(anyhow!("cannot write {}: {e}", path.display())))?;
    }
    if let Some(dir) = &args.hgrm {
        let n = bench.write_hgrm(dir).map_err(runtime)?;
        eprintln!("wrote {n} .hgrm files into {}", dir.display());
    }
    if let Some(png) = &args.plot {
        bench.plot(png).map_err(runtime)?;
    }
    // Everything measured is out; the exit code still says that not every case was.
    let failed: Vec<String> = bench
        .report
        .failed()
        .map(|c| format!("{}: {}", c.name, c.error.as_deref().unwrap_or("")))
        .collect();
    if !failed.is_empty() {
        return Err(runtime(anyhow!(
            "{} of {} cases failed (the others are reported): {}",
            failed.len(),
            bench.report.cases.len(),
            failed.join("; ")
        )));
    }
    Ok(())
}
