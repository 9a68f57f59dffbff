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
