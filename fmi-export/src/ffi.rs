//! The bodies of the 75 `fmi3*` functions, generic over the model. [`crate::export_fmi3!`] makes
//! one `extern "C"` symbol per method. Each one checks its pointers, catches any panic, and hands
//! the work to [`Instance`]; every failure returns fmi3Error with a message through logMessage.
//!
//! Safety contract of every method: the arrays and strings are what the FMI 3.0 standard says
//! they are (valid for the stated lengths). Instances and FMU states are not trusted: each is
//! looked up in [`crate::registry`] before it is read, so NULL, foreign, freed and corrupted ones
//! are refused with a message. NULL arrays and wrong lengths are refused too; a dangling array
//! pointer cannot be detected.
#![allow(clippy::missing_safety_doc, clippy::too_many_arguments)]

use crate::description;
use crate::instance::{FmiValue, Instance, Interface, LogCallback, Mode, Snapshot};
use crate::model::{Model, Refusal};
use crate::registry;
use crate::types::*;
use crate::variable::ValueType;
use std::ffi::{c_char, CStr};
use std::panic::{catch_unwind, AssertUnwindSafe};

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
pub(crate) fn guard<M: Model>(instance: Fmi3Instance, function: &str, f: impl FnOnce(&mut Instance<M>) -> Result<(), String>) -> Fmi3Status {
    if instance.is_null() {
        eprintln!("{}: {function}: instance is NULL", M::INFO.identifier);
        return Fmi3Status::Error;
    }
    if let Err(message) = registry::check_instance::<M>(instance as usize) {
        eprintln!("{}: {function}: {message}", M::INFO.identifier);
        return Fmi3Status::Error;
    }
    // SAFETY: the registry says this is a live instance this layer made for this model (boxed
    // in `instantiate`, not yet freed); the host calls one function of an instance at a time
    // (FMI contract), so the exclusive borrow is sound.
    let inst = unsafe { &mut *(instance as *mut Instance<M>) };
    match catch_unwind(AssertUnwindSafe(|| f(inst))) {
        Ok(Ok(())) if inst.take_warning() => Fmi3Status::Warning,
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

/// As [`guard`], for a call that may also be discarded (fmi3Discard: the instance is unchanged).
pub(crate) fn guard_refusal<M: Model>(instance: Fmi3Instance, function: &str, f: impl FnOnce(&mut Instance<M>) -> Result<(), Refusal>) -> Fmi3Status {
    let mut discarded = None;
    let status = guard::<M>(instance, function, |inst| match f(inst) {
        Ok(()) => Ok(()),
        Err(Refusal::Error(message)) => Err(message),
        Err(Refusal::Discard(message)) => {
            inst.log_discard(function, &message);
            discarded = Some(());
            Ok(())
        }
    });
    if discarded.is_some() {
        Fmi3Status::Discard
    } else {
        status
    }
}

/// `n` elements at `ptr` as a slice; NULL is fine only for an empty array.
///
/// # Safety
/// A non-NULL `ptr` points to `n` initialised, properly aligned `T` that stay valid and unaliased
/// for `'a` (the host's array, for the duration of the call).
pub(crate) unsafe fn slice<'a, T>(ptr: *const T, n: usize, what: &str) -> Result<&'a [T], String> {
    if n == 0 {
        Ok(&[])
    } else if ptr.is_null() {
        Err(format!("{what} is NULL but its length is {n}"))
    } else {
        // SAFETY: non-NULL with n elements, per this function's contract.
        Ok(unsafe { std::slice::from_raw_parts(ptr, n) })
    }
}

/// As [`slice`], writable.
///
/// # Safety
/// As [`slice`], and nothing else reads or writes the array for `'a`.
pub(crate) unsafe fn slice_mut<'a, T>(ptr: *mut T, n: usize, what: &str) -> Result<&'a mut [T], String> {
    if n == 0 {
        Ok(&mut [])
    } else if ptr.is_null() {
        Err(format!("{what} is NULL but its length is {n}"))
    } else {
        // SAFETY: non-NULL with n elements, exclusively ours for the call, per the contract.
        Ok(unsafe { std::slice::from_raw_parts_mut(ptr, n) })
    }
}

/// The host's out-parameter.
///
/// # Safety
/// A non-NULL `ptr` points to a writable `T` that nothing else uses during the call.
pub(crate) unsafe fn out<'a, T>(ptr: *mut T, what: &str) -> Result<&'a mut T, String> {
    // SAFETY: NULL is checked by as_mut; the rest is the contract.
    unsafe { ptr.as_mut() }.ok_or_else(|| format!("{what} is NULL"))
}

/// A host C string, lossily as UTF-8.
///
/// # Safety
/// A non-NULL `ptr` points to a NUL-terminated string valid for the call.
pub(crate) unsafe fn string(ptr: Fmi3String) -> Option<String> {
    // SAFETY: NUL-terminated per the contract; NULL is checked first.
    (!ptr.is_null()).then(|| unsafe { CStr::from_ptr(ptr) }.to_string_lossy().into_owned())
}

/// An FMU state of `inst`, borrowed: refused unless the registry knows it as a live state of
/// this very instance and its contents still have the checksum they were stored with.
pub(crate) fn snapshot<'a, M: Model>(inst: &Instance<M>, state: Fmi3FmuState) -> Result<&'a Snapshot<M>, String> {
    if state.is_null() {
        return Err("FMUState is NULL".into());
    }
    let stamped = registry::check_state::<M>(state as usize, owner(inst))?;
    // SAFETY: the registry says `state` is a live Snapshot<M> boxed by `store` for this
    // instance and not yet freed; nothing else borrows it during the call.
    let snapshot = unsafe { &*(state as *const Snapshot<M>) };
    if registry::checksum(&inst.serialize(snapshot)) != stamped {
        return Err(format!("FMU state {:#x} was changed since this FMU stored it (checksum differs)", state as usize));
    }
    Ok(snapshot)
}

/// The address an instance is known by in the registry (the pointer the host holds).
pub(crate) fn owner<M: Model>(inst: &Instance<M>) -> usize {
    inst as *const Instance<M> as usize
}

/// Stores `snapshot` in the host's FMU-state slot: a new registered box for NULL, else
/// overwrites the state there, which must be a live state of `inst`.
pub(crate) fn store<M: Model>(inst: &Instance<M>, slot: &mut Fmi3FmuState, snapshot: Snapshot<M>) -> Result<(), String> {
    let stamp = registry::checksum(&inst.serialize(&snapshot));
    if slot.is_null() {
        let state = Box::into_raw(Box::new(snapshot));
        registry::add_state::<M>(state as usize, owner(inst), stamp);
        *slot = state as Fmi3FmuState;
    } else {
        registry::check_state::<M>(*slot as usize, owner(inst))?;
        // SAFETY: the registry says `*slot` is a live Snapshot<M> boxed here for this instance;
        // FMI lets the host pass it back to be overwritten.
        unsafe { *(*slot as *mut Snapshot<M>) = snapshot };
        registry::restamp_state(*slot as usize, stamp);
    }
    Ok(())
}

/// fmi3FreeInstance / fmi2FreeInstance (`function`): frees a live instance and the states it
/// still has; anything else is refused on stderr (the call returns nothing) and nothing freed.
pub(crate) fn free<M: Model>(instance: Fmi3Instance, function: &str) {
    if instance.is_null() {
        return;
    }
    let _ = catch_unwind(AssertUnwindSafe(|| match registry::remove_instance::<M>(instance as usize) {
        Ok(states) => {
            for state in states {
                // SAFETY: the registry held it as a live state boxed by `store`; it is
                // forgotten now, so this is its one free.
                drop(unsafe { Box::from_raw(state as *mut Snapshot<M>) });
            }
            // SAFETY: the registry held it as a live instance boxed in `instantiate`; it is
            // forgotten now, so this is its one free.
            drop(unsafe { Box::from_raw(instance as *mut Instance<M>) });
        }
        Err(message) => eprintln!("{}: {function}: {message}; nothing freed", M::INFO.identifier),
    }));
}

/// fmi3FreeFMUState / fmi2FreeFMUstate (`function`): frees a live state of the instance.
///
/// # Safety
/// `state` is NULL or the host's writable slot (contract).
pub(crate) unsafe fn free_state<M: Model>(instance: Fmi3Instance, function: &str, state: *mut Fmi3FmuState) -> Fmi3Status {
    guard::<M>(instance, function, |inst| {
        // SAFETY: the host's slot or NULL (this function's contract).
        let Some(slot) = (unsafe { state.as_mut() }) else { return Ok(()) };
        if !slot.is_null() {
            registry::remove_state::<M>(*slot as usize, owner(inst))?;
            // SAFETY: the registry held it as a live state boxed by `store`; it is forgotten
            // now, so this is its one free.
            drop(unsafe { Box::from_raw(*slot as *mut Snapshot<M>) });
            *slot = std::ptr::null_mut();
        }
        Ok(())
    })
}

/// # Safety
/// As the module's contract.
pub(crate) unsafe fn instantiate<M: Model>(
    function: &str,
    interface: Interface,
    instance_name: Fmi3String,
    token: Fmi3String,
    logging_on: bool,
    env: Fmi3InstanceEnvironment,
    log: LogCallback,
    extra_check: impl FnOnce() -> Result<(), String>,
) -> Fmi3Instance {
    let built = catch_unwind(AssertUnwindSafe(|| {
        // SAFETY: the host's strings, NUL-terminated or NULL (contract).
        let name = unsafe { string(instance_name) }.unwrap_or_default();
        // SAFETY: the host's argument, valid as the FMI contract says (see the module doc).
        let given_token = unsafe { string(token) };
        let inst = Box::new(Instance::<M>::new(name, interface, logging_on, log, env));
        let check = || -> Result<(), String> {
            let offered = match interface {
                Interface::CoSimulation => M::CAPABILITIES.co_simulation,
                Interface::ModelExchange => M::CAPABILITIES.model_exchange,
            };
            if !offered {
                return Err(format!("{interface:?} is not offered by this FMU"));
            }
            if instance_name.is_null() {
                return Err("instanceName is NULL".into());
            }
            let expected = description::instantiation_token::<M>();
            let what = if function.starts_with("fmi2") { "fmuGUID" } else { "instantiationToken" };
            match given_token {
                None => return Err(format!("{what} is NULL")),
                Some(t) if t != expected => return Err(format!("{what} {t:?} does not match this binary's {expected:?}")),
                Some(_) => {}
            }
            extra_check()
        };
        match check() {
            Ok(()) => {
                inst.log_event(&format!("instantiated for {interface:?}"));
                let instance = Box::into_raw(inst);
                registry::add_instance::<M>(instance as usize);
                instance as Fmi3Instance
            }
            Err(message) => {
                inst.log_error(function, &message);
                std::ptr::null_mut()
            }
        }
    }));
    built.unwrap_or(std::ptr::null_mut())
}

/// What `export_fmi3!` exports, as methods of every model (`impl<M: Model> Exports for M`).
pub trait Exports: Model {
    // ------------------------------------------------------------ common functions

    unsafe fn get_version() -> *const c_char {
        c"3.0".as_ptr()
    }

    unsafe fn set_debug_logging(instance: Fmi3Instance, logging_on: Fmi3Boolean, n: usize, categories: *const Fmi3String) -> Fmi3Status {
        guard::<Self>(instance, "fmi3SetDebugLogging", |inst| {
            // SAFETY: the host's array of n strings (contract).
            let cats = unsafe { slice(categories, n, "categories") }?;
            let names = cats
                .iter()
                // SAFETY: each element is a host string or NULL (contract).
                .map(|&c| unsafe { string(c) }.ok_or_else(|| "a category is NULL".to_string()))
                .collect::<Result<Vec<_>, _>>()?;
            inst.set_debug_logging(logging_on, &names)
        })
    }

    unsafe fn instantiate_model_exchange(
        name: Fmi3String,
        token: Fmi3String,
        _resources: Fmi3String,
        _visible: Fmi3Boolean,
        logging_on: Fmi3Boolean,
        env: Fmi3InstanceEnvironment,
        log: Fmi3LogMessageCallback,
    ) -> Fmi3Instance {
        // SAFETY: the host's arguments, passed on (contract).
        unsafe {
            instantiate::<Self>("fmi3InstantiateModelExchange", Interface::ModelExchange, name, token, logging_on, env, LogCallback::Fmi3(log), || Ok(()))
        }
    }

    unsafe fn instantiate_co_simulation(
        name: Fmi3String,
        token: Fmi3String,
        _resources: Fmi3String,
        _visible: Fmi3Boolean,
        logging_on: Fmi3Boolean,
        event_mode_used: Fmi3Boolean,
        _early_return_allowed: Fmi3Boolean,
        _required: *const Fmi3ValueReference,
        n_required: usize,
        env: Fmi3InstanceEnvironment,
        log: Fmi3LogMessageCallback,
        _intermediate: OpaqueCallback,
    ) -> Fmi3Instance {
        // Early return allowed is fine by the standard: we simply never return early.
        let extra = || {
            if event_mode_used {
                return Err("eventModeUsed = true, but this FMU declares hasEventMode = false".to_string());
            }
            if n_required > 0 {
                return Err(description::why_not("providesIntermediateUpdate").to_string());
            }
            Ok(())
        };
        // SAFETY: the host's arguments, passed on (contract).
        unsafe { instantiate::<Self>("fmi3InstantiateCoSimulation", Interface::CoSimulation, name, token, logging_on, env, LogCallback::Fmi3(log), extra) }
    }

    unsafe fn instantiate_scheduled_execution(
        name: Fmi3String,
        _token: Fmi3String,
        _resources: Fmi3String,
        _visible: Fmi3Boolean,
        _logging_on: Fmi3Boolean,
        env: Fmi3InstanceEnvironment,
        log: Fmi3LogMessageCallback,
        _clock_update: OpaqueCallback,
        _lock: OpaqueCallback,
        _unlock: OpaqueCallback,
    ) -> Fmi3Instance {
        let _ = catch_unwind(AssertUnwindSafe(|| {
            // SAFETY: the host's string or NULL (contract).
            let name = unsafe { string(name) }.unwrap_or_default();
            let inst = Instance::<Self>::new(name, Interface::CoSimulation, true, LogCallback::Fmi3(log), env);
            inst.log_error("fmi3InstantiateScheduledExecution", "Scheduled Execution is not offered by this FMU");
        }));
        std::ptr::null_mut()
    }

    unsafe fn free_instance(instance: Fmi3Instance) {
        free::<Self>(instance, "fmi3FreeInstance");
    }

    unsafe fn enter_initialization_mode(
        instance: Fmi3Instance,
        _tolerance_defined: Fmi3Boolean,
        _tolerance: f64,
        start_time: f64,
        stop_time_defined: Fmi3Boolean,
        stop_time: f64,
    ) -> Fmi3Status {
        guard::<Self>(instance, "fmi3EnterInitializationMode", |inst| inst.enter_initialization(start_time, stop_time_defined.then_some(stop_time)))
    }

    unsafe fn exit_initialization_mode(instance: Fmi3Instance) -> Fmi3Status {
        guard::<Self>(instance, "fmi3ExitInitializationMode", |inst| inst.exit_initialization())
    }

    unsafe fn enter_event_mode(instance: Fmi3Instance) -> Fmi3Status {
        guard::<Self>(instance, "fmi3EnterEventMode", |inst| inst.enter_event_mode())
    }

    unsafe fn terminate(instance: Fmi3Instance) -> Fmi3Status {
        guard::<Self>(instance, "fmi3Terminate", |inst| inst.terminate())
    }

    unsafe fn reset(instance: Fmi3Instance) -> Fmi3Status {
        guard::<Self>(instance, "fmi3Reset", |inst| {
            inst.reset();
            Ok(())
        })
    }

    // ------------------------------------------------------------ getters and setters

    unsafe fn get_values<T: FmiValue>(instance: Fmi3Instance, vrs: *const Fmi3ValueReference, n_vrs: usize, values: *mut T, n: usize) -> Fmi3Status {
        guard_refusal::<Self>(instance, T::VALUE_TYPE.fmi3_accessor(false), |inst| {
            // SAFETY: the host's arrays of the stated lengths (contract).
            let vrs = unsafe { slice(vrs, n_vrs, "valueReferences") }?;
            // SAFETY: the host's argument, valid as the FMI contract says (see the module doc).
            let values = unsafe { slice_mut(values, n, "values") }?;
            inst.get(vrs, values)
        })
    }

    unsafe fn set_values<T: FmiValue>(instance: Fmi3Instance, vrs: *const Fmi3ValueReference, n_vrs: usize, values: *const T, n: usize) -> Fmi3Status {
        guard::<Self>(instance, T::VALUE_TYPE.fmi3_accessor(true), |inst| {
            // SAFETY: the host's arrays of the stated lengths (contract).
            let vrs = unsafe { slice(vrs, n_vrs, "valueReferences") }?;
            // SAFETY: the host's argument, valid as the FMI contract says (see the module doc).
            let values = unsafe { slice(values, n, "values") }?;
            inst.set(vrs, values)
        })
    }

    unsafe fn get_strings(instance: Fmi3Instance, vrs: *const Fmi3ValueReference, n_vrs: usize, _v: *mut Fmi3String, _n: usize) -> Fmi3Status {
        // SAFETY: the host's array (contract).
        guard::<Self>(instance, "fmi3GetString", |inst| inst.access_other_type(ValueType::String, unsafe { slice(vrs, n_vrs, "valueReferences") }?, false))
    }

    unsafe fn set_strings(instance: Fmi3Instance, vrs: *const Fmi3ValueReference, n_vrs: usize, _v: *const Fmi3String, _n: usize) -> Fmi3Status {
        // SAFETY: the host's array (contract).
        guard::<Self>(instance, "fmi3SetString", |inst| inst.access_other_type(ValueType::String, unsafe { slice(vrs, n_vrs, "valueReferences") }?, true))
    }

    unsafe fn get_binary(
        instance: Fmi3Instance,
        vrs: *const Fmi3ValueReference,
        n_vrs: usize,
        _sizes: *mut usize,
        _v: *mut Fmi3Binary,
        _n: usize,
    ) -> Fmi3Status {
        // SAFETY: the host's array (contract).
        guard::<Self>(instance, "fmi3GetBinary", |inst| inst.access_other_type(ValueType::Binary, unsafe { slice(vrs, n_vrs, "valueReferences") }?, false))
    }

    unsafe fn set_binary(
        instance: Fmi3Instance,
        vrs: *const Fmi3ValueReference,
        n_vrs: usize,
        _sizes: *const usize,
        _v: *const Fmi3Binary,
        _n: usize,
    ) -> Fmi3Status {
        // SAFETY: the host's array (contract).
        guard::<Self>(instance, "fmi3SetBinary", |inst| inst.access_other_type(ValueType::Binary, unsafe { slice(vrs, n_vrs, "valueReferences") }?, true))
    }

    unsafe fn get_clock(instance: Fmi3Instance, vrs: *const Fmi3ValueReference, n_vrs: usize, _v: *mut Fmi3Clock) -> Fmi3Status {
        // SAFETY: the host's array (contract).
        guard::<Self>(instance, "fmi3GetClock", |inst| inst.access_other_type(ValueType::Clock, unsafe { slice(vrs, n_vrs, "valueReferences") }?, false))
    }

    unsafe fn set_clock(instance: Fmi3Instance, vrs: *const Fmi3ValueReference, n_vrs: usize, _v: *const Fmi3Clock) -> Fmi3Status {
        // SAFETY: the host's array (contract).
        guard::<Self>(instance, "fmi3SetClock", |inst| inst.access_other_type(ValueType::Clock, unsafe { slice(vrs, n_vrs, "valueReferences") }?, true))
    }

    // ------------------------------------------------------------ dependencies

    unsafe fn get_number_of_variable_dependencies(instance: Fmi3Instance, vr: Fmi3ValueReference, n: *mut usize) -> Fmi3Status {
        guard::<Self>(instance, "fmi3GetNumberOfVariableDependencies", |_| {
            let deps = description::dependency_vrs::<Self>(vr)?;
            // SAFETY: the host's out-parameter (contract).
            *unsafe { out(n, "nDependencies") }? = deps.len();
            Ok(())
        })
    }

    unsafe fn get_variable_dependencies(
        instance: Fmi3Instance,
        dependent: Fmi3ValueReference,
        element_dependent: *mut usize,
        independents: *mut Fmi3ValueReference,
        element_independents: *mut usize,
        kinds: *mut Fmi3DependencyKind,
        n: usize,
    ) -> Fmi3Status {
        guard::<Self>(instance, "fmi3GetVariableDependencies", |_| {
            let deps = description::dependency_vrs::<Self>(dependent)?;
            if n != deps.len() {
                return Err(format!("nDependencies = {n}, but value reference {dependent} has {} (fmi3GetNumberOfVariableDependencies)", deps.len()));
            }
            // SAFETY: the host's arrays of n elements (contract).
            let (elements, vrs, their_elements, kinds) = unsafe {
                (
                    slice_mut(element_dependent, n, "elementIndicesOfDependent")?,
                    slice_mut(independents, n, "independents")?,
                    slice_mut(element_independents, n, "elementIndicesOfIndependents")?,
                    slice_mut(kinds, n, "dependencyKinds")?,
                )
            };
            for (i, vr) in deps.into_iter().enumerate() {
                // Scalars only: element index 0 means "the whole variable".
                (elements[i], vrs[i], their_elements[i], kinds[i]) = (0, vr, 0, FMI3_DEPENDENT);
            }
            Ok(())
        })
    }

    // ------------------------------------------------------------ never offered

    unsafe fn get_directional_derivative(
        instance: Fmi3Instance,
        _unknowns: *const Fmi3ValueReference,
        _n_unknowns: usize,
        _knowns: *const Fmi3ValueReference,
        _n_knowns: usize,
        _seed: *const f64,
        _n_seed: usize,
        _sensitivity: *mut f64,
        _n_sensitivity: usize,
    ) -> Fmi3Status {
        refuse::<Self>(instance, "fmi3GetDirectionalDerivative", description::why_not("providesDirectionalDerivatives"))
    }

    unsafe fn get_adjoint_derivative(
        instance: Fmi3Instance,
        _unknowns: *const Fmi3ValueReference,
        _n_unknowns: usize,
        _knowns: *const Fmi3ValueReference,
        _n_knowns: usize,
        _seed: *const f64,
        _n_seed: usize,
        _sensitivity: *mut f64,
        _n_sensitivity: usize,
    ) -> Fmi3Status {
        refuse::<Self>(instance, "fmi3GetAdjointDerivative", description::why_not("providesAdjointDerivatives"))
    }

    unsafe fn enter_configuration_mode(instance: Fmi3Instance) -> Fmi3Status {
        refuse::<Self>(instance, "fmi3EnterConfigurationMode", "this FMU has no structural parameters, so no configuration mode")
    }

    unsafe fn exit_configuration_mode(instance: Fmi3Instance) -> Fmi3Status {
        refuse::<Self>(instance, "fmi3ExitConfigurationMode", "this FMU has no structural parameters, so no configuration mode")
    }

    unsafe fn get_interval_decimal(
        instance: Fmi3Instance,
        _vrs: *const Fmi3ValueReference,
        _n: usize,
        _i: *mut f64,
        _q: *mut Fmi3IntervalQualifier,
    ) -> Fmi3Status {
        refuse::<Self>(instance, "fmi3GetIntervalDecimal", NO_CLOCKS)
    }

    unsafe fn get_interval_fraction(
        instance: Fmi3Instance,
        _vrs: *const Fmi3ValueReference,
        _n: usize,
        _c: *mut u64,
        _r: *mut u64,
        _q: *mut Fmi3IntervalQualifier,
    ) -> Fmi3Status {
        refuse::<Self>(instance, "fmi3GetIntervalFraction", NO_CLOCKS)
    }

    unsafe fn get_shift_decimal(instance: Fmi3Instance, _vrs: *const Fmi3ValueReference, _n: usize, _s: *mut f64) -> Fmi3Status {
        refuse::<Self>(instance, "fmi3GetShiftDecimal", NO_CLOCKS)
    }

    unsafe fn get_shift_fraction(instance: Fmi3Instance, _vrs: *const Fmi3ValueReference, _n: usize, _c: *mut u64, _r: *mut u64) -> Fmi3Status {
        refuse::<Self>(instance, "fmi3GetShiftFraction", NO_CLOCKS)
    }

    unsafe fn set_interval_decimal(instance: Fmi3Instance, _vrs: *const Fmi3ValueReference, _n: usize, _i: *const f64) -> Fmi3Status {
        refuse::<Self>(instance, "fmi3SetIntervalDecimal", NO_CLOCKS)
    }

    unsafe fn set_interval_fraction(instance: Fmi3Instance, _vrs: *const Fmi3ValueReference, _n: usize, _c: *const u64, _r: *const u64) -> Fmi3Status {
        refuse::<Self>(instance, "fmi3SetIntervalFraction", NO_CLOCKS)
    }

    unsafe fn set_shift_decimal(instance: Fmi3Instance, _vrs: *const Fmi3ValueReference, _n: usize, _s: *const f64) -> Fmi3Status {
        refuse::<Self>(instance, "fmi3SetShiftDecimal", NO_CLOCKS)
    }

    unsafe fn set_shift_fraction(instance: Fmi3Instance, _vrs: *const Fmi3ValueReference, _n: usize, _c: *const u64, _r: *const u64) -> Fmi3Status {
        refuse::<Self>(instance, "fmi3SetShiftFraction", NO_CLOCKS)
    }

    unsafe fn evaluate_discrete_states(instance: Fmi3Instance) -> Fmi3Status {
        refuse::<Self>(instance, "fmi3EvaluateDiscreteStates", description::why_not("providesEvaluateDiscreteStates"))
    }

    unsafe fn enter_step_mode(instance: Fmi3Instance) -> Fmi3Status {
        refuse::<Self>(instance, "fmi3EnterStepMode", description::why_not("hasEventMode"))
    }

    unsafe fn get_output_derivatives(
        instance: Fmi3Instance,
        _vrs: *const Fmi3ValueReference,
        _n_vrs: usize,
        _orders: *const i32,
        _values: *mut f64,
        _n_values: usize,
    ) -> Fmi3Status {
        refuse::<Self>(instance, "fmi3GetOutputDerivatives", "output derivatives are not provided (maxOutputDerivativeOrder = 0)")
    }

    unsafe fn activate_model_partition(instance: Fmi3Instance, _clock: Fmi3ValueReference, _time: f64) -> Fmi3Status {
        refuse::<Self>(instance, "fmi3ActivateModelPartition", "Scheduled Execution is not offered by this FMU")
    }

    // ------------------------------------------------------------ FMU state

    unsafe fn get_fmu_state(instance: Fmi3Instance, state: *mut Fmi3FmuState) -> Fmi3Status {
        guard::<Self>(instance, "fmi3GetFMUState", |inst| {
            require_state_capability::<Self>()?;
            // SAFETY: the host's out-parameter (contract).
            let slot = unsafe { out(state, "FMUState") }?;
            let snapshot = inst.snapshot()?;
            store(inst, slot, snapshot)
        })
    }

    unsafe fn set_fmu_state(instance: Fmi3Instance, state: Fmi3FmuState) -> Fmi3Status {
        guard::<Self>(instance, "fmi3SetFMUState", |inst| {
            require_state_capability::<Self>()?;
            let snapshot = snapshot(inst, state)?;
            inst.restore(snapshot);
            Ok(())
        })
    }

    unsafe fn free_fmu_state(instance: Fmi3Instance, state: *mut Fmi3FmuState) -> Fmi3Status {
        // SAFETY: the host's slot or NULL (contract).
        unsafe { free_state::<Self>(instance, "fmi3FreeFMUState", state) }
    }

    unsafe fn serialized_fmu_state_size(instance: Fmi3Instance, state: Fmi3FmuState, size: *mut usize) -> Fmi3Status {
        guard::<Self>(instance, "fmi3SerializedFMUStateSize", |inst| {
            require_serialize_capability::<Self>()?;
            let snapshot = snapshot(inst, state)?;
            // SAFETY: the host's argument, valid as the FMI contract says (see the module doc).
            *unsafe { out(size, "size") }? = inst.serialize(snapshot).len();
            Ok(())
        })
    }

    unsafe fn serialize_fmu_state(instance: Fmi3Instance, state: Fmi3FmuState, serialized: *mut Fmi3Byte, size: usize) -> Fmi3Status {
        guard::<Self>(instance, "fmi3SerializeFMUState", |inst| {
            require_serialize_capability::<Self>()?;
            let snapshot = snapshot(inst, state)?;
            let bytes = inst.serialize(snapshot);
            if size != bytes.len() {
                return Err(format!("size = {size}, fmi3SerializedFMUStateSize says {}", bytes.len()));
            }
            // SAFETY: the host's buffer of `size` bytes (contract).
            unsafe { slice_mut(serialized, size, "serializedState") }?.copy_from_slice(&bytes);
            Ok(())
        })
    }

    unsafe fn deserialize_fmu_state(instance: Fmi3Instance, serialized: *const Fmi3Byte, size: usize, state: *mut Fmi3FmuState) -> Fmi3Status {
        guard::<Self>(instance, "fmi3DeserializeFMUState", |inst| {
            require_serialize_capability::<Self>()?;
            // SAFETY: the host's buffer of `size` bytes and its out-parameter (contract).
            let bytes = unsafe { slice(serialized, size, "serializedState") }?;
            // SAFETY: the host's argument, valid as the FMI contract says (see the module doc).
            let slot = unsafe { out(state, "FMUState") }?;
            let snapshot = inst.deserialize(bytes)?;
            store(inst, slot, snapshot)
        })
    }

    // ------------------------------------------------------------ Model Exchange

    unsafe fn update_discrete_states(
        instance: Fmi3Instance,
        discrete_states_need_update: *mut Fmi3Boolean,
        terminate_simulation: *mut Fmi3Boolean,
        nominals_changed: *mut Fmi3Boolean,
        values_changed: *mut Fmi3Boolean,
        next_event_time_defined: *mut Fmi3Boolean,
        next_event_time: *mut f64,
    ) -> Fmi3Status {
        guard::<Self>(instance, "fmi3UpdateDiscreteStates", |inst| {
            inst.update_discrete_states()?;
            // The discrete variables settle in one update, no time events, no continuous state
            // ever re-initialized.
            for flag in [discrete_states_need_update, terminate_simulation, nominals_changed, values_changed, next_event_time_defined] {
                // SAFETY: the host's out-parameters or NULL (contract; FMI lets them be NULL).
                if let Some(f) = unsafe { flag.as_mut() } {
                    *f = false;
                }
            }
            // SAFETY: as above.
            if let Some(t) = unsafe { next_event_time.as_mut() } {
                *t = 0.0;
            }
            Ok(())
        })
    }

    unsafe fn enter_continuous_time_mode(instance: Fmi3Instance) -> Fmi3Status {
        guard::<Self>(instance, "fmi3EnterContinuousTimeMode", |inst| inst.enter_continuous_time_mode())
    }

    unsafe fn completed_integrator_step(
        instance: Fmi3Instance,
        _no_set_prior: Fmi3Boolean,
        enter_event_mode: *mut Fmi3Boolean,
        terminate_simulation: *mut Fmi3Boolean,
    ) -> Fmi3Status {
        guard::<Self>(instance, "fmi3CompletedIntegratorStep", |inst| {
            inst.require_interface(Interface::ModelExchange)?;
            inst.require(&[Mode::ContinuousTime])?;
            // SAFETY: the host's out-parameters (contract).
            *unsafe { out(enter_event_mode, "enterEventMode") }? = false;
            // SAFETY: the host's argument, valid as the FMI contract says (see the module doc).
            *unsafe { out(terminate_simulation, "terminateSimulation") }? = false;
            Ok(())
        })
    }

    unsafe fn set_time(instance: Fmi3Instance, time: f64) -> Fmi3Status {
        guard::<Self>(instance, "fmi3SetTime", |inst| inst.set_time(time))
    }

    unsafe fn set_continuous_states(instance: Fmi3Instance, x: *const f64, nx: usize) -> Fmi3Status {
        // SAFETY: the host's array of nx values (contract).
        guard::<Self>(instance, "fmi3SetContinuousStates", |inst| inst.set_continuous_states(unsafe { slice(x, nx, "continuousStates") }?))
    }

    unsafe fn get_continuous_state_derivatives(instance: Fmi3Instance, dx: *mut f64, nx: usize) -> Fmi3Status {
        // SAFETY: the host's array of nx values (contract).
        guard_refusal::<Self>(instance, "fmi3GetContinuousStateDerivatives", |inst| inst.state_derivatives(unsafe { slice_mut(dx, nx, "derivatives") }?))
    }

    unsafe fn get_event_indicators(instance: Fmi3Instance, indicators: *mut f64, ni: usize) -> Fmi3Status {
        // SAFETY: the host's array of ni values (contract).
        guard_refusal::<Self>(instance, "fmi3GetEventIndicators", |inst| inst.event_indicators(unsafe { slice_mut(indicators, ni, "eventIndicators") }?))
    }

    unsafe fn get_continuous_states(instance: Fmi3Instance, x: *mut f64, nx: usize) -> Fmi3Status {
        // SAFETY: the host's array of nx values (contract).
        guard::<Self>(instance, "fmi3GetContinuousStates", |inst| inst.continuous_states(unsafe { slice_mut(x, nx, "continuousStates") }?))
    }

    unsafe fn get_nominals_of_continuous_states(instance: Fmi3Instance, nominals: *mut f64, nx: usize) -> Fmi3Status {
        // SAFETY: the host's array of nx values (contract).
        guard::<Self>(instance, "fmi3GetNominalsOfContinuousStates", |inst| inst.state_nominals(unsafe { slice_mut(nominals, nx, "nominals") }?))
    }

    unsafe fn get_number_of_event_indicators(instance: Fmi3Instance, n: *mut usize) -> Fmi3Status {
        guard::<Self>(instance, "fmi3GetNumberOfEventIndicators", |_| {
            // SAFETY: the host's out-parameter (contract).
            *unsafe { out(n, "nEventIndicators") }? = Instance::<Self>::number_of_event_indicators();
            Ok(())
        })
    }

    unsafe fn get_number_of_continuous_states(instance: Fmi3Instance, n: *mut usize) -> Fmi3Status {
        guard::<Self>(instance, "fmi3GetNumberOfContinuousStates", |_| {
            // SAFETY: the host's out-parameter (contract).
            *unsafe { out(n, "nContinuousStates") }? = Self::NUMBER_OF_STATES;
            Ok(())
        })
    }

    // ------------------------------------------------------------ Co-Simulation

    unsafe fn do_step(
        instance: Fmi3Instance,
        current: f64,
        step: f64,
        _no_set_prior: Fmi3Boolean,
        event_handling_needed: *mut Fmi3Boolean,
        terminate_simulation: *mut Fmi3Boolean,
        early_return: *mut Fmi3Boolean,
        last_successful_time: *mut f64,
    ) -> Fmi3Status {
        guard_refusal::<Self>(instance, "fmi3DoStep", |inst| {
            // SAFETY: the host's out-parameters (contract).
            let event = unsafe { out(event_handling_needed, "eventHandlingNeeded") }?;
            // SAFETY: the host's argument, valid as the FMI contract says (see the module doc).
            let terminate = unsafe { out(terminate_simulation, "terminateSimulation") }?;
            // SAFETY: the host's argument, valid as the FMI contract says (see the module doc).
            let early = unsafe { out(early_return, "earlyReturn") }?;
            // SAFETY: the host's argument, valid as the FMI contract says (see the module doc).
            let last = unsafe { out(last_successful_time, "lastSuccessfulTime") }?;
            *event = false;
            *terminate = false;
            *early = false;
            *last = inst.time;
            *last = inst.do_step(current, step)?;
            Ok(())
        })
    }
}

impl<M: Model> Exports for M {}

const NO_CLOCKS: &str = "this FMU has no clocks";

/// fmi3DependencyKind fmi3Dependent: every dependency this layer declares is of this kind.
const FMI3_DEPENDENT: Fmi3DependencyKind = 5;

/// A function behind a capability this FMU does not declare: fmi3Error with the reason.
pub(crate) fn refuse<M: Model>(instance: Fmi3Instance, function: &str, why: &str) -> Fmi3Status {
    guard::<M>(instance, function, |_| Err(why.to_string()))
}

pub(crate) fn require_state_capability<M: Model>() -> Result<(), String> {
    if M::CAPABILITIES.can_get_and_set_fmu_state {
        Ok(())
    } else {
        Err("FMU states are not offered (canGetAndSetFMUState = false)".into())
    }
}

pub(crate) fn require_serialize_capability<M: Model>() -> Result<(), String> {
    if M::CAPABILITIES.can_serialize_fmu_state {
        Ok(())
    } else {
        Err("FMU state serialization is not offered (canSerializeFMUState = false)".into())
    }
}
