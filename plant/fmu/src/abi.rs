//! The FMI 3.0 C functions (co-simulation), with the names and signatures of the standard's
//! headers (`fmi3FunctionTypes.h`, FMI 3.0, modelica.org). Each one checks its pointers,
//! forwards to [`FmuPlant`] and turns an error into `fmi3Error` plus a message through the
//! importer's logger naming the function and what was wrong. Functions of features this FMU does
//! not have (model exchange, scheduled execution, clocks, derivatives, serialized states, the
//! types it has no variable of) are exported too, as the standard asks, and answer `fmi3Error`.
//!
//! A panic never crosses the C boundary: it is caught and answered with `fmi3Fatal`.

// Every function's safety contract is the FMI 3.0 standard's: valid instance, arrays of the
// given lengths, NUL-terminated strings. The functions check what can be checked (null
// pointers, lengths against the instance's variables).
#![allow(clippy::missing_safety_doc)]

use std::ffi::{c_char, c_int, c_void, CStr, CString};
use std::panic::{catch_unwind, AssertUnwindSafe};

use crate::model::{FmuError, FmuPlant, Saved};
use crate::variables::instantiation_token;

/// fmi3Status.
pub type Fmi3Status = c_int;
/// fmi3OK.
pub const FMI3_OK: Fmi3Status = 0;
/// fmi3Warning.
pub const FMI3_WARNING: Fmi3Status = 1;
/// fmi3Discard.
pub const FMI3_DISCARD: Fmi3Status = 2;
/// fmi3Error.
pub const FMI3_ERROR: Fmi3Status = 3;
/// fmi3Fatal.
pub const FMI3_FATAL: Fmi3Status = 4;

/// fmi3LogMessageCallback.
pub type LogMessageCallback =
    Option<unsafe extern "C" fn(*mut c_void, Fmi3Status, *const c_char, *const c_char)>;

/// What an `fmi3Instance` points to.
pub struct Instance {
    name: String,
    env: *mut c_void,
    log: LogMessageCallback,
    logging_on: bool,
    model: FmuPlant,
    strings: Vec<CString>,
}

impl Instance {
    fn log(&self, status: Fmi3Status, category: &str, msg: &str) {
        if let Some(f) = self.log {
            let cat = CString::new(category).unwrap_or_default();
            let m = CString::new(format!("{}: {msg}", self.name).replace('\0', " "))
                .unwrap_or_default();
            // SAFETY: the callback is the importer's, called with its own environment and two
            // NUL-terminated strings that live for the call.
            unsafe { f(self.env, status, cat.as_ptr(), m.as_ptr()) };
        }
    }
}

fn log_raw(log: LogMessageCallback, env: *mut c_void, name: &str, msg: &str) {
    if let Some(f) = log {
        let m = CString::new(format!("{name}: {msg}").replace('\0', " ")).unwrap_or_default();
        // SAFETY: as in `Instance::log`.
        unsafe { f(env, FMI3_ERROR, c"logStatusError".as_ptr(), m.as_ptr()) };
    }
}

/// Runs `f` on the instance; an error is logged and answered with `fmi3Error`.
unsafe fn with(
    inst: *mut c_void,
    func: &str,
    f: impl FnOnce(&mut Instance) -> Result<Fmi3Status, FmuError>,
) -> Fmi3Status {
    if inst.is_null() {
        return FMI3_ERROR;
    }
    // SAFETY: a non-null instance is one this library returned from instantiate and has not
    // freed (the standard's contract).
    let i = unsafe { &mut *(inst as *mut Instance) };
    match catch_unwind(AssertUnwindSafe(|| f(i))) {
        Ok(Ok(s)) => s,
        Ok(Err(e)) => {
            i.log(FMI3_ERROR, "logStatusError", &format!("{func}: {e}"));
            FMI3_ERROR
        }
        Err(_) => {
            i.log(
                FMI3_FATAL,
                "logStatusFatal",
                &format!("{func}: internal panic"),
            );
            FMI3_FATAL
        }
    }
}

fn check_len(func: &str, nvr: usize, nvalues: usize) -> Result<(), FmuError> {
    if nvr != nvalues {
        return Err(FmuError(format!(
            "{func}: nValueReferences = {nvr} but nValues = {nvalues}; this FMU has scalar \
             variables only, so they must be equal"
        )));
    }
    Ok(())
}

unsafe fn slice<'a, T>(p: *const T, n: usize, what: &str) -> Result<&'a [T], FmuError> {
    if n == 0 {
        return Ok(&[]);
    }
    if p.is_null() {
        return Err(FmuError(format!("{what} is null")));
    }
    // SAFETY: the importer passes an array of n elements (the standard's contract).
    Ok(unsafe { std::slice::from_raw_parts(p, n) })
}

unsafe fn slice_mut<'a, T>(p: *mut T, n: usize, what: &str) -> Result<&'a mut [T], FmuError> {
    if n == 0 {
        return Ok(&mut []);
    }
    if p.is_null() {
        return Err(FmuError(format!("{what} is null")));
    }
    // SAFETY: as in `slice`.
    Ok(unsafe { std::slice::from_raw_parts_mut(p, n) })
}

/// fmi3GetVersion.
#[no_mangle]
pub extern "C" fn fmi3GetVersion() -> *const c_char {
    c"3.0".as_ptr()
}

/// fmi3SetDebugLogging.
#[no_mangle]
pub unsafe extern "C" fn fmi3SetDebugLogging(
    instance: *mut c_void,
    logging_on: bool,
    _n_categories: usize,
    _categories: *const *const c_char,
) -> Fmi3Status {
    unsafe {
        with(instance, "fmi3SetDebugLogging", |i| {
            i.logging_on = logging_on;
            Ok(FMI3_OK)
        })
    }
}

/// fmi3InstantiateCoSimulation.
#[no_mangle]
pub unsafe extern "C" fn fmi3InstantiateCoSimulation(
    instance_name: *const c_char,
    instantiation_token_: *const c_char,
    _resource_path: *const c_char,
    _visible: bool,
    logging_on: bool,
    event_mode_used: bool,
    _early_return_allowed: bool,
    _required_intermediate_variables: *const u32,
    _n_required_intermediate_variables: usize,
    instance_environment: *mut c_void,
    log_message: LogMessageCallback,
    _intermediate_update: *const c_void,
) -> *mut c_void {
    let r = catch_unwind(AssertUnwindSafe(|| {
        let name = if instance_name.is_null() {
            "hev_plant".to_string()
        } else {
            // SAFETY: a NUL-terminated string from the importer.
            unsafe { CStr::from_ptr(instance_name) }
                .to_string_lossy()
                .into_owned()
        };
        let token = instantiation_token();
        if !instantiation_token_.is_null() {
            // SAFETY: as above.
            let given = unsafe { CStr::from_ptr(instantiation_token_) }.to_string_lossy();
            if given != token {
                log_raw(
                    log_message,
                    instance_environment,
                    &name,
                    &format!(
                        "fmi3InstantiateCoSimulation: instantiation token {given} is not this \
                         library's {token}: the modelDescription.xml and the binary come from \
                         different builds"
                    ),
                );
                return std::ptr::null_mut();
            }
        }
        if event_mode_used {
            log_raw(
                log_message,
                instance_environment,
                &name,
                "fmi3InstantiateCoSimulation: eventModeUsed = true, but this FMU has no event \
                 mode (hasEventMode=\"false\")",
            );
            return std::ptr::null_mut();
        }
        let inst = Box::new(Instance {
            name,
            env: instance_environment,
            log: log_message,
            logging_on,
            model: FmuPlant::new(),
            strings: Vec::new(),
        });
        Box::into_raw(inst) as *mut c_void
    }));
    r.unwrap_or(std::ptr::null_mut())
}

/// fmi3FreeInstance.
#[no_mangle]
pub unsafe extern "C" fn fmi3FreeInstance(instance: *mut c_void) {
    if !instance.is_null() {
        // SAFETY: an instance this library made with Box::into_raw, freed once (the standard's
        // contract).
        drop(unsafe { Box::from_raw(instance as *mut Instance) });
    }
}

/// fmi3EnterInitializationMode.
#[no_mangle]
pub unsafe extern "C" fn fmi3EnterInitializationMode(
    instance: *mut c_void,
    _tolerance_defined: bool,
    _tolerance: f64,
    start_time: f64,
    _stop_time_defined: bool,
    _stop_time: f64,
) -> Fmi3Status {
    unsafe {
        with(instance, "fmi3EnterInitializationMode", |i| {
            i.model.enter_initialization(start_time)?;
            Ok(FMI3_OK)
        })
    }
}

/// fmi3ExitInitializationMode.
#[no_mangle]
pub unsafe extern "C" fn fmi3ExitInitializationMode(instance: *mut c_void) -> Fmi3Status {
    unsafe {
        with(instance, "fmi3ExitInitializationMode", |i| {
            i.model.exit_initialization()?;
            if i.logging_on {
                i.log(FMI3_OK, "logEvents", "plant built; outputs are state 0");
            }
            Ok(FMI3_OK)
        })
    }
}

/// fmi3Terminate.
#[no_mangle]
pub unsafe extern "C" fn fmi3Terminate(instance: *mut c_void) -> Fmi3Status {
    unsafe {
        with(instance, "fmi3Terminate", |i| {
            i.model.terminate();
            Ok(FMI3_OK)
        })
    }
}

/// fmi3Reset.
#[no_mangle]
pub unsafe extern "C" fn fmi3Reset(instance: *mut c_void) -> Fmi3Status {
    unsafe {
        with(instance, "fmi3Reset", |i| {
            i.model.reset();
            Ok(FMI3_OK)
        })
    }
}

macro_rules! get_set {
    ($get:ident, $set:ident, $t:ty, $mget:ident, $mset:ident) => {
        #[doc = concat!("`", stringify!($get), "`.")]
        #[no_mangle]
        pub unsafe extern "C" fn $get(
            instance: *mut c_void,
            vrs: *const u32,
            nvr: usize,
            values: *mut $t,
            nvalues: usize,
        ) -> Fmi3Status {
            unsafe {
                with(instance, stringify!($get), |i| {
                    check_len(stringify!($get), nvr, nvalues)?;
                    let vrs = slice(vrs, nvr, "valueReferences")?;
                    let out = slice_mut(values, nvalues, "values")?;
                    for (o, vr) in out.iter_mut().zip(vrs) {
                        *o = i.model.$mget(*vr)?;
                    }
                    Ok(FMI3_OK)
                })
            }
        }

        #[doc = concat!("`", stringify!($set), "`.")]
        #[no_mangle]
        pub unsafe extern "C" fn $set(
            instance: *mut c_void,
            vrs: *const u32,
            nvr: usize,
            values: *const $t,
            nvalues: usize,
        ) -> Fmi3Status {
            unsafe {
                with(instance, stringify!($set), |i| {
                    check_len(stringify!($set), nvr, nvalues)?;
                    let vrs = slice(vrs, nvr, "valueReferences")?;
                    let vals = slice(values, nvalues, "values")?;
                    for (vr, x) in vrs.iter().zip(vals) {
                        i.model.$mset(*vr, *x)?;
                    }
                    Ok(FMI3_OK)
                })
            }
        }
    };
}

get_set!(fmi3GetFloat64, fmi3SetFloat64, f64, get_f64, set_f64);
get_set!(fmi3GetInt32, fmi3SetInt32, i32, get_i32, set_i32);
get_set!(fmi3GetUInt32, fmi3SetUInt32, u32, get_u32, set_u32);
get_set!(fmi3GetUInt64, fmi3SetUInt64, u64, get_u64, set_u64);

/// fmi3GetString. The strings stay valid until the next call on this instance.
#[no_mangle]
pub unsafe extern "C" fn fmi3GetString(
    instance: *mut c_void,
    vrs: *const u32,
    nvr: usize,
    values: *mut *const c_char,
    nvalues: usize,
) -> Fmi3Status {
    unsafe {
        with(instance, "fmi3GetString", |i| {
            check_len("fmi3GetString", nvr, nvalues)?;
            let vrs = slice(vrs, nvr, "valueReferences")?;
            let out = slice_mut(values, nvalues, "values")?;
            i.strings.clear();
            for vr in vrs {
                let s = i.model.get_string(*vr)?;
                i.strings.push(CString::new(s).unwrap_or_default());
            }
            for (o, s) in out.iter_mut().zip(&i.strings) {
                *o = s.as_ptr();
            }
            Ok(FMI3_OK)
        })
    }
}

/// fmi3SetString.
#[no_mangle]
pub unsafe extern "C" fn fmi3SetString(
    instance: *mut c_void,
    vrs: *const u32,
    nvr: usize,
    values: *const *const c_char,
    nvalues: usize,
) -> Fmi3Status {
    unsafe {
        with(instance, "fmi3SetString", |i| {
            check_len("fmi3SetString", nvr, nvalues)?;
            let vrs = slice(vrs, nvr, "valueReferences")?;
            let vals = slice(values, nvalues, "values")?;
            for (vr, p) in vrs.iter().zip(vals) {
                if p.is_null() {
                    return Err(FmuError(format!("value reference {vr}: a null string")));
                }
                // SAFETY: a NUL-terminated string from the importer.
                let s = CStr::from_ptr(*p).to_str().map_err(|_| {
                    FmuError(format!("value reference {vr}: the string is not UTF-8"))
                })?;
                i.model.set_string(*vr, s)?;
            }
            Ok(FMI3_OK)
        })
    }
}

/// fmi3DoStep.
#[no_mangle]
pub unsafe extern "C" fn fmi3DoStep(
    instance: *mut c_void,
    current_communication_point: f64,
    communication_step_size: f64,
    _no_set_fmu_state_prior_to_current_point: bool,
    event_handling_needed: *mut bool,
    terminate_simulation: *mut bool,
    early_return: *mut bool,
    last_successful_time: *mut f64,
) -> Fmi3Status {
    unsafe {
        with(instance, "fmi3DoStep", |i| {
            let r = i
                .model
                .do_step(current_communication_point, communication_step_size);
            let ended = matches!(r, Ok(e) if e.slice_ended);
            if !event_handling_needed.is_null() {
                *event_handling_needed = false;
            }
            if !terminate_simulation.is_null() {
                *terminate_simulation = ended;
            }
            if !early_return.is_null() {
                *early_return = false;
            }
            if !last_successful_time.is_null() {
                *last_successful_time = i.model.time_s();
            }
            r.map(|_| FMI3_OK)
        })
    }
}

/// fmi3GetFMUState: a copy of the whole plant, its digests, inputs and outputs.
#[no_mangle]
pub unsafe extern "C" fn fmi3GetFMUState(
    instance: *mut c_void,
    state: *mut *mut c_void,
) -> Fmi3Status {
    unsafe {
        with(instance, "fmi3GetFMUState", |i| {
            if state.is_null() {
                return Err(FmuError("FMUState is null".into()));
            }
            let saved = i.model.save()?;
            if (*state).is_null() {
                *state = Box::into_raw(Box::new(saved)) as *mut c_void;
            } else {
                // A state given back to be overwritten: reuse it.
                let s = &mut *(*state as *mut Saved);
                *s = saved;
            }
            Ok(FMI3_OK)
        })
    }
}

/// fmi3SetFMUState.
#[no_mangle]
pub unsafe extern "C" fn fmi3SetFMUState(instance: *mut c_void, state: *mut c_void) -> Fmi3Status {
    unsafe {
        with(instance, "fmi3SetFMUState", |i| {
            if state.is_null() {
                return Err(FmuError("FMUState is null".into()));
            }
            let s = &*(state as *const Saved);
            i.model.restore(s)?;
            Ok(FMI3_OK)
        })
    }
}

/// fmi3FreeFMUState.
#[no_mangle]
pub unsafe extern "C" fn fmi3FreeFMUState(
    instance: *mut c_void,
    state: *mut *mut c_void,
) -> Fmi3Status {
    unsafe {
        with(instance, "fmi3FreeFMUState", |_| {
            if !state.is_null() && !(*state).is_null() {
                drop(Box::from_raw(*state as *mut Saved));
                *state = std::ptr::null_mut();
            }
            Ok(FMI3_OK)
        })
    }
}

/// fmi3EnterConfigurationMode, fmi3ExitConfigurationMode, fmi3EnterEventMode,
/// fmi3EnterStepMode, fmi3EvaluateDiscreteStates: not in this FMU (no structural parameters, no
/// event mode).
macro_rules! unsupported_instance_only {
    ($($name:ident),+) => {$(
        #[doc = concat!("`", stringify!($name), "`: not supported by this FMU.")]
        #[no_mangle]
        pub unsafe extern "C" fn $name(instance: *mut c_void) -> Fmi3Status {
            unsafe {
                with(instance, stringify!($name), |_| {
                    Err(FmuError("not supported by this FMU".into()))
                })
            }
        }
    )+};
}

unsupported_instance_only!(
    fmi3EnterConfigurationMode,
    fmi3ExitConfigurationMode,
    fmi3EnterEventMode,
    fmi3EnterStepMode,
    fmi3EvaluateDiscreteStates,
    fmi3EnterContinuousTimeMode
);

/// Functions with pointer and size arguments this FMU does not support: the arguments are not
/// read, so each is declared with the standard's argument count as opaque words.
macro_rules! unsupported {
    ($($name:ident($($a:ident),*)),+ $(,)?) => {$(
        #[doc = concat!("`", stringify!($name), "`: not supported by this FMU.")]
        #[no_mangle]
        pub unsafe extern "C" fn $name(instance: *mut c_void, $(_: $a),*) -> Fmi3Status {
            unsafe {
                with(instance, stringify!($name), |_| {
                    Err(FmuError("not supported by this FMU (it has no such variables or \
                                  feature)".into()))
                })
            }
        }
    )+};
}

type P = *const c_void;
type N = usize;

unsupported!(
    fmi3GetFloat32(P, N, P, N),
    fmi3SetFloat32(P, N, P, N),
    fmi3GetInt8(P, N, P, N),
    fmi3SetInt8(P, N, P, N),
    fmi3GetUInt8(P, N, P, N),
    fmi3SetUInt8(P, N, P, N),
    fmi3GetInt16(P, N, P, N),
    fmi3SetInt16(P, N, P, N),
    fmi3GetUInt16(P, N, P, N),
    fmi3SetUInt16(P, N, P, N),
    fmi3GetInt64(P, N, P, N),
    fmi3SetInt64(P, N, P, N),
    fmi3GetBoolean(P, N, P, N),
    fmi3SetBoolean(P, N, P, N),
    fmi3GetBinary(P, N, P, P, N),
    fmi3SetBinary(P, N, P, P, N),
    fmi3GetClock(P, N, P),
    fmi3SetClock(P, N, P),
    fmi3GetNumberOfVariableDependencies(u32, P),
    fmi3GetVariableDependencies(u32, P, P, P, P, N),
    fmi3SerializedFMUStateSize(P, P),
    fmi3SerializeFMUState(P, P, N),
    fmi3DeserializeFMUState(P, N, P),
    fmi3GetDirectionalDerivative(P, N, P, N, P, N, P, N),
    fmi3GetAdjointDerivative(P, N, P, N, P, N, P, N),
    fmi3GetIntervalDecimal(P, N, P, P),
    fmi3GetIntervalFraction(P, N, P, P, P),
    fmi3GetShiftDecimal(P, N, P),
    fmi3GetShiftFraction(P, N, P, P),
    fmi3SetIntervalDecimal(P, N, P),
    fmi3SetIntervalFraction(P, N, P, P),
    fmi3SetShiftDecimal(P, N, P),
    fmi3SetShiftFraction(P, N, P, P),
    fmi3UpdateDiscreteStates(P, P, P, P, P, P),
    fmi3GetOutputDerivatives(P, N, P, P, N),
    fmi3CompletedIntegratorStep(bool, P, P),
    fmi3SetTime(f64),
    fmi3SetContinuousStates(P, N),
    fmi3GetContinuousStateDerivatives(P, N),
    fmi3GetEventIndicators(P, N),
    fmi3GetContinuousStates(P, N),
    fmi3GetNominalsOfContinuousStates(P, N),
    fmi3GetNumberOfEventIndicators(P),
    fmi3GetNumberOfContinuousStates(P),
);

/// fmi3InstantiateModelExchange: this FMU is co-simulation only.
#[no_mangle]
pub extern "C" fn fmi3InstantiateModelExchange(
    _instance_name: *const c_char,
    _token: *const c_char,
    _resource_path: *const c_char,
    _visible: bool,
    _logging_on: bool,
    _env: *mut c_void,
    _log: LogMessageCallback,
) -> *mut c_void {
    std::ptr::null_mut()
}

/// fmi3InstantiateScheduledExecution: this FMU is co-simulation only.
#[no_mangle]
pub extern "C" fn fmi3InstantiateScheduledExecution(
    _instance_name: *const c_char,
    _token: *const c_char,
    _resource_path: *const c_char,
    _visible: bool,
    _logging_on: bool,
    _env: *mut c_void,
    _log: LogMessageCallback,
    _clock_update: *const c_void,
    _lock: *const c_void,
    _unlock: *const c_void,
) -> *mut c_void {
    std::ptr::null_mut()
}

/// fmi3ActivateModelPartition: this FMU is co-simulation only.
#[no_mangle]
pub unsafe extern "C" fn fmi3ActivateModelPartition(
    instance: *mut c_void,
    _clock_reference: u32,
    _activation_time: f64,
) -> Fmi3Status {
    unsafe {
        with(instance, "fmi3ActivateModelPartition", |_| {
            Err(FmuError("not supported by this FMU".into()))
        })
    }
}
