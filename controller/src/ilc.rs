//! PID-type iterative learning control, eq 18, applied between trials:
//! u_{k+1}(t) = Q[ u_k(t) + zeta e_k(t + s) + gamma de_k(t + s) + eta dde_k(t + s) ]
//! with an optional anticipation shift s, fuzzy-tuned gains and an optional zero-phase Q-filter.

use crate::fuzzy::{self, Defuzzification, FuzzySets};

/// Gains of one channel: base (zeta0, gamma0, eta0) and the largest fuzzy increments.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChannelLaw {
    pub base: [f64; 3],
    /// (zeta_m, gamma_m, eta_m) at full fuzzy output; zero for the fixed-gain PID-ILC.
    pub fuzzy_max: [f64; 3],
    /// Anticipation in steps: u(t) learns from the error at t + shift.
    pub shift: usize,
}

impl ChannelLaw {
    /// Gains that scale the inverse of the channel's backstepping loop: with eq 15's closed loop
    /// e'' + (k1 + k2) e' + (k1 k2 + 1) e = d - u, the update zeta e + gamma de + eta dde with
    /// (zeta, gamma, eta) = rate * (k1 k2 + 1, k1 + k2, 1) removes `rate` of the error each trial,
    /// and eq 19's condition |1 - CB eta| < 1 holds for 0 < rate < 2 (CB = 1: u is an acceleration).
    pub fn scaled(k: [f64; 2], base_rate: f64, fuzzy_rate: f64, shift: usize) -> ChannelLaw {
        let [k1, k2] = k;
        let unit = [k1 * k2 + 1.0, k1 + k2, 1.0];
        ChannelLaw { base: unit.map(|g| g * base_rate), fuzzy_max: unit.map(|g| g * fuzzy_rate), shift }
    }
}

/// First and second derivatives of samples `e` spaced `h`: central differences inside,
/// one-sided at the ends.
pub fn derivatives(e: &[f64], h: f64) -> (Vec<f64>, Vec<f64>) {
    let n = e.len();
    let mut de = vec![0.0; n];
    let mut dde = vec![0.0; n];
    if n < 3 {
        return (de, dde);
    }
    for j in 1..n - 1 {
        de[j] = (e[j + 1] - e[j - 1]) / (2.0 * h);
        dde[j] = (e[j + 1] - 2.0 * e[j] + e[j - 1]) / (h * h);
    }
    de[0] = (e[1] - e[0]) / h;
    de[n - 1] = (e[n - 1] - e[n - 2]) / h;
    dde[0] = dde[1];
    dde[n - 1] = dde[n - 2];
    (de, dde)
}

/// The error's rate and second rate at the samples of `e`, where they are known better than by
/// differencing `e` (a measured velocity, an estimator's smoothed acceleration).
#[derive(Clone, Copy, Debug, Default)]
pub struct ErrorRates<'a> {
    pub rate: Option<&'a [f64]>,
    /// Used only with `rate`.
    pub second: Option<&'a [f64]>,
}

/// The learning step for one channel: `u` has one value per control step, `e` one more
/// (the error after the last step), `rates` the error's rates at the same samples where they
/// are known: de is differenced from `e` where not, dde from de. Returns u_{k+1} before the
/// Q-filter.
pub fn update(u: &[f64], e: &[f64], rates: ErrorRates, h: f64, law: &ChannelLaw, fuzzy: Option<(Defuzzification, FuzzySets)>) -> Vec<f64> {
    let fits = |r: &&[f64]| r.len() == e.len();
    let (de, dde) = match (rates.rate.filter(fits), rates.second.filter(fits)) {
        (Some(r), Some(a)) => (r.to_vec(), a.to_vec()),
        (Some(r), None) => (r.to_vec(), derivatives(r, h).0),
        (None, _) => derivatives(e, h),
    };
    let peak = |x: &[f64]| x.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let (e_max, de_max) = (peak(e), peak(&de));
    let norm = |x: f64, m: f64| if m > 0.0 { x / m } else { 0.0 };
    let last = e.len().saturating_sub(1);
    let tuner = fuzzy.filter(|_| law.fuzzy_max.iter().any(|&g| g != 0.0)).map(|(method, sets)| fuzzy::Tuner::new(&sets, method));
    u.iter()
        .enumerate()
        .map(|(j, &uj)| {
            // The last `shift` inputs act after the trial's last sample: they learn from it.
            let s = (j + law.shift).min(last);
            let mut gains = law.base;
            if let Some(tuner) = &tuner {
                let inc = tuner.infer(norm(e[s], e_max), norm(de[s], de_max));
                for i in 0..3 {
                    gains[i] += law.fuzzy_max[i] * inc[i];
                }
            }
            uj + gains[0] * e[s] + gains[1] * de[s] + gains[2] * dde[s]
        })
        .collect()
}

/// Zero-phase low-pass: a second-order Butterworth run forward and backward (4th-order
/// magnitude, no phase). The ends are padded by odd reflection about a line fitted to the
/// first (last) samples, so the filter keeps the signal's value and slope at its edges without
/// pinning the edge sample itself: reflecting about the raw end sample would pass its noise
/// straight through (u(0), which sets the next trial's start attitude, took the raw noise).
pub fn zero_phase_lowpass(x: &[f64], cutoff_hz: f64, h: f64) -> Vec<f64> {
    let n = x.len();
    if n < 4 || cutoff_hz <= 0.0 {
        return x.to_vec();
    }
    let k = (std::f64::consts::PI * cutoff_hz * h).tan();
    let sqrt2 = std::f64::consts::SQRT_2;
    let norm = 1.0 / (1.0 + sqrt2 * k + k * k);
    let b0 = k * k * norm;
    let (b1, b2) = (2.0 * b0, b0);
    let a1 = 2.0 * (k * k - 1.0) * norm;
    let a2 = (1.0 - sqrt2 * k + k * k) * norm;
    let pass = |v: &mut Vec<f64>| {
        let (mut x1, mut x2, mut y1, mut y2) = (v[0], v[0], v[0], v[0]);
        for s in v.iter_mut() {
            let x0 = *s;
            let y0 = b0 * x0 + b1 * x1 + b2 * x2 - a1 * y1 - a2 * y2;
            x2 = x1;
            x1 = x0;
            y2 = y1;
            y1 = y0;
            *s = y0;
        }
    };
    let pad = ((3.0 / (cutoff_hz * h)).ceil() as usize).min(n - 1);
    // A quarter period of the cut-off: long enough to average noise down, short enough that what
    // passes the filter is a line over it.
    let window = ((0.25 / (cutoff_hz * h)).ceil() as usize).clamp(2, n);
    let start = edge_value(x[..window].iter().copied());
    let end = edge_value(x[n - window..].iter().rev().copied());
    let mut v = Vec::with_capacity(n + 2 * pad);
    v.extend((1..=pad).rev().map(|i| 2.0 * start - x[i]));
    v.extend_from_slice(x);
    v.extend((1..=pad).map(|i| 2.0 * end - x[n - 1 - i]));
    pass(&mut v);
    v.reverse();
    pass(&mut v);
    v.reverse();
    v[pad..pad + n].to_vec()
}

/// The value at the first sample of the least-squares line through `samples` (evenly spaced).
fn edge_value(samples: impl Iterator<Item = f64>) -> f64 {
    let (mut n, mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (i, y) in samples.enumerate() {
        let t = i as f64;
        n += 1.0;
        sx += t;
        sy += y;
        sxx += t * t;
        sxy += t * y;
    }
    let det = n * sxx - sx * sx;
    if det.abs() < f64::EPSILON {
        return sy / n.max(1.0);
    }
    (sy * sxx - sx * sxy) / det
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derivatives_of_a_parabola_are_exact() {
        let h = 0.01;
        let e: Vec<f64> = (0..50)
            .map(|j| {
                let t = j as f64 * h;
                3.0 * t * t + 2.0 * t
            })
            .collect();
        let (de, dde) = derivatives(&e, h);
        for j in 1..49 {
            let t = j as f64 * h;
            assert!((de[j] - (6.0 * t + 2.0)).abs() < 1e-9);
            assert!((dde[j] - 6.0).abs() < 1e-6);
        }
    }

    #[test]
    fn fixed_gain_update_is_eq_18() {
        let law = ChannelLaw { base: [2.0, 0.5, 0.1], fuzzy_max: [0.0; 3], shift: 0 };
        let h = 0.1;
        let e = [0.0, 1.0, 4.0, 9.0];
        let u = [1.0, 1.0, 1.0];
        let next = update(&u, &e, ErrorRates::default(), h, &law, None);
        // j = 1: e = 1, de = (4 - 0) / 0.2 = 20, dde = (4 - 2 + 0) / 0.01 = 200.
        assert!((next[1] - (1.0 + 2.0 * 1.0 + 0.5 * 20.0 + 0.1 * 200.0)).abs() < 1e-9);
        // A shift of one step uses the error one step later.
        let shifted = update(&u, &e, ErrorRates::default(), h, &ChannelLaw { shift: 1, ..law }, None);
        assert!((shifted[0] - next[1]).abs() < 1e-12);
    }

    #[test]
    fn fuzzy_gains_only_add() {
        let law = ChannelLaw { base: [1.0, 1.0, 0.0], fuzzy_max: [1.0, 1.0, 0.0], shift: 0 };
        let e: Vec<f64> = (0..20).map(|j| (j as f64 * 0.3).sin()).collect();
        let u = vec![0.0; 19];
        let fixed = update(&u, &e, ErrorRates::default(), 0.1, &ChannelLaw { fuzzy_max: [0.0; 3], ..law }, None);
        let tuned = update(&u, &e, ErrorRates::default(), 0.1, &law, Some((Defuzzification::Centroid, FuzzySets::default())));
        // Where e and de share a sign every term grows, so the step can only get bigger.
        let (de, _) = derivatives(&e, 0.1);
        for j in 0..19 {
            if e[j] * de[j] > 0.0 {
                assert!(tuned[j].abs() >= fixed[j].abs() - 1e-12, "at {j}");
            }
        }
        assert!(tuned.iter().zip(&fixed).any(|(t, f)| (t - f).abs() > 1e-6));
    }

    #[test]
    fn lowpass_keeps_slow_signals_and_removes_fast_ones() {
        let h = 1e-3;
        let slow: Vec<f64> = (0..5000).map(|j| (0.5 * j as f64 * h).sin() + 0.3 * j as f64 * h).collect();
        let fast: Vec<f64> = (0..5000).map(|j| (2.0 * std::f64::consts::PI * 100.0 * j as f64 * h).sin()).collect();
        let ys = zero_phase_lowpass(&slow, 5.0, h);
        let yf = zero_phase_lowpass(&fast, 5.0, h);
        let err = |r: std::ops::Range<usize>| r.map(|j| (slow[j] - ys[j]).abs()).fold(0.0, f64::max);
        // Inside: only the (w / wc)^4 attenuation, ~1e-7. At the edges the odd reflection keeps
        // value and slope, so only the curvature leaks.
        assert!(err(500..4500) < 1e-6, "slow signal changed by {}", err(500..4500));
        assert!(err(0..5000) < 1e-4, "slow signal changed at the edges by {}", err(0..5000));
        assert!(yf[500..4500].iter().all(|v| v.abs() < 1e-3));
    }

    #[test]
    fn lowpass_filters_the_edge_samples_too() {
        // A line plus 1e-3 of alternating noise: reflecting about the raw end sample passed all
        // of it to the end; about the fitted line, less than a fifth is left there, and none in
        // the middle.
        let h = 1e-3;
        let x: Vec<f64> = (0..3000).map(|j| 0.2 + 0.5 * j as f64 * h + if j % 2 == 0 { 1e-3 } else { -1e-3 }).collect();
        let y = zero_phase_lowpass(&x, 20.0, h);
        let line = |j: usize| 0.2 + 0.5 * j as f64 * h;
        for j in [0, 1, 2, 2997, 2998, 2999] {
            assert!((y[j] - line(j)).abs() < 2e-4, "sample {j}: {} vs {}", y[j], line(j));
        }
        assert!((y[1500] - line(1500)).abs() < 1e-6);
    }
}
