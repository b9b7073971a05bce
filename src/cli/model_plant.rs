//! `hil plant --fmu MODEL.fmu`: the plant process of a model of the user's, in the
//! quadrotor's place (docs/fmu.md).

use std::path::Path;
use std::time::Duration;

use anyhow::Context;
use hil_fmu::FmuModel;
use hil_loop::shutdown::Shutdown;
use hil_loop::sync::SyncMode;
use hil_loop::timing::Timing;
use hil_plant::model_node::{self, ModelNodeOptions, ModelReport, ModelSummary};
use hil_plant::node::{FailsafeMode, LogOptions};
use serde_json::{Value, json};

use super::failure::{Failure, input, runtime};
use super::plant::{FailsafeArg, PlantArgs};
use super::report::{figures, loop_table};

/// The lockstep command timeout when none is given (the quadrotor plant's).
const LOCKSTEP_CMD_TIMEOUT: Duration = Duration::from_secs(2);

/// The plant rate, the control rate and the flight's length of a model's run.
pub fn timing(args: &PlantArgs) -> Result<Timing, Failure> {
    let c = &args.flight.course;
    Timing::new(c.plant_rate, c.control_rate, c.duration).map_err(input)
}

/// Triggered is the quadrotor's only so far: refused before any process starts.
pub fn refuse_triggered(sync: SyncMode) -> Result<(), Failure> {
    if sync == SyncMode::Triggered {
        return Err(input(anyhow::anyhow!(
            "--fmu: --sync triggered is not built for a model yet; use lockstep or free \
             (docs/fmu.md)"
        )));
    }
    Ok(())
}

/// Opens the FMU for a plant step of `timing`, its warnings told.
pub fn open(
    args: &super::fmu_args::FmuArgs,
    fmu: &Path,
    timing: &Timing,
) -> Result<FmuModel, Failure> {
    let model = FmuModel::open(fmu, &args.options(timing.dt()))
        .context("--fmu")
        .map_err(input)?;
    for w in model.warnings() {
        tracing::warn!("{}: {w}", fmu.display());
    }
    Ok(model)
}

/// What a controller of `model`'s run is told of its signals: `HIL_MODEL_OUTPUTS` and
/// `HIL_MODEL_INPUTS`, the names comma-separated in message order (docs/contract.md).
pub fn names_env(model: &FmuModel) -> Vec<(&'static str, String)> {
    let names = |v: &[String]| v.join(",");
    vec![
        ("HIL_MODEL_OUTPUTS", names(hil_model::Model::outputs(model))),
        ("HIL_MODEL_INPUTS", names(hil_model::Model::inputs(model))),
    ]
}

/// Runs the plant process of the FMU `fmu`; how its run ended.
pub fn run(args: &PlantArgs, fmu: &Path) -> Result<String, Failure> {
    if args.record.mcap.is_some() || args.record.foxglove.is_some() {
        return Err(input(anyhow::anyhow!(
            "--fmu: --mcap and --foxglove record the quadrotor's channels, not a model's yet; \
             the model's run log is --out (docs/fmu.md)"
        )));
    }
    let timing = timing(args)?;
    let sync: SyncMode = args.run.pace.sync.into();
    refuse_triggered(sync)?;
    let wait = args.run.pace.wait.into();
    let cmd_timeout = match args.cmd_timeout {
        Some(s) => Duration::from_secs_f64(s),
        None if sync == SyncMode::Lockstep => LOCKSTEP_CMD_TIMEOUT,
        None => hil_loop::sync::default_lost_timeout(timing.control_period_ns()),
    };
    let rt = args
        .rt
        .request(wait, sync != SyncMode::Lockstep || args.realtime);
    let opts = ModelNodeOptions {
        node: args.run.node(rt, None, None)?,
        realtime: args.realtime,
        timing,
        cmd_timeout,
        failsafe: match args.failsafe {
            FailsafeArg::Hold => FailsafeMode::Hold,
            FailsafeArg::Zero => FailsafeMode::Zero,
        },
        log: args.out.clone().map(|path| LogOptions {
            path,
            decimate: args.decimate,
        }),
    };
    opts.node.ipc.config().map_err(input)?;
    let mut model = open(&args.fmu, fmu, &timing)?;
    let shutdown = Shutdown::on_signals().map_err(runtime)?;
    let report =
        model_node::run(&mut model, &opts, &shutdown).map_err(super::failure::node_failure)?;
    if args.json {
        super::stdout::json(&model_json(&report))?;
    } else {
        super::stdout::print(&format!(
            "{}{}",
            model_table("hil plant", &report),
            loop_table(&[("plant", &report.process)])
        ))?;
    }
    Ok(report.process.ended)
}

/// `hil plant --fmu --json`: the model's summary and `processes.plant`.
pub fn model_json(r: &ModelReport) -> Value {
    let mut v = serde_json::to_value(&r.summary).unwrap_or_else(|_| json!({}));
    v["log_rows"] = json!(r.log_rows);
    v["processes"] = json!({ "plant": figures(&r.process) });
    v
}

/// The short human-readable summary of a model's flight.
pub fn model_table(command: &str, r: &ModelReport) -> String {
    summary_table(command, &r.summary)
}

/// [`model_table`] from the summary alone (`hil run` has it as the plant's JSON).
pub fn summary_table(command: &str, s: &ModelSummary) -> String {
    let at_end: Vec<String> = s
        .outputs
        .iter()
        .zip(&s.final_outputs)
        .chain(s.inputs.iter().zip(&s.final_inputs))
        .map(|(n, v)| format!("{n} = {v:.6}"))
        .collect();
    format!(
        "{command}: {model}, {sync}, {t} s in {wall:.2} s\n\
         \x20 steps      {steps}, answers applied {applied}\n\
         \x20 at the end {at_end}\n",
        model = s.model,
        sync = s.sync,
        t = s.sim_time_s,
        wall = s.wall_s,
        steps = s.steps,
        applied = s.commands_applied,
        at_end = at_end.join(", "),
    )
}
