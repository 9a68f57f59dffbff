//! What a campaign shows (sweep.json's `statistics`): per scheme, quantiles of the final error
//! and of the iterations to 1 mm, and the divergence rate with its Wilson 95 % interval.

use serde::Serialize;

/// The quantiles reported, as fractions.
pub const QUANTILES: [f64; 5] = [0.05, 0.25, 0.5, 0.75, 0.95];

/// z of a two-sided 95 % interval.
const Z95: f64 = 1.959_963_984_540_054;

/// A sample's quantiles (linear interpolation between order statistics, numpy's default);
/// None for an empty sample. Non-finite values are not in `values` (the caller counts them).
pub fn quantiles(values: &[f64]) -> Option<[f64; 5]> {
    if values.is_empty() {
        return None;
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    Some(QUANTILES.map(|q| {
        let at = q * (v.len() - 1) as f64;
        let (lo, hi) = (at.floor() as usize, at.ceil() as usize);
        v[lo] + (v[hi] - v[lo]) * (at - lo as f64)
    }))
}

/// The Wilson score interval of `k` successes in `n` trials at 95 %: never outside [0, 1], and
/// honest at 0 of n (where the normal approximation gives [0, 0]).
pub fn wilson(k: usize, n: usize) -> Option<[f64; 2]> {
    if n == 0 || k > n {
        return None;
    }
    let (k, n) = (k as f64, n as f64);
    let p = k / n;
    let z2 = Z95 * Z95;
    let centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
    let half = Z95 * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt() / (1.0 + z2 / n);
    // At 0 (or n) of n the end is exactly 0 (1); rounding would leave 1e-17.
    let lo = if k == 0.0 { 0.0 } else { (centre - half).max(0.0) };
    let hi = if k == n { 1.0 } else { (centre + half).min(1.0) };
    Some([lo, hi])
}

/// One run as the statistics see it.
pub struct Outcome<'a> {
    pub scheme: &'a str,
    /// The run finished its trials (a failed or interrupted run is counted apart).
    pub finished: bool,
    /// The plant's state went non-finite, or the error grew to more than twice its best.
    pub diverged: bool,
    pub final_max_position_error: f64,
    pub iterations_to_1mm: Option<u32>,
}

/// The statistics of one scheme's runs.
#[derive(Serialize, Debug, PartialEq)]
pub struct SchemeStatistics {
    pub scheme: String,
    pub runs: usize,
    /// Runs that did not finish (failed, interrupted, not run): left out of everything below.
    pub unfinished: usize,
    pub diverged: usize,
    pub divergence_rate: Option<f64>,
    /// Wilson 95 % interval of the divergence rate.
    pub divergence_rate_95: Option<[f64; 2]>,
    /// The quantiles' fractions, in the order of the lists below.
    pub quantiles: [f64; 5],
    /// Of the finished runs' final max position error (non-finite ones are the diverged).
    pub final_max_position_error: Option<[f64; 5]>,
    /// Of the iterations to 1 mm of the runs that got there.
    pub iterations_to_1mm: Option<[f64; 5]>,
    /// Finished runs that never got within 1 mm.
    pub never_within_1mm: usize,
}

/// Per scheme, in the order the schemes first appear.
pub fn per_scheme(outcomes: &[Outcome]) -> Vec<SchemeStatistics> {
    let mut schemes: Vec<&str> = Vec::new();
    for o in outcomes {
        if !schemes.contains(&o.scheme) {
            schemes.push(o.scheme);
        }
    }
    schemes
        .into_iter()
        .map(|scheme| {
            let runs: Vec<&Outcome> = outcomes.iter().filter(|o| o.scheme == scheme).collect();
            let finished: Vec<&&Outcome> = runs.iter().filter(|o| o.finished).collect();
            let diverged = finished.iter().filter(|o| o.diverged).count();
            let errors: Vec<f64> = finished.iter().map(|o| o.final_max_position_error).filter(|e| e.is_finite()).collect();
            let to_1mm: Vec<f64> = finished.iter().filter_map(|o| o.iterations_to_1mm.map(f64::from)).collect();
            SchemeStatistics {
                scheme: scheme.to_string(),
                runs: runs.len(),
                unfinished: runs.len() - finished.len(),
                diverged,
                divergence_rate: (!finished.is_empty()).then(|| diverged as f64 / finished.len() as f64),
                divergence_rate_95: wilson(diverged, finished.len()),
                quantiles: QUANTILES,
                final_max_position_error: quantiles(&errors),
                iterations_to_1mm: quantiles(&to_1mm),
                never_within_1mm: finished.len() - to_1mm.len(),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_interpolate_between_order_statistics() {
        assert_eq!(quantiles(&[]), None);
        assert_eq!(quantiles(&[3.0]), Some([3.0; 5]));
        // 1..=5 in any order: numpy.quantile gives 1.2, 2, 3, 4, 4.8.
        let q = quantiles(&[5.0, 1.0, 4.0, 2.0, 3.0]).unwrap_or_default();
        for (a, b) in q.iter().zip([1.2, 2.0, 3.0, 4.0, 4.8]) {
            assert!((a - b).abs() < 1e-12, "{q:?}");
        }
    }

    #[test]
    fn wilson_matches_hand_computed_intervals() {
        // 0 of 20: [0, 0.1611] (z = 1.96), never the normal approximation's [0, 0].
        let [lo, hi] = wilson(0, 20).unwrap_or_default();
        assert!(lo == 0.0 && (hi - 0.16113).abs() < 1e-4, "{lo} {hi}");
        // 5 of 10: symmetric about 0.5, [0.2366, 0.7634].
        let [lo, hi] = wilson(5, 10).unwrap_or_default();
        assert!((lo - 0.23659).abs() < 1e-4 && (hi - 0.76341).abs() < 1e-4, "{lo} {hi}");
        assert_eq!(wilson(20, 20).map(|[_, hi]| hi), Some(1.0));
        assert_eq!(wilson(0, 0), None);
        assert_eq!(wilson(3, 2), None);
    }

    #[test]
    fn schemes_are_counted_apart_and_unfinished_runs_left_out() {
        let o = |scheme, finished, diverged, e: f64, k| Outcome { scheme, finished, diverged, final_max_position_error: e, iterations_to_1mm: k };
        let all = [
            o("pid-ilc", true, false, 1e-8, Some(3)),
            o("pid-ilc", true, true, f64::NAN, None),
            o("fuzzy-pid-ilc", true, false, 2e-8, Some(2)),
            o("pid-ilc", false, false, f64::NAN, None),
        ];
        let s = per_scheme(&all);
        assert_eq!(s.len(), 2);
        assert_eq!((s[0].scheme.as_str(), s[0].runs, s[0].unfinished, s[0].diverged), ("pid-ilc", 3, 1, 1));
        assert_eq!(s[0].divergence_rate, Some(0.5));
        assert_eq!(s[0].final_max_position_error, Some([1e-8; 5]));
        assert_eq!((s[0].iterations_to_1mm, s[0].never_within_1mm), (Some([3.0; 5]), 1));
        assert_eq!((s[1].scheme.as_str(), s[1].diverged, s[1].divergence_rate), ("fuzzy-pid-ilc", 0, Some(0.0)));
    }
}
