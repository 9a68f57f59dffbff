//! The attitude loop's reference must be consistent with the plant's held input: its tracking
//! error has to shrink with the square of the step, not merely with the step.

// A failed unwrap here is a failed test.
#![allow(clippy::unwrap_used)]

use quadhil_controller::inner_loop::InnerLoopConfig;
use quadhil_controller::learning::{LearningConfig, LearningController, Scheme};
use quadhil_controller::trajectory::{ReferenceTable, Trajectory};
use quadhil_sim::{run, DirectPlant, Learner, Timing};
use quadrotor::disturbance::Wind;
use quadrotor::dynamics::Params;

/// Max |e_theta|, |e_phi| of one backstepping trial of the paper's helix (20 s, wind on).
fn attitude_error(step_ns: u64) -> f64 {
    let steps = (20_000_000_000 / step_ns) as usize;
    let learning = LearningConfig { scheme: Scheme::Backstepping, ..Default::default() };
    let mut controller = LearningController::new(InnerLoopConfig::default(), learning, ReferenceTable::sample(&Trajectory::paper(), step_ns, steps as u64));
    let internal_step = step_ns as f64 * 1e-9;
    let mut plant = DirectPlant::new(Params::default(), internal_step, Wind::Paper);
    let timing = Timing { step_ns, steps: steps as u64 };
    let reference = controller.reference.clone();
    let outcome = run(&mut plant, &mut Learner::new(&mut controller, 1, None), timing, Some(&reference), &mut ()).into_result().unwrap();
    let m = &outcome.metrics[0];
    m.max_abs[4].max(m.max_abs[5])
}

#[test]
fn attitude_tracking_error_is_second_order_in_the_step() {
    let coarse = attitude_error(2_000_000);
    let fine = attitude_error(1_000_000);
    let finer = attitude_error(500_000);
    eprintln!("max attitude error at 2, 1, 0.5 ms: {coarse:e} {fine:e} {finer:e}");
    // First order (the instantaneous filter acceleration held over the step) gives ratios of 2
    // and 1.5 mrad at 1 ms; second order gives 4.
    assert!(coarse / fine > 3.5 && fine / finer > 3.5, "ratios {} {}", coarse / fine, fine / finer);
    assert!(fine < 1e-4, "at 1 ms: {fine} rad");
}
