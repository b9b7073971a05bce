//! Why an FMU could not be opened, and why a step of it failed: each names the file, the
//! variable or the FMI call and its status.

use std::path::PathBuf;

use thiserror::Error;

/// Why an FMU was refused before its first step.
#[derive(Debug, Error)]
pub enum OpenError {
    #[error("{fmu}: {source}")]
    Read {
        fmu: PathBuf,
        source: std::io::Error,
    },
    #[error("{fmu}: not an FMU (not a zip archive: {detail})")]
    NotAZip { fmu: PathBuf, detail: String },
    #[error("{0}: not an FMU (no modelDescription.xml in the archive)")]
    NoModelDescription(PathBuf),
    #[error("{fmu}: modelDescription.xml: {detail}")]
    BadModelDescription { fmu: PathBuf, detail: String },
    #[error("{fmu}: FMI version `{version}` is not supported (2.0 and 3.0 are)")]
    Version { fmu: PathBuf, version: String },
    #[error(
        "{0}: the FMU has no Model Exchange interface (it has Co-Simulation only: step it without --fmi-interface model-exchange)"
    )]
    NoModelExchange(PathBuf),
    #[error("{0}: the FMU has neither a Co-Simulation nor a Model Exchange interface")]
    NoInterface(PathBuf),
    #[error("{fmu}: no binary for this platform ({platform}): {expected} is not in the archive")]
    NoBinary {
        fmu: PathBuf,
        platform: &'static str,
        expected: String,
    },
    #[error("{fmu}: its library {library} could not be loaded: {detail}{hint}")]
    Load {
        fmu: PathBuf,
        library: String,
        detail: String,
        hint: &'static str,
    },
    #[error("--fmu-preload {path}: {detail}")]
    Preload { path: PathBuf, detail: String },
    #[error("{fmu}: {what} `{name}`: no such variable{near}")]
    UnknownVariable {
        fmu: PathBuf,
        what: &'static str,
        name: String,
        near: String,
    },
    #[error(
        "{fmu}: {what} `{name}` is of type {type_name}; the rig's signals are double-precision scalars (Real, Float64)"
    )]
    NotF64 {
        fmu: PathBuf,
        what: &'static str,
        name: String,
        type_name: &'static str,
    },
    #[error("{fmu}: {what} `{name}` has causality {causality}, not {wanted}")]
    Causality {
        fmu: PathBuf,
        what: &'static str,
        name: String,
        causality: &'static str,
        wanted: &'static str,
    },
    #[error(
        "{fmu}: --param `{name}` cannot be set (its causality is {causality}, and it declares no exact or approx start value)"
    )]
    NotSettable {
        fmu: PathBuf,
        name: String,
        causality: &'static str,
    },
    #[error("{fmu}: {reason}")]
    Step { fmu: PathBuf, reason: String },
    #[error("{fmu}: {call} returned {status}{message}")]
    Call {
        fmu: PathBuf,
        call: &'static str,
        status: &'static str,
        message: String,
    },
    #[error("{fmu}: output `{name}` is {value} after initialization")]
    NotFinite {
        fmu: PathBuf,
        name: String,
        value: f64,
    },
    /// (Model Exchange) the initial event iteration or the initial states.
    #[error("{fmu}: {reason}")]
    Initialization { fmu: PathBuf, reason: String },
}

/// Why a step of an FMU failed; the model is not stepped again after one.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum StepError {
    #[error("{call} at t = {t} s returned {status}{message}")]
    Call {
        call: &'static str,
        t: f64,
        status: &'static str,
        message: String,
    },
    #[error("input `{name}` is {value} at t = {t} s")]
    InputNotFinite { name: String, t: f64, value: f64 },
    #[error("output `{name}` is {value} at t = {t} s")]
    OutputNotFinite { name: String, t: f64, value: f64 },
    /// (Model Exchange) a derivative the FMU returned at one of the four evaluations of an RK4
    /// step (`stage`, 1 to 4, at `t`) of the step from `step_t`.
    #[error(
        "derivative `{name}` is {value} at t = {t} s (RK4 stage {stage} of the step from t = {step_t} s)"
    )]
    DerivativeNotFinite {
        name: String,
        t: f64,
        value: f64,
        stage: u8,
        step_t: f64,
    },
    /// (Model Exchange) a continuous state at the end of a step, or as an event set it.
    #[error("continuous state `{name}` is {value} at t = {t} s")]
    StateNotFinite { name: String, t: f64, value: f64 },
    /// (Model Exchange) the event iteration the FMU asked for did not end.
    #[error(
        "the event iteration at t = {t} s did not end: {call} still asked for more after {calls} calls"
    )]
    EventIteration {
        call: &'static str,
        t: f64,
        calls: u32,
    },
    #[error("the FMU asked to terminate the simulation at t = {t} s")]
    Terminated { t: f64 },
    #[error("the model failed at an earlier step and is stepped no more")]
    Failed,
}
