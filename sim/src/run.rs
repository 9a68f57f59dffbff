//! The trial loop, once. A run is trials until the controller side says there are no more; a
//! trial is: start state, then for each step the plant's outputs, the controller's command, the
//! plant's step; then the final outputs and the controller's end of trial.

use crate::checkpoint::{Checkpoint, CheckpointFile};
use crate::evaluate::Evaluator;
pub use crate::exit::Exit;
use crate::instrument::Sample;
use crate::plant::Plant;
use crate::stop::StopReason;
use quadhil_controller::inner_loop::StepOutput;
use quadhil_controller::learning::{LearningController, TrialMetrics};
use quadhil_controller::trajectory::ReferenceTable;
use quadrotor::outputs::PlantOutputs;

/// Why a run stopped early: what kind of end it is (`exit`, which decides the exit code) and
/// the words for the user.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunError {
    pub exit: Exit,
    pub message: String,
}

impl RunError {
    pub fn new(exit: Exit, message: impl Into<String>) -> RunError {
        RunError { exit, message: message.into() }
    }

    pub fn other(message: impl Into<String>) -> RunError {
        RunError::new(Exit::Other, message)
    }

    pub fn diverged(message: impl Into<String>) -> RunError {
        RunError::new(Exit::Diverged, message)
    }

    /// Stopped on request (a signal, the launcher gone): not a failure of the run's own.
    pub fn interrupted(why: StopReason) -> RunError {
        RunError::new(Exit::Interrupted(why), format!("interrupted ({why})"))
    }

    pub fn is_divergence(&self) -> bool {
        self.exit == Exit::Diverged
    }

    pub fn is_interruption(&self) -> bool {
        self.exit.is_interrupted()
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

/// A rotor speed command, and the roll and pitch (phi, theta) the controller's inner loop
/// tracks at that step, if it says (the bench judges the attitude against it).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Command {
    pub rotor_speed: [f64; 4],
}

/// A controller the runner asks for commands: the learning controller, or a proxy for one in
/// another process. `measure` and `command` are separate so that a proxy can send the
/// measurement, let the runner record the sample while the peer computes, then wait. A
/// controller uses `sample.measured` only; a proxy forwards the truth too, for the bench's
/// evaluation on the other side.
pub trait Controller {
    /// The next trial, or None: the run is over. Its `initial` is what this side asks for; the
    /// plant says where the trial really starts (`begin_trial`).
    fn next_trial(&mut self) -> Result<Option<TrialStart>, RunError>;
    /// The trial begins from `start`, the state the plant put the vehicle in (required: a
    /// wrapper that forgot to pass it on would run its trial from a state it never saw).
    fn begin_trial(&mut self, trial: u32, start: &PlantOutputs) -> Result<(), RunError>;
    /// The roll and pitch (phi, theta) the controller tracks at the coming step, if it can say:
    /// what the bench judges the true attitude against.
    fn attitude_reference(&self) -> Option<[f64; 2]> {
        None
    }
    /// The plant's sample at `step`.
    fn measure(&mut self, step: u64, sample: &Sample) -> Result<(), RunError>;
    /// The rotor speed command for `step` (after `measure` of the same step).
    fn command(&mut self, step: u64) -> Result<Command, RunError>;
    /// After the command of `step` has gone to the plant: what the controller keeps of the
    /// step (the learning controller's error record), off the lockstep's critical path.
    fn record(&mut self, _step: u64, _sample: &Sample) -> Result<(), RunError> {
        Ok(())
    }
    /// True for a proxy whose command is computed elsewhere while `command` waits: the runner
    /// then does the step's bookkeeping before waiting instead of after the plant's step.
    fn computes_remotely(&self) -> bool {
        false
    }
    /// The trial is over; `last` is the plant's sample after the last step and `metrics` the
    /// bench's judgement of the trial (where this side has one). The learning controller learns.
    fn end_trial(&mut self, last: &Sample, metrics: Option<&TrialMetrics>) -> Result<(), RunError>;
}

/// What the caller sees of a run as it goes: to record, print, or stop it.
pub trait Observer {
    fn trial_started(&mut self, _trial: u32) -> Result<(), RunError> {
        Ok(())
    }
    /// The plant's sample at `step`, before the command is known.
    fn state(&mut self, _trial: u32, _step: u64, _time: f64, _sample: &Sample) -> Result<(), RunError> {
        Ok(())
    }
    /// The plant's sample after the trial's last step (`step` = the steps of a trial), which no
    /// command follows.
    fn final_state(&mut self, _trial: u32, _step: u64, _time: f64, _sample: &Sample) -> Result<(), RunError> {
        Ok(())
    }
    /// The command the plant holds over `step`.
    fn command(&mut self, _trial: u32, _step: u64, _command: &[f64; 4]) -> Result<(), RunError> {
        Ok(())
    }
    fn trial_ended(&mut self, _trial: u32, _metrics: Option<&TrialMetrics>) -> Result<(), RunError> {
        Ok(())
    }
    /// Asked before every step: a reason stops the run there, between two steps (how a
    /// signal or the launcher's lifeline ends it), as the failure `RunError::interrupted`.
    fn stop_requested(&mut self) -> Option<StopReason> {
        None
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
    /// Why the run stopped early (a failure, or an interruption: `RunError::is_interruption`);
    /// what completed before is kept above.
    pub failure: Option<RunError>,
    /// The first sample whose true pitch came within the singularity margin of 90 degrees: the
    /// run goes on, but its attitudes from there on are not meaningful (eq 7).
    pub singularity: Option<Singularity>,
}

/// Where a run first reached the Euler-angle singularity of eq 7.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Singularity {
    pub trial: u32,
    pub step: u64,
    /// The true pitch there [rad].
    pub pitch: f64,
}

impl std::fmt::Display for Singularity {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "trial {}, step {}: {}", self.trial, self.step, quadrotor::dynamics::singularity_warning(self.pitch))
    }
}

impl RunOutcome {
    /// Notes the first sample near the singularity.
    fn watch_pitch(&mut self, trial: u32, step: u64, truth: &quadrotor::outputs::PlantOutputs) {
        if self.singularity.is_none() && quadrotor::dynamics::near_singularity(&truth.attitude) {
            self.singularity = Some(Singularity { trial, step, pitch: truth.attitude[1] });
        }
    }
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

/// The plant's sample, or a divergence naming the first non-finite column: a plant that
/// reports NaN or infinity ends the run, whatever it is.
fn checked(y: Sample, trial: u32, step: u64) -> Result<Sample, RunError> {
    match y.truth.first_non_finite().or_else(|| y.measured.first_non_finite()) {
        None => Ok(y),
        Some((column, value)) => Err(RunError::diverged(format!("trial {trial}, step {step}: the plant reports {column} = {value}"))),
    }
}

/// Runs trials until the controller side has none left (or the observer stops it), then tells
/// the plant the run is over. With a `reference`, the runner judges each trial by its true error
/// (`RunOutcome::metrics`). A failure ends the run where it happened: the outcome keeps every
/// completed trial and says why (`failure`).
pub fn run(
    plant: &mut dyn Plant,
    controller: &mut dyn Controller,
    timing: Timing,
    reference: Option<&ReferenceTable>,
    observer: &mut dyn Observer,
) -> RunOutcome {
    let mut outcome = RunOutcome::default();
    let mut evaluator = reference.map(|r| Evaluator::new(r, timing));
    if let Err(e) = run_trials(plant, controller, timing, evaluator.as_mut(), observer, &mut outcome) {
        outcome.failure = Some(e);
    }
    outcome
}

fn run_trials(
    plant: &mut dyn Plant,
    controller: &mut dyn Controller,
    timing: Timing,
    mut evaluator: Option<&mut Evaluator>,
    observer: &mut dyn Observer,
    outcome: &mut RunOutcome,
) -> Result<(), RunError> {
    let h = timing.h();
    // Where a step's bookkeeping goes (see below): a property of the controller, not of a step.
    let remote = controller.computes_remotely();
    while let Some(TrialStart { trial, initial }) = controller.next_trial()? {
        let start = plant.start_trial(trial, &initial)?;
        controller.begin_trial(trial, &start)?;
        if let Some(e) = evaluator.as_deref_mut() {
            e.begin_trial();
        }
        observer.trial_started(trial)?;
        for step in 0..timing.steps {
            if let Some(why) = observer.stop_requested() {
                return Err(RunError::interrupted(why));
            }
            let time = timing.time(step);
            let y = checked(plant.outputs(step)?, trial, step)?;
            // What the bench judges this step's attitude against: asked before the controller
            // moves on to the next step.
            let attitude_reference = controller.attitude_reference();
            controller.measure(step, &y)?;
            // The step's bookkeeping (judging, observers, the learning controller's record) goes
            // where the other side is busy: while a remote controller computes the command, or
            // after a remote plant has been sent it. Same calls, same values either way.
            let mut book = |u: Option<&[f64; 4]>, controller: &mut dyn Controller| -> Result<(), RunError> {
                outcome.watch_pitch(trial, step, &y.truth);
                if let Some(e) = evaluator.as_deref_mut() {
                    e.record(step, &y.truth, attitude_reference);
                }
                observer.state(trial, step, time, &y)?;
                if let Some(u) = u {
                    observer.command(trial, step, u)?;
                }
                controller.record(step, &y)
            };
            if remote {
                book(None, controller)?;
            }
            let u = controller.command(step)?.rotor_speed;
            if remote {
                observer.command(trial, step, &u)?;
                plant.step(step, time, h, &u).map_err(|e| e.at(trial, step))?;
            } else {
                // A step that fails still leaves its sample and command recorded.
                let stepped = plant.step(step, time, h, &u);
                book(Some(&u), controller)?;
                stepped.map_err(|e| e.at(trial, step))?;
            }
        }
        let last = checked(plant.outputs(timing.steps)?, trial, timing.steps)?;
        outcome.watch_pitch(trial, timing.steps, &last.truth);
        observer.final_state(trial, timing.steps, timing.time(timing.steps), &last)?;
        if let Some(e) = evaluator.as_deref_mut() {
            e.record(timing.steps, &last.truth, controller.attitude_reference());
        }
        let metrics = evaluator.as_deref().map(|e| e.metrics(trial));
        // The plant hears first that the trial is over: it then waits while the controller
        // learns (bounded by the learning allowance, not by a message timeout). The observers
        // close the trial's records (the digest chain) before the controller's end of trial
        // writes its checkpoint: a run killed between the two has its chain one trial ahead,
        // which a resume cuts, never behind.
        let another = plant.end_trial(trial)?;
        observer.trial_ended(trial, metrics.as_ref())?;
        controller.end_trial(&last, metrics.as_ref())?;
        outcome.trials += 1;
        outcome.metrics.extend(metrics);
        // The plant's plan is done (a plant of another process ends the run).
        if !another {
            break;
        }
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
    /// The metrics of the trials so far (those of a resumed run's earlier trials first): the
    /// checkpoint keeps them.
    judged: Vec<TrialMetrics>,
    done: bool,
    /// What the controller computed for the step measured last, until the step is recorded.
    pending: Option<StepOutput>,
}

impl<'a> Learner<'a> {
    pub fn new(controller: &'a mut LearningController, iterations: u32, epsilon: Option<f64>) -> Learner<'a> {
        Learner { controller, iterations, epsilon, checkpoint: None, judged: vec![], done: false, pending: None }
    }

    /// The same, writing a checkpoint after each trial.
    pub fn with_checkpoint(mut self, file: CheckpointFile) -> Learner<'a> {
        self.checkpoint = Some(file);
        self
    }

    /// Whether the run is over: its last trial reached epsilon.
    fn stop_after(&mut self, last: &TrialMetrics) {
        self.done = self.epsilon.is_some_and(|eps| last.max_position_error() <= eps);
    }

    /// Continues after a verified checkpoint: its learned inputs and trials, their metrics,
    /// and the epsilon stop if its last trial reached it.
    pub fn resume(&mut self, from: &Checkpoint) -> Result<(), RunError> {
        if from.metrics.len() != from.trials as usize {
            return Err(RunError::other(format!("the checkpoint has {} trials but the metrics of {}", from.trials, from.metrics.len())));
        }
        self.controller.restore(from.trials, from.learned.clone()).map_err(|e| RunError::other(format!("checkpoint: {e}")))?;
        self.judged = from.metrics.clone();
        if let Some(last) = from.metrics.last() {
            self.stop_after(last);
        }
        Ok(())
    }
}

impl Controller for Learner<'_> {
    fn next_trial(&mut self) -> Result<Option<TrialStart>, RunError> {
        let trial = self.controller.trial();
        if self.done || trial >= self.iterations {
            return Ok(None);
        }
        Ok(Some(TrialStart { trial, initial: self.controller.initial_state() }))
    }

    fn begin_trial(&mut self, _trial: u32, start: &PlantOutputs) -> Result<(), RunError> {
        self.controller.begin_trial(start);
        Ok(())
    }

    fn attitude_reference(&self) -> Option<[f64; 2]> {
        Some(self.controller.attitude_reference())
    }

    fn measure(&mut self, step: u64, sample: &Sample) -> Result<(), RunError> {
        // The controller sees the measurement, never the truth.
        self.pending = Some(self.controller.command(step as usize, &sample.measured));
        Ok(())
    }

    fn command(&mut self, step: u64) -> Result<Command, RunError> {
        match &self.pending {
            Some(out) => Ok(Command { rotor_speed: out.rotor_speed_command }),
            None => Err(RunError::other(format!("the runner asked for the command of step {step} before measuring it"))),
        }
    }

    fn record(&mut self, step: u64, sample: &Sample) -> Result<(), RunError> {
        match self.pending.take() {
            Some(out) => {
                self.controller.record_step(step as usize, &sample.measured, &out);
                Ok(())
            }
            None => Err(RunError::other(format!("the runner recorded step {step} before measuring it"))),
        }
    }

    fn end_trial(&mut self, last: &Sample, metrics: Option<&TrialMetrics>) -> Result<(), RunError> {
        self.controller.end_trial(&last.measured);
        if let Some(m) = metrics {
            self.stop_after(m);
            self.judged.push(m.clone());
        }
        if let Some(file) = &self.checkpoint {
            let c = Checkpoint {
                scenario_digest: file.scenario_digest,
                trials: self.controller.trial(),
                learned: self.controller.learned().clone(),
                metrics: self.judged.clone(),
            };
            c.write(&file.path).map_err(|e| RunError::other(format!("checkpoint: {e}")))?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::DirectPlant;
    use quadrotor::disturbance::Wind;
    use quadrotor::dynamics::Params;

    /// One open-loop trial with rotor 1 slower than rotor 3: the nose pitches up through 90 deg.
    struct PitchUp(bool);

    impl Controller for PitchUp {
        fn next_trial(&mut self) -> Result<Option<TrialStart>, RunError> {
            let started = std::mem::replace(&mut self.0, true);
            Ok((!started).then(|| TrialStart { trial: 0, initial: PlantOutputs { rotor_speed: [100.0; 4], ..PlantOutputs::default() } }))
        }
        fn begin_trial(&mut self, _: u32, _: &PlantOutputs) -> Result<(), RunError> {
            Ok(())
        }
        fn measure(&mut self, _: u64, _: &Sample) -> Result<(), RunError> {
            Ok(())
        }
        fn command(&mut self, _: u64) -> Result<Command, RunError> {
            Ok(Command { rotor_speed: [99.0, 100.0, 101.0, 100.0] })
        }
        fn end_trial(&mut self, _: &Sample, _: Option<&TrialMetrics>) -> Result<(), RunError> {
            Ok(())
        }
    }

    /// The learning controller driven the old way: `step` (command and record at once) in
    /// `measure`, nothing in `record`.
    struct OneCall<'a>(Learner<'a>, [f64; 4]);

    impl Controller for OneCall<'_> {
        fn next_trial(&mut self) -> Result<Option<TrialStart>, RunError> {
            self.0.next_trial()
        }
        fn begin_trial(&mut self, trial: u32, start: &PlantOutputs) -> Result<(), RunError> {
            self.0.begin_trial(trial, start)
        }
        fn attitude_reference(&self) -> Option<[f64; 2]> {
            self.0.attitude_reference()
        }
        fn measure(&mut self, step: u64, sample: &Sample) -> Result<(), RunError> {
            self.1 = self.0.controller.step(step as usize, &sample.measured).rotor_speed_command;
            Ok(())
        }
        fn command(&mut self, _: u64) -> Result<Command, RunError> {
            Ok(Command { rotor_speed: self.1 })
        }
        fn end_trial(&mut self, last: &Sample, metrics: Option<&TrialMetrics>) -> Result<(), RunError> {
            self.0.end_trial(last, metrics)
        }
    }

    #[test]
    fn command_then_record_is_the_one_call_step() {
        use quadhil_controller::learning::Scheme;
        let mut split = crate::session::Session::paper_with(Scheme::FuzzyPidIlc, 3000);
        let mut whole = crate::session::Session::paper_with(Scheme::FuzzyPidIlc, 3000);
        let reference = split.controller.reference.clone();
        let a = run(&mut split.plant, &mut Learner::new(&mut split.controller, 3, None), split.timing, Some(&reference), &mut ());
        let b = run(&mut whole.plant, &mut OneCall(Learner::new(&mut whole.controller, 3, None), [0.0; 4]), whole.timing, Some(&reference), &mut ());
        assert!(a.failure.is_none() && b.failure.is_none(), "{a:?} {b:?}");
        assert_eq!(a.metrics.len(), 3);
        // Bit for bit: the same trials and the same learned inputs after them.
        assert_eq!(a.metrics, b.metrics);
        assert_eq!(split.controller.learned(), whole.controller.learned());
        // A controller asked for a command it was never measured for says so.
        let mut c = crate::session::Session::paper_with(Scheme::PidIlc, 10);
        let mut learner = Learner::new(&mut c.controller, 1, None);
        assert!(learner.command(0).is_err());
        assert!(learner.record(0, &Sample::exact(PlantOutputs::default())).is_err());
    }

    #[test]
    fn the_run_notes_where_the_pitch_reached_the_singularity() {
        let mut plant = DirectPlant::new(Params::default(), 1e-3, Wind::None);
        let timing = Timing { step_ns: 1_000_000, steps: 800 };
        let outcome = run(&mut plant, &mut PitchUp(false), timing, None, &mut ());
        assert!(outcome.failure.is_none());
        let s = outcome.singularity.unwrap_or(Singularity { trial: 9, step: 0, pitch: 0.0 });
        // Pitch crosses 85 deg at about 0.716 s (the FMU tests see the same flight).
        assert_eq!(s.trial, 0);
        assert!((700..730).contains(&s.step), "{s:?}");
        assert!(s.pitch.to_degrees() >= 85.0 && s.pitch.to_degrees() < 86.0, "{s:?}");
        assert!(s.to_string().contains("trial 0, step") && s.to_string().contains("within 5 deg of +-90 deg"), "{s}");
        // A run that stays level notes nothing.
        let level = Timing { step_ns: 1_000_000, steps: 300 };
        let mut plant = DirectPlant::new(Params::default(), 1e-3, Wind::None);
        assert!(run(&mut plant, &mut PitchUp(false), level, None, &mut ()).singularity.is_none());
    }
}
