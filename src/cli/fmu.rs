//! `hil fmu`: our quadrotor as an FMU for other tools.

use std::io::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, anyhow};
use clap::{Args, Subcommand, ValueEnum};
use hil_quadrotor_fmu::description::{self, DEFAULT_STEP_S, MODEL_IDENTIFIER, START_VALUES};

use super::failure::{Failure, input, runtime};

/// Our quadrotor as an FMU (docs/fmu.md).
#[derive(Debug, Args)]
#[command(after_help = "Examples:\n  \
    hil fmu export --out quadrotor.fmu                     # FMI 3.0 Co-Simulation\n  \
    hil fmu export --out quadrotor2.fmu --fmi-version 2")]
pub struct FmuCommandArgs {
    #[command(subcommand)]
    command: FmuCommand,
}

#[derive(Debug, Subcommand)]
enum FmuCommand {
    Export(ExportArgs),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum FmiVersionArg {
    #[value(name = "3")]
    V3,
    #[value(name = "2")]
    V2,
}

/// Write our quadrotor as an FMI 3.0 (or 2.0) Co-Simulation FMU: the rig's plant, its parameters (Table I,
/// the motor lag, the start pose) as FMI parameters, the rotor speeds w1..w4 as inputs, the state
/// (named as the run log's columns) and the specific force as outputs.
#[derive(Debug, Args)]
#[command(after_help = "Examples:\n  \
    hil fmu export --out quadrotor.fmu\n  \
    hil fmu export --out quadrotor2.fmu --fmi-version 2   # for a tool that imports FMI 2.0 only\n  \
    hil fmu export --out heavy.fmu --config heavy.toml   # its [plant] values as the start values")]
struct ExportArgs {
    /// The FMU to write.
    #[arg(long, value_parser = super::paths::output_file, value_name = "FILE.fmu")]
    out: PathBuf,
    /// The FMI version of the FMU.
    #[arg(long, value_enum, default_value = "3")]
    fmi_version: FmiVersionArg,
    /// TOML file whose plant parameters become the FMU's start values.
    #[arg(long, value_name = "FILE.toml")]
    config: Option<PathBuf>,
    /// The FMU's library, built by `cargo build -p hil-quadrotor-fmu-library`; default: the one beside
    /// this `hil`.
    #[arg(long, value_name = "FILE.so")]
    library: Option<PathBuf>,
}

pub fn run(args: FmuCommandArgs) -> Result<(), Failure> {
    match args.command {
        FmuCommand::Export(a) => export(&a),
    }
}

const LIBRARY: &str = "libquadrotor_fmu.so";

fn export(a: &ExportArgs) -> Result<(), Failure> {
    let config = crate::config::Config::load(a.config.as_deref()).map_err(input)?;
    let library = match &a.library {
        Some(l) => l.clone(),
        None => std::env::current_exe()
            .ok()
            .and_then(|e| e.parent().map(|d| d.join(LIBRARY)))
            .filter(|l| l.is_file())
            .ok_or_else(|| {
                input(anyhow!(
                    "no {LIBRARY} beside this hil: build it (`cargo build --release -p \
                     hil-quadrotor-fmu-library`, or the workspace) or give --library"
                ))
            })?,
    };
    let so = std::fs::read(&library)
        .with_context(|| format!("--library {}", library.display()))
        .map_err(input)?;
    let tool = format!("hil {}", env!("CARGO_PKG_VERSION"));
    let (p, start) = (&config.params, [0.0; 4]);
    let (xml, platform, version) = match a.fmi_version {
        FmiVersionArg::V3 => (
            description::fmi3(p, start, DEFAULT_STEP_S, &tool),
            "x86_64-linux",
            "3.0",
        ),
        FmiVersionArg::V2 => (
            description::fmi2(p, start, DEFAULT_STEP_S, &tool),
            "linux64",
            "2.0",
        ),
    };
    let starts = description::start_values(p, start);
    write_fmu(
        &a.out,
        &[
            ("modelDescription.xml", xml.as_bytes()),
            (
                &format!("binaries/{platform}/{MODEL_IDENTIFIER}.so"),
                so.as_slice(),
            ),
            (&format!("resources/{START_VALUES}"), starts.as_bytes()),
        ],
    )
    .with_context(|| format!("--out {}", a.out.display()))
    .map_err(runtime)?;
    super::stdout::println(&format!(
        "hil fmu export: {} (FMI {version} Co-Simulation, step {DEFAULT_STEP_S} s)",
        a.out.display()
    ))
}

fn write_fmu(path: &Path, files: &[(&str, &[u8])]) -> anyhow::Result<()> {
    let mut zip = zip::ZipWriter::new(std::fs::File::create(path)?);
    let options = zip::write::SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Deflated)
        .unix_permissions(0o644);
    for (name, bytes) in files {
        zip.start_file(*name, options)?;
        zip.write_all(bytes)?;
    }
    zip.finish()?;
    Ok(())
}
