//! Subcommands, and how a failure becomes a message and an exit code.

mod bench;
mod bridge;
mod clean;
mod contract;
pub mod controller;
mod controller_cmd;
mod exe;
mod flight_args;
mod gains;
mod plant;
mod plot;
mod process_args;
mod report;
mod run;
mod sim;
mod soak;
mod stdout;
mod sweep;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Zero-copy shared-memory HIL and real-time simulation of a quadrotor (Belkheiri et al.).
#[derive(Debug, Parser)]
#[command(name = "hil", version, propagate_version = true)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    Sim(sim::SimArgs),
    Sweep(sweep::SweepArgs),
    Run(run::RunCmdArgs),
    Bench(bench::BenchArgs),
    Bridge(bridge::BridgeArgs),
    Vehicle(bridge::VehicleArgs),
    Plant(plant::PlantArgs),
    Controller(controller::ControllerArgs),
    Gains(gains::GainsArgs),
    Plot(plot::PlotArgs),
    Soak(soak::SoakArgs),
    Clean(clean::CleanArgs),
    Contract(contract::ContractArgs),
}

/// The `hil` binary: parses its arguments, sets up the human log, runs the subcommand.
pub fn main() -> ExitCode {
    let args = Cli::parse();
    init_logging();
    match run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(failure) => failure.report(),
    }
}

/// The human log on stderr (`RUST_LOG`, default `info`, Zenoh's `warn`), colored on a terminal
/// only.
pub fn init_logging() {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                // Zenoh's own `info` lines (sessions opened and closed) are not ours to show.
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,zenoh=warn")),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
}

/// A process node's error: a service a peer made against the contract is bad input (exit 2);
/// anything else a failure while running.
fn node_failure<E>(e: E) -> Failure
where
    E: std::error::Error + Send + Sync + 'static + hil_link::ipc::ContractBreach,
{
    if e.breaks_contract() {
        input(e)
    } else {
        runtime(e)
    }
}

pub fn run(cli: Cli) -> Result<(), Failure> {
    match cli.command {
        Command::Sim(args) => sim::run(args),
        Command::Sweep(args) => sweep::run(args),
        Command::Run(args) => run::run(args),
        Command::Bench(args) => bench::run(args),
        Command::Bridge(args) => {
            process("bridge", &args.events.clone(), || bridge::run_bridge(args))
        }
        Command::Vehicle(args) => process("vehicle", &args.events.clone(), || {
            bridge::run_vehicle(args)
        }),
        Command::Plant(args) => process("plant", &args.events.clone(), || plant::run(args)),
        Command::Controller(args) => process("controller", &args.process.events.clone(), || {
            controller::run(args)
        }),
        Command::Gains(args) => gains::run(args),
        Command::Plot(args) => plot::run(args),
        Command::Soak(args) => soak::run(args),
        Command::Clean(args) => clean::run(args),
        Command::Contract(args) => contract::run(args),
    }
}

/// Runs a process of the rig with its events output open, and ends that output with a record
/// of how the run ended (or the error it failed with), for whoever supervises it.
pub(crate) fn process(
    role: &'static str,
    events: &process_args::EventsArgs,
    run: impl FnOnce() -> Result<String, Failure>,
) -> Result<(), Failure> {
    events.open(role)?;
    match run() {
        Ok(how) => {
            hil_record::events::record_end(&how, None);
            Ok(())
        }
        Err(f) => {
            hil_record::events::record_end(f.how(), Some(f.message()));
            Err(f)
        }
    }
}

/// A failed command: bad input (exit 2, like a usage error) or a failure while running (exit 1),
/// or a run that ended early for a reason of its own (exit 1, its `ended` record says `how`).
#[derive(Debug)]
pub enum Failure {
    Input(anyhow::Error),
    Runtime(anyhow::Error),
    Ended { how: String, error: anyhow::Error },
}

impl Failure {
    /// The message `report` prints, without `error: `.
    pub fn message(&self) -> String {
        match self {
            Failure::Input(e) | Failure::Runtime(e) | Failure::Ended { error: e, .. } => chain(e),
        }
    }

    /// How the run ended, for its `ended` record.
    pub fn how(&self) -> &str {
        match self {
            Failure::Ended { how, .. } => how,
            _ => "error",
        }
    }

    pub fn report(self) -> ExitCode {
        let (err, code) = match self {
            Failure::Input(e) => (e, 2),
            Failure::Runtime(e) | Failure::Ended { error: e, .. } => (e, 1),
        };
        eprintln!("error: {}", chain(&err));
        ExitCode::from(code)
    }
}

/// The error and its causes, `: `-joined like anyhow's `{:#}`, less each cause that the text so
/// far already ends with (an error whose message quotes its source, as `"{what}: {source}"`).
fn chain(err: &anyhow::Error) -> String {
    let mut text = err.to_string();
    for cause in err.chain().skip(1) {
        let cause = cause.to_string();
        if !text.ends_with(&cause) {
            text.push_str(": ");
            text.push_str(&cause);
        }
    }
    text
}

/// A value parser of a file the command writes: refused at once, rather than after the run,
/// when its folder does not exist or it is a folder.
pub fn output_file(s: &str) -> Result<std::path::PathBuf, String> {
    let path = std::path::PathBuf::from(s);
    if s.is_empty() {
        return Err("an empty path".into());
    }
    if path.is_dir() {
        return Err(format!("`{s}` is a folder, not a file"));
    }
    match path.parent() {
        Some(dir) if !dir.as_os_str().is_empty() && !dir.is_dir() => Err(format!(
            "the folder `{}` of `{s}` does not exist",
            dir.display()
        )),
        _ => Ok(path),
    }
}

/// A value parser of a folder the command writes into (and creates if need be): not a file.
pub fn output_dir(s: &str) -> Result<std::path::PathBuf, String> {
    let path = std::path::PathBuf::from(s);
    if s.is_empty() {
        Err("an empty path".into())
    } else if path.exists() && !path.is_dir() {
        Err(format!("`{s}` is a file, not a folder"))
    } else {
        Ok(path)
    }
}

/// A value parser of a folder that must exist.
pub fn existing_dir(s: &str) -> Result<std::path::PathBuf, String> {
    let path = std::path::PathBuf::from(s);
    if path.is_dir() {
        Ok(path)
    } else if s.is_empty() {
        Err("an empty path".into())
    } else if path.exists() {
        Err(format!("`{s}` is a file, not a folder"))
    } else {
        Err(format!("the folder `{s}` does not exist"))
    }
}

/// Marks an error as bad input.
pub fn input(e: impl Into<anyhow::Error>) -> Failure {
    Failure::Input(e.into())
}

/// Marks an error as a failure while running.
pub fn runtime(e: impl Into<anyhow::Error>) -> Failure {
    Failure::Runtime(e.into())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cause_already_quoted_is_not_repeated() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "gone");
        #[derive(Debug, thiserror::Error)]
        #[error("cannot read x: {source}")]
        struct Quoting {
            source: std::io::Error,
        }
        let err = anyhow::Error::new(Quoting { source: io }).context("--config x");
        assert_eq!(chain(&err), "--config x: cannot read x: gone");
    }
}
