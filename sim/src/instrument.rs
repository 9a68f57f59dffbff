//! The vehicle's instruments: what the controller measures of the plant, and how late its
//! commands act. Seeded, and a pure function of (seed, trial, step, channel), so a scenario gives
//! the same noise over every transport, on every run, and after a resume.

use crate::plant::Plant;
use crate::run::RunError;
use quadrotor::outputs::PlantOutputs;
use std::collections::VecDeque;

/// What the plant reports at one step: its true outputs (for evaluation and the trace) and what
/// its sensors measure (all a controller may use).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Sample {
    pub truth: PlantOutputs,
    pub measured: PlantOutputs,
}

impl Sample {
    /// A sample from perfect sensors.
    pub fn exact(truth: PlantOutputs) -> Sample {
        Sample { truth, measured: truth }
    }
}

/// The sensors: Gaussian noise of the given standard deviation per group, a constant position
/// bias, and a delay in steps. Rotor speeds are measured exactly (an ESC reports them).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SensorModel {
    pub seed: u64,
    /// [m]
    pub position_noise: f64,
    /// [m/s]
    pub velocity_noise: f64,
    /// [rad]
    pub attitude_noise: f64,
    /// [rad/s]
    pub rate_noise: f64,
    /// [m], added to every position measurement
    pub position_bias: [f64; 3],
    /// The measurement at step k is of the state at step k - delay_steps (the start state
    /// before that).
    pub delay_steps: usize,
}

/// A standard normal number for (seed, trial, step, channel): Box-Muller on two uniforms from a
/// counter-based hash (splitmix64), so no generator state has to be carried or restored.
pub fn gaussian(seed: u64, trial: u32, step: u64, channel: usize) -> f64 {
    let key = |k: u64| counter_hash(seed, u64::from(trial), step, channel as u64 * 2 + k);
    // (0, 1]: ln never sees 0.
    let u1 = ((key(0) >> 11) as f64 + 1.0) / (1u64 << 53) as f64;
    let u2 = (key(1) >> 11) as f64 / (1u64 << 53) as f64;
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// A uniform number in (0, 1) for (seed, a, b, c), from the same counter-based hash: what a
/// Monte Carlo sweep draws for sample a, field b, so a campaign is the same on every machine.
pub fn uniform(seed: u64, a: u64, b: u64, c: u64) -> f64 {
    ((counter_hash(seed, a, b, c) >> 11) as f64 + 0.5) / (1u64 << 53) as f64
}

fn counter_hash(seed: u64, a: u64, b: u64, c: u64) -> u64 {
    splitmix(seed ^ splitmix(a ^ splitmix(b ^ splitmix(c))))
}

fn splitmix(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

impl SensorModel {
    pub fn is_ideal(&self) -> bool {
        *self == SensorModel { seed: self.seed, ..SensorModel::default() }
    }

    /// What the sensors report of `truth`, the state at `step` of `trial`.
    pub fn measure(&self, trial: u32, step: u64, truth: &PlantOutputs) -> PlantOutputs {
        let mut m = *truth;
        let noise = |channel: usize, std: f64| if std > 0.0 { std * gaussian(self.seed, trial, step, channel) } else { 0.0 };
        for i in 0..3 {
            m.position[i] += self.position_bias[i] + noise(i, self.position_noise);
            m.velocity[i] += noise(3 + i, self.velocity_noise);
            m.attitude[i] += noise(6 + i, self.attitude_noise);
            m.body_rates[i] += noise(9 + i, self.rate_noise);
        }
        m
    }
}

/// A plant seen through its instruments: sensor noise, bias and delay on what it reports, and an
/// actuator delay on the commands it applies. With ideal instruments it is the plant itself.
pub struct Instrumented<P> {
    pub plant: P,
    pub sensor: SensorModel,
    /// A command acts `actuator_delay` steps after it was sent (the start rotor speeds before).
    pub actuator_delay: usize,
    trial: u32,
    /// The last sensor.delay_steps + 1 true samples, newest last, with their steps.
    truths: VecDeque<(u64, PlantOutputs)>,
    /// Commands sent and not yet applied.
    commands: VecDeque<[f64; 4]>,
}

impl<P: Plant> Instrumented<P> {
    pub fn new(plant: P, sensor: SensorModel, actuator_delay: usize) -> Instrumented<P> {
        Instrumented { plant, sensor, actuator_delay, trial: 0, truths: VecDeque::new(), commands: VecDeque::new() }
    }
}

impl<P: Plant> Plant for Instrumented<P> {
    fn start_trial(&mut self, trial: u32, initial: &PlantOutputs) -> Result<PlantOutputs, RunError> {
        self.trial = trial;
        self.truths.clear();
        let start = self.plant.start_trial(trial, initial)?;
        self.commands = std::iter::repeat_n(start.rotor_speed, self.actuator_delay).collect();
        Ok(start)
    }

    fn outputs(&mut self, step: u64) -> Result<Sample, RunError> {
        let truth = self.plant.outputs(step)?.truth;
        self.truths.push_back((step, truth));
        while self.truths.len() > self.sensor.delay_steps + 1 {
            self.truths.pop_front();
        }
        // Before the delay line is full, the oldest sample stands in (the start state).
        let (seen_step, seen) = self.truths.front().copied().unwrap_or((step, truth));
        let measured = if self.sensor.is_ideal() { seen } else { self.sensor.measure(self.trial, seen_step, &seen) };
        Ok(Sample { truth, measured })
    }

    fn step(&mut self, step: u64, time: f64, h: f64, command: &[f64; 4]) -> Result<(), RunError> {
        self.commands.push_back(*command);
        let applied = self.commands.pop_front().unwrap_or(*command);
        self.plant.step(step, time, h, &applied)
    }

    fn end_trial(&mut self, trial: u32) -> Result<bool, RunError> {
        self.plant.end_trial(trial)
    }

    fn finish(&mut self) -> Result<(), RunError> {
        self.plant.finish()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_is_standard_normal_and_a_pure_function_of_its_key() {
        let n = 200_000;
        let xs: Vec<f64> = (0..n).map(|k| gaussian(7, 2, k, 3)).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n as f64;
        assert!(mean.abs() < 0.01 && (var - 1.0).abs() < 0.01, "mean {mean}, variance {var}");
        assert_eq!(gaussian(7, 2, 5, 3), gaussian(7, 2, 5, 3));
        assert_ne!(gaussian(7, 2, 5, 3), gaussian(7, 3, 5, 3), "another trial, other noise");
        assert_ne!(gaussian(7, 2, 5, 3), gaussian(8, 2, 5, 3), "another seed, other noise");
        assert!(xs.iter().all(|x| x.is_finite()));
    }

    struct Echo(PlantOutputs, Vec<[f64; 4]>);

    impl Plant for Echo {
        fn start_trial(&mut self, _trial: u32, initial: &PlantOutputs) -> Result<PlantOutputs, RunError> {
            self.0 = *initial;
            Ok(*initial)
        }
        fn outputs(&mut self, _step: u64) -> Result<Sample, RunError> {
            Ok(Sample::exact(self.0))
        }
        fn step(&mut self, step: u64, _time: f64, _h: f64, command: &[f64; 4]) -> Result<(), RunError> {
            self.0.position[0] = step as f64 + 1.0;
            self.1.push(*command);
            Ok(())
        }
    }

    #[test]
    fn delays_shift_measurements_and_commands_by_whole_steps() -> Result<(), RunError> {
        let sensor = SensorModel { delay_steps: 2, position_bias: [0.5, 0.0, 0.0], ..SensorModel::default() };
        let mut p = Instrumented::new(Echo(PlantOutputs::default(), vec![]), sensor, 1);
        let start = PlantOutputs { rotor_speed: [100.0; 4], ..PlantOutputs::default() };
        p.start_trial(0, &start)?;
        let mut seen = vec![];
        for step in 0..5u64 {
            let s = p.outputs(step)?;
            assert_eq!(s.truth.position[0], step as f64);
            seen.push(s.measured.position[0]);
            p.step(step, 0.0, 1e-3, &[step as f64; 4])?;
        }
        assert_eq!(seen, vec![0.5, 0.5, 0.5, 1.5, 2.5], "two steps late, biased by 0.5");
        assert_eq!(p.plant.1, vec![[100.0; 4], [0.0; 4], [1.0; 4], [2.0; 4], [3.0; 4]], "one step late");
        Ok(())
    }
}
