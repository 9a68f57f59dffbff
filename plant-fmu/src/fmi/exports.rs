//! The 75 `fmi3*` C symbols. Each one checks its pointers, catches any panic, and hands the work
//! to `Instance`; every failure returns fmi3Error with a message through logMessage.
//!
//! Safety contract (all functions): the pointers are what the FMI 3.0 standard says they are.
//! NULL pointers and wrong lengths are detected and rejected; dangling pointers cannot be.
#![allow(clippy::missing_safety_doc, clippy::too_many_arguments)]

use super::instance::{Instance, Interface, Mode, Snapshot};
use super::types::*;
use crate::model::Quadrotor;
use crate::model_description;
use std::ffi::{c_char, CStr};
use std::panic::{catch_unwind, AssertUnwindSafe};

type Inst = Instance<Quadrotor>;

fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = payload.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.clone()
    } else {
        "unknown panic".to_string()
    }
}

/// Runs `f` on the instance behind `instance`, turning errors and panics into fmi3Error + log.
fn guard(instance: Fmi3Instance, function: &str, f: impl FnOnce(&mut Inst) -> Result<(), String>) -> Fmi3Status {
    if instance.is_null() {
        eprintln!("quadrotor FMU: {function}: instance is NULL");
        return Fmi3Status::Error;
    }
    // SAFETY: a non-NULL instance is one we returned from fmi3Instantiate* (FMI contract).
    let inst = unsafe { &mut *(instance as *mut Inst) };
    match catch_unwind(AssertUnwindSafe(|| f(inst))) {
        Ok(Ok(())) => Fmi3Status::Ok,
        Ok(Err(message)) => {
            inst.log_error(function, &message);
            Fmi3Status::Error
        }
        Err(payload) => {
            let message = format!("internal error: {}", panic_message(payload.as_ref()));
            inst.mode = Mode::Failed;
            inst.log_error(function, &message);
            Fmi3Status::Error
        }
    }
}

unsafe fn slice<'a, T>(ptr: *const T, n: usize, what: &str) -> Result<&'a [T], String> {
    if n == 0 {
        Ok(&[])
    } else if ptr.is_null() {
        Err(format!("{what} is NULL but its length is {n}"))
    } else {
        Ok(std::slice::from_raw_parts(ptr, n))
    }
}

unsafe fn slice_mut<'a, T>(ptr: *mut T, n: usize, what: &str) -> Result<&'a mut [T], String> {
    if n == 0 {
        Ok(&mut [])
    } else if ptr.is_null() {
        Err(format!("{what} is NULL but its length is {n}"))
    } else {
        Ok(std::slice::from_raw_parts_mut(ptr, n))
    }
}

unsafe fn out<'a, T>(ptr: *mut T, what: &str) -> Result<&'a mut T, String> {
    ptr.as_mut().ok_or_else(|| format!("{what} is NULL"))
}

unsafe fn string(ptr: Fmi3String) -> Option<String> {
    (!ptr.is_null()).then(|| CStr::from_ptr(ptr).to_string_lossy().into_owned())
}

// ---------------------------------------------------------------- common functions

#[no_mangle]
pub extern "C" fn fmi3GetVersion() -> *const c_char {
    c"3.0".as_ptr()
}

#[no_mangle]
pub unsafe extern "C" fn fmi3SetDebugLogging(
    instance: Fmi3Instance,
    logging_on: Fmi3Boolean,
    n_categories: usize,
    categories: *const Fmi3String,
) -> Fmi3Status {
    guard(instance, "fmi3SetDebugLogging", |inst| {
        let cats = slice(categories, n_categories, "categories")?;
        let names = cats
            .iter()
            .map(|&c| string(c).ok_or_else(|| "a category is NULL".to_string()))
            .collect::<Result<Vec<_>, _>>()?;
        inst.set_debug_logging(logging_on, &names)
    })
}

unsafe fn instantiate(
    interface: Interface,
    instance_name: Fmi3String,
    token: Fmi3String,
    logging_on: bool,
    env: Fmi3InstanceEnvironment,
    log: Fmi3LogMessageCallback,
    extra_check: impl FnOnce() -> Result<(), String>,
) -> Fmi3Instance {
    let built = catch_unwind(AssertUnwindSafe(|| {
        let name = string(instance_name).unwrap_or_default();
        let inst = Box::new(Inst::new(name, interface, logging_on, log, env));
        let function = match interface {
            Interface::CoSimulation => "fmi3InstantiateCoSimulation",
            Interface::ModelExchange => "fmi3InstantiateModelExchange",
        };
        let check = || -> Result<(), String> {
            if instance_name.is_null() {
                return Err("instanceName is NULL".into());
            }
            let expected = model_description::instantiation_token();
            match string(token) {
                None => return Err("instantiationToken is NULL".into()),
                Some(t) if t != expected => {
                    return Err(format!("instantiationToken {t:?} does not match this binary's {expected:?}"))
                }
                Some(_) => {}
            }
            extra_check()
        };
        match check() {
            Ok(()) => {
                inst.log_event(&format!("instantiated for {interface:?}"));
                Box::into_raw(inst) as Fmi3Instance
            }
            Err(message) => {
                inst.log_error(function, &message);
                std::ptr::null_mut()
            }
        }
    }));
    built.unwrap_or(std::ptr::null_mut())
}

#[no_mangle]
pub unsafe extern "C" fn fmi3InstantiateModelExchange(
    instance_name: Fmi3String,
    instantiation_token: Fmi3String,
    _resource_path: Fmi3String,
    _visible: Fmi3Boolean,
    logging_on: Fmi3Boolean,
    instance_environment: Fmi3InstanceEnvironment,
    log_message: Fmi3LogMessageCallback,
) -> Fmi3Instance {
    instantiate(Interface::ModelExchange, instance_name, instantiation_token, logging_on, instance_environment, log_message, || Ok(()))
}

#[no_mangle]
pub unsafe extern "C" fn fmi3InstantiateCoSimulation(
    instance_name: Fmi3String,
    instantiation_token: Fmi3String,
    _resource_path: Fmi3String,
    _visible: Fmi3Boolean,
    logging_on: Fmi3Boolean,
    event_mode_used: Fmi3Boolean,
    early_return_allowed: Fmi3Boolean,
    _required_intermediate_variables: *const Fmi3ValueReference,
    n_required_intermediate_variables: usize,
    instance_environment: Fmi3InstanceEnvironment,
    log_message: Fmi3LogMessageCallback,
    _intermediate_update: OpaqueCallback,
) -> Fmi3Instance {
    instantiate(Interface::CoSimulation, instance_name, instantiation_token, logging_on, instance_environment, log_message, || {
        if event_mode_used {
            return Err("eventModeUsed = true, but this FMU declares hasEventMode = false".into());
        }
        if early_return_allowed {
            // Allowed by the standard: we simply never return early.
        }
        if n_required_intermediate_variables > 0 {
            return Err("intermediate variables are not provided by this FMU".into());
        }
        Ok(())
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi3InstantiateScheduledExecution(
    instance_name: Fmi3String,
    _instantiation_token: Fmi3String,
    _resource_path: Fmi3String,
    _visible: Fmi3Boolean,
    _logging_on: Fmi3Boolean,
    instance_environment: Fmi3InstanceEnvironment,
    log_message: Fmi3LogMessageCallback,
    _clock_update: OpaqueCallback,
    _lock_preemption: OpaqueCallback,
    _unlock_preemption: OpaqueCallback,
) -> Fmi3Instance {
    let _ = catch_unwind(AssertUnwindSafe(|| {
        let name = string(instance_name).unwrap_or_default();
        let inst = Inst::new(name, Interface::CoSimulation, true, log_message, instance_environment);
        inst.log_error("fmi3InstantiateScheduledExecution", "Scheduled Execution is not offered by this FMU");
    }));
    std::ptr::null_mut()
}

#[no_mangle]
pub unsafe extern "C" fn fmi3FreeInstance(instance: Fmi3Instance) {
    if instance.is_null() {
        return;
    }
    let _ = catch_unwind(AssertUnwindSafe(|| {
        // SAFETY: the instance came from Box::into_raw in `instantiate` and is freed once.
        drop(Box::from_raw(instance as *mut Inst));
    }));
}

#[no_mangle]
pub unsafe extern "C" fn fmi3EnterInitializationMode(
    instance: Fmi3Instance,
    _tolerance_defined: Fmi3Boolean,
    _tolerance: f64,
    start_time: f64,
    stop_time_defined: Fmi3Boolean,
    stop_time: f64,
) -> Fmi3Status {
    guard(instance, "fmi3EnterInitializationMode", |inst| {
        inst.enter_initialization(start_time, stop_time_defined.then_some(stop_time))
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi3ExitInitializationMode(instance: Fmi3Instance) -> Fmi3Status {
    guard(instance, "fmi3ExitInitializationMode", |inst| inst.exit_initialization())
}

#[no_mangle]
pub unsafe extern "C" fn fmi3EnterEventMode(instance: Fmi3Instance) -> Fmi3Status {
    guard(instance, "fmi3EnterEventMode", |inst| inst.enter_event_mode())
}

#[no_mangle]
pub unsafe extern "C" fn fmi3Terminate(instance: Fmi3Instance) -> Fmi3Status {
    guard(instance, "fmi3Terminate", |inst| inst.terminate())
}

#[no_mangle]
pub unsafe extern "C" fn fmi3Reset(instance: Fmi3Instance) -> Fmi3Status {
    guard(instance, "fmi3Reset", |inst| {
        inst.reset();
        Ok(())
    })
}

// ---------------------------------------------------------------- getters and setters

#[no_mangle]
pub unsafe extern "C" fn fmi3GetFloat64(
    instance: Fmi3Instance,
    vrs: *const Fmi3ValueReference,
    n_vrs: usize,
    values: *mut f64,
    n_values: usize,
) -> Fmi3Status {
    guard(instance, "fmi3GetFloat64", |inst| {
        let vrs = slice(vrs, n_vrs, "valueReferences")?;
        let values = slice_mut(values, n_values, "values")?;
        inst.get_float64(vrs, values)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi3SetFloat64(
    instance: Fmi3Instance,
    vrs: *const Fmi3ValueReference,
    n_vrs: usize,
    values: *const f64,
    n_values: usize,
) -> Fmi3Status {
    guard(instance, "fmi3SetFloat64", |inst| {
        let vrs = slice(vrs, n_vrs, "valueReferences")?;
        let values = slice(values, n_values, "values")?;
        inst.set_float64(vrs, values)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi3GetBoolean(
    instance: Fmi3Instance,
    vrs: *const Fmi3ValueReference,
    n_vrs: usize,
    values: *mut Fmi3Boolean,
    n_values: usize,
) -> Fmi3Status {
    guard(instance, "fmi3GetBoolean", |inst| {
        let vrs = slice(vrs, n_vrs, "valueReferences")?;
        let values = slice_mut(values, n_values, "values")?;
        inst.get_boolean(vrs, values)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi3SetBoolean(
    instance: Fmi3Instance,
    vrs: *const Fmi3ValueReference,
    n_vrs: usize,
    values: *const Fmi3Boolean,
    n_values: usize,
) -> Fmi3Status {
    guard(instance, "fmi3SetBoolean", |inst| {
        let vrs = slice(vrs, n_vrs, "valueReferences")?;
        let values = slice(values, n_values, "values")?;
        inst.set_boolean(vrs, values)
    })
}

/// Getters and setters of types the model has no variables of.
macro_rules! other_type_access {
    ($($get:ident, $set:ident, $t:ty, $name:literal;)*) => {$(
        #[no_mangle]
        pub unsafe extern "C" fn $get(
            instance: Fmi3Instance,
            vrs: *const Fmi3ValueReference,
            n_vrs: usize,
            _values: *mut $t,
            _n_values: usize,
        ) -> Fmi3Status {
            guard(instance, stringify!($get), |inst| inst.access_other_type($name, slice(vrs, n_vrs, "valueReferences")?, false))
        }

        #[no_mangle]
        pub unsafe extern "C" fn $set(
            instance: Fmi3Instance,
            vrs: *const Fmi3ValueReference,
            n_vrs: usize,
            _values: *const $t,
            _n_values: usize,
        ) -> Fmi3Status {
            guard(instance, stringify!($set), |inst| inst.access_other_type($name, slice(vrs, n_vrs, "valueReferences")?, true))
        }
    )*};
}

other_type_access! {
    fmi3GetFloat32, fmi3SetFloat32, f32, "Float32";
    fmi3GetInt8, fmi3SetInt8, i8, "Int8";
    fmi3GetUInt8, fmi3SetUInt8, u8, "UInt8";
    fmi3GetInt16, fmi3SetInt16, i16, "Int16";
    fmi3GetUInt16, fmi3SetUInt16, u16, "UInt16";
    fmi3GetInt32, fmi3SetInt32, i32, "Int32";
    fmi3GetUInt32, fmi3SetUInt32, u32, "UInt32";
    fmi3GetInt64, fmi3SetInt64, i64, "Int64";
    fmi3GetUInt64, fmi3SetUInt64, u64, "UInt64";
    fmi3GetString, fmi3SetString, Fmi3String, "String";
}

#[no_mangle]
pub unsafe extern "C" fn fmi3GetBinary(
    instance: Fmi3Instance,
    vrs: *const Fmi3ValueReference,
    n_vrs: usize,
    _value_sizes: *mut usize,
    _values: *mut Fmi3Binary,
    _n_values: usize,
) -> Fmi3Status {
    guard(instance, "fmi3GetBinary", |inst| inst.access_other_type("Binary", slice(vrs, n_vrs, "valueReferences")?, false))
}

#[no_mangle]
pub unsafe extern "C" fn fmi3SetBinary(
    instance: Fmi3Instance,
    vrs: *const Fmi3ValueReference,
    n_vrs: usize,
    _value_sizes: *const usize,
    _values: *const Fmi3Binary,
    _n_values: usize,
) -> Fmi3Status {
    guard(instance, "fmi3SetBinary", |inst| inst.access_other_type("Binary", slice(vrs, n_vrs, "valueReferences")?, true))
}

#[no_mangle]
pub unsafe extern "C" fn fmi3GetClock(
    instance: Fmi3Instance,
    vrs: *const Fmi3ValueReference,
    n_vrs: usize,
    _values: *mut Fmi3Clock,
) -> Fmi3Status {
    guard(instance, "fmi3GetClock", |inst| inst.access_other_type("Clock", slice(vrs, n_vrs, "valueReferences")?, false))
}

#[no_mangle]
pub unsafe extern "C" fn fmi3SetClock(
    instance: Fmi3Instance,
    vrs: *const Fmi3ValueReference,
    n_vrs: usize,
    _values: *const Fmi3Clock,
) -> Fmi3Status {
    guard(instance, "fmi3SetClock", |inst| inst.access_other_type("Clock", slice(vrs, n_vrs, "valueReferences")?, true))
}

// ---------------------------------------------------------------- not offered

/// Functions whose capability the modelDescription does not declare: fmi3Error with the reason.
macro_rules! not_offered {
    ($($name:ident($($arg:ident: $t:ty),*) => $why:literal;)*) => {$(
        #[no_mangle]
        pub unsafe extern "C" fn $name(instance: Fmi3Instance, $($arg: $t),*) -> Fmi3Status {
            $(let _ = $arg;)*
            guard(instance, stringify!($name), |_| Err($why.to_string()))
        }
    )*};
}

not_offered! {
    fmi3GetNumberOfVariableDependencies(_vr: Fmi3ValueReference, _n: *mut usize)
        => "variable dependencies are not provided (ModelStructure lists none: every output may depend on every input)";
    fmi3GetVariableDependencies(_dependent: Fmi3ValueReference, _element_dependent: *mut usize,
        _independents: *mut Fmi3ValueReference, _element_independents: *mut usize,
        _kinds: *mut Fmi3DependencyKind, _n: usize)
        => "variable dependencies are not provided (ModelStructure lists none: every output may depend on every input)";
    fmi3GetDirectionalDerivative(_unknowns: *const Fmi3ValueReference, _n_unknowns: usize,
        _knowns: *const Fmi3ValueReference, _n_knowns: usize, _seed: *const f64, _n_seed: usize,
        _sensitivity: *mut f64, _n_sensitivity: usize)
        => "directional derivatives are not provided (providesDirectionalDerivatives = false)";
    fmi3GetAdjointDerivative(_unknowns: *const Fmi3ValueReference, _n_unknowns: usize,
        _knowns: *const Fmi3ValueReference, _n_knowns: usize, _seed: *const f64, _n_seed: usize,
        _sensitivity: *mut f64, _n_sensitivity: usize)
        => "adjoint derivatives are not provided (providesAdjointDerivatives = false)";
    fmi3EnterConfigurationMode() => "this FMU has no structural parameters, so no configuration mode";
    fmi3ExitConfigurationMode() => "this FMU has no structural parameters, so no configuration mode";
    fmi3GetIntervalDecimal(_vrs: *const Fmi3ValueReference, _n: usize, _intervals: *mut f64,
        _qualifiers: *mut Fmi3IntervalQualifier) => "this FMU has no clocks";
    fmi3GetIntervalFraction(_vrs: *const Fmi3ValueReference, _n: usize, _counters: *mut u64,
        _resolutions: *mut u64, _qualifiers: *mut Fmi3IntervalQualifier) => "this FMU has no clocks";
    fmi3GetShiftDecimal(_vrs: *const Fmi3ValueReference, _n: usize, _shifts: *mut f64) => "this FMU has no clocks";
    fmi3GetShiftFraction(_vrs: *const Fmi3ValueReference, _n: usize, _counters: *mut u64,
        _resolutions: *mut u64) => "this FMU has no clocks";
    fmi3SetIntervalDecimal(_vrs: *const Fmi3ValueReference, _n: usize, _intervals: *const f64) => "this FMU has no clocks";
    fmi3SetIntervalFraction(_vrs: *const Fmi3ValueReference, _n: usize, _counters: *const u64,
        _resolutions: *const u64) => "this FMU has no clocks";
    fmi3SetShiftDecimal(_vrs: *const Fmi3ValueReference, _n: usize, _shifts: *const f64) => "this FMU has no clocks";
    fmi3SetShiftFraction(_vrs: *const Fmi3ValueReference, _n: usize, _counters: *const u64,
        _resolutions: *const u64) => "this FMU has no clocks";
    fmi3EvaluateDiscreteStates() => "providesEvaluateDiscreteStates = false: this FMU has no discrete states";
    fmi3EnterStepMode() => "Co-Simulation event mode is not offered (hasEventMode = false); the instance is in step mode after initialization";
    fmi3GetOutputDerivatives(_vrs: *const Fmi3ValueReference, _n: usize, _orders: *const i32,
        _values: *mut f64, _n_values: usize) => "output derivatives are not provided (maxOutputDerivativeOrder = 0)";
    fmi3ActivateModelPartition(_clock: Fmi3ValueReference, _time: f64) => "Scheduled Execution is not offered by this FMU";
}

// ---------------------------------------------------------------- FMU state

#[no_mangle]
pub unsafe extern "C" fn fmi3GetFMUState(instance: Fmi3Instance, state: *mut Fmi3FmuState) -> Fmi3Status {
    guard(instance, "fmi3GetFMUState", |inst| {
        let slot = out(state, "FMUState")?;
        let snapshot = inst.snapshot()?;
        if slot.is_null() {
            *slot = Box::into_raw(Box::new(snapshot)) as Fmi3FmuState;
        } else {
            // FMI: a non-NULL state is one of ours to overwrite.
            *(*slot as *mut Snapshot<Quadrotor>) = snapshot;
        }
        Ok(())
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi3SetFMUState(instance: Fmi3Instance, state: Fmi3FmuState) -> Fmi3Status {
    guard(instance, "fmi3SetFMUState", |inst| {
        let snapshot = (state as *const Snapshot<Quadrotor>).as_ref().ok_or("FMUState is NULL")?;
        inst.restore(snapshot);
        Ok(())
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi3FreeFMUState(instance: Fmi3Instance, state: *mut Fmi3FmuState) -> Fmi3Status {
    guard(instance, "fmi3FreeFMUState", |_| {
        let Some(slot) = state.as_mut() else { return Ok(()) };
        if !slot.is_null() {
            drop(Box::from_raw(*slot as *mut Snapshot<Quadrotor>));
            *slot = std::ptr::null_mut();
        }
        Ok(())
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi3SerializedFMUStateSize(instance: Fmi3Instance, state: Fmi3FmuState, size: *mut usize) -> Fmi3Status {
    guard(instance, "fmi3SerializedFMUStateSize", |inst| {
        let snapshot = (state as *const Snapshot<Quadrotor>).as_ref().ok_or("FMUState is NULL")?;
        *out(size, "size")? = inst.serialize(snapshot).len();
        Ok(())
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi3SerializeFMUState(
    instance: Fmi3Instance,
    state: Fmi3FmuState,
    serialized: *mut Fmi3Byte,
    size: usize,
) -> Fmi3Status {
    guard(instance, "fmi3SerializeFMUState", |inst| {
        let snapshot = (state as *const Snapshot<Quadrotor>).as_ref().ok_or("FMUState is NULL")?;
        let bytes = inst.serialize(snapshot);
        if size != bytes.len() {
            return Err(format!("size = {size}, fmi3SerializedFMUStateSize says {}", bytes.len()));
        }
        slice_mut(serialized, size, "serializedState")?.copy_from_slice(&bytes);
        Ok(())
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi3DeserializeFMUState(
    instance: Fmi3Instance,
    serialized: *const Fmi3Byte,
    size: usize,
    state: *mut Fmi3FmuState,
) -> Fmi3Status {
    guard(instance, "fmi3DeserializeFMUState", |inst| {
        let bytes = slice(serialized, size, "serializedState")?;
        let slot = out(state, "FMUState")?;
        let snapshot = inst.deserialize(bytes)?;
        if slot.is_null() {
            *slot = Box::into_raw(Box::new(snapshot)) as Fmi3FmuState;
        } else {
            *(*slot as *mut Snapshot<Quadrotor>) = snapshot;
        }
        Ok(())
    })
}

// ---------------------------------------------------------------- Model Exchange

#[no_mangle]
pub unsafe extern "C" fn fmi3UpdateDiscreteStates(
    instance: Fmi3Instance,
    discrete_states_need_update: *mut Fmi3Boolean,
    terminate_simulation: *mut Fmi3Boolean,
    nominals_changed: *mut Fmi3Boolean,
    values_changed: *mut Fmi3Boolean,
    next_event_time_defined: *mut Fmi3Boolean,
    next_event_time: *mut f64,
) -> Fmi3Status {
    guard(instance, "fmi3UpdateDiscreteStates", |inst| {
        inst.require_interface(Interface::ModelExchange)?;
        inst.require(&[Mode::Event])?;
        // No discrete states and no time events: nothing ever changes at an event.
        for flag in [discrete_states_need_update, terminate_simulation, nominals_changed, values_changed, next_event_time_defined] {
            if let Some(f) = flag.as_mut() {
                *f = false;
            }
        }
        if let Some(t) = next_event_time.as_mut() {
            *t = 0.0;
        }
        Ok(())
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi3EnterContinuousTimeMode(instance: Fmi3Instance) -> Fmi3Status {
    guard(instance, "fmi3EnterContinuousTimeMode", |inst| inst.enter_continuous_time_mode())
}

#[no_mangle]
pub unsafe extern "C" fn fmi3CompletedIntegratorStep(
    instance: Fmi3Instance,
    _no_set_fmu_state_prior: Fmi3Boolean,
    enter_event_mode: *mut Fmi3Boolean,
    terminate_simulation: *mut Fmi3Boolean,
) -> Fmi3Status {
    guard(instance, "fmi3CompletedIntegratorStep", |inst| {
        inst.require_interface(Interface::ModelExchange)?;
        inst.require(&[Mode::ContinuousTime])?;
        *out(enter_event_mode, "enterEventMode")? = false;
        *out(terminate_simulation, "terminateSimulation")? = false;
        Ok(())
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi3SetTime(instance: Fmi3Instance, time: f64) -> Fmi3Status {
    guard(instance, "fmi3SetTime", |inst| inst.set_time(time))
}

#[no_mangle]
pub unsafe extern "C" fn fmi3SetContinuousStates(instance: Fmi3Instance, x: *const f64, nx: usize) -> Fmi3Status {
    guard(instance, "fmi3SetContinuousStates", |inst| inst.set_continuous_states(slice(x, nx, "continuousStates")?))
}

#[no_mangle]
pub unsafe extern "C" fn fmi3GetContinuousStateDerivatives(instance: Fmi3Instance, dx: *mut f64, nx: usize) -> Fmi3Status {
    guard(instance, "fmi3GetContinuousStateDerivatives", |inst| inst.state_derivatives(slice_mut(dx, nx, "derivatives")?))
}

#[no_mangle]
pub unsafe extern "C" fn fmi3GetEventIndicators(instance: Fmi3Instance, _indicators: *mut f64, ni: usize) -> Fmi3Status {
    guard(instance, "fmi3GetEventIndicators", |inst| {
        inst.require_interface(Interface::ModelExchange)?;
        if ni != 0 {
            return Err(format!("nEventIndicators = {ni}, the model has none"));
        }
        Ok(())
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi3GetContinuousStates(instance: Fmi3Instance, x: *mut f64, nx: usize) -> Fmi3Status {
    guard(instance, "fmi3GetContinuousStates", |inst| inst.continuous_states(slice_mut(x, nx, "continuousStates")?))
}

#[no_mangle]
pub unsafe extern "C" fn fmi3GetNominalsOfContinuousStates(instance: Fmi3Instance, nominals: *mut f64, nx: usize) -> Fmi3Status {
    guard(instance, "fmi3GetNominalsOfContinuousStates", |inst| inst.state_nominals(slice_mut(nominals, nx, "nominals")?))
}

#[no_mangle]
pub unsafe extern "C" fn fmi3GetNumberOfEventIndicators(instance: Fmi3Instance, n: *mut usize) -> Fmi3Status {
    guard(instance, "fmi3GetNumberOfEventIndicators", |_| {
        *out(n, "nEventIndicators")? = 0;
        Ok(())
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi3GetNumberOfContinuousStates(instance: Fmi3Instance, n: *mut usize) -> Fmi3Status {
    guard(instance, "fmi3GetNumberOfContinuousStates", |_| {
        *out(n, "nContinuousStates")? = <Quadrotor as super::Model>::NUMBER_OF_STATES;
        Ok(())
    })
}

// ---------------------------------------------------------------- Co-Simulation

#[no_mangle]
pub unsafe extern "C" fn fmi3DoStep(
    instance: Fmi3Instance,
    current_communication_point: f64,
    communication_step_size: f64,
    _no_set_fmu_state_prior: Fmi3Boolean,
    event_handling_needed: *mut Fmi3Boolean,
    terminate_simulation: *mut Fmi3Boolean,
    early_return: *mut Fmi3Boolean,
    last_successful_time: *mut f64,
) -> Fmi3Status {
    guard(instance, "fmi3DoStep", |inst| {
        let event = out(event_handling_needed, "eventHandlingNeeded")?;
        let terminate = out(terminate_simulation, "terminateSimulation")?;
        let early = out(early_return, "earlyReturn")?;
        let last = out(last_successful_time, "lastSuccessfulTime")?;
        *event = false;
        *terminate = false;
        *early = false;
        *last = inst.time;
        *last = inst.do_step(current_communication_point, communication_step_size)?;
        Ok(())
    })
}
