//! Quadrotor dynamics: the paper's full nonlinear model (eqs 5-7), world frame with z up.
//!
//! Pure Rust, no FFI and no allocation: the FMI layer, the controller's in-process loop and the
//! tests all call these functions directly. Every choice of value is argued in docs/MODEL.md.

/// Physical constants of the vehicle. Defaults are Table 1 of the paper plus our choices for the
/// coefficients the paper omits (b, d, J_r, K_dt, K_dm).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Params {
    /// m [kg]
    pub mass: f64,
    /// l, motor shaft to centre [m]
    pub arm_length: f64,
    /// I_x, I_y, I_z [kg m^2]
    pub inertia: [f64; 3],
    /// b in f_i = b w_i^2 [N s^2/rad^2]
    pub thrust_coefficient: f64,
    /// d, rotor drag torque per w^2 [N m s^2/rad^2]
    pub drag_torque_coefficient: f64,
    /// J_r, one rotor's inertia about its shaft [kg m^2]
    pub rotor_inertia: f64,
    /// K_dtx, K_dty, K_dtz [N s/m]
    pub translational_drag: [f64; 3],
    /// K_dmx, K_dmy, K_dmz [N m s/rad]
    pub rotational_drag: [f64; 3],
    /// omega_max [rad/s]; commands are clipped to [0, omega_max]
    pub max_rotor_speed: f64,
    /// g [m/s^2]
    pub gravity: f64,
    /// First-order motor lag [s]; 0 means the rotors follow the clipped command at once (the paper).
    pub motor_time_constant: f64,
}

impl Default for Params {
    fn default() -> Self {
        Params {
            mass: 1.0,
            arm_length: 0.25,
            inertia: [4e-3, 4e-3, 8e-3],
            // Hover at exactly omega_max / 2 = 100 rad/s for Table 1's mass: m g / (4 * 100^2).
            thrust_coefficient: 2.4525e-4,
            // d / b = 0.02 m, in the usual 0.01-0.05 m range of small propellers.
            drag_torque_coefficient: 4.905e-6,
            rotor_inertia: 6e-5,
            translational_drag: [0.01, 0.01, 0.01],
            rotational_drag: [1e-3, 1e-3, 1e-3],
            max_rotor_speed: 200.0,
            gravity: 9.81,
            motor_time_constant: 0.0,
        }
    }
}

impl Params {
    /// Rotor speed at which the four rotors together carry the weight.
    pub fn hover_rotor_speed(&self) -> f64 {
        (self.mass * self.gravity / (4.0 * self.thrust_coefficient)).sqrt()
    }

    /// Why these parameters cannot be simulated, if they cannot.
    pub fn check(&self) -> Result<(), String> {
        let positive = [
            ("mass", self.mass),
            ("arm_length", self.arm_length),
            ("inertia_x", self.inertia[0]),
            ("inertia_y", self.inertia[1]),
            ("inertia_z", self.inertia[2]),
            ("thrust_coefficient", self.thrust_coefficient),
            ("max_rotor_speed", self.max_rotor_speed),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} must be finite and > 0, got {v:?}"));
            }
        }
        let non_negative = [
            ("drag_torque_coefficient", self.drag_torque_coefficient),
            ("rotor_inertia", self.rotor_inertia),
            ("translational_drag_x", self.translational_drag[0]),
            ("translational_drag_y", self.translational_drag[1]),
            ("translational_drag_z", self.translational_drag[2]),
            ("rotational_drag_x", self.rotational_drag[0]),
            ("rotational_drag_y", self.rotational_drag[1]),
            ("rotational_drag_z", self.rotational_drag[2]),
            ("motor_time_constant", self.motor_time_constant),
        ];
        for (name, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{name} must be finite and >= 0, got {v:?}"));
            }
        }
        if !self.gravity.is_finite() {
            return Err(format!("gravity must be finite, got {:?}", self.gravity));
        }
        Ok(())
    }
}

/// The 16 continuous states: the paper's 12 plus the four rotor speeds (which only move on their
/// own when the motor lag is on).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct State {
    /// x, y, z in the world frame [m]
    pub position: [f64; 3],
    /// world-frame velocity [m/s]
    pub velocity: [f64; 3],
    /// ZYX Euler angles phi (roll), theta (pitch), psi (yaw) [rad]
    pub attitude: [f64; 3],
    /// body rates p, q, r [rad/s]
    pub body_rates: [f64; 3],
    /// rotor speeds w_1..w_4 [rad/s]
    pub rotor_speed: [f64; 4],
}

pub const STATE_LEN: usize = 16;

impl State {
    pub fn to_array(&self) -> [f64; STATE_LEN] {
        let mut a = [0.0; STATE_LEN];
        a[0..3].copy_from_slice(&self.position);
        a[3..6].copy_from_slice(&self.velocity);
        a[6..9].copy_from_slice(&self.attitude);
        a[9..12].copy_from_slice(&self.body_rates);
        a[12..16].copy_from_slice(&self.rotor_speed);
        a
    }

    pub fn from_array(a: &[f64; STATE_LEN]) -> State {
        let three = |i: usize| [a[i], a[i + 1], a[i + 2]];
        State { position: three(0), velocity: three(3), attitude: three(6), body_rates: three(9), rotor_speed: [a[12], a[13], a[14], a[15]] }
    }

    pub fn is_finite(&self) -> bool {
        self.to_array().iter().all(|v| v.is_finite())
    }

    /// self + h * rate, element by element.
    fn add_scaled(&self, rate: &State, h: f64) -> State {
        let s = self.to_array();
        let r = rate.to_array();
        let mut out = [0.0; STATE_LEN];
        for i in 0..STATE_LEN {
            out[i] = s[i] + h * r[i];
        }
        State::from_array(&out)
    }
}

/// What acts on the vehicle from outside during one step (held constant over it).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Inputs {
    /// Commanded rotor speeds [rad/s], before clipping.
    pub rotor_speed_command: [f64; 4],
    /// World-frame force added to m P'' (wind, tether, ...) [N].
    pub wind_force: [f64; 3],
}

/// Clips commands to [0, omega_max]; the flag says whether any rotor sits at a limit, the
/// command beyond it or on it. A controller that saturates its own commands (as ours does, at
/// omega_max) sends exactly the limit, and the flag must still tell that no authority is left.
pub fn clip_commands(params: &Params, command: &[f64; 4]) -> ([f64; 4], bool) {
    let mut clipped = [0.0; 4];
    let mut saturated = false;
    for (c, &w) in clipped.iter_mut().zip(command) {
        *c = w.clamp(0.0, params.max_rotor_speed);
        saturated |= *c <= 0.0 || *c >= params.max_rotor_speed;
    }
    (clipped, saturated)
}

/// Rotor speeds that act on the airframe: the lag state, or the clipped command when there is no lag.
pub fn acting_rotor_speeds(params: &Params, state: &State, clipped_command: &[f64; 4]) -> [f64; 4] {
    if params.motor_time_constant > 0.0 {
        state.rotor_speed
    } else {
        *clipped_command
    }
}

/// Time derivative of the state (eqs 5, 6, 7 and the motor lag) for an already clipped command.
pub fn derivative(params: &Params, state: &State, clipped_command: &[f64; 4], wind_force: &[f64; 3]) -> State {
    let w = acting_rotor_speeds(params, state, clipped_command);
    let b = params.thrust_coefficient;
    let m = params.mass;
    let [ix, iy, iz] = params.inertia;
    let [phi, theta, psi] = state.attitude;
    let [p, q, r] = state.body_rates;
    let [vx, vy, vz] = state.velocity;
    let w2 = [w[0] * w[0], w[1] * w[1], w[2] * w[2], w[3] * w[3]];
    let thrust = b * (w2[0] + w2[1] + w2[2] + w2[3]);

    let (sphi, cphi) = phi.sin_cos();
    let (stheta, ctheta) = theta.sin_cos();
    let (spsi, cpsi) = psi.sin_cos();

    // Eq 5 with the wind force added to m P''.
    let kdt = params.translational_drag;
    let acceleration = [
        ((cphi * cpsi * stheta + sphi * spsi) * thrust - kdt[0] * vx + wind_force[0]) / m,
        ((cphi * spsi * stheta - sphi * cpsi) * thrust - kdt[1] * vy + wind_force[1]) / m,
        (cphi * ctheta * thrust - kdt[2] * vz + wind_force[2]) / m - params.gravity,
    ];

    // Eq 6: gyroscopic term uses the signed rotor-speed sum w1 - w2 + w3 - w4.
    let l = params.arm_length;
    let jr = params.rotor_inertia;
    let kdm = params.rotational_drag;
    let rotor_sum = w[0] - w[1] + w[2] - w[3];
    let body_acceleration = [
        (q * r * (iy - iz) + l * b * (w2[3] - w2[1]) - kdm[0] * p + jr * q * rotor_sum) / ix,
        (p * r * (iz - ix) + l * b * (w2[2] - w2[0]) - kdm[1] * q - jr * p * rotor_sum) / iy,
        (q * p * (ix - iy) + params.drag_torque_coefficient * (w2[0] - w2[1] + w2[2] - w2[3]) - kdm[2] * r) / iz,
    ];

    // Eq 7: Euler angle rates from body rates (singular at theta = +-pi/2).
    let ttheta = stheta / ctheta;
    let attitude_rate = [p + sphi * ttheta * q + cphi * ttheta * r, cphi * q - sphi * r, (sphi * q + cphi * r) / ctheta];

    let tau = params.motor_time_constant;
    let mut rotor_acceleration = [0.0; 4];
    if tau > 0.0 {
        for i in 0..4 {
            rotor_acceleration[i] = (clipped_command[i] - state.rotor_speed[i]) / tau;
        }
    }

    State { position: state.velocity, velocity: acceleration, attitude: attitude_rate, body_rates: body_acceleration, rotor_speed: rotor_acceleration }
}

/// How close |pitch| may come to 90 degrees before the FMU and the direct plant report the
/// Euler-angle singularity of eq 7 [rad]: 5 degrees. The attitude rates grow as 1 / cos theta
/// (11.4x at 85 deg); at 90 deg they are infinite, and an angle carried through it by a
/// fixed-step integrator is meaningless.
pub const SINGULARITY_MARGIN: f64 = 5.0 * std::f64::consts::PI / 180.0;

/// Positive while the pitch is clear of the singularity, zero at the margin, negative within it
/// (cos theta - sin margin: smooth, and right for angles carried past 90 degrees too).
pub fn singularity_indicator(attitude: &[f64; 3]) -> f64 {
    attitude[1].cos() - SINGULARITY_MARGIN.sin()
}

/// |pitch| is within SINGULARITY_MARGIN of 90 degrees.
pub fn near_singularity(attitude: &[f64; 3]) -> bool {
    singularity_indicator(attitude) <= 0.0
}

/// The one wording of the singularity warning, for the FMU's log and the CLI.
pub fn singularity_warning(theta: f64) -> String {
    format!(
        "pitch theta = {:.2} deg is within {:.0} deg of +-90 deg, where eq 7 (ZYX Euler angles) is singular: attitude and body-rate results from here on are not meaningful",
        theta.to_degrees(),
        SINGULARITY_MARGIN.to_degrees()
    )
}

/// One classical RK4 step of length h with the inputs held.
pub fn rk4_step(params: &Params, state: &State, inputs: &Inputs, h: f64) -> State {
    let (cmd, _) = clip_commands(params, &inputs.rotor_speed_command);
    let f = |s: &State| derivative(params, s, &cmd, &inputs.wind_force);
    let k1 = f(state);
    let k2 = f(&state.add_scaled(&k1, h / 2.0));
    let k3 = f(&state.add_scaled(&k2, h / 2.0));
    let k4 = f(&state.add_scaled(&k3, h));
    let s = state.to_array();
    let (a1, a2, a3, a4) = (k1.to_array(), k2.to_array(), k3.to_array(), k4.to_array());
    let mut out = [0.0; STATE_LEN];
    for i in 0..STATE_LEN {
        out[i] = s[i] + h / 6.0 * (a1[i] + 2.0 * a2[i] + 2.0 * a3[i] + a4[i]);
    }
    let mut next = State::from_array(&out);
    if params.motor_time_constant <= 0.0 {
        // Without lag the rotor states are just the clipped command, so outputs read them directly.
        next.rotor_speed = cmd;
    }
    next
}

/// How a communication step of `duration` splits into fixed internal steps: `full` steps of
/// `internal_step` and, when the duration is not a multiple of it, one shorter `remainder` step.
pub fn substeps(duration: f64, internal_step: f64) -> (u64, f64) {
    let ratio = duration / internal_step;
    let nearest = ratio.round();
    // A step that is a multiple up to rounding noise runs exactly that many substeps.
    if nearest >= 1.0 && (ratio - nearest).abs() <= 1e-9 * nearest {
        return (nearest as u64, 0.0);
    }
    let full = ratio.floor().max(0.0);
    let remainder = duration - full * internal_step;
    (full as u64, remainder.max(0.0))
}

/// Advances the state over `duration` with fixed internal steps and the inputs held.
pub fn advance(params: &Params, state: &State, inputs: &Inputs, duration: f64, internal_step: f64) -> State {
    let (full, remainder) = substeps(duration, internal_step);
    let mut s = *state;
    for _ in 0..full {
        s = rk4_step(params, &s, inputs, internal_step);
    }
    if remainder > 0.0 {
        s = rk4_step(params, &s, inputs, remainder);
    }
    s
}

#[cfg(test)]
mod tests;
