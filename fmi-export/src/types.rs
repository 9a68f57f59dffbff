//! C types of the FMI 3.0 headers (fmi3PlatformTypes.h, fmi3FunctionTypes.h) as Rust sees them.

use std::ffi::{c_char, c_void};

pub type Fmi3Instance = *mut c_void;
pub type Fmi3InstanceEnvironment = *mut c_void;
pub type Fmi3FmuState = *mut c_void;
pub type Fmi3ValueReference = u32;
pub type Fmi3String = *const c_char;
pub type Fmi3Byte = u8;
pub type Fmi3Binary = *const Fmi3Byte;
pub type Fmi3Boolean = bool;
pub type Fmi3Clock = bool;

#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fmi3Status {
    Ok = 0,
    Warning = 1,
    Discard = 2,
    Error = 3,
    Fatal = 4,
}

/// fmi3DependencyKind and fmi3IntervalQualifier are C enums: passed as int.
pub type Fmi3DependencyKind = i32;
pub type Fmi3IntervalQualifier = i32;

pub type Fmi3LogMessageCallback = Option<unsafe extern "C" fn(env: Fmi3InstanceEnvironment, status: Fmi3Status, category: Fmi3String, message: Fmi3String)>;

/// The callbacks we accept but never call (the layer declares no intermediate update and no
/// Scheduled Execution), so an opaque pointer is all we need of them.
pub type OpaqueCallback = *const c_void;

// ----- FMI 2.0 (fmi2TypesPlatform.h, fmi2FunctionTypes.h) -----

pub type Fmi2Component = *mut c_void;
pub type Fmi2ComponentEnvironment = *mut c_void;
pub type Fmi2FmuState = *mut c_void;
pub type Fmi2ValueReference = u32;
pub type Fmi2Real = f64;
pub type Fmi2Integer = i32;
/// fmi2Boolean is an int: 0 is false, anything else true.
pub type Fmi2Boolean = i32;
pub type Fmi2String = *const c_char;
pub type Fmi2Byte = c_char;
/// The status codes of FMI 2.0 are those of FMI 3.0 (fmi2Pending, 5, is never returned).
pub type Fmi2Status = Fmi3Status;
/// fmi2Type and fmi2StatusKind are C enums: passed as int.
pub type Fmi2Type = i32;
pub type Fmi2StatusKind = i32;

pub const FMI2_MODEL_EXCHANGE: Fmi2Type = 0;
pub const FMI2_CO_SIMULATION: Fmi2Type = 1;

/// The logger is variadic: `message` is a printf format (the layer escapes every `%`).
pub type Fmi2CallbackLogger =
    Option<unsafe extern "C" fn(env: Fmi2ComponentEnvironment, instance_name: Fmi2String, status: Fmi2Status, category: Fmi2String, message: Fmi2String, ...)>;

#[repr(C)]
pub struct Fmi2CallbackFunctions {
    pub logger: Fmi2CallbackLogger,
    /// allocateMemory, freeMemory and stepFinished: never called (the XML says
    /// canNotUseMemoryManagementFunctions and the FMU never runs asynchronously).
    pub allocate_memory: OpaqueCallback,
    pub free_memory: OpaqueCallback,
    pub step_finished: OpaqueCallback,
    pub component_environment: Fmi2ComponentEnvironment,
}

#[repr(C)]
pub struct Fmi2EventInfo {
    pub new_discrete_states_needed: Fmi2Boolean,
    pub terminate_simulation: Fmi2Boolean,
    pub nominals_of_continuous_states_changed: Fmi2Boolean,
    pub values_of_continuous_states_changed: Fmi2Boolean,
    pub next_event_time_defined: Fmi2Boolean,
    pub next_event_time: Fmi2Real,
}
