//! The fuzzy tuner of Table 2: from the normalised error e and its rate de (each in [-1, 1]) to
//! the gain increments (zeta_m, gamma_m, eta_m), each in [0, 1] before per-channel scaling.
//!
//! Inputs: three sets on [-1, 1], NB (1 at -1 falling to 0 at 0), ZO (triangle -1, 0, 1) and PB
//! (0 at 0 rising to 1 at 1); inputs outside [-1, 1] saturate. Outputs: three triangles on [0, 1],
//! PS (peak 0, foot 0.5), PM (0, 0.5, 1) and PB (foot 0.5, peak 1). Inference is Mamdani:
//! rule strength = min of the two input memberships, aggregation = max, then either the centroid
//! of the aggregated set or the weighted average of the set peaks (0, 0.5, 1).

use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Input {
    Nb,
    Zo,
    Pb,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Output {
    Ps,
    Pm,
    Pb,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Defuzzification {
    /// The exact centroid of the aggregated set, in closed form (the set is piecewise linear).
    #[default]
    Centroid,
    /// The strengths' weighted average of the set peaks.
    WeightedAverage,
}

/// Which fuzzy law tunes the learning gains.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum FuzzyLaw {
    /// The paper's Table 2: per sample, from the normalised error and its rate.
    #[default]
    #[serde(rename = "table-2")]
    #[value(name = "table-2")]
    Table2,
    /// Ours: per trial and channel, the rate falls as the error nears the noise floor
    /// ([`noise_floor`], [`noise_floor_scale`]).
    NoiseFloor,
}

/// The noise in a trial's error samples `e`, from their second differences: white noise of
/// deviation s gives second differences of variance 6 s^2, while a smooth error's are of order
/// its acceleration times h^2 (nanometres at 1 ms). What learning cannot remove, seen by the law.
pub fn noise_floor(e: &[f64]) -> f64 {
    if e.len() < 3 {
        return 0.0;
    }
    let sum: f64 = e.windows(3).map(|w| (w[2] - 2.0 * w[1] + w[0]).powi(2)).sum();
    (sum / (6.0 * (e.len() - 2) as f64)).sqrt()
}

/// The noise-floor law's scale of the rate, in [0, 1] (the output sets' range). One input, the
/// trial's RMS error over its noise floor on a log scale: x = 2 log10(rms / floor) / input_scale
/// minus 1 (x = -1: the error is all noise; x = 1: ten times the noise). Rules NB -> PS,
/// ZO -> PM, PB -> PB. Near the floor another update mostly feeds the sensors' noise back into
/// the input; far from it the full rate removes the error fastest. A floor of 0 (exact sensors)
/// or a non-finite error is PB.
pub fn noise_floor_scale(sets: &FuzzySets, rms: f64, floor: f64, method: Defuzzification) -> f64 {
    if floor.is_nan() || floor <= 0.0 || !rms.is_finite() {
        return sets.output_peaks[2];
    }
    let x = (2.0 * (rms / floor).max(1e-300).log10() / sets.input_scale - 1.0).clamp(-1.0, 1.0);
    let strength = [input_membership(Input::Nb, x), input_membership(Input::Zo, x), input_membership(Input::Pb, x)];
    match method {
        Defuzzification::WeightedAverage => {
            let total: f64 = strength.iter().sum();
            let weighted: f64 = strength.iter().zip(sets.output_peaks).map(|(s, p)| s * p).sum();
            if total > 0.0 {
                weighted / total
            } else {
                0.0
            }
        }
        Defuzzification::Centroid => exact_centroid(sets, &strength),
    }
}

/// The tunable shape of the sets.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FuzzySets {
    /// e and de are divided by `input_scale` times their largest magnitude over the trial before
    /// they enter NB/ZO/PB: above 1, more of the trial counts as ZO.
    pub input_scale: f64,
    /// Peaks of PS, PM, PB on [0, 1]; each triangle's feet are its neighbours' peaks.
    pub output_peaks: [f64; 3],
}

impl Default for FuzzySets {
    fn default() -> Self {
        FuzzySets { input_scale: 1.0, output_peaks: [0.0, 0.5, 1.0] }
    }
}

impl FuzzySets {
    pub fn check(&self) -> Result<(), String> {
        let [a, b, c] = self.output_peaks;
        if !(self.input_scale.is_finite() && self.input_scale > 0.0) {
            return Err(format!("input_scale must be finite and > 0, got {}", self.input_scale));
        }
        if !(0.0 <= a && a < b && b < c && c <= 1.0) {
            return Err(format!("output_peaks must rise strictly within [0, 1], got {:?}", self.output_peaks));
        }
        Ok(())
    }
}

use Output::{Pb as B, Pm as M, Ps as S};

/// Table 2: RULES[de][e] = (zeta_m, gamma_m, eta_m), index 0 = NB, 1 = ZO, 2 = PB.
/// The paper labels the rows "e_theta"; they are the error rate (the only other input).
pub const RULES: [[(Output, Output, Output); 3]; 3] = [[(B, S, M), (B, S, S), (B, S, S)], [(M, M, B), (S, B, M), (M, M, B)], [(B, S, S), (B, S, S), (B, S, M)]];

pub fn input_membership(set: Input, x: f64) -> f64 {
    let x = x.clamp(-1.0, 1.0);
    match set {
        Input::Nb => (-x).max(0.0),
        Input::Zo => 1.0 - x.abs(),
        Input::Pb => x.max(0.0),
    }
}

pub fn output_membership(set: Output, y: f64) -> f64 {
    output_membership_with(&FuzzySets::default(), set, y)
}

fn output_membership_with(sets: &FuzzySets, set: Output, y: f64) -> f64 {
    let [p0, p1, p2] = sets.output_peaks;
    let tri = |a: f64, b: f64, c: f64| {
        if y <= a || y >= c {
            0.0
        } else if y <= b {
            (y - a) / (b - a)
        } else {
            (c - y) / (c - b)
        }
    };
    match set {
        Output::Ps => tri(2.0 * p0 - p1, p0, p1),
        Output::Pm => tri(p0, p1, p2),
        Output::Pb => tri(p1, p2, 2.0 * p2 - p1),
    }
}

/// The aggregated output set at `y`: the largest of the three output triangles, each clipped at
/// its rule strength. (Only the tests sample it, for the fine numeric centroid the closed form is
/// checked against.)
#[cfg(test)]
fn aggregated(sets: &FuzzySets, strength: &[f64; 3], y: f64) -> f64 {
    [Output::Ps, Output::Pm, Output::Pb].iter().map(|&o| output_membership_with(sets, o, y).min(strength[o as usize])).fold(0.0, f64::max)
}

/// The centroid of the aggregated set over [0, 1], exactly, without sampling or sorting. With
/// peaks p0 < p1 < p2, each of [p0, p1] and [p1, p2] holds the rising side of one triangle and
/// the falling side of the other; in t = (y - start) / length the set there is
/// max(min(t, s_rise), min(1 - t, s_fall)) = min(t, s_rise) + min(1 - t, s_fall) - min(t, 1 - t, c)
/// with c = min(s_rise, s_fall), and each term's area and first moment have a closed form. The
/// outer pieces hold one side each, cut at 0 and 1. About 60 flops for the whole set.
///
/// [`Shape`] holds what depends on the sets alone, and computes the three outputs' centroids side
/// by side (a lane each): every lane does exactly the scalar operations in the same order, so the
/// results are those of one output at a time bit for bit, without a data-dependent branch (the
/// clips are selects), which is what made the inference costly: one fuzzy update of a 45 s trial
/// is 270 000 inferences.
#[derive(Clone, Copy, Debug)]
struct Shape {
    peaks: [f64; 3],
    /// p1 - p0 and p2 - p1.
    left: f64,
    right: f64,
    /// Where PS's rising side starts (2 p0 - p1) and where 0 and 1 cut the outer pieces, in t.
    from: f64,
    cut_low: f64,
    cut_high: f64,
}

/// One value per output (zeta, gamma, eta), and a fourth lane that keeps the vectors whole.
type Lanes = [f64; 4];

impl Shape {
    fn new(sets: &FuzzySets) -> Shape {
        let [p0, p1, p2] = sets.output_peaks;
        let (left, right) = (p1 - p0, p2 - p1);
        let from = p0 - left;
        Shape { peaks: sets.output_peaks, left, right, from, cut_low: ((0.0 - from) / left).clamp(0.0, 1.0), cut_high: ((1.0 - p2) / right).clamp(0.0, 1.0) }
    }

    /// The centroids of the sets whose strengths are `strength[set]` (PS, PM, PB), a lane per output.
    fn centroids(&self, strength: &[Lanes; 3]) -> Lanes {
        let [p0, p1, p2] = self.peaks;
        let [s0, s1, s2] = strength;
        let (mut area, mut moment) = ([0.0; 4], [0.0; 4]);
        // Adds a piece's (area, moment) in t over [start, start + length].
        let mut add = |start: f64, length: f64, (a, m): (Lanes, Lanes)| {
            for i in 0..4 {
                area[i] += length * a[i];
                moment[i] += length * (start * a[i] + length * m[i]);
            }
        };
        // PS rising from 2 p0 - p1 to its peak p0, cut at 0.
        add(self.from, self.left, ramp(self.cut_low, 1.0, s0));
        for (start, length, rise, fall) in [(p0, self.left, s1, s0), (p1, self.right, s2, s1)] {
            let (ra, rm) = ramp(0.0, 1.0, rise);
            let (fa, fm) = falling(0.0, 1.0, fall);
            let (ta, tm) = tent(&std::array::from_fn(|i| rise[i].min(fall[i])));
            add(start, length, (std::array::from_fn(|i| ra[i] + fa[i] - ta[i]), std::array::from_fn(|i| rm[i] + fm[i] - tm[i])));
        }
        // PB falling from its peak p2 to 2 p2 - p1, cut at 1.
        add(p2, self.right, falling(0.0, self.cut_high, s2));
        std::array::from_fn(|i| if area[i] > 0.0 { moment[i] / area[i] } else { 0.0 })
    }
}

/// `s` clipped to [lo, hi] as `f64::clamp` does it (NaN stays NaN), written as selects.
fn clip(s: f64, lo: f64, hi: f64) -> f64 {
    let s = if s < lo { lo } else { s };
    if s > hi {
        hi
    } else {
        s
    }
}

/// (area, first moment) of min(t, s) over [ta, tb] within [0, 1], per lane.
fn ramp(ta: f64, tb: f64, s: &Lanes) -> (Lanes, Lanes) {
    let (mut area, mut moment) = ([0.0; 4], [0.0; 4]);
    for i in 0..4 {
        let m = clip(s[i], ta, tb);
        area[i] = (m * m - ta * ta) / 2.0 + s[i] * (tb - m);
        moment[i] = (m * m * m - ta * ta * ta) / 3.0 + s[i] * (tb * tb - m * m) / 2.0;
    }
    (area, moment)
}

/// (area, first moment) of min(1 - t, s) over [ta, tb]: the ramp mirrored (u = 1 - t).
fn falling(ta: f64, tb: f64, s: &Lanes) -> (Lanes, Lanes) {
    let (a, m) = ramp(1.0 - tb, 1.0 - ta, s);
    (a, std::array::from_fn(|i| a[i] - m[i]))
}

/// (area, first moment) of min(t, 1 - t, c) over [0, 1]: a tent cut at c, symmetric about 1/2.
fn tent(c: &Lanes) -> (Lanes, Lanes) {
    let a: Lanes = std::array::from_fn(|i| if c[i] < 0.5 { c[i] - c[i] * c[i] } else { 0.25 });
    (a, std::array::from_fn(|i| a[i] / 2.0))
}

/// The centroid of one aggregated set (strengths of PS, PM, PB).
fn exact_centroid(sets: &FuzzySets, strength: &[f64; 3]) -> f64 {
    Shape::new(sets).centroids(&strength.map(|s| [s, 0.0, 0.0, 0.0]))[0]
}

/// (zeta_m, gamma_m, eta_m) in [0, 1] for normalised error `e` and error rate `de`, default sets.
pub fn infer(e: f64, de: f64, method: Defuzzification) -> [f64; 3] {
    infer_with(&FuzzySets::default(), e, de, method)
}

/// As `infer`, with the given sets (`e` and `de` already divided by their trial maxima).
pub fn infer_with(sets: &FuzzySets, e: f64, de: f64, method: Defuzzification) -> [f64; 3] {
    Tuner::new(sets, method).infer(e, de)
}

/// The fuzzy tuner of one set of sets and one defuzzification, prepared once for the many
/// inferences of an update.
#[derive(Clone, Copy, Debug)]
pub struct Tuner {
    sets: FuzzySets,
    method: Defuzzification,
    shape: Shape,
}

impl Tuner {
    pub fn new(sets: &FuzzySets, method: Defuzzification) -> Tuner {
        Tuner { sets: *sets, method, shape: Shape::new(sets) }
    }

    /// (zeta_m, gamma_m, eta_m) in [0, 1] for `e` and `de` divided by their trial maxima.
    pub fn infer(&self, e: f64, de: f64) -> [f64; 3] {
        let (e, de) = (e / self.sets.input_scale, de / self.sets.input_scale);
        let memberships = |x: f64| [Input::Nb, Input::Zo, Input::Pb].map(|set| input_membership(set, x));
        let (of_e, of_de) = (memberships(e), memberships(de));
        // strength[set][output] = max over the rules firing that set for that output.
        let mut strength = [[0.0f64; 4]; 3];
        for (i, rules) in RULES.iter().enumerate() {
            for (j, &(z, g, n)) in rules.iter().enumerate() {
                let w = of_de[i].min(of_e[j]);
                for (k, out) in [z, g, n].into_iter().enumerate() {
                    let slot = &mut strength[out as usize][k];
                    *slot = slot.max(w);
                }
            }
        }
        match self.method {
            Defuzzification::Centroid => {
                let c = self.shape.centroids(&strength);
                [c[0], c[1], c[2]]
            }
            Defuzzification::WeightedAverage => std::array::from_fn(|k| {
                let total: f64 = strength.iter().map(|s| s[k]).sum();
                let weighted: f64 = strength.iter().zip(self.sets.output_peaks).map(|(s, p)| s[k] * p).sum();
                if total > 0.0 {
                    weighted / total
                } else {
                    0.0
                }
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The centroid by a trapezoid sum over 2e6 intervals: exact on the linear pieces, off by
    /// O(h^2) at each kink, about 1e-12 here.
    fn fine_centroid(sets: &FuzzySets, strength: &[f64; 3]) -> f64 {
        let n = 2_000_000;
        let (mut num, mut den) = (0.0, 0.0);
        for i in 0..=n {
            let y = i as f64 / n as f64;
            let w = if i == 0 || i == n { 0.5 } else { 1.0 };
            let mu = aggregated(sets, strength, y);
            num += w * mu * y;
            den += w * mu;
        }
        num / den
    }

    #[test]
    fn the_closed_form_centroid_is_the_centroid() {
        let sets = [FuzzySets::default(), FuzzySets { input_scale: 1.0, output_peaks: [0.1, 0.45, 0.8] }];
        let mut strengths = vec![[1.0, 0.0, 0.0], [0.3, 0.7, 0.2], [0.5, 0.5, 0.5], [0.0, 0.25, 1.0], [0.9, 0.1, 0.6], [0.01, 0.0, 0.02], [1.0; 3]];
        // And pseudo-random ones (a fixed LCG: every clip order and both sides of 1/2).
        let mut x: u64 = 14;
        let mut next = || {
            x = x.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (x >> 11) as f64 / (1u64 << 53) as f64
        };
        strengths.extend((0..12).map(|_| [next(), next(), next()]));
        for sets in &sets {
            for s in &strengths {
                let exact = exact_centroid(sets, s);
                let fine = fine_centroid(sets, s);
                assert!((exact - fine).abs() < 1e-9, "{s:?} {sets:?}: {exact} vs {fine}");
            }
        }
        assert_eq!(exact_centroid(&FuzzySets::default(), &[0.0; 3]), 0.0);
    }

    /// One output at a time in scalar code, the inference as it was before the lanes: the lanes
    /// must give its results bit for bit (the trace digests of every run depend on them).
    fn scalar_infer(sets: &FuzzySets, e: f64, de: f64, method: Defuzzification) -> [f64; 3] {
        fn ramp(ta: f64, tb: f64, s: f64) -> (f64, f64) {
            let m = s.clamp(ta, tb);
            ((m * m - ta * ta) / 2.0 + s * (tb - m), (m * m * m - ta * ta * ta) / 3.0 + s * (tb * tb - m * m) / 2.0)
        }
        fn falling(ta: f64, tb: f64, s: f64) -> (f64, f64) {
            let (a, m) = ramp(1.0 - tb, 1.0 - ta, s);
            (a, a - m)
        }
        let centroid = |[s0, s1, s2]: [f64; 3]| {
            let [p0, p1, p2] = sets.output_peaks;
            let (mut area, mut moment) = (0.0, 0.0);
            let mut add = |start: f64, length: f64, (a, m): (f64, f64)| {
                area += length * a;
                moment += length * (start * a + length * m);
            };
            let (left, right) = (p1 - p0, p2 - p1);
            let from = p0 - left;
            add(from, left, ramp(((0.0 - from) / left).clamp(0.0, 1.0), 1.0, s0));
            for (start, length, rise, fall) in [(p0, left, s1, s0), (p1, right, s2, s1)] {
                let (ra, rm) = ramp(0.0, 1.0, rise);
                let (fa, fm) = falling(0.0, 1.0, fall);
                let c = rise.min(fall);
                let ta = if c < 0.5 { c - c * c } else { 0.25 };
                add(start, length, (ra + fa - ta, rm + fm - ta / 2.0));
            }
            add(p2, right, falling(0.0, ((1.0 - p2) / right).clamp(0.0, 1.0), s2));
            if area > 0.0 {
                moment / area
            } else {
                0.0
            }
        };
        let (e, de) = (e / sets.input_scale, de / sets.input_scale);
        let sets_in = [Input::Nb, Input::Zo, Input::Pb];
        let mut strength = [[0.0f64; 3]; 3];
        for (i, &de_set) in sets_in.iter().enumerate() {
            for (j, &e_set) in sets_in.iter().enumerate() {
                let w = input_membership(de_set, de).min(input_membership(e_set, e));
                let (z, g, n) = RULES[i][j];
                for (k, out) in [z, g, n].into_iter().enumerate() {
                    strength[k][out as usize] = strength[k][out as usize].max(w);
                }
            }
        }
        strength.map(|s| match method {
            Defuzzification::Centroid => centroid(s),
            Defuzzification::WeightedAverage => {
                let total: f64 = s.iter().sum();
                let weighted: f64 = s.iter().zip(sets.output_peaks).map(|(s, p)| s * p).sum();
                if total > 0.0 {
                    weighted / total
                } else {
                    0.0
                }
            }
        })
    }

    #[test]
    fn the_lanes_are_the_scalar_inference_bit_for_bit() {
        let sets = [
            FuzzySets::default(),
            FuzzySets { input_scale: 1.7, output_peaks: [0.1, 0.4, 0.9] },
            FuzzySets { input_scale: 0.6, output_peaks: [0.0, 0.3, 0.8] },
        ];
        let mut x: u64 = 7;
        let mut next = || {
            x = x.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (x >> 11) as f64 / (1u64 << 53) as f64 * 3.0 - 1.5
        };
        // The edges and kinks of the sets, beyond them, signed zeros, NaN; then random points.
        let special = [-2.0, -1.0, -0.5, -0.0, 0.0, 1e-300, 0.25, 0.5, 1.0, 3.0, f64::NAN, f64::INFINITY];
        let mut points: Vec<(f64, f64)> = special.iter().flat_map(|&e| special.iter().map(move |&de| (e, de))).collect();
        points.extend((0..20_000).map(|_| (next(), next())));
        for sets in &sets {
            for method in [Defuzzification::Centroid, Defuzzification::WeightedAverage] {
                let tuner = Tuner::new(sets, method);
                for &(e, de) in &points {
                    let (fast, slow) = (tuner.infer(e, de), scalar_infer(sets, e, de, method));
                    assert_eq!(fast.map(f64::to_bits), slow.map(f64::to_bits), "{sets:?} {method:?} at e {e}, de {de}: {fast:?} vs {slow:?}");
                }
            }
        }
    }

    #[test]
    fn rule_table_is_table_2() {
        // Spot-check every distinct cell against the paper's text.
        assert_eq!(RULES[0][0], (B, S, M)); // de NB, e NB: PB/PS/PM
        assert_eq!(RULES[0][1], (B, S, S)); // de NB, e ZO: PB/PS/PS
        assert_eq!(RULES[1][0], (M, M, B)); // de ZO, e NB: PM/PM/PB
        assert_eq!(RULES[1][1], (S, B, M)); // de ZO, e ZO: PS/PB/PM
        assert_eq!(RULES[1][2], (M, M, B)); // de ZO, e PB: PM/PM/PB
        assert_eq!(RULES[2][2], (B, S, M)); // de PB, e PB: PB/PS/PM
        assert_eq!(RULES[2][0], (B, S, S));
    }

    #[test]
    fn memberships_partition_the_inputs() {
        for i in -20..=20 {
            let x = i as f64 / 10.0;
            let sum: f64 = [Input::Nb, Input::Zo, Input::Pb].iter().map(|&s| input_membership(s, x)).sum();
            assert!((sum - 1.0).abs() < 1e-12, "at {x}");
        }
        assert_eq!(input_membership(Input::Nb, -0.25), 0.25);
        assert_eq!(input_membership(Input::Zo, -0.25), 0.75);
        assert_eq!(output_membership(Output::Pm, 0.75), 0.5);
        assert_eq!(output_membership(Output::Ps, 0.25), 0.5);
    }

    #[test]
    fn inference_at_hand_computed_points() {
        // e = 0, de = 0: only rule (ZO, ZO) fires, fully: zeta PS, gamma PB, eta PM.
        let w = infer(0.0, 0.0, Defuzzification::WeightedAverage);
        assert_eq!(w, [0.0, 1.0, 0.5]);
        let c = infer(0.0, 0.0, Defuzzification::Centroid);
        // Centroid of PS on [0, 1] is 1/6, of PM 1/2, of PB 5/6 (triangles cut at the universe).
        assert!((c[0] - 1.0 / 6.0).abs() < 1e-12, "{c:?}");
        assert!((c[1] - 5.0 / 6.0).abs() < 1e-12, "{c:?}");
        assert!((c[2] - 0.5).abs() < 1e-12, "{c:?}");
        // e = 0.5, de = 0: rules (ZO,ZO) and (ZO,PB) fire at 0.5 each.
        // zeta: PS 0.5, PM 0.5 -> weighted (0*0.5 + 0.5*0.5) / 1 = 0.25.
        // gamma: PB 0.5, PM 0.5 -> 0.75. eta: PM 0.5, PB 0.5 -> 0.75.
        let w = infer(0.5, 0.0, Defuzzification::WeightedAverage);
        assert!((w[0] - 0.25).abs() < 1e-12 && (w[1] - 0.75).abs() < 1e-12 && (w[2] - 0.75).abs() < 1e-12, "{w:?}");
        // e = -1, de = -1: only (NB, NB): PB/PS/PM.
        assert_eq!(infer(-1.0, -1.0, Defuzzification::WeightedAverage), [1.0, 0.0, 0.5]);
        // Saturation beyond the universe.
        assert_eq!(infer(-7.0, -3.0, Defuzzification::WeightedAverage), [1.0, 0.0, 0.5]);
        // Other sets: a wider ZO halves the inputs; moved peaks move the weighted average.
        let sets = FuzzySets { input_scale: 2.0, output_peaks: [0.1, 0.4, 0.9] };
        let w = infer_with(&sets, 1.0, 0.0, Defuzzification::WeightedAverage);
        // e = 0.5 after scaling: as above, zeta (PS 0.5, PM 0.5) -> (0.1 + 0.4) / 2.
        assert!((w[0] - 0.25).abs() < 1e-12 && (w[1] - 0.65).abs() < 1e-12, "{w:?}");
        assert!(sets.check().is_ok());
        assert!(FuzzySets { output_peaks: [0.5, 0.4, 0.9], ..sets }.check().is_err());
    }

    #[test]
    fn the_noise_floor_is_the_white_noise_and_not_the_smooth_error() {
        // A smooth error of 1 cm (a 45 s helix's sort) and white noise of 1 mm from a fixed LCG.
        let mut state = 12345u64;
        let mut uniform = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((state >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        let n = 45_001;
        let smooth: Vec<f64> = (0..n).map(|k| 1e-2 * (k as f64 * 1e-3 * 0.5).sin()).collect();
        // Uniform on [-a, a] has deviation a / sqrt(3): a = sqrt(3) mm.
        let noisy: Vec<f64> = smooth.iter().map(|v| v + 3f64.sqrt() * 1e-3 * (2.0 * uniform() - 1.0)).collect();
        let floor = noise_floor(&noisy);
        assert!((floor - 1e-3).abs() < 0.03e-3, "{floor}");
        assert!(noise_floor(&smooth) < 1e-9, "{}", noise_floor(&smooth));
        assert_eq!(noise_floor(&[1.0, 2.0]), 0.0);
    }

    #[test]
    fn the_noise_floor_law_slows_towards_the_floor() {
        let sets = FuzzySets::default();
        for method in [Defuzzification::Centroid, Defuzzification::WeightedAverage] {
            let at = |ratio: f64| noise_floor_scale(&sets, ratio * 1e-3, 1e-3, method);
            // Exact sensors, or ten times the floor and more: the full rate.
            assert_eq!(noise_floor_scale(&sets, 1e-2, 0.0, method), 1.0);
            assert!((at(10.0) - if method == Defuzzification::Centroid { 5.0 / 6.0 } else { 1.0 }).abs() < 1e-12);
            assert_eq!(at(100.0), at(10.0));
            // At the floor: PS alone (its centroid on [0, 1] is 1/6).
            assert!((at(1.0) - if method == Defuzzification::Centroid { 1.0 / 6.0 } else { 0.0 }).abs() < 1e-12, "{}", at(1.0));
            // In between it rises with the ratio.
            let ladder: Vec<f64> = [1.0, 1.5, 2.0, 3.0, 5.0, 8.0, 10.0].iter().map(|&r| at(r)).collect();
            assert!(ladder.windows(2).all(|w| w[0] < w[1]), "{method:?}: {ladder:?}");
            assert!(at(f64::NAN).is_finite());
        }
    }
}
