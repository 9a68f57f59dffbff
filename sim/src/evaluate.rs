//! The bench's judgement of a trial: the true error, reference minus what the plant really did,
//! per channel. It sees the plant's truth, which no controller does; a controller learns from
//! its own (measured) errors.

use crate::run::Timing;
use quadhil_controller::learning::TrialMetrics;
use quadhil_controller::trajectory::ReferenceTable;
use quadrotor::outputs::PlantOutputs;

pub struct Evaluator {
    reference: ReferenceTable,
    timing: Timing,
    /// True errors per channel (x, y, z, psi, theta, phi), one per step plus the final sample.
    errors: [Vec<f64>; 6],
}

/// (index, |value|) of the largest magnitude; the first NaN wins (f64::max would skip it), so a
/// non-finite error is never reported as a small one.
fn peak(e: &[f64]) -> (usize, f64) {
    e.iter().enumerate().fold((0, 0.0f64), |(i, m), (j, v)| {
        if m.is_nan() {
            (i, m)
        } else if v.is_nan() || v.abs() > m {
            (j, v.abs())
        } else {
            (i, m)
        }
    })
}

/// The run's verdict from its judged trials so far, were it to end after the last of them
/// (summary.json's, and the plant's TrialEnd): converged once a trial's max position error is
/// within `epsilon` (eq 21), diverging if the last one's is more than twice the best one's,
/// else not converged.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SoFar {
    Converged = 0,
    NotConverged = 1,
    Diverging = 2,
}

impl SoFar {
    /// Its code on the wire (docs/PROTOCOL.md, TrialEnd).
    pub fn from_code(code: u8) -> Option<SoFar> {
        [SoFar::Converged, SoFar::NotConverged, SoFar::Diverging].into_iter().find(|s| *s as u8 == code)
    }
}

pub fn so_far(metrics: &[TrialMetrics], epsilon: Option<f64>) -> SoFar {
    let errs: Vec<f64> = metrics.iter().map(TrialMetrics::max_position_error).collect();
    let best = errs.iter().copied().fold(f64::INFINITY, f64::min);
    let last = errs.last().copied().unwrap_or(f64::NAN);
    if epsilon.is_some_and(|eps| errs.iter().any(|e| *e <= eps)) {
        SoFar::Converged
    } else if last > 2.0 * best {
        SoFar::Diverging
    } else {
        SoFar::NotConverged
    }
}

impl Evaluator {
    pub fn new(reference: &ReferenceTable, timing: Timing) -> Evaluator {
        let n = timing.steps as usize + 1;
        Evaluator { reference: reference.clone(), timing, errors: std::array::from_fn(|_| Vec::with_capacity(n)) }
    }

    pub fn begin_trial(&mut self) {
        self.errors.iter_mut().for_each(Vec::clear);
    }

    /// The errors at `step`: position and yaw against the reference trajectory; roll and pitch
    /// against `attitude_reference` (phi, theta), the attitude the controller's inner loop
    /// tracks, NaN-free zero when the controller does not say (a remote or foreign one).
    pub fn record(&mut self, step: u64, truth: &PlantOutputs, attitude_reference: Option<[f64; 2]>) {
        let r = self.reference.at(step as usize);
        let [phi_ref, theta_ref] = attitude_reference.unwrap_or([truth.attitude[0], truth.attitude[1]]);
        let e = [
            r.position[0] - truth.position[0],
            r.position[1] - truth.position[1],
            r.position[2] - truth.position[2],
            r.yaw[0] - truth.attitude[2],
            theta_ref - truth.attitude[1],
            phi_ref - truth.attitude[0],
        ];
        for (c, v) in e.into_iter().enumerate() {
            self.errors[c].push(v);
        }
    }

    /// Max |e| (NaN if any is), when it happened, and RMS e per channel.
    pub fn metrics(&self, trial: u32) -> TrialMetrics {
        let max_abs = std::array::from_fn(|c| peak(&self.errors[c]).1);
        let max_at = std::array::from_fn(|c| self.timing.time(peak(&self.errors[c]).0 as u64));
        let rms = std::array::from_fn(|c| {
            let e = &self.errors[c];
            (e.iter().map(|v| v * v).sum::<f64>() / e.len().max(1) as f64).sqrt()
        });
        TrialMetrics { trial, max_abs, max_at, rms }
    }

    /// The true errors of the trial so far (x, y, z, psi, theta, phi).
    pub fn errors(&self) -> &[Vec<f64>; 6] {
        &self.errors
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_nan_is_never_a_small_peak() {
        assert_eq!(peak(&[0.1, -0.3, 0.2]), (1, 0.3));
        assert!(peak(&[0.1, f64::NAN, 5.0]).1.is_nan());
        assert_eq!(peak(&[f64::INFINITY, 1.0]).1, f64::INFINITY);
    }
}
