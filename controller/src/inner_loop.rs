//! One control step: backstepping position loop (eq 15) -> thrust U1 and direction (U5, U6) ->
//! exact inversion into desired roll and pitch -> discrete command filter -> backstepping attitude
//! loop in Euler angles with exact kinematics -> torques -> rotor speeds through the inverse of eq 6.
//! Uses only the controller's own nominal model and the measured outputs.

use crate::Measurement;
use nalgebra::{Matrix3, Vector3};
use quadrotor::dynamics::Params;

/// Eq 15 for one channel: the virtual control (an acceleration) that makes
/// e1 = x_d - x and e2 = x' - (x_d' + k1 e1) decay with V' = -k1 e1^2 - k2 e2^2.
pub fn backstepping(k: [f64; 2], x: f64, dx: f64, xd: f64, dxd: f64, ddxd: f64) -> f64 {
    let [k1, k2] = k;
    let e1 = xd - x;
    let e2 = dx - (dxd + k1 * e1);
    ddxd - (k1 + k2) * e2 + (1.0 - k1 * k1) * e1
}

/// Desired roll and pitch whose thrust direction is `force` for yaw `psi`: the exact inverse of
/// U5 = cos phi sin theta cos psi + sin phi sin psi, U6 = cos phi sin theta sin psi - sin phi cos psi
/// (the paper prints cos psi in U6's first term; eq 5 has sin psi).
pub fn attitude_for_force(force: &Vector3<f64>, psi: f64) -> (f64, f64) {
    let n = force / force.norm();
    let (s, c) = psi.sin_cos();
    let phi = (n.x * s - n.y * c).clamp(-1.0, 1.0).asin();
    let theta = (n.x * c + n.y * s).atan2(n.z);
    (phi, theta)
}

/// Thrust force m (a + g e_z) with its tilt limited to `max_tilt` (horizontal part scaled down)
/// and its vertical part kept at least 10 % of the weight, so the inversion stays defined.
pub fn thrust_force(mass: f64, gravity: f64, acceleration: &Vector3<f64>, max_tilt: f64) -> Vector3<f64> {
    let mut f = mass * (acceleration + Vector3::new(0.0, 0.0, gravity));
    f.z = f.z.max(0.1 * mass * gravity);
    let horizontal = (f.x * f.x + f.y * f.y).sqrt();
    let limit = f.z * max_tilt.tan();
    if horizontal > limit {
        let scale = limit / horizontal;
        f.x *= scale;
        f.y *= scale;
    }
    f
}

/// Eq 7's matrix: Euler rates = W(phi, theta) * body rates.
pub fn euler_rate_matrix(phi: f64, theta: f64) -> Matrix3<f64> {
    let (sp, cp) = phi.sin_cos();
    let (st, ct) = theta.sin_cos();
    let tt = st / ct;
    Matrix3::new(1.0, sp * tt, cp * tt, 0.0, cp, -sp, 0.0, sp / ct, cp / ct)
}

/// d/dt of W for Euler rates (dphi, dtheta).
fn euler_rate_matrix_derivative(phi: f64, theta: f64, dphi: f64, dtheta: f64) -> Matrix3<f64> {
    let (sp, cp) = phi.sin_cos();
    let (st, ct) = theta.sin_cos();
    let tt = st / ct;
    let c2 = ct * ct;
    let d_phi = Matrix3::new(0.0, cp * tt, -sp * tt, 0.0, -sp, -cp, 0.0, cp / ct, -sp / ct);
    let d_theta = Matrix3::new(0.0, sp / c2, cp / c2, 0.0, 0.0, 0.0, 0.0, sp * st / c2, cp * st / c2);
    d_phi * dphi + d_theta * dtheta
}

/// Inverse of W (defined for |theta| < pi/2).
pub fn body_rate_matrix(phi: f64, theta: f64) -> Matrix3<f64> {
    let (sp, cp) = phi.sin_cos();
    let (st, ct) = theta.sin_cos();
    Matrix3::new(1.0, 0.0, -st, 0.0, cp, sp * ct, 0.0, -sp, cp * ct)
}

/// Rotor speed commands for total thrust and body torques: the inverse of the thrust sum and
/// eq 6's torque terms (roll l b (w4^2 - w2^2), pitch l b (w3^2 - w1^2), yaw d (w1^2 - w2^2 + w3^2 - w4^2)),
/// each speed clipped to [0, omega_max].
pub fn mix(model: &Params, thrust: f64, torque: &Vector3<f64>) -> [f64; 4] {
    let b = model.thrust_coefficient;
    let lb = model.arm_length * b;
    let d = model.drag_torque_coefficient;
    let base = thrust / (4.0 * b);
    let yaw = if d > 0.0 { torque.z / (4.0 * d) } else { 0.0 };
    let squares =
        [base - torque.y / (2.0 * lb) + yaw, base - torque.x / (2.0 * lb) - yaw, base + torque.y / (2.0 * lb) + yaw, base + torque.x / (2.0 * lb) - yaw];
    squares.map(|w2| w2.max(0.0).sqrt().min(model.max_rotor_speed))
}

/// Discrete critically damped second-order command filter, x'' = w^2 (u - x) - 2 w x', solved
/// exactly over one step with the command held (zero-order hold), so the reference it produces
/// is consistent with the plant's held input at any step size.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CommandFilter {
    pub value: f64,
    pub rate: f64,
}

impl CommandFilter {
    /// Filtered value and rate now, and the mean acceleration over the coming step of `h` with
    /// `u` held. The plant holds its torque over the step, so the feed-forward must be the step's
    /// mean: the instantaneous acceleration at the step's start (the filter jumps with every new
    /// command) left an attitude error proportional to the step, 1.5 mrad at 1 ms on the helix;
    /// the mean leaves one proportional to its square (docs/MODEL.md). Also returns the filter
    /// advanced over that step, which the caller keeps for the next one.
    pub fn reference(&self, bandwidth: f64, u: f64, h: f64) -> ([f64; 3], CommandFilter) {
        let mut next = *self;
        next.advance(bandwidth, u, h);
        ([self.value, self.rate, (next.rate - self.rate) / h], next)
    }

    /// Advances by `h` with `u` held.
    pub fn advance(&mut self, bandwidth: f64, u: f64, h: f64) {
        let w = bandwidth;
        let y0 = self.value - u;
        let b = self.rate + w * y0;
        let decay = (-w * h).exp();
        self.value = u + (y0 + b * h) * decay;
        self.rate = (self.rate - w * b * h) * decay;
    }
}

/// The command filter's steady state on a command ramping at rate r, sampled every `h` and held:
/// at each sample it trails the command by `lag * r` and moves at `rate * r`. (From the exact
/// step of [`CommandFilter::advance`]; for w h -> 0, lag -> 2 / w + h / 2 and rate -> 1.)
pub fn ramp_steady_state(bandwidth: f64, h: f64) -> (f64, f64) {
    let (w, d) = (bandwidth, (-bandwidth * h).exp());
    // value_k = u_k - L, rate_k = q; one exact step must map (u_k - L, q) to (u_k + r h - L, q).
    let q_per_l = w * w * h * d / (1.0 - (1.0 - w * h) * d);
    let lag = h / ((1.0 - d - w * h * d) + q_per_l * h * d);
    (lag, q_per_l * lag)
}

/// Settings of the inner loop.
#[derive(Clone, Debug, PartialEq)]
pub struct InnerLoopConfig {
    /// Backstepping (k1, k2) for x, y, z, psi, theta, phi.
    pub gains: [[f64; 2]; 6],
    pub max_tilt: f64,
    pub command_filter_bandwidth: f64,
    /// The controller's own model of the vehicle (it never reads the plant's).
    pub nominal: Params,
}

impl Default for InnerLoopConfig {
    fn default() -> Self {
        InnerLoopConfig {
            gains: [[2.0, 2.0], [2.0, 2.0], [2.0, 2.0], [8.0, 8.0], [60.0, 60.0], [60.0, 60.0]],
            max_tilt: 45f64.to_radians(),
            // 100 rad/s, not 200: at 200 the attitude loop passes position noise on as bursts of
            // tilt (t = 41-43 s of the helix with 1 mm noise) that the learning then amplifies.
            command_filter_bandwidth: 100.0,
            nominal: Params::default(),
        }
    }
}

/// What one step computed, for logging and learning.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepOutput {
    pub rotor_speed_command: [f64; 4],
    /// Desired roll and pitch from the position loop (before the command filter).
    pub attitude_command: [f64; 2],
    pub thrust: f64,
    /// The roll and pitch command filters advanced over the step with `attitude_command` held.
    pub filters: [CommandFilter; 2],
}

/// One inner-loop evaluation. `feedforward` is the learned input per channel (x, y, z, psi, theta,
/// phi), added to each channel's virtual acceleration; `filters` are the roll and pitch command
/// filters now (the result carries them advanced); `step` [s] is how long the plant will hold
/// the result.
pub fn control(
    config: &InnerLoopConfig,
    reference: &crate::trajectory::Reference,
    feedforward: &[f64; 6],
    filters: &[CommandFilter; 2],
    m: &Measurement,
    step: f64,
) -> StepOutput {
    let model = &config.nominal;
    let g = config.gains;
    let mut acceleration = Vector3::zeros();
    for i in 0..3 {
        acceleration[i] =
            backstepping(g[i], m.position[i], m.velocity[i], reference.position[i], reference.velocity[i], reference.acceleration[i]) + feedforward[i];
    }
    let psi_d = reference.yaw;
    let force = thrust_force(model.mass, model.gravity, &acceleration, config.max_tilt);
    let (phi_c, theta_c) = attitude_for_force(&force, psi_d[0]);
    let [phi, theta, psi] = m.attitude;
    // Eq 14: U1 = F_z / (cos phi cos theta) with the measured attitude, so z'' is exact.
    let tilt = (phi.cos() * theta.cos()).max(0.1);
    let max_thrust = 4.0 * model.thrust_coefficient * model.max_rotor_speed * model.max_rotor_speed;
    let thrust = (force.z / tilt).clamp(0.0, max_thrust);

    let omega = Vector3::from(m.body_rates);
    let w = euler_rate_matrix(phi, theta);
    let euler_rate = w * omega;
    let bw = config.command_filter_bandwidth;
    let (phi_ref, phi_next) = filters[0].reference(bw, phi_c, step);
    let (theta_ref, theta_next) = filters[1].reference(bw, theta_c, step);
    let v = Vector3::new(
        backstepping(g[5], phi, euler_rate.x, phi_ref[0], phi_ref[1], phi_ref[2]) + feedforward[5],
        backstepping(g[4], theta, euler_rate.y, theta_ref[0], theta_ref[1], theta_ref[2]) + feedforward[4],
        backstepping(g[3], psi, euler_rate.z, psi_d[0], psi_d[1], psi_d[2]) + feedforward[3],
    );
    // Euler accelerations v = W omega' + W' omega  =>  omega' = W^-1 (v - W' omega).
    let w_dot = euler_rate_matrix_derivative(phi, theta, euler_rate.x, euler_rate.y);
    let omega_dot = body_rate_matrix(phi, theta) * (v - w_dot * omega);

    // Torques from eq 6 solved for the rotor terms, with the measured rotor speeds in the
    // gyroscopic term (a real ESC reports them).
    let [ix, iy, iz] = model.inertia;
    let [p, q, r] = m.body_rates;
    let wr = m.rotor_speed;
    let rotor_sum = wr[0] - wr[1] + wr[2] - wr[3];
    let jr = model.rotor_inertia;
    let kdm = model.rotational_drag;
    let torque = Vector3::new(
        ix * omega_dot.x - q * r * (iy - iz) + kdm[0] * p - jr * q * rotor_sum,
        iy * omega_dot.y - p * r * (iz - ix) + kdm[1] * q + jr * p * rotor_sum,
        iz * omega_dot.z - p * q * (ix - iy) + kdm[2] * r,
    );
    StepOutput { rotor_speed_command: mix(model, thrust, &torque), attitude_command: [phi_c, theta_c], thrust, filters: [phi_next, theta_next] }
}

#[cfg(test)]
mod tests {
    use super::*;
    use quadrotor::dynamics;

    #[test]
    fn attitude_inversion_is_exact() {
        for &(phi, theta, psi) in &[(0.1, -0.2, 0.3), (-0.4, 0.5, -2.0), (0.0, 0.0, 1.0)] {
            let (sp, cp) = f64::sin_cos(phi);
            let (st, ct) = f64::sin_cos(theta);
            let (ss, cs) = f64::sin_cos(psi);
            // Thrust direction from eq 5's rows.
            let n = Vector3::new(cp * st * cs + sp * ss, cp * st * ss - sp * cs, cp * ct);
            let (p2, t2) = attitude_for_force(&(n * 7.0), psi);
            assert!((p2 - phi).abs() < 1e-12 && (t2 - theta).abs() < 1e-12);
        }
    }

    #[test]
    fn mixer_inverts_the_plant_torques() {
        let p = Params::default();
        let torque = Vector3::new(0.01, -0.02, 0.003);
        let w = mix(&p, 10.0, &torque);
        let state = dynamics::State::default();
        let d = dynamics::derivative(&Params { rotor_inertia: 0.0, ..p }, &state, &w, &[0.0; 3]);
        let [ix, iy, iz] = p.inertia;
        assert!((d.body_rates[0] * ix - torque.x).abs() < 1e-12);
        assert!((d.body_rates[1] * iy - torque.y).abs() < 1e-12);
        assert!((d.body_rates[2] * iz - torque.z).abs() < 1e-12);
        assert!((d.velocity[2] + p.gravity - 10.0 / p.mass).abs() < 1e-12);
    }

    #[test]
    fn the_ramp_steady_state_is_a_fixed_point_of_the_filter() {
        let (w, h, r) = (100.0, 1e-3, -0.038);
        let (lag, rate) = ramp_steady_state(w, h);
        // 2 / w plus half a step of hold.
        assert!((lag - (2.0 / w + h / 2.0)).abs() < 1e-6 * lag && (rate - 1.0).abs() < 1e-3, "{lag} {rate}");
        let mut f = CommandFilter { value: 0.3 - lag * r, rate: rate * r };
        for k in 0..1000 {
            let u = 0.3 + r * h * k as f64;
            assert!((f.value - (u - lag * r)).abs() < 1e-13 && (f.rate - rate * r).abs() < 1e-13, "step {k}: {f:?} vs {}", u - lag * r);
            f.advance(w, u, h);
        }
    }

    #[test]
    fn command_filter_is_exact_for_a_held_command() {
        let bw = 30.0;
        // One step of h equals many small steps (the closed form composes).
        let mut a = CommandFilter { value: 0.2, rate: -1.0 };
        let mut b = a;
        a.advance(bw, 1.0, 0.01);
        for _ in 0..100 {
            b.advance(bw, 1.0, 1e-4);
        }
        assert!((a.value - b.value).abs() < 1e-12 && (a.rate - b.rate).abs() < 1e-10);
        // It settles on the command.
        for _ in 0..1000 {
            a.advance(bw, 1.0, 0.01);
        }
        assert!((a.value - 1.0).abs() < 1e-9 && a.reference(bw, 1.0, 0.01).0[2].abs() < 1e-6);
    }

    #[test]
    fn command_filter_feeds_forward_the_mean_acceleration_of_the_step() {
        let (bw, h) = (200.0, 1e-3);
        let f = CommandFilter { value: 0.1, rate: 0.3 };
        let ([value, rate, accel], advanced) = f.reference(bw, 0.4, h);
        assert_eq!((value, rate), (f.value, f.rate));
        // A held command: rate(t + h) = rate(t) + h * mean acceleration, exactly.
        let mut next = f;
        next.advance(bw, 0.4, h);
        assert_eq!(advanced, next);
        assert!((f.rate + h * accel - next.rate).abs() < 1e-12);
        // Far below the instantaneous right-hand side at the step's start, which jumps with u.
        let start = bw * bw * (0.4 - f.value) - 2.0 * bw * f.rate;
        assert!(accel < 0.9 * start, "{accel} vs {start}");
        // Both agree as the step shrinks.
        let fine = f.reference(bw, 0.4, 1e-7).0[2];
        assert!((fine - start).abs() < 1e-3 * start.abs());
    }

    #[test]
    fn backstepping_error_dynamics_match_eq_16() {
        // Double integrator under eq 15: e'' + (k1 + k2) e' + (k1 k2 + 1) e = 0.
        let k = [1.5, 2.5];
        let (mut x, mut v) = (1.0, 0.0);
        let h = 1e-4;
        for _ in 0..100_000 {
            let a = backstepping(k, x, v, 0.0, 0.0, 0.0);
            v += h * a;
            x += h * v;
        }
        assert!(x.abs() < 1e-4, "{x}");
        let a0 = backstepping(k, 1.0, 0.0, 0.0, 0.0, 0.0);
        assert!((a0 + (k[0] * k[1] + 1.0)).abs() < 1e-12);
    }
}
