//! The FMU's reference result (the fmi-cross-check convention: `<model>_in.csv` and
//! `<model>_ref.csv`): the default experiment, 45 s, driven by a fixed schedule of rotor commands
//! and wind, sampled every 0.1 s. It is made by the FMU's own code path (the generic layer's
//! instance, Co-Simulation, exactly what fmi3DoStep and fmi2DoStep run), checked in, shipped in
//! the FMU's documentation/ and reproduced by the tests through the C APIs of both FMI versions.

use crate::model::Quadrotor;
use crate::variables::VARIABLES;
use fmi_export::instance::{Instance, Interface, LogCallback};
use fmi_export::{Causality, Model, ValueType};

/// Output interval of the reference result [s].
pub const INTERVAL: f64 = 0.1;

/// (from time [s], rotor commands [rad/s], wind force [N]): each row holds until the next.
/// Hover, a small roll doublet, a pitch doublet, 0.1 s of full throttle (saturated), a side wind.
#[rustfmt::skip]
pub const SCHEDULE: &[(f64, [f64; 4], [f64; 3])] = &[
    (0.0, [100.0, 100.0, 100.0, 100.0], [0.0, 0.0, 0.0]),
    (1.0, [100.0, 99.9, 100.0, 100.1], [0.0, 0.0, 0.0]),
    (1.5, [100.0, 100.1, 100.0, 99.9], [0.0, 0.0, 0.0]),
    (2.0, [100.0, 100.0, 100.0, 100.0], [0.0, 0.0, 0.0]),
    (3.0, [100.1, 100.0, 99.9, 100.0], [0.0, 0.0, 0.0]),
    (3.5, [99.9, 100.0, 100.1, 100.0], [0.0, 0.0, 0.0]),
    (4.0, [100.0, 100.0, 100.0, 100.0], [0.0, 0.0, 0.0]),
    (5.0, [210.0, 210.0, 210.0, 210.0], [0.0, 0.0, 0.0]),
    (5.1, [100.0, 100.0, 100.0, 100.0], [0.0, 0.0, 0.0]),
    (10.0, [100.0, 100.0, 100.0, 100.0], [0.2, -0.1, 0.0]),
];

/// The schedule's inputs at time t (the row in force from t on).
pub fn inputs_at(t: f64) -> ([f64; 4], [f64; 3]) {
    let row = SCHEDULE.iter().rev().find(|(from, _, _)| *from <= t + 1e-9).unwrap_or(&SCHEDULE[0]);
    (row.1, row.2)
}

fn input_names() -> Vec<&'static str> {
    VARIABLES.iter().filter(|v| v.causality == Causality::Input).map(|v| v.name).collect()
}

/// quadrotor_in.csv: the schedule as an fmpy input table (a repeated time is a step).
pub fn input_csv() -> String {
    let stop = Quadrotor::INFO.default_experiment.stop_time;
    let mut out = format!("time,{}\n", input_names().join(","));
    let row = |t: f64, c: &[f64; 4], w: &[f64; 3]| {
        let values: Vec<String> = c.iter().chain(w).map(|v| format!("{v:?}")).collect();
        format!("{t:?},{}\n", values.join(","))
    };
    for (i, (from, c, w)) in SCHEDULE.iter().enumerate() {
        if i > 0 {
            let (pc, pw) = (SCHEDULE[i - 1].1, SCHEDULE[i - 1].2);
            out.push_str(&row(*from, &pc, &pw));
        }
        out.push_str(&row(*from, c, w));
    }
    let (c, w) = inputs_at(stop);
    out.push_str(&row(stop, &c, &w));
    out
}

/// quadrotor_ref.csv: time and every output, at each multiple of INTERVAL (Booleans as 0 and 1).
///
/// A row is read when the step to its time has ended and before the inputs in force from that
/// time are set (at t = 0: after the initial inputs), as fmpy's and fmusim's co-simulation
/// loops record: where an input steps, a feedthrough output (rotor speeds with no motor lag,
/// `saturated`) shows its value from before the step, and the new input acts from that time on.
pub fn result_csv() -> Result<String, String> {
    let e = Quadrotor::INFO.default_experiment;
    let inputs: Vec<u32> = VARIABLES.iter().filter(|v| v.causality == Causality::Input).map(|v| v.vr).collect();
    let outputs: Vec<_> = VARIABLES.iter().filter(|v| v.causality == Causality::Output).collect();
    let names: Vec<&str> = outputs.iter().map(|v| v.name).collect();
    let mut out = format!("time,{}\n", names.join(","));
    let mut inst = Instance::<Quadrotor>::new("reference".into(), Interface::CoSimulation, false, LogCallback::Fmi3(None), std::ptr::null_mut());
    let steps = ((e.stop_time - e.start_time) / INTERVAL).round() as u64;
    let set_inputs = |inst: &mut Instance<Quadrotor>, t: f64| {
        let (c, w) = inputs_at(t);
        let values: Vec<f64> = c.iter().chain(&w).copied().collect();
        inst.set(&inputs, &values)
    };
    set_inputs(&mut inst, e.start_time)?;
    inst.enter_initialization(e.start_time, Some(e.stop_time))?;
    inst.exit_initialization()?;
    for k in 0..=steps {
        // k / 10 rather than k * 0.1: the times print as the decimals they are.
        let t = e.start_time + k as f64 / (1.0 / INTERVAL).round();
        let mut row = vec![format!("{t:?}")];
        for var in &outputs {
            row.push(match var.value_type {
                ValueType::Boolean => {
                    let mut b = [false];
                    inst.get(&[var.vr], &mut b).map_err(|r| r.message().to_string())?;
                    u8::from(b[0]).to_string()
                }
                _ => {
                    let mut x = [0.0];
                    inst.get(&[var.vr], &mut x).map_err(|r| r.message().to_string())?;
                    format!("{:?}", x[0])
                }
            });
        }
        out.push_str(&row.join(","));
        out.push('\n');
        if k < steps {
            set_inputs(&mut inst, t)?;
            inst.do_step(t, INTERVAL).map_err(|r| r.message().to_string())?;
        }
    }
    Ok(out)
}

/// The checked-in files (plant-fmu/reference/), shipped in the FMU.
pub const INPUT_FILE: &str = include_str!("../reference/quadrotor_in.csv");
pub const RESULT_FILE: &str = include_str!("../reference/quadrotor_ref.csv");

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_checked_in_reference_is_what_the_model_computes() {
        // If the dynamics change on purpose: cargo run --release -p plant-fmu --bin package-fmu -- --write-reference plant-fmu/reference
        assert_eq!(input_csv(), INPUT_FILE);
        let made = result_csv().unwrap();
        assert!(made == RESULT_FILE, "plant-fmu/reference/quadrotor_ref.csv is stale: regenerate it (see the comment above)");
        // The schedule does what it says: a saturated interval, and the vehicle moves.
        let rows: Vec<Vec<f64>> = made.lines().skip(1).map(|l| l.split(',').map(|x| x.parse().unwrap()).collect()).collect();
        assert_eq!(rows.len(), 451);
        // Full throttle from 5.0 to 5.1 s: the row at 5.1 is read before the throttle is cut.
        let saturated: Vec<f64> = rows.iter().filter(|r| r[17] == 1.0).map(|r| r[0]).collect();
        assert_eq!(saturated, [5.1]);
        assert!(rows.iter().all(|r| r.iter().all(|x| x.is_finite())));
        assert!(rows[450][1].abs() > 1.0 && rows[450][17] == 0.0);
    }
}
