//! `hil run`: the plant and the controller as two child processes of this binary, supervised.

use std::collections::VecDeque;
use std::io::{BufRead, BufReader, Read};
use std::os::unix::process::ExitStatusExt;
use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::{Context, anyhow};
use clap::Args;
use hil_common::ipc::{Inbox, leave_domain, open_node};
use hil_common::log_writer::{EndRecord, end_record_path};
use hil_common::messages::State as StateMsg;
use hil_common::report::FlightSummary;
use hil_common::shutdown::Shutdown;
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::Value;

use super::flight_args::FlightArgs;
use super::plant::FailsafeArg;
use super::process_args::{RunArgs, seconds};
use super::report::loop_table_json;
use super::sim::summary_table_titled;
use super::{Failure, input, runtime};

/// Fly the plant and the controller as two processes over iceoryx2 shared memory, and report
/// the flight and each loop's timing.
#[derive(Debug, Args)]
#[command(after_help = "Examples:\n  \
    hil run                                       # lqr, paper reference, free real time, 30 s\n  \
    hil run --sync lockstep --wait spin --cpus 0,1 --out run.csv\n  \
    hil run --law fl --sync triggered --plot fl.png --json")]
pub struct RunCmdArgs {
    #[command(flatten)]
    pub flight: FlightArgs,
    #[command(flatten)]
    pub run: RunArgs,
    /// Pin the plant and the controller to these CPUs: `PLANT,CONTROLLER`.
    #[arg(long, value_name = "P,C", value_parser = cpus, allow_hyphen_values = true)]
    pub cpus: Option<(usize, usize)>,
    /// SCHED_FIFO at this priority for both processes (1-99).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(i32).range(1..=99), allow_hyphen_values = true)]
    pub rt_priority: Option<i32>,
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
}

pub fn cpus(s: &str) -> Result<(usize, usize), String> {
    let bad = || format!("`{s}` is not `PLANT,CONTROLLER` (two CPU numbers, e.g. 0,1)");
    let (a, b) = s.split_once(',').ok_or_else(bad)?;
    Ok((
        a.trim().parse().map_err(|_| bad())?,
        b.trim().parse().map_err(|_| bad())?,
    ))
}

/// A child process, its stdout (the JSON) and the tail of its stderr.
struct Proc {
    name: &'static str,
    child: Child,
    stdout: Option<JoinHandle<String>>,
    stderr: Option<JoinHandle<()>>,
    tail: Arc<Mutex<VecDeque<String>>>,
    status: Option<ExitStatus>,
}

const TAIL_LINES: usize = 20;

impl Proc {
    fn spawn(name: &'static str, args: &[String], bar: &ProgressBar) -> Result<Self, Failure> {
        let exe = super::exe::hil_exe()
            .context("cannot find the hil binary")
            .map_err(runtime)?;
        let mut child = Command::new(exe)
            .arg(name)
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .with_context(|| format!("cannot start `hil {name}`"))
            .map_err(runtime)?;
        let mut out = child
            .stdout
            .take()
            .ok_or_else(|| runtime(anyhow!("no stdout of {name}")))?;
        let err = child
            .stderr
            .take()
            .ok_or_else(|| runtime(anyhow!("no stderr of {name}")))?;
        let stdout = std::thread::spawn(move || {
            let mut s = String::new();
            let _ = out.read_to_string(&mut s);
            s
        });
        let tail = Arc::new(Mutex::new(VecDeque::new()));
        let (t, b) = (Arc::clone(&tail), bar.clone());
        let stderr = std::thread::spawn(move || {
            for line in BufReader::new(err).lines().map_while(Result::ok) {
                b.suspend(|| eprintln!("[{name}] {line}"));
                if let Ok(mut t) = t.lock() {
                    if t.len() == TAIL_LINES {
                        t.pop_front();
                    }
                    t.push_back(line);
                }
            }
        });
        Ok(Self {
            name,
            child,
            stdout: Some(stdout),
            stderr: Some(stderr),
            tail,
            status: None,
        })
    }

    fn poll(&mut self) -> Option<ExitStatus> {
        if self.status.is_none() {
            self.status = self.child.try_wait().ok().flatten();
        }
        self.status
    }

    fn signal(&self, sig: i32) {
        if self.status.is_none() {
            // Safety: kill(2) on our own child's pid.
            unsafe {
                libc::kill(self.child.id() as i32, sig);
            }
        }
    }

    /// Waits up to `grace` for the child to exit on its own, then SIGTERM, then SIGKILL.
    fn stop(&mut self, grace: Duration) {
        let deadline = Instant::now() + grace;
        while self.poll().is_none() && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(20));
        }
        if self.poll().is_none() {
            self.signal(libc::SIGTERM);
            let deadline = Instant::now() + Duration::from_secs(5);
            while self.poll().is_none() && Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(20));
            }
        }
        if self.poll().is_none() {
            let _ = self.child.kill();
            self.status = self.child.wait().ok();
        }
    }

    /// The JSON it printed, once it has exited.
    fn output(&mut self) -> Option<Value> {
        if let Some(h) = self.stderr.take() {
            let _ = h.join();
        }
        let text = self
            .stdout
            .take()
            .and_then(|h| h.join().ok())
            .unwrap_or_default();
        serde_json::from_str(&text).ok()
    }

    fn failure(&self) -> String {
        let tail = self
            .tail
            .lock()
            .map(|t| t.iter().cloned().collect::<Vec<_>>())
            .unwrap_or_default();
        let last = tail
            .iter()
            .rev()
            .find(|l| l.contains("error"))
            .or(tail.last())
            .cloned();
        let status = self.status.map_or("unknown".into(), |s| s.to_string());
        format!(
            "the {} process failed ({status}): {}",
            self.name,
            last.unwrap_or_default()
        )
    }
}

/// The arguments both children get: the flight and the run.
fn common_args(a: &RunCmdArgs) -> Vec<String> {
    let mut v = a.flight.to_args();
    v.extend(a.run.to_args());
    v.push("--json".into());
    if let Some(p) = a.rt_priority {
        v.extend(["--rt-priority".into(), p.to_string()]);
    }
    if let Some(d) = a.cpu_dma_latency {
        v.extend(["--cpu-dma-latency".into(), d.to_string()]);
    }
    if a.no_mlockall {
        v.push("--no-mlockall".into());
    }
    v
}

pub fn run(args: RunCmdArgs) -> Result<(), Failure> {
    // Refuse bad options here, once, with exit code 2, before any process starts.
    let flight = args.flight.flight()?;
    flight.controller().map_err(input)?;
    let config = args.run.ipc().config().map_err(input)?;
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

    let mut plant = Proc::spawn("plant", &plant_args, &bar)?;
    let mut ctl = Proc::spawn("controller", &ctl_args, &bar)?;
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
            plant.signal(libc::SIGTERM);
            ctl.signal(libc::SIGTERM);
        }
        let (ps, cs) = (plant.poll(), ctl.poll());
        if let Some(s) = ps
            && !s.success()
        {
            ctl.stop(Duration::ZERO);
            break Some(plant.failure());
        }
        if let Some(s) = cs
            && !s.success()
        {
            plant.stop(Duration::ZERO);
            break Some(ctl.failure());
        }
        match (ps, cs) {
            (Some(_), Some(_)) => break None,
            // The plant is done: the controller follows on the end of run (or its peer timeout).
            (Some(_), None) => {
                ctl.stop(args.run.pace.peer_timeout() + Duration::from_secs(1));
                if let Some(s) = ctl.status
                    && !s.success()
                {
                    break Some(ctl.failure());
                }
                break None;
            }
            _ => std::thread::sleep(Duration::from_millis(100)),
        }
    };
    bar.finish_and_clear();
    drop(observer);
    leave_domain(&config);
    // A plant killed by a signal could not say so next to its log: say it for it.
    if let (Some(path), Some(sig)) = (&log, plant.status.and_then(|s| s.signal()))
        && !end_record_path(path).exists()
    {
        match EndRecord::of_killed(path, plant.child.id(), sig) {
            Ok(r) => {
                if let Err(e) = r.write(path) {
                    tracing::warn!("run: {e}");
                }
            }
            Err(e) => tracing::warn!("run: {e}"),
        }
    }

    let (pv, cv) = (plant.output(), ctl.output());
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
