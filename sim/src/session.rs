//! A learning controller and the direct plant wired together for quick in-process runs: the
//! paper's scenario for tests, `paper-loop` and the examples (scenario files build theirs with
//! `quadhil_scenario::Setup`).

use crate::plant::DirectPlant;
use crate::run::{self, Learner, RunError, Timing};
use quadhil_controller::inner_loop::InnerLoopConfig;
use quadhil_controller::learning::{LearningConfig, LearningController, Scheme, TrialMetrics};
use quadhil_controller::trajectory::{ReferenceTable, Trajectory};
use quadrotor::disturbance::Wind;
use quadrotor::dynamics::Params;

pub struct Session {
    pub controller: LearningController,
    pub plant: DirectPlant,
    pub timing: Timing,
}

impl Session {
    /// The paper's scenario (section 5): 45 s helix, 1 ms step, the paper's wind, Table 1 vehicle.
    pub fn paper(scheme: Scheme) -> Session {
        Session::paper_with(scheme, 45_000)
    }

    /// The paper's setup over the first `steps` milliseconds (shorter runs for fast tests).
    pub fn paper_with(scheme: Scheme, steps: usize) -> Session {
        let step_ns = 1_000_000;
        let learning = LearningConfig { scheme, ..Default::default() };
        let controller = LearningController::new(InnerLoopConfig::default(), learning, ReferenceTable::sample(&Trajectory::paper(), step_ns, steps as u64));
        let plant = DirectPlant::new(Params::default(), 1e-3, Wind::Paper);
        Session { controller, plant, timing: Timing { step_ns, steps: steps as u64 } }
    }

    /// One more trial; its metrics.
    pub fn trial(&mut self) -> Result<TrialMetrics, RunError> {
        let mut ms = self.run(1)?;
        ms.pop().ok_or_else(|| RunError::other("the trial did not complete"))
    }

    /// `iterations` more trials; their metrics.
    pub fn run(&mut self, iterations: u32) -> Result<Vec<TrialMetrics>, RunError> {
        let target = self.controller.trial() + iterations;
        let reference = self.controller.reference.clone();
        let mut learner = Learner::new(&mut self.controller, target, None);
        Ok(run::run(&mut self.plant, &mut learner, self.timing, Some(&reference), &mut ()).into_result()?.metrics)
    }
}
