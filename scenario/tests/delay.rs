//! The actuator delay a controller is not told of, estimated from each trial on the real plant
//! model: the reported rotor speeds against the commands sent.
// Test helpers: a failed unwrap here is a failed test.
#![allow(clippy::unwrap_used)]

use quadhil_scenario::{Overrides, Setup};
use quadhil_sim::Learner;

const PAPER: &str = include_str!("../../scenarios/paper-helix.toml");

/// The estimates after each of 3 trials of 3 s, and the trials' RMS bits.
fn fly(actuator: usize, sensor_told: usize, used: bool) -> (Vec<Option<usize>>, Vec<u64>) {
    let mut text = PAPER.replace("duration = 45.0", "duration = 3.0").replace("iterations = 10", "iterations = 3").replace("epsilon = 1e-5\n", "");
    text = text.replace("scheme = \"fuzzy-pid-ilc\"", &format!("scheme = \"pid-ilc\"\nestimate_actuator_delay = {used}\nsensor_delay_steps = {sensor_told}"));
    text = text.replace("[transport]", &format!("[actuator]\ndelay_steps = {actuator}\n\n[sensor]\ndelay_steps = {sensor_told}\n\n[transport]"));
    let setup = Setup::parse(&text, "delay.toml", &Overrides::default()).unwrap();
    let mut controller = setup.controller();
    let metrics = {
        let mut learner = Learner::new(&mut controller, setup.scenario.learning.iterations, None);
        quadhil_sim::run(&mut setup.direct_plant(), &mut learner, setup.timing(), Some(&setup.reference), &mut ()).into_result().unwrap().metrics
    };
    (controller.actuator_delays().to_vec(), metrics.iter().map(|m| m.rms[2].to_bits()).collect())
}

#[test]
fn every_trial_shows_the_actuator_delay_the_controller_is_not_told_of() {
    for d in 0..=3 {
        assert_eq!(fly(d, 0, false).0, vec![Some(d); 3], "actuator delay {d}");
    }
    // Seen through a sensor delay the controller is told of, the actuator's part is found.
    assert_eq!(fly(1, 2, false).0, vec![Some(1); 3]);
}

#[test]
fn the_estimate_in_the_shift_changes_nothing_without_a_delay_and_something_with_one() {
    assert_eq!(fly(0, 0, true).1, fly(0, 0, false).1, "no delay: the same bits");
    let (with, without) = (fly(3, 0, true).1, fly(3, 0, false).1);
    assert_eq!(with[0], without[0], "the first trial flies before any estimate");
    assert_ne!(with[2], without[2], "the z channel's shift moved by the estimate");
}
