//! `plant-reference SECONDS STEP w1 w2 w3 w4 fx fy fz`: runs the Rust dynamics directly (no FMI)
//! with default parameters, constant inputs and communication step STEP, and prints the state
//! after each step as `t x y z vx vy vz phi theta psi p q r w1 w2 w3 w4`. The fmpy tests compare
//! the FMU against it.

use quadrotor::dynamics::{advance, Inputs};
use quadrotor::model::Quadrotor;
use std::process::ExitCode;

fn main() -> ExitCode {
    let args: Vec<f64> = match std::env::args().skip(1).map(|a| a.parse::<f64>()).collect() {
        Ok(v) => v,
        Err(e) => {
            eprintln!("plant-reference: {e}\nusage: plant-reference SECONDS STEP w1 w2 w3 w4 fx fy fz");
            return ExitCode::from(2);
        }
    };
    let [seconds, step, w1, w2, w3, w4, fx, fy, fz] = args[..] else {
        eprintln!("usage: plant-reference SECONDS STEP w1 w2 w3 w4 fx fy fz");
        return ExitCode::from(2);
    };
    if !(step > 0.0 && seconds >= 0.0) {
        eprintln!("plant-reference: STEP must be > 0 and SECONDS >= 0");
        return ExitCode::from(2);
    }
    let model = Quadrotor::default();
    let inputs = Inputs { rotor_speed_command: [w1, w2, w3, w4], wind_force: [fx, fy, fz] };
    let mut state = model.initial;
    state.rotor_speed = quadrotor::dynamics::clip_commands(&model.params, &inputs.rotor_speed_command).0;
    let n = (seconds / step).round() as u64;
    for k in 1..=n {
        state = advance(&model.params, &state, &inputs, step, model.internal_step);
        let values: Vec<String> = state.to_array().iter().map(|v| format!("{v:?}")).collect();
        println!("{:?} {}", k as f64 * step, values.join(" "));
    }
    ExitCode::SUCCESS
}
