//! `hil controller`: the controller process, flying one of the paper's laws; and
//! [`controller_main`], the same process around a user's own [`Controller`].

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::{Args, CommandFactory, FromArgMatches, Parser};
use hil_controller::Controller;
use hil_controller::node::{self, ControllerNodeOptions, default_state_timeout};
use hil_loop::shutdown::Shutdown;
use hil_record::log_writer::LogOptions;

use super::failure::{Failure, input, runtime};
use super::flight_args::{CourseArgs, LawArg};
use super::process_args::{EventsArgs, RecordArgs, RtArgs, RunArgs, recording_meta, seconds};
use super::report::{controller_json, loop_table};
use crate::sim::Course;

/// Run the controller process: the law answering every State of the plant with a
/// RotorCommand over iceoryx2 shared memory.
#[derive(Debug, Args)]
#[command(after_help = "Examples (two shells, the same options):\n  \
    hil plant --sync lockstep --out run.csv      # shell 1\n  \
    hil controller --sync lockstep               # shell 2\n  \
    hil controller --law fl --sync triggered --wait spin --cpu 1 --json\n  \
    hil controller --sync lockstep --out seen.csv   # what the controller saw and sent\n  \
    hil controller --mcap seen.mcap --foxglove 127.0.0.1:8766\n  \
    hil controller --fmu lqr.fmu --sync lockstep     # a controller FMU flying a model (docs/fmu.md)\n\
    Two hosts (a build with --features zenoh; docs/two-hosts.md):\n  \
    hil plant --transport zenoh --zenoh-listen tcp/0.0.0.0:7447 --sync free          # host A\n  \
    hil controller --transport zenoh --zenoh-connect tcp/10.0.0.1:7447 --sync free  # host B")]
pub struct ControllerArgs {
    /// Control law (not with --fmu).
    #[arg(long, value_enum, default_value = "lqr")]
    pub law: LawArg,
    #[command(flatten)]
    pub process: ControllerProcessArgs,
    /// A controller exported as an FMU, flying a model's run (`hil run --fmu`): its inputs are
    /// the plant's outputs of the same names, its outputs the plant's inputs (docs/fmu.md).
    #[command(flatten)]
    pub fmu: super::fmu_args::FmuArgs,
    /// With --fmu: the run's signal names.
    #[command(flatten)]
    pub names: super::fmu_args::ModelNamesArgs,
}

/// Every option of a controller process but the law: `hil controller`'s, and those of a user's
/// own controller program built on [`controller_main`].
#[derive(Debug, Args)]
pub struct ControllerProcessArgs {
    #[command(flatten)]
    pub course: CourseArgs,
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
    #[arg(long, value_parser = super::paths::output_file, value_name = "FILE.csv")]
    pub out: Option<PathBuf>,
    /// Keep every Nth answered State in the log.
    #[arg(long, default_value_t = 1, value_name = "N", value_parser = clap::value_parser!(u64).range(1..), allow_hyphen_values = true)]
    pub decimate: u64,
    /// Print only the figures, as one JSON object.
    #[arg(long, env = "HIL_JSON", value_parser = clap::builder::FalseyValueParser::new())]
    pub json: bool,
}

impl ControllerProcessArgs {
    /// The node's options for the course `course` flown by the controller named `law`; the
    /// recording is opened here, so a path that cannot be written is refused before the flight.
    pub fn options(&self, course: &Course, law: &str) -> Result<ControllerNodeOptions, Failure> {
        let meta = recording_meta(
            "controller",
            law,
            &course.reference,
            &course.timing,
            self.run.pace.sync_name(),
        );
        let wait = self.run.pace.wait.into();
        let state_timeout = match self.state_timeout {
            Some(s) => Duration::from_secs_f64(s),
            None => default_state_timeout(&course.timing),
        };
        let rt = self.rt.request(
            wait,
            self.run.pace.sync != super::process_args::SyncArg::Lockstep,
        );
        let log = self.out.clone().map(|path| LogOptions {
            path,
            decimate: self.decimate,
        });
        let recording = self.record.open("controller", self.decimate, &meta)?;
        Ok(ControllerNodeOptions {
            node: self.run.node(rt, log, recording)?,
            timing: course.timing,
            state_timeout,
        })
    }

    /// Runs `ctl` as the controller process; how its run ended.
    pub fn run<C: Controller>(&self, course: &Course, ctl: &mut C) -> Result<String, Failure> {
        let opts = self.options(course, ctl.name())?;
        opts.node.ipc.config().map_err(input)?;
        let shutdown = Shutdown::on_signals().map_err(runtime)?;
        let report = node::run(ctl, &opts, &shutdown).map_err(super::failure::node_failure)?;
        if self.json {
            let v = controller_json(ctl.name(), &report);
            super::stdout::json(&v)?;
        } else {
            super::stdout::print(&loop_table(&[("controller", &report.process)]))?;
        }
        Ok(report.process.ended)
    }
}

/// Runs the controller; how its run ended.
pub fn run(args: ControllerArgs) -> Result<String, Failure> {
    let course = args.process.course.course()?;
    let flight = crate::sim::Flight {
        law: args.law.into(),
        reference: course.reference.clone(),
        timing: course.timing,
        config: course.config.clone(),
    };
    let mut controller = flight.controller().map_err(input)?;
    args.process.run(&course, &mut controller)
}

/// The command line of a user's controller program: [`ControllerProcessArgs`].
#[derive(Debug, Parser)]
struct UserControllerCli {
    #[command(flatten)]
    process: ControllerProcessArgs,
}

/// The `main` of a user's own controller program: parses the options of `hil controller` (but
/// `--law`), each also from its environment variable (`HIL_RUN_ID`, `HIL_SYNC`, ...: what
/// `hil run --controller-cmd` passes, see docs/contract.md), builds the controller with `make`
/// from the course (reference, timing, configuration) and runs it as the controller process,
/// with its events, report and exit codes (2 for bad input, from `make` too).
///
/// ```no_run
/// use hil_controller::{Command, Controller};
/// use hil_plant::{RotorSpeeds, State};
///
/// struct Hover(f64);
/// impl Controller for Hover {
///     fn name(&self) -> &str { "hover" }
///     fn step(&mut self, _t: f64, _x: &State, _w: &RotorSpeeds) -> Command {
///         Command::rotor_speeds([self.0; 4])
///     }
/// }
///
/// fn main() -> std::process::ExitCode {
///     hil::controller_main("hover", |course| Ok(Hover(course.config.params.hover_rotor_speed())))
/// }
/// ```
pub fn controller_main<C, F>(program: &'static str, make: F) -> ExitCode
where
    C: Controller,
    F: FnOnce(&Course) -> anyhow::Result<C>,
{
    let cli: UserControllerCli = user_cli(
        program,
        format!(
            "{program}: a controller process of the hil rig, with the options of `hil controller`"
        ),
    );
    super::logging::init_logging();
    let args = cli.process;
    let outcome = super::process::run("controller", &args.events.clone(), || {
        let course = args.course.course()?;
        let mut ctl = make(&course).map_err(input)?;
        args.run(&course, &mut ctl)
    });
    match outcome {
        Ok(()) => ExitCode::SUCCESS,
        Err(failure) => failure.report(),
    }
}

/// The command line of a user's controller program (`controller_main`, `model_controller_main`):
/// `T`'s options under the program's own name and `about`; a bad one exits 2 with clap's message.
pub(super) fn user_cli<T: CommandFactory + FromArgMatches>(
    program: &'static str,
    about: String,
) -> T {
    let command = T::command()
        .name(program)
        .bin_name(program)
        .version(None::<&str>)
        .about(about);
    match command
        .try_get_matches()
        .and_then(|m| T::from_arg_matches(&m))
    {
        Ok(cli) => cli,
        Err(e) => e.exit(),
    }
}
