//! A point mass on a line pushed by a force: m x'' = F. The smallest model worth exporting, and
//! unlike the quadrotor it declares no FMU-state serialization, so the layer's capability-driven
//! refusals are exercised too.

use fmi_export::{Capabilities, Causality as C, DefaultExperiment, Initial, Model, ModelInfo, Refusal, Unit, ValueType, Variability as V, Variable};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Key {
    Time,
    Force,
    Position,
    Velocity,
    Acceleration,
    Mass,
    InitialPosition,
    InitialVelocity,
}

#[allow(clippy::too_many_arguments)] // one row of the table, read positionally
const fn var(
    key: Key,
    vr: u32,
    name: &'static str,
    causality: C,
    variability: V,
    initial: Option<Initial>,
    unit: &'static str,
    description: &'static str,
) -> Variable<Key> {
    Variable {
        key,
        vr,
        name,
        value_type: ValueType::Float64,
        len: 1,
        causality,
        variability,
        initial,
        unit: Some(unit),
        description,
        derivative_of: None,
        range: None,
        event_indicator: false,
        display_unit: None,
    }
}

const fn derivative(mut v: Variable<Key>, of: Key) -> Variable<Key> {
    v.derivative_of = Some(of);
    v
}

const CALC: Option<Initial> = Some(Initial::Calculated);
const EXACT: Option<Initial> = Some(Initial::Exact);

pub const VARIABLES: &[Variable<Key>] = &[
    var(Key::Time, 0, "time", C::Independent, V::Continuous, None, "s", "Simulation time"),
    var(Key::Force, 1, "force", C::Input, V::Continuous, EXACT, "N", "Force along the line"),
    var(Key::Position, 2, "position", C::Output, V::Continuous, CALC, "m", "Position x"),
    derivative(var(Key::Velocity, 3, "velocity", C::Output, V::Continuous, CALC, "m/s", "Velocity x'"), Key::Position),
    derivative(var(Key::Acceleration, 4, "acceleration", C::Local, V::Continuous, CALC, "m/s2", "Acceleration F / m"), Key::Velocity),
    var(Key::Mass, 5, "mass", C::Parameter, V::Fixed, EXACT, "kg", "Mass m > 0").ranged(1e-6, 1e6),
    var(Key::InitialPosition, 6, "initial_position", C::Parameter, V::Fixed, EXACT, "m", "Position at the start time"),
    var(Key::InitialVelocity, 7, "initial_velocity", C::Parameter, V::Fixed, EXACT, "m/s", "Velocity at the start time"),
];

const UNITS: &[Unit] = &[
    Unit::new("s", "Time").s(1),
    Unit::new("N", "Force").kg(1).m(1).s(-2),
    Unit::new("m", "Length").m(1),
    Unit::new("m/s", "Velocity").m(1).s(-1),
    Unit::new("m/s2", "Acceleration").m(1).s(-2),
    Unit::new("kg", "Mass").kg(1),
];

#[derive(Clone, Debug, PartialEq)]
pub struct Mass {
    pub mass: f64,
    pub initial: [f64; 2],
    pub force: f64,
    /// position, velocity
    pub state: [f64; 2],
}

impl Default for Mass {
    fn default() -> Self {
        Mass { mass: 2.0, initial: [0.0, 0.0], force: 0.0, state: [0.0, 0.0] }
    }
}

fn one(values: &[f64]) -> Result<f64, String> {
    match values {
        [v] if v.is_finite() => Ok(*v),
        [v] => Err(format!("{v} is not finite")),
        _ => Err(format!("expected 1 value, got {}", values.len())),
    }
}

fn put(out: &mut [f64], v: &[f64]) -> Result<(), String> {
    if out.len() != v.len() {
        return Err(format!("expected {} values, got {}", v.len(), out.len()));
    }
    out.copy_from_slice(v);
    Ok(())
}

impl Model for Mass {
    type Key = Key;

    const INFO: ModelInfo = ModelInfo {
        identifier: "mass",
        description: "A point mass on a line: m x'' = F",
        author: "the quadhil developers",
        copyright: "Copyright (c) 2026 the quadhil developers",
        license: "MIT OR Apache-2.0",
        generation_tool: concat!("quadhil mass-fmu ", env!("CARGO_PKG_VERSION")),
        version: env!("CARGO_PKG_VERSION"),
        default_experiment: DefaultExperiment { start_time: 0.0, stop_time: 10.0, step_size: 0.1 },
    };
    const CAPABILITIES: Capabilities = Capabilities {
        model_exchange: true,
        co_simulation: true,
        can_get_and_set_fmu_state: true,
        can_serialize_fmu_state: false,
        can_handle_variable_communication_step_size: true,
    };
    const NUMBER_OF_STATES: usize = 2;

    fn variables() -> &'static [Variable<Key>] {
        VARIABLES
    }

    fn units() -> &'static [Unit] {
        UNITS
    }

    fn get_float64(&self, var: &Variable<Key>, out: &mut [f64]) -> Result<(), String> {
        match var.key {
            Key::Force => put(out, &[self.force]),
            Key::Position => put(out, &[self.state[0]]),
            Key::Velocity => put(out, &[self.state[1]]),
            Key::Acceleration => put(out, &[self.force / self.mass]),
            Key::Mass => put(out, &[self.mass]),
            Key::InitialPosition => put(out, &[self.initial[0]]),
            Key::InitialVelocity => put(out, &[self.initial[1]]),
            Key::Time => Err("time is the layer's".into()),
        }
    }

    fn set_float64(&mut self, var: &Variable<Key>, values: &[f64]) -> Result<(), String> {
        let v = one(values).map_err(|e| format!("{}: {e}", var.name))?;
        match var.key {
            Key::Force => self.force = v,
            Key::Mass if v > 0.0 => self.mass = v,
            Key::Mass => return Err(format!("mass must be > 0, got {v}")),
            Key::InitialPosition => self.initial[0] = v,
            Key::InitialVelocity => self.initial[1] = v,
            _ => return Err(format!("{} cannot be set", var.name)),
        }
        Ok(())
    }

    fn get_boolean(&self, var: &Variable<Key>, _out: &mut [bool]) -> Result<(), String> {
        Err(format!("{} is not Boolean", var.name))
    }

    fn set_boolean(&mut self, var: &Variable<Key>, _values: &[bool]) -> Result<(), String> {
        Err(format!("{} is not Boolean", var.name))
    }

    fn initialize(&mut self) -> Result<(), String> {
        self.state = self.initial;
        Ok(())
    }

    /// Exact for a held force: x += v h + a h^2 / 2, v += a h.
    fn do_step(&mut self, h: f64) -> Result<(), Refusal> {
        let a = self.force / self.mass;
        let [x, v] = self.state;
        self.state = [x + v * h + 0.5 * a * h * h, v + a * h];
        Ok(())
    }

    fn continuous_states(&self, out: &mut [f64]) -> Result<(), String> {
        put(out, &self.state)
    }

    fn set_continuous_states(&mut self, x: &[f64]) -> Result<(), String> {
        if x.iter().any(|v| !v.is_finite()) {
            return Err("continuous states must be finite".into());
        }
        put(&mut self.state, x)
    }

    fn state_derivatives(&self, out: &mut [f64]) -> Result<(), String> {
        put(out, &[self.state[1], self.force / self.mass])
    }

    fn state_nominals(&self, out: &mut [f64]) -> Result<(), String> {
        put(out, &[1.0, 1.0])
    }

    fn serialize(&self, out: &mut Vec<u8>) {
        for v in [self.mass, self.initial[0], self.initial[1], self.force, self.state[0], self.state[1]] {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }

    fn deserialize(_bytes: &[u8]) -> Result<Self, String> {
        Err("this model does not deserialize FMU states (canSerializeFMUState = false)".into())
    }
}

fmi_export::export_fmi3!(crate::Mass);
fmi_export::export_fmi2!(crate::Mass);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_passes_the_layers_checks_and_the_xml_names_every_variable() {
        fmi_export::description::check_table::<Mass>().unwrap();
        let xml = fmi_export::description::xml::<Mass>();
        for v in VARIABLES {
            assert!(xml.contains(&format!(r#"name="{}" valueReference="{}""#, v.name, v.vr)), "{}", v.name);
        }
        assert!(xml.contains(fmi_export::description::instantiation_token::<Mass>()));
        assert!(xml.contains(r#"canSerializeFMUState="false""#));
    }

    #[test]
    fn a_held_force_is_integrated_exactly() {
        let mut m = Mass { force: 3.0, ..Mass::default() };
        for _ in 0..10 {
            m.do_step(0.1).unwrap();
        }
        assert!((m.state[0] - 0.5 * 1.5 * 1.0).abs() < 1e-12 && (m.state[1] - 1.5).abs() < 1e-12, "{:?}", m.state);
    }
}
