//! The state estimator between the sensors and the controller: per world axis, a steady-state
//! Kalman filter on (position, velocity, unmodelled acceleration) driven by the acceleration the
//! controller's own model gives for the measured attitude and the rotor speeds it commands. The
//! feedback loop flies on the filtered position and velocity; learning uses the trial smoothed
//! (Rauch-Tung-Striebel, run backwards over the whole trial between trials, so without the filter's
//! lag): its position, velocity and acceleration are one consistent signal, and eq 18's de and
//! dde come from it instead of from differencing the measured velocity, which turns 2 cm/s of
//! noise into 20 m/s^2 at 1 ms.
//!
//! Steady state: the gains are fixed (computed once from the noise settings), so every step is a
//! few multiply-adds and the result is a pure function of the measurements (deterministic across
//! transports and resumes: a trial's estimate starts from the trial's start state, nothing carried).

use nalgebra::{Matrix2, Matrix3, Matrix3x2, Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// Which estimator sits between sensors and controller.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EstimatorKind {
    /// The controller uses the measurement as it comes (the paper's setting).
    #[default]
    None,
    /// Steady-state Kalman filter for feedback, its smoother for learning.
    Kalman,
}

/// `[controller.estimator]`: what the filter assumes about the sensors and the model. These are
/// the controller's beliefs (tuning), not the `[sensor]` section's truth.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EstimatorConfig {
    pub kind: EstimatorKind,
    /// Standard deviation of a position measurement [m].
    pub position_noise: f64,
    /// Standard deviation of a velocity measurement [m/s].
    pub velocity_noise: f64,
    /// White error of the model's acceleration at each step [m/s^2]: the attitude noise times g,
    /// and whatever the model does not know from one step to the next.
    pub acceleration_noise: f64,
    /// How fast the unmodelled acceleration (wind, a wrong mass or thrust coefficient) may drift:
    /// a random walk of this many m/s^2 per square root of a second.
    pub disturbance_drift: f64,
    /// How large the unmodelled acceleration may be when a trial starts [m/s^2].
    pub initial_disturbance: f64,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        // A GPS-grade receiver's figures (docs/MODEL.md, "Estimator").
        EstimatorConfig {
            kind: EstimatorKind::None,
            position_noise: 1e-3,
            velocity_noise: 2e-2,
            acceleration_noise: 1e-2,
            disturbance_drift: 0.01,
            initial_disturbance: 0.1,
        }
    }
}

impl EstimatorConfig {
    /// Every figure finite and > 0 (a zero noise makes the filter trust that channel blindly,
    /// and the gain iteration singular).
    pub fn check(&self) -> Result<(), String> {
        for (name, v) in [
            ("position_noise", self.position_noise),
            ("velocity_noise", self.velocity_noise),
            ("acceleration_noise", self.acceleration_noise),
            ("disturbance_drift", self.disturbance_drift),
            ("initial_disturbance", self.initial_disturbance),
        ] {
            if !(v.is_finite() && v > 0.0 && v < 1e6) {
                return Err(format!("{name} must be finite, > 0 and < 1e6, got {v}"));
            }
        }
        Ok(())
    }
}

/// The matrices of one axis at step `h`: a Kalman filter that starts each trial knowing the
/// position and velocity (the trial's start) but not the unmodelled acceleration, so its gains
/// are large at first and settle to the steady state within the trial's first seconds; the gains
/// of every step are computed once, when the controller is built.
#[derive(Clone, Debug, PartialEq)]
pub struct AxisFilter {
    /// Transition of (p, v, d) over one step with the model's acceleration held.
    transition: Matrix3<f64>,
    /// Where the model's acceleration enters.
    input: Vector3<f64>,
    /// Kalman gain for the measurement (p, v) at each sample; the last holds from there on.
    gains: Vec<Matrix3x2<f64>>,
    /// Smoother gain P_filtered(k) F^T P_predicted(k + 1)^-1 at each sample; the last holds on.
    smoothers: Vec<Matrix3<f64>>,
    /// The smoothed position's standard deviation in the steady state: the noise left in what
    /// learning sees (the floor the noise-floor fuzzy law slows towards).
    smoothed_position_std: f64,
}

/// Most samples with their own gains: the recursion converges geometrically, and what it has not
/// settled to by then (only with extreme settings) is used as the steady state.
const MAX_TRANSIENT: usize = 100_000;

impl AxisFilter {
    pub fn new(config: &EstimatorConfig, h: f64) -> Result<AxisFilter, String> {
        config.check()?;
        if !(h.is_finite() && h > 0.0) {
            return Err(format!("step {h} s"));
        }
        let transition = Matrix3::new(1.0, h, 0.5 * h * h, 0.0, 1.0, h, 0.0, 0.0, 1.0);
        let input = Vector3::new(0.5 * h * h, h, 0.0);
        let sa = config.acceleration_noise;
        let mut process = input * input.transpose() * (sa * sa);
        process[(2, 2)] += config.disturbance_drift * config.disturbance_drift * h;
        let measurement_noise = Matrix2::new(config.position_noise.powi(2), 0.0, 0.0, config.velocity_noise.powi(2));
        let singular = || "the estimator's gain is singular for these noise settings".to_string();
        // At a trial's start: position and velocity known (the trial starts where the plant
        // said it did), the unmodelled acceleration within its initial spread.
        let mut predicted = Matrix3::from_diagonal(&Vector3::new(0.0, 0.0, config.initial_disturbance.powi(2)));
        let (mut gains, mut smoothers) = (Vec::new(), Vec::new());
        let (mut steady_filtered, mut steady_predicted) = (Matrix3::zeros(), Matrix3::zeros());
        for _ in 0..MAX_TRANSIENT {
            // H = [I2 0]: H P H^T is the top-left block.
            let innovation = predicted.fixed_view::<2, 2>(0, 0).into_owned() + measurement_noise;
            let gain = predicted.fixed_view::<3, 2>(0, 0).into_owned() * innovation.try_inverse().ok_or_else(singular)?;
            let mut kh = Matrix3::zeros();
            kh.fixed_view_mut::<3, 2>(0, 0).copy_from(&gain);
            let filtered = (Matrix3::identity() - kh) * predicted;
            let filtered = 0.5 * (filtered + filtered.transpose());
            let next = transition * filtered * transition.transpose() + process;
            let next = 0.5 * (next + next.transpose());
            let smoother = filtered * transition.transpose() * next.try_inverse().ok_or_else(singular)?;
            if gain.iter().chain(smoother.iter()).any(|v| !v.is_finite()) {
                return Err(singular());
            }
            let settled = gains.last().is_some_and(|last: &Matrix3x2<f64>| (gain - last).abs().max() <= 1e-13 * gain.abs().max());
            gains.push(gain);
            smoothers.push(smoother);
            (steady_filtered, steady_predicted) = (filtered, next);
            if settled {
                break;
            }
            predicted = next;
        }
        // The smoother's covariance recursion P_s(k) = P_f + C (P_s(k + 1) - P_p) C^T run to its
        // fixed point with the steady gains (a contraction: C's spectral radius is below 1).
        let c = smoothers.last().copied().unwrap_or_else(Matrix3::zeros);
        let mut smoothed = steady_filtered;
        for _ in 0..MAX_TRANSIENT {
            let next = steady_filtered + c * (smoothed - steady_predicted) * c.transpose();
            let settled = (next - smoothed).abs().max() <= 1e-15 * smoothed.abs().max();
            smoothed = next;
            if settled {
                break;
            }
        }
        let smoothed_position_std = smoothed[(0, 0)].max(0.0).sqrt();
        if !smoothed_position_std.is_finite() {
            return Err(singular());
        }
        Ok(AxisFilter { transition, input, gains, smoothers, smoothed_position_std })
    }

    /// The steady-state standard deviation of the smoothed position [m].
    pub fn smoothed_position_std(&self) -> f64 {
        self.smoothed_position_std
    }

    /// How many samples have gains of their own (the rest use the steady state).
    pub fn transient(&self) -> usize {
        self.gains.len()
    }

    fn at<T: Copy>(v: &[T], k: usize) -> Option<T> {
        v.get(k).or(v.last()).copied()
    }

    /// The prediction for sample `k` corrected with its measurement of position and velocity.
    pub fn correct(&self, k: usize, predicted: &Vector3<f64>, position: f64, velocity: f64) -> Vector3<f64> {
        let innovation = Vector2::new(position - predicted.x, velocity - predicted.y);
        predicted + Self::at(&self.gains, k).unwrap_or_else(Matrix3x2::zeros) * innovation
    }

    /// The estimate one step on, with the model's acceleration `acceleration` over the step.
    pub fn predict(&self, filtered: &Vector3<f64>, acceleration: f64) -> Vector3<f64> {
        self.transition * filtered + self.input * acceleration
    }

    /// Smooths a trial in place: `filtered[k]` becomes the estimate at k from the whole trial;
    /// `predicted[k]` is the prediction for k made at k - 1 (`predicted[0]` is not used).
    pub fn smooth(&self, filtered: &mut [Vector3<f64>], predicted: &[Vector3<f64>]) {
        for k in (0..filtered.len().saturating_sub(1)).rev() {
            let (Some(&next), Some(p), Some(c)) = (filtered.get(k + 1), predicted.get(k + 1), Self::at(&self.smoothers, k)) else { continue };
            filtered[k] += c * (next - p);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config() -> EstimatorConfig {
        EstimatorConfig { kind: EstimatorKind::Kalman, ..EstimatorConfig::default() }
    }

    /// A seeded standard normal (Box-Muller on an xorshift), for the tests only.
    struct Noise(u64);
    impl Noise {
        fn uniform(&mut self) -> f64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            ((self.0 >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        }
        fn normal(&mut self) -> f64 {
            (-2.0 * self.uniform().ln()).sqrt() * (std::f64::consts::TAU * self.uniform()).cos()
        }
    }

    #[test]
    fn noise_settings_are_checked() {
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let c = EstimatorConfig { velocity_noise: bad, ..config() };
            let e = AxisFilter::new(&c, 1e-3).err().unwrap_or_default();
            assert!(e.contains("velocity_noise"), "{e}");
        }
    }

    /// A vehicle accelerating as a*sin(wt) plus an unknown constant 0.3 m/s^2 the model lacks,
    /// measured with 1 mm and 2 cm/s of noise: the filtered velocity is several times better
    /// than the measurement, the smoothed one better again, and both find the unknown part.
    #[test]
    fn the_filter_and_smoother_beat_the_measured_velocity_and_find_the_disturbance() -> Result<(), String> {
        let h = 1e-3;
        let f = AxisFilter::new(&config(), h)?;
        let n = 20_000;
        let (mut p, mut v) = (0.0f64, 0.0f64);
        let mut noise = Noise(0x9e37_79b9_7f4a_7c15);
        let mut x = Vector3::new(0.0, 0.0, 0.0);
        let (mut filtered, mut predicted, mut truth, mut positions) = (Vec::new(), vec![x], Vec::new(), Vec::new());
        for k in 0..n {
            let t = k as f64 * h;
            let model = 2.0 * (1.5 * t).sin();
            x = f.correct(k, &x, p + 1e-3 * noise.normal(), v + 2e-2 * noise.normal());
            filtered.push(x);
            truth.push(v);
            positions.push(p);
            x = f.predict(&x, model);
            predicted.push(x);
            let a = model + 0.3;
            p += h * v + 0.5 * h * h * a;
            v += h * a;
        }
        let rms = |xs: &[Vector3<f64>]| (xs.iter().zip(&truth).skip(2000).map(|(e, v)| (e.y - v).powi(2)).sum::<f64>() / (n - 2000) as f64).sqrt();
        let causal = rms(&filtered);
        let mut smoothed = filtered.clone();
        f.smooth(&mut smoothed, &predicted);
        let two_sided = rms(&smoothed);
        assert!(causal < 2e-2 / 4.0, "filtered velocity error {causal} m/s");
        assert!(two_sided < causal, "smoothed {two_sided} vs filtered {causal}");
        let d = smoothed[n / 2].z;
        assert!((d - 0.3).abs() < 0.05, "disturbance estimate {d}");
        // The smoothed position's error is what the filter says it is (the truth here has no
        // acceleration noise, so no more), and far below the measurement's 1 mm.
        let std = f.smoothed_position_std();
        let position_rms = (smoothed.iter().zip(&positions).skip(2000).map(|(e, p)| (e.x - p).powi(2)).sum::<f64>() / (n - 2000) as f64).sqrt();
        assert!(std > 0.0 && std < 0.5e-3 && position_rms < 1.5 * std, "smoothed position error {position_rms} m, reported {std} m");
        Ok(())
    }
}
