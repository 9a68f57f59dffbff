//! The quadrotor as an FMU model: its variables' values, start values and one step.
//! It implements the generic `fmi::Model` trait; it knows nothing about C pointers or FMI states.

use crate::dynamics::{self, Inputs, Params, State, STATE_LEN};
use crate::variables::{element, whole, Key, Var, Variable, UNITS, VARIABLES};
use fmi_export::{Capabilities, DefaultExperiment, Model, ModelInfo, Refusal, Unit};

/// The fixed RK4 step unless the internal_step parameter says otherwise [s] (its declared range
/// is [1e-6, 0.1] s: beyond 0.1 s RK4 on this vehicle is not meaningful, below 1e-6 s a step costs
/// a million of them per simulated second).
pub const DEFAULT_INTERNAL_STEP: f64 = 1e-3;
/// Most internal RK4 steps one fmi3DoStep may take (about a second of work here): a longer
/// communication step is refused with this limit named, instead of running for minutes.
pub const MAX_INTERNAL_STEPS_PER_DO_STEP: u64 = 1_000_000;

#[derive(Clone, Debug, PartialEq)]
pub struct Quadrotor {
    pub params: Params,
    pub internal_step: f64,
    pub initial: State,
    pub inputs: Inputs,
    pub state: State,
    /// The discrete outputs, as evaluated at the last event (`update_discrete_states`).
    pub saturated: bool,
    pub near_singularity: bool,
}

impl Default for Quadrotor {
    fn default() -> Self {
        let params = Params::default();
        let hover = params.hover_rotor_speed();
        let initial = State { rotor_speed: [hover; 4], ..State::default() };
        let inputs = Inputs { rotor_speed_command: [hover; 4], wind_force: [0.0; 3] };
        Quadrotor { params, internal_step: DEFAULT_INTERNAL_STEP, initial, inputs, state: initial, saturated: false, near_singularity: false }
    }
}

impl Quadrotor {
    fn clipped_command(&self) -> ([f64; 4], bool) {
        dynamics::clip_commands(&self.params, &self.inputs.rotor_speed_command)
    }

    fn rate(&self) -> State {
        let (cmd, _) = self.clipped_command();
        dynamics::derivative(&self.params, &self.state, &cmd, &self.inputs.wind_force)
    }

    /// Every f64 the model holds, in a fixed order (for FMU state serialization).
    fn to_values(&self) -> Vec<f64> {
        let p = &self.params;
        let mut out = Vec::with_capacity(SERIALIZED_VALUES);
        out.extend([p.mass, p.arm_length]);
        out.extend(p.inertia);
        out.extend([p.thrust_coefficient, p.drag_torque_coefficient, p.rotor_inertia]);
        out.extend(p.translational_drag);
        out.extend(p.rotational_drag);
        out.extend([p.max_rotor_speed, p.gravity, p.motor_time_constant, self.internal_step]);
        out.extend(self.initial.to_array());
        out.extend(self.inputs.rotor_speed_command);
        out.extend(self.inputs.wind_force);
        out.extend(self.state.to_array());
        out.extend([f64::from(u8::from(self.saturated)), f64::from(u8::from(self.near_singularity))]);
        out
    }

    fn from_values(v: &[f64]) -> Option<Quadrotor> {
        if v.len() != SERIALIZED_VALUES {
            return None;
        }
        let mut i = 0;
        let mut take = |n: usize| {
            let s = &v[i..i + n];
            i += n;
            s
        };
        let a3 = |s: &[f64]| [s[0], s[1], s[2]];
        let a4 = |s: &[f64]| [s[0], s[1], s[2], s[3]];
        let mass = take(1)[0];
        let arm_length = take(1)[0];
        let inertia = a3(take(3));
        let thrust_coefficient = take(1)[0];
        let drag_torque_coefficient = take(1)[0];
        let rotor_inertia = take(1)[0];
        let translational_drag = a3(take(3));
        let rotational_drag = a3(take(3));
        let max_rotor_speed = take(1)[0];
        let gravity = take(1)[0];
        let motor_time_constant = take(1)[0];
        let internal_step = take(1)[0];
        let mut initial = [0.0; STATE_LEN];
        initial.copy_from_slice(take(STATE_LEN));
        let rotor_speed_command = a4(take(4));
        let wind_force = a3(take(3));
        let mut state = [0.0; STATE_LEN];
        state.copy_from_slice(take(STATE_LEN));
        let flag = |x: f64| (x == 0.0 || x == 1.0).then_some(x == 1.0);
        let flags = take(2);
        let (saturated, near_singularity) = (flag(flags[0])?, flag(flags[1])?);
        Some(Quadrotor {
            params: Params {
                mass,
                arm_length,
                inertia,
                thrust_coefficient,
                drag_torque_coefficient,
                rotor_inertia,
                translational_drag,
                rotational_drag,
                max_rotor_speed,
                gravity,
                motor_time_constant,
            },
            internal_step,
            initial: State::from_array(&initial),
            inputs: Inputs { rotor_speed_command, wind_force },
            state: State::from_array(&state),
            saturated,
            near_singularity,
        })
    }
}

impl Quadrotor {
    /// Everything a valid model satisfies: parameters finite, positive where they must be and
    /// within their declared ranges; a motor lag RK4 can integrate at the internal step; a start
    /// attitude off eq 7's singularity; finite inputs, start state and state.
    pub fn check(&self) -> Result<(), String> {
        self.params.check()?;
        for var in VARIABLES.iter().filter(|v| v.range.is_some() && v.causality == fmi_export::Causality::Parameter) {
            let mut buf = [0.0; 4];
            let values = buf.get_mut(..var.len).ok_or_else(|| format!("{} has {} elements", var.name, var.len))?;
            self.get_float64(var, values)?;
            var.check_range(values)?;
        }
        let (tau, h) = (self.params.motor_time_constant, self.internal_step);
        if tau > 0.0 && tau < 0.5 * h {
            return Err(format!(
                "motor_time_constant = {tau} s is below half the internal_step = {h} s, where RK4 is unstable: use 0 (no lag) or a shorter internal_step"
            ));
        }
        let theta = self.initial.attitude[1];
        if theta.is_nan() || theta.abs() >= std::f64::consts::FRAC_PI_2 {
            return Err(format!("initial_attitude theta = {theta} must satisfy |theta| < pi/2 (eq 7 is singular there)"));
        }
        let finite = |what: &str, v: &[f64]| match v.iter().find(|x| !x.is_finite()) {
            Some(x) => Err(format!("{what} holds {x}, which is not finite")),
            None => Ok(()),
        };
        finite("rotor_speed_command", &self.inputs.rotor_speed_command)?;
        finite("wind_force", &self.inputs.wind_force)?;
        finite("the start state", &self.initial.to_array())?;
        finite("the state", &self.state.to_array())?;
        Ok(())
    }

    /// Sets a parameter by its FMU name, or a vector parameter by its quantity's name (`inertia`
    /// for inertia_x, inertia_y, inertia_z), with the FMU's own checks (what fmi3SetFloat64 does
    /// before initialization); unknown names, wrong sizes and out-of-range values are refused.
    pub fn set_parameter(&mut self, name: &str, values: &[f64]) -> Result<(), String> {
        let vars = crate::variables::elements(name);
        if vars.is_empty() || vars.iter().any(|v| v.causality != fmi_export::Causality::Parameter) {
            return Err(format!("{name:?} is not a parameter of the quadrotor FMU"));
        }
        if values.len() != vars.len() {
            return Err(format!("needs {} value(s), got {}", vars.len(), values.len()));
        }
        let mut next = self.clone();
        for (var, value) in vars.iter().zip(values) {
            next.set_float64(var, std::slice::from_ref(value))?;
            var.check_range(std::slice::from_ref(value))?;
        }
        next.initialize()?;
        *self = next;
        Ok(())
    }

    /// What the layer logs once per instance: the attitude reached the Euler-angle singularity.
    fn singularity_warning(&self) -> Option<String> {
        self.near_singularity.then(|| dynamics::singularity_warning(self.state.attitude[1]))
    }
}

/// The vector quantity a one-element variable belongs to (e.g. all four rotor commands).
fn whole_of(element: &Variable) -> Variable {
    Variable { key: whole(element.key.var), len: element.key.var.elements(), ..*element }
}

const SERIALIZED_VALUES: usize = 17 + 1 + STATE_LEN + 7 + STATE_LEN + 2;

/// What each output and derivative depends on (FMI ModelStructure), read off eqs 5-7 and the
/// motor lag: outputs are states except the acting rotor speed, which is the clipped command
/// when there is no motor lag (a parameter; the XML must hold for every value, so it lists both).
fn dependencies_of(key: Key) -> Option<Vec<Key>> {
    use Var::*;
    let all = |q: Var| (0..q.elements()).map(move |i| element(q, i));
    let rotors = || all(RotorSpeedCommand).chain(all(MotorSpeed));
    let i = key.element.unwrap_or(0);
    let deps: Vec<Key> = match key.var {
        Position | Velocity | Attitude | BodyRates if key.element.is_some() => vec![key],
        RotorSpeed => vec![element(RotorSpeedCommand, i), element(MotorSpeed, i)],
        Saturated => all(RotorSpeedCommand).collect(),
        NearSingularity => vec![element(Attitude, 1)],
        // Eq 5: thrust along the body z axis (all angles for x and y; roll and pitch for z),
        // the rotors, drag on the own velocity, the own wind component.
        Acceleration => {
            let angles: Vec<Key> = if i == 2 { vec![element(Attitude, 0), element(Attitude, 1)] } else { all(Attitude).collect() };
            angles.into_iter().chain([element(Velocity, i)]).chain(rotors()).chain([element(WindForce, i)]).collect()
        }
        // Eq 7.
        AttitudeRate => {
            let angles: &[usize] = if i == 1 { &[0] } else { &[0, 1] };
            let rates: &[usize] = if i == 0 { &[0, 1, 2] } else { &[1, 2] };
            angles.iter().map(|&a| element(Attitude, a)).chain(rates.iter().map(|&r| element(BodyRates, r))).collect()
        }
        // Eq 6: every body rate appears in every row (coupling, drag, gyroscopic term), and the rotors.
        BodyAcceleration => all(BodyRates).chain(rotors()).collect(),
        MotorAcceleration => vec![element(RotorSpeedCommand, i), element(MotorSpeed, i)],
        CommandAboveFloor | CommandBelowCeiling => vec![element(RotorSpeedCommand, i)],
        SingularityIndicator => vec![element(Attitude, 1)],
        _ => return None,
    };
    Some(deps)
}

fn copy_into(out: &mut [f64], src: &[f64]) -> Result<(), String> {
    if out.len() != src.len() {
        return Err(format!("expected {} values, got {}", src.len(), out.len()));
    }
    out.copy_from_slice(src);
    Ok(())
}

fn array<const N: usize>(values: &[f64]) -> Result<[f64; N], String> {
    <[f64; N]>::try_from(values).map_err(|_| format!("expected {N} values, got {}", values.len()))
}

fn scalar(values: &[f64]) -> Result<f64, String> {
    Ok(array::<1>(values)?[0])
}

impl Model for Quadrotor {
    type Key = Key;

    const INFO: ModelInfo = ModelInfo {
        identifier: "quadrotor",
        description: "Quadrotor UAV plant: full nonlinear model of Fuzzy PID-Type ILC for Quadrotor UAV, eqs 5-7 (rotor speeds in, rigid-body state out)",
        author: "the quadhil developers",
        copyright: "Copyright (c) 2026 the quadhil developers",
        license: "MIT OR Apache-2.0 (documentation/licenses/)",
        generation_tool: concat!("quadhil plant-fmu ", env!("CARGO_PKG_VERSION")),
        version: env!("CARGO_PKG_VERSION"),
        // The paper's 45 s trial at the default internal step.
        default_experiment: DefaultExperiment { start_time: 0.0, stop_time: 45.0, step_size: DEFAULT_INTERNAL_STEP },
    };
    const CAPABILITIES: Capabilities = Capabilities {
        model_exchange: true,
        co_simulation: true,
        can_get_and_set_fmu_state: true,
        can_serialize_fmu_state: true,
        can_handle_variable_communication_step_size: true,
    };
    const NUMBER_OF_STATES: usize = STATE_LEN;

    fn variables() -> &'static [Variable] {
        VARIABLES
    }

    fn units() -> &'static [Unit] {
        UNITS
    }

    /// None: the internal RK4 step is the tunable parameter `internal_step`, so no single
    /// fixedInternalStepSize in the XML could stay true once an importer sets it (the default
    /// experiment's stepSize, 1 ms, still says what the FMU is tuned for).
    fn fixed_internal_step(&self) -> Option<f64> {
        None
    }

    fn dependencies(var: &Variable) -> Option<Vec<Key>> {
        dependencies_of(var.key)
    }

    fn get_float64(&self, var: &Variable, out: &mut [f64]) -> Result<(), String> {
        // The outputs are read every step: one element of the state, or the acting rotor speed.
        if let (Some(i), [slot]) = (var.key.element, &mut *out) {
            let s = &self.state;
            let value = match var.key.var {
                Var::Position => s.position.get(i).copied(),
                Var::Velocity => s.velocity.get(i).copied(),
                Var::Attitude => s.attitude.get(i).copied(),
                Var::BodyRates => s.body_rates.get(i).copied(),
                Var::MotorSpeed => s.rotor_speed.get(i).copied(),
                Var::RotorSpeed if self.params.motor_time_constant > 0.0 => s.rotor_speed.get(i).copied(),
                Var::RotorSpeed => self.inputs.rotor_speed_command.get(i).map(|c| c.clamp(0.0, self.params.max_rotor_speed)),
                _ => None,
            };
            if let Some(v) = value {
                *slot = v;
                return Ok(());
            }
        }
        if let Some(i) = var.key.element {
            let whole = whole_of(var);
            let mut buf = [0.0; 4];
            self.get_float64(&whole, &mut buf[..whole.len])?;
            return copy_into(out, &buf[i..i + 1]);
        }
        let p = &self.params;
        let acting = || dynamics::acting_rotor_speeds(p, &self.state, &self.clipped_command().0);
        match var.key.var {
            Var::RotorSpeedCommand => copy_into(out, &self.inputs.rotor_speed_command),
            Var::WindForce => copy_into(out, &self.inputs.wind_force),
            Var::Position => copy_into(out, &self.state.position),
            Var::Velocity => copy_into(out, &self.state.velocity),
            Var::Attitude => copy_into(out, &self.state.attitude),
            Var::BodyRates => copy_into(out, &self.state.body_rates),
            Var::RotorSpeed => copy_into(out, &acting()),
            Var::Acceleration => copy_into(out, &self.rate().velocity),
            Var::AttitudeRate => copy_into(out, &self.rate().attitude),
            Var::BodyAcceleration => copy_into(out, &self.rate().body_rates),
            Var::MotorSpeed => copy_into(out, &self.state.rotor_speed),
            // Event indicators: `saturated` flips where a command crosses 0 or max_rotor_speed,
            // `near_singularity` where the pitch crosses the margin.
            Var::CommandAboveFloor => copy_into(out, &self.inputs.rotor_speed_command),
            Var::CommandBelowCeiling => copy_into(out, &self.inputs.rotor_speed_command.map(|c| p.max_rotor_speed - c)),
            Var::SingularityIndicator => copy_into(out, &[dynamics::singularity_indicator(&self.state.attitude)]),
            Var::MotorAcceleration => copy_into(out, &self.rate().rotor_speed),
            Var::HoverRotorSpeed => copy_into(out, &[p.hover_rotor_speed()]),
            Var::Mass => copy_into(out, &[p.mass]),
            Var::ArmLength => copy_into(out, &[p.arm_length]),
            Var::Inertia => copy_into(out, &p.inertia),
            Var::ThrustCoefficient => copy_into(out, &[p.thrust_coefficient]),
            Var::DragTorqueCoefficient => copy_into(out, &[p.drag_torque_coefficient]),
            Var::RotorInertia => copy_into(out, &[p.rotor_inertia]),
            Var::TranslationalDrag => copy_into(out, &p.translational_drag),
            Var::RotationalDrag => copy_into(out, &p.rotational_drag),
            Var::MaxRotorSpeed => copy_into(out, &[p.max_rotor_speed]),
            Var::Gravity => copy_into(out, &[p.gravity]),
            Var::MotorTimeConstant => copy_into(out, &[p.motor_time_constant]),
            Var::InternalStep => copy_into(out, &[self.internal_step]),
            Var::InitialPosition => copy_into(out, &self.initial.position),
            Var::InitialVelocity => copy_into(out, &self.initial.velocity),
            Var::InitialAttitude => copy_into(out, &self.initial.attitude),
            Var::InitialBodyRates => copy_into(out, &self.initial.body_rates),
            Var::InitialRotorSpeed => copy_into(out, &self.initial.rotor_speed),
            Var::Time | Var::Saturated | Var::NearSingularity => Err(format!("{} is not a Float64 variable of the model", var.name)),
        }
    }

    fn set_float64(&mut self, var: &Variable, values: &[f64]) -> Result<(), String> {
        if let Some((i, v)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            let at = if values.len() > 1 { format!("[{i}]") } else { String::new() };
            return Err(format!("{}{at} = {v} is not finite", var.name));
        }
        // Inputs are set every step and need nothing but finiteness: in place, without the
        // whole-model check a parameter gets.
        let input = match var.key.var {
            Var::RotorSpeedCommand => Some(&mut self.inputs.rotor_speed_command[..]),
            Var::WindForce => Some(&mut self.inputs.wind_force[..]),
            _ => None,
        };
        if let (Some(slots), Some(i), [value]) = (input, var.key.element, values) {
            if let Some(slot) = slots.get_mut(i) {
                *slot = *value;
                return Ok(());
            }
        }
        if let Some(i) = var.key.element {
            let whole = whole_of(var);
            let mut buf = [0.0; 4];
            self.get_float64(&whole, &mut buf[..whole.len])?;
            buf[i] = scalar(values)?;
            return self.set_float64(&whole, &buf[..whole.len]);
        }
        let mut next = self.clone();
        let p = &mut next.params;
        match var.key.var {
            Var::RotorSpeedCommand => next.inputs.rotor_speed_command = array(values)?,
            Var::WindForce => next.inputs.wind_force = array(values)?,
            Var::Mass => p.mass = scalar(values)?,
            Var::ArmLength => p.arm_length = scalar(values)?,
            Var::Inertia => p.inertia = array(values)?,
            Var::ThrustCoefficient => p.thrust_coefficient = scalar(values)?,
            Var::DragTorqueCoefficient => p.drag_torque_coefficient = scalar(values)?,
            Var::RotorInertia => p.rotor_inertia = scalar(values)?,
            Var::TranslationalDrag => p.translational_drag = array(values)?,
            Var::RotationalDrag => p.rotational_drag = array(values)?,
            Var::MaxRotorSpeed => p.max_rotor_speed = scalar(values)?,
            Var::Gravity => p.gravity = scalar(values)?,
            Var::MotorTimeConstant => p.motor_time_constant = scalar(values)?,
            Var::InternalStep => next.internal_step = scalar(values)?,
            Var::InitialPosition => next.initial.position = array(values)?,
            Var::InitialVelocity => next.initial.velocity = array(values)?,
            Var::InitialAttitude => next.initial.attitude = array(values)?,
            Var::InitialBodyRates => next.initial.body_rates = array(values)?,
            Var::InitialRotorSpeed => {
                let w: [f64; 4] = array(values)?;
                if let Some(i) = w.iter().position(|&x| x < 0.0) {
                    return Err(format!("initial_rotor_speed_{} must be >= 0, got {:?}", i + 1, w[i]));
                }
                next.initial.rotor_speed = w;
            }
            _ => return Err(format!("{} cannot be set", var.name)),
        }
        next.check()?;
        *self = next;
        Ok(())
    }

    fn get_boolean(&self, var: &Variable, out: &mut [bool]) -> Result<(), String> {
        match (var.key.var, out) {
            (Var::Saturated, [flag]) => {
                *flag = self.saturated;
                Ok(())
            }
            (Var::NearSingularity, [flag]) => {
                *flag = self.near_singularity;
                Ok(())
            }
            (_, out) => Err(format!("{} is not a Boolean variable, or {} values were asked", var.name, out.len())),
        }
    }

    fn set_boolean(&mut self, var: &Variable, _values: &[bool]) -> Result<(), String> {
        Err(format!("{} cannot be set", var.name))
    }

    fn initialize(&mut self) -> Result<(), String> {
        self.check()?;
        let mut s = self.initial;
        if self.params.motor_time_constant <= 0.0 {
            s.rotor_speed = self.clipped_command().0;
        } else {
            for w in &mut s.rotor_speed {
                *w = w.min(self.params.max_rotor_speed);
            }
        }
        self.state = s;
        Ok(())
    }

    fn update_discrete_states(&mut self) {
        self.saturated = self.clipped_command().1;
        self.near_singularity = dynamics::near_singularity(&self.state.attitude);
    }

    fn warning(&self) -> Option<String> {
        self.singularity_warning()
    }

    fn do_step(&mut self, duration: f64) -> Result<(), Refusal> {
        let (full, _) = dynamics::substeps(duration, self.internal_step);
        if full > MAX_INTERNAL_STEPS_PER_DO_STEP {
            // Discard: the instance is unchanged and a shorter step will do (the importer's
            // remedy), which Error would forbid (Error ends the instance for the host).
            return Err(Refusal::Discard(format!(
                "a communication step of {duration} s needs {full} internal steps of {} s; one step takes at most {MAX_INTERNAL_STEPS_PER_DO_STEP}: the step was not taken; use shorter communication steps",
                self.internal_step
            )));
        }
        let next = dynamics::advance(&self.params, &self.state, &self.inputs, duration, self.internal_step);
        if let Some(why) = crate::outputs::divergence(|| format!("a step of {duration} s"), &next) {
            return Err(Refusal::Discard(why));
        }
        self.state = next;
        Ok(())
    }

    fn continuous_states(&self, out: &mut [f64]) -> Result<(), String> {
        copy_into(out, &self.state.to_array())
    }

    fn set_continuous_states(&mut self, x: &[f64]) -> Result<(), String> {
        let a: [f64; STATE_LEN] = array(x)?;
        if let Some((i, v)) = a.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(format!("continuous state {i} = {v} is not finite"));
        }
        self.state = State::from_array(&a);
        Ok(())
    }

    fn state_derivatives(&self, out: &mut [f64]) -> Result<(), String> {
        copy_into(out, &self.rate().to_array())
    }

    fn state_nominals(&self, out: &mut [f64]) -> Result<(), String> {
        let mut n = [1.0; STATE_LEN];
        for w in &mut n[12..] {
            *w = self.params.max_rotor_speed;
        }
        copy_into(out, &n)
    }

    fn serialize(&self, out: &mut Vec<u8>) {
        for v in self.to_values() {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }

    fn deserialize(bytes: &[u8]) -> Result<Self, String> {
        if bytes.len() != SERIALIZED_VALUES * 8 {
            return Err(format!("model state must be {} bytes, got {}", SERIALIZED_VALUES * 8, bytes.len()));
        }
        let values: Vec<f64> = bytes.chunks_exact(8).map(|c| f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]])).collect();
        let model = Quadrotor::from_values(&values).ok_or("model state has the wrong length")?;
        // Exactly the checks a set would make: a crafted state cannot smuggle in what
        // fmi3SetFloat64 refuses.
        model.check().map_err(|e| format!("serialized state refused: {e}"))?;
        Ok(model)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn serialization_round_trips_every_value() {
        let mut m = Quadrotor::default();
        m.params.mass = 1.25;
        m.inputs.wind_force = [0.1, -0.2, 0.3];
        m.do_step(0.01).unwrap();
        let mut bytes = Vec::new();
        m.serialize(&mut bytes);
        let back = Quadrotor::deserialize(&bytes).unwrap();
        assert_eq!(back, m);
        assert!(Quadrotor::deserialize(&bytes[1..]).is_err());
    }

    #[test]
    fn the_xml_names_every_variable_and_embeds_the_token() {
        let xml = fmi_export::description::xml::<Quadrotor>();
        for v in VARIABLES {
            assert!(xml.contains(&format!(r#"name="{}" valueReference="{}""#, v.name, v.vr)), "{}", v.name);
        }
        assert!(xml.contains(fmi_export::description::instantiation_token::<Quadrotor>()));
        assert!(!xml.contains("@TOKEN@"));
        // internal_step is a parameter: the XML declares no fixed internal step it could contradict.
        assert!(!xml.contains("fixedInternalStepSize"));
        assert!(xml.contains(r#"stepSize="0.001""#));
    }

    #[test]
    fn a_rejected_set_changes_nothing() {
        let mut m = Quadrotor::default();
        let mass = crate::variables::by_key(whole(Var::Mass)).unwrap();
        assert!(m.set_float64(mass, &[-1.0]).is_err());
        assert!(m.set_float64(mass, &[f64::NAN]).is_err());
        assert_eq!(m, Quadrotor::default());
    }
}
