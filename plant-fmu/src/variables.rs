//! The one table of model variables. Value references, names, units and FMI attributes live here
//! only: the model code, the FMI layer and the generated modelDescription.xml all read it.

use fmi_export::{Causality, Initial, Unit, ValueType, Variability};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Var {
    Time,
    RotorSpeedCommand,
    WindForce,
    Position,
    Velocity,
    Attitude,
    BodyRates,
    RotorSpeed,
    Saturated,
    Acceleration,
    AttitudeRate,
    BodyAcceleration,
    RotorAcceleration,
    HoverRotorSpeed,
    Mass,
    ArmLength,
    Inertia,
    ThrustCoefficient,
    DragTorqueCoefficient,
    RotorInertia,
    TranslationalDrag,
    RotationalDrag,
    MaxRotorSpeed,
    Gravity,
    MotorTimeConstant,
    InternalStep,
    InitialPosition,
    InitialVelocity,
    InitialAttitude,
    InitialBodyRates,
    InitialRotorSpeed,
}

/// How the model names a variable: the quantity, and for a scalar that is one element of a
/// vector quantity (e.g. one rotor's command), which element. fmpy feeds inputs as one table, so
/// inputs are scalars while outputs may be arrays.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Key {
    pub var: Var,
    pub element: Option<usize>,
}

/// The whole of a quantity.
pub const fn whole(var: Var) -> Key {
    Key { var, element: None }
}

pub type Variable = fmi_export::Variable<Key>;

/// Units used by the variables, with their SI base-unit exponents.
pub const UNITS: &[Unit] = &[
    Unit::new("s", "Time").s(1),
    Unit::new("m", "Length").m(1),
    Unit::new("m/s", "Velocity").m(1).s(-1),
    Unit::new("m/s2", "Acceleration").m(1).s(-2),
    // Shown in degrees; angular velocities (body rates and rotor speeds share the unit) in rpm.
    Unit::new("rad", "Angle").rad(1).display("deg", 180.0 / std::f64::consts::PI),
    Unit::new("rad/s", "AngularVelocity").s(-1).rad(1).display("rpm", 30.0 / std::f64::consts::PI),
    Unit::new("rad/s2", "AngularAcceleration").s(-2).rad(1),
    Unit::new("kg", "Mass").kg(1),
    Unit::new("kg.m2", "Inertia").kg(1).m(2),
    Unit::new("N", "Force").kg(1).m(1).s(-2),
    Unit::new("N.s2/rad2", "ThrustCoefficient").kg(1).m(1).rad(-2),
    Unit::new("N.m.s2/rad2", "TorqueCoefficient").kg(1).m(2).rad(-2),
    Unit::new("N.s/m", "TranslationalDamping").kg(1).s(-1),
    Unit::new("N.m.s/rad", "RotationalDamping").kg(1).m(2).s(-1).rad(-1),
];

#[allow(clippy::too_many_arguments)] // one row of the table, read positionally
const fn v(
    var: Var,
    vr: u32,
    name: &'static str,
    len: usize,
    causality: Causality,
    variability: Variability,
    initial: Option<Initial>,
    unit: Option<&'static str>,
    description: &'static str,
) -> Variable {
    Variable {
        key: whole(var),
        vr,
        name,
        value_type: ValueType::Float64,
        len,
        causality,
        variability,
        initial,
        unit,
        description,
        derivative_of: None,
        range: None,
    }
}

const fn input(var: Var, element: usize, vr: u32, name: &'static str, unit: &'static str, description: &'static str) -> Variable {
    let mut x = v(var, vr, name, 1, Causality::Input, Variability::Continuous, Some(Initial::Exact), Some(unit), description);
    x.key.element = Some(element);
    x
}

const fn output(var: Var, vr: u32, name: &'static str, len: usize, unit: &'static str, description: &'static str) -> Variable {
    v(var, vr, name, len, Causality::Output, Variability::Continuous, Some(Initial::Calculated), Some(unit), description)
}

const fn derivative(var: Var, vr: u32, name: &'static str, len: usize, unit: &'static str, of: Var, description: &'static str) -> Variable {
    let mut x = v(var, vr, name, len, Causality::Local, Variability::Continuous, Some(Initial::Calculated), Some(unit), description);
    x.derivative_of = Some(whole(of));
    x
}

const fn parameter(var: Var, vr: u32, name: &'static str, len: usize, unit: &'static str, description: &'static str) -> Variable {
    v(var, vr, name, len, Causality::Parameter, Variability::Fixed, Some(Initial::Exact), Some(unit), description)
}

use Causality as C;
use Initial as I;
use Variability as V;

// One row per variable, read positionally: kept as a table.
#[rustfmt::skip]
pub const VARIABLES: &[Variable] = &[
    v(Var::Time, 0, "time", 1, C::Independent, V::Continuous, None, Some("s"), "Simulation time"),
    input(Var::RotorSpeedCommand, 0, 1, "rotor_speed_command_1", "rad/s", "Commanded speed of rotor 1 (+x arm), clipped to [0, max_rotor_speed]"),
    input(Var::RotorSpeedCommand, 1, 2, "rotor_speed_command_2", "rad/s", "Commanded speed of rotor 2 (-y arm), clipped to [0, max_rotor_speed]"),
    input(Var::RotorSpeedCommand, 2, 3, "rotor_speed_command_3", "rad/s", "Commanded speed of rotor 3 (-x arm), clipped to [0, max_rotor_speed]"),
    input(Var::RotorSpeedCommand, 3, 4, "rotor_speed_command_4", "rad/s", "Commanded speed of rotor 4 (+y arm), clipped to [0, max_rotor_speed]"),
    input(Var::WindForce, 0, 5, "wind_force_x", "N", "World-frame disturbance force along x, added to m x''"),
    input(Var::WindForce, 1, 6, "wind_force_y", "N", "World-frame disturbance force along y, added to m y''"),
    input(Var::WindForce, 2, 7, "wind_force_z", "N", "World-frame disturbance force along z, added to m z''"),
    output(Var::Position, 10, "position", 3, "m", "World-frame position x, y, z (z up)"),
    {
        let mut x = output(Var::Velocity, 11, "velocity", 3, "m/s", "World-frame velocity");
        x.derivative_of = Some(whole(Var::Position));
        x
    },
    output(Var::Attitude, 12, "attitude", 3, "rad", "ZYX Euler angles phi (roll), theta (pitch), psi (yaw)"),
    output(Var::BodyRates, 13, "body_rates", 3, "rad/s", "Body angular rates p, q, r"),
    output(Var::RotorSpeed, 14, "rotor_speed", 4, "rad/s", "Actual rotor speeds w1..w4 acting on the airframe"),
    Variable {
        key: whole(Var::Saturated),
        vr: 15,
        name: "saturated",
        value_type: ValueType::Boolean,
        len: 1,
        causality: C::Output,
        variability: V::Discrete,
        initial: Some(I::Calculated),
        unit: None,
        description: "True while any rotor is at a limit: its command at or beyond 0 or max_rotor_speed (clipped)",
        derivative_of: None,
        range: None,
    },
    derivative(Var::Acceleration, 16, "acceleration", 3, "m/s2", Var::Velocity, "World-frame acceleration (eq 5)"),
    derivative(Var::AttitudeRate, 17, "attitude_rate", 3, "rad/s", Var::Attitude, "Euler angle rates (eq 7)"),
    derivative(Var::BodyAcceleration, 18, "body_acceleration", 3, "rad/s2", Var::BodyRates, "Body angular acceleration (eq 6)"),
    derivative(Var::RotorAcceleration, 19, "rotor_acceleration", 4, "rad/s2", Var::RotorSpeed,
        "Rotor speed rates of the first-order motor lag (zero when motor_time_constant = 0)"),
    v(Var::HoverRotorSpeed, 20, "hover_rotor_speed", 1, C::CalculatedParameter, V::Fixed, Some(I::Calculated), Some("rad/s"),
        "Rotor speed that carries the weight: sqrt(m g / (4 b))"),
    parameter(Var::Mass, 30, "mass", 1, "kg", "Total mass m (Table 1)").ranged(0.01, 1000.0),
    parameter(Var::ArmLength, 31, "arm_length", 1, "m", "Distance l from motor shaft to centre (Table 1)").ranged(0.01, 10.0),
    parameter(Var::Inertia, 32, "inertia", 3, "kg.m2", "Airframe inertia I_x, I_y, I_z (Table 1)").ranged(1e-06, 100.0),
    parameter(Var::ThrustCoefficient, 33, "thrust_coefficient", 1, "N.s2/rad2", "Rotor lift coefficient b, f_i = b w_i^2").ranged(1e-09, 1.0),
    parameter(Var::DragTorqueCoefficient, 34, "drag_torque_coefficient", 1, "N.m.s2/rad2", "Rotor drag torque coefficient d").ranged(0.0, 1.0),
    parameter(Var::RotorInertia, 35, "rotor_inertia", 1, "kg.m2", "Rotor inertia J_r (gyroscopic terms of eq 6)").ranged(0.0, 1.0),
    parameter(Var::TranslationalDrag, 36, "translational_drag", 3, "N.s/m", "Translational drag K_dtx, K_dty, K_dtz").ranged(0.0, 1000.0),
    parameter(Var::RotationalDrag, 37, "rotational_drag", 3, "N.m.s/rad", "Rotational drag K_dmx, K_dmy, K_dmz").ranged(0.0, 100.0),
    parameter(Var::MaxRotorSpeed, 38, "max_rotor_speed", 1, "rad/s", "Rotor saturation omega_max (Table 1)").ranged(1.0, 100000.0),
    parameter(Var::Gravity, 39, "gravity", 1, "m/s2", "Gravitational acceleration g, acting along -z").ranged(0.0, 100.0),
    parameter(Var::MotorTimeConstant, 40, "motor_time_constant", 1, "s",
        "First-order motor lag time constant; 0 = rotors follow the clipped command at once (the paper)").ranged(0.0, 10.0),
    parameter(Var::InternalStep, 41, "internal_step", 1, "s", "Fixed RK4 step; a communication step runs as many of them as fit").ranged(1e-06, 0.1),
    parameter(Var::InitialPosition, 42, "initial_position", 3, "m", "Position at the start time"),
    parameter(Var::InitialVelocity, 43, "initial_velocity", 3, "m/s", "World-frame velocity at the start time"),
    parameter(Var::InitialAttitude, 44, "initial_attitude", 3, "rad", "Euler angles at the start time (|theta| < pi/2)"),
    parameter(Var::InitialBodyRates, 45, "initial_body_rates", 3, "rad/s", "Body rates at the start time"),
    parameter(Var::InitialRotorSpeed, 46, "initial_rotor_speed", 4, "rad/s", "Rotor speeds at the start time (used with the motor lag)").ranged(0.0, 100000.0),
];

pub fn by_vr(vr: u32) -> Option<&'static Variable> {
    VARIABLES.iter().find(|v| v.vr == vr)
}

pub fn by_var(var: Var) -> Option<&'static Variable> {
    VARIABLES.iter().find(|v| v.key == whole(var))
}

pub fn by_name(name: &str) -> Option<&'static Variable> {
    VARIABLES.iter().find(|v| v.name == name)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_passes_the_layers_checks() {
        fmi_export::description::check_table::<crate::model::Quadrotor>().unwrap();
    }

    #[test]
    fn derivatives_follow_the_state_order() {
        // The continuous state vector is the order of the derivatives in the table; the model's
        // state arrays (dynamics::State::to_array) use the same order.
        let order: Vec<Var> = VARIABLES.iter().filter_map(|v| v.derivative_of).map(|k| k.var).collect();
        assert_eq!(order, [Var::Position, Var::Velocity, Var::Attitude, Var::BodyRates, Var::RotorSpeed]);
    }
}
