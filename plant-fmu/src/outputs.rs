//! The plant's output record: what the vehicle reports each step. The one definition of its
//! fields, their order, names, units and CSV columns; the FMU variables it maps to, the wire
//! protocol, the FMU host, traces, run directories and the controller's measurement all use it.
//! A trial's start state has the same layout (it is what the plant reports at step 0).

use crate::dynamics::{self, Params, State};

#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PlantOutputs {
    /// x, y, z in the world frame, z up [m]
    pub position: [f64; 3],
    /// world-frame velocity [m/s]
    pub velocity: [f64; 3],
    /// ZYX Euler angles phi (roll), theta (pitch), psi (yaw) [rad]
    pub attitude: [f64; 3],
    /// body rates p, q, r [rad/s]
    pub body_rates: [f64; 3],
    /// speeds of rotors 1..4 acting on the airframe [rad/s]
    pub rotor_speed: [f64; 4],
}

/// One group of the record: the FMU output that carries it, the FMU parameter that sets it at
/// the start of a trial, its columns and their unit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Group {
    pub fmu_output: &'static str,
    pub fmu_initial: &'static str,
    pub columns: &'static [&'static str],
    pub unit: &'static str,
}

impl PlantOutputs {
    /// Number of values, in the order of `to_array`.
    pub const LEN: usize = 16;

    pub const GROUPS: [Group; 5] = [
        Group { fmu_output: "position", fmu_initial: "initial_position", columns: &["x", "y", "z"], unit: "m" },
        Group { fmu_output: "velocity", fmu_initial: "initial_velocity", columns: &["vx", "vy", "vz"], unit: "m/s" },
        Group { fmu_output: "attitude", fmu_initial: "initial_attitude", columns: &["phi", "theta", "psi"], unit: "rad" },
        Group { fmu_output: "body_rates", fmu_initial: "initial_body_rates", columns: &["p", "q", "r"], unit: "rad/s" },
        Group { fmu_output: "rotor_speed", fmu_initial: "initial_rotor_speed", columns: &["w1", "w2", "w3", "w4"], unit: "rad/s" },
    ];

    /// Column names of the 16 values in order, as every CSV file of the project writes them.
    pub fn columns() -> impl Iterator<Item = &'static str> {
        Self::GROUPS.iter().flat_map(|g| g.columns.iter().copied())
    }

    /// The unit of each column, in order.
    pub fn units() -> impl Iterator<Item = &'static str> {
        Self::GROUPS.iter().flat_map(|g| g.columns.iter().map(move |_| g.unit))
    }

    pub fn to_array(&self) -> [f64; Self::LEN] {
        let mut a = [0.0; Self::LEN];
        a[0..3].copy_from_slice(&self.position);
        a[3..6].copy_from_slice(&self.velocity);
        a[6..9].copy_from_slice(&self.attitude);
        a[9..12].copy_from_slice(&self.body_rates);
        a[12..16].copy_from_slice(&self.rotor_speed);
        a
    }

    pub fn from_array(a: &[f64; Self::LEN]) -> PlantOutputs {
        let three = |i: usize| [a[i], a[i + 1], a[i + 2]];
        PlantOutputs { position: three(0), velocity: three(3), attitude: three(6), body_rates: three(9), rotor_speed: [a[12], a[13], a[14], a[15]] }
    }

    /// The first value that is NaN or infinite, with its column name.
    pub fn first_non_finite(&self) -> Option<(&'static str, f64)> {
        Self::columns().zip(self.to_array()).find(|(_, v)| !v.is_finite())
    }

    pub fn is_finite(&self) -> bool {
        self.first_non_finite().is_none()
    }

    /// What the vehicle in `state` reports while `command` is applied: its state, with the rotor
    /// speeds that act on the airframe (the clipped command when there is no motor lag).
    pub fn of(params: &Params, state: &State, command: &[f64; 4]) -> PlantOutputs {
        let (clipped, _) = dynamics::clip_commands(params, command);
        PlantOutputs {
            position: state.position,
            velocity: state.velocity,
            attitude: state.attitude,
            body_rates: state.body_rates,
            rotor_speed: dynamics::acting_rotor_speeds(params, state, &clipped),
        }
    }

    /// The integrator state that starts a trial in this record.
    pub fn to_state(&self) -> State {
        State { position: self.position, velocity: self.velocity, attitude: self.attitude, body_rates: self.body_rates, rotor_speed: self.rotor_speed }
    }
}

/// Why `step` (e.g. "the step from t = 1 s") must not be taken: the state it leads to holds a NaN
/// or an infinity (named by column). The one wording of a divergence, for the FMU and the direct
/// plant.
pub fn divergence(step: &str, next: &State) -> Option<String> {
    let (column, value) = PlantOutputs::from_array(&next.to_array()).first_non_finite()?;
    Some(format!("the state became non-finite in {step} ({column} = {value}); the step was not taken"))
}

/// Column names of the rotor speed command, the plant's input, in every CSV file.
pub const COMMAND_COLUMNS: [&str; 4] = ["cmd1", "cmd2", "cmd3", "cmd4"];

#[cfg(test)]
mod tests {
    use super::*;
    use crate::variables::by_name;

    #[test]
    fn groups_match_the_fmu_variables() {
        let mut n = 0;
        for g in PlantOutputs::GROUPS {
            let out = by_name(g.fmu_output).unwrap();
            let init = by_name(g.fmu_initial).unwrap();
            assert_eq!((out.len, init.len), (g.columns.len(), g.columns.len()), "{}", g.fmu_output);
            assert_eq!((out.unit, init.unit), (Some(g.unit), Some(g.unit)), "{}", g.fmu_output);
            n += g.columns.len();
        }
        assert_eq!(n, PlantOutputs::LEN);
        assert_eq!(PlantOutputs::columns().count(), PlantOutputs::LEN);
        let a: [f64; 16] = std::array::from_fn(|i| i as f64);
        assert_eq!(PlantOutputs::from_array(&a).to_array(), a);
        let mut bad = PlantOutputs::default();
        bad.attitude[1] = f64::NAN;
        assert_eq!(bad.first_non_finite().map(|c| c.0), Some("theta"));
    }
}
