//! The paper's full scenario (45 s helix, 1 ms, wind) and what the learning must show on it.

// A failed unwrap here is a failed test.
#![allow(clippy::unwrap_used)]

use quadhil_controller::learning::{Scheme, TrialMetrics};
use quadhil_sim::session::Session;

fn max_errors(ms: &[TrialMetrics]) -> Vec<f64> {
    ms.iter().map(TrialMetrics::max_position_error).collect()
}

#[test]
fn fuzzy_pid_ilc_meets_the_targets_and_never_diverges() {
    let fuzzy = max_errors(&Session::paper(Scheme::FuzzyPidIlc).run(50).unwrap());
    eprintln!("fuzzy max position error per iteration: {fuzzy:?}");
    // Iteration 0 is backstepping alone: within a few centimetres.
    assert!(fuzzy[0] < 0.05 && fuzzy[0] > 0.005, "iteration 0: {}", fuzzy[0]);
    assert!(fuzzy[..=3].iter().any(|&e| e < 1e-3), "below 1 mm within 3 iterations: {:?}", &fuzzy[..=3]);
    assert!(fuzzy[..=6].iter().any(|&e| e < 1e-4), "below 0.1 mm within 6 iterations: {:?}", &fuzzy[..=6]);
    // No divergence: once the best so far is reached, never more than twice it.
    let mut best = f64::INFINITY;
    for (k, &e) in fuzzy.iter().enumerate() {
        assert!(e <= 2.0 * best || k == 0, "iteration {k}: {e} > 2 x best {best}");
        best = best.min(e);
    }
    assert!(fuzzy[40..].iter().all(|&e| e < 1e-5), "settles below 10 um: {:?}", &fuzzy[40..]);

    // At least as fast as the fixed-gain PID-ILC with the same base gains.
    let pid = max_errors(&Session::paper(Scheme::PidIlc).run(7).unwrap());
    eprintln!("pid-ilc max position error per iteration: {pid:?}");
    assert_eq!(pid[0], fuzzy[0], "iteration 0 is the same backstepping run");
    for k in 1..7 {
        assert!(fuzzy[k] <= pid[k], "iteration {k}: fuzzy {} > pid {}", fuzzy[k], pid[k]);
    }
    assert!(pid[6] < pid[1], "the fixed-gain PID-ILC learns too");
}

#[test]
fn backstepping_alone_learns_nothing_and_repeats_exactly() {
    let ms = Session::paper(Scheme::Backstepping).run(2).unwrap();
    assert_eq!(ms[0].max_abs, ms[1].max_abs);
    assert_eq!(ms[0].rms, ms[1].rms);
}

/// The mechanism the defaults fix: with the wind, a trial that starts level (as eq 20 is usually
/// read) has an acceleration error at t = 0 that no learned input can remove at once, since only a
/// tilt produces lateral acceleration. The dde term of eq 18 pumps it up trial after trial.
#[test]
fn without_the_learned_initial_trim_the_scheme_diverges() {
    let mut s = Session::paper(Scheme::FuzzyPidIlc);
    s.controller.learning.learned_initial_trim = false;
    let e = max_errors(&s.run(9).unwrap());
    eprintln!("no trim: {e:?}");
    assert!(e[1] < e[0], "the first update still helps: {e:?}");
    assert!(e[8] > 5.0 * e[1], "then the error grows: {e:?}");
}
