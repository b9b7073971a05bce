//! An FMU opened, checked and initialized, stepped at a fixed step with its inputs and outputs
//! chosen by name: by its own solver (Co-Simulation) or by the rig's RK4 (Model Exchange).

use std::ffi::CString;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use fmi_rs::sim::SimulationError;
use fmi_rs::zip::ZipError;
use tempfile::TempDir;

use crate::description::{Causality, ContinuousState, Description, FmiVersion, Variable};
use crate::error::{OpenError, StepError};
use crate::instance::{self, Instance, Interface, Status};
use crate::logger::FmuLogger;
use crate::rk4::{self, Fault, MAX_EVENT_ITERATIONS, Rk4};

/// How to open an FMU: the step it is stepped at, its parameters and the signals chosen.
#[derive(Debug, Clone)]
pub struct FmuOptions {
    pub interface: Interface,
    /// The communication step (s): the plant's step.
    pub step_s: f64,
    /// Start values set before initialization, by name.
    pub params: Vec<(String, f64)>,
    /// The inputs the rig sets each step, by name; `None`: every input of type Real/Float64.
    pub inputs: Option<Vec<String>>,
    /// The outputs the rig reads each step, by name; `None`: every output of type Real/Float64.
    pub outputs: Option<Vec<String>>,
    /// Libraries loaded (`RTLD_GLOBAL`) before the FMU's own: the symbols its library expects
    /// the host to have, such as libpython for an FMU built by PythonFMU.
    pub preload: Vec<PathBuf>,
}

impl FmuOptions {
    /// Co-Simulation (Model Exchange for an FMU that has only it) at `step_s`, every input and
    /// output, no parameters set.
    pub fn new(step_s: f64) -> Self {
        Self {
            interface: Interface::CoSimulation,
            step_s,
            params: Vec::new(),
            inputs: None,
            outputs: None,
            preload: Vec::new(),
        }
    }
}

/// A signal of the model: a Real/Float64 scalar the rig sets or reads each step.
#[derive(Debug, Clone, PartialEq)]
pub struct Signal {
    pub name: String,
    pub unit: Option<String>,
    pub start: Option<f64>,
}

impl Signal {
    fn of(v: &Variable) -> Self {
        Self {
            name: v.name.clone(),
            unit: v.unit.clone(),
            start: v.start,
        }
    }
}

/// An FMU ready to step. Dropping it terminates and frees the instance, then removes the
/// unzipped archive.
pub struct FmuModel {
    // Declared before `_unzipped`: the instance (and its library) goes first.
    instance: Instance,
    /// The interface stepped.
    interface: Interface,
    /// (Model Exchange) the states and the RK4 buffers, and the states' names (as many).
    rk4: Rk4,
    states: Vec<ContinuousState>,
    logger: Arc<FmuLogger>,
    description: Description,
    fmu: PathBuf,
    inputs: Vec<Signal>,
    outputs: Vec<Signal>,
    /// Their names, for [`hil_model::Model`].
    input_names: Vec<String>,
    output_names: Vec<String>,
    input_vrs: Vec<u32>,
    output_vrs: Vec<u32>,
    step_s: f64,
    steps: u64,
    failed: bool,
    warnings: Vec<String>,
    _unzipped: TempDir,
}

impl std::fmt::Debug for FmuModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FmuModel")
            .field("fmu", &self.fmu)
            .field("model", &self.description.model_name)
            .field("version", &self.description.version)
            .field("interface", &self.interface)
            .field("steps", &self.steps)
            .finish_non_exhaustive()
    }
}

impl FmuModel {
    /// Unzips, reads and checks the FMU at `path`, instantiates it, sets its parameters and
    /// initializes it: the model at t = 0, its outputs readable.
    pub fn open(path: &Path, o: &FmuOptions) -> Result<Self, OpenError> {
        let fmu = path.to_owned();
        for lib in &o.preload {
            preload(lib)?;
        }
        let (unzipped, d) = unpack(path)?;
        let (interface, mut warnings) = choose(&fmu, &d, o.interface)?;
        let relative = instance::binary_relative(&d, interface).unwrap_or_default();
        if !unzipped.path().join(&relative).is_file() {
            return Err(OpenError::NoBinary {
                fmu,
                platform: instance::platform(d.version),
                expected: relative,
            });
        }
        warnings.extend(check_step(&fmu, &d, interface, o.step_s)?);

        let params = o
            .params
            .iter()
            .map(|(name, value)| {
                let v = find(&fmu, &d, "--param", name, None)?;
                if !v.settable {
                    return Err(OpenError::NotSettable {
                        fmu: fmu.clone(),
                        name: name.clone(),
                        causality: v.causality.name(),
                    });
                }
                Ok((v.value_reference, *value))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let inputs = chosen(&fmu, &d, "--inputs", o.inputs.as_deref(), Causality::Input)?;
        let outputs = chosen(
            &fmu,
            &d,
            "--outputs",
            o.outputs.as_deref(),
            Causality::Output,
        )?;

        let logger = Arc::new(FmuLogger::default());
        let instance = Instance::new(
            &d,
            interface,
            unzipped.path(),
            &d.model_name,
            logger.clone(),
        )
        .map_err(|e| loaded(&fmu, &d, interface, &relative, e))?;
        let mut model = Self {
            instance,
            interface,
            rk4: Rk4::default(),
            states: Vec::new(),
            logger,
            input_vrs: inputs.iter().map(|v| v.value_reference).collect(),
            output_vrs: outputs.iter().map(|v| v.value_reference).collect(),
            input_names: inputs.iter().map(|v| v.name.clone()).collect(),
            output_names: outputs.iter().map(|v| v.name.clone()).collect(),
            inputs: inputs.iter().map(|v| Signal::of(v)).collect(),
            outputs: outputs.iter().map(|v| Signal::of(v)).collect(),
            description: d,
            fmu,
            step_s: o.step_s,
            steps: 0,
            failed: false,
            warnings,
            _unzipped: unzipped,
        };
        model.initialize(&params)?;
        Ok(model)
    }

    fn initialize(&mut self, params: &[(u32, f64)]) -> Result<(), OpenError> {
        let (vrs, values): (Vec<u32>, Vec<f64>) = params.iter().copied().unzip();
        if !vrs.is_empty() {
            let (call, s) = self.instance.set(&vrs, &values);
            self.open_call(call, s)?;
        }
        let (call, s) = self.instance.enter_initialization(0.0);
        self.open_call(call, s)?;
        let (call, s) = self.instance.exit_initialization();
        self.open_call(call, s)?;
        if self.interface == Interface::ModelExchange {
            self.initialize_states()?;
        }
        let mut out = vec![0.0; self.outputs.len()];
        let (call, s) = self.instance.get(&self.output_vrs, &mut out);
        self.open_call(call, s)?;
        for (signal, value) in self.outputs.iter().zip(&out) {
            if !value.is_finite() {
                return Err(OpenError::NotFinite {
                    fmu: self.fmu.clone(),
                    name: signal.name.clone(),
                    value: *value,
                });
            }
        }
        Ok(())
    }

    /// (Model Exchange, in the event mode initialization ends in) the initial event iteration,
    /// continuous-time mode, the states and their buffers.
    fn initialize_states(&mut self) -> Result<(), OpenError> {
        let next_event = rk4::event_iteration(&self.instance, &mut [], 0.0, false)
            .map_err(|f| self.open_fault(f))?;
        if let Some(te) = next_event {
            self.warnings.push(format!(
                "it asks for a time event at t = {te} s: stepped by Model Exchange, its time \
                 events are not handled (no step ends at one, and the FMU is not told of it)"
            ));
        }
        let described = &self.description.states;
        let n = match self.instance.number_of_states() {
            None => described.len(),
            Some((call, s, n)) => {
                self.open_call(call, s)?;
                n
            }
        };
        self.states = if n == described.len() {
            described.clone()
        } else {
            // FMI 3.0 array states: the description's entries are not the elements.
            (1..=n)
                .map(|i| ContinuousState {
                    name: format!("continuous state #{i}"),
                    derivative: format!("derivative #{i}"),
                })
                .collect()
        };
        self.rk4 = Rk4::new(n);
        if n > 0 {
            let (call, s) = self.instance.get_states(&mut self.rk4.x);
            self.open_call(call, s)?;
            if let Some(i) = self.rk4.x.iter().position(|v| !v.is_finite()) {
                return Err(self.open_fault(Fault::State {
                    index: i,
                    value: self.rk4.x[i],
                    t: 0.0,
                }));
            }
        }
        Ok(())
    }

    /// A fault of the initial event iteration or states, as the error that names it.
    fn open_fault(&self, f: Fault) -> OpenError {
        let fmu = self.fmu.clone();
        let reason = match f {
            Fault::Call { call, status, .. } => return self.call_error(call, status),
            Fault::Terminate { .. } => {
                "the FMU asked to terminate the simulation in its initial event iteration".into()
            }
            Fault::Unsettled { call, .. } => format!(
                "its initial event iteration did not end: {call} still asked for more after \
                 {MAX_EVENT_ITERATIONS} calls"
            ),
            Fault::State { index, value, .. } => format!(
                "continuous state `{}` is {value} after initialization",
                self.state(index).name
            ),
            Fault::Derivative { index, value, .. } => format!(
                "derivative `{}` is {value} after initialization",
                self.state(index).derivative
            ),
        };
        OpenError::Initialization { fmu, reason }
    }

    /// The names of state `index` (a placeholder past the end, which the rig does not reach).
    fn state(&self, index: usize) -> ContinuousState {
        self.states
            .get(index)
            .cloned()
            .unwrap_or_else(|| ContinuousState {
                name: format!("continuous state #{}", index + 1),
                derivative: format!("derivative #{}", index + 1),
            })
    }

    fn open_call(&self, call: &'static str, s: Status) -> Result<(), OpenError> {
        if s == Status::Ok {
            return Ok(());
        }
        Err(self.call_error(call, s))
    }

    fn call_error(&self, call: &'static str, s: Status) -> OpenError {
        OpenError::Call {
            fmu: self.fmu.clone(),
            call,
            status: s.name(self.description.version),
            message: self.logger.take_error(),
        }
    }

    pub fn description(&self) -> &Description {
        &self.description
    }
    /// The interface stepped: the one asked for, or Model Exchange for an FMU that has only it.
    pub fn interface(&self) -> Interface {
        self.interface
    }
    /// (Model Exchange) the continuous states, in the order of the state vector; none for
    /// Co-Simulation.
    pub fn states(&self) -> &[ContinuousState] {
        &self.states
    }
    /// The FMU's file, as it was given.
    pub fn path(&self) -> &Path {
        &self.fmu
    }
    /// The inputs set each step, in the order `step` takes them.
    pub fn inputs(&self) -> &[Signal] {
        &self.inputs
    }
    /// The outputs read each step, in the order `step` writes them.
    pub fn outputs(&self) -> &[Signal] {
        &self.outputs
    }
    /// What the checks found that is allowed but worth saying (one sentence each).
    pub fn warnings(&self) -> &[String] {
        &self.warnings
    }
    /// The communication step (s).
    pub fn step_s(&self) -> f64 {
        self.step_s
    }
    /// Steps taken.
    pub fn steps(&self) -> u64 {
        self.steps
    }
    /// The model's time: steps × step (s), so that it does not drift by summing.
    pub fn time(&self) -> f64 {
        self.steps as f64 * self.step_s
    }

    /// The inputs' start values (0 where the FMU gives none), for an open-loop run.
    pub fn input_starts(&self) -> Vec<f64> {
        self.inputs.iter().map(|s| s.start.unwrap_or(0.0)).collect()
    }

    /// Reads the outputs at the current time into `out` (as many as [`Self::outputs`]).
    pub fn read_outputs(&mut self, out: &mut [f64]) -> Result<(), StepError> {
        if self.failed {
            return Err(StepError::Failed);
        }
        let t = self.time();
        let (call, s) = self.instance.get(&self.output_vrs, out);
        self.step_call(call, s, t)?;
        if let Some(i) = out.iter().position(|v| !v.is_finite()) {
            self.failed = true;
            return Err(StepError::OutputNotFinite {
                name: self.outputs[i].name.clone(),
                t,
                value: out[i],
            });
        }
        Ok(())
    }

    /// Sets `inputs`, steps the model over one step and reads the outputs at the new time into
    /// `outputs`. Co-Simulation: one `doStep`. Model Exchange: one RK4 step of the states with
    /// the inputs held, `completedIntegratorStep`, and the event iteration if the FMU asks for
    /// one. Allocates nothing unless it fails; after a failure it steps no more.
    pub fn step(&mut self, inputs: &[f64], outputs: &mut [f64]) -> Result<(), StepError> {
        if self.failed {
            return Err(StepError::Failed);
        }
        let t = self.time();
        if let Some(i) = inputs.iter().position(|v| !v.is_finite()) {
            self.failed = true;
            return Err(StepError::InputNotFinite {
                name: self.inputs[i].name.clone(),
                t,
                value: inputs[i],
            });
        }
        if !self.input_vrs.is_empty() {
            let (call, s) = self.instance.set(&self.input_vrs, inputs);
            self.step_call(call, s, t)?;
        }
        match self.interface {
            Interface::CoSimulation => {
                let (call, s, outcome) = self.instance.do_step(t, self.step_s);
                self.step_call(call, s, t)?;
                if outcome.terminate {
                    self.failed = true;
                    return Err(StepError::Terminated { t });
                }
            }
            Interface::ModelExchange => {
                if let Err(f) = self.integrate(t) {
                    self.failed = true;
                    return Err(self.step_fault(f, t));
                }
            }
        }
        self.steps += 1;
        self.read_outputs(outputs)
    }

    /// (Model Exchange) the step from `t`: RK4 to t + h (k + 1 steps times h, not a sum), then
    /// the event iteration the FMU asks for there.
    fn integrate(&mut self, t: f64) -> Result<(), Fault> {
        let t1 = (self.steps + 1) as f64 * self.step_s;
        let outcome = self.rk4.step(&self.instance, t, self.step_s, t1)?;
        if outcome.terminate {
            return Err(Fault::Terminate { t: t1 });
        }
        if outcome.enter_event_mode {
            // Its next time event, if any, is not scheduled: time events are not handled.
            rk4::event_iteration(&self.instance, &mut self.rk4.x, t1, true)?;
        }
        Ok(())
    }

    /// A fault of the step from `t`, as the error that names it.
    fn step_fault(&self, f: Fault, step_t: f64) -> StepError {
        match f {
            Fault::Call { call, status, t } => StepError::Call {
                call,
                t,
                status: status.name(self.description.version),
                message: self.logger.take_error(),
            },
            Fault::Derivative {
                index,
                value,
                t,
                stage,
            } => StepError::DerivativeNotFinite {
                name: self.state(index).derivative,
                t,
                value,
                stage,
                step_t,
            },
            Fault::State { index, value, t } => StepError::StateNotFinite {
                name: self.state(index).name,
                t,
                value,
            },
            Fault::Terminate { t } => StepError::Terminated { t },
            Fault::Unsettled { call, t } => StepError::EventIteration {
                call,
                t,
                calls: MAX_EVENT_ITERATIONS,
            },
        }
    }

    fn step_call(&mut self, call: &'static str, s: Status, t: f64) -> Result<(), StepError> {
        if s == Status::Ok {
            return Ok(());
        }
        self.failed = true;
        Err(StepError::Call {
            call,
            t,
            status: s.name(self.description.version),
            message: self.logger.take_error(),
        })
    }
}

/// The FMU as the rig's plant: the same calls under the names of [`hil_model::Model`].
impl hil_model::Model for FmuModel {
    type Error = StepError;
    fn name(&self) -> &str {
        &self.description.model_name
    }
    fn outputs(&self) -> &[String] {
        &self.output_names
    }
    fn inputs(&self) -> &[String] {
        &self.input_names
    }
    fn input_starts(&self) -> Vec<f64> {
        FmuModel::input_starts(self)
    }
    fn step_s(&self) -> f64 {
        self.step_s
    }
    fn steps(&self) -> u64 {
        self.steps
    }
    fn read_outputs(&mut self, y: &mut [f64]) -> Result<(), StepError> {
        FmuModel::read_outputs(self, y)
    }
    fn step(&mut self, u: &[f64], y: &mut [f64]) -> Result<(), StepError> {
        FmuModel::step(self, u, y)
    }
}

impl Drop for FmuModel {
    fn drop(&mut self) {
        if !self.failed {
            let _ = self.instance.terminate();
        }
    }
}

/// Unzips the FMU at `path` into a folder of its own (removed when dropped) and reads its model
/// description.
fn unpack(path: &Path) -> Result<(TempDir, Description), OpenError> {
    let read = |source| OpenError::Read {
        fmu: path.to_owned(),
        source,
    };
    std::fs::metadata(path).map_err(read)?;
    let unzipped = TempDir::new().map_err(read)?;
    fmi_rs::zip::extract_zip_archive(path, unzipped.path()).map_err(|e| match e {
        ZipError::Io(source) => read(source),
        other => OpenError::NotAZip {
            fmu: path.to_owned(),
            detail: other.to_string(),
        },
    })?;
    let d = Description::read(path, unzipped.path())?;
    Ok((unzipped, d))
}

/// The model description of the FMU at `path`, without loading its library.
pub fn inspect(path: &Path) -> Result<Description, OpenError> {
    unpack(path).map(|(_, d)| d)
}

/// The interface stepped: Co-Simulation where the FMU has it and it is not asked otherwise,
/// else Model Exchange (said in a warning when it was not asked for).
fn choose(
    fmu: &Path,
    d: &Description,
    asked: Interface,
) -> Result<(Interface, Vec<String>), OpenError> {
    match (asked, d.co_simulation.is_some(), d.model_exchange.is_some()) {
        (_, false, false) => Err(OpenError::NoInterface(fmu.to_owned())),
        (Interface::CoSimulation, true, _) => Ok((Interface::CoSimulation, Vec::new())),
        (Interface::CoSimulation, false, true) => Ok((
            Interface::ModelExchange,
            vec![
                "it has no Co-Simulation interface: it is stepped by Model Exchange, its \
                 derivatives integrated by the rig's fixed-step RK4 at the plant's step"
                    .into(),
            ],
        )),
        (Interface::ModelExchange, _, true) => Ok((Interface::ModelExchange, Vec::new())),
        (Interface::ModelExchange, true, false) => Err(OpenError::NoModelExchange(fmu.to_owned())),
    }
}

/// The step checks: refused where the FMU cannot take the plant's step, warned where it can
/// but not as well as the user may think.
fn check_step(
    fmu: &Path,
    d: &Description,
    interface: Interface,
    step_s: f64,
) -> Result<Vec<String>, OpenError> {
    let refuse = |reason: String| OpenError::Step {
        fmu: fmu.to_owned(),
        reason,
    };
    if !(step_s.is_finite() && step_s > 0.0) {
        return Err(refuse(format!(
            "the step {step_s} s is not a positive time"
        )));
    }
    let mut warnings = Vec::new();
    let cs = match (interface, &d.co_simulation) {
        (Interface::CoSimulation, Some(cs)) => cs,
        _ => {
            // Model Exchange takes any step: the rig integrates it.
            let n = d.event_indicators;
            if n > 0 {
                warnings.push(format!(
                    "it declares {n} event indicator{s}: stepped by Model Exchange at a fixed \
                     step, its state events are not located (a zero crossing between two steps \
                     is missed) and its time events are not handled",
                    s = if n == 1 { "" } else { "s" }
                ));
            }
            return Ok(warnings);
        }
    };
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * a.abs().max(b.abs());
    if !cs.variable_step
        && let Some(h) = d.default_step
        && !close(h, step_s)
    {
        return Err(refuse(format!(
            "it cannot change its communication step (canHandleVariableCommunicationStepSize=\"false\") \
             and its default experiment's step is {h} s, not the plant's step {step_s} s: \
             give --plant-rate {}",
            1.0 / h
        )));
    }
    if let Some(h) = cs.fixed_internal_step {
        if h > step_s && !close(h, step_s) {
            return Err(refuse(format!(
                "its fixed internal step {h} s is coarser than the plant's step {step_s} s: \
                 its outputs would not change every step"
            )));
        }
        let ratio = step_s / h;
        if (ratio - ratio.round()).abs() > 1e-6 {
            warnings.push(format!(
                "its fixed internal step {h} s does not divide the plant's step {step_s} s: \
                 each doStep ends between its internal steps"
            ));
        }
    }
    Ok(warnings)
}

fn near(d: &Description, causality: Option<Causality>) -> String {
    let names: Vec<&str> = d
        .variables
        .iter()
        .filter(|v| v.is_f64 && causality.is_none_or(|c| v.causality == c))
        .map(|v| v.name.as_str())
        .take(12)
        .collect();
    if names.is_empty() {
        String::new()
    } else {
        format!(" (it has: {})", names.join(", "))
    }
}

/// The variable `name`, which must be a Real/Float64 scalar (and of `causality`, if given).
fn find<'d>(
    fmu: &Path,
    d: &'d Description,
    what: &'static str,
    name: &str,
    causality: Option<Causality>,
) -> Result<&'d Variable, OpenError> {
    let wanted = match what {
        "--param" => Some(Causality::Parameter),
        _ => causality,
    };
    let v = d.variable(name).ok_or_else(|| OpenError::UnknownVariable {
        fmu: fmu.to_owned(),
        what,
        name: name.to_owned(),
        near: near(d, wanted),
    })?;
    if !v.is_f64 {
        return Err(OpenError::NotF64 {
            fmu: fmu.to_owned(),
            what,
            name: name.to_owned(),
            type_name: v.type_name,
        });
    }
    if let Some(c) = causality
        && v.causality != c
    {
        return Err(OpenError::Causality {
            fmu: fmu.to_owned(),
            what,
            name: name.to_owned(),
            causality: v.causality.name(),
            wanted: c.name(),
        });
    }
    Ok(v)
}

/// The signals named (each checked), or every Real/Float64 variable of `causality`.
fn chosen<'d>(
    fmu: &Path,
    d: &'d Description,
    what: &'static str,
    names: Option<&[String]>,
    causality: Causality,
) -> Result<Vec<&'d Variable>, OpenError> {
    match names {
        Some(names) => {
            // An output may be any variable the model computes (a local, too); an input must
            // be one.
            let must = (causality == Causality::Input).then_some(Causality::Input);
            names.iter().map(|n| find(fmu, d, what, n, must)).collect()
        }
        None => Ok(d
            .variables
            .iter()
            .filter(|v| v.is_f64 && v.causality == causality)
            .collect()),
    }
}

/// The load error, with the fix where the cause is known.
fn loaded(
    fmu: &Path,
    d: &Description,
    interface: Interface,
    library: &str,
    e: SimulationError,
) -> OpenError {
    let detail = match &e {
        SimulationError::Library { source, .. } | SimulationError::Symbol { source, .. } => {
            chain(source)
        }
        SimulationError::FMICall => {
            return OpenError::Call {
                fmu: fmu.to_owned(),
                call: match (d.version, interface) {
                    (FmiVersion::V2, _) => "fmi2Instantiate",
                    (FmiVersion::V3, Interface::CoSimulation) => "fmi3InstantiateCoSimulation",
                    (FmiVersion::V3, Interface::ModelExchange) => "fmi3InstantiateModelExchange",
                },
                status: "NULL",
                message: String::new(),
            };
        }
        other => other.to_string(),
    };
    let hint = if detail.contains("undefined symbol: _Py")
        || detail.contains("undefined symbol: Py")
    {
        " (the FMU runs Python, as one built by PythonFMU does: give --fmu-preload the path of \
         a libpython3.X.so; `python3 -c \"import sysconfig; print(sysconfig.get_config_var('LIBDIR'))\"` \
         prints its folder)"
    } else {
        ""
    };
    OpenError::Load {
        fmu: fmu.to_owned(),
        library: library.to_owned(),
        detail,
        hint,
    }
}

/// An error and its causes, `: `-joined (the loader's reason is its source).
fn chain(e: &dyn std::error::Error) -> String {
    let mut text = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        let c_text = c.to_string();
        if !text.ends_with(&c_text) {
            text.push_str(": ");
            text.push_str(&c_text);
        }
        cause = c.source();
    }
    text
}

/// Loads a library into the process's global namespace, for the FMU's library to link against.
fn preload(path: &Path) -> Result<(), OpenError> {
    let bad = |detail: String| OpenError::Preload {
        path: path.to_owned(),
        detail,
    };
    let c = CString::new(path.as_os_str().as_encoded_bytes())
        .map_err(|_| bad("the path has a NUL byte".into()))?;
    // SAFETY: a plain dlopen of a path; the handle is kept for the life of the process (the
    // FMU's library may use its symbols until the process ends).
    let handle = unsafe { libc::dlopen(c.as_ptr(), libc::RTLD_NOW | libc::RTLD_GLOBAL) };
    if handle.is_null() {
        // SAFETY: dlerror returns a NUL-terminated string or null, valid until the next call.
        let why = unsafe {
            let e = libc::dlerror();
            if e.is_null() {
                "dlopen failed".to_owned()
            } else {
                std::ffi::CStr::from_ptr(e).to_string_lossy().into_owned()
            }
        };
        return Err(bad(why));
    }
    Ok(())
}
