//! One instantiated FMU, FMI 2.0 or 3.0, Co-Simulation or Model Exchange, behind the few calls
//! the rig makes.

use std::path::Path;
use std::sync::Arc;

use fmi_rs::fmi2::types::{fmi2False, fmi2Status, fmi2True};
use fmi_rs::fmi2::{CS, FMU2, ME};
use fmi_rs::fmi3::FMU3;
use fmi_rs::fmi3::native::{NativeLibrary, PLATFORM_TUPLE};
use fmi_rs::fmi3::types::fmi3Status;
use fmi_rs::sim::SimulationError;

use crate::description::{Description, FmiVersion};
use crate::logger::FmuLogger;

/// Which of an FMU's interfaces the rig steps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Interface {
    /// The FMU steps itself (its own solver) over each communication step: the default. An FMU
    /// without a Co-Simulation interface but with Model Exchange is stepped by Model Exchange
    /// instead, as [`crate::FmuModel::warnings`] says.
    #[default]
    CoSimulation,
    /// The rig integrates the FMU's derivatives: one classic RK4 step of its continuous states
    /// per plant step, its inputs held over the step. State events are not located and time
    /// events are not handled (an FMU that declares event indicators is warned about); the
    /// event iteration an FMU asks for at the end of a step is done.
    ModelExchange,
}

impl Interface {
    pub fn name(self) -> &'static str {
        match self {
            Interface::CoSimulation => "Co-Simulation",
            Interface::ModelExchange => "Model Exchange",
        }
    }
}

/// A call's status, as FMI names it; `Ok` for OK and Warning.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    Ok,
    Discard,
    Error,
    Fatal,
    Pending,
}

impl Status {
    pub fn name(self, version: FmiVersion) -> &'static str {
        match (version, self) {
            (FmiVersion::V2, Status::Ok) => "fmi2OK",
            (FmiVersion::V2, Status::Discard) => "fmi2Discard",
            (FmiVersion::V2, Status::Error) => "fmi2Error",
            (FmiVersion::V2, Status::Fatal) => "fmi2Fatal",
            (FmiVersion::V2, Status::Pending) => "fmi2Pending",
            (FmiVersion::V3, Status::Ok) => "fmi3OK",
            (FmiVersion::V3, Status::Discard) => "fmi3Discard",
            (FmiVersion::V3, Status::Error) => "fmi3Error",
            (FmiVersion::V3, Status::Fatal) => "fmi3Fatal",
            (FmiVersion::V3, Status::Pending) => "fmi3Pending",
        }
    }
}

fn from2(s: fmi2Status) -> Status {
    match s {
        fmi2Status::Ok | fmi2Status::Warning => Status::Ok,
        fmi2Status::Discard => Status::Discard,
        fmi2Status::Error => Status::Error,
        fmi2Status::Fatal => Status::Fatal,
        fmi2Status::Pending => Status::Pending,
    }
}

fn from3(s: fmi3Status) -> Status {
    match s {
        fmi3Status::Ok | fmi3Status::Warning => Status::Ok,
        fmi3Status::Discard => Status::Discard,
        fmi3Status::Error => Status::Error,
        fmi3Status::Fatal => Status::Fatal,
    }
}

/// What a step came to, beyond its status.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepOutcome {
    /// The FMU asks to terminate the simulation.
    pub terminate: bool,
    /// (Model Exchange, at `completedIntegratorStep`) the FMU asks for event mode.
    pub enter_event_mode: bool,
}

/// What one `newDiscreteStates` (2.0) or `updateDiscreteStates` (3.0) of an event iteration
/// came to.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DiscreteStates {
    /// Another call is needed before the iteration ends.
    pub more: bool,
    pub terminate: bool,
    pub values_of_states_changed: bool,
    pub next_event_time: Option<f64>,
}

pub enum Instance {
    Cs2(Arc<FMU2<CS>>),
    Me2(Arc<FMU2<ME>>),
    /// FMI 3.0, either interface: fmi-rs has one type for both.
    V3(Arc<FMU3>),
}

/// The same FMI 2.0 call on either interface of 2.0 (`$f`), or the 3.0 one (`$g`).
macro_rules! each {
    ($self:expr, |$f:ident| $v2:expr, |$g:ident| $v3:expr) => {
        match $self {
            Instance::Cs2($f) => $v2,
            Instance::Me2($f) => $v2,
            Instance::V3($g) => $v3,
        }
    };
}

/// A Model Exchange call: on a Co-Simulation instance of 2.0 it is an error without a call
/// (the rig does not make it there).
macro_rules! me {
    ($self:expr, $name2:literal, |$f:ident| $v2:expr, $name3:literal, |$g:ident| $v3:expr) => {
        match $self {
            Instance::Cs2(_) => ($name2, Status::Error),
            Instance::Me2($f) => ($name2, from2($v2)),
            Instance::V3($g) => ($name3, from3($v3)),
        }
    };
}

impl Instance {
    /// Loads the FMU's library from `unzipped` and instantiates `interface` of it.
    pub fn new(
        d: &Description,
        interface: Interface,
        unzipped: &Path,
        instance_name: &str,
        logger: Arc<FmuLogger>,
    ) -> Result<Self, SimulationError> {
        match (d.version, interface) {
            (FmiVersion::V2, Interface::CoSimulation) => {
                let cs = d
                    .co_simulation
                    .as_ref()
                    .ok_or(SimulationError::InterfaceType)?;
                FMU2::<CS>::new(
                    unzipped,
                    &cs.model_identifier,
                    instance_name,
                    &d.token,
                    false,
                    false,
                    false,
                    logger,
                    !cs.can_not_use_memory_management,
                )
                .map(Instance::Cs2)
            }
            (FmiVersion::V2, Interface::ModelExchange) => {
                let me = d
                    .model_exchange
                    .as_ref()
                    .ok_or(SimulationError::InterfaceType)?;
                FMU2::<ME>::new(
                    unzipped,
                    &me.model_identifier,
                    instance_name,
                    &d.token,
                    false,
                    false,
                    false,
                    logger,
                    !me.can_not_use_memory_management,
                )
                .map(Instance::Me2)
            }
            (FmiVersion::V3, interface) => {
                let file = unzipped.join(binary_relative(d, interface).unwrap_or_default());
                let library = NativeLibrary::load(file)?;
                let resources = unzipped.join("resources");
                let resources = resources.is_dir().then_some(resources.as_path());
                match interface {
                    Interface::CoSimulation => FMU3::instantiateCoSimulation(
                        Box::new(library),
                        resources,
                        instance_name,
                        &d.token,
                        false,
                        false,
                        // No event mode and no early return: the FMU handles its events
                        // inside doStep, and every step ends at the communication point the
                        // rig asked for.
                        false,
                        false,
                        logger,
                        false,
                        None,
                    ),
                    Interface::ModelExchange => FMU3::instantiateModelExchange(
                        Box::new(library),
                        resources,
                        instance_name,
                        &d.token,
                        false,
                        false,
                        logger,
                        false,
                    ),
                }
                .map(Instance::V3)
            }
        }
    }

    /// `setupExperiment` (2.0) and `enterInitializationMode`.
    pub fn enter_initialization(&self, start: f64) -> (&'static str, Status) {
        each!(
            self,
            |f| {
                let s = from2(f.setupExperiment(None, start, None));
                if s != Status::Ok {
                    return ("fmi2SetupExperiment", s);
                }
                (
                    "fmi2EnterInitializationMode",
                    from2(f.enterInitializationMode()),
                )
            },
            |f| (
                "fmi3EnterInitializationMode",
                from3(f.enterInitializationMode(None, start, None)),
            )
        )
    }

    pub fn exit_initialization(&self) -> (&'static str, Status) {
        each!(
            self,
            |f| (
                "fmi2ExitInitializationMode",
                from2(f.exitInitializationMode()),
            ),
            |f| (
                "fmi3ExitInitializationMode",
                from3(f.exitInitializationMode()),
            )
        )
    }

    pub fn set(&self, vrs: &[u32], values: &[f64]) -> (&'static str, Status) {
        each!(
            self,
            |f| ("fmi2SetReal", from2(f.setReal(vrs, values))),
            |f| ("fmi3SetFloat64", from3(f.setFloat64(vrs, values)))
        )
    }

    pub fn get(&self, vrs: &[u32], values: &mut [f64]) -> (&'static str, Status) {
        each!(
            self,
            |f| ("fmi2GetReal", from2(f.getReal(vrs, values))),
            |f| ("fmi3GetFloat64", from3(f.getFloat64(vrs, values)))
        )
    }

    /// Co-Simulation's step.
    pub fn do_step(&self, t: f64, dt: f64) -> (&'static str, Status, StepOutcome) {
        match self {
            Instance::Cs2(f) => (
                "fmi2DoStep",
                from2(f.doStep(t, dt, fmi2True)),
                StepOutcome::default(),
            ),
            Instance::Me2(_) => ("fmi2DoStep", Status::Error, StepOutcome::default()),
            Instance::V3(f) => {
                let (mut event, mut terminate, mut early, mut last) = (false, false, false, t);
                let s = f.doStep(
                    t,
                    dt,
                    true,
                    &mut event,
                    &mut terminate,
                    &mut early,
                    &mut last,
                );
                (
                    "fmi3DoStep",
                    from3(s),
                    StepOutcome {
                        terminate,
                        enter_event_mode: false,
                    },
                )
            }
        }
    }

    // Model Exchange.

    pub fn set_time(&self, t: f64) -> (&'static str, Status) {
        me!(self, "fmi2SetTime", |f| f.setTime(t), "fmi3SetTime", |f| f
            .setTime(t))
    }

    pub fn set_states(&self, x: &[f64]) -> (&'static str, Status) {
        me!(
            self,
            "fmi2SetContinuousStates",
            |f| f.setContinuousStates(x),
            "fmi3SetContinuousStates",
            |f| f.setContinuousStates(x)
        )
    }

    pub fn get_states(&self, x: &mut [f64]) -> (&'static str, Status) {
        me!(
            self,
            "fmi2GetContinuousStates",
            |f| f.getContinuousStates(x),
            "fmi3GetContinuousStates",
            |f| f.getContinuousStates(x)
        )
    }

    pub fn get_derivatives(&self, dx: &mut [f64]) -> (&'static str, Status) {
        me!(
            self,
            "fmi2GetDerivatives",
            |f| f.getDerivatives(dx),
            "fmi3GetContinuousStateDerivatives",
            |f| f.getContinuousStateDerivatives(dx)
        )
    }

    pub fn enter_event_mode(&self) -> (&'static str, Status) {
        me!(
            self,
            "fmi2EnterEventMode",
            |f| f.enterEventMode(),
            "fmi3EnterEventMode",
            |f| f.enterEventMode()
        )
    }

    pub fn enter_continuous_time_mode(&self) -> (&'static str, Status) {
        me!(
            self,
            "fmi2EnterContinuousTimeMode",
            |f| f.enterContinuousTimeMode(),
            "fmi3EnterContinuousTimeMode",
            |f| f.enterContinuousTimeMode()
        )
    }

    /// `completedIntegratorStep`, telling the FMU that no earlier state will be set again.
    pub fn completed_integrator_step(&self) -> (&'static str, Status, StepOutcome) {
        match self {
            Instance::Cs2(_) => (
                "fmi2CompletedIntegratorStep",
                Status::Error,
                StepOutcome::default(),
            ),
            Instance::Me2(f) => {
                let (mut event, mut terminate) = (fmi2False, fmi2False);
                let s = f.completedIntegratorStep(fmi2True, &mut event, &mut terminate);
                (
                    "fmi2CompletedIntegratorStep",
                    from2(s),
                    StepOutcome {
                        terminate: terminate != fmi2False,
                        enter_event_mode: event != fmi2False,
                    },
                )
            }
            Instance::V3(f) => {
                let (mut event, mut terminate) = (false, false);
                let s = f.completedIntegratorStep(true, &mut event, &mut terminate);
                (
                    "fmi3CompletedIntegratorStep",
                    from3(s),
                    StepOutcome {
                        terminate,
                        enter_event_mode: event,
                    },
                )
            }
        }
    }

    /// One call of an event iteration: `newDiscreteStates` (2.0), `updateDiscreteStates` (3.0).
    pub fn new_discrete_states(&self) -> (&'static str, Status, DiscreteStates) {
        let mut d = DiscreteStates::default();
        let mut nominals_changed = false;
        let (call, s) = me!(
            self,
            "fmi2NewDiscreteStates",
            |f| f.newDiscreteStates(
                &mut d.more,
                &mut d.terminate,
                &mut nominals_changed,
                &mut d.values_of_states_changed,
                &mut d.next_event_time,
            ),
            "fmi3UpdateDiscreteStates",
            |f| f.updateDiscreteStates(
                &mut d.more,
                &mut d.terminate,
                &mut nominals_changed,
                &mut d.values_of_states_changed,
                &mut d.next_event_time,
            )
        );
        (call, s, d)
    }

    /// FMI 3.0's `getNumberOfContinuousStates`; `None` for 2.0, which has no such call (its
    /// states are the model description's).
    pub fn number_of_states(&self) -> Option<(&'static str, Status, usize)> {
        match self {
            Instance::Cs2(_) | Instance::Me2(_) => None,
            Instance::V3(f) => {
                let mut n = 0;
                let s = from3(f.getNumberOfContinuousStates(&mut n));
                Some(("fmi3GetNumberOfContinuousStates", s, n))
            }
        }
    }

    pub fn terminate(&self) -> Status {
        each!(self, |f| from2(f.terminate()), |f| from3(f.terminate()))
    }
}

/// The model identifier of `interface`, if the FMU has that interface.
fn model_identifier(d: &Description, interface: Interface) -> Option<&str> {
    match interface {
        Interface::CoSimulation => d
            .co_simulation
            .as_ref()
            .map(|cs| cs.model_identifier.as_str()),
        Interface::ModelExchange => d
            .model_exchange
            .as_ref()
            .map(|me| me.model_identifier.as_str()),
    }
}

/// Where the library of `interface` for this platform sits in the unzipped archive, relative
/// to it.
pub fn binary_relative(d: &Description, interface: Interface) -> Option<String> {
    let identifier = model_identifier(d, interface)?;
    let platform = platform(d.version);
    Some(format!(
        "binaries/{platform}/{identifier}{}",
        fmi_rs::SHARED_LIBRARY_EXTENSION
    ))
}

/// FMI's name of this platform in the archive's `binaries/` folder.
pub fn platform(version: FmiVersion) -> &'static str {
    match version {
        FmiVersion::V2 => fmi_rs::fmi2::PLATFORM,
        FmiVersion::V3 => PLATFORM_TUPLE,
    }
}
