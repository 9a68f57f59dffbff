//! The quadrotor plant of quadhil.
//!
//! - [`dynamics`]: the paper's nonlinear model (eqs 5-7) and its RK4 integration. Pure Rust.
//! - [`disturbance`]: world-frame forces on the vehicle (the paper's wind, gusts).
//! - [`variables`]: the one table of FMU variables (value references, units, causality).
//! - [`model`]: the quadrotor as an FMU model (values, start values, steps).
//! - [`package`]: quadrotor.fmu from the built library.
//!
//! The FMI 3.0 API itself is the generic `fmi-export` layer, instantiated once below.

pub mod disturbance;
pub mod dynamics;
pub mod model;
pub mod outputs;
pub mod package;
pub mod variables;

fmi_export::export_fmi3!(crate::model::Quadrotor);
