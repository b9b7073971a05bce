//! Subcommands, and how a failure becomes a message and an exit code.

mod bench;
mod bridge;
mod clean;
mod contract;
pub mod controller;
mod controller_cmd;
mod exe;
mod failure;
mod flight_args;
mod fmu;
mod fmu_args;
mod fmu_controller;
mod gains;
mod logging;
pub mod model_controller;
mod model_plant;
mod paths;
mod plant;
mod plot;
mod process;
mod process_args;
mod report;
mod run;
mod sim;
mod soak;
mod stdout;
mod sweep;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

use failure::Failure;
pub use logging::init_logging;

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
    Fmu(fmu::FmuCommandArgs),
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

/// Runs the subcommand `cli` names.
pub fn run(cli: Cli) -> Result<(), Failure> {
    match cli.command {
        Command::Sim(args) => sim::run(args),
        Command::Sweep(args) => sweep::run(args),
        Command::Run(args) => run::run(args),
        Command::Bench(args) => bench::run(args),
        Command::Bridge(args) => {
            process::run("bridge", &args.events.clone(), || bridge::run_bridge(args))
        }
        Command::Vehicle(args) => process::run("vehicle", &args.events.clone(), || {
            bridge::run_vehicle(args)
        }),
        Command::Plant(args) => process::run("plant", &args.events.clone(), || {
            match args.fmu.fmu.clone() {
                Some(fmu) => model_plant::run(&args, &fmu),
                None => plant::run(args),
            }
        }),
        Command::Controller(args) => {
            process::run("controller", &args.process.events.clone(), || {
                if args.fmu.fmu.is_some() {
                    fmu_controller::run(args)
                } else {
                    controller::run(args)
                }
            })
        }
        Command::Gains(args) => gains::run(args),
        Command::Plot(args) => plot::run(args),
        Command::Soak(args) => soak::run(args),
        Command::Clean(args) => clean::run(args),
        Command::Contract(args) => contract::run(args),
        Command::Fmu(args) => fmu::run(args),
    }
}
