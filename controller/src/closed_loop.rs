//! The in-process closed loop: the learning controller and the plant dynamics in one process,
//! trial after trial. This is the reference every transport of the bridge must reproduce.

use crate::learning::{LearningController, TrialMetrics};
use crate::Measurement;
use quadrotor::dynamics::{self, Inputs, Params};

/// The world-frame disturbance over a trial: a pure function of time, so every trial (and every
/// transport) sees the same force at the same step.
#[derive(Clone, Debug, PartialEq)]
pub enum Wind {
    None,
    Paper,
    Constant([f64; 3]),
    /// Seeded turbulence: a mean plus a sum of sinusoids (see `gust`).
    Gust { mean: [f64; 3], modes: Vec<GustMode> },
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GustMode {
    pub amplitude: [f64; 3],
    pub omega: f64,
    pub phase: [f64; 3],
}

/// Turbulence with rms `intensity` [N] per axis spread over `modes` frequencies up to `bandwidth`
/// [rad/s] with a first-order (Dryden-like) roll-off, phases and frequencies drawn from `seed`.
pub fn gust(seed: u64, mean: [f64; 3], intensity: f64, bandwidth: f64, modes: usize) -> Wind {
    let mut state = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
    let mut uniform = || {
        state ^= state >> 12;
        state ^= state << 25;
        state ^= state >> 27;
        (state.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
    };
    let n = modes.max(1);
    let mut list = Vec::with_capacity(n);
    let mut weights = Vec::with_capacity(n);
    for i in 0..n {
        // Log-spaced with jitter between bandwidth / 100 and bandwidth.
        let omega = bandwidth * 10f64.powf(-2.0 * (1.0 - (i as f64 + uniform()) / n as f64));
        let w = 1.0 / (1.0 + (omega / (0.2 * bandwidth)).powi(2));
        weights.push(w);
        let tau = std::f64::consts::TAU;
        list.push(GustMode { amplitude: [0.0; 3], omega, phase: [tau * uniform(), tau * uniform(), tau * uniform()] });
    }
    // Scale so each axis has rms `intensity`: sum of a_i^2 / 2 = intensity^2.
    let total: f64 = weights.iter().sum();
    for (m, w) in list.iter_mut().zip(&weights) {
        let a = intensity * (2.0 * w / total).sqrt();
        m.amplitude = [a, a, a];
    }
    Wind::Gust { mean, modes: list }
}

impl Wind {
    pub fn force(&self, t: f64) -> [f64; 3] {
        match self {
            Wind::None => [0.0; 3],
            Wind::Paper => quadrotor::disturbance::paper_wind(t),
            Wind::Constant(f) => *f,
            Wind::Gust { mean, modes } => {
                let mut f = *mean;
                for m in modes {
                    for ((f, a), phase) in f.iter_mut().zip(m.amplitude).zip(m.phase) {
                        *f += a * (m.omega * t + phase).sin();
                    }
                }
                f
            }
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
    observe: impl FnMut(usize, &Measurement, &[f64; 4]),
) -> TrialMetrics {
    let never = || false;
    // Without an abort the trial always completes.
    run_trial_until(controller, plant, wind, step_ns, steps, observe, never).unwrap_or_else(|| controller.end_trial(&plant.state))
}

/// As `run_trial`, but checks `abort` every 1000 steps and returns None (learning nothing) if it
/// says so: how Ctrl-C stops a run between two steps.
pub fn run_trial_until(
    controller: &mut LearningController,
    plant: &mut Plant,
    wind: &Wind,
    step_ns: u64,
    steps: usize,
    mut observe: impl FnMut(usize, &Measurement, &[f64; 4]),
    abort: impl Fn() -> bool,
) -> Option<TrialMetrics> {
    plant.state = controller.initial_state();
    controller.begin_trial(&plant.state);
    let h = step_ns as f64 * 1e-9;
    let mut command = plant.state.rotor_speed;
    for step in 0..steps {
        if step.is_multiple_of(1000) && abort() {
            return None;
        }
        let m = plant.measure(&command);
        command = controller.step(step, &m).rotor_speed_command;
        observe(step, &m, &command);
        let t = (step as u64 * step_ns) as f64 * 1e-9;
        let inputs = Inputs { rotor_speed_command: command, wind_force: wind.force(t) };
        plant.state = dynamics::advance(&plant.params, &plant.state, &inputs, h, plant.internal_step);
    }
    let last = plant.measure(&command);
    Some(controller.end_trial(&last))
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
