//! The paper's control law as a library: reference trajectories, the backstepping inner loop
//! (eq 15), PID-type ILC (eq 18) with the fuzzy gain tuner (Table 2). It sees a measurement and
//! its own nominal model of the vehicle, never the plant's state or parameters; no loop and no
//! transport (the `quadhil-sim` runner drives it, in this process or another).

pub mod delay;
pub mod estimator;
pub mod fuzzy;
pub mod ilc;
pub mod inner_loop;
pub mod learning;
pub mod norm_optimal;
pub mod trajectory;

/// What the controller sees of the vehicle: the outputs a real one reports (position, velocity,
/// attitude, body rates, rotor speeds), the plant's output record.
pub type Measurement = quadrotor::outputs::PlantOutputs;
