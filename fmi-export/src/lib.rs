//! A generic FMI 3.0 and 2.0 export layer, after Reference-FMUs' split: a model is its equations, start
//! values and variable table behind the [`Model`] trait; this crate owns everything else and never
//! names a model:
//!
//! - [`variable`]: the variable descriptor a model's table is made of, and units;
//! - [`model`]: the `Model` trait and the `Capabilities` that drive both the XML and the refusals;
//! - [`instance`]: one instance's state machine, logging, value access and FMU states;
//! - [`ffi`]: the bodies of the 75 `fmi3*` functions (pointer checks, catch_unwind);
//! - [`fmi2`]: the bodies of the 44 `fmi2*` functions, on the same instance and checks;
//! - [`export_fmi3!`], [`export_fmi2!`]: the macros that export those symbols for one model type
//!   (a library may export both: one binary for the FMI 3.0 and the FMI 2.0 FMU);
//! - [`description`]: modelDescription.xml (3.0 and 2.0) generated from the table, and the
//!   instantiation token;
//! - [`package`]: the `.fmu` archive;
//! - `registry`: every instance and FMU state handed to the host, checked before it is read.
#![deny(unsafe_op_in_unsafe_fn, clippy::undocumented_unsafe_blocks)]

pub mod description;
pub mod ffi;
pub mod fmi2;
pub mod instance;
pub mod model;
pub mod package;
mod registry;
pub mod types;
pub mod variable;

pub use model::{Capabilities, DefaultExperiment, Model, ModelInfo, Refusal};
pub use variable::{Causality, Initial, Unit, ValueType, Variability, Variable};

/// Exports the 75 FMI 3.0 C functions for one model type: `fmi_export::export_fmi3!(MyModel);`
/// at the crate root of a `cdylib`. Each symbol forwards its arguments unchanged to the generic
/// method of [`ffi::Exports`], which checks them.
#[macro_export]
macro_rules! export_fmi3 {
    ($model:ty) => {
        #[allow(non_snake_case, clippy::missing_safety_doc, clippy::too_many_arguments)]
        pub mod fmi3_exports {
            #[allow(unused_imports)]
            use super::*;
            use ::std::ffi::c_char;
            use $crate::types::*;
            type M = $model;

            $crate::__fmi_symbols! { $crate::ffi::Exports;
                fmi3GetVersion() -> *const c_char = get_version;
                fmi3SetDebugLogging(i: Fmi3Instance, on: Fmi3Boolean, n: usize, categories: *const Fmi3String) -> Fmi3Status = set_debug_logging;
                fmi3InstantiateModelExchange(name: Fmi3String, token: Fmi3String, resources: Fmi3String, visible: Fmi3Boolean,
                    logging_on: Fmi3Boolean, env: Fmi3InstanceEnvironment, log: Fmi3LogMessageCallback) -> Fmi3Instance = instantiate_model_exchange;
                fmi3InstantiateCoSimulation(name: Fmi3String, token: Fmi3String, resources: Fmi3String, visible: Fmi3Boolean,
                    logging_on: Fmi3Boolean, event_mode_used: Fmi3Boolean, early_return_allowed: Fmi3Boolean,
                    required: *const Fmi3ValueReference, n_required: usize, env: Fmi3InstanceEnvironment,
                    log: Fmi3LogMessageCallback, intermediate: OpaqueCallback) -> Fmi3Instance = instantiate_co_simulation;
                fmi3InstantiateScheduledExecution(name: Fmi3String, token: Fmi3String, resources: Fmi3String, visible: Fmi3Boolean,
                    logging_on: Fmi3Boolean, env: Fmi3InstanceEnvironment, log: Fmi3LogMessageCallback, clock_update: OpaqueCallback,
                    lock: OpaqueCallback, unlock: OpaqueCallback) -> Fmi3Instance = instantiate_scheduled_execution;
                fmi3FreeInstance(i: Fmi3Instance) -> () = free_instance;
                fmi3EnterInitializationMode(i: Fmi3Instance, tolerance_defined: Fmi3Boolean, tolerance: f64, start: f64,
                    stop_defined: Fmi3Boolean, stop: f64) -> Fmi3Status = enter_initialization_mode;
                fmi3ExitInitializationMode(i: Fmi3Instance) -> Fmi3Status = exit_initialization_mode;
                fmi3EnterEventMode(i: Fmi3Instance) -> Fmi3Status = enter_event_mode;
                fmi3Terminate(i: Fmi3Instance) -> Fmi3Status = terminate;
                fmi3Reset(i: Fmi3Instance) -> Fmi3Status = reset;

                fmi3GetFloat32(i: Fmi3Instance, vrs: *const Fmi3ValueReference, n_vrs: usize, v: *mut f32, n: usize) -> Fmi3Status = get_values;
                fmi3GetFloat64(i: Fmi3Instance, vrs: *const Fmi3ValueReference, n_vrs: usize, v: *mut f64, n: usize) -> Fmi3Status = get_values;
                fmi3GetInt8(i: Fmi3Instance, vrs: *const Fmi3ValueReference, n_vrs: usize, v: *mut i8, n: usize) -> Fmi3Status = get_values;
                fmi3GetUInt8(i: Fmi3Instance, vrs: *const Fmi3ValueReference, n_vrs: usize, v: *mut u8, n: usize) -> Fmi3Status = get_values;
                fmi3GetInt16(i: Fmi3Instance, vrs: *const Fmi3ValueReference, n_vrs: usize, v: *mut i16, n: usize) -> Fmi3Status = get_values;
                fmi3GetUInt16(i: Fmi3Instance, vrs: *const Fmi3ValueReference, n_vrs: usize, v: *mut u16, n: usize) -> Fmi3Status = get_values;
                fmi3GetInt32(i: Fmi3Instance, vrs: *const Fmi3ValueReference, n_vrs: usize, v: *mut i32, n: usize) -> Fmi3Status = get_values;
                fmi3GetUInt32(i: Fmi3Instance, vrs: *const Fmi3ValueReference, n_vrs: usize, v: *mut u32, n: usize) -> Fmi3Status = get_values;
                fmi3GetInt64(i: Fmi3Instance, vrs: *const Fmi3ValueReference, n_vrs: usize, v: *mut i64, n: usize) -> Fmi3Status = get_values;
                fmi3GetUInt64(i: Fmi3Instance, vrs: *const Fmi3ValueReference, n_vrs: usize, v: *mut u64, n: usize) -> Fmi3Status = get_values;
                fmi3GetBoolean(i: Fmi3Instance, vrs: *const Fmi3ValueReference, n_vrs: usize, v: *mut Fmi3Boolean, n: usize) -> Fmi3Status = get_values;
                fmi3GetString(i: Fmi3Instance, vrs: *const Fmi3ValueReference, n_vrs: usize, v: *mut Fmi3String, n: usize) -> Fmi3Status = get_strings;
                fmi3GetBinary(i: Fmi3Instance, vrs: *const Fmi3ValueReference, n_vrs: usize, sizes: *mut usize, v: *mut Fmi3Binary,
                    n: usize) -> Fmi3Status = get_binary;
                fmi3GetClock(i: Fmi3Instance, vrs: *const Fmi3ValueReference, n_vrs: usize, v: *mut Fmi3Clock) -> Fmi3Status = get_clock;
                fmi3SetFloat32(i: Fmi3Instance, vrs: *const Fmi3ValueReference, n_vrs: usize, v: *const f32, n: usize) -> Fmi3Status = set_values;
                fmi3SetFloat64(i: Fmi3Instance, vrs: *const Fmi3ValueReference, n_vrs: usize, v: *const f64, n: usize) -> Fmi3Status = set_values;
                fmi3SetInt8(i: Fmi3Instance, vrs: *const Fmi3ValueReference, n_vrs: usize, v: *const i8, n: usize) -> Fmi3Status = set_values;
                fmi3SetUInt8(i: Fmi3Instance, vrs: *const Fmi3ValueReference, n_vrs: usize, v: *const u8, n: usize) -> Fmi3Status = set_values;
                fmi3SetInt16(i: Fmi3Instance, vrs: *const Fmi3ValueReference, n_vrs: usize, v: *const i16, n: usize) -> Fmi3Status = set_values;
                fmi3SetUInt16(i: Fmi3Instance, vrs: *const Fmi3ValueReference, n_vrs: usize, v: *const u16, n: usize) -> Fmi3Status = set_values;
                fmi3SetInt32(i: Fmi3Instance, vrs: *const Fmi3ValueReference, n_vrs: usize, v: *const i32, n: usize) -> Fmi3Status = set_values;
                fmi3SetUInt32(i: Fmi3Instance, vrs: *const Fmi3ValueReference, n_vrs: usize, v: *const u32, n: usize) -> Fmi3Status = set_values;
                fmi3SetInt64(i: Fmi3Instance, vrs: *const Fmi3ValueReference, n_vrs: usize, v: *const i64, n: usize) -> Fmi3Status = set_values;
                fmi3SetUInt64(i: Fmi3Instance, vrs: *const Fmi3ValueReference, n_vrs: usize, v: *const u64, n: usize) -> Fmi3Status = set_values;
                fmi3SetBoolean(i: Fmi3Instance, vrs: *const Fmi3ValueReference, n_vrs: usize, v: *const Fmi3Boolean, n: usize) -> Fmi3Status = set_values;
                fmi3SetString(i: Fmi3Instance, vrs: *const Fmi3ValueReference, n_vrs: usize, v: *const Fmi3String, n: usize) -> Fmi3Status = set_strings;
                fmi3SetBinary(i: Fmi3Instance, vrs: *const Fmi3ValueReference, n_vrs: usize, sizes: *const usize, v: *const Fmi3Binary,
                    n: usize) -> Fmi3Status = set_binary;
                fmi3SetClock(i: Fmi3Instance, vrs: *const Fmi3ValueReference, n_vrs: usize, v: *const Fmi3Clock) -> Fmi3Status = set_clock;

                fmi3GetNumberOfVariableDependencies(i: Fmi3Instance, vr: Fmi3ValueReference, n: *mut usize) -> Fmi3Status
                    = get_number_of_variable_dependencies;
                fmi3GetVariableDependencies(i: Fmi3Instance, dependent: Fmi3ValueReference, element_dependent: *mut usize,
                    independents: *mut Fmi3ValueReference, element_independents: *mut usize, kinds: *mut Fmi3DependencyKind,
                    n: usize) -> Fmi3Status = get_variable_dependencies;
                fmi3GetFMUState(i: Fmi3Instance, state: *mut Fmi3FmuState) -> Fmi3Status = get_fmu_state;
                fmi3SetFMUState(i: Fmi3Instance, state: Fmi3FmuState) -> Fmi3Status = set_fmu_state;
                fmi3FreeFMUState(i: Fmi3Instance, state: *mut Fmi3FmuState) -> Fmi3Status = free_fmu_state;
                fmi3SerializedFMUStateSize(i: Fmi3Instance, state: Fmi3FmuState, size: *mut usize) -> Fmi3Status = serialized_fmu_state_size;
                fmi3SerializeFMUState(i: Fmi3Instance, state: Fmi3FmuState, bytes: *mut Fmi3Byte, size: usize) -> Fmi3Status
                    = serialize_fmu_state;
                fmi3DeserializeFMUState(i: Fmi3Instance, bytes: *const Fmi3Byte, size: usize, state: *mut Fmi3FmuState) -> Fmi3Status
                    = deserialize_fmu_state;
                fmi3GetDirectionalDerivative(i: Fmi3Instance, unknowns: *const Fmi3ValueReference, n_unknowns: usize,
                    knowns: *const Fmi3ValueReference, n_knowns: usize, seed: *const f64, n_seed: usize, sensitivity: *mut f64,
                    n_sensitivity: usize) -> Fmi3Status = get_directional_derivative;
                fmi3GetAdjointDerivative(i: Fmi3Instance, unknowns: *const Fmi3ValueReference, n_unknowns: usize,
                    knowns: *const Fmi3ValueReference, n_knowns: usize, seed: *const f64, n_seed: usize, sensitivity: *mut f64,
                    n_sensitivity: usize) -> Fmi3Status = get_adjoint_derivative;
                fmi3EnterConfigurationMode(i: Fmi3Instance) -> Fmi3Status = enter_configuration_mode;
                fmi3ExitConfigurationMode(i: Fmi3Instance) -> Fmi3Status = exit_configuration_mode;
                fmi3GetIntervalDecimal(i: Fmi3Instance, vrs: *const Fmi3ValueReference, n: usize, intervals: *mut f64,
                    qualifiers: *mut Fmi3IntervalQualifier) -> Fmi3Status = get_interval_decimal;
                fmi3GetIntervalFraction(i: Fmi3Instance, vrs: *const Fmi3ValueReference, n: usize, counters: *mut u64,
                    resolutions: *mut u64, qualifiers: *mut Fmi3IntervalQualifier) -> Fmi3Status = get_interval_fraction;
                fmi3GetShiftDecimal(i: Fmi3Instance, vrs: *const Fmi3ValueReference, n: usize, shifts: *mut f64) -> Fmi3Status
                    = get_shift_decimal;
                fmi3GetShiftFraction(i: Fmi3Instance, vrs: *const Fmi3ValueReference, n: usize, counters: *mut u64,
                    resolutions: *mut u64) -> Fmi3Status = get_shift_fraction;
                fmi3SetIntervalDecimal(i: Fmi3Instance, vrs: *const Fmi3ValueReference, n: usize, intervals: *const f64) -> Fmi3Status
                    = set_interval_decimal;
                fmi3SetIntervalFraction(i: Fmi3Instance, vrs: *const Fmi3ValueReference, n: usize, counters: *const u64,
                    resolutions: *const u64) -> Fmi3Status = set_interval_fraction;
                fmi3SetShiftDecimal(i: Fmi3Instance, vrs: *const Fmi3ValueReference, n: usize, shifts: *const f64) -> Fmi3Status
                    = set_shift_decimal;
                fmi3SetShiftFraction(i: Fmi3Instance, vrs: *const Fmi3ValueReference, n: usize, counters: *const u64,
                    resolutions: *const u64) -> Fmi3Status = set_shift_fraction;
                fmi3EvaluateDiscreteStates(i: Fmi3Instance) -> Fmi3Status = evaluate_discrete_states;
                fmi3UpdateDiscreteStates(i: Fmi3Instance, discrete_states_need_update: *mut Fmi3Boolean,
                    terminate_simulation: *mut Fmi3Boolean, nominals_changed: *mut Fmi3Boolean, values_changed: *mut Fmi3Boolean,
                    next_event_time_defined: *mut Fmi3Boolean, next_event_time: *mut f64) -> Fmi3Status = update_discrete_states;

                fmi3EnterContinuousTimeMode(i: Fmi3Instance) -> Fmi3Status = enter_continuous_time_mode;
                fmi3CompletedIntegratorStep(i: Fmi3Instance, no_set_prior: Fmi3Boolean, enter_event_mode: *mut Fmi3Boolean,
                    terminate_simulation: *mut Fmi3Boolean) -> Fmi3Status = completed_integrator_step;
                fmi3SetTime(i: Fmi3Instance, time: f64) -> Fmi3Status = set_time;
                fmi3SetContinuousStates(i: Fmi3Instance, x: *const f64, nx: usize) -> Fmi3Status = set_continuous_states;
                fmi3GetContinuousStateDerivatives(i: Fmi3Instance, dx: *mut f64, nx: usize) -> Fmi3Status = get_continuous_state_derivatives;
                fmi3GetEventIndicators(i: Fmi3Instance, indicators: *mut f64, ni: usize) -> Fmi3Status = get_event_indicators;
                fmi3GetContinuousStates(i: Fmi3Instance, x: *mut f64, nx: usize) -> Fmi3Status = get_continuous_states;
                fmi3GetNominalsOfContinuousStates(i: Fmi3Instance, nominals: *mut f64, nx: usize) -> Fmi3Status
                    = get_nominals_of_continuous_states;
                fmi3GetNumberOfEventIndicators(i: Fmi3Instance, n: *mut usize) -> Fmi3Status = get_number_of_event_indicators;
                fmi3GetNumberOfContinuousStates(i: Fmi3Instance, n: *mut usize) -> Fmi3Status = get_number_of_continuous_states;

                fmi3EnterStepMode(i: Fmi3Instance) -> Fmi3Status = enter_step_mode;
                fmi3GetOutputDerivatives(i: Fmi3Instance, vrs: *const Fmi3ValueReference, n_vrs: usize, orders: *const i32,
                    values: *mut f64, n_values: usize) -> Fmi3Status = get_output_derivatives;
                fmi3DoStep(i: Fmi3Instance, current: f64, step: f64, no_set_prior: Fmi3Boolean, event_handling_needed: *mut Fmi3Boolean,
                    terminate_simulation: *mut Fmi3Boolean, early_return: *mut Fmi3Boolean, last_successful_time: *mut f64)
                    -> Fmi3Status = do_step;
                fmi3ActivateModelPartition(i: Fmi3Instance, clock: Fmi3ValueReference, time: f64) -> Fmi3Status = activate_model_partition;
            }
        }
    };
}

/// Exports the 44 FMI 2.0 C functions (Model Exchange and Co-Simulation) for one model type:
/// `fmi_export::export_fmi2!(MyModel);` next to `export_fmi3!`.
#[macro_export]
macro_rules! export_fmi2 {
    ($model:ty) => {
        #[allow(non_snake_case, clippy::missing_safety_doc, clippy::too_many_arguments)]
        pub mod fmi2_exports {
            #[allow(unused_imports)]
            use super::*;
            use ::std::ffi::c_char;
            use $crate::types::*;
            type M = $model;

            $crate::__fmi_symbols! { $crate::fmi2::Exports2;
                fmi2GetTypesPlatform() -> *const c_char = fmi2_get_types_platform;
                fmi2GetVersion() -> *const c_char = fmi2_get_version;
                fmi2SetDebugLogging(c: Fmi2Component, on: Fmi2Boolean, n: usize, categories: *const Fmi2String) -> Fmi2Status = fmi2_set_debug_logging;
                fmi2Instantiate(name: Fmi2String, kind: Fmi2Type, guid: Fmi2String, resources: Fmi2String, functions: *const Fmi2CallbackFunctions,
                    visible: Fmi2Boolean, logging_on: Fmi2Boolean) -> Fmi2Component = fmi2_instantiate;
                fmi2FreeInstance(c: Fmi2Component) -> () = fmi2_free_instance;
                fmi2SetupExperiment(c: Fmi2Component, tolerance_defined: Fmi2Boolean, tolerance: Fmi2Real, start: Fmi2Real,
                    stop_defined: Fmi2Boolean, stop: Fmi2Real) -> Fmi2Status = fmi2_setup_experiment;
                fmi2EnterInitializationMode(c: Fmi2Component) -> Fmi2Status = fmi2_enter_initialization_mode;
                fmi2ExitInitializationMode(c: Fmi2Component) -> Fmi2Status = fmi2_exit_initialization_mode;
                fmi2Terminate(c: Fmi2Component) -> Fmi2Status = fmi2_terminate;
                fmi2Reset(c: Fmi2Component) -> Fmi2Status = fmi2_reset;
                fmi2GetReal(c: Fmi2Component, vr: *const Fmi2ValueReference, n: usize, v: *mut Fmi2Real) -> Fmi2Status = fmi2_get_real;
                fmi2GetInteger(c: Fmi2Component, vr: *const Fmi2ValueReference, n: usize, v: *mut Fmi2Integer) -> Fmi2Status = fmi2_get_integer;
                fmi2GetBoolean(c: Fmi2Component, vr: *const Fmi2ValueReference, n: usize, v: *mut Fmi2Boolean) -> Fmi2Status = fmi2_get_boolean;
                fmi2GetString(c: Fmi2Component, vr: *const Fmi2ValueReference, n: usize, v: *mut Fmi2String) -> Fmi2Status = fmi2_get_string;
                fmi2SetReal(c: Fmi2Component, vr: *const Fmi2ValueReference, n: usize, v: *const Fmi2Real) -> Fmi2Status = fmi2_set_real;
                fmi2SetInteger(c: Fmi2Component, vr: *const Fmi2ValueReference, n: usize, v: *const Fmi2Integer) -> Fmi2Status = fmi2_set_integer;
                fmi2SetBoolean(c: Fmi2Component, vr: *const Fmi2ValueReference, n: usize, v: *const Fmi2Boolean) -> Fmi2Status = fmi2_set_boolean;
                fmi2SetString(c: Fmi2Component, vr: *const Fmi2ValueReference, n: usize, v: *const Fmi2String) -> Fmi2Status = fmi2_set_string;
                fmi2GetFMUstate(c: Fmi2Component, state: *mut Fmi2FmuState) -> Fmi2Status = fmi2_get_fmu_state;
                fmi2SetFMUstate(c: Fmi2Component, state: Fmi2FmuState) -> Fmi2Status = fmi2_set_fmu_state;
                fmi2FreeFMUstate(c: Fmi2Component, state: *mut Fmi2FmuState) -> Fmi2Status = fmi2_free_fmu_state;
                fmi2SerializedFMUstateSize(c: Fmi2Component, state: Fmi2FmuState, size: *mut usize) -> Fmi2Status = fmi2_serialized_fmu_state_size;
                fmi2SerializeFMUstate(c: Fmi2Component, state: Fmi2FmuState, bytes: *mut Fmi2Byte, size: usize) -> Fmi2Status = fmi2_serialize_fmu_state;
                fmi2DeSerializeFMUstate(c: Fmi2Component, bytes: *const Fmi2Byte, size: usize, state: *mut Fmi2FmuState) -> Fmi2Status
                    = fmi2_deserialize_fmu_state;
                fmi2GetDirectionalDerivative(c: Fmi2Component, unknowns: *const Fmi2ValueReference, n_unknowns: usize, knowns: *const Fmi2ValueReference,
                    n_knowns: usize, seed: *const Fmi2Real, sensitivity: *mut Fmi2Real) -> Fmi2Status = fmi2_get_directional_derivative;

                fmi2EnterEventMode(c: Fmi2Component) -> Fmi2Status = fmi2_enter_event_mode;
                fmi2NewDiscreteStates(c: Fmi2Component, info: *mut Fmi2EventInfo) -> Fmi2Status = fmi2_new_discrete_states;
                fmi2EnterContinuousTimeMode(c: Fmi2Component) -> Fmi2Status = fmi2_enter_continuous_time_mode;
                fmi2CompletedIntegratorStep(c: Fmi2Component, no_set_prior: Fmi2Boolean, enter_event_mode: *mut Fmi2Boolean,
                    terminate: *mut Fmi2Boolean) -> Fmi2Status = fmi2_completed_integrator_step;
                fmi2SetTime(c: Fmi2Component, time: Fmi2Real) -> Fmi2Status = fmi2_set_time;
                fmi2SetContinuousStates(c: Fmi2Component, x: *const Fmi2Real, nx: usize) -> Fmi2Status = fmi2_set_continuous_states;
                fmi2GetDerivatives(c: Fmi2Component, dx: *mut Fmi2Real, nx: usize) -> Fmi2Status = fmi2_get_derivatives;
                fmi2GetEventIndicators(c: Fmi2Component, z: *mut Fmi2Real, ni: usize) -> Fmi2Status = fmi2_get_event_indicators;
                fmi2GetContinuousStates(c: Fmi2Component, x: *mut Fmi2Real, nx: usize) -> Fmi2Status = fmi2_get_continuous_states;
                fmi2GetNominalsOfContinuousStates(c: Fmi2Component, x: *mut Fmi2Real, nx: usize) -> Fmi2Status = fmi2_get_nominals_of_continuous_states;

                fmi2SetRealInputDerivatives(c: Fmi2Component, vr: *const Fmi2ValueReference, n: usize, order: *const Fmi2Integer,
                    v: *const Fmi2Real) -> Fmi2Status = fmi2_set_real_input_derivatives;
                fmi2GetRealOutputDerivatives(c: Fmi2Component, vr: *const Fmi2ValueReference, n: usize, order: *const Fmi2Integer,
                    v: *mut Fmi2Real) -> Fmi2Status = fmi2_get_real_output_derivatives;
                fmi2DoStep(c: Fmi2Component, current: Fmi2Real, step: Fmi2Real, no_set_prior: Fmi2Boolean) -> Fmi2Status = fmi2_do_step;
                fmi2CancelStep(c: Fmi2Component) -> Fmi2Status = fmi2_cancel_step;
                fmi2GetStatus(c: Fmi2Component, kind: Fmi2StatusKind, v: *mut Fmi2Status) -> Fmi2Status = fmi2_get_status;
                fmi2GetRealStatus(c: Fmi2Component, kind: Fmi2StatusKind, v: *mut Fmi2Real) -> Fmi2Status = fmi2_get_real_status;
                fmi2GetIntegerStatus(c: Fmi2Component, kind: Fmi2StatusKind, v: *mut Fmi2Integer) -> Fmi2Status = fmi2_get_integer_status;
                fmi2GetBooleanStatus(c: Fmi2Component, kind: Fmi2StatusKind, v: *mut Fmi2Boolean) -> Fmi2Status = fmi2_get_boolean_status;
                fmi2GetStringStatus(c: Fmi2Component, kind: Fmi2StatusKind, v: *mut Fmi2String) -> Fmi2Status = fmi2_get_string_status;
            }
        }
    };
}

/// One `#[no_mangle] extern "C"` symbol per line of [`export_fmi3!`] or [`export_fmi2!`],
/// forwarding to the generic method `$imp` of `$exports` (`ffi::Exports` or `fmi2::Exports2`).
#[doc(hidden)]
#[macro_export]
macro_rules! __fmi_symbols {
    ($exports:path; $($name:ident($($arg:ident: $t:ty),*) -> $ret:ty = $imp:ident;)*) => {$(
        #[no_mangle]
        pub unsafe extern "C" fn $name($($arg: $t),*) -> $ret {
            // SAFETY: the host's arguments are passed on unchanged; the FMI standard's contract on
            // them is the generic function's contract, and it checks what can be checked.
            unsafe { <M as $exports>::$imp($($arg),*) }
        }
    )*};
}
