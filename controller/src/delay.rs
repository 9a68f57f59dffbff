//! The loop's delay from a trial's own data, for a controller that is not told it: the rotor
//! speeds the plant reports (real ESCs report them) against the commands sent. With the motor
//! lag of the paper's model (none), the reported speed is the clipped command some steps back;
//! the delay that explains the trial best is the one whose shifted commands are closest to what
//! was reported (the least squares of the cross-correlation).

/// The longest loop delay looked for [steps].
pub const MAX_DELAY: usize = 20;

/// The lag L (0..=MAX_DELAY) with `reported[k]` closest to `commanded[k - L]` over the trial
/// (before the first command: the first command, where the start trim put the rotors). None
/// when it cannot be told: too short a trial, a value not finite, or commands that never
/// changed enough for two lags to differ.
pub fn loop_lag(commanded: &[[f64; 4]], reported: &[[f64; 4]]) -> Option<usize> {
    let n = commanded.len().min(reported.len());
    let first = *commanded.first()?;
    if n <= 2 * MAX_DELAY || commanded[..n].iter().chain(&reported[..n]).flatten().any(|v| !v.is_finite()) {
        return None;
    }
    let misfit: Vec<f64> = (0..=MAX_DELAY)
        .map(|lag| {
            (0..n)
                .map(|k| {
                    let then = if k >= lag { commanded[k - lag] } else { first };
                    (0..4).map(|i| (reported[k][i] - then[i]).powi(2)).sum::<f64>()
                })
                .sum()
        })
        .collect();
    let (best, low) = misfit.iter().copied().enumerate().min_by(|a, b| a.1.total_cmp(&b.1))?;
    let next = misfit.iter().enumerate().filter(|(k, _)| *k != best).map(|(_, v)| *v).fold(f64::INFINITY, f64::min);
    // A lag that explains the trial no better than its neighbours is no estimate.
    (next > 2.0 * low && next - low > 1e-9 * n as f64).then_some(best)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn commands(n: usize) -> Vec<[f64; 4]> {
        (0..n).map(|k| [400.0 + (k as f64 * 0.01).sin() * 30.0, 401.0, 402.0 + (k as f64 * 0.003).cos(), 403.0]).collect()
    }

    #[test]
    fn the_lag_of_shifted_commands_is_found() {
        let c = commands(2000);
        for lag in [0, 1, 3, 7, MAX_DELAY] {
            let reported: Vec<[f64; 4]> = (0..c.len()).map(|k| if k >= lag { c[k - lag] } else { c[0] }).collect();
            assert_eq!(loop_lag(&c, &reported), Some(lag));
        }
    }

    #[test]
    fn what_cannot_tell_a_lag_gives_none() {
        let flat = vec![[400.0; 4]; 2000];
        assert_eq!(loop_lag(&flat, &flat), None, "commands that never change");
        let c = commands(2000);
        let mut broken = c.clone();
        broken[10][2] = f64::NAN;
        assert_eq!(loop_lag(&c, &broken), None);
        assert_eq!(loop_lag(&c[..30], &c[..30]), None, "too short");
        assert_eq!(loop_lag(&[], &[]), None);
    }
}
