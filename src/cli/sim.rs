//! `hil sim`.

use std::path::PathBuf;

use crate::runlog;
use crate::sim::{self, SimSummary};
use anyhow::Context;
use clap::Args;
use hil_record::flight_channels::{Sample, StepFigures};
use hil_record::mcap_log::McapLog;

use super::failure::{Failure, input, runtime};
use super::flight_args::FlightArgs;

/// Fly the plant and the controller in one process, as fast as possible (the reference run).
#[derive(Debug, Args)]
#[command(after_help = "Examples:\n  \
    hil sim --law fl --out fl.csv --plot fl.png\n  \
    hil sim --law dlqr --control-rate 250 --json\n  \
    hil sim --law lqr --reference waypoints.csv --config heavy.toml\n  \
    hil sim --law fl --mcap fl.mcap                # for Foxglove, PlotJuggler, any MCAP reader")]
pub struct SimArgs {
    #[command(flatten)]
    pub flight: FlightArgs,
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
