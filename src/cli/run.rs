//! `hil run`: the plant and the controller as two child processes of this binary, supervised.

use std::os::unix::process::ExitStatusExt;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, anyhow};
use clap::Args;
use hil_link::ipc::{Inbox, leave_domain, open_node};
use hil_link::messages::State as StateMsg;
use hil_link::signals::Signals;
use hil_loop::shutdown::Shutdown;
use hil_record::log_writer::{EndRecord, end_record_path};
use hil_record::report::FlightSummary;
use hil_supervisor::{ChildSpec, Finished, StderrTo, Supervisor};
use iceoryx2::node::Node;
use iceoryx2::prelude::ipc;
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::Value;

use super::controller_cmd::ControllerCmd;
use super::failure::{Failure, input, runtime};
use super::flight_args::FlightArgs;
use super::plant::FailsafeArg;
use super::process_args::{RecordArgs, RunArgs, seconds};
use super::report::loop_table_json;
use super::sim::summary_table_titled;

/// Fly the plant and the controller as two processes over iceoryx2 shared memory, and report
/// the flight and each loop's timing.
#[derive(Debug, Args)]
#[command(after_help = "Examples:\n  \
    hil run                                       # lqr, paper reference, free real time, 30 s\n  \
    hil run --sync lockstep --wait spin --cpus 0,1 --out run.csv\n  \
    hil run --law fl --sync triggered --plot fl.png --json\n  \
    hil run --sync lockstep --controller-cmd \"target/venv/bin/python examples/python/lqr.py\"\n  \
    hil run --mcap flight.mcap --foxglove            # record it for Foxglove and PlotJuggler, and watch it live\n  \
    hil run --sync lockstep --transport zenoh        # both over Zenoh on loopback (--features zenoh)\n\
A model of your own, as an FMU (docs/fmu.md):\n  \
    hil run --fmu pendulum.fmu --param theta0=2.84 --sync lockstep --out p.csv --controller-cmd \"target/venv/bin/python examples/fmu/pendulum_lqr.py\"")]
pub struct RunCmdArgs {
    #[command(flatten)]
    pub flight: FlightArgs,
    #[command(flatten)]
    pub run: RunArgs,
    /// Pin the plant and the controller to these CPUs: `PLANT,CONTROLLER`.
    #[arg(long, value_name = "P,C", value_parser = cpus, allow_hyphen_values = true)]
    pub cpus: Option<(usize, usize)>,
    /// SCHED_FIFO for both processes: `auto` (where the loops are paced and sleep or hybrid-wait,
    /// at priority 40, if allowed), `off`, or a priority 1-99; see `hil plant --help`.
    #[arg(long, value_name = "auto|off|N", default_value = "auto", value_parser = super::process_args::rt_priority, allow_hyphen_values = true)]
    pub rt_priority: super::process_args::RtPriority,
    /// Hold /dev/cpu_dma_latency open with this value (µs) in both processes.
    #[arg(long, value_name = "US", value_parser = clap::value_parser!(i32).range(0..), allow_hyphen_values = true)]
    pub cpu_dma_latency: Option<i32>,
    /// Do not lock the processes' memory.
    #[arg(long)]
    pub no_mlockall: bool,
    /// Lockstep: pace at real time instead of flat out.
    #[arg(long)]
    pub realtime: bool,
    /// The plant's command watchdog (s); see `hil plant --help`.
    #[arg(long, value_name = "S", value_parser = seconds, allow_hyphen_values = true)]
    pub cmd_timeout: Option<f64>,
    /// What the plant's rotors do in failsafe.
    #[arg(long, value_enum, default_value = "hold")]
    pub failsafe: FailsafeArg,
    /// Start this program (a command line, split as a shell would) as the controller instead of
    /// `hil controller`: a controller of the user's in any language, that joins the run through
    /// the environment variables of docs/contract.md (HIL_RUN_ID, HIL_IOX2_PREFIX,
    /// HIL_IOX2_ROOT, HIL_SYNC, HIL_WAIT, HIL_DURATION, HIL_PLANT_RATE, HIL_CONTROL_RATE, ...),
    /// the same ones `hil controller`'s options read.
    #[arg(long, value_name = "CMD", value_parser = super::controller_cmd::controller_cmd, conflicts_with_all = ["law", "state_timeout"])]
    pub controller_cmd: Option<super::controller_cmd::ControllerCmd>,
    /// With --fmu: a controller exported as an FMU, run as `hil controller --fmu` (its inputs the
    /// model's outputs of the same names, its outputs the model's inputs; --fmu-preload serves
    /// both FMUs).
    #[arg(long, value_name = "CONTROLLER.fmu", requires = "fmu", conflicts_with_all = ["controller_cmd", "law"])]
    pub controller_fmu: Option<PathBuf>,
    /// The controller's stale-State timeout (s); see `hil controller --help`.
    #[arg(long, value_name = "S", value_parser = seconds, allow_hyphen_values = true)]
    pub state_timeout: Option<f64>,
    /// Write the plant's run log here.
    #[arg(long, value_parser = super::paths::output_file, value_name = "FILE.csv")]
    pub out: Option<PathBuf>,
    /// Keep every Nth plant step in the log.
    #[arg(long, default_value_t = 1, value_name = "N", value_parser = clap::value_parser!(u64).range(1..), allow_hyphen_values = true)]
    pub decimate: u64,
    /// Print only the summary, as one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Draw the paper's figures of this flight into a PNG.
    #[arg(long, value_parser = super::paths::output_file, value_name = "FILE.png")]
    pub plot: Option<PathBuf>,
    /// The plant records (`--mcap`) and serves the live view (`--foxglove`): its State, the
    /// reference, the command it applies with the controller's compute time, its loop figures
    /// and events.
    #[command(flatten)]
    pub record: RecordArgs,
    /// A model of the user's (an FMU) in the quadrotor's place, flown by the controller of
    /// --controller-cmd, which learns the signals' names from HIL_MODEL_OUTPUTS and
    /// HIL_MODEL_INPUTS (docs/fmu.md).
    #[command(flatten)]
    pub fmu: super::fmu_args::FmuArgs,
}

/// `hil run --fmu`: the FMU opened here once, so that a bad model or option is refused before
/// any process starts, and the names of its signals for the controller's environment.
fn model_run(
    args: &RunCmdArgs,
    fmu: &std::path::Path,
) -> Result<Vec<(&'static str, String)>, Failure> {
    if args.controller_cmd.is_none() && args.controller_fmu.is_none() {
        return Err(input(anyhow!(
            "--fmu {}: a model is flown by a controller of the user's: give --controller-cmd \
             or --controller-fmu (docs/fmu.md)",
            fmu.display()
        )));
    }
    if args.plot.is_some() || args.record.mcap.is_some() || args.record.foxglove.is_some() {
        return Err(input(anyhow!(
            "--fmu: --plot, --mcap and --foxglove draw and record the quadrotor, not a model \
             yet; the model's run log is --out (docs/fmu.md)"
        )));
    }
    super::model_plant::refuse_triggered(args.run.pace.sync.into())?;
    let c = &args.flight.course;
    let timing =
        hil_loop::timing::Timing::new(c.plant_rate, c.control_rate, c.duration).map_err(input)?;
    let model = super::model_plant::open(&args.fmu, fmu, &timing)?;
    Ok(super::model_plant::names_env(&model))
}

/// `hil run`'s third reader, for the progress bar: the plant's State, or a model's Signals.
struct Observer {
    // Declared before the node: the port goes first.
    inbox: Observed,
    _node: Node<ipc::Service>,
}

enum Observed {
    State(Inbox<StateMsg>),
    Signals(Inbox<Signals>),
}

impl Observer {
    fn open(args: &RunCmdArgs, config: &iceoryx2::config::Config, model: bool) -> Option<Self> {
        let node = open_node(&format!("hil-run-{}", args.run.domain.run_id), config).ok()?;
        let t = args.run.topics();
        let inbox = if model {
            Observed::Signals(Inbox::open(&node, &t.signals(), &t.signals_event()).ok()?)
        } else {
            Observed::State(Inbox::open(&node, &t.state(), &t.state_event()).ok()?)
        };
        Some(Self { inbox, _node: node })
    }

    /// The simulated time of the newest sample since the last look.
    fn newest_time(&self) -> Option<f64> {
        let mut newest = None;
        match &self.inbox {
            Observed::State(i) => {
                while let Ok(Some(s)) = i.receive() {
                    newest = Some(s.sim_time);
                }
            }
            Observed::Signals(i) => {
                while let Ok(Some(s)) = i.receive() {
                    newest = Some(s.sim_time);
                }
            }
        }
        newest
    }
}

pub fn cpus(s: &str) -> Result<(usize, usize), String> {
    let bad = || format!("`{s}` is not `PLANT,CONTROLLER` (two CPU numbers, e.g. 0,1)");
    let (a, b) = s.split_once(',').ok_or_else(bad)?;
    Ok((
        a.trim().parse().map_err(|_| bad())?,
        b.trim().parse().map_err(|_| bad())?,
    ))
}

/// How a child of `hil run` is started: this binary's `name` subcommand, its stderr printed
/// above the progress bar with its name in front.
fn spec(name: &'static str, args: &[String], bar: &ProgressBar) -> Result<ChildSpec, Failure> {
    let exe = super::exe::hil_exe()
        .context("cannot find the hil binary")
        .map_err(runtime)?;
    let b = bar.clone();
    let mut all = vec![name.to_owned()];
    all.extend_from_slice(args);
    Ok(
        ChildSpec::new(name, exe, all).stderr(StderrTo::Forward(Box::new(move |line| {
            b.suspend(|| eprintln!("[{name}] {line}"))
        }))),
    )
}

/// The JSON report a finished child printed.
fn report(f: &Finished) -> Option<Value> {
    serde_json::from_slice(&f.stdout).ok()
}

/// How the user's controller program is started: its own command line, the run's options in
/// the environment (and `HIL_EVENTS` from the supervisor), on the controller's CPU if pinned.
fn external_spec(
    cmd: &ControllerCmd,
    a: &RunCmdArgs,
    model: &[(&'static str, String)],
    bar: &ProgressBar,
) -> ChildSpec {
    let b = bar.clone();
    let mut spec = ChildSpec::new("controller", &cmd.program, &cmd.args).stderr(StderrTo::Forward(
        Box::new(move |line| b.suspend(|| eprintln!("[controller] {line}"))),
    ));
    for (k, v) in external_env(&a.flight.course, &a.run.domain, &a.run.pace) {
        spec = spec.env(k, v);
    }
    for (k, v) in model {
        spec = spec.env(*k, v);
    }
    if let Some((_, c)) = a.cpus {
        spec = spec.pinned(c, None);
    }
    spec
}

/// The environment of a user's controller program: where and how to fly, and that a JSON
/// report on stdout is welcome (`HIL_JSON=1`).
pub fn external_env(
    course: &super::flight_args::CourseArgs,
    domain: &super::process_args::DomainArgs,
    pace: &super::process_args::LoopArgs,
) -> Vec<(&'static str, String)> {
    let mut env = domain.to_env();
    env.extend(pace.to_env());
    env.extend(course.to_env());
    env.push(("HIL_JSON", "1".into()));
    // `hil` itself, for a program that asks it something (`hil gains --json`, say).
    if let Ok(exe) = std::env::current_exe() {
        env.push(("HIL_EXE", exe.display().to_string()));
    }
    env
}

/// The controller column of a program that printed no report of ours: what its events said
/// (the last status, how it ended), and where it came from.
pub fn external_figures(f: &Finished, cmd: &ControllerCmd, sync: &str, wait: &str) -> Value {
    use hil_record::events::EventKind;
    let mut v = serde_json::json!({
        "pid": f.pid,
        "sync": sync,
        "wait": wait,
        "controller_cmd": cmd.line,
    });
    if let Some(EventKind::Status(s)) = f
        .events
        .iter()
        .rev()
        .map(|e| &e.kind)
        .find(|k| matches!(k, EventKind::Status(_)))
    {
        v["steps"] = s.steps.into();
        v["overruns"] = s.overruns.into();
        v["late_states"] = s.late.into();
        v["stale_states"] = s.stale.into();
        v["rejected_samples"] = s.rejected.into();
        v["longest_gap_ns"] = s.longest_gap_ns.into();
    }
    if let Some(EventKind::Ended { how, .. }) = f
        .events
        .iter()
        .rev()
        .map(|e| &e.kind)
        .find(|k| matches!(k, EventKind::Ended { .. }))
    {
        v["ended"] = how.clone().into();
    }
    v
}

/// The arguments both children get: the flight and the run.
fn common_args(a: &RunCmdArgs) -> Vec<String> {
    let mut v = a.flight.to_args();
    v.extend(a.run.to_args());
    v.push("--json".into());
    v.extend(["--rt-priority".into(), a.rt_priority.to_string()]);
    if let Some(d) = a.cpu_dma_latency {
        v.extend(["--cpu-dma-latency".into(), d.to_string()]);
    }
    if a.no_mlockall {
        v.push("--no-mlockall".into());
    }
    v
}

/// One host, two Zenoh peers: the plant listens (`--zenoh-listen`, default
/// tcp/127.0.0.1:7447), the controller connects (`--zenoh-connect`, default: where the plant
/// listens).
fn zenoh_pair(z: &super::process_args::ZenohArgs) -> (Vec<String>, Vec<String>) {
    let listen = if z.zenoh_listen.is_empty() {
        vec![hil_link::link::ZENOH_DEFAULT_ENDPOINT.to_owned()]
    } else {
        z.zenoh_listen.clone()
    };
    let connect = if z.zenoh_connect.is_empty() {
        listen.clone()
    } else {
        z.zenoh_connect.clone()
    };
    (listen, connect)
}

/// The law's name, or `external` for a controller program of the user's.
fn law_label(a: &RunCmdArgs) -> &'static str {
    if a.controller_cmd.is_some() {
        "external"
    } else if a.controller_fmu.is_some() {
        "fmu"
    } else {
        super::flight_args::law_name(a.flight.law)
    }
}

/// The plant opens the recording; a path it could not write or an address it could not listen
/// on is refused here first, with exit code 2, before any process starts.
fn refuse_unusable(r: &RecordArgs) -> Result<(), Failure> {
    if let Some(p) = &r.mcap {
        std::fs::OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(false)
            .open(p)
            .with_context(|| format!("--mcap {}: cannot write it", p.display()))
            .map_err(input)?;
    }
    if let Some(a) = r.foxglove {
        std::net::TcpListener::bind(a)
            .with_context(|| format!("--foxglove {a}: cannot listen there"))
            .map_err(input)?;
    }
    Ok(())
}

pub fn run(args: RunCmdArgs) -> Result<(), Failure> {
    // Refuse bad options here, once, with exit code 2, before any process starts.
    let model = match &args.fmu.fmu {
        Some(fmu) => Some(model_run(&args, fmu)?),
        None => None,
    };
    let flight = args.flight.flight()?;
    flight.controller().map_err(input)?;
    let config = args.run.ipc().config().map_err(input)?;
    if args.controller_cmd.is_some()
        && args.run.carrier.transport != super::process_args::TransportArg::Iceoryx2
    {
        return Err(input(anyhow!(
            "--controller-cmd: a controller program joins over iceoryx2 only (the contract); \
             leave --transport at iceoryx2"
        )));
    }
    super::process_args::refuse_unbuilt_zenoh(args.run.carrier.transport)?;
    refuse_unusable(&args.record)?;
    let shutdown = Shutdown::on_signals().map_err(runtime)?;

    let temp_log = (args.plot.is_some() && args.out.is_none())
        .then(|| std::env::temp_dir().join(format!("hil-run-{}.csv", std::process::id())));
    let log = args.out.clone().or_else(|| temp_log.clone());

    let mut plant_args = common_args(&args);
    if model.is_some() {
        plant_args.extend(args.fmu.to_args());
    }
    let mut ctl_args = common_args(&args);
    if let Some((p, c)) = args.cpus {
        plant_args.extend(["--cpu".into(), p.to_string()]);
        ctl_args.extend(["--cpu".into(), c.to_string()]);
    }
    if args.run.carrier.transport == super::process_args::TransportArg::Zenoh {
        let (listen, connect) = zenoh_pair(&args.run.carrier.zenoh);
        plant_args.extend(["--zenoh-listen".into(), listen.join(",")]);
        ctl_args.extend(["--zenoh-connect".into(), connect.join(",")]);
    }
    if args.realtime {
        plant_args.push("--realtime".into());
    }
    if let Some(t) = args.cmd_timeout {
        plant_args.extend(["--cmd-timeout".into(), t.to_string()]);
    }
    plant_args.extend([
        "--failsafe".into(),
        format!("{:?}", args.failsafe).to_lowercase(),
    ]);
    if let Some(path) = &log {
        plant_args.extend([
            "--out".into(),
            path.display().to_string(),
            "--decimate".into(),
            args.decimate.to_string(),
        ]);
    }
    if let Some(t) = args.state_timeout {
        ctl_args.extend(["--state-timeout".into(), t.to_string()]);
    }
    plant_args.extend(args.record.to_args());
    if args.record.mcap.is_some() && log.is_none() {
        // The recording keeps every `--decimate`-th step, as the CSV would.
        plant_args.extend(["--decimate".into(), args.decimate.to_string()]);
    }

    let duration = flight.timing.duration_s;
    let bar = ProgressBar::new((duration * 1000.0) as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} {msg} [{bar:40}] {pos}/{len} ms simulated, {elapsed}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_message(format!(
        "{} {}",
        law_label(&args),
        args.run.pace.sync_name()
    ));

    let mut sup = Supervisor::new();
    let plant = sup
        .spawn(spec("plant", &plant_args, &bar)?)
        .map_err(runtime)?;
    let ctl_spec = match (&args.controller_cmd, &args.controller_fmu) {
        (Some(cmd), _) => external_spec(cmd, &args, model.as_deref().unwrap_or_default(), &bar),
        (None, Some(c)) => {
            ctl_args.extend(["--fmu".into(), c.display().to_string()]);
            for p in &args.fmu.fmu_preload {
                ctl_args.extend(["--fmu-preload".into(), p.display().to_string()]);
            }
            let mut spec = spec("controller", &ctl_args, &bar)?;
            for (k, v) in model.as_deref().unwrap_or_default() {
                spec = spec.env(*k, v);
            }
            spec
        }
        (None, None) => spec("controller", &ctl_args, &bar)?,
    };
    let ctl = sup.spawn(ctl_spec).map_err(runtime)?;
    // Watches the State topic for the progress bar; a third reader the loops never wait for.
    // Not flat out: a flight of a fraction of a second needs no bar, and every extra reader
    // costs the publisher a little on each sample.
    let flat_out = args.run.pace.sync == super::process_args::SyncArg::Lockstep && !args.realtime;
    let observer = if flat_out {
        None
    } else {
        Observer::open(&args, &config, model.is_some())
    };

    let mut interrupted = false;
    let failed: Option<String> = loop {
        if let Some(t) = observer.as_ref().and_then(Observer::newest_time) {
            bar.set_position((t * 1000.0) as u64);
        }
        if shutdown.requested() && !interrupted {
            interrupted = true;
            sup.signal(plant, libc::SIGTERM);
            sup.signal(ctl, libc::SIGTERM);
        }
        let (ps, cs) = (sup.status(plant), sup.status(ctl));
        if let Some(s) = ps
            && !s.success()
        {
            let why = sup.failure(plant);
            sup.stop(ctl, Duration::ZERO);
            break Some(why);
        }
        if let Some(s) = cs
            && !s.success()
        {
            let why = sup.failure(ctl);
            sup.stop(plant, Duration::ZERO);
            break Some(why);
        }
        match (ps, cs) {
            (Some(_), Some(_)) => break None,
            // The plant is done: the controller follows on the end of run (or its peer timeout).
            (Some(_), None) => {
                sup.stop(ctl, args.run.pace.peer_timeout() + Duration::from_secs(1));
                if let Some(s) = sup.status(ctl)
                    && !s.success()
                {
                    break Some(sup.failure(ctl));
                }
                break None;
            }
            _ => std::thread::sleep(Duration::from_millis(100)),
        }
    };
    bar.finish_and_clear();
    drop(observer);
    leave_domain(&config);
    let (pf, cf) = (sup.finish(plant), sup.finish(ctl));
    // A plant killed by a signal could not say so next to its log: say it for it.
    if let (Some(path), Some(sig)) = (&log, pf.status.and_then(|s| s.signal()))
        && !end_record_path(path).exists()
    {
        match EndRecord::of_killed(path, pf.pid, sig) {
            Ok(r) => {
                if let Err(e) = r.write(path) {
                    tracing::warn!("run: {e}");
                }
            }
            Err(e) => tracing::warn!("run: {e}"),
        }
    }

    let (pv, cv) = (report(&pf), report(&cf));
    if let Some(msg) = failed {
        return Err(runtime(anyhow!(msg)));
    }
    let cv = match (&args.controller_cmd, cv) {
        // A report of ours (the program is built on `hil::controller_main`, or says the same).
        (Some(cmd), Some(cv)) if cv["processes"]["controller"].is_object() => {
            let mut cv = cv;
            cv["processes"]["controller"]["controller_cmd"] = cmd.line.clone().into();
            Some(cv)
        }
        (Some(cmd), _) => Some(
            serde_json::json!({ "processes": { "controller": external_figures(
            &cf,
            cmd,
            args.run.pace.sync_name(),
            &hil_loop::pacer::WaitStrategy::from(args.run.pace.wait).to_string(),
        ) } }),
        ),
        (None, cv) => cv,
    };
    let (Some(mut pv), Some(cv)) = (pv, cv) else {
        return Err(runtime(anyhow!(
            "a process ended without its report (was it killed?)"
        )));
    };
    pv["processes"]["controller"] = cv["processes"]["controller"].clone();
    if let Some(cmd) = &args.controller_cmd {
        pv["law"] = cv["law"].as_str().unwrap_or("external").into();
        pv["controller_cmd"] = cmd.line.clone().into();
    }
    if let Some(c) = &args.controller_fmu {
        pv["law"] = cv["law"].clone();
        pv["controller_fmu"] = c.display().to_string().into();
    }

    if let (Some(png), Some(path)) = (&args.plot, &log) {
        let rows = crate::runlog::read_file(path).map_err(runtime)?;
        let title = format!(
            "{} · {} · two processes, {} · plant {} Hz / control {} Hz",
            law_label(&args),
            flight.reference.name(),
            args.run.pace.sync_name(),
            flight.timing.plant_rate_hz,
            flight.timing.control_rate_hz
        );
        crate::plot::plot_run(&rows, &title, png).map_err(runtime)?;
    }
    if let Some(t) = &temp_log {
        let _ = std::fs::remove_file(t);
    }
    if args.json {
        super::stdout::json(&pv)?;
    } else if model.is_some() {
        let summary: hil_plant::model_node::ModelSummary = serde_json::from_value(pv.clone())
            .context("the plant's report is not a model's summary")
            .map_err(runtime)?;
        super::stdout::print(&format!(
            "{}{}",
            super::model_plant::summary_table("hil run", &summary),
            loop_table_json(&[
                ("plant", pv["processes"]["plant"].clone()),
                ("controller", cv["processes"]["controller"].clone())
            ])
        ))?;
    } else {
        let summary: FlightSummary = serde_json::from_value(pv.clone())
            .context("the plant's report is not a flight summary")
            .map_err(runtime)?;
        super::stdout::print(&format!(
            "{}{}",
            summary_table_titled("hil run", &summary),
            loop_table_json(&[
                ("plant", pv["processes"]["plant"].clone()),
                ("controller", cv["processes"]["controller"].clone())
            ])
        ))?;
    }
    if interrupted {
        return Err(runtime(anyhow!(
            "interrupted: the flight was stopped before its end"
        )));
    }
    Ok(())
}
