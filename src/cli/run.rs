//! `hil run`: the plant and the controller as two child processes of this binary, supervised.

use std::os::unix::process::ExitStatusExt;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, anyhow};
use clap::Args;
use hil_common::ipc::{Inbox, leave_domain, open_node};
use hil_common::log_writer::{EndRecord, end_record_path};
use hil_common::messages::State as StateMsg;
use hil_common::report::FlightSummary;
use hil_common::shutdown::Shutdown;
use hil_common::supervisor::{ChildSpec, Finished, StderrTo, Supervisor};
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::Value;

use super::flight_args::FlightArgs;
use super::plant::FailsafeArg;
use super::process_args::{RecordArgs, RunArgs, seconds};
use super::report::loop_table_json;
use super::sim::summary_table_titled;
use super::{Failure, input, runtime};

/// Fly the plant and the controller as two processes over iceoryx2 shared memory, and report
/// the flight and each loop's timing.
#[derive(Debug, Args)]
#[command(after_help = "Examples:\n  \
    hil run                                       # lqr, paper reference, free real time, 30 s\n  \
    hil run --sync lockstep --wait spin --cpus 0,1 --out run.csv\n  \
    hil run --law fl --sync triggered --plot fl.png --json\n  \
    hil run --mcap flight.mcap --foxglove            # record it for Foxglove and PlotJuggler, and watch it live")]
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
    /// The controller's stale-State timeout (s); see `hil controller --help`.
    #[arg(long, value_name = "S", value_parser = seconds, allow_hyphen_values = true)]
    pub state_timeout: Option<f64>,
    /// Write the plant's run log here.
    #[arg(long, value_parser = super::output_file, value_name = "FILE.csv")]
    pub out: Option<PathBuf>,
    /// Keep every Nth plant step in the log.
    #[arg(long, default_value_t = 1, value_name = "N", value_parser = clap::value_parser!(u64).range(1..), allow_hyphen_values = true)]
    pub decimate: u64,
    /// Print only the summary, as one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Draw the paper's figures of this flight into a PNG.
    #[arg(long, value_parser = super::output_file, value_name = "FILE.png")]
    pub plot: Option<PathBuf>,
    /// The plant records (`--mcap`) and serves the live view (`--foxglove`): its State, the
    /// reference, the command it applies with the controller's compute time, its loop figures
    /// and events.
    #[command(flatten)]
    pub record: RecordArgs,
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
    let flight = args.flight.flight()?;
    flight.controller().map_err(input)?;
    let config = args.run.ipc().config().map_err(input)?;
    refuse_unusable(&args.record)?;
    let shutdown = Shutdown::on_signals().map_err(runtime)?;

    let temp_log = (args.plot.is_some() && args.out.is_none())
        .then(|| std::env::temp_dir().join(format!("hil-run-{}.csv", std::process::id())));
    let log = args.out.clone().or_else(|| temp_log.clone());

    let mut plant_args = common_args(&args);
    let mut ctl_args = common_args(&args);
    if let Some((p, c)) = args.cpus {
        plant_args.extend(["--cpu".into(), p.to_string()]);
        ctl_args.extend(["--cpu".into(), c.to_string()]);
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
        super::flight_args::law_name(args.flight.law),
        args.run.pace.sync_name()
    ));

    let mut sup = Supervisor::new();
    let plant = sup
        .spawn(spec("plant", &plant_args, &bar)?)
        .map_err(runtime)?;
    let ctl = sup
        .spawn(spec("controller", &ctl_args, &bar)?)
        .map_err(runtime)?;
    // Watches the State topic for the progress bar; a third reader the loops never wait for.
    // Not flat out: a flight of a fraction of a second needs no bar, and every extra reader
    // costs the publisher a little on each sample.
    let flat_out = args.run.pace.sync == super::process_args::SyncArg::Lockstep && !args.realtime;
    let observer = if flat_out {
        None
    } else {
        open_node(&format!("hil-run-{}", args.run.domain.run_id), &config)
            .and_then(|node| {
                let topics = args.run.topics();
                Inbox::<StateMsg>::open(&node, &topics.state(), &topics.state_event())
                    .map(|i| (node, i))
            })
            .ok()
    };

    let mut interrupted = false;
    let failed: Option<String> = loop {
        if let Some((_, inbox)) = &observer {
            let mut newest = None;
            while let Ok(Some(s)) = inbox.receive() {
                newest = Some(s);
            }
            if let Some(s) = newest {
                bar.set_position((s.sim_time * 1000.0) as u64);
            }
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
    let (Some(mut pv), Some(cv)) = (pv, cv) else {
        return Err(runtime(anyhow!(
            "a process ended without its report (was it killed?)"
        )));
    };
    pv["processes"]["controller"] = cv["processes"]["controller"].clone();

    if let (Some(png), Some(path)) = (&args.plot, &log) {
        let rows = hil::runlog::read_file(path).map_err(runtime)?;
        let title = format!(
            "{} · {} · two processes, {} · plant {} Hz / control {} Hz",
            super::flight_args::law_name(args.flight.law),
            flight.reference.name(),
            args.run.pace.sync_name(),
            flight.timing.plant_rate_hz,
            flight.timing.control_rate_hz
        );
        hil::plot::plot_run(&rows, &title, png).map_err(runtime)?;
    }
    if let Some(t) = &temp_log {
        let _ = std::fs::remove_file(t);
    }
    if args.json {
        super::stdout::json(&pv)?;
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
