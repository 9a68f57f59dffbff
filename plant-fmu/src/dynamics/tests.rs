use super::*;

fn hover_inputs(p: &Params) -> Inputs {
    Inputs { rotor_speed_command: [p.hover_rotor_speed(); 4], wind_force: [0.0; 3] }
}

fn run(p: &Params, s: &State, inputs: &Inputs, seconds: f64) -> State {
    advance(p, s, inputs, seconds, 1e-3)
}

#[test]
fn default_hover_sits_at_half_of_max_rotor_speed() {
    let p = Params::default();
    let w = p.hover_rotor_speed();
    assert!((w - 100.0).abs() < 1e-9, "hover at {w}");
    assert!(w < 0.6 * p.max_rotor_speed);
}

#[test]
fn hover_is_an_equilibrium() {
    let p = Params::default();
    let s = run(&p, &State::default(), &hover_inputs(&p), 10.0);
    for v in s.position.iter().chain(&s.velocity).chain(&s.attitude).chain(&s.body_rates) {
        assert!(v.abs() < 1e-9, "{s:?}");
    }
}

#[test]
fn free_fall_follows_gravity_and_drag() {
    let p = Params { translational_drag: [0.0; 3], ..Params::default() };
    let s = run(&p, &State::default(), &Inputs::default(), 1.0);
    assert!((s.position[2] + 0.5 * p.gravity).abs() < 1e-9, "{}", s.position[2]);
    assert!((s.velocity[2] + p.gravity).abs() < 1e-9);
    // With drag the fall is slower: v(t) = -(m g / k)(1 - e^{-k t / m}).
    let k = 0.5;
    let p = Params { translational_drag: [k; 3], ..Params::default() };
    let s = run(&p, &State::default(), &Inputs::default(), 1.0);
    let expected = -(p.mass * p.gravity / k) * (1.0 - (-k / p.mass).exp());
    assert!((s.velocity[2] - expected).abs() < 1e-9, "{} vs {expected}", s.velocity[2]);
}

/// Body acceleration right after applying a speed difference on two opposite rotors.
fn body_acceleration(command: [f64; 4]) -> [f64; 3] {
    let p = Params { rotor_inertia: 0.0, ..Params::default() };
    derivative(&p, &State::default(), &command, &[0.0; 3]).body_rates
}

#[test]
fn roll_pitch_yaw_torques_have_the_signs_of_eq_6() {
    let p = Params::default();
    let h = p.hover_rotor_speed();
    let lb = p.arm_length * p.thrust_coefficient;
    // Roll: l b (w4^2 - w2^2) > 0 for w4 > w2.
    let a = body_acceleration([h, h - 5.0, h, h + 5.0]);
    let expected = lb * ((h + 5.0).powi(2) - (h - 5.0).powi(2)) / p.inertia[0];
    assert!((a[0] - expected).abs() < 1e-9 && a[0] > 0.0 && a[1].abs() < 1e-12, "{a:?}");
    // Pitch: l b (w3^2 - w1^2) > 0 for w3 > w1.
    let a = body_acceleration([h - 5.0, h, h + 5.0, h]);
    assert!(a[1] > 0.0 && (a[1] - expected * p.inertia[0] / p.inertia[1]).abs() < 1e-9 && a[0].abs() < 1e-12, "{a:?}");
    // Yaw: d (w1^2 - w2^2 + w3^2 - w4^2) > 0 when rotors 1 and 3 spin faster.
    let a = body_acceleration([h + 5.0, h - 5.0, h + 5.0, h - 5.0]);
    let expected = p.drag_torque_coefficient * 2.0 * ((h + 5.0).powi(2) - (h - 5.0).powi(2)) / p.inertia[2];
    assert!((a[2] - expected).abs() < 1e-9 && a[0].abs() < 1e-12 && a[1].abs() < 1e-12, "{a:?}");
    // Over time a positive roll torque gives positive phi and, through eq 5, motion along -y.
    let p = Params::default();
    let s = run(&p, &State::default(), &Inputs { rotor_speed_command: [h, h - 1.0, h, h + 1.0], wind_force: [0.0; 3] }, 0.5);
    assert!(s.attitude[0] > 0.0 && s.velocity[1] < 0.0, "{s:?}");
}

#[test]
fn gyroscopic_term_couples_pitch_rate_into_roll() {
    let p = Params::default();
    let h = p.hover_rotor_speed();
    let state = State { body_rates: [0.0, 1.0, 0.0], ..State::default() };
    // w1 + w3 > w2 + w4 gives a positive rotor sum; p' gets +J_r q sum / I_x.
    let cmd = [h + 10.0, h, h + 10.0, h];
    let a = derivative(&p, &state, &cmd, &[0.0; 3]).body_rates;
    let expected = p.rotor_inertia * 1.0 * 20.0 / p.inertia[0] - 0.0;
    assert!((a[0] - expected).abs() < 1e-9, "{a:?} vs {expected}");
}

#[test]
fn rotational_and_translational_drag_decay() {
    let p = Params::default();
    let s0 = State { velocity: [1.0, 0.0, 0.0], body_rates: [0.0, 0.0, 1.0], ..State::default() };
    let s = run(&p, &s0, &hover_inputs(&p), 2.0);
    // r' = -K_dmz r / I_z: r(t) = e^{-K t / I_z}.
    let r = (-p.rotational_drag[2] * 2.0 / p.inertia[2]).exp();
    assert!((s.body_rates[2] - r).abs() < 1e-6, "{} vs {r}", s.body_rates[2]);
    // x' = e^{-K t / m} while level (the yaw spin does not tilt the thrust).
    let v = (-p.translational_drag[0] * 2.0 / p.mass).exp();
    assert!((s.velocity[0] - v).abs() < 1e-6, "{} vs {v}", s.velocity[0]);
}

#[test]
fn commands_saturate_at_zero_and_max() {
    let p = Params::default();
    let (c, sat) = clip_commands(&p, &[250.0, -3.0, 100.0, 200.0]);
    assert_eq!(c, [200.0, 0.0, 100.0, 200.0]);
    assert!(sat);
    // A rotor on a limit is saturated too (the controller's mixer sends exactly omega_max).
    assert!(clip_commands(&p, &[100.0, 100.0, 100.0, 200.0]).1);
    assert!(clip_commands(&p, &[0.0, 100.0, 100.0, 100.0]).1);
    assert!(!clip_commands(&p, &[1e-9, 50.0, 100.0, 199.999]).1);
    // A command above the limit acts exactly as the limit.
    let over = Inputs { rotor_speed_command: [1e4; 4], wind_force: [0.0; 3] };
    let at = Inputs { rotor_speed_command: [200.0; 4], wind_force: [0.0; 3] };
    assert_eq!(run(&p, &State::default(), &over, 0.5), run(&p, &State::default(), &at, 0.5));
    let s = run(&p, &State::default(), &at, 0.5);
    assert_eq!(s.rotor_speed, [200.0; 4]);
}

#[test]
fn wind_force_accelerates_the_hovering_vehicle() {
    let p = Params::default();
    let mut inputs = hover_inputs(&p);
    inputs.wind_force = [0.1, -0.2, 0.0];
    let s = run(&p, &State::default(), &inputs, 0.1);
    // Drag is negligible over 0.1 s: x = F t^2 / (2 m).
    assert!((s.position[0] - 0.1 * 0.01 / 2.0).abs() < 1e-6, "{:?}", s.position);
    assert!((s.position[1] + 0.2 * 0.01 / 2.0).abs() < 1e-6);
}

#[test]
fn motor_lag_is_first_order() {
    let p = Params { motor_time_constant: 0.05, ..Params::default() };
    let s0 = State { rotor_speed: [100.0; 4], ..State::default() };
    let inputs = Inputs { rotor_speed_command: [150.0; 4], wind_force: [0.0; 3] };
    let s = run(&p, &s0, &inputs, 0.05);
    let expected = 150.0 - 50.0 * (-1.0f64).exp();
    assert!((s.rotor_speed[0] - expected).abs() < 1e-6, "{} vs {expected}", s.rotor_speed[0]);
    // The lag state never exceeds the saturation, whatever the command.
    let inputs = Inputs { rotor_speed_command: [900.0; 4], wind_force: [0.0; 3] };
    let s = run(&p, &s0, &inputs, 1.0);
    assert!(s.rotor_speed.iter().all(|&w| w <= p.max_rotor_speed));
}

/// A manoeuvring trajectory: unequal rotors, tilt, gyroscopic coupling, wind.
fn manoeuvre(h: f64) -> State {
    let p = Params::default();
    let w = p.hover_rotor_speed();
    let s0 = State { velocity: [1.0, -0.5, 0.2], attitude: [0.1, -0.05, 0.3], body_rates: [0.2, -0.1, 0.3], ..State::default() };
    let inputs = Inputs { rotor_speed_command: [w + 3.0, w - 2.0, w + 1.0, w - 1.5], wind_force: [0.1, 0.15, 0.12] };
    let n = (1.0 / h).round() as usize;
    let mut s = s0;
    for _ in 0..n {
        s = rk4_step(&p, &s, &inputs, h);
    }
    s
}

#[test]
fn rk4_converges_with_fourth_order() {
    let reference = manoeuvre(1e-4).to_array();
    let err = |h: f64| {
        let s = manoeuvre(h).to_array();
        s.iter().zip(&reference).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max)
    };
    let (e1, e2) = (err(0.02), err(0.01));
    let ratio = e1 / e2;
    assert!(ratio > 12.0 && ratio < 20.0, "halving h divided the error by {ratio} ({e1} -> {e2})");
}

#[test]
fn substeps_split_a_communication_step() {
    assert_eq!(substeps(0.01, 0.001), (10, 0.0));
    assert_eq!(substeps(0.001, 0.001), (1, 0.0));
    let (n, r) = substeps(0.0025, 0.001);
    assert_eq!(n, 2);
    assert!((r - 0.0005).abs() < 1e-15);
    let (n, r) = substeps(0.0004, 0.001);
    assert_eq!(n, 0);
    assert!((r - 0.0004).abs() < 1e-18);
}

#[test]
fn same_inputs_give_bit_identical_results() {
    let a = manoeuvre(1e-3).to_array();
    let b = manoeuvre(1e-3).to_array();
    assert_eq!(a.map(f64::to_bits), b.map(f64::to_bits));
}
