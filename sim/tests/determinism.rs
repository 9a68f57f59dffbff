//! Same scenario, same bits: the in-process loop is the reference the transports must match.

// A failed unwrap here is a failed test.
#![allow(clippy::unwrap_used)]

use quadhil_controller::learning::Scheme;
use quadhil_sim::session::Session;

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

#[test]
fn two_runs_give_bit_identical_errors_and_learned_inputs() {
    let run = || {
        let mut s = Session::paper_with(Scheme::FuzzyPidIlc, 3_000);
        let metrics = s.run(3).unwrap();
        let learned: Vec<Vec<u64>> = s.controller.learned().iter().map(|u| bits(u)).collect();
        let errors: Vec<Vec<u64>> = s.controller.errors().iter().map(|e| bits(e)).collect();
        (metrics, learned, errors)
    };
    let (a, b) = (run(), run());
    assert_eq!(a.0, b.0);
    assert_eq!(a.1, b.1);
    assert_eq!(a.2, b.2);
    // And learning did change something between trials.
    assert_ne!(a.0[0].max_abs, a.0[2].max_abs);
}
