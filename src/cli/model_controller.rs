//! [`model_controller_main`]: a user's own controller of any model, as a controller process
//! with the options of `hil controller` and the run's signal names.

use std::process::ExitCode;

use anyhow::anyhow;
use clap::Parser;
use hil_controller::ModelController;
use hil_controller::model_node::{self, ModelControllerOptions};
use hil_controller::node::default_state_timeout;
use hil_link::signals::SignalNames;
use hil_loop::shutdown::Shutdown;

use super::controller::{ControllerProcessArgs, user_cli};
use super::failure::{Failure, input, runtime};
use super::fmu_args::ModelNamesArgs;
use super::report::{controller_json, loop_table};
use crate::sim::Course;

#[derive(Debug, Parser)]
struct UserModelControllerCli {
    #[command(flatten)]
    process: ControllerProcessArgs,
    #[command(flatten)]
    names: ModelNamesArgs,
}

/// Runs `ctl`, a controller of the model named `names`, as the controller process.
pub fn run<C: ModelController>(
    args: &ControllerProcessArgs,
    course: &Course,
    names: SignalNames,
    ctl: &mut C,
) -> Result<String, Failure> {
    if args.out.is_some() || args.record.mcap.is_some() || args.record.foxglove.is_some() {
        return Err(input(anyhow!(
            "a model's controller keeps no log or recording of its own yet: the plant's --out \
             has every step's outputs and inputs (docs/fmu.md)"
        )));
    }
    let base = args.options(course, ctl.name())?;
    let opts = ModelControllerOptions {
        node: base.node,
        timing: course.timing,
        state_timeout: args
            .state_timeout
            .map(std::time::Duration::from_secs_f64)
            .unwrap_or_else(|| default_state_timeout(&course.timing)),
        names,
    };
    opts.node.ipc.config().map_err(input)?;
    let shutdown = Shutdown::on_signals().map_err(runtime)?;
    let report = model_node::run(ctl, &opts, &shutdown).map_err(super::failure::node_failure)?;
    if args.json {
        super::stdout::json(&controller_json(ctl.name(), &report))?;
    } else {
        super::stdout::print(&loop_table(&[("controller", &report.process)]))?;
    }
    Ok(report.process.ended)
}

/// The `main` of a user's own controller of any model: the options of `hil controller` (each
/// also from its environment variable, as `hil run --controller-cmd` passes them) and the
/// run's signal names (`HIL_MODEL_OUTPUTS`, `HIL_MODEL_INPUTS`); `make` builds the controller
/// from the course and the names (where each signal is, by name), and it runs as the
/// controller process with its events, report and exit codes (2 for bad input, from `make`
/// too).
///
/// ```no_run
/// use hil_controller::ModelController;
///
/// struct Hold { k: f64, theta: usize }
/// impl ModelController for Hold {
///     fn name(&self) -> &str { "hold" }
///     fn step(&mut self, _t: f64, y: &[f64], u: &mut [f64]) -> bool {
///         u[0] = -self.k * y[self.theta];
///         false
///     }
/// }
///
/// fn main() -> std::process::ExitCode {
///     hil::model_controller_main("hold", |_course, names| {
///         let theta = names.output("theta").ok_or_else(|| anyhow::anyhow!("no output theta"))?;
///         Ok(Hold { k: 2.0, theta })
///     })
/// }
/// ```
pub fn model_controller_main<C, F>(program: &'static str, make: F) -> ExitCode
where
    C: ModelController,
    F: FnOnce(&Course, &SignalNames) -> anyhow::Result<C>,
{
    let cli: UserModelControllerCli = user_cli(
        program,
        format!(
            "{program}: a controller of a model (docs/fmu.md), with the options of `hil controller`"
        ),
    );
    super::logging::init_logging();
    let args = cli.process;
    let outcome = super::process::run("controller", &args.events.clone(), || {
        let course = args.course.course()?;
        let names = cli.names.names()?;
        let mut ctl = make(&course, &names).map_err(input)?;
        run(&args, &course, names, &mut ctl)
    });
    match outcome {
        Ok(()) => ExitCode::SUCCESS,
        Err(failure) => failure.report(),
    }
}
