//! The bodies of the 44 `fmi2*` functions of FMI 2.0 (Model Exchange and Co-Simulation), generic
//! over the model, on the same [`Instance`] and checks as FMI 3.0: one model, one state machine,
//! two C APIs. [`crate::export_fmi2!`] makes one `extern "C"` symbol per method; a library may
//! export both versions (their symbol names differ), so one binary serves the FMI 2.0 and the
//! FMI 3.0 FMU.
//!
//! Safety contract of every method: as [`crate::ffi`], for the FMI 2.0 standard's arguments.
#![allow(clippy::missing_safety_doc, clippy::too_many_arguments)]

use crate::ffi::{
    guard, guard_refusal, instantiate, out, refuse, require_serialize_capability, require_state_capability, slice, slice_mut, snapshot, store, string,
};
use crate::instance::{Interface, LogCallback};
use crate::model::Model;
use crate::types::*;
use crate::variable::ValueType;
use std::ffi::c_char;

/// fmi2StatusKind values.
const FMI2_LAST_SUCCESSFUL_TIME: Fmi2StatusKind = 2;
const FMI2_TERMINATED: Fmi2StatusKind = 3;

/// What `export_fmi2!` exports, as methods of every model (`impl<M: Model> Exports2 for M`).
pub trait Exports2: Model {
    // ------------------------------------------------------------ common functions

    unsafe fn fmi2_get_types_platform() -> *const c_char {
        c"default".as_ptr()
    }

    unsafe fn fmi2_get_version() -> *const c_char {
        c"2.0".as_ptr()
    }

    unsafe fn fmi2_set_debug_logging(c: Fmi2Component, logging_on: Fmi2Boolean, n: usize, categories: *const Fmi2String) -> Fmi2Status {
        guard::<Self>(c, "fmi2SetDebugLogging", |inst| {
            // SAFETY: the host's array of n strings (contract).
            let cats = unsafe { slice(categories, n, "categories") }?;
            let names = cats
                .iter()
                // SAFETY: each element is a host string or NULL (contract).
                .map(|&c| unsafe { string(c) }.ok_or_else(|| "a category is NULL".to_string()))
                .collect::<Result<Vec<_>, _>>()?;
            inst.set_debug_logging(logging_on != 0, &names)
        })
    }

    unsafe fn fmi2_instantiate(
        name: Fmi2String,
        fmu_type: Fmi2Type,
        guid: Fmi2String,
        _resources: Fmi2String,
        functions: *const Fmi2CallbackFunctions,
        _visible: Fmi2Boolean,
        logging_on: Fmi2Boolean,
    ) -> Fmi2Component {
        // SAFETY: the host's callback table or NULL (contract).
        let Some(callbacks) = (unsafe { functions.as_ref() }) else {
            eprintln!("{}: fmi2Instantiate: functions is NULL (FMI 2.0 requires the callback functions)", Self::INFO.identifier);
            return std::ptr::null_mut();
        };
        let (interface, known) = match fmu_type {
            FMI2_MODEL_EXCHANGE => (Interface::ModelExchange, true),
            FMI2_CO_SIMULATION => (Interface::CoSimulation, true),
            _ => (Interface::CoSimulation, false),
        };
        // SAFETY: the host's string or NULL (contract); NULL is refused by `instantiate`.
        let blank = unsafe { crate::ffi::string(name) }.is_some_and(|n| n.trim().is_empty());
        let extra = || {
            if !known {
                Err(format!("fmuType = {fmu_type} is neither fmi2ModelExchange (0) nor fmi2CoSimulation (1)"))
            } else if blank {
                // FMI 2.0 section 2.1.5: instanceName must be non-empty, with at least one
                // character that is not white space.
                Err("instanceName is empty (FMI 2.0 requires at least one character that is not white space)".into())
            } else {
                Ok(())
            }
        };
        let log = LogCallback::Fmi2(callbacks.logger);
        // SAFETY: the host's arguments, passed on (contract).
        unsafe { instantiate::<Self>("fmi2Instantiate", interface, name, guid, logging_on != 0, callbacks.component_environment, log, extra) }
    }

    unsafe fn fmi2_free_instance(c: Fmi2Component) {
        crate::ffi::free::<Self>(c, "fmi2FreeInstance");
    }

    unsafe fn fmi2_setup_experiment(
        c: Fmi2Component,
        _tolerance_defined: Fmi2Boolean,
        _tolerance: Fmi2Real,
        start_time: Fmi2Real,
        stop_time_defined: Fmi2Boolean,
        stop_time: Fmi2Real,
    ) -> Fmi2Status {
        guard::<Self>(c, "fmi2SetupExperiment", |inst| {
            inst.require(&[crate::instance::Mode::Instantiated])?;
            if !start_time.is_finite() {
                return Err(format!("startTime = {start_time} is not finite"));
            }
            let stop = (stop_time_defined != 0).then_some(stop_time);
            // Refused here, where the host made the mistake, not at the next call.
            if let Some(stop) = stop.filter(|&stop| !(stop.is_finite() && stop >= start_time)) {
                return Err(format!("stopTime = {stop} is before startTime = {start_time} (or not finite)"));
            }
            inst.experiment = (start_time, stop);
            Ok(())
        })
    }

    unsafe fn fmi2_enter_initialization_mode(c: Fmi2Component) -> Fmi2Status {
        guard::<Self>(c, "fmi2EnterInitializationMode", |inst| {
            let (start, stop) = inst.experiment;
            inst.enter_initialization(start, stop)
        })
    }

    unsafe fn fmi2_exit_initialization_mode(c: Fmi2Component) -> Fmi2Status {
        guard::<Self>(c, "fmi2ExitInitializationMode", |inst| inst.exit_initialization())
    }

    unsafe fn fmi2_terminate(c: Fmi2Component) -> Fmi2Status {
        guard::<Self>(c, "fmi2Terminate", |inst| inst.terminate())
    }

    unsafe fn fmi2_reset(c: Fmi2Component) -> Fmi2Status {
        guard::<Self>(c, "fmi2Reset", |inst| {
            inst.reset();
            Ok(())
        })
    }

    // ------------------------------------------------------------ getters and setters

    unsafe fn fmi2_get_real(c: Fmi2Component, vrs: *const Fmi2ValueReference, n: usize, values: *mut Fmi2Real) -> Fmi2Status {
        guard_refusal::<Self>(c, "fmi2GetReal", |inst| {
            // SAFETY: the host's arrays of n elements (contract).
            let (vrs, values) = unsafe { (slice(vrs, n, "vr")?, slice_mut(values, n, "value")?) };
            inst.get(vrs, values)
        })
    }

    unsafe fn fmi2_set_real(c: Fmi2Component, vrs: *const Fmi2ValueReference, n: usize, values: *const Fmi2Real) -> Fmi2Status {
        guard::<Self>(c, "fmi2SetReal", |inst| {
            // SAFETY: the host's arrays of n elements (contract).
            let (vrs, values) = unsafe { (slice(vrs, n, "vr")?, slice(values, n, "value")?) };
            inst.set(vrs, values)
        })
    }

    unsafe fn fmi2_get_boolean(c: Fmi2Component, vrs: *const Fmi2ValueReference, n: usize, values: *mut Fmi2Boolean) -> Fmi2Status {
        guard_refusal::<Self>(c, "fmi2GetBoolean", |inst| {
            // SAFETY: the host's arrays of n elements (contract).
            let (vrs, values) = unsafe { (slice(vrs, n, "vr")?, slice_mut(values, n, "value")?) };
            let mut flags = vec![false; n];
            inst.get(vrs, &mut flags)?;
            for (v, f) in values.iter_mut().zip(flags) {
                *v = Fmi2Boolean::from(f);
            }
            Ok(())
        })
    }

    unsafe fn fmi2_set_boolean(c: Fmi2Component, vrs: *const Fmi2ValueReference, n: usize, values: *const Fmi2Boolean) -> Fmi2Status {
        guard::<Self>(c, "fmi2SetBoolean", |inst| {
            // SAFETY: the host's arrays of n elements (contract).
            let (vrs, values) = unsafe { (slice(vrs, n, "vr")?, slice(values, n, "value")?) };
            let flags: Vec<bool> = values.iter().map(|&v| v != 0).collect();
            inst.set(vrs, &flags)
        })
    }

    unsafe fn fmi2_get_integer(c: Fmi2Component, vrs: *const Fmi2ValueReference, n: usize, _values: *mut Fmi2Integer) -> Fmi2Status {
        // SAFETY: the host's array (contract).
        guard::<Self>(c, "fmi2GetInteger", |inst| inst.access_other_type(ValueType::Int32, unsafe { slice(vrs, n, "vr") }?, false))
    }

    unsafe fn fmi2_set_integer(c: Fmi2Component, vrs: *const Fmi2ValueReference, n: usize, _values: *const Fmi2Integer) -> Fmi2Status {
        // SAFETY: the host's array (contract).
        guard::<Self>(c, "fmi2SetInteger", |inst| inst.access_other_type(ValueType::Int32, unsafe { slice(vrs, n, "vr") }?, true))
    }

    unsafe fn fmi2_get_string(c: Fmi2Component, vrs: *const Fmi2ValueReference, n: usize, _values: *mut Fmi2String) -> Fmi2Status {
        // SAFETY: the host's array (contract).
        guard::<Self>(c, "fmi2GetString", |inst| inst.access_other_type(ValueType::String, unsafe { slice(vrs, n, "vr") }?, false))
    }

    unsafe fn fmi2_set_string(c: Fmi2Component, vrs: *const Fmi2ValueReference, n: usize, _values: *const Fmi2String) -> Fmi2Status {
        // SAFETY: the host's array (contract).
        guard::<Self>(c, "fmi2SetString", |inst| inst.access_other_type(ValueType::String, unsafe { slice(vrs, n, "vr") }?, true))
    }

    // ------------------------------------------------------------ FMU state

    unsafe fn fmi2_get_fmu_state(c: Fmi2Component, state: *mut Fmi2FmuState) -> Fmi2Status {
        guard::<Self>(c, "fmi2GetFMUstate", |inst| {
            require_state_capability::<Self>()?;
            // SAFETY: the host's out-parameter (contract).
            let slot = unsafe { out(state, "FMUstate") }?;
            let taken = inst.snapshot()?;
            store(inst, slot, taken)
        })
    }

    unsafe fn fmi2_set_fmu_state(c: Fmi2Component, state: Fmi2FmuState) -> Fmi2Status {
        guard::<Self>(c, "fmi2SetFMUstate", |inst| {
            require_state_capability::<Self>()?;
            let taken = snapshot(inst, state)?;
            inst.restore(taken);
            Ok(())
        })
    }

    unsafe fn fmi2_free_fmu_state(c: Fmi2Component, state: *mut Fmi2FmuState) -> Fmi2Status {
        // SAFETY: the host's slot or NULL (contract); the same states as FMI 3.0's.
        unsafe { crate::ffi::free_state::<Self>(c, "fmi2FreeFMUstate", state) }
    }

    unsafe fn fmi2_serialized_fmu_state_size(c: Fmi2Component, state: Fmi2FmuState, size: *mut usize) -> Fmi2Status {
        guard::<Self>(c, "fmi2SerializedFMUstateSize", |inst| {
            require_serialize_capability::<Self>()?;
            let taken = snapshot(inst, state)?;
            // SAFETY: the host's out-parameter (contract).
            *unsafe { out(size, "size") }? = inst.serialize(taken).len();
            Ok(())
        })
    }

    unsafe fn fmi2_serialize_fmu_state(c: Fmi2Component, state: Fmi2FmuState, serialized: *mut Fmi2Byte, size: usize) -> Fmi2Status {
        guard::<Self>(c, "fmi2SerializeFMUstate", |inst| {
            require_serialize_capability::<Self>()?;
            let taken = snapshot(inst, state)?;
            let bytes = inst.serialize(taken);
            if size != bytes.len() {
                return Err(format!("size = {size}, fmi2SerializedFMUstateSize says {}", bytes.len()));
            }
            // SAFETY: the host's buffer of `size` bytes (contract); fmi2Byte is a char.
            let buffer = unsafe { slice_mut(serialized.cast::<u8>(), size, "serializedState") }?;
            buffer.copy_from_slice(&bytes);
            Ok(())
        })
    }

    unsafe fn fmi2_deserialize_fmu_state(c: Fmi2Component, serialized: *const Fmi2Byte, size: usize, state: *mut Fmi2FmuState) -> Fmi2Status {
        guard::<Self>(c, "fmi2DeSerializeFMUstate", |inst| {
            require_serialize_capability::<Self>()?;
            // SAFETY: the host's buffer of `size` bytes and its out-parameter (contract).
            let bytes = unsafe { slice(serialized.cast::<u8>(), size, "serializedState") }?;
            // SAFETY: as above.
            let slot = unsafe { out(state, "FMUstate") }?;
            let taken = inst.deserialize(bytes)?;
            store(inst, slot, taken)
        })
    }

    unsafe fn fmi2_get_directional_derivative(
        c: Fmi2Component,
        _unknowns: *const Fmi2ValueReference,
        _n_unknowns: usize,
        _knowns: *const Fmi2ValueReference,
        _n_knowns: usize,
        _seed: *const Fmi2Real,
        _sensitivity: *mut Fmi2Real,
    ) -> Fmi2Status {
        refuse::<Self>(c, "fmi2GetDirectionalDerivative", "directional derivatives are not provided (providesDirectionalDerivative = false)")
    }

    // ------------------------------------------------------------ Model Exchange

    unsafe fn fmi2_enter_event_mode(c: Fmi2Component) -> Fmi2Status {
        guard::<Self>(c, "fmi2EnterEventMode", |inst| inst.enter_event_mode())
    }

    unsafe fn fmi2_new_discrete_states(c: Fmi2Component, info: *mut Fmi2EventInfo) -> Fmi2Status {
        guard::<Self>(c, "fmi2NewDiscreteStates", |inst| {
            // SAFETY: the host's out-parameter (contract).
            let info = unsafe { out(info, "fmi2EventInfo") }?;
            inst.update_discrete_states()?;
            // The discrete variables settle in one update; no time events; no state re-initialized.
            *info = Fmi2EventInfo {
                new_discrete_states_needed: 0,
                terminate_simulation: 0,
                nominals_of_continuous_states_changed: 0,
                values_of_continuous_states_changed: 0,
                next_event_time_defined: 0,
                next_event_time: 0.0,
            };
            Ok(())
        })
    }

    unsafe fn fmi2_enter_continuous_time_mode(c: Fmi2Component) -> Fmi2Status {
        guard::<Self>(c, "fmi2EnterContinuousTimeMode", |inst| inst.enter_continuous_time_mode())
    }

    unsafe fn fmi2_completed_integrator_step(
        c: Fmi2Component,
        _no_set_prior: Fmi2Boolean,
        enter_event_mode: *mut Fmi2Boolean,
        terminate_simulation: *mut Fmi2Boolean,
    ) -> Fmi2Status {
        guard::<Self>(c, "fmi2CompletedIntegratorStep", |inst| {
            inst.require_interface(Interface::ModelExchange)?;
            inst.require(&[crate::instance::Mode::ContinuousTime])?;
            // SAFETY: the host's out-parameters (contract).
            *unsafe { out(enter_event_mode, "enterEventMode") }? = 0;
            // SAFETY: as above.
            *unsafe { out(terminate_simulation, "terminateSimulation") }? = 0;
            Ok(())
        })
    }

    unsafe fn fmi2_set_time(c: Fmi2Component, time: Fmi2Real) -> Fmi2Status {
        guard::<Self>(c, "fmi2SetTime", |inst| inst.set_time(time))
    }

    unsafe fn fmi2_set_continuous_states(c: Fmi2Component, x: *const Fmi2Real, nx: usize) -> Fmi2Status {
        // SAFETY: the host's array of nx values (contract).
        guard::<Self>(c, "fmi2SetContinuousStates", |inst| inst.set_continuous_states(unsafe { slice(x, nx, "x") }?))
    }

    unsafe fn fmi2_get_derivatives(c: Fmi2Component, dx: *mut Fmi2Real, nx: usize) -> Fmi2Status {
        // SAFETY: the host's array of nx values (contract).
        guard_refusal::<Self>(c, "fmi2GetDerivatives", |inst| inst.state_derivatives(unsafe { slice_mut(dx, nx, "derivatives") }?))
    }

    unsafe fn fmi2_get_event_indicators(c: Fmi2Component, z: *mut Fmi2Real, ni: usize) -> Fmi2Status {
        // SAFETY: the host's array of ni values (contract).
        guard_refusal::<Self>(c, "fmi2GetEventIndicators", |inst| inst.event_indicators(unsafe { slice_mut(z, ni, "eventIndicators") }?))
    }

    unsafe fn fmi2_get_continuous_states(c: Fmi2Component, x: *mut Fmi2Real, nx: usize) -> Fmi2Status {
        // SAFETY: the host's array of nx values (contract).
        guard::<Self>(c, "fmi2GetContinuousStates", |inst| inst.continuous_states(unsafe { slice_mut(x, nx, "x") }?))
    }

    unsafe fn fmi2_get_nominals_of_continuous_states(c: Fmi2Component, nominals: *mut Fmi2Real, nx: usize) -> Fmi2Status {
        // SAFETY: the host's array of nx values (contract).
        guard::<Self>(c, "fmi2GetNominalsOfContinuousStates", |inst| inst.state_nominals(unsafe { slice_mut(nominals, nx, "x_nominal") }?))
    }

    // ------------------------------------------------------------ Co-Simulation

    unsafe fn fmi2_set_real_input_derivatives(
        c: Fmi2Component,
        _vrs: *const Fmi2ValueReference,
        _n: usize,
        _orders: *const Fmi2Integer,
        _values: *const Fmi2Real,
    ) -> Fmi2Status {
        refuse::<Self>(c, "fmi2SetRealInputDerivatives", "input derivatives are not used (canInterpolateInputs = false)")
    }

    unsafe fn fmi2_get_real_output_derivatives(
        c: Fmi2Component,
        _vrs: *const Fmi2ValueReference,
        _n: usize,
        _orders: *const Fmi2Integer,
        _values: *mut Fmi2Real,
    ) -> Fmi2Status {
        refuse::<Self>(c, "fmi2GetRealOutputDerivatives", "output derivatives are not provided (maxOutputDerivativeOrder = 0)")
    }

    unsafe fn fmi2_do_step(c: Fmi2Component, current: Fmi2Real, step: Fmi2Real, _no_set_prior: Fmi2Boolean) -> Fmi2Status {
        guard_refusal::<Self>(c, "fmi2DoStep", |inst| inst.do_step(current, step).map(|_| ()))
    }

    unsafe fn fmi2_cancel_step(c: Fmi2Component) -> Fmi2Status {
        refuse::<Self>(c, "fmi2CancelStep", "fmi2DoStep always completes before it returns (canRunAsynchronuously = false): there is no step to cancel")
    }

    unsafe fn fmi2_get_status(c: Fmi2Component, _kind: Fmi2StatusKind, _value: *mut Fmi2Status) -> Fmi2Status {
        refuse::<Self>(c, "fmi2GetStatus", "fmi2DoStep never returns fmi2Pending, so there is no status to ask for")
    }

    unsafe fn fmi2_get_real_status(c: Fmi2Component, kind: Fmi2StatusKind, value: *mut Fmi2Real) -> Fmi2Status {
        guard::<Self>(c, "fmi2GetRealStatus", |inst| {
            if kind != FMI2_LAST_SUCCESSFUL_TIME {
                return Err(format!("status kind {kind} has no Real value (only fmi2LastSuccessfulTime, 2)"));
            }
            // SAFETY: the host's out-parameter (contract).
            *unsafe { out(value, "value") }? = inst.time;
            Ok(())
        })
    }

    unsafe fn fmi2_get_integer_status(c: Fmi2Component, _kind: Fmi2StatusKind, _value: *mut Fmi2Integer) -> Fmi2Status {
        refuse::<Self>(c, "fmi2GetIntegerStatus", "no status kind has an Integer value")
    }

    unsafe fn fmi2_get_boolean_status(c: Fmi2Component, kind: Fmi2StatusKind, value: *mut Fmi2Boolean) -> Fmi2Status {
        guard::<Self>(c, "fmi2GetBooleanStatus", |_| {
            if kind != FMI2_TERMINATED {
                return Err(format!("status kind {kind} has no Boolean value (only fmi2Terminated, 3)"));
            }
            // The FMU never asks to end the simulation: a discarded step is the caller's to retry.
            // SAFETY: the host's out-parameter (contract).
            *unsafe { out(value, "value") }? = 0;
            Ok(())
        })
    }

    unsafe fn fmi2_get_string_status(c: Fmi2Component, _kind: Fmi2StatusKind, _value: *mut Fmi2String) -> Fmi2Status {
        refuse::<Self>(c, "fmi2GetStringStatus", "fmi2DoStep never returns fmi2Pending, so there is no pending status text")
    }
}

impl<M: Model> Exports2 for M {}
