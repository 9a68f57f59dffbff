//! The one place where the model's frames become ROS's (REP 103 and REP 105).
//!
//! The model's world frame is x, y horizontal and **z up**, gravity along -z: ROS's `odom`
//! frame (REP 105: a world-fixed frame, continuous, ENU-like with z up; REP 103). Its body frame
//! is x forward (rotor 1's arm), y left (rotor 4's arm), z up along the thrust: REP 103's
//! `base_link` (FLU). The attitude is ZYX Euler (roll phi about x, pitch theta about y, yaw psi
//! about z), body to world R = Rz(psi) Ry(theta) Rx(phi), given to ROS as the quaternion of R.
//! nav_msgs/Odometry wants the twist in `child_frame_id`: the world velocity turned into the
//! body frame (R^T v); the body rates p, q, r are body-frame already.

use crate::msgs::{Fixed, Quaternion, Twist, Vector3};

pub const WORLD_FRAME: &str = "odom";
pub const BODY_FRAME: &str = "base_link";

/// The quaternion of R = Rz(psi) Ry(theta) Rx(phi).
pub fn quaternion(attitude: &[f64; 3]) -> Quaternion {
    let [phi, theta, psi] = attitude.map(|a| a / 2.0);
    let (sr, cr) = phi.sin_cos();
    let (sp, cp) = theta.sin_cos();
    let (sy, cy) = psi.sin_cos();
    Quaternion { w: cr * cp * cy + sr * sp * sy, x: sr * cp * cy - cr * sp * sy, y: cr * sp * cy + sr * cp * sy, z: cr * cp * sy - sr * sp * cy }
}

/// R^T v: a world-frame vector in the body frame.
pub fn world_to_body(attitude: &[f64; 3], v: &[f64; 3]) -> Vector3 {
    let [phi, theta, psi] = *attitude;
    let (sf, cf) = phi.sin_cos();
    let (st, ct) = theta.sin_cos();
    let (sp, cp) = psi.sin_cos();
    // Rows of R (columns of R^T).
    let r = [[cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf], [sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf], [-st, ct * sf, ct * cf]];
    let t = |j: usize| r[0][j] * v[0] + r[1][j] * v[1] + r[2][j] * v[2];
    Vector3 { x: t(0), y: t(1), z: t(2) }
}

pub fn vector(v: &[f64; 3]) -> Vector3 {
    Vector3 { x: v[0], y: v[1], z: v[2] }
}

/// The body twist of nav_msgs/Odometry: R^T v and (p, q, r).
pub fn body_twist(attitude: &[f64; 3], velocity: &[f64; 3], body_rates: &[f64; 3]) -> Twist {
    Twist { linear: world_to_body(attitude, velocity), angular: vector(body_rates) }
}

/// A diagonal 6x6 covariance (x, y, z, then rotations about x, y, z) of two standard deviations.
pub fn covariance6(linear_std: f64, angular_std: f64) -> Fixed<36> {
    let mut c = [0.0; 36];
    for i in 0..3 {
        c[i * 7] = linear_std * linear_std;
        c[(i + 3) * 7] = angular_std * angular_std;
    }
    Fixed(c)
}

/// A diagonal 3x3 covariance; `None` is sensor_msgs' "not measured" (element 0 = -1).
pub fn covariance3(std: Option<f64>) -> Fixed<9> {
    let mut c = [0.0; 9];
    match std {
        Some(s) => [0, 4, 8].into_iter().for_each(|i| c[i] = s * s),
        None => c[0] = -1.0,
    }
    Fixed(c)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_quaternion_rotates_as_the_model_does() {
        // Yaw alone: a rotation about z by psi.
        let q = quaternion(&[0.0, 0.0, 1.0]);
        assert!((q.w - 0.5f64.cos()).abs() < 1e-15 && (q.z - 0.5f64.sin()).abs() < 1e-15 && q.x == 0.0 && q.y == 0.0);
        // The body z axis (thrust) of eq 5's first column: R [0 0 1] for roll and pitch.
        let a = [0.3, -0.2, 0.7];
        let q = quaternion(&a);
        let (x, y, z, w) = (q.x, q.y, q.z, q.w);
        let third = [2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)];
        let [phi, theta, psi] = a;
        let eq5 =
            [phi.cos() * psi.cos() * theta.sin() + phi.sin() * psi.sin(), phi.cos() * psi.sin() * theta.sin() - phi.sin() * psi.cos(), phi.cos() * theta.cos()];
        for i in 0..3 {
            assert!((third[i] - eq5[i]).abs() < 1e-14, "{third:?} vs {eq5:?}");
        }
        // R^T undoes R: the body thrust axis seen from the world comes back as z.
        let back = world_to_body(&a, &eq5);
        assert!((back.x).abs() < 1e-14 && back.y.abs() < 1e-14 && (back.z - 1.0).abs() < 1e-14);
    }
}
