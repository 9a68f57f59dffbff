//! The learning controller across trials: the inner loop plus the learned feed-forward of each
//! channel, the trial's error record, and the update between trials.

use crate::estimator::{AxisFilter, EstimatorConfig, EstimatorKind};
use crate::fuzzy::{self, Defuzzification, FuzzyLaw, FuzzySets};
use crate::ilc::{self, ChannelLaw};
use crate::inner_loop::{self, CommandFilter, InnerLoopConfig, StepOutput};
use crate::norm_optimal::{self, ChannelModel, NormOptimal};
use crate::trajectory::ReferenceTable;
use crate::Measurement;
use nalgebra::Vector3;
use std::sync::atomic::{AtomicBool, Ordering};

/// Whether this process's runs share the cores with other work (a sweep flying several at once,
/// or `quadhil run --one-core` beside a machine's other tasks): then each run keeps to its own
/// thread ([`spare_core`]), as the other work fills the rest.
static SHARED_CORES: AtomicBool = AtomicBool::new(false);

/// Says that the process's runs share the cores (or no longer do). The learning and the digest
/// are the same bit for bit either way: only which thread computes what changes.
pub fn share_cores(shared: bool) {
    SHARED_CORES.store(shared, Ordering::Relaxed);
}

/// Whether a run has a core to itself beside the one it flies on: the process may use more than
/// one ([`std::thread::available_parallelism`], which heeds `taskset` and cgroup limits) and
/// flies no other run at once ([`share_cores`]). Only then is work worth a second thread.
pub fn spare_core() -> bool {
    !SHARED_CORES.load(Ordering::Relaxed) && std::thread::available_parallelism().is_ok_and(|n| n.get() > 1)
}
use quadrotor::dynamics;

/// Channel order of eq 18's vectors.
pub const CHANNELS: [&str; 6] = ["x", "y", "z", "psi", "theta", "phi"];

/// The learning law. Named in files and on the command line in kebab-case (`fuzzy-pid-ilc`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Scheme {
    /// Backstepping alone: nothing is learned.
    Backstepping,
    /// Eq 18 with fixed gains.
    PidIlc,
    /// Eq 18 with the gains tuned by Table 2.
    #[default]
    FuzzyPidIlc,
    /// Norm-optimal ILC on each channel's backstepping model (the literature's baseline).
    NormOptimalIlc,
}

impl Scheme {
    /// The name files and the command line use (`fuzzy-pid-ilc`): clap's, which serde's matches.
    pub fn name(self) -> String {
        clap::ValueEnum::to_possible_value(&self).map_or_else(|| format!("{self:?}"), |v| v.get_name().to_string())
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct LearningConfig {
    pub scheme: Scheme,
    /// Base learning rate per channel; 0 means the channel does not learn, in every scheme
    /// (the norm-optimal scheme reads nothing else from it): (zeta0, gamma0, eta0) = rate * (k1 k2 + 1, k1 + k2, 1).
    pub base_rate: [f64; 6],
    /// Largest fuzzy increment, as a rate on the same structure.
    pub fuzzy_rate: [f64; 6],
    /// Anticipation per channel [steps].
    pub shift: [usize; 6],
    /// Zero-phase Q-filter cutoff [Hz]; None = no filter.
    pub q_filter_hz: Option<f64>,
    pub defuzzification: Defuzzification,
    pub fuzzy_sets: FuzzySets,
    /// Which fuzzy law the fuzzy scheme uses: the paper's Table 2 or ours.
    pub fuzzy_law: FuzzyLaw,
    /// Start each trial in the attitude and body rates that the learned input demands at t = 0
    /// (position and velocity always start on the reference).
    pub learned_initial_trim: bool,
    /// Where the error's rate comes from: the measured velocities and Euler rates, or
    /// differences of the (noisy) error itself.
    pub error_rate: ErrorRate,
    /// The rates above hold for this many updates; after them they are scaled by `later_rate`
    /// (learn fast while the error is large, then gently so that noise does not accumulate).
    pub fast_updates: u32,
    pub later_rate: f64,
    pub norm_optimal: NormOptimal,
    /// The delay the controller believes its measurement has [steps]: it learns from the error
    /// against the reference that many steps back (the feedback loop is left as it is).
    pub sensor_delay_steps: usize,
    /// What stands between the sensors and the loop (docs/MODEL.md, "Estimator").
    pub estimator: EstimatorConfig,
    /// Add the actuator delay estimated from the last trial (the reported rotor speeds against
    /// the commands, [`crate::delay`]) to the learning shift. The estimate is made either way.
    pub estimate_actuator_delay: bool,
}

/// Where eq 18's de comes from; dde is always the difference of de.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ErrorRate {
    /// The reference's rate minus the measured one (velocities, Euler rates from the body
    /// rates): noise enters once, not differenced.
    #[default]
    Measured,
    /// Central differences of the error: the second difference turns 1 mm of position noise
    /// into about 2450 m/s^2 at 1 ms.
    Differenced,
}

impl Default for LearningConfig {
    fn default() -> Self {
        LearningConfig {
            scheme: Scheme::FuzzyPidIlc,
            // theta and phi do not learn by default: their reference comes from the x and y
            // channels, whose learned input already shapes the tilt (docs/MODEL.md, "Learning").
            // 0.8 + up to 0.4 from the tuner: about 1 where it matters, the inverse of the
            // loop (docs/MODEL.md, "Learning"); more overshoots.
            base_rate: [0.8, 0.8, 0.8, 0.8, 0.0, 0.0],
            fuzzy_rate: [0.4, 0.4, 0.4, 0.4, 0.0, 0.0],
            // x and y act through the attitude loop: 10 ms ahead; z and yaw act at once.
            shift: [10, 10, 1, 1, 1, 1],
            q_filter_hz: Some(20.0),
            defuzzification: Defuzzification::Centroid,
            fuzzy_sets: FuzzySets::default(),
            fuzzy_law: FuzzyLaw::Table2,
            learned_initial_trim: true,
            error_rate: ErrorRate::Measured,
            fast_updates: 0,
            later_rate: 1.0,
            norm_optimal: NormOptimal::default(),
            sensor_delay_steps: 0,
            estimate_actuator_delay: false,
            estimator: EstimatorConfig::default(),
        }
    }
}

/// Max |e| and RMS e per channel over one trial.
#[derive(Clone, Debug, PartialEq)]
pub struct TrialMetrics {
    pub trial: u32,
    pub max_abs: [f64; 6],
    /// When each channel's max |e| occurred [s].
    pub max_at: [f64; 6],
    pub rms: [f64; 6],
}

impl TrialMetrics {
    /// The largest of max |e_x|, |e_y|, |e_z|; NaN if any is (f64::max would hide it).
    pub fn max_position_error(&self) -> f64 {
        let p = &self.max_abs[..3];
        if p.iter().any(|v| v.is_nan()) {
            f64::NAN
        } else {
            p.iter().copied().fold(0.0, f64::max)
        }
    }
}

pub struct LearningController {
    pub inner: InnerLoopConfig,
    pub learning: LearningConfig,
    /// What the controller follows: the scenario's trajectory at every step, or the plant's plan.
    pub reference: ReferenceTable,
    step_s: f64,
    steps: usize,
    /// Learned feed-forward u_k per channel, one value per control step.
    learned: [Vec<f64>; 6],
    /// This trial's errors per channel, one per step plus the final sample.
    errors: [Vec<f64>; 6],
    /// Their rates, from the measured velocities and Euler rates.
    rates: [Vec<f64>; 6],
    filters: [CommandFilter; 2],
    /// The filters of the last `sensor_delay_steps` steps, oldest first.
    past_filters: std::collections::VecDeque<[CommandFilter; 2]>,
    trial: u32,
    /// The estimator of the x, y, z axes, if the configuration asks for one.
    estimator: Option<AxisFilter>,
    track: Track,
    /// This trial's clipped rotor commands and the rotor speeds each measurement reported.
    rotor_commands: Vec<[f64; 4]>,
    rotor_reported: Vec<[f64; 4]>,
    /// The actuator delay each complete trial showed [steps] (None: it could not tell).
    actuator_delays: Vec<Option<usize>>,
}

/// The estimator's record of the trial per axis (x, y, z): the filtered estimate at every sample,
/// the prediction for every sample (the start state for the first), and the model's
/// acceleration over every step. The smoother turns it into what learning uses.
#[derive(Default)]
struct Track {
    filtered: [Vec<Vector3<f64>>; 3],
    predicted: [Vec<Vector3<f64>>; 3],
    acceleration: [Vec<f64>; 3],
    /// The rotor commands of the last `sensor_delay_steps` + 1 steps, oldest first: a measurement
    /// that old saw the vehicle under the oldest (the start speeds before the first).
    commands: std::collections::VecDeque<[f64; 4]>,
    /// The smoothed acceleration error (reference minus estimate), eq 18's dde for x, y, z.
    second_rates: [Vec<f64>; 3],
}

impl Track {
    fn clear(&mut self) {
        for v in self.filtered.iter_mut().chain(self.predicted.iter_mut()) {
            v.clear();
        }
        for v in self.acceleration.iter_mut().chain(self.second_rates.iter_mut()) {
            v.clear();
        }
        self.commands.clear();
    }
}

impl LearningController {
    /// The trial is the reference's: its steps of its step length.
    pub fn new(inner: InnerLoopConfig, learning: LearningConfig, reference: ReferenceTable) -> Self {
        let (step_ns, steps) = (reference.step_ns(), reference.steps() as usize);
        let zeros = || vec![0.0; steps];
        // The scenario checks the settings with this same call before it builds a controller
        // ("controller.estimator"), so an error cannot reach this point.
        let estimator = (learning.estimator.kind == EstimatorKind::Kalman).then(|| AxisFilter::new(&learning.estimator, step_ns as f64 * 1e-9).ok()).flatten();
        LearningController {
            inner,
            learning,
            reference,
            step_s: step_ns as f64 * 1e-9,
            steps,
            learned: std::array::from_fn(|_| zeros()),
            errors: std::array::from_fn(|_| Vec::with_capacity(steps + 1)),
            rates: std::array::from_fn(|_| Vec::with_capacity(steps + 1)),
            filters: [CommandFilter::default(); 2],
            past_filters: std::collections::VecDeque::new(),
            trial: 0,
            estimator,
            track: Track::default(),
            rotor_commands: Vec::with_capacity(steps),
            rotor_reported: Vec::with_capacity(steps + 1),
            actuator_delays: Vec::new(),
        }
    }

    /// The actuator delay each complete trial of this controller showed [steps]: the lag of the
    /// reported rotor speeds behind the commands, less the step a command takes and the sensor
    /// delay the controller is told of (None: the trial could not tell).
    pub fn actuator_delays(&self) -> &[Option<usize>] {
        &self.actuator_delays
    }

    pub fn trial(&self) -> u32 {
        self.trial
    }

    pub fn learned(&self) -> &[Vec<f64>; 6] {
        &self.learned
    }

    /// Follows `reference` from now on (the plant's plan): it must be of this trial's steps and
    /// step length.
    pub fn follow(&mut self, reference: ReferenceTable) -> Result<(), String> {
        if reference.steps() as usize != self.steps || reference.step_ns() != self.reference.step_ns() {
            return Err(format!(
                "a reference of {} steps of {} ns for a trial of {} steps of {} ns",
                reference.steps(),
                reference.step_ns(),
                self.steps,
                self.reference.step_ns()
            ));
        }
        self.reference = reference;
        Ok(())
    }

    /// Continues after `trial` complete trials that learned `learned` (a resumed run): the
    /// state between two trials is exactly the trial count and the learned inputs.
    pub fn restore(&mut self, trial: u32, learned: [Vec<f64>; 6]) -> Result<(), String> {
        if let Some(c) = learned.iter().position(|u| u.len() != self.steps) {
            return Err(format!("learned input of channel {} has {} steps, the trial {}", CHANNELS[c], learned[c].len(), self.steps));
        }
        if learned.iter().flatten().any(|v| !v.is_finite()) {
            return Err("a learned input is not finite".into());
        }
        self.learned = learned;
        self.trial = trial;
        Ok(())
    }

    /// This trial's errors so far (x, y, z, psi, theta, phi).
    pub fn errors(&self) -> &[Vec<f64>; 6] {
        &self.errors
    }

    /// The learned input at `step`; the final sample (step = steps) sees the last step's input,
    /// as the plant did.
    fn feedforward(&self, step: usize) -> [f64; 6] {
        let j = step.min(self.steps.saturating_sub(1));
        std::array::from_fn(|c| self.learned[c].get(j).copied().unwrap_or(0.0))
    }

    /// Roll and pitch that make the thrust point along the acceleration the loop demands at
    /// `step` when it is exactly on the reference (feedback zero, learned input only).
    fn trim_attitude(&self, step: usize) -> [f64; 3] {
        let r = *self.reference.at(step);
        let u = self.feedforward(step);
        let model = &self.inner.nominal;
        let a = Vector3::new(r.acceleration[0] + u[0], r.acceleration[1] + u[1], r.acceleration[2] + u[2]);
        let f = inner_loop::thrust_force(model.mass, model.gravity, &a, self.inner.max_tilt);
        let (phi, theta) = inner_loop::attitude_for_force(&f, r.yaw[0]);
        [phi, theta, r.yaw[0]]
    }

    /// The plant state the coming trial starts from (eq 20: the same position and velocity every
    /// trial; with `learned_initial_trim`, the attitude and rates the learned input demands).
    pub fn initial_state(&self) -> Measurement {
        let r = *self.reference.at(0);
        let model = &self.inner.nominal;
        let mut s = Measurement {
            position: r.position,
            velocity: r.velocity,
            attitude: [0.0, 0.0, r.yaw[0]],
            body_rates: [0.0; 3],
            rotor_speed: [model.hover_rotor_speed(); 4],
        };
        if self.learning.learned_initial_trim {
            let a0 = self.trim_attitude(0);
            let a1 = self.trim_attitude(1);
            let h = self.step_s;
            let ramp = [(a1[0] - a0[0]) / h, (a1[1] - a0[1]) / h, (a1[2] - a0[2]) / h];
            // Roll and pitch start where the command filter is in steady state on the ramp the
            // command starts with: behind it by the filter's lag, at the filter's rate. Starting
            // on the command with its rate made the filter brake at once (2 w times the rate),
            // a torque pulse at t = 0 that no Q-filtered input can undo: the x floor of 1.5 um
            // at t = 0.45 s.
            let (lag, rate) = inner_loop::ramp_steady_state(self.inner.command_filter_bandwidth, h);
            let attitude = [a0[0] - lag * ramp[0], a0[1] - lag * ramp[1], a0[2]];
            let euler = Vector3::new(rate * ramp[0], rate * ramp[1], ramp[2]);
            let body = inner_loop::body_rate_matrix(attitude[0], attitude[1]) * euler;
            s.attitude = attitude;
            s.body_rates = [body.x, body.y, body.z];
            // The rotors start at the speeds the first command will ask for: a command reaches
            // the plant only after the actuator's delay, and until then the start speeds act.
            let rates = inner_loop::euler_rate_matrix(attitude[0], attitude[1]) * body;
            let filters = [CommandFilter { value: attitude[0], rate: rates.x }, CommandFilter { value: attitude[1], rate: rates.y }];
            s.rotor_speed = inner_loop::control(&self.inner, &r, &self.feedforward(0), &filters, &s, h).rotor_speed_command;
        }
        s
    }

    /// Resets the per-trial state; call before the first step of every trial.
    pub fn begin_trial(&mut self, initial: &Measurement) {
        for e in self.errors.iter_mut().chain(self.rates.iter_mut()) {
            e.clear();
        }
        let rates = inner_loop::euler_rate_matrix(initial.attitude[0], initial.attitude[1]) * Vector3::from(initial.body_rates);
        self.filters = [CommandFilter { value: initial.attitude[0], rate: rates.x }, CommandFilter { value: initial.attitude[1], rate: rates.y }];
        self.past_filters.clear();
        self.track.clear();
        self.rotor_commands.clear();
        self.rotor_reported.clear();
        if self.estimator.is_some() {
            // The trial starts where the plant says it did, with nothing unmodelled known yet.
            for i in 0..3 {
                self.track.predicted[i].push(Vector3::new(initial.position[i], initial.velocity[i], 0.0));
            }
            self.track.commands.extend(std::iter::repeat_n(initial.rotor_speed, self.learning.sensor_delay_steps));
        }
    }

    /// What the loop flies on: the measurement, or with an estimator its filtered position and
    /// velocity (attitude, rates and rotor speeds as measured).
    fn estimated(&self, m: &Measurement) -> Measurement {
        let mut e = *m;
        if let Some(f) = &self.estimator {
            for i in 0..3 {
                if let Some(p) = self.track.predicted[i].last() {
                    let x = f.correct(self.track.filtered[i].len(), p, m.position[i], m.velocity[i]);
                    e.position[i] = x.x;
                    e.velocity[i] = x.y;
                }
            }
        }
        e
    }

    /// Keeps the estimate at this sample and, if a command follows, predicts the next one with
    /// the acceleration the controller's model gives for it (measured attitude, commanded rotor
    /// speeds, or the measured ones where the model has a motor lag). With a sensor delay the
    /// controller knows of, the estimate is of the vehicle as the measurement saw it, that many
    /// steps back, and the command it flew under then is the one of that many steps back.
    fn track(&mut self, m: &Measurement, command: Option<&[f64; 4]>) {
        let Some(f) = &self.estimator else { return };
        let estimate = self.estimated(m);
        if let Some(c) = command {
            self.track.commands.push_back(*c);
        }
        let then = self.track.commands.pop_front();
        let acceleration = then.filter(|_| command.is_some()).map(|c| {
            let model = &self.inner.nominal;
            let (clipped, _) = dynamics::clip_commands(model, &c);
            let state = dynamics::State {
                position: estimate.position,
                velocity: estimate.velocity,
                attitude: m.attitude,
                body_rates: m.body_rates,
                rotor_speed: m.rotor_speed,
            };
            dynamics::derivative(model, &state, &clipped, &[0.0; 3]).velocity
        });
        for i in 0..3 {
            let Some(p) = self.track.predicted[i].last() else { continue };
            let x = f.correct(self.track.filtered[i].len(), p, m.position[i], m.velocity[i]);
            self.track.filtered[i].push(x);
            if let Some(a) = acceleration {
                self.track.acceleration[i].push(a[i]);
                self.track.predicted[i].push(f.predict(&x, a[i]));
            }
        }
    }

    /// Replaces the trial's x, y, z errors and rates with the smoothed estimate's, and keeps its
    /// acceleration error for eq 18's dde.
    fn smooth_trial(&mut self) {
        let Some(f) = &self.estimator else { return };
        let delay = self.learning.sensor_delay_steps;
        for i in 0..3 {
            let mut x = std::mem::take(&mut self.track.filtered[i]);
            if x.len() != self.errors[i].len() || self.track.predicted[i].len() != x.len() {
                continue; // an incomplete trial: learn() will not use it
            }
            f.smooth(&mut x, &self.track.predicted[i]);
            let mut second = Vec::with_capacity(x.len());
            for (k, s) in x.iter().enumerate() {
                let r = self.reference.at(k.saturating_sub(delay));
                // The last sample has no step after it: the last step's model acceleration.
                let model = self.track.acceleration[i].get(k).or(self.track.acceleration[i].last()).copied().unwrap_or(0.0);
                self.errors[i][k] = r.position[i] - s.x;
                self.rates[i][k] = r.velocity[i] - s.y;
                second.push(r.acceleration[i] - (model + s.z));
            }
            self.track.second_rates[i] = second;
        }
    }

    /// The first half of [`LearningController::step`]: the command for measurement `m` at
    /// `step`, changing nothing. A node sends it, then calls [`LearningController::record_step`]
    /// while the plant steps.
    pub fn command(&self, step: usize, m: &Measurement) -> StepOutput {
        let r = self.reference.at(step);
        inner_loop::control(&self.inner, r, &self.feedforward(step), &self.filters, &self.estimated(m), self.step_s)
    }

    fn record(&mut self, step: usize, m: &Measurement) {
        // A measurement `delay` steps old is compared with what was asked for then; before the
        // trial began, the vehicle was at its start.
        let delay = self.learning.sensor_delay_steps;
        let r = *self.reference.at(step.saturating_sub(delay));
        self.past_filters.push_back(self.filters);
        while self.past_filters.len() > delay + 1 {
            self.past_filters.pop_front();
        }
        let filters = self.past_filters.front().copied().unwrap_or(self.filters);
        let e = [
            r.position[0] - m.position[0],
            r.position[1] - m.position[1],
            r.position[2] - m.position[2],
            r.yaw[0] - m.attitude[2],
            // Against the reference the attitude loop tracks (the filtered command): the raw
            // command from the position loop leads it by the filter's 2 / w (20 ms at 100 rad/s).
            filters[1].value - m.attitude[1],
            filters[0].value - m.attitude[0],
        ];
        let euler = inner_loop::euler_rate_matrix(m.attitude[0], m.attitude[1]) * Vector3::from(m.body_rates);
        let de = [
            r.velocity[0] - m.velocity[0],
            r.velocity[1] - m.velocity[1],
            r.velocity[2] - m.velocity[2],
            r.yaw[1] - euler.z,
            filters[1].rate - euler.y,
            filters[0].rate - euler.x,
        ];
        for c in 0..6 {
            self.errors[c].push(e[c]);
            self.rates[c].push(de[c]);
        }
    }

    /// One control step: measurement at step `step` in, rotor speed commands out.
    pub fn step(&mut self, step: usize, m: &Measurement) -> StepOutput {
        let out = self.command(step, m);
        self.record_step(step, m, &out);
        out
    }

    /// The second half: keeps the step's errors for learning and moves the command filters on
    /// to `out`'s. Call once per step, after [`LearningController::command`] of the same step.
    pub fn record_step(&mut self, step: usize, m: &Measurement, out: &StepOutput) {
        self.record(step, &self.estimated(m));
        self.track(m, Some(&out.rotor_speed_command));
        self.filters = out.filters;
        self.rotor_reported.push(m.rotor_speed);
        self.rotor_commands.push(dynamics::clip_commands(&self.inner.nominal, &out.rotor_speed_command).0);
    }

    /// Ends the trial with the measurement after the last step and learns from its errors.
    pub fn end_trial(&mut self, last: &Measurement) {
        self.record(self.steps, &self.estimated(last));
        self.track(last, None);
        self.rotor_reported.push(last.rotor_speed);
        if self.rotor_commands.len() == self.steps {
            // A measurement reports the speeds of the step before it (one step), seen through
            // the sensor delay the controller is told of; the rest is the actuator's.
            let told = 1 + self.learning.sensor_delay_steps;
            self.actuator_delays.push(crate::delay::loop_lag(&self.rotor_commands, &self.rotor_reported).map(|lag| lag.saturating_sub(told)));
        }
        self.smooth_trial();
        self.learn();
        self.trial += 1;
    }

    /// The roll and pitch (phi, theta) the attitude loop tracks at the coming step: the
    /// position loop's command after the command filter.
    pub fn attitude_reference(&self) -> [f64; 2] {
        [self.filters[0].value, self.filters[1].value]
    }

    fn learn(&mut self) {
        let fuzzy = match self.learning.scheme {
            Scheme::Backstepping => return,
            Scheme::PidIlc | Scheme::NormOptimalIlc => None,
            Scheme::FuzzyPidIlc => Some((self.learning.defuzzification, self.learning.fuzzy_sets)),
        };
        if self.errors[0].len() != self.steps + 1 {
            return; // an incomplete trial teaches nothing
        }
        let scale = if self.trial < self.learning.fast_updates { 1.0 } else { self.learning.later_rate };
        // Our fuzzy law sets one rate per channel and trial, base + fuzzy at most, from how far
        // the trial's error is above its noise floor; the update is then eq 18 with fixed gains.
        let (fuzzy, rate_scale) = match fuzzy {
            Some((method, sets)) if self.learning.fuzzy_law == FuzzyLaw::NoiseFloor => {
                let rms = |e: &[f64]| (e.iter().map(|v| v * v).sum::<f64>() / e.len().max(1) as f64).sqrt();
                // x, y, z learn from the estimator's smoothed error where there is one: its noise
                // is smooth, invisible to second differences, and the estimator knows its size.
                let floor = |c: usize| match (&self.estimator, c < 3) {
                    (Some(f), true) => f.smoothed_position_std(),
                    _ => fuzzy::noise_floor(&self.errors[c]),
                };
                (None, std::array::from_fn(|c| Some(fuzzy::noise_floor_scale(&sets, rms(&self.errors[c]), floor(c), method))))
            }
            _ => (fuzzy, [None; 6]),
        };
        let this = &*self;
        let update = |c: usize| this.channel_update(c, scale, fuzzy, rate_scale[c]);
        // The fuzzy update (one inference per sample and channel, about 4.5 ms per channel of a
        // 45 s trial) is the only costly one: its channels are independent, so the odd ones go
        // to a second thread where the run has a core to spare ([`spare_core`]). Same results
        // bit for bit.
        let parallel = fuzzy.is_some() && spare_core();
        let updates: [Option<Vec<f64>>; 6] = if parallel {
            std::thread::scope(|scope| {
                let odd = scope.spawn(|| [1, 3, 5].map(update));
                let [u0, u2, u4] = [0, 2, 4].map(update);
                let [u1, u3, u5] = odd.join().unwrap_or_else(|payload| std::panic::resume_unwind(payload));
                [u0, u1, u2, u3, u4, u5]
            })
        } else {
            std::array::from_fn(update)
        };
        for (learned, next) in self.learned.iter_mut().zip(updates) {
            if let Some(next) = next {
                *learned = next;
            }
        }
    }

    /// Channel `c`'s learned input for the next trial, or None where it stays as it is.
    /// `noise_floor`: our fuzzy law's scale of the channel's largest rate (base + fuzzy).
    fn channel_update(&self, c: usize, scale: f64, fuzzy: Option<(Defuzzification, FuzzySets)>, noise_floor: Option<f64>) -> Option<Vec<f64>> {
        let l = &self.learning;
        // The error record runs `sensor_delay_steps` behind the plant: look that much further.
        // The estimated actuator delay goes into a channel's anticipation where that is no longer
        // than the delay (z, yaw, the attitudes); x and y anticipate 10 steps, which already span
        // the attitude loop's lag the delay is part of (adding it there raised the floor 1.5-2.4x).
        let actuator = match self.actuator_delays.last().copied().flatten() {
            Some(d) if l.estimate_actuator_delay && l.shift[c] <= d => d,
            _ => 0,
        };
        let shift = l.shift[c] + l.sensor_delay_steps + actuator;
        let law = match noise_floor {
            Some(m) => ChannelLaw::scaled(self.inner.gains[c], (l.base_rate[c] + l.fuzzy_rate[c]) * m * scale, 0.0, shift),
            None => ChannelLaw::scaled(self.inner.gains[c], l.base_rate[c] * scale, if fuzzy.is_some() { l.fuzzy_rate[c] * scale } else { 0.0 }, shift),
        };
        // With an estimator, x, y and z learn from its smoothed rates and acceleration.
        let second = self.track.second_rates.get(c).filter(|a| !a.is_empty()).map(Vec::as_slice);
        let rates = match (l.error_rate, second) {
            (_, Some(a)) => ilc::ErrorRates { rate: Some(self.rates[c].as_slice()), second: Some(a) },
            (ErrorRate::Measured, None) => ilc::ErrorRates { rate: Some(self.rates[c].as_slice()), second: None },
            (ErrorRate::Differenced, None) => ilc::ErrorRates::default(),
        };
        let next = if l.scheme == Scheme::NormOptimalIlc {
            if l.base_rate[c] == 0.0 {
                return None;
            }
            let model = ChannelModel::backstepping(self.inner.gains[c], self.step_s, shift);
            let du = norm_optimal::increment(&model, &self.errors[c], &l.norm_optimal);
            self.learned[c].iter().zip(du).map(|(u, d)| u + scale * d).collect()
        } else {
            ilc::update(&self.learned[c], &self.errors[c], rates, self.step_s, &law, fuzzy)
        };
        Some(match l.q_filter_hz {
            Some(hz) => ilc::zero_phase_lowpass(&next, hz, self.step_s),
            None => next,
        })
    }
}
