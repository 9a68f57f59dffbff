//! The in-process closed loop: the learning controller and the plant dynamics in one process,
//! trial after trial. This is the reference every transport of the bridge must reproduce.

use crate::learning::{LearningController, TrialMetrics};
use crate::Measurement;
use quadrotor::dynamics::{self, Inputs, Params};

/// The world-frame disturbance over a trial.
#[derive(Clone, Debug, PartialEq)]
pub enum Wind {
    None,
    Paper,
    Constant([f64; 3]),
}

impl Wind {
    pub fn force(&self, t: f64) -> [f64; 3] {
        match self {
            Wind::None => [0.0; 3],
            Wind::Paper => quadrotor::disturbance::paper_wind(t),
            Wind::Constant(f) => *f,
        }
    }
}

pub struct Plant {
    pub params: Params,
    pub internal_step: f64,
    pub state: dynamics::State,
}

impl Plant {
    /// What a real vehicle reports: the state with the rotor speeds actually turning.
    pub fn measure(&self, command: &[f64; 4]) -> Measurement {
        let (clipped, _) = dynamics::clip_commands(&self.params, command);
        let mut m = self.state;
        m.rotor_speed = dynamics::acting_rotor_speeds(&self.params, &self.state, &clipped);
        m
    }
}

/// Runs one trial of `steps` steps of `step_ns`; `observe` sees (step, measurement, command).
pub fn run_trial(
    controller: &mut LearningController,
    plant: &mut Plant,
    wind: &Wind,
    step_ns: u64,
    steps: usize,
    mut observe: impl FnMut(usize, &Measurement, &[f64; 4]),
) -> TrialMetrics {
    plant.state = controller.initial_state();
    controller.begin_trial(&plant.state);
    let h = step_ns as f64 * 1e-9;
    let mut command = plant.state.rotor_speed;
    for step in 0..steps {
        let m = plant.measure(&command);
        command = controller.step(step, &m).rotor_speed_command;
        observe(step, &m, &command);
        let t = (step as u64 * step_ns) as f64 * 1e-9;
        let inputs = Inputs { rotor_speed_command: command, wind_force: wind.force(t) };
        plant.state = dynamics::advance(&plant.params, &plant.state, &inputs, h, plant.internal_step);
    }
    let last = plant.measure(&command);
    controller.end_trial(&last)
}

/// A controller, a plant and a disturbance: everything one in-process run needs.
pub struct Session {
    pub controller: LearningController,
    pub plant: Plant,
    pub wind: Wind,
    pub step_ns: u64,
    pub steps: usize,
}

impl Session {
    /// The paper's scenario (section 5): 45 s helix, 1 ms step, the paper's wind, Table 1 vehicle.
    pub fn paper(scheme: crate::learning::Scheme) -> Session {
        Session::paper_with(scheme, 45_000)
    }

    /// The paper's setup over the first `steps` milliseconds (shorter runs for fast tests).
    pub fn paper_with(scheme: crate::learning::Scheme, steps: usize) -> Session {
        let step_ns = 1_000_000;
        let learning = crate::learning::LearningConfig { scheme, ..Default::default() };
        let controller = LearningController::new(
            crate::inner_loop::InnerLoopConfig::default(),
            learning,
            crate::trajectory::Trajectory::paper(),
            step_ns,
            steps,
        );
        let plant = Plant { params: Params::default(), internal_step: 1e-3, state: dynamics::State::default() };
        Session { controller, plant, wind: Wind::Paper, step_ns, steps }
    }

    pub fn trial(&mut self) -> TrialMetrics {
        run_trial(&mut self.controller, &mut self.plant, &self.wind, self.step_ns, self.steps, |_, _, _| {})
    }

    pub fn run(&mut self, iterations: u32) -> Vec<TrialMetrics> {
        (0..iterations).map(|_| self.trial()).collect()
    }
}
