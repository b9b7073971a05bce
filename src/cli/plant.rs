//! `hil plant`: the plant process.

use std::path::PathBuf;
use std::time::Duration;

use clap::{Args, ValueEnum};
use hil_loop::shutdown::Shutdown;
use hil_loop::sync::SyncMode;
use hil_plant::node::{self, FailsafeMode, LogOptions, PlantNodeOptions};

use super::failure::{Failure, input, runtime};
use super::flight_args::FlightArgs;
use super::process_args::{EventsArgs, RecordArgs, RtArgs, RunArgs, recording_meta, seconds};
use super::report::{loop_table, plant_json};
use super::sim::summary_table_titled;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum FailsafeArg {
    /// Keep the last command.
    Hold,
    /// Stop the rotors.
    Zero,
}

/// Run the plant process: the quadrotor in a fixed-rate loop, publishing State and taking
/// RotorCommand over iceoryx2 shared memory.
#[derive(Debug, Args)]
#[command(after_help = "Examples (two shells, the same options):\n  \
    hil plant --sync lockstep --out run.csv      # shell 1\n  \
    hil controller --sync lockstep               # shell 2\n  \
    hil plant --law fl --cpu 0 --cmd-timeout 0.005 --failsafe zero --json\n  \
    hil plant --mcap flight.mcap --foxglove      # record for Foxglove and PlotJuggler, and serve it live\n  \
    hil plant --fmu pendulum.fmu --sync lockstep --out p.csv   # a model of your own (docs/fmu.md)\n\
    Two hosts (a build with --features zenoh; docs/two-hosts.md):\n  \
    hil plant --transport zenoh --zenoh-listen tcp/0.0.0.0:7447 --sync free          # host A\n  \
    hil controller --transport zenoh --zenoh-connect tcp/10.0.0.1:7447 --sync free  # host B")]
pub struct PlantArgs {
    #[command(flatten)]
    pub flight: FlightArgs,
    #[command(flatten)]
    pub run: RunArgs,
    #[command(flatten)]
    pub rt: RtArgs,
    #[command(flatten)]
    pub events: EventsArgs,
    #[command(flatten)]
    pub record: RecordArgs,
    /// Lockstep: pace the steps at the plant rate instead of flat out.
    #[arg(long)]
    pub realtime: bool,
    /// No fresh RotorCommand for this long (s): the controller is lost, failsafe (free,
    /// triggered), or an error (lockstep). A command that only misses a tick is late, held and
    /// counted. Default: 0.1 (or 3 control periods, if longer); 2 s in lockstep.
    #[arg(long, value_name = "S", value_parser = seconds, allow_hyphen_values = true)]
    pub cmd_timeout: Option<f64>,
    /// What the rotors do in failsafe.
    #[arg(long, value_enum, default_value = "hold")]
    pub failsafe: FailsafeArg,
    /// Write the run log (the CSV of `hil sim`) here.
    #[arg(long, value_parser = super::paths::output_file, value_name = "FILE.csv")]
    pub out: Option<PathBuf>,
    /// Keep every Nth plant step in the log.
    #[arg(long, default_value_t = 1, value_name = "N", value_parser = clap::value_parser!(u64).range(1..), allow_hyphen_values = true)]
    pub decimate: u64,
    /// Print only the summary, as one JSON object.
    #[arg(long)]
    pub json: bool,
    /// A model of the user's (an FMU) in the quadrotor's place, publishing its outputs and
    /// taking its inputs as Signals (docs/fmu.md).
    #[command(flatten)]
    pub fmu: super::fmu_args::FmuArgs,
}

/// The lockstep command timeout when none is given: long enough for a scheduler hiccup on a
/// shared machine, short enough to notice a dead controller.
const LOCKSTEP_CMD_TIMEOUT: Duration = Duration::from_secs(2);

pub fn options(args: &PlantArgs) -> Result<PlantNodeOptions, Failure> {
    let flight = args.flight.flight()?;
    let sync: SyncMode = args.run.pace.sync.into();
    let cmd_timeout = match args.cmd_timeout {
        Some(s) => Duration::from_secs_f64(s),
        None if sync == SyncMode::Lockstep => LOCKSTEP_CMD_TIMEOUT,
        None => hil_loop::sync::default_lost_timeout(flight.timing.control_period_ns()),
    };
    let wait = args.run.pace.wait.into();
    let meta = recording_meta(
        "plant",
        &flight.law.to_string(),
        &flight.reference,
        &flight.timing,
        args.run.pace.sync_name(),
    );
    let recording = args.record.open("plant", args.decimate, &meta)?;
    let log = args.out.clone().map(|path| LogOptions {
        path,
        decimate: args.decimate,
    });
    let rt = args
        .rt
        .request(wait, sync != SyncMode::Lockstep || args.realtime);
    Ok(PlantNodeOptions {
        node: args.run.node(rt, log, recording)?,
        realtime: args.realtime,
        // The real-time rigs have a floor (a motors-off failsafe is a fall to it, not a fall
        // without end); lockstep is the reproduction of `hil sim`, in the paper's free space.
        body: flight.body(sync != SyncMode::Lockstep),
        cmd_timeout,
        failsafe: match args.failsafe {
            FailsafeArg::Hold => FailsafeMode::Hold,
            FailsafeArg::Zero => FailsafeMode::Zero,
        },
    })
}

/// Runs the plant; how its run ended.
pub fn run(args: PlantArgs) -> Result<String, Failure> {
    let opts = options(&args)?;
    opts.node.ipc.config().map_err(input)?;
    let shutdown = Shutdown::on_signals().map_err(runtime)?;
    let report = node::run(&opts, &shutdown).map_err(super::failure::node_failure)?;
    if args.json {
        super::stdout::json(&plant_json(&report))?;
    } else {
        super::stdout::print(&format!(
            "{}{}",
            summary_table_titled("hil plant", &report.summary),
            loop_table(&[("plant", &report.process)])
        ))?;
    }
    Ok(report.process.ended)
}
