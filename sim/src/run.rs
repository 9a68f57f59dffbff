//! The trial loop, once. A run is trials until the controller side says there are no more; a
//! trial is: start state, then for each step the plant's outputs, the controller's command, the
//! plant's step; then the final outputs and the controller's end of trial.

use crate::plant::Plant;
use quadhil_controller::learning::{LearningController, TrialMetrics};
use quadrotor::outputs::PlantOutputs;

/// Why a run stopped early. `code` is the process exit code the nodes and the CLI use:
/// 1 anything else (FMU, files), 3 peer silent or gone, 4 protocol violation, 5 scenario mismatch.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunError {
    pub code: u8,
    pub message: String,
}

impl RunError {
    pub fn other(message: impl Into<String>) -> RunError {
        RunError { code: 1, message: message.into() }
    }
}

impl std::fmt::Display for RunError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for RunError {}

/// Steps of a trial and their length. Time is integer nanoseconds, turned into seconds in one
/// place ([`Timing::time`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Timing {
    pub step_ns: u64,
    pub steps: u64,
}

impl Timing {
    /// Start of `step` [s].
    pub fn time(&self, step: u64) -> f64 {
        (step * self.step_ns) as f64 * 1e-9
    }

    /// Step length [s].
    pub fn h(&self) -> f64 {
        self.step_ns as f64 * 1e-9
    }
}

/// The next trial: its number and the state the vehicle starts in.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrialStart {
    pub trial: u32,
    pub initial: PlantOutputs,
}

/// A controller the runner asks for commands: the learning controller, or a proxy for one in
/// another process. `measure` and `command` are separate so that a proxy can send the
/// measurement, let the runner record the sample while the peer computes, then wait.
pub trait Controller {
    /// The next trial, or None: the run is over.
    fn next_trial(&mut self) -> Result<Option<TrialStart>, RunError>;
    /// The plant's outputs at `step`.
    fn measure(&mut self, step: u64, outputs: &PlantOutputs) -> Result<(), RunError>;
    /// The rotor speed command for `step` (after `measure` of the same step).
    fn command(&mut self, step: u64) -> Result<[f64; 4], RunError>;
    /// The trial is over; `last` is the plant's outputs after the last step. The learning
    /// controller learns and returns the trial's metrics; a proxy returns None.
    fn end_trial(&mut self, last: &PlantOutputs) -> Result<Option<TrialMetrics>, RunError>;
}

/// What the caller sees of a run as it goes: to record, print, or stop it.
pub trait Observer {
    fn trial_started(&mut self, _trial: u32) -> Result<(), RunError> {
        Ok(())
    }
    /// The plant's outputs at `step`, before the command is known.
    fn state(&mut self, _trial: u32, _step: u64, _time: f64, _outputs: &PlantOutputs) -> Result<(), RunError> {
        Ok(())
    }
    /// The command the plant holds over `step`.
    fn command(&mut self, _trial: u32, _step: u64, _command: &[f64; 4]) -> Result<(), RunError> {
        Ok(())
    }
    fn trial_ended(&mut self, _trial: u32, _metrics: Option<&TrialMetrics>) -> Result<(), RunError> {
        Ok(())
    }
    /// Asked every 1000 steps: true stops the run between two steps (how Ctrl-C stops it).
    fn should_stop(&mut self) -> bool {
        false
    }
}

/// An observer that sees nothing.
impl Observer for () {}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct RunOutcome {
    /// Completed trials.
    pub trials: u32,
    /// Their metrics, where this side computes them (the controller's side).
    pub metrics: Vec<TrialMetrics>,
    /// Stopped by the observer before the controller said the run was over.
    pub interrupted: bool,
}

/// Runs trials until the controller side has none left (or the observer stops it), then tells
/// the plant the run is over.
pub fn run(plant: &mut dyn Plant, controller: &mut dyn Controller, timing: Timing, observer: &mut dyn Observer) -> Result<RunOutcome, RunError> {
    let mut outcome = RunOutcome::default();
    let h = timing.h();
    while let Some(TrialStart { trial, initial }) = controller.next_trial()? {
        plant.start_trial(trial, &initial)?;
        observer.trial_started(trial)?;
        for step in 0..timing.steps {
            if step.is_multiple_of(1000) && observer.should_stop() {
                outcome.interrupted = true;
                return Ok(outcome);
            }
            let time = timing.time(step);
            let y = plant.outputs(step)?;
            controller.measure(step, &y)?;
            observer.state(trial, step, time, &y)?;
            let u = controller.command(step)?;
            observer.command(trial, step, &u)?;
            plant.step(step, time, h, &u)?;
        }
        let last = plant.outputs(timing.steps)?;
        let metrics = controller.end_trial(&last)?;
        plant.end_trial(trial)?;
        observer.trial_ended(trial, metrics.as_ref())?;
        outcome.trials += 1;
        outcome.metrics.extend(metrics);
    }
    plant.finish()?;
    Ok(outcome)
}

/// The learning controller as the runner's controller: `iterations` trials, or fewer once a
/// trial's max position error is within `epsilon` (eq 21). The one place the run stops learning.
pub struct Learner<'a> {
    pub controller: &'a mut LearningController,
    pub iterations: u32,
    pub epsilon: Option<f64>,
    done: bool,
    pending: [f64; 4],
}

impl<'a> Learner<'a> {
    pub fn new(controller: &'a mut LearningController, iterations: u32, epsilon: Option<f64>) -> Learner<'a> {
        Learner { controller, iterations, epsilon, done: false, pending: [0.0; 4] }
    }
}

impl Controller for Learner<'_> {
    fn next_trial(&mut self) -> Result<Option<TrialStart>, RunError> {
        let trial = self.controller.trial();
        if self.done || trial >= self.iterations {
            return Ok(None);
        }
        let initial = self.controller.initial_state();
        self.controller.begin_trial(&initial);
        Ok(Some(TrialStart { trial, initial }))
    }

    fn measure(&mut self, step: u64, outputs: &PlantOutputs) -> Result<(), RunError> {
        self.pending = self.controller.step(step as usize, outputs).rotor_speed_command;
        Ok(())
    }

    fn command(&mut self, _step: u64) -> Result<[f64; 4], RunError> {
        Ok(self.pending)
    }

    fn end_trial(&mut self, last: &PlantOutputs) -> Result<Option<TrialMetrics>, RunError> {
        let metrics = self.controller.end_trial(last);
        self.done = self.epsilon.is_some_and(|eps| metrics.max_position_error() <= eps);
        Ok(Some(metrics))
    }
}
