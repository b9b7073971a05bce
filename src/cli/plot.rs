//! `hil plot`.

use std::path::PathBuf;

use crate::runlog;
use clap::Args;

use super::failure::{Failure, input, runtime};

/// Draw the paper's figures (x, y, z against the reference; φ, θ, ψ; the path; the rotor
/// speeds) from a run log.
#[derive(Debug, Args)]
#[command(after_help = "Examples:\n  \
    hil sim --law fl --out fl.csv && hil plot fl.csv --out fl.png\n  \
    hil run --mcap run.mcap && hil plot run.mcap --out run.png")]
pub struct PlotArgs {
    /// A run log written by `hil sim --out` (or by the plant process), or a recording written
    /// by `--mcap` (told apart by the MCAP magic at its start; one cut short by a kill gives the
    /// steps of its whole chunks).
    #[arg(value_name = "RUN.csv|RUN.mcap")]
    pub log: PathBuf,
    /// The PNG to write.
    #[arg(long, value_parser = super::paths::output_file, value_name = "FILE.png")]
    pub out: PathBuf,
    /// Title over the figure (default: the log's file name).
    #[arg(long)]
    pub title: Option<String>,
}

pub fn run(args: PlotArgs) -> Result<(), Failure> {
    let rows = if is_mcap_file(&args.log) {
        let (rows, cut) = hil_record::mcap_log::read_rows(&args.log).map_err(input)?;
        if let Some(why) = cut {
            tracing::warn!("{}: {why}", args.log.display());
        }
        rows
    } else {
        runlog::read_file(&args.log).map_err(input)?
    };
    let title = args.title.unwrap_or_else(|| args.log.display().to_string());
    crate::plot::plot_run(&rows, &title, &args.out).map_err(runtime)
}

/// Whether `path` starts with the MCAP magic (a file that cannot be read is left to the CSV
/// reader, which names the error).
fn is_mcap_file(path: &std::path::Path) -> bool {
    use std::io::Read;
    let mut head = [0u8; 8];
    std::fs::File::open(path)
        .and_then(|mut f| f.read_exact(&mut head))
        .is_ok_and(|()| hil_record::mcap_log::is_mcap(&head))
}
