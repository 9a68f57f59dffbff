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
    NearSingularity,
    Acceleration,
    AttitudeRate,
    BodyAcceleration,
    MotorSpeed,
    MotorAcceleration,
    CommandAboveFloor,
    CommandBelowCeiling,
    SingularityIndicator,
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

impl Var {
    /// Number of elements of the quantity (a vector of 3 or 4, or a scalar).
    pub const fn elements(self) -> usize {
        match self {
            Var::RotorSpeedCommand
            | Var::RotorSpeed
            | Var::MotorSpeed
            | Var::MotorAcceleration
            | Var::CommandAboveFloor
            | Var::CommandBelowCeiling
            | Var::InitialRotorSpeed => 4,
            Var::WindForce
            | Var::Position
            | Var::Velocity
            | Var::Attitude
            | Var::BodyRates
            | Var::Acceleration
            | Var::AttitudeRate
            | Var::BodyAcceleration
            | Var::Inertia
            | Var::TranslationalDrag
            | Var::RotationalDrag
            | Var::InitialPosition
            | Var::InitialVelocity
            | Var::InitialAttitude
            | Var::InitialBodyRates => 3,
            _ => 1,
        }
    }
}

/// How the model names a variable: the quantity, and for a scalar that is one element of a
/// vector quantity (e.g. one rotor's command), which element. Every variable of the FMU is a
/// scalar (FMI 2.0 has no arrays, and simple FMI 3.0 importers read one value per variable), so
/// every element of a vector quantity is a variable of its own, named `<quantity>_<suffix>`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Key {
    pub var: Var,
    pub element: Option<usize>,
}

/// The whole of a quantity.
pub const fn whole(var: Var) -> Key {
    Key { var, element: None }
}

/// One element of a vector quantity.
pub const fn element(var: Var, i: usize) -> Key {
    Key { var, element: Some(i) }
}

pub type Variable = fmi_export::Variable<Key>;

/// Units used by the variables, with their SI base-unit exponents.
pub const UNITS: &[Unit] = &[
    Unit::new("s", "Time").s(1),
    Unit::new("m", "Length").m(1),
    Unit::new("m/s", "Velocity").m(1).s(-1),
    Unit::new("m/s2", "Acceleration").m(1).s(-2),
    // Angles shown in degrees; angular velocities in deg/s (body and attitude rates), rotor
    // speeds in rpm (their variables say so).
    Unit::new("rad", "Angle").rad(1).display(&[("deg", 180.0 / std::f64::consts::PI)]),
    Unit::new("rad/s", "AngularVelocity").s(-1).rad(1).display(&[("deg/s", 180.0 / std::f64::consts::PI), ("rpm", 30.0 / std::f64::consts::PI)]),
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
    key: Key,
    vr: u32,
    name: &'static str,
    causality: Causality,
    variability: Variability,
    initial: Option<Initial>,
    unit: Option<&'static str>,
    description: &'static str,
) -> Variable {
    Variable {
        key,
        vr,
        name,
        value_type: ValueType::Float64,
        len: 1,
        causality,
        variability,
        initial,
        unit,
        description,
        derivative_of: None,
        range: None,
        event_indicator: false,
        display_unit: None,
    }
}

const fn input(var: Var, i: usize, vr: u32, name: &'static str, unit: &'static str, description: &'static str) -> Variable {
    v(element(var, i), vr, name, Causality::Input, Variability::Continuous, Some(Initial::Exact), Some(unit), description)
}

const fn output(var: Var, i: usize, vr: u32, name: &'static str, unit: &'static str, description: &'static str) -> Variable {
    v(element(var, i), vr, name, Causality::Output, Variability::Continuous, Some(Initial::Calculated), Some(unit), description)
}

/// A discrete Boolean output: it changes only at events (Model Exchange: where an event
/// indicator crosses zero; Co-Simulation: at communication points).
const fn flag(var: Var, vr: u32, name: &'static str, description: &'static str) -> Variable {
    Variable {
        value_type: ValueType::Boolean,
        ..v(whole(var), vr, name, Causality::Output, Variability::Discrete, Some(Initial::Calculated), None, description)
    }
}

/// The derivative of element `i` of `of`.
const fn derivative(var: Var, i: usize, vr: u32, name: &'static str, unit: &'static str, of: Var, description: &'static str) -> Variable {
    let mut x = v(element(var, i), vr, name, Causality::Local, Variability::Continuous, Some(Initial::Calculated), Some(unit), description);
    x.derivative_of = Some(element(of, i));
    x
}

/// The derivative of element `i` of `of` that is also an output (velocity).
const fn derivative_output(var: Var, i: usize, vr: u32, name: &'static str, unit: &'static str, of: Var, description: &'static str) -> Variable {
    let mut x = output(var, i, vr, name, unit, description);
    x.derivative_of = Some(element(of, i));
    x
}

const fn local_state(var: Var, i: usize, vr: u32, name: &'static str, unit: &'static str, description: &'static str) -> Variable {
    v(element(var, i), vr, name, Causality::Local, Variability::Continuous, Some(Initial::Calculated), Some(unit), description)
}

/// A Model Exchange event indicator: `saturated` and `near_singularity` flip where one crosses zero.
const fn indicator(key: Key, vr: u32, name: &'static str, unit: Option<&'static str>, description: &'static str) -> Variable {
    v(key, vr, name, Causality::Local, Variability::Continuous, Some(Initial::Calculated), unit, description).event_indicator()
}

const fn parameter(var: Var, vr: u32, name: &'static str, unit: &'static str, description: &'static str) -> Variable {
    v(whole(var), vr, name, Causality::Parameter, Variability::Fixed, Some(Initial::Exact), Some(unit), description)
}

/// Element `i` of a vector parameter.
const fn parameter_element(var: Var, i: usize, vr: u32, name: &'static str, unit: &'static str, description: &'static str) -> Variable {
    v(element(var, i), vr, name, Causality::Parameter, Variability::Fixed, Some(Initial::Exact), Some(unit), description)
}

use Causality as C;
use Initial as I;
use Var::*;
use Variability as V;

/// The largest start pitch declared (and so accepted): 1.5707963 rad, 27 nrad short of pi/2,
/// where eq 7 is singular. A range up to pi/2 itself declared a value the model refuses.
#[allow(clippy::approx_constant)] // deliberately short of FRAC_PI_2, not an approximation of it
const PITCH_LIMIT: f64 = 1.5707963;

// One row per variable, read positionally: kept as a table. Value references: 1-9 inputs,
// 10-29 outputs, 30-47 derivatives and local states, 49 calculated, 50-69 parameters, 70-89 start
// values, 90-98 event indicators.
#[rustfmt::skip]
pub const VARIABLES: &[Variable] = &[
    v(whole(Time), 0, "time", C::Independent, V::Continuous, None, Some("s"), "Simulation time"),
    input(RotorSpeedCommand, 0, 1, "rotor_speed_command_1", "rad/s", "Commanded speed of rotor 1 (+x arm), clipped to [0, max_rotor_speed]").shown_in("rpm"),
    input(RotorSpeedCommand, 1, 2, "rotor_speed_command_2", "rad/s", "Commanded speed of rotor 2 (-y arm), clipped to [0, max_rotor_speed]").shown_in("rpm"),
    input(RotorSpeedCommand, 2, 3, "rotor_speed_command_3", "rad/s", "Commanded speed of rotor 3 (-x arm), clipped to [0, max_rotor_speed]").shown_in("rpm"),
    input(RotorSpeedCommand, 3, 4, "rotor_speed_command_4", "rad/s", "Commanded speed of rotor 4 (+y arm), clipped to [0, max_rotor_speed]").shown_in("rpm"),
    input(WindForce, 0, 5, "wind_force_x", "N", "World-frame disturbance force along x, added to m x''"),
    input(WindForce, 1, 6, "wind_force_y", "N", "World-frame disturbance force along y, added to m y''"),
    input(WindForce, 2, 7, "wind_force_z", "N", "World-frame disturbance force along z, added to m z''"),
    output(Position, 0, 10, "position_x", "m", "World-frame position x"),
    output(Position, 1, 11, "position_y", "m", "World-frame position y"),
    output(Position, 2, 12, "position_z", "m", "World-frame position z (up)"),
    derivative_output(Velocity, 0, 13, "velocity_x", "m/s", Position, "World-frame velocity along x"),
    derivative_output(Velocity, 1, 14, "velocity_y", "m/s", Position, "World-frame velocity along y"),
    derivative_output(Velocity, 2, 15, "velocity_z", "m/s", Position, "World-frame velocity along z"),
    output(Attitude, 0, 16, "attitude_phi", "rad", "Roll phi (ZYX Euler angles)"),
    output(Attitude, 1, 17, "attitude_theta", "rad", "Pitch theta (ZYX Euler angles; eq 7 is singular at +-90 deg)"),
    output(Attitude, 2, 18, "attitude_psi", "rad", "Yaw psi (ZYX Euler angles)"),
    output(BodyRates, 0, 19, "body_rates_p", "rad/s", "Body angular rate p (about body x)"),
    output(BodyRates, 1, 20, "body_rates_q", "rad/s", "Body angular rate q (about body y)"),
    output(BodyRates, 2, 21, "body_rates_r", "rad/s", "Body angular rate r (about body z)"),
    output(RotorSpeed, 0, 22, "rotor_speed_1", "rad/s", "Speed of rotor 1 acting on the airframe: the clipped command, or the motor state with the lag on").shown_in("rpm"),
    output(RotorSpeed, 1, 23, "rotor_speed_2", "rad/s", "Speed of rotor 2 acting on the airframe: the clipped command, or the motor state with the lag on").shown_in("rpm"),
    output(RotorSpeed, 2, 24, "rotor_speed_3", "rad/s", "Speed of rotor 3 acting on the airframe: the clipped command, or the motor state with the lag on").shown_in("rpm"),
    output(RotorSpeed, 3, 25, "rotor_speed_4", "rad/s", "Speed of rotor 4 acting on the airframe: the clipped command, or the motor state with the lag on").shown_in("rpm"),
    flag(Saturated, 26, "saturated", "True while any rotor is at a limit: its command at or beyond 0 or max_rotor_speed (clipped); changes at events only"),
    flag(NearSingularity, 27, "near_singularity",
        "True while |pitch| is within 5 deg of 90 deg, where eq 7 (Euler angles) is singular: angles beyond are meaningless; changes at events only"),
    derivative(Acceleration, 0, 30, "acceleration_x", "m/s2", Velocity, "World-frame acceleration along x (eq 5)"),
    derivative(Acceleration, 1, 31, "acceleration_y", "m/s2", Velocity, "World-frame acceleration along y (eq 5)"),
    derivative(Acceleration, 2, 32, "acceleration_z", "m/s2", Velocity, "World-frame acceleration along z (eq 5)"),
    derivative(AttitudeRate, 0, 33, "attitude_rate_phi", "rad/s", Attitude, "Roll rate d phi / dt (eq 7)"),
    derivative(AttitudeRate, 1, 34, "attitude_rate_theta", "rad/s", Attitude, "Pitch rate d theta / dt (eq 7)"),
    derivative(AttitudeRate, 2, 35, "attitude_rate_psi", "rad/s", Attitude, "Yaw rate d psi / dt (eq 7)"),
    derivative(BodyAcceleration, 0, 36, "body_acceleration_p", "rad/s2", BodyRates, "Body angular acceleration dp/dt (eq 6)"),
    derivative(BodyAcceleration, 1, 37, "body_acceleration_q", "rad/s2", BodyRates, "Body angular acceleration dq/dt (eq 6)"),
    derivative(BodyAcceleration, 2, 38, "body_acceleration_r", "rad/s2", BodyRates, "Body angular acceleration dr/dt (eq 6)"),
    local_state(MotorSpeed, 0, 40, "motor_speed_1", "rad/s", "State of rotor 1's first-order motor lag (unused, constant, when motor_time_constant = 0)").shown_in("rpm"),
    local_state(MotorSpeed, 1, 41, "motor_speed_2", "rad/s", "State of rotor 2's first-order motor lag (unused, constant, when motor_time_constant = 0)").shown_in("rpm"),
    local_state(MotorSpeed, 2, 42, "motor_speed_3", "rad/s", "State of rotor 3's first-order motor lag (unused, constant, when motor_time_constant = 0)").shown_in("rpm"),
    local_state(MotorSpeed, 3, 43, "motor_speed_4", "rad/s", "State of rotor 4's first-order motor lag (unused, constant, when motor_time_constant = 0)").shown_in("rpm"),
    derivative(MotorAcceleration, 0, 44, "motor_acceleration_1", "rad/s2", MotorSpeed, "Rate of motor_speed_1 (zero when motor_time_constant = 0)"),
    derivative(MotorAcceleration, 1, 45, "motor_acceleration_2", "rad/s2", MotorSpeed, "Rate of motor_speed_2 (zero when motor_time_constant = 0)"),
    derivative(MotorAcceleration, 2, 46, "motor_acceleration_3", "rad/s2", MotorSpeed, "Rate of motor_speed_3 (zero when motor_time_constant = 0)"),
    derivative(MotorAcceleration, 3, 47, "motor_acceleration_4", "rad/s2", MotorSpeed, "Rate of motor_speed_4 (zero when motor_time_constant = 0)"),
    indicator(element(CommandAboveFloor, 0), 90, "command_above_floor_1", Some("rad/s"), "Event indicator: rotor_speed_command_1 - 0 (saturated at or below zero)").shown_in("rpm"),
    indicator(element(CommandBelowCeiling, 0), 91, "command_below_ceiling_1", Some("rad/s"), "Event indicator: max_rotor_speed - rotor_speed_command_1 (saturated at or below zero)").shown_in("rpm"),
    indicator(element(CommandAboveFloor, 1), 92, "command_above_floor_2", Some("rad/s"), "Event indicator: rotor_speed_command_2 - 0").shown_in("rpm"),
    indicator(element(CommandBelowCeiling, 1), 93, "command_below_ceiling_2", Some("rad/s"), "Event indicator: max_rotor_speed - rotor_speed_command_2").shown_in("rpm"),
    indicator(element(CommandAboveFloor, 2), 94, "command_above_floor_3", Some("rad/s"), "Event indicator: rotor_speed_command_3 - 0").shown_in("rpm"),
    indicator(element(CommandBelowCeiling, 2), 95, "command_below_ceiling_3", Some("rad/s"), "Event indicator: max_rotor_speed - rotor_speed_command_3").shown_in("rpm"),
    indicator(element(CommandAboveFloor, 3), 96, "command_above_floor_4", Some("rad/s"), "Event indicator: rotor_speed_command_4 - 0").shown_in("rpm"),
    indicator(element(CommandBelowCeiling, 3), 97, "command_below_ceiling_4", Some("rad/s"), "Event indicator: max_rotor_speed - rotor_speed_command_4").shown_in("rpm"),
    indicator(whole(SingularityIndicator), 98, "singularity_indicator", None,
        "Event indicator: cos(pitch) - sin(5 deg), at or below zero while near_singularity"),
    v(whole(HoverRotorSpeed), 49, "hover_rotor_speed", C::CalculatedParameter, V::Fixed, Some(I::Calculated), Some("rad/s"),
        "Rotor speed that carries the weight: sqrt(m g / (4 b))").shown_in("rpm"),
    parameter(Mass, 50, "mass", "kg", "Total mass m (Table 1)").ranged(0.01, 1000.0),
    parameter(ArmLength, 51, "arm_length", "m", "Distance l from motor shaft to centre (Table 1)").ranged(0.01, 10.0),
    parameter_element(Inertia, 0, 52, "inertia_x", "kg.m2", "Airframe inertia I_x (Table 1)").ranged(1e-06, 100.0),
    parameter_element(Inertia, 1, 53, "inertia_y", "kg.m2", "Airframe inertia I_y (Table 1)").ranged(1e-06, 100.0),
    parameter_element(Inertia, 2, 54, "inertia_z", "kg.m2", "Airframe inertia I_z (Table 1)").ranged(1e-06, 100.0),
    parameter(ThrustCoefficient, 55, "thrust_coefficient", "N.s2/rad2", "Rotor lift coefficient b, f_i = b w_i^2").ranged(1e-09, 1.0),
    parameter(DragTorqueCoefficient, 56, "drag_torque_coefficient", "N.m.s2/rad2", "Rotor drag torque coefficient d").ranged(0.0, 1.0),
    parameter(RotorInertia, 57, "rotor_inertia", "kg.m2", "Rotor inertia J_r (gyroscopic terms of eq 6)").ranged(0.0, 1.0),
    parameter_element(TranslationalDrag, 0, 58, "translational_drag_x", "N.s/m", "Translational drag K_dtx").ranged(0.0, 1000.0),
    parameter_element(TranslationalDrag, 1, 59, "translational_drag_y", "N.s/m", "Translational drag K_dty").ranged(0.0, 1000.0),
    parameter_element(TranslationalDrag, 2, 60, "translational_drag_z", "N.s/m", "Translational drag K_dtz").ranged(0.0, 1000.0),
    parameter_element(RotationalDrag, 0, 61, "rotational_drag_x", "N.m.s/rad", "Rotational drag K_dmx").ranged(0.0, 100.0),
    parameter_element(RotationalDrag, 1, 62, "rotational_drag_y", "N.m.s/rad", "Rotational drag K_dmy").ranged(0.0, 100.0),
    parameter_element(RotationalDrag, 2, 63, "rotational_drag_z", "N.m.s/rad", "Rotational drag K_dmz").ranged(0.0, 100.0),
    parameter(MaxRotorSpeed, 64, "max_rotor_speed", "rad/s", "Rotor saturation omega_max (Table 1)").shown_in("rpm").ranged(1.0, 100000.0),
    parameter(Gravity, 65, "gravity", "m/s2", "Gravitational acceleration g, acting along -z").ranged(0.0, 100.0),
    parameter(MotorTimeConstant, 66, "motor_time_constant", "s",
        "First-order motor lag time constant; 0 = rotors follow the clipped command at once (the paper)").ranged(0.0, 10.0),
    parameter(InternalStep, 67, "internal_step", "s", "Fixed RK4 step; a communication step runs as many of them as fit").ranged(1e-06, 0.1),
    parameter_element(InitialPosition, 0, 70, "initial_position_x", "m", "Position x at the start time"),
    parameter_element(InitialPosition, 1, 71, "initial_position_y", "m", "Position y at the start time"),
    parameter_element(InitialPosition, 2, 72, "initial_position_z", "m", "Position z at the start time"),
    parameter_element(InitialVelocity, 0, 73, "initial_velocity_x", "m/s", "World-frame velocity x at the start time"),
    parameter_element(InitialVelocity, 1, 74, "initial_velocity_y", "m/s", "World-frame velocity y at the start time"),
    parameter_element(InitialVelocity, 2, 75, "initial_velocity_z", "m/s", "World-frame velocity z at the start time"),
    parameter_element(InitialAttitude, 0, 76, "initial_attitude_phi", "rad", "Roll at the start time"),
    parameter_element(InitialAttitude, 1, 77, "initial_attitude_theta", "rad", "Pitch at the start time (|theta| < pi/2)").ranged(-PITCH_LIMIT, PITCH_LIMIT),
    parameter_element(InitialAttitude, 2, 78, "initial_attitude_psi", "rad", "Yaw at the start time"),
    parameter_element(InitialBodyRates, 0, 79, "initial_body_rates_p", "rad/s", "Body rate p at the start time"),
    parameter_element(InitialBodyRates, 1, 80, "initial_body_rates_q", "rad/s", "Body rate q at the start time"),
    parameter_element(InitialBodyRates, 2, 81, "initial_body_rates_r", "rad/s", "Body rate r at the start time"),
    parameter_element(InitialRotorSpeed, 0, 82, "initial_rotor_speed_1", "rad/s", "Speed of rotor 1 at the start time (used with the motor lag)").shown_in("rpm").ranged(0.0, 100000.0),
    parameter_element(InitialRotorSpeed, 1, 83, "initial_rotor_speed_2", "rad/s", "Speed of rotor 2 at the start time (used with the motor lag)").shown_in("rpm").ranged(0.0, 100000.0),
    parameter_element(InitialRotorSpeed, 2, 84, "initial_rotor_speed_3", "rad/s", "Speed of rotor 3 at the start time (used with the motor lag)").shown_in("rpm").ranged(0.0, 100000.0),
    parameter_element(InitialRotorSpeed, 3, 85, "initial_rotor_speed_4", "rad/s", "Speed of rotor 4 at the start time (used with the motor lag)").shown_in("rpm").ranged(0.0, 100000.0),
];

pub fn by_vr(vr: u32) -> Option<&'static Variable> {
    VARIABLES.iter().find(|v| v.vr == vr)
}

pub fn by_key(key: Key) -> Option<&'static Variable> {
    VARIABLES.iter().find(|v| v.key == key)
}

pub fn by_name(name: &str) -> Option<&'static Variable> {
    VARIABLES.iter().find(|v| v.name == name)
}

/// The variables that make up `name`, in element order: the one variable of that name, or the
/// elements `<name>_<suffix>` of a vector quantity (`inertia` is inertia_x, inertia_y, inertia_z),
/// so scenario files may set a vector parameter in one go.
pub fn elements(name: &str) -> Vec<&'static Variable> {
    if let Some(v) = by_name(name) {
        return vec![v];
    }
    let mut found: Vec<&'static Variable> = VARIABLES
        .iter()
        .filter(|v| v.key.element.is_some())
        .filter(|v| v.name.strip_prefix(name).and_then(|rest| rest.strip_prefix('_')).is_some_and(|suffix| !suffix.contains('_')))
        .collect();
    found.sort_by_key(|v| v.key.element);
    let whole = found.first().map(|v| v.key.var);
    if found.iter().any(|v| Some(v.key.var) != whole) || whole.is_some_and(|w| w.elements() != found.len()) {
        return vec![];
    }
    found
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
        let order: Vec<Key> = VARIABLES.iter().filter_map(|v| v.derivative_of).collect();
        let expected: Vec<Key> = [Var::Position, Var::Velocity, Var::Attitude, Var::BodyRates, Var::MotorSpeed]
            .iter()
            .flat_map(|&q| (0..q.elements()).map(move |i| element(q, i)))
            .collect();
        assert_eq!(order, expected);
    }

    #[test]
    fn every_variable_is_a_scalar_and_vector_quantities_have_all_their_elements() {
        assert!(VARIABLES.iter().all(|v| v.len == 1));
        let names = |q: &str| elements(q).iter().map(|v| v.name).collect::<Vec<_>>();
        assert_eq!(names("inertia"), ["inertia_x", "inertia_y", "inertia_z"]);
        assert_eq!(names("rotor_speed"), ["rotor_speed_1", "rotor_speed_2", "rotor_speed_3", "rotor_speed_4"]);
        assert_eq!(names("initial_body_rates"), ["initial_body_rates_p", "initial_body_rates_q", "initial_body_rates_r"]);
        assert_eq!(names("mass"), ["mass"]);
        assert!(elements("rotor").is_empty() && elements("speed_1").is_empty());
        for v in VARIABLES.iter().filter(|v| v.key.element.is_some()) {
            let q = v.key.var;
            let of_q = VARIABLES.iter().filter(|w| w.key.var == q).count();
            assert_eq!(of_q, q.elements(), "{}", v.name);
        }
    }
}
