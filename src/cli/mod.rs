//! Subcommands, and how a failure becomes a message and an exit code.

mod bench;
mod bridge;
mod controller;
mod flight_args;
mod gains;
mod plant;
mod plot;
mod process_args;
mod report;
mod run;
mod sim;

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
    Run(run::RunCmdArgs),
    Bench(bench::BenchArgs),
    Bridge(bridge::BridgeArgs),
    Vehicle(bridge::VehicleArgs),
    Plant(plant::PlantArgs),
    Controller(controller::ControllerArgs),
    Gains(gains::GainsArgs),
    Plot(plot::PlotArgs),
}

pub fn run(cli: Cli) -> Result<(), Failure> {
    match cli.command {
        Command::Sim(args) => sim::run(args),
        Command::Run(args) => run::run(args),
        Command::Bench(args) => bench::run(args),
        Command::Bridge(args) => bridge::run_bridge(args),
        Command::Vehicle(args) => bridge::run_vehicle(args),
        Command::Plant(args) => plant::run(args),
        Command::Controller(args) => controller::run(args),
        Command::Gains(args) => gains::run(args),
        Command::Plot(args) => plot::run(args),
    }
}

/// A failed command: bad input (exit 2, like a usage error) or a failure while running (exit 1).
#[derive(Debug)]
pub enum Failure {
    Input(anyhow::Error),
    Runtime(anyhow::Error),
}

impl Failure {
    pub fn report(self) -> ExitCode {
        let (err, code) = match self {
            Failure::Input(e) => (e, 2),
            Failure::Runtime(e) => (e, 1),
        };
        eprintln!("error: {err:#}");
        ExitCode::from(code)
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
