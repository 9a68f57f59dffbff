//! The plant side of a trial, and the plant without FMI: the dynamics called directly.

use crate::instrument::Sample;
use crate::run::RunError;
use quadrotor::disturbance::Wind;
use quadrotor::dynamics::{self, Inputs, Params, State};
use quadrotor::outputs::PlantOutputs;

/// A plant the runner steps: direct dynamics, an FMU, or a proxy for one in another process.
pub trait Plant {
    /// Puts the vehicle in `initial` (what it reports at step 0) for trial `trial`; returns the
    /// state it starts in (a proxy: the far plant's, which decides; any other: `initial`).
    fn start_trial(&mut self, trial: u32, initial: &PlantOutputs) -> Result<PlantOutputs, RunError>;
    /// What the vehicle reports at `step` of the current trial: the truth and its measurement.
    fn outputs(&mut self, step: u64) -> Result<Sample, RunError>;
    /// Holds `command` (rotor speeds [rad/s]) over [time, time + h) and advances.
    fn step(&mut self, step: u64, time: f64, h: f64, command: &[f64; 4]) -> Result<(), RunError>;
    /// Trial `trial` is over (before the controller learns); whether the plant runs another
    /// (a proxy: the far plant ends the run when its plan is done; any other leaves it to the
    /// controller).
    fn end_trial(&mut self, _trial: u32) -> Result<bool, RunError> {
        Ok(true)
    }
    /// The run is over (a proxy tells its peer).
    fn finish(&mut self) -> Result<(), RunError> {
        Ok(())
    }
}

/// The paper's dynamics called directly: no FMI, no transport, one thread (mode `direct`).
/// Bit for bit what the FMU computes (bridge/tests/determinism.rs holds them equal).
#[derive(Clone, Debug)]
pub struct DirectPlant {
    pub params: Params,
    pub internal_step: f64,
    pub wind: Wind,
    state: State,
    /// The command being held (the start speeds until the first step).
    command: [f64; 4],
}

impl DirectPlant {
    pub fn new(params: Params, internal_step: f64, wind: Wind) -> DirectPlant {
        DirectPlant { params, internal_step, wind, state: State::default(), command: [0.0; 4] }
    }
}

impl Plant for DirectPlant {
    fn start_trial(&mut self, _trial: u32, initial: &PlantOutputs) -> Result<PlantOutputs, RunError> {
        self.state = initial.to_state();
        self.command = initial.rotor_speed;
        Ok(*initial)
    }

    fn outputs(&mut self, _step: u64) -> Result<Sample, RunError> {
        Ok(Sample::exact(PlantOutputs::of(&self.params, &self.state, &self.command)))
    }

    fn step(&mut self, _step: u64, time: f64, h: f64, command: &[f64; 4]) -> Result<(), RunError> {
        let inputs = Inputs { rotor_speed_command: *command, wind_force: self.wind.force(time) };
        let next = dynamics::advance(&self.params, &self.state, &inputs, h, self.internal_step);
        // As the FMU: a step into a non-finite state is refused, and that ends the run.
        if let Some(why) = quadrotor::outputs::divergence(|| format!("a step of {h} s"), &next) {
            return Err(RunError::diverged(why));
        }
        self.command = *command;
        self.state = next;
        Ok(())
    }
}
