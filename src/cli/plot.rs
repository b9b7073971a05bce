//! `hil plot`.

use std::path::PathBuf;

use crate::runlog;
use clap::Args;

use super::{Failure, input, runtime};

/// Draw the paper's figures (x, y, z against the reference; φ, θ, ψ; the path; the rotor
/// speeds) from a run log.
#[derive(Debug, Args)]
#[command(after_help = "Example:\n  hil sim --law fl --out fl.csv && hil plot fl.csv --out fl.png")]
pub struct PlotArgs {
    /// A run log written by `hil sim --out` (or by the plant process).
    #[arg(value_name = "RUN.csv")]
    pub log: PathBuf,
    /// The PNG to write.
    #[arg(long, value_parser = super::output_file, value_name = "FILE.png")]
    pub out: PathBuf,
    /// Title over the figure (default: the log's file name).
    #[arg(long)]
    pub title: Option<String>,
}

pub fn run(args: PlotArgs) -> Result<(), Failure> {
    let rows = runlog::read_file(&args.log).map_err(input)?;
    let title = args.title.unwrap_or_else(|| args.log.display().to_string());
    crate::plot::plot_run(&rows, &title, &args.out).map_err(runtime)
}
