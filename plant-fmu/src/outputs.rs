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

/// One group of the record: the FMU outputs that carry it, the FMU parameters that set it at
/// the start of a trial (one scalar per column, in column order), its columns and their unit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Group {
    pub fmu_outputs: &'static [&'static str],
    pub fmu_initials: &'static [&'static str],
    pub columns: &'static [&'static str],
    pub unit: &'static str,
}

impl PlantOutputs {
    /// Number of values, in the order of `to_array`.
    pub const LEN: usize = 16;

    #[rustfmt::skip]
    pub const GROUPS: [Group; 5] = [
        Group { fmu_outputs: &["position_x", "position_y", "position_z"],
            fmu_initials: &["initial_position_x", "initial_position_y", "initial_position_z"], columns: &["x", "y", "z"], unit: "m" },
        Group { fmu_outputs: &["velocity_x", "velocity_y", "velocity_z"],
            fmu_initials: &["initial_velocity_x", "initial_velocity_y", "initial_velocity_z"], columns: &["vx", "vy", "vz"], unit: "m/s" },
        Group { fmu_outputs: &["attitude_phi", "attitude_theta", "attitude_psi"],
            fmu_initials: &["initial_attitude_phi", "initial_attitude_theta", "initial_attitude_psi"], columns: &["phi", "theta", "psi"], unit: "rad" },
        Group { fmu_outputs: &["body_rates_p", "body_rates_q", "body_rates_r"],
            fmu_initials: &["initial_body_rates_p", "initial_body_rates_q", "initial_body_rates_r"], columns: &["p", "q", "r"], unit: "rad/s" },
        Group { fmu_outputs: &["rotor_speed_1", "rotor_speed_2", "rotor_speed_3", "rotor_speed_4"],
            fmu_initials: &["initial_rotor_speed_1", "initial_rotor_speed_2", "initial_rotor_speed_3", "initial_rotor_speed_4"],
            columns: &["w1", "w2", "w3", "w4"], unit: "rad/s" },
    ];

    /// The FMU output of each of the 16 values, in order.
    pub fn fmu_outputs() -> impl Iterator<Item = &'static str> {
        Self::GROUPS.iter().flat_map(|g| g.fmu_outputs.iter().copied())
    }

    /// The FMU parameter that starts a trial at each of the 16 values, in order.
    pub fn fmu_initials() -> impl Iterator<Item = &'static str> {
        Self::GROUPS.iter().flat_map(|g| g.fmu_initials.iter().copied())
    }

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
        let values = self.to_array();
        // Every step of every run asks: the common answer without walking the column names.
        if values.iter().all(|v| v.is_finite()) {
            return None;
        }
        Self::columns().zip(values).find(|(_, v)| !v.is_finite())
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

/// Why `step` (e.g. "the step from t = 1 s", made only when needed) must not be taken: the state it leads to holds a NaN
/// or an infinity (named by column). The one wording of a divergence, for the FMU and the direct
/// plant.
pub fn divergence(step: impl FnOnce() -> String, next: &State) -> Option<String> {
    let (column, value) = PlantOutputs::from_array(&next.to_array()).first_non_finite()?;
    Some(format!("the state became non-finite in {} ({column} = {value}); the step was not taken", step()))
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
            assert_eq!((g.fmu_outputs.len(), g.fmu_initials.len()), (g.columns.len(), g.columns.len()));
            for (i, (o, s)) in g.fmu_outputs.iter().zip(g.fmu_initials).enumerate() {
                let (out, init) = (by_name(o).unwrap(), by_name(s).unwrap());
                assert_eq!((out.unit, init.unit), (Some(g.unit), Some(g.unit)), "{o}");
                assert_eq!((out.key.element, init.key.element), (Some(i), Some(i)), "{o}");
                assert_eq!(out.causality, fmi_export::Causality::Output, "{o}");
            }
            n += g.columns.len();
        }
        // The FMU's outputs are exactly the record plus the two flags.
        let outputs: Vec<&str> = crate::variables::VARIABLES.iter().filter(|v| v.causality == fmi_export::Causality::Output).map(|v| v.name).collect();
        let record: Vec<&str> = PlantOutputs::fmu_outputs().chain(["saturated", "near_singularity"]).collect();
        assert_eq!(outputs, record);
        assert_eq!(n, PlantOutputs::LEN);
        assert_eq!(PlantOutputs::columns().count(), PlantOutputs::LEN);
        let a: [f64; 16] = std::array::from_fn(|i| i as f64);
        assert_eq!(PlantOutputs::from_array(&a).to_array(), a);
        let mut bad = PlantOutputs::default();
        bad.attitude[1] = f64::NAN;
        assert_eq!(bad.first_non_finite().map(|c| c.0), Some("theta"));
    }
}
