//! The FMI 3.0 Co-Simulation C functions of the quadrotor FMU, over the same [`Instance`] as
//! FMI 2.0's. What the model description says it lacks (event mode, Model Exchange, scheduled
//! execution, FMU states, derivatives, clocks, variables of other types) is refused with
//! `fmi3Error` and a message through the importer's logger.

#![allow(non_snake_case, clippy::missing_safety_doc)]

use std::ffi::{CStr, CString, c_char, c_void};

use hil_quadrotor_fmu::description::{GUID, START_VALUES};
use hil_quadrotor_fmu::instance::{Instance, Phase, read_start_values};

type Component = *mut c_void;
type Status = i32;
const OK: Status = 0;
const ERROR: Status = 3;

/// `fmi3LogMessageCallback`.
type LogMessage = unsafe extern "C" fn(*mut c_void, Status, *const c_char, *const c_char);

struct Component3 {
    instance: Instance,
    log: Option<LogMessage>,
    environment: *mut c_void,
}

impl Component3 {
    fn refuse(&self, call: &str, why: &str) -> Status {
        if let (Some(log), Ok(msg)) = (self.log, CString::new(format!("{call}: {why}"))) {
            // SAFETY: the importer's callback, with its environment and two C strings.
            unsafe {
                log(
                    self.environment,
                    ERROR,
                    c"logStatusError".as_ptr(),
                    msg.as_ptr(),
                )
            };
        }
        ERROR
    }

    /// `OK`, or `fmi3Error` with the reason logged.
    fn status(&self, call: &str, result: Result<(), String>) -> Status {
        result.map_or_else(|why| self.refuse(call, &why), |()| OK)
    }
}

unsafe fn component<'a>(c: Component) -> Option<&'a mut Component3> {
    // SAFETY: `c` is null or what fmi3InstantiateCoSimulation returned, not yet freed.
    unsafe { (c as *mut Component3).as_mut() }
}

#[unsafe(no_mangle)]
pub extern "C" fn fmi3GetVersion() -> *const c_char {
    c"3.0".as_ptr()
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi3SetDebugLogging(
    c: Component,
    _on: bool,
    _n: usize,
    _categories: *const *const c_char,
) -> Status {
    if unsafe { component(c) }.is_some() {
        OK
    } else {
        ERROR
    }
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi3InstantiateCoSimulation(
    instance_name: *const c_char,
    token: *const c_char,
    resource_path: *const c_char,
    _visible: bool,
    _logging_on: bool,
    event_mode_used: bool,
    _early_return_allowed: bool,
    _required: *const u32,
    _n_required: usize,
    environment: *mut c_void,
    log: Option<LogMessage>,
    _intermediate_update: *const c_void,
) -> Component {
    // SAFETY: FMI 3.0 passes NUL-terminated strings (or null).
    let text = |p: *const c_char| unsafe {
        (!p.is_null()).then(|| CStr::from_ptr(p).to_string_lossy().into_owned())
    };
    let defaults = text(resource_path)
        .and_then(|dir| std::fs::read_to_string(std::path::Path::new(&dir).join(START_VALUES)).ok())
        .map(|t| read_start_values(&t))
        .unwrap_or_default();
    let c = Component3 {
        instance: Instance::new(text(instance_name).unwrap_or_default(), defaults),
        log,
        environment,
    };
    if text(token).as_deref() != Some(GUID) {
        c.refuse(
            "fmi3InstantiateCoSimulation",
            &format!("the instantiation token is not this FMU's ({GUID})"),
        );
        return std::ptr::null_mut();
    }
    if event_mode_used {
        c.refuse("fmi3InstantiateCoSimulation", "this FMU has no event mode");
        return std::ptr::null_mut();
    }
    Box::into_raw(Box::new(c)) as Component
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi3FreeInstance(c: Component) {
    if !c.is_null() {
        // SAFETY: made by Box::into_raw at instantiation, freed once.
        drop(unsafe { Box::from_raw(c as *mut Component3) });
    }
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi3EnterInitializationMode(
    c: Component,
    _tolerance_defined: bool,
    _tolerance: f64,
    start_time: f64,
    _stop_time_defined: bool,
    _stop_time: f64,
) -> Status {
    let Some(c) = (unsafe { component(c) }) else {
        return ERROR;
    };
    let r = c.instance.enter_initialization(Some(start_time));
    c.status("fmi3EnterInitializationMode", r)
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi3ExitInitializationMode(c: Component) -> Status {
    let Some(c) = (unsafe { component(c) }) else {
        return ERROR;
    };
    let r = c.instance.exit_initialization();
    c.status("fmi3ExitInitializationMode", r)
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi3Terminate(c: Component) -> Status {
    let Some(c) = (unsafe { component(c) }) else {
        return ERROR;
    };
    c.instance.phase = Phase::Terminated;
    OK
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi3Reset(c: Component) -> Status {
    let Some(c) = (unsafe { component(c) }) else {
        return ERROR;
    };
    c.instance.reset();
    OK
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi3GetFloat64(
    c: Component,
    vr: *const u32,
    n: usize,
    values: *mut f64,
    n_values: usize,
) -> Status {
    let Some(c) = (unsafe { component(c) }) else {
        return ERROR;
    };
    if n == 0 {
        return OK;
    }
    if n_values != n {
        return c.refuse(
            "fmi3GetFloat64",
            "the FMU's variables are scalars: nValues must be nValueReferences",
        );
    }
    // SAFETY: FMI 3.0: `vr` holds `n` references and `values` room for `n` scalars.
    let (vr, values) = unsafe {
        (
            std::slice::from_raw_parts(vr, n),
            std::slice::from_raw_parts_mut(values, n),
        )
    };
    let r = c.instance.get_all(vr, values);
    c.status("fmi3GetFloat64", r)
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi3SetFloat64(
    c: Component,
    vr: *const u32,
    n: usize,
    values: *const f64,
    n_values: usize,
) -> Status {
    let Some(c) = (unsafe { component(c) }) else {
        return ERROR;
    };
    if n == 0 {
        return OK;
    }
    if n_values != n {
        return c.refuse(
            "fmi3SetFloat64",
            "the FMU's variables are scalars: nValues must be nValueReferences",
        );
    }
    // SAFETY: FMI 3.0: `vr` and `values` hold `n` elements each.
    let (vr, values) = unsafe {
        (
            std::slice::from_raw_parts(vr, n),
            std::slice::from_raw_parts(values, n),
        )
    };
    let r = c.instance.set_all(vr, values);
    c.status("fmi3SetFloat64", r)
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi3DoStep(
    c: Component,
    t: f64,
    h: f64,
    _no_set_state_prior: bool,
    event_handling_needed: *mut bool,
    terminate_simulation: *mut bool,
    early_return: *mut bool,
    last_successful_time: *mut f64,
) -> Status {
    let Some(c) = (unsafe { component(c) }) else {
        return ERROR;
    };
    // SAFETY: FMI 3.0 passes these out-parameters; each is written only if not null.
    unsafe {
        for p in [event_handling_needed, terminate_simulation, early_return] {
            if let Some(p) = p.as_mut() {
                *p = false;
            }
        }
    }
    let r = c.instance.step(t, h);
    let status = c.status("fmi3DoStep", r);
    // SAFETY: as above.
    if let Some(p) = unsafe { last_successful_time.as_mut() } {
        *p = c.instance.time();
    }
    status
}

/// Functions of variables of another type: an empty call is fine, any variable is refused.
macro_rules! no_variables_of_type {
    ($($name:ident),* $(,)?) => {$(
        #[unsafe(no_mangle)]
        pub unsafe extern "C" fn $name(c: Component, _vr: *const u32, n: usize) -> Status {
            match unsafe { component(c) } {
                None => ERROR,
                Some(_) if n == 0 => OK,
                Some(c) => c.refuse(stringify!($name), "the FMU has only Float64 variables"),
            }
        }
    )*};
}

no_variables_of_type!(
    fmi3GetFloat32,
    fmi3GetInt8,
    fmi3GetUInt8,
    fmi3GetInt16,
    fmi3GetUInt16,
    fmi3GetInt32,
    fmi3GetUInt32,
    fmi3GetInt64,
    fmi3GetUInt64,
    fmi3GetBoolean,
    fmi3GetString,
    fmi3GetBinary,
    fmi3GetClock,
    fmi3SetFloat32,
    fmi3SetInt8,
    fmi3SetUInt8,
    fmi3SetInt16,
    fmi3SetUInt16,
    fmi3SetInt32,
    fmi3SetUInt32,
    fmi3SetInt64,
    fmi3SetUInt64,
    fmi3SetBoolean,
    fmi3SetString,
    fmi3SetBinary,
    fmi3SetClock,
    fmi3GetIntervalDecimal,
    fmi3GetIntervalFraction,
    fmi3GetShiftDecimal,
    fmi3GetShiftFraction,
    fmi3SetIntervalDecimal,
    fmi3SetIntervalFraction,
    fmi3SetShiftDecimal,
    fmi3SetShiftFraction,
);

/// Capabilities the model description says the FMU lacks. Declared with the instance alone:
/// under the C calling convention the other arguments are the caller's to pass and ours to
/// ignore.
macro_rules! unsupported {
    ($($name:ident),* $(,)?) => {$(
        #[unsafe(no_mangle)]
        pub unsafe extern "C" fn $name(c: Component) -> Status {
            match unsafe { component(c) } {
                None => ERROR,
                Some(c) => c.refuse(
                    stringify!($name),
                    "not supported by this FMU (see its model description)",
                ),
            }
        }
    )*};
}

unsupported!(
    fmi3EnterEventMode,
    fmi3EnterStepMode,
    fmi3GetNumberOfVariableDependencies,
    fmi3GetVariableDependencies,
    fmi3GetFMUState,
    fmi3SetFMUState,
    fmi3FreeFMUState,
    fmi3SerializedFMUStateSize,
    fmi3SerializeFMUState,
    fmi3DeserializeFMUState,
    fmi3GetDirectionalDerivative,
    fmi3GetAdjointDerivative,
    fmi3EnterConfigurationMode,
    fmi3ExitConfigurationMode,
    fmi3EvaluateDiscreteStates,
    fmi3UpdateDiscreteStates,
    fmi3EnterContinuousTimeMode,
    fmi3CompletedIntegratorStep,
    fmi3SetTime,
    fmi3SetContinuousStates,
    fmi3GetContinuousStateDerivatives,
    fmi3GetEventIndicators,
    fmi3GetContinuousStates,
    fmi3GetNominalsOfContinuousStates,
    fmi3GetNumberOfEventIndicators,
    fmi3GetNumberOfContinuousStates,
    fmi3GetOutputDerivatives,
    fmi3ActivateModelPartition,
);

/// Model Exchange and scheduled execution: not this FMU's interfaces, no instance.
#[unsafe(no_mangle)]
pub extern "C" fn fmi3InstantiateModelExchange() -> Component {
    std::ptr::null_mut()
}

#[unsafe(no_mangle)]
pub extern "C" fn fmi3InstantiateScheduledExecution() -> Component {
    std::ptr::null_mut()
}
