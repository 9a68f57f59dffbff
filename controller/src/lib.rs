//! The paper's control law as a library: reference trajectories, the backstepping inner loop
//! (eq 15), PID-type ILC (eq 18) with the fuzzy gain tuner (Table 2), and an in-process closed
//! loop with the plant dynamics. No transport code: the bridge crate runs this in its own process.

pub mod closed_loop;
pub mod fuzzy;
pub mod ilc;
pub mod inner_loop;
pub mod learning;
pub mod trajectory;

/// What the controller sees of the vehicle: the outputs a real one reports (position, velocity,
/// attitude, body rates, rotor speeds), in the plant's state layout.
pub type Measurement = quadrotor::dynamics::State;
