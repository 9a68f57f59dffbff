//! Norm-optimal ILC (Amann, Owens and Rogers, 1996), the standard baseline of the ILC literature:
//! the next trial's input minimises ||e_{k+1}||^2 + r ||u_{k+1} - u_k||^2 over the whole trial,
//! given a model G of how the learned input moves the error, e_{k+1} = e_k - G (u_{k+1} - u_k).
//! Its lifted solution is du = (G^T G + r I)^{-1} G^T e_k. We never form the matrix (45 000
//! samples a trial): the same minimiser is a finite-horizon LQ tracking problem, solved exactly
//! in its causal/anti-causal form, a Riccati recursion backward over the trial (the anti-causal
//! part, which sees the error ahead) and a simulation forward (the causal part).
//!
//! The model of a channel is the one the backstepping loop gives it (eq 15's closed loop,
//! e'' + (k1 + k2) e' + (k1 k2 + 1) e = d - u, u an acceleration), discretised exactly with the
//! input held over each step, behind a pure delay of `shift` steps for what the model leaves out
//! (the attitude loop between a learned acceleration and the thrust direction).

use nalgebra::{Matrix2, Matrix3, Vector2};

/// The learned input's effect on one channel's error, discretised at step h.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChannelModel {
    a: Matrix2<f64>,
    b: Vector2<f64>,
    delay: usize,
    /// Steady-state gain of the continuous model, 1 / (k1 k2 + 1).
    dc_gain: f64,
}

impl ChannelModel {
    /// The closed loop of backstepping gains (k1, k2) at step `h`, behind `delay` steps.
    pub fn backstepping(k: [f64; 2], h: f64, delay: usize) -> ChannelModel {
        let [k1, k2] = k;
        let (a0, a1) = (k1 * k2 + 1.0, k1 + k2);
        // exp([[A, B], [0, 0]] h) = [[Ad, Bd], [0, 1]]: the exact zero-order-hold step.
        #[rustfmt::skip]
        let augmented = Matrix3::new(
            0.0, 1.0, 0.0,
            -a0, -a1, 1.0,
            0.0, 0.0, 0.0,
        ) * h;
        let m = augmented.exp();
        ChannelModel { a: m.fixed_view::<2, 2>(0, 0).into_owned(), b: m.fixed_view::<2, 1>(0, 2).into_owned(), delay, dc_gain: 1.0 / a0 }
    }

    /// G v: the error that input `v` (one value per step) adds, at the trial's `v.len() + 1`
    /// samples (the state starts at rest: the trial's initial state is the same every trial).
    pub fn forward(&self, v: &[f64]) -> Vec<f64> {
        let mut x = Vector2::zeros();
        let mut out = Vec::with_capacity(v.len() + 1);
        for j in 0..=v.len() {
            out.push(x[0]);
            let input = j.checked_sub(self.delay).and_then(|i| v.get(i)).copied().unwrap_or(0.0);
            x = self.a * x + self.b * input;
        }
        out
    }
}

/// The settings of the norm-optimal scheme.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NormOptimal {
    /// r relative to the channel's squared steady-state gain: slow errors shrink by a factor
    /// weight / (1 + weight) per trial, faster ones (where the model's gain is small) less.
    pub weight: f64,
    /// The error weight of the trial's last `terminal_steps` samples (1: as every other).
    /// Those samples are the ones the learned input reaches least (only the few inputs just
    /// before them move them), so the update shrinks their error slowest; where the model is
    /// wrong that is where the error stays (under the shipped mismatch scenario the largest
    /// error sits at the trial's last sample from the second iteration on). A robust
    /// formulation: weighting them more, the update fixes them within a few trials without
    /// needing a better model (docs/RESULTS.md, "Norm-optimal ILC under a wrong model").
    pub terminal_weight: f64,
    pub terminal_steps: usize,
}

impl Default for NormOptimal {
    fn default() -> Self {
        NormOptimal { weight: 3e-4, terminal_weight: 1.0, terminal_steps: 0 }
    }
}

/// du = argmin ||e - G du||^2 + r ||du||^2 for one channel's error `e` (steps + 1 samples), as
/// `e.len() - 1` values: the lifted (G^T G + r I)^{-1} G^T e without the matrix.
pub fn increment(model: &ChannelModel, e: &[f64], settings: &NormOptimal) -> Vec<f64> {
    let steps = e.len().saturating_sub(1);
    let mut du = vec![0.0; steps];
    // With the state w_m = x_{m + delay} (zero before), w_{m+1} = A w_m + B du_m and the error
    // sample delay + m is C w_m: track z_m = e_{delay + m} for m = 0..=horizon; the last
    // `delay` inputs move nothing inside the trial and stay zero.
    let Some(horizon) = steps.checked_sub(model.delay).filter(|&h| h > 0) else { return du };
    let z = &e[model.delay..];
    let r = settings.weight * model.dc_gain * model.dc_gain;
    let (a, b) = (model.a, model.b);
    let c_c = Matrix2::new(1.0, 0.0, 0.0, 0.0);
    // The error weight of sample m (of z): heavier over the last `terminal_steps`.
    let q = |m: usize| if m + settings.terminal_steps > horizon { settings.terminal_weight } else { 1.0 };
    // Backward (anti-causal): V_m(w) = w' S_m w - 2 s_m' w + const; feedback K_m, and the
    // feed-forward g_m = B' s_{m+1} / (B' S_{m+1} B + r).
    let mut gain = vec![(Vector2::zeros(), 0.0); horizon];
    let mut big_s = c_c * q(horizon);
    let mut small_s = Vector2::new(z[horizon] * q(horizon), 0.0);
    for m in (0..horizon).rev() {
        let denom = b.dot(&(big_s * b)) + r;
        let k = (a.transpose() * big_s * b) / denom;
        let closed = a - b * k.transpose();
        gain[m] = (k, b.dot(&small_s) / denom);
        small_s = Vector2::new(z[m] * q(m), 0.0) + closed.transpose() * small_s;
        big_s = c_c * q(m) + a.transpose() * big_s * closed;
        // Keep S symmetric against rounding over 45 000 steps.
        big_s = (big_s + big_s.transpose()) * 0.5;
    }
    // Forward (causal): the optimal input from the state it produces.
    let mut w = Vector2::zeros();
    for (m, (k, g)) in gain.iter().enumerate() {
        let v = g - k.dot(&w);
        du[m] = v;
        w = a * w + b * v;
    }
    du
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector};

    fn model() -> ChannelModel {
        ChannelModel::backstepping([2.0, 2.0], 0.01, 3)
    }

    #[test]
    fn the_discrete_model_settles_at_the_continuous_steady_state() {
        let m = ChannelModel::backstepping([2.0, 2.0], 0.001, 0);
        let e = m.forward(&vec![1.0; 20_000]);
        assert!((e[20_000] - 0.2).abs() < 1e-9, "{}", e[20_000]);
        let delayed = ChannelModel::backstepping([2.0, 2.0], 0.001, 5).forward(&[1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        assert_eq!(&delayed[..6], &[0.0; 6], "nothing moves before the delay");
        assert!(delayed[7] > 0.0);
    }

    /// The Riccati solution equals the lifted one, formed and solved densely.
    #[test]
    fn the_causal_anticausal_form_is_the_lifted_solution() {
        let m = model();
        let n = 60;
        let mut g = DMatrix::zeros(n + 1, n);
        for i in 0..n {
            let mut unit = vec![0.0; n];
            unit[i] = 1.0;
            for (j, v) in m.forward(&unit).into_iter().enumerate() {
                g[(j, i)] = v;
            }
        }
        let e: Vec<f64> = (0..=n).map(|j| 0.01 * (j as f64 * 0.2).sin() + 0.002).collect();
        let settings = NormOptimal { weight: 0.1, ..NormOptimal::default() };
        let r = settings.weight * 0.04;
        let lifted =
            (g.transpose() * &g + DMatrix::identity(n, n) * r).lu().solve(&(g.transpose() * DVector::from_vec(e.clone()))).unwrap_or_else(|| DVector::zeros(n));
        let du = increment(&m, &e, &settings);
        let err = du.iter().zip(lifted.iter()).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(err < 1e-8 * lifted.amax(), "largest difference {err}");
        // With the last 7 samples weighted 50 times: the lifted (G' Q G + r I)^-1 G' Q e.
        let weighted = NormOptimal { terminal_weight: 50.0, terminal_steps: 7, ..settings };
        let q = DMatrix::from_diagonal(&DVector::from_fn(n + 1, |j, _| if j + 7 > n { 50.0 } else { 1.0 }));
        let lifted_q = (g.transpose() * &q * &g + DMatrix::identity(n, n) * r)
            .lu()
            .solve(&(g.transpose() * &q * DVector::from_vec(e.clone())))
            .unwrap_or_else(|| DVector::zeros(n));
        let du_q = increment(&m, &e, &weighted);
        let err_q = du_q.iter().zip(lifted_q.iter()).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(err_q < 1e-8 * lifted_q.amax(), "weighted: largest difference {err_q}");
        assert!((du_q[n - 4] - du[n - 4]).abs() > 1e-6 * lifted.amax(), "the terminal weight changes the update");
        // And it lowers the modelled cost from the trial's error.
        let after: Vec<f64> = e.iter().zip(m.forward(&du)).map(|(a, b)| a - b).collect();
        let cost = |x: &[f64]| x.iter().map(|v| v * v).sum::<f64>();
        assert!(cost(&after) + r * cost(&du) < cost(&e));
    }
}
