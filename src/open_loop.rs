//! A model stepped open loop, in one process, as fast as the machine goes: its inputs held at
//! their start values or played from a table, its outputs logged. The way to check a model in
//! the rig against another FMI tool before a controller flies it.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use hil_fmu::{FmuModel, StepError};
use hil_record::runlog;
use hil_reference::table::SignalTable;
use serde::Serialize;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum OpenLoopError {
    #[error("{path}: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    /// The model failed at a step; the log holds the rows before it.
    #[error("{fmu}: {source}")]
    Step { fmu: String, source: StepError },
}

/// What an open-loop run came to.
#[derive(Debug, Clone, Serialize)]
pub struct OpenLoopSummary {
    pub model: String,
    pub fmi_version: String,
    pub generation_tool: Option<String>,
    pub inputs: Vec<String>,
    pub outputs: Vec<String>,
    pub step_s: f64,
    pub steps: u64,
    pub sim_time_s: f64,
    pub wall_s: f64,
    pub steps_per_s: f64,
    /// The outputs at the last step, in the order of `outputs`.
    pub final_outputs: Vec<f64>,
}

/// Where the log goes and which rows it keeps.
pub struct LogTo<'a> {
    pub path: &'a Path,
    pub decimate: u64,
}

/// Steps `model` `steps` times; the inputs at each step's start come from `table` (else their
/// start values). The log's columns are `t`, the outputs, then the inputs, by name; its row at
/// t holds the outputs at t and the inputs applied from t.
pub fn run(
    model: &mut FmuModel,
    mut table: Option<SignalTable>,
    steps: u64,
    log: Option<LogTo<'_>>,
) -> Result<OpenLoopSummary, OpenLoopError> {
    let outputs: Vec<String> = model.outputs().iter().map(|s| s.name.clone()).collect();
    let inputs: Vec<String> = model.inputs().iter().map(|s| s.name.clone()).collect();
    let fmu = model.path().display().to_string();
    let mut u = model.input_starts();
    let mut y = vec![0.0; outputs.len()];
    let mut row = vec![0.0; outputs.len() + inputs.len()];
    let step_error = |source| OpenLoopError::Step {
        fmu: fmu.clone(),
        source,
    };

    let mut out = match &log {
        Some(l) => {
            let write = |source| OpenLoopError::Write {
                path: l.path.to_owned(),
                source,
            };
            let mut w = std::io::BufWriter::new(std::fs::File::create(l.path).map_err(write)?);
            let names: Vec<&str> = outputs.iter().chain(&inputs).map(String::as_str).collect();
            runlog::write_signal_header(&mut w, &names).map_err(write)?;
            Some((w, l.path, l.decimate))
        }
        None => None,
    };
    let mut emit = |k: u64, t: f64, y: &[f64], u: &[f64]| -> Result<(), OpenLoopError> {
        if let Some((w, path, decimate)) = &mut out
            && k.is_multiple_of(*decimate)
        {
            row[..y.len()].copy_from_slice(y);
            row[y.len()..].copy_from_slice(u);
            runlog::write_signal_row(w, t, &row).map_err(|source| OpenLoopError::Write {
                path: path.to_path_buf(),
                source,
            })?;
        }
        Ok(())
    };

    model.read_outputs(&mut y).map_err(step_error)?;
    let started = Instant::now();
    let mut failed = None;
    for k in 0..=steps {
        let t = model.time();
        if let Some(table) = &mut table {
            table.sample(t, &mut u);
        }
        emit(k, t, &y, &u)?;
        if k == steps {
            break;
        }
        if let Err(e) = model.step(&u, &mut y) {
            // The rows so far are kept; nothing of the failed step is written.
            failed = Some(e);
            break;
        }
    }
    let wall_s = started.elapsed().as_secs_f64();
    if let Some((w, path, _)) = &mut out {
        w.flush().map_err(|source| OpenLoopError::Write {
            path: path.to_path_buf(),
            source,
        })?;
    }
    if let Some(e) = failed {
        return Err(step_error(e));
    }
    let d = model.description();
    Ok(OpenLoopSummary {
        model: d.model_name.clone(),
        fmi_version: d.version.to_string(),
        generation_tool: d.generation_tool.clone(),
        inputs,
        outputs,
        step_s: model.step_s(),
        steps: model.steps(),
        sim_time_s: model.time(),
        wall_s,
        steps_per_s: model.steps() as f64 / wall_s.max(1e-9),
        final_outputs: y,
    })
}
