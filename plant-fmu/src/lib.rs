//! The quadrotor plant of quadhil.
//!
//! - [`dynamics`]: the paper's nonlinear model (eqs 5-7) and its RK4 integration. Pure Rust.
//! - [`disturbance`]: world-frame forces on the vehicle (the paper's wind, gusts).
//! - [`variables`]: the one table of FMU variables (value references, units, causality).
//! - [`model`]: the quadrotor as an FMU model (values, start values, steps).
//! - [`package`]: quadrotor.fmu (FMI 3.0 or 2.0) from the built libraries.
//! - [`reference`]: the reference result the FMU ships and the tests reproduce.
//!
//! The FMI 3.0 and 2.0 APIs are the generic `fmi-export` layer, instantiated below: one library
//! serves both FMUs.

pub mod disturbance;
pub mod dynamics;
pub mod model;
pub mod outputs;
pub mod package;
pub mod reference;
pub mod variables;

fmi_export::export_fmi3!(crate::model::Quadrotor);
fmi_export::export_fmi2!(crate::model::Quadrotor);
