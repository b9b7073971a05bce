//! `hil sweep`.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Instant;

use crate::sim::Timing;
use crate::sweep::{Axis, Base, Criterion, Margin, MarginSpec, RunResult, Sweep};
use anyhow::Context;
use clap::Args;
use hil_controller::{LawKind, Reference};
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;

use super::failure::{Failure, input, runtime};
use super::flight_args::LawArg;

const ALL_LAWS: [LawArg; 5] = [
    LawArg::Lqr,
    LawArg::Dlqr,
    LawArg::Fl,
    LawArg::FlPaper,
    LawArg::Lqi,
];

/// Fly `hil sim` flights over a grid of configuration values for every law, on every core, and
/// print one row per flight; or, with `--margin`, find each law's margins of a key by bisection.
///
/// The grid is the product of the `--vary` lists. KEY is a dotted key of the configuration file
/// (`disturbance.mass_scale`, `plant.motor_tau`, `disturbance.force[0]`; an array key without
/// an index sets every element), set on the `--config` file (or the defaults) and checked as a
/// configuration is. The same command gives the same JSON: the flights are deterministic and
/// seeded, whatever the threads. A margin is the farthest value on each side of the nominal at
/// which the flight is stable and ends within `--tolerance` of the reference.
#[derive(Debug, Args)]
#[command(after_help = "Examples:\n  \
    hil sweep --laws lqr,fl,lqi --vary disturbance.mass_scale=0.8,1.2 --duration 60\n  \
    hil sweep --vary disturbance.mass_scale=0.6:1.4:9 --vary plant.motor_tau=0:0.05:6 --plot heat.png --json sweep.json\n  \
    hil sweep --laws lqr,lqi --margin disturbance.mass_scale --margin disturbance.delay_steps\n  \
    hil sweep --vary disturbance.gust=0:0.5:6 --seed 7 --jobs 1")]
pub struct SweepArgs {
    /// Laws to fly (comma-separated).
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = ALL_LAWS.to_vec(), value_name = "LAWS")]
    pub laws: Vec<LawArg>,
    /// A key and its values, `KEY=V1,V2,…` or `KEY=A:B:N` (N values from A to B); repeat for
    /// a grid.
    #[arg(long, value_name = "KEY=VALUES", value_parser = axis)]
    pub vary: Vec<Axis>,
    /// Find each law's smallest and largest value of KEY that still flies (searched outward from
    /// the nominal value, or within LO:HI); repeatable.
    #[arg(long, value_name = "KEY[=LO:HI]", value_parser = margin, conflicts_with = "vary")]
    pub margin: Vec<MarginSpec>,
    /// Margins: the largest final position error that still passes (m).
    #[arg(long, default_value_t = 0.1, value_name = "M", value_parser = metres, allow_hyphen_values = true)]
    pub tolerance: f64,
    /// `paper`, `paper-step`, or a CSV file of waypoints `t,x,y,z,psi`.
    #[arg(
        long,
        default_value = "paper",
        value_name = "paper|paper-step|FILE.csv"
    )]
    pub reference: String,
    /// Flight duration (s).
    #[arg(
        long,
        default_value_t = 30.0,
        value_name = "S",
        allow_hyphen_values = true
    )]
    pub duration: f64,
    /// Plant integration rate (Hz).
    #[arg(
        long,
        default_value_t = 1000.0,
        value_name = "HZ",
        allow_hyphen_values = true
    )]
    pub plant_rate: f64,
    /// Control rate (Hz); must divide the plant rate.
    #[arg(
        long,
        default_value_t = 1000.0,
        value_name = "HZ",
        allow_hyphen_values = true
    )]
    pub control_rate: f64,
    /// The configuration every flight starts from.
    #[arg(long, value_name = "FILE.toml")]
    pub config: Option<PathBuf>,
    /// The seed of the gusts and the noise of every flight (`disturbance.seed`).
    #[arg(long, value_name = "SEED")]
    pub seed: Option<u64>,
    /// Threads (default: every core).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..=1024), allow_hyphen_values = true)]
    pub jobs: Option<u64>,
    /// Write the runs (and margins) as JSON here.
    #[arg(long, value_parser = super::paths::output_file, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// Draw the heat map of RMS error per law over the first two keys into a PNG.
    #[arg(long, value_parser = super::paths::output_file, value_name = "FILE.png", conflicts_with = "margin")]
    pub plot: Option<PathBuf>,
}

fn axis(s: &str) -> Result<Axis, String> {
    Axis::parse(s).map_err(|e| e.to_string())
}

fn margin(s: &str) -> Result<MarginSpec, String> {
    MarginSpec::parse(s).map_err(|e| e.to_string())
}

fn metres(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        _ => Err(format!("expected a finite number of metres > 0, got `{s}`")),
    }
}

/// What `--json` writes: the same for the same command.
#[derive(Debug, Serialize)]
struct SweepJson<'a> {
    laws: Vec<&'static str>,
    reference: &'a str,
    duration_s: f64,
    plant_rate_hz: f64,
    control_rate_hz: f64,
    seed: Option<u64>,
    keys: Vec<&'a str>,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    runs: Vec<RunResult>,
    #[serde(skip_serializing_if = "Option::is_none")]
    tolerance_m: Option<f64>,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    margins: Vec<Margin>,
}

pub fn run(args: SweepArgs) -> Result<(), Failure> {
    let reference = Reference::parse(&args.reference)
        .with_context(|| format!("--reference {}", args.reference))
        .map_err(input)?;
    let timing = Timing::new(args.plant_rate, args.control_rate, args.duration).map_err(input)?;
    let base = Base::load(args.config.as_deref()).map_err(input)?;
    let mut laws: Vec<LawKind> = Vec::new();
    for l in &args.laws {
        let k = LawKind::from(*l);
        if !laws.contains(&k) {
            laws.push(k);
        }
    }
    let sweep = Sweep {
        laws,
        axes: args.vary.clone(),
        reference,
        timing,
        seed: args.seed,
        base,
    };
    if args
        .vary
        .iter()
        .any(|a| a.key == "disturbance.seed" && args.seed.is_some())
    {
        return Err(input(anyhow::anyhow!(
            "--seed and --vary disturbance.seed: give one"
        )));
    }
    let jobs = args.jobs.map_or_else(
        || std::thread::available_parallelism().map_or(1, |n| n.get()),
        |j| j as usize,
    );
    let keys: Vec<&str> = args.vary.iter().map(|a| a.key.as_str()).collect();
    let mut doc = SweepJson {
        laws: sweep.laws.iter().map(|l| l.name()).collect(),
        reference: sweep.reference.name(),
        duration_s: timing.duration_s,
        plant_rate_hz: timing.plant_rate_hz,
        control_rate_hz: timing.control_rate_hz,
        seed: args.seed,
        keys: keys.clone(),
        runs: vec![],
        tolerance_m: None,
        margins: vec![],
    };
    let started = Instant::now();
    let text = if args.margin.is_empty() {
        let bar = progress(sweep.len() as u64, "flights");
        let runs = sweep.run(jobs, &|| bar.inc(1)).map_err(input)?;
        bar.finish_and_clear();
        let wall = started.elapsed().as_secs_f64();
        let steps: u64 = runs.iter().map(|r| r.steps).sum();
        let mut text = table(&runs, &keys);
        let _ = writeln!(
            text,
            "{} flights, {} plant steps in {wall:.2} s on {jobs} thread(s): {:.1} flights/s, {:.2} M plant steps/s",
            runs.len(),
            steps,
            runs.len() as f64 / wall,
            steps as f64 / wall / 1e6
        );
        if let Some(path) = &args.plot {
            let keys: Vec<String> = keys.iter().map(|k| (*k).to_owned()).collect();
            let title = format!(
                "hil sweep · {} reference · {} s",
                sweep.reference.name(),
                timing.duration_s
            );
            crate::sweep_plot::plot_heat_map(&runs, &keys, &title, path).map_err(runtime)?;
        }
        doc.runs = runs;
        text
    } else {
        let c = Criterion {
            tolerance_m: args.tolerance,
        };
        let searches = (sweep.laws.len() * args.margin.len() * 2) as u64;
        let bar = progress(searches, "searches");
        let (margins, steps) = sweep
            .margins(&args.margin, c, jobs, &|| bar.inc(1))
            .map_err(input)?;
        bar.finish_and_clear();
        let wall = started.elapsed().as_secs_f64();
        let flights: u64 = margins.iter().map(|m| m.flights).sum();
        let mut text = margin_table(&margins, args.tolerance);
        let _ = writeln!(
            text,
            "{flights} flights, {steps} plant steps in {wall:.2} s on {jobs} thread(s)"
        );
        doc.tolerance_m = Some(args.tolerance);
        doc.margins = margins;
        text
    };
    if let Some(path) = &args.json {
        let body = serde_json::to_string_pretty(&doc).map_err(runtime)?;
        std::fs::write(path, body + "\n")
            .with_context(|| format!("--json {}", path.display()))
            .map_err(runtime)?;
    }
    super::stdout::print(&text)?;
    Ok(())
}

fn progress(n: u64, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(n);
    if let Ok(style) = ProgressStyle::with_template(&format!(
        "{{bar:40}} {{pos}}/{{len}} {what} ({{per_sec}}, {{eta}} left)"
    )) {
        bar.set_style(style);
    }
    bar
}

fn mm(v: f64) -> String {
    if v.is_finite() {
        format!("{:.3}", v * 1e3)
    } else {
        "-".into()
    }
}

/// One row per flight.
fn table(runs: &[RunResult], keys: &[&str]) -> String {
    let mut s = String::new();
    let _ = write!(s, "{:<9}", "law");
    for k in keys {
        let _ = write!(s, " {k:>width$}", width = k.len().max(8));
    }
    let _ = writeln!(
        s,
        " {:>6} {:>11} {:>11} {:>11} {:>9} {:>9}",
        "stable", "rms mm", "max mm", "final mm", "tilt deg", "saturated"
    );
    for r in runs {
        let _ = write!(s, "{:<9}", r.law);
        for k in keys {
            let v = r.values.get(*k).map(|v| v.to_string()).unwrap_or_default();
            let _ = write!(s, " {v:>width$}", width = k.len().max(8));
        }
        let stable = if r.error.is_some() {
            "ERROR"
        } else if r.stable {
            "yes"
        } else {
            "NO"
        };
        let _ = writeln!(
            s,
            " {stable:>6} {:>11} {:>11} {:>11} {:>9.2} {:>9}",
            mm(r.rms_position_error_m),
            mm(r.max_position_error_m),
            mm(r.final_position_error_m),
            r.max_tilt_deg,
            r.saturated_updates
        );
        if let Some(e) = &r.error {
            let _ = writeln!(s, "  {e}");
        }
    }
    s
}

/// Six significant digits, no trailing zeros.
fn sig(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let decimals = (5 - v.abs().log10().floor() as i32).clamp(0, 15) as usize;
    let s = format!("{v:.decimals$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_owned()
    } else {
        s
    }
}

fn edge(e: &Option<crate::sweep::Edge>) -> String {
    match e {
        None => "-".into(),
        Some(e) => format!("{} ({})", sig(e.value), e.limit.name()),
    }
}

fn margin_table(margins: &[Margin], tol: f64) -> String {
    let mut s = format!("margins: stable and a final position error <= {tol} m\n");
    let _ = writeln!(
        s,
        "{:<9} {:<28} {:>10} {:>28} {:>28}",
        "law", "key", "nominal", "lowest (beyond it)", "highest (beyond it)"
    );
    for m in margins {
        let (lo, hi) = if m.nominal_passes {
            (edge(&m.lowest), edge(&m.highest))
        } else {
            ("fails at nominal".into(), "fails at nominal".into())
        };
        let _ = writeln!(
            s,
            "{:<9} {:<28} {:>10} {:>28} {:>28}",
            m.law,
            m.key,
            sig(m.nominal),
            lo,
            hi
        );
    }
    s
}
