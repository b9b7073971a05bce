//! `hil controller`: the controller process.

use std::path::PathBuf;
use std::time::Duration;

use clap::Args;
use hil_common::log_writer::LogOptions;
use hil_common::shutdown::Shutdown;
use hil_controller::node::{self, ControllerNodeOptions, default_state_timeout};

use super::flight_args::FlightArgs;
use super::process_args::{EventsArgs, RecordArgs, RtArgs, RunArgs, recording_meta, seconds};
use super::report::{controller_json, loop_table};
use super::{Failure, input, runtime};

/// Run the controller process: the law answering every State of the plant with a
/// RotorCommand over iceoryx2 shared memory.
#[derive(Debug, Args)]
#[command(after_help = "Examples (two shells, the same options):\n  \
    hil plant --sync lockstep --out run.csv      # shell 1\n  \
    hil controller --sync lockstep               # shell 2\n  \
    hil controller --law fl --sync triggered --wait spin --cpu 1 --json\n  \
    hil controller --sync lockstep --out seen.csv   # what the controller saw and sent\n  \
    hil controller --mcap seen.mcap --foxglove 127.0.0.1:8766")]
pub struct ControllerArgs {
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
    /// No fresh State for this long (s): the plant is lost (counted, an event); a State older
    /// than this is stale (counted, not answered). A State that only misses a tick is late and
    /// counted. Default: 0.1 (or 3 control periods, if longer).
    #[arg(long, value_name = "S", value_parser = seconds, allow_hyphen_values = true)]
    pub state_timeout: Option<f64>,
    /// Write the controller's run log here: per answered State, the state as received, the
    /// reference, and the thrust/moments and rotor speeds commanded (the CSV of `hil sim`).
    #[arg(long, value_parser = super::output_file, value_name = "FILE.csv")]
    pub out: Option<PathBuf>,
    /// Keep every Nth answered State in the log.
    #[arg(long, default_value_t = 1, value_name = "N", value_parser = clap::value_parser!(u64).range(1..), allow_hyphen_values = true)]
    pub decimate: u64,
    /// Print only the figures, as one JSON object.
    #[arg(long)]
    pub json: bool,
}

pub fn options(
    args: &ControllerArgs,
) -> Result<(hil_controller::Controller, ControllerNodeOptions), Failure> {
    let flight = args.flight.flight()?;
    let controller = flight.controller().map_err(input)?;
    let meta = recording_meta(
        "controller",
        &flight.law.to_string(),
        &flight,
        args.run.pace.sync_name(),
    );
    let wait = args.run.pace.wait.into();
    let state_timeout = match args.state_timeout {
        Some(s) => Duration::from_secs_f64(s),
        None => default_state_timeout(&flight.timing),
    };
    let opts = ControllerNodeOptions {
        topics: args.run.topics(),
        ipc: args.run.ipc(),
        transport: args.run.transport(),
        sync: args.run.pace.sync.into(),
        wait,
        rt: args.rt.request(
            wait,
            args.run.pace.sync != super::process_args::SyncArg::Lockstep,
        ),
        timing: flight.timing,
        state_timeout,
        peer_timeout: args.run.pace.peer_timeout(),
        export_histograms: args.run.pace.histograms,
        log: args.out.clone().map(|path| LogOptions {
            path,
            decimate: args.decimate,
        }),
        recording: args.record.open("controller", args.decimate, &meta)?,
    };
    Ok((controller, opts))
}

/// Runs the controller; how its run ended.
pub fn run(args: ControllerArgs) -> Result<String, Failure> {
    let (controller, opts) = options(&args)?;
    opts.ipc.config().map_err(input)?;
    let shutdown = Shutdown::on_signals().map_err(runtime)?;
    let report = node::run(&controller, &opts, &shutdown).map_err(runtime)?;
    if args.json {
        let v = controller_json(controller.kind().name(), &report);
        super::stdout::json(&v)?;
    } else {
        super::stdout::print(&loop_table(&[("controller", &report.process)]))?;
    }
    Ok(report.process.ended)
}
