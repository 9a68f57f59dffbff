//! A run of a process that flies several at once (`learning::share_cores(true)`: the fuzzy update
//! keeps to the run's own thread) learns exactly what a run alone learns (its odd channels on a
//! second thread). Its own test binary: the setting is the process's.
// Test helpers: a failed unwrap here is a failed test.
#![allow(clippy::unwrap_used)]

use quadhil_controller::learning::share_cores;
use quadhil_scenario::{Overrides, Setup};
use quadhil_sim::Learner;

const PAPER: &str = include_str!("../../scenarios/paper-helix.toml");

fn learn(shared: bool) -> Vec<[u64; 3]> {
    share_cores(shared);
    let text = PAPER.replace("duration = 45.0", "duration = 3.0").replace("iterations = 10", "iterations = 3").replace("epsilon = 1e-5\n", "");
    let setup = Setup::parse(&text, "paper-helix.toml", &Overrides::default()).unwrap();
    let mut controller = setup.controller();
    let mut learner = Learner::new(&mut controller, setup.scenario.learning.iterations, None);
    let outcome = quadhil_sim::run(&mut setup.direct_plant(), &mut learner, setup.timing(), Some(&setup.reference), &mut ());
    outcome.into_result().unwrap().metrics.iter().map(|m| [m.rms[0].to_bits(), m.rms[1].to_bits(), m.rms[2].to_bits()]).collect()
}

#[test]
fn a_run_sharing_the_cores_learns_the_same_bits() {
    let alone = learn(false);
    let shared = learn(true);
    assert_eq!(alone.len(), 3);
    assert_eq!(shared, alone);
    // Learning happened: the later trials differ from the first.
    assert_ne!(alone[0], alone[2]);
}
