//! The quadrotor plant of quadhil.
//!
//! - [`dynamics`]: the paper's nonlinear model (eqs 5-7) and its RK4 integration. Pure Rust.
//! - [`variables`]: the one table of FMU variables (value references, units, causality).
//! - [`model`]: the quadrotor as an FMU model (values, start values, steps).
//! - [`fmi`]: the generic FMI 3.0 layer: C ABI exports, state machine, argument checks.
//! - [`model_description`] and [`package`]: modelDescription.xml and the `.fmu` archive.

pub mod disturbance;
pub mod dynamics;
pub mod fmi;
pub mod model;
pub mod model_description;
pub mod package;
pub mod variables;
