//! The trial loop, once. A run is trials until the controller side says there are no more; a
//! trial is: start state, then for each step the plant's outputs, the controller's command, the
//! plant's step; then the final outputs and the controller's end of trial.

use crate::checkpoint::{Checkpoint, CheckpointFile};
use crate::plant::Plant;
use quadhil_controller::learning::{LearningController, TrialMetrics};
use quadrotor::outputs::PlantOutputs;

/// The process exit codes of every node and of the CLI (README, "Exit codes").
pub mod exit {
    /// Anything else: the FMU, files.
    pub const OTHER: u8 = 1;
    /// Bad input (a scenario file, a flag): nothing was run.
    pub const INPUT: u8 = 2;
    /// The peer is silent or gone.
    pub const PEER: u8 = 3;
    /// The peer broke the protocol.
    pub const PROTOCOL: u8 = 4;
    /// The peer runs another scenario, or a run is already under way on the session.
    pub const REFUSED: u8 = 5;
    /// The plant's state became non-finite: verdict `diverged`.
    pub const DIVERGED: u8 = 6;
    /// Stopped by Ctrl-C.
    pub const INTERRUPTED: u8 = 130;
}

/// Why a run stopped early; `code` is one of [`exit`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunError {
    pub code: u8,
    pub message: String,
}

impl RunError {
    pub fn other(message: impl Into<String>) -> RunError {
        RunError { code: exit::OTHER, message: message.into() }
    }

    pub fn diverged(message: impl Into<String>) -> RunError {
        RunError { code: exit::DIVERGED, message: message.into() }
    }

    pub fn is_divergence(&self) -> bool {
        self.code == exit::DIVERGED
    }

    fn at(self, trial: u32, step: u64) -> RunError {
        if self.is_divergence() && !self.message.starts_with("trial ") {
            RunError { message: format!("trial {trial}, step {step}: {}", self.message), ..self }
        } else {
            self
        }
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
    /// Why the run stopped early, if it failed; what completed before is kept above.
    pub failure: Option<RunError>,
}

impl RunOutcome {
    /// The outcome, or its failure (for callers that keep nothing of a failed run).
    pub fn into_result(self) -> Result<RunOutcome, RunError> {
        match self.failure {
            Some(e) => Err(e),
            None => Ok(self),
        }
    }
}

/// The plant's outputs, or a divergence naming the first non-finite column: a plant that
/// reports NaN or infinity ends the run, whatever it is.
fn checked(y: PlantOutputs, trial: u32, step: u64) -> Result<PlantOutputs, RunError> {
    match y.first_non_finite() {
        None => Ok(y),
        Some((column, value)) => Err(RunError::diverged(format!("trial {trial}, step {step}: the plant reports {column} = {value}"))),
    }
}

/// Runs trials until the controller side has none left (or the observer stops it), then tells
/// the plant the run is over. A failure ends the run where it happened: the outcome keeps every
/// completed trial and says why (`failure`).
pub fn run(plant: &mut dyn Plant, controller: &mut dyn Controller, timing: Timing, observer: &mut dyn Observer) -> RunOutcome {
    let mut outcome = RunOutcome::default();
    if let Err(e) = run_trials(plant, controller, timing, observer, &mut outcome) {
        outcome.failure = Some(e);
    }
    outcome
}

fn run_trials(
    plant: &mut dyn Plant,
    controller: &mut dyn Controller,
    timing: Timing,
    observer: &mut dyn Observer,
    outcome: &mut RunOutcome,
) -> Result<(), RunError> {
    let h = timing.h();
    while let Some(TrialStart { trial, initial }) = controller.next_trial()? {
        plant.start_trial(trial, &initial)?;
        observer.trial_started(trial)?;
        for step in 0..timing.steps {
            if step.is_multiple_of(1000) && observer.should_stop() {
                outcome.interrupted = true;
                return Ok(());
            }
            let time = timing.time(step);
            let y = checked(plant.outputs(step)?, trial, step)?;
            controller.measure(step, &y)?;
            observer.state(trial, step, time, &y)?;
            let u = controller.command(step)?;
            observer.command(trial, step, &u)?;
            plant.step(step, time, h, &u).map_err(|e| e.at(trial, step))?;
        }
        let last = checked(plant.outputs(timing.steps)?, trial, timing.steps)?;
        // The plant hears first that the trial is over: it then waits while the controller
        // learns (bounded by the learning allowance, not by a message timeout).
        plant.end_trial(trial)?;
        let metrics = controller.end_trial(&last)?;
        observer.trial_ended(trial, metrics.as_ref())?;
        outcome.trials += 1;
        outcome.metrics.extend(metrics);
    }
    plant.finish()
}

/// The learning controller as the runner's controller: `iterations` trials, or fewer once a
/// trial's max position error is within `epsilon` (eq 21). The one place the run stops learning.
pub struct Learner<'a> {
    pub controller: &'a mut LearningController,
    pub iterations: u32,
    pub epsilon: Option<f64>,
    /// Where to keep what learning needs after each trial (`quadhil resume`).
    pub checkpoint: Option<CheckpointFile>,
    done: bool,
    pending: [f64; 4],
}

impl<'a> Learner<'a> {
    pub fn new(controller: &'a mut LearningController, iterations: u32, epsilon: Option<f64>) -> Learner<'a> {
        Learner { controller, iterations, epsilon, checkpoint: None, done: false, pending: [0.0; 4] }
    }

    /// The same, writing a checkpoint after each trial.
    pub fn with_checkpoint(mut self, file: CheckpointFile) -> Learner<'a> {
        self.checkpoint = Some(file);
        self
    }

    /// Whether a resumed run is already over: its last trial reached epsilon.
    pub fn stop_after(&mut self, last: &TrialMetrics) {
        self.done = self.epsilon.is_some_and(|eps| last.max_position_error() <= eps);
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
        self.stop_after(&metrics);
        if let Some(file) = &self.checkpoint {
            let c = Checkpoint { scenario_digest: file.scenario_digest, trials: self.controller.trial(), learned: self.controller.learned().clone() };
            c.write(&file.path).map_err(|e| RunError::other(format!("checkpoint: {e}")))?;
        }
        Ok(Some(metrics))
    }
}
