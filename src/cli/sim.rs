//! `hil sim`.

use std::path::PathBuf;

use crate::runlog;
use crate::sim::{self, SimSummary};
use anyhow::Context;
use clap::{ArgGroup, Args, ValueEnum};
use hil_fmu::FmuModel;
use hil_loop::timing::Timing;
use hil_record::flight_channels::{Sample, StepFigures};
use hil_record::mcap_log::McapLog;
use hil_reference::table::SignalTable;

use super::failure::{Failure, input, runtime};
use super::flight_args::FlightArgs;
use super::fmu_args::FmuArgs;
use crate::open_loop::{self, LogTo, OpenLoopSummary};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SimControllerArg {
    /// No controller: the model open loop, its inputs held or played from --input-csv.
    None,
}

/// Fly the plant and the controller in one process, as fast as possible (the reference run).
#[derive(Debug, Args)]
#[command(after_help = "Examples:\n  \
    hil sim --law fl --out fl.csv --plot fl.png\n  \
    hil sim --law dlqr --control-rate 250 --json\n  \
    hil sim --law lqr --reference waypoints.csv --config heavy.toml\n  \
    hil sim --law fl --mcap fl.mcap                # for Foxglove, PlotJuggler, any MCAP reader\n\
A model of your own, as an FMU, open loop (docs/fmu.md):\n  \
    hil sim --fmu pendulum.fmu --controller none --param l=0.8 --input-csv u.csv --out p.csv")]
// The quadrotor's own options mean nothing to a model of the user's.
#[command(group(ArgGroup::new("quadrotor").multiple(true)
    .args(["law", "reference", "control_rate", "config", "plot", "mcap"])
    .conflicts_with("fmu")))]
pub struct SimArgs {
    #[command(flatten)]
    pub flight: FlightArgs,
    #[command(flatten)]
    pub fmu: FmuArgs,
    /// With --fmu: what controls the model; `none` steps it open loop.
    #[arg(long, value_enum, requires = "fmu")]
    pub controller: Option<SimControllerArg>,
    /// With --fmu --controller none: the inputs over time, a CSV file of a `t` column and one
    /// column per input (linear between rows, held after the last); default: their start values.
    #[arg(long, value_name = "FILE.csv", requires = "fmu")]
    pub input_csv: Option<PathBuf>,
    /// Write the run log (CSV, one row per plant step) here.
    #[arg(long, value_parser = super::paths::output_file, value_name = "FILE.csv")]
    pub out: Option<PathBuf>,
    /// Keep every Nth plant step in the log and the plot.
    #[arg(long, default_value_t = 1, value_name = "N", value_parser = clap::value_parser!(u64).range(1..), allow_hyphen_values = true)]
    pub decimate: u64,
    /// Print only the summary, as one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Draw the paper's figures of this flight into a PNG.
    #[arg(long, value_parser = super::paths::output_file, value_name = "FILE.png")]
    pub plot: Option<PathBuf>,
    /// Record the flight into this MCAP file (Foxglove, PlotJuggler, any MCAP reader): the
    /// state, the reference and the rotor command of every `--decimate`-th step.
    #[arg(long, value_parser = super::paths::output_file, value_name = "FILE.mcap")]
    pub mcap: Option<PathBuf>,
}

pub fn run(args: SimArgs) -> Result<(), Failure> {
    if let Some(fmu) = &args.fmu.fmu {
        return run_open_loop(&args, fmu);
    }
    let flight = args.flight.flight()?;
    // Opened before the flight: a path that cannot be written is refused up front.
    let mcap = match &args.mcap {
        Some(path) => {
            let meta = super::process_args::recording_meta(
                "sim",
                super::flight_args::law_name(args.flight.law),
                &flight.reference,
                &flight.timing,
                "sim",
            );
            Some(
                McapLog::create(path, &meta)
                    .context("--mcap")
                    .map_err(input)?,
            )
        }
        None => None,
    };
    let record =
        (args.out.is_some() || args.plot.is_some() || mcap.is_some()).then_some(args.decimate);
    let outcome = sim::run(&flight, record).map_err(input)?;
    if let Some(path) = &args.out {
        runlog::write_file(path, &outcome.rows).map_err(runtime)?;
    }
    if let Some(mut log) = mcap {
        for (i, (row, ns)) in outcome.rows.iter().zip(&outcome.row_ns).enumerate() {
            let sample = Sample {
                row: *row,
                step: i as u64 * args.decimate,
                mono_ns: *ns,
                flags: 0,
                omega: row.w,
                figures: StepFigures::default(),
            };
            log.write_sample(&sample, i as u32).map_err(runtime)?;
        }
        let mut end = std::collections::BTreeMap::new();
        let ended = if outcome.summary.figures.diverged_at_s.is_some() {
            "diverged"
        } else {
            "completed"
        };
        end.insert("ended".to_owned(), ended.to_owned());
        log.finish(&end).map_err(runtime)?;
    }
    if let Some(path) = &args.plot {
        let s = &outcome.summary;
        let title = format!(
            "{} · {} reference · plant {} Hz / control {} Hz",
            s.law, s.reference, s.plant_rate_hz, s.control_rate_hz
        );
        crate::plot::plot_run(&outcome.rows, &title, path)
            .with_context(|| format!("--plot {}", path.display()))
            .map_err(runtime)?;
    }
    if args.json {
        super::stdout::json(&outcome.summary)?;
    } else {
        super::stdout::print(&summary_table(&outcome.summary))?;
    }
    Ok(())
}

/// `hil sim --fmu MODEL.fmu --controller none`.
fn run_open_loop(args: &SimArgs, fmu: &std::path::Path) -> Result<(), Failure> {
    // Refused before the FMU is unzipped and its library loaded only to be dropped.
    if args.controller.is_none() {
        return Err(input(anyhow::anyhow!(
            "--fmu {}: a controller in the loop with an FMU is not built yet; give \
             --controller none to step the model open loop (docs/fmu.md)",
            fmu.display()
        )));
    }
    let c = &args.flight.course;
    let timing = Timing::new(c.plant_rate, c.plant_rate, c.duration).map_err(input)?;
    let mut model = FmuModel::open(fmu, &args.fmu.options(timing.dt()))
        .context("--fmu")
        .map_err(input)?;
    for w in model.warnings() {
        tracing::warn!("{}: {w}", fmu.display());
    }
    let names: Vec<&str> = model.inputs().iter().map(|s| s.name.as_str()).collect();
    let table = match &args.input_csv {
        Some(path) => Some(SignalTable::from_csv_file(path, &names).map_err(input)?),
        None => None,
    };
    let log = args.out.as_deref().map(|path| LogTo {
        path,
        decimate: args.decimate,
    });
    let summary = open_loop::run(&mut model, table, timing.steps, log).map_err(runtime)?;
    if args.json {
        super::stdout::json(&summary)
    } else {
        super::stdout::print(&open_loop_table(&summary, c.plant_rate))
    }
}

fn open_loop_table(s: &OpenLoopSummary, rate: f64) -> String {
    let outputs: Vec<String> = s
        .outputs
        .iter()
        .zip(&s.final_outputs)
        .map(|(n, v)| format!("{n} = {v:.6}"))
        .collect();
    format!(
        "hil sim: {model} (FMI {version}{tool}), open loop, {t} s, plant {rate} Hz\n\
         \x20 steps      {steps} ({sps} steps/s)\n\
         \x20 inputs     {inputs}\n\
         \x20 at the end {outputs}\n",
        model = s.model,
        version = s.fmi_version,
        tool = s
            .generation_tool
            .as_deref()
            .map(|t| format!(", by {t}"))
            .unwrap_or_default(),
        t = s.sim_time_s,
        steps = s.steps,
        sps = steps_per_s(s.steps_per_s),
        inputs = if s.inputs.is_empty() {
            "none".to_owned()
        } else {
            s.inputs.join(", ")
        },
        outputs = outputs.join(", "),
    )
}

fn steps_per_s(v: f64) -> String {
    if v >= 1e5 {
        format!("{:.2} M", v / 1e6)
    } else {
        format!("{v:.0}")
    }
}

/// The short human-readable summary.
pub fn summary_table(s: &SimSummary) -> String {
    summary_table_titled("hil sim", s)
}

/// The same summary under another command's name.
pub fn summary_table_titled(command: &str, s: &SimSummary) -> String {
    let f = &s.figures;
    let verdict = match (f.stable, f.diverged_at_s) {
        (true, _) => "yes".to_owned(),
        (false, Some(t)) => format!("NO: the flight diverged at t = {t:.3} s and was stopped"),
        (false, None) => format!(
            "NO: over the last 5 s max |v| = {:.3} m/s, max angle rate = {:.3} rad/s (limits 0.02)",
            f.settle_max_speed_m_s, f.settle_max_angle_rate_rad_s
        ),
    };
    let deg = 180.0 / std::f64::consts::PI;
    format!(
        "{command}: {law}, {reference} reference, {dur} s, plant {pr} Hz, control {cr} Hz\n\
         \x20 steps                      {steps} ({sps} steps/s)\n\
         \x20 position error  rms        {rms:.4} m\n\
         \x20                 max        {max:.4} m\n\
         \x20                 final      {fin:.5} m\n\
         \x20 max |phi|, |theta|         {phi:.2} deg, {theta:.2} deg\n\
         \x20 rotor speed                {wmin:.1} .. {wmax:.1} rad/s\n\
         \x20 saturated control updates  {sat} of {upd}\n\
         \x20 stable                     {verdict}\n",
        law = s.law,
        reference = s.reference,
        dur = s.duration_s,
        pr = s.plant_rate_hz,
        cr = s.control_rate_hz,
        steps = s.steps,
        sps = steps_per_s(s.steps_per_s),
        rms = f.rms_position_error_m,
        max = f.max_position_error_m,
        fin = f.final_position_error_m,
        phi = f.max_abs_phi_rad * deg,
        theta = f.max_abs_theta_rad * deg,
        wmin = f.rotor_speed_min_rad_s,
        wmax = f.rotor_speed_max_rad_s,
        sat = f.saturated_control_updates,
        upd = f.control_updates,
    )
}
