//! The FMI 2.0 Co-Simulation C functions of the quadrotor FMU. Each takes the component that
//! `fmi2Instantiate` returned (a boxed [`Instance`]); a refused call logs why through the
//! importer's logger and returns `fmi2Error`.

#![allow(non_snake_case, clippy::missing_safety_doc)]

use std::ffi::{CStr, CString, c_char, c_int, c_void};

use hil_quadrotor_fmu::description::{GUID, START_VALUES};
use hil_quadrotor_fmu::instance::{Instance, Phase, read_start_values};

type Component = *mut c_void;
type Status = c_int;
const OK: Status = 0;
const DISCARD: Status = 2;
const ERROR: Status = 3;

type Logger =
    unsafe extern "C" fn(*mut c_void, *const c_char, Status, *const c_char, *const c_char, ...);

/// `fmi2CallbackFunctions`.
#[repr(C)]
pub struct CallbackFunctions {
    logger: Option<Logger>,
    allocate_memory: *const c_void,
    free_memory: *const c_void,
    step_finished: *const c_void,
    environment: *mut c_void,
}

/// The instance and how to talk back to the importer.
struct Component2 {
    instance: Instance,
    logger: Option<Logger>,
    environment: *mut c_void,
}

impl Component2 {
    fn log(&self, status: Status, message: &str) {
        let Some(logger) = self.logger else { return };
        let (Ok(name), Ok(msg)) = (
            CString::new(self.instance.name.as_str()),
            CString::new(message.replace('\0', " ")),
        ) else {
            return;
        };
        let category = if status == OK {
            c"logAll"
        } else {
            c"logStatusError"
        };
        // SAFETY: the importer's logger, called with a "%s" format and one C string, as FMI 2.0
        // defines it (a printf-like variadic function).
        unsafe {
            logger(
                self.environment,
                name.as_ptr(),
                status,
                category.as_ptr(),
                c"%s".as_ptr(),
                msg.as_ptr(),
            )
        };
    }

    fn refuse(&self, call: &str, why: &str) -> Status {
        self.log(ERROR, &format!("{call}: {why}"));
        ERROR
    }

    /// `OK`, or `fmi2Error` with the reason logged.
    fn status(&self, call: &str, result: Result<(), String>) -> Status {
        result.map_or_else(|why| self.refuse(call, &why), |()| OK)
    }
}

unsafe fn component<'a>(c: Component) -> Option<&'a mut Component2> {
    // SAFETY: `c` is null or what fmi2Instantiate returned and fmi2FreeInstance not yet freed.
    unsafe { (c as *mut Component2).as_mut() }
}

/// The folder of a `file://` resource location.
fn resource_dir(location: &str) -> Option<std::path::PathBuf> {
    let path = location.strip_prefix("file://")?;
    // file:///abs or file:/abs; percent-escapes only for what a path of ours may hold.
    let path = path.strip_prefix("localhost").unwrap_or(path);
    Some(std::path::PathBuf::from(path.replace("%20", " ")))
}

#[unsafe(no_mangle)]
pub extern "C" fn fmi2GetTypesPlatform() -> *const c_char {
    c"default".as_ptr()
}

#[unsafe(no_mangle)]
pub extern "C" fn fmi2GetVersion() -> *const c_char {
    c"2.0".as_ptr()
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2Instantiate(
    instance_name: *const c_char,
    fmu_type: c_int,
    guid: *const c_char,
    resource_location: *const c_char,
    functions: *const CallbackFunctions,
    _visible: c_int,
    _logging_on: c_int,
) -> Component {
    // SAFETY: FMI 2.0 passes NUL-terminated strings (or null) and its callback structure.
    let text = |p: *const c_char| unsafe {
        (!p.is_null()).then(|| CStr::from_ptr(p).to_string_lossy().into_owned())
    };
    let (logger, environment) = match unsafe { functions.as_ref() } {
        Some(f) => (f.logger, f.environment),
        None => (None, std::ptr::null_mut()),
    };
    let defaults = text(resource_location)
        .and_then(|l| resource_dir(&l))
        .and_then(|dir| std::fs::read_to_string(dir.join(START_VALUES)).ok())
        .map(|t| read_start_values(&t))
        .unwrap_or_default();
    let c = Component2 {
        instance: Instance::new(text(instance_name).unwrap_or_default(), defaults),
        logger,
        environment,
    };
    if fmu_type != 1 {
        c.refuse("fmi2Instantiate", "this FMU is Co-Simulation only");
        return std::ptr::null_mut();
    }
    if text(guid).as_deref() != Some(GUID) {
        c.refuse(
            "fmi2Instantiate",
            &format!("the GUID is not this FMU's ({GUID})"),
        );
        return std::ptr::null_mut();
    }
    Box::into_raw(Box::new(c)) as Component
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2FreeInstance(c: Component) {
    if !c.is_null() {
        // SAFETY: made by Box::into_raw in fmi2Instantiate, freed once.
        drop(unsafe { Box::from_raw(c as *mut Component2) });
    }
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2SetDebugLogging(
    c: Component,
    _on: c_int,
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
pub unsafe extern "C" fn fmi2SetupExperiment(
    c: Component,
    _tolerance_defined: c_int,
    _tolerance: f64,
    start_time: f64,
    _stop_time_defined: c_int,
    _stop_time: f64,
) -> Status {
    let Some(c) = (unsafe { component(c) }) else {
        return ERROR;
    };
    let r = c.instance.setup(start_time);
    c.status("fmi2SetupExperiment", r)
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2EnterInitializationMode(c: Component) -> Status {
    let Some(c) = (unsafe { component(c) }) else {
        return ERROR;
    };
    let r = c.instance.enter_initialization(None);
    c.status("fmi2EnterInitializationMode", r)
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2ExitInitializationMode(c: Component) -> Status {
    let Some(c) = (unsafe { component(c) }) else {
        return ERROR;
    };
    let r = c.instance.exit_initialization();
    c.status("fmi2ExitInitializationMode", r)
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2Terminate(c: Component) -> Status {
    let Some(c) = (unsafe { component(c) }) else {
        return ERROR;
    };
    c.instance.phase = Phase::Terminated;
    OK
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2Reset(c: Component) -> Status {
    let Some(c) = (unsafe { component(c) }) else {
        return ERROR;
    };
    c.instance.reset();
    OK
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetReal(
    c: Component,
    vr: *const u32,
    n: usize,
    values: *mut f64,
) -> Status {
    let Some(c) = (unsafe { component(c) }) else {
        return ERROR;
    };
    if n == 0 {
        return OK;
    }
    // SAFETY: FMI 2.0: `vr` and `values` hold `n` elements each.
    let (vr, values) = unsafe {
        (
            std::slice::from_raw_parts(vr, n),
            std::slice::from_raw_parts_mut(values, n),
        )
    };
    let r = c.instance.get_all(vr, values);
    c.status("fmi2GetReal", r)
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2SetReal(
    c: Component,
    vr: *const u32,
    n: usize,
    values: *const f64,
) -> Status {
    let Some(c) = (unsafe { component(c) }) else {
        return ERROR;
    };
    if n == 0 {
        return OK;
    }
    // SAFETY: FMI 2.0: `vr` and `values` hold `n` elements each.
    let (vr, values) = unsafe {
        (
            std::slice::from_raw_parts(vr, n),
            std::slice::from_raw_parts(values, n),
        )
    };
    let r = c.instance.set_all(vr, values);
    c.status("fmi2SetReal", r)
}

/// The FMU has no variable of this type: any value reference is refused.
unsafe fn none_of_type(c: Component, call: &str, n: usize) -> Status {
    match unsafe { component(c) } {
        None => ERROR,
        Some(_) if n == 0 => OK,
        Some(c) => c.refuse(call, "the FMU has only Real variables"),
    }
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetInteger(
    c: Component,
    _vr: *const u32,
    n: usize,
    _v: *mut c_int,
) -> Status {
    unsafe { none_of_type(c, "fmi2GetInteger", n) }
}
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetBoolean(
    c: Component,
    _vr: *const u32,
    n: usize,
    _v: *mut c_int,
) -> Status {
    unsafe { none_of_type(c, "fmi2GetBoolean", n) }
}
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetString(
    c: Component,
    _vr: *const u32,
    n: usize,
    _v: *mut *const c_char,
) -> Status {
    unsafe { none_of_type(c, "fmi2GetString", n) }
}
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2SetInteger(
    c: Component,
    _vr: *const u32,
    n: usize,
    _v: *const c_int,
) -> Status {
    unsafe { none_of_type(c, "fmi2SetInteger", n) }
}
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2SetBoolean(
    c: Component,
    _vr: *const u32,
    n: usize,
    _v: *const c_int,
) -> Status {
    unsafe { none_of_type(c, "fmi2SetBoolean", n) }
}
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2SetString(
    c: Component,
    _vr: *const u32,
    n: usize,
    _v: *const *const c_char,
) -> Status {
    unsafe { none_of_type(c, "fmi2SetString", n) }
}

/// A capability the model description says the FMU does not have.
unsafe fn unsupported(c: Component, call: &str) -> Status {
    match unsafe { component(c) } {
        Some(c) => c.refuse(
            call,
            "not supported by this FMU (see its model description)",
        ),
        None => ERROR,
    }
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetFMUstate(c: Component, _s: *mut *mut c_void) -> Status {
    unsafe { unsupported(c, "fmi2GetFMUstate") }
}
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2SetFMUstate(c: Component, _s: *mut c_void) -> Status {
    unsafe { unsupported(c, "fmi2SetFMUstate") }
}
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2FreeFMUstate(c: Component, _s: *mut *mut c_void) -> Status {
    unsafe { unsupported(c, "fmi2FreeFMUstate") }
}
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2SerializedFMUstateSize(
    c: Component,
    _s: *mut c_void,
    _n: *mut usize,
) -> Status {
    unsafe { unsupported(c, "fmi2SerializedFMUstateSize") }
}
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2SerializeFMUstate(
    c: Component,
    _s: *mut c_void,
    _b: *mut u8,
    _n: usize,
) -> Status {
    unsafe { unsupported(c, "fmi2SerializeFMUstate") }
}
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2DeSerializeFMUstate(
    c: Component,
    _b: *const u8,
    _n: usize,
    _s: *mut *mut c_void,
) -> Status {
    unsafe { unsupported(c, "fmi2DeSerializeFMUstate") }
}
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetDirectionalDerivative(
    c: Component,
    _u: *const u32,
    _nu: usize,
    _z: *const u32,
    _nz: usize,
    _dv: *const f64,
    _dz: *mut f64,
) -> Status {
    unsafe { unsupported(c, "fmi2GetDirectionalDerivative") }
}
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2SetRealInputDerivatives(
    c: Component,
    _vr: *const u32,
    _n: usize,
    _order: *const c_int,
    _v: *const f64,
) -> Status {
    unsafe { unsupported(c, "fmi2SetRealInputDerivatives") }
}
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetRealOutputDerivatives(
    c: Component,
    _vr: *const u32,
    _n: usize,
    _order: *const c_int,
    _v: *mut f64,
) -> Status {
    unsafe { unsupported(c, "fmi2GetRealOutputDerivatives") }
}
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2CancelStep(c: Component) -> Status {
    unsafe { unsupported(c, "fmi2CancelStep") }
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2DoStep(
    c: Component,
    t: f64,
    h: f64,
    _no_set_state_prior: c_int,
) -> Status {
    let Some(c) = (unsafe { component(c) }) else {
        return ERROR;
    };
    let r = c.instance.step(t, h);
    c.status("fmi2DoStep", r)
}

/// `fmi2StatusKind`.
const LAST_SUCCESSFUL_TIME: c_int = 2;
const TERMINATED: c_int = 3;

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetStatus(c: Component, _kind: c_int, _v: *mut Status) -> Status {
    if unsafe { component(c) }.is_some() {
        DISCARD
    } else {
        ERROR
    }
}
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetRealStatus(c: Component, kind: c_int, v: *mut f64) -> Status {
    let Some(c) = (unsafe { component(c) }) else {
        return ERROR;
    };
    if kind != LAST_SUCCESSFUL_TIME || v.is_null() {
        return DISCARD;
    }
    // SAFETY: checked non-null; FMI 2.0 passes one f64 to write.
    unsafe { *v = c.instance.time() };
    OK
}
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetIntegerStatus(
    c: Component,
    _kind: c_int,
    _v: *mut c_int,
) -> Status {
    if unsafe { component(c) }.is_some() {
        DISCARD
    } else {
        ERROR
    }
}
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetBooleanStatus(c: Component, kind: c_int, v: *mut c_int) -> Status {
    if unsafe { component(c) }.is_none() {
        return ERROR;
    }
    if kind != TERMINATED || v.is_null() {
        return DISCARD;
    }
    // SAFETY: checked non-null; FMI 2.0 passes one fmi2Boolean to write.
    unsafe { *v = 0 };
    OK
}
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetStringStatus(
    c: Component,
    _kind: c_int,
    _v: *mut *const c_char,
) -> Status {
    if unsafe { component(c) }.is_some() {
        DISCARD
    } else {
        ERROR
    }
}
