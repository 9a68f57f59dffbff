//! Wall-clock pacing of the plant node (`--real-time FACTOR`) and its deadline accounting.
//!
//! Pacing decides only *when* a step happens, never what it computes: step k of a trial starts
//! (its state is published) at `origin + k * step / FACTOR`, with `origin` the trial's first
//! step, and the command for step k is due at the start of step k + 1. The schedule is absolute
//! (a step that starts a little late does not move the ones after it, so a run keeps its wall
//! time) until a **stall**: a command more than one step past its deadline, or a step that
//! starts more than one step past its slot (the plant itself was held up). A stall is counted
//! and the schedule re-anchored at that moment, so the steps after it are not all counted late
//! while they catch up. Two policies for a command that is late:
//! - `lockstep`: the plant waits for it, as unpaced (the trace is bit-identical); the step is
//!   counted late with its lateness;
//! - `free-run`: the plant does not wait past the deadline; it applies the last command it
//!   received (as a motor controller holds its last set-point when the firmware is late), and
//!   the trace says which command that was. The trace then depends on timing.
//!
//! Waiting is sleep-then-spin on the monotonic clock: sleep until [`SPIN`] before the target,
//! then spin, because a sleep on this VM overshoots by 50-100 us (docs/BENCHMARKS.md, "Pacing").

use serde::Serialize;
use std::time::{Duration, Instant};

/// What a paced plant does when a command is late.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum, Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Policy {
    /// Wait for every command (bit-identical traces); count the late ones
    #[default]
    Lockstep,
    /// Advance on the clock, holding the last command received when one is late
    FreeRun,
}

impl Policy {
    /// Its flag value (`lockstep`, `free-run`), as clap derives it: the one spelling.
    pub fn name(self) -> String {
        clap::ValueEnum::to_possible_value(&self).map_or_else(String::new, |v| v.get_name().to_string())
    }
}

/// The slowest and fastest pacing accepted: beyond them a typo is more likely than an intent.
pub const FACTOR_RANGE: (f64, f64) = (1e-3, 1e3);

/// The shortest wall-clock step a free-running plant is paced to (see `PacingArgs::pacing_for`).
pub const MIN_FREE_RUN_STEP: Duration = Duration::from_micros(20);

/// How long before a deadline the pacer stops sleeping and spins.
pub const SPIN: Duration = Duration::from_micros(200);

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pacing {
    /// Simulated seconds per wall-clock second.
    pub factor: f64,
    pub policy: Policy,
}

/// A pacing the flags ask for that cannot be honoured (a flag error: `Exit::Input`).
#[derive(Clone, Debug, PartialEq)]
pub enum PacingError {
    /// `--real-time` outside [`FACTOR_RANGE`] (or not a number).
    Factor(f64),
    /// Free-running at a factor that makes the paced step shorter than [`MIN_FREE_RUN_STEP`].
    FreeRunTooFast { factor: f64, step_ns: u64 },
}

impl std::fmt::Display for PacingError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            PacingError::Factor(x) => write!(f, "--real-time {x}: want a factor in [{}, {}] (1.0 = real time)", FACTOR_RANGE.0, FACTOR_RANGE.1),
            PacingError::FreeRunTooFast { factor, step_ns } => {
                let step = Duration::from_nanos(step_ns).as_secs_f64();
                write!(
                    f,
                    "--real-time {factor} --pacing free-run: a step of {step_ns} ns would last {:.1} us, shorter than the {} us a controller needs to answer on any link here; lower the factor (at most {:.0} for this step) or pace in lockstep",
                    step / factor * 1e6,
                    MIN_FREE_RUN_STEP.as_micros(),
                    step / MIN_FREE_RUN_STEP.as_secs_f64()
                )
            }
        }
    }
}

impl std::error::Error for PacingError {}

/// The pacing flags of the plant node and of the launchers that pass them on (`hil`, `quadhil
/// run`).
#[derive(Clone, Debug, Default, PartialEq, clap::Args, Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PacingArgs {
    /// Pace the plant by the wall clock: 1.0 = real time, 0.5 = half speed, 2.0 = twice
    /// (default: as fast as the lockstep goes)
    #[arg(long, value_name = "FACTOR")]
    pub real_time: Option<f64>,
    /// With --real-time: wait for late commands (lockstep) or hold the last one (free-run)
    #[arg(long, value_enum, default_value_t, requires = "real_time")]
    pub pacing: Policy,
}

impl PacingArgs {
    /// The pacing asked for, checked: a factor outside [`FACTOR_RANGE`] is refused by name.
    pub fn pacing(&self) -> Result<Option<Pacing>, PacingError> {
        match self.real_time {
            None => Ok(None),
            Some(f) if f.is_finite() && (FACTOR_RANGE.0..=FACTOR_RANGE.1).contains(&f) => Ok(Some(Pacing { factor: f, policy: self.pacing })),
            Some(f) => Err(PacingError::Factor(f)),
        }
    }

    /// The pacing asked for, checked against a scenario's step of `step_ns`: a free-running plant
    /// whose paced step is shorter than [`MIN_FREE_RUN_STEP`] is refused, since no link here
    /// turns a command around that fast (docs/BENCHMARKS.md) and the controller would fall
    /// behind for good (in lockstep the plant waits, so any factor runs, late).
    pub fn pacing_for(&self, step_ns: u64) -> Result<Option<Pacing>, PacingError> {
        let pacing = self.pacing()?;
        if let Some(p) = pacing.filter(|p| p.policy == Policy::FreeRun) {
            let paced = Duration::from_nanos(step_ns).as_secs_f64() / p.factor;
            if paced < MIN_FREE_RUN_STEP.as_secs_f64() {
                return Err(PacingError::FreeRunTooFast { factor: p.factor, step_ns });
            }
        }
        Ok(pacing)
    }

    /// The same flags for a node started by a launcher.
    pub fn to_args(&self) -> Vec<String> {
        match self.real_time {
            Some(f) => vec!["--real-time".into(), f.to_string(), "--pacing".into(), self.pacing.name()],
            None => vec![],
        }
    }
}

/// Durations in log-linear buckets (64 per power of two: 1.6 % resolution): quantiles of any
/// number of steps in 30 KB.
#[derive(Clone, Debug)]
pub struct Histogram {
    counts: Vec<u64>,
    n: u64,
    max: u64,
}

const SUB: u32 = 6;
const BUCKETS: usize = (1 << SUB) * (64 - SUB as usize + 1);

fn bucket(v: u64) -> usize {
    if v < 1 << SUB {
        return v as usize;
    }
    let e = 63 - v.leading_zeros();
    let sub = (v >> (e - SUB)) - (1 << SUB);
    ((1 << SUB) + (e - SUB) as u64 * (1 << SUB) + sub) as usize
}

/// The largest value that falls in bucket `b`.
fn upper(b: usize) -> u64 {
    let width = 1usize << SUB;
    if b < width {
        return b as u64;
    }
    let e = (b - width) / width + SUB as usize;
    let sub = ((b - width) % width) as u64;
    let next = ((1u128 << SUB) + u128::from(sub) + 1) << (e - SUB as usize);
    u64::try_from(next - 1).unwrap_or(u64::MAX)
}

impl Default for Histogram {
    fn default() -> Histogram {
        Histogram { counts: vec![0; BUCKETS], n: 0, max: 0 }
    }
}

impl Histogram {
    pub fn add(&mut self, d: Duration) {
        let v = u64::try_from(d.as_nanos()).unwrap_or(u64::MAX);
        if let Some(c) = self.counts.get_mut(bucket(v)) {
            *c += 1;
        }
        self.n += 1;
        self.max = self.max.max(v);
    }

    /// The q-quantile (0..=1) [ns], to the bucket's resolution (never above the max); 0 when empty.
    pub fn quantile(&self, q: f64) -> u64 {
        if self.n == 0 {
            return 0;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.n as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (b, c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= rank {
                return upper(b).min(self.max);
            }
        }
        self.max
    }

    pub fn quantiles(&self) -> Quantiles {
        Quantiles { count: self.n, p50: self.quantile(0.5), p99: self.quantile(0.99), max: self.max }
    }
}

/// Count and quantiles of a duration [ns].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, serde::Deserialize)]
pub struct Quantiles {
    pub count: u64,
    pub p50: u64,
    pub p99: u64,
    pub max: u64,
}

/// A paced run's deadlines, as metrics and summary.json report them (docs/PROTOCOL.md, "Pacing").
#[derive(Clone, Debug, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct DeadlineReport {
    pub factor: f64,
    pub policy: String,
    /// Whether the trace is bit-identical to an unpaced run's (lockstep: always; free-run: not
    /// guaranteed, whatever happened).
    pub bit_identical: bool,
    /// Steps paced (the final sample of each trial included).
    pub steps: u64,
    /// Steps whose command came after its deadline (lockstep) or not by it (free-run).
    pub late: u64,
    /// Of those, per trial.
    pub late_per_trial: Vec<u64>,
    /// How late the late commands were, from their deadline to their arrival [ns] (free-run:
    /// the ones that arrived before the trial ended).
    pub lateness_ns: Quantiles,
    /// Free-run: steps flown with a held (older) command.
    pub held: u64,
    /// Stalls: a command more than one step past its deadline, or a step started more than one
    /// step past its slot; each re-anchors the schedule (the steps after it are measured from
    /// then). Absent in files written before it existed: 0.
    #[serde(default)]
    pub stalls: u64,
    /// When each step really started against its schedule [ns]: the pacing jitter.
    pub start_error_ns: Quantiles,
    /// From publishing a state to receiving its command [ns].
    pub response_ns: Quantiles,
}

/// The plant's clock: where each step belongs in wall time, and what happened against it.
pub struct Pacer {
    pub pacing: Pacing,
    /// Wall-clock length of one step [ns].
    period_ns: f64,
    origin: Option<Instant>,
    /// How far the trial's schedule has moved on after stalls.
    shift: Duration,
    stalls: u64,
    published: Instant,
    steps: u64,
    late: u64,
    late_per_trial: Vec<u64>,
    held: u64,
    lateness: Histogram,
    start_error: Histogram,
    response: Histogram,
}

impl Pacer {
    pub fn new(pacing: Pacing, step_ns: u64) -> Pacer {
        Pacer {
            pacing,
            period_ns: step_ns as f64 / pacing.factor,
            origin: None,
            shift: Duration::ZERO,
            stalls: 0,
            published: Instant::now(),
            steps: 0,
            late: 0,
            late_per_trial: vec![],
            held: 0,
            lateness: Histogram::default(),
            start_error: Histogram::default(),
            response: Histogram::default(),
        }
    }

    /// A new trial: its first step sets the schedule's origin (the controller's learning time
    /// between trials is not the plant's lateness).
    pub fn begin_trial(&mut self) {
        self.origin = None;
        self.shift = Duration::ZERO;
        self.late_per_trial.push(0);
    }

    fn scheduled(&self, step: u64) -> Instant {
        let origin = self.origin.unwrap_or(self.published) + self.shift;
        origin + Duration::from_nanos((step as f64 * self.period_ns) as u64)
    }

    /// When the command for `step` is due: the start of the next step.
    pub fn deadline(&self, step: u64) -> Instant {
        self.scheduled(step + 1)
    }

    /// Waits for `step`'s slot; the caller then publishes its state.
    pub fn start_step(&mut self, step: u64) {
        if self.origin.is_none() {
            self.origin = Some(Instant::now());
        }
        let target = self.scheduled(step);
        wait_until(target);
        let now = Instant::now();
        let error = now.saturating_duration_since(target);
        self.start_error.add(error);
        if error > self.period() {
            self.stall(error);
        }
        self.published = now;
        self.steps += 1;
    }

    fn period(&self) -> Duration {
        Duration::from_nanos(self.period_ns as u64)
    }

    /// The schedule moves on by `by`: what comes after a stall is measured from it.
    fn stall(&mut self, by: Duration) {
        self.stalls += 1;
        self.shift += by;
    }

    fn count_late(&mut self) {
        self.late += 1;
        if let Some(n) = self.late_per_trial.last_mut() {
            *n += 1;
        }
    }

    /// The command for `step` arrived at `at`.
    pub fn answered(&mut self, step: u64, at: Instant) {
        self.response.add(at.saturating_duration_since(self.published));
        let due = self.deadline(step);
        if at > due {
            self.count_late();
            self.lateness.add(at - due);
            if at - due > self.period() {
                self.stall(at - due);
            }
        }
    }

    /// Free-run: no command for `step` by its deadline; the held one flies.
    pub fn missed(&mut self) {
        self.count_late();
        self.held += 1;
    }

    /// Free-run: the command for `step` arrived at `at`, after its deadline (already counted).
    pub fn arrived_late(&mut self, step: u64, at: Instant) {
        self.lateness.add(at.saturating_duration_since(self.deadline(step)));
    }

    pub fn late(&self) -> u64 {
        self.late
    }

    pub fn report(&self) -> DeadlineReport {
        DeadlineReport {
            factor: self.pacing.factor,
            policy: self.pacing.policy.name(),
            bit_identical: self.pacing.policy == Policy::Lockstep,
            steps: self.steps,
            late: self.late,
            late_per_trial: self.late_per_trial.clone(),
            lateness_ns: self.lateness.quantiles(),
            held: self.held,
            stalls: self.stalls,
            start_error_ns: self.start_error.quantiles(),
            response_ns: self.response.quantiles(),
        }
    }
}

/// Sleeps until [`SPIN`] before `target`, then spins to it.
pub fn wait_until(target: Instant) {
    let now = Instant::now();
    if target > now + SPIN {
        std::thread::sleep(target - now - SPIN);
    }
    while Instant::now() < target {
        std::hint::spin_loop();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buckets_are_ordered_and_tight() {
        let mut last = 0;
        for v in (0..200_000u64).chain([1 << 40, u64::MAX / 2, u64::MAX]) {
            let b = bucket(v);
            assert!(b < BUCKETS, "{v}");
            assert!(b >= last || v < 200_000 && b == last, "{v}");
            last = b;
            assert!(upper(b) >= v, "{v} above its bucket's upper {}", upper(b));
            assert!(upper(b) as f64 <= v as f64 * 1.0 + v as f64 / 64.0 + 1.0, "{v}: bucket too wide ({})", upper(b));
        }
    }

    #[test]
    fn quantiles_of_a_known_spread() {
        let mut h = Histogram::default();
        for us in 1..=1000u64 {
            h.add(Duration::from_micros(us));
        }
        let q = h.quantiles();
        assert_eq!(q.count, 1000);
        assert_eq!(q.max, 1_000_000);
        assert!((q.p50 as f64 / 500_000.0 - 1.0).abs() < 0.02, "{q:?}");
        assert!((q.p99 as f64 / 990_000.0 - 1.0).abs() < 0.02, "{q:?}");
        assert_eq!(Histogram::default().quantiles(), Quantiles::default());
    }

    #[test]
    fn factors_out_of_range_are_refused() {
        for f in [0.0, -1.0, f64::NAN, f64::INFINITY, 1e-4, 1e4] {
            let e = PacingArgs { real_time: Some(f), pacing: Policy::Lockstep }.pacing().unwrap_err();
            assert!(matches!(e, PacingError::Factor(_)) && e.to_string().contains("--real-time"), "{e}");
        }
        assert_eq!(PacingArgs { real_time: Some(2.0), pacing: Policy::FreeRun }.pacing().unwrap(), Some(Pacing { factor: 2.0, policy: Policy::FreeRun }));
        // Free-run at 1000x on a 1 ms step: 1 us steps, refused with the largest factor that runs.
        let e = PacingArgs { real_time: Some(1000.0), pacing: Policy::FreeRun }.pacing_for(1_000_000).unwrap_err();
        assert_eq!(e, PacingError::FreeRunTooFast { factor: 1000.0, step_ns: 1_000_000 });
        let e = e.to_string();
        assert!(e.contains("1.0 us") && e.contains("at most 50"), "{e}");
        assert!(PacingArgs { real_time: Some(1000.0), pacing: Policy::Lockstep }.pacing_for(1_000_000).is_ok());
        assert!(PacingArgs { real_time: Some(50.0), pacing: Policy::FreeRun }.pacing_for(1_000_000).is_ok());
    }

    #[test]
    fn a_late_answer_is_counted_with_its_lateness() {
        let mut p = Pacer::new(Pacing { factor: 1.0, policy: Policy::Lockstep }, 1_000_000);
        p.begin_trial();
        p.start_step(0);
        let due = p.deadline(0);
        p.answered(0, due + Duration::from_millis(3));
        p.start_step(1);
        // On time by construction (not "now", which a loaded machine can make late).
        p.answered(1, p.deadline(1));
        let r = p.report();
        assert_eq!((r.steps, r.late, r.late_per_trial.clone()), (2, 1, vec![1]));
        assert!(r.lateness_ns.max >= 3_000_000 && r.lateness_ns.max < 3_100_000, "{r:?}");
        assert!(r.bit_identical);
        // 3 ms past the deadline of a 1 ms step is past the next one too: a stall.
        assert_eq!(r.stalls, 1, "{r:?}");
    }

    /// A command far past its deadline is one late step and one stall; the steps after it are
    /// measured from the re-anchored schedule, not all counted late while they catch up.
    #[test]
    fn a_stall_re_anchors_the_schedule() {
        let mut p = Pacer::new(Pacing { factor: 1.0, policy: Policy::Lockstep }, 1_000_000);
        p.begin_trial();
        p.start_step(0);
        let stalled = p.deadline(0) + Duration::from_millis(20);
        p.answered(0, stalled);
        // The next step's slot is the moment of the stall's answer: not 20 steps in the past.
        assert_eq!(p.scheduled(1), stalled);
        for k in 1..5 {
            p.start_step(k);
            p.answered(k, p.deadline(k));
        }
        // Half a step late: late, not a stall; the schedule stays.
        p.start_step(5);
        let (due, slot) = (p.deadline(5), p.scheduled(6));
        p.answered(5, due + Duration::from_micros(500));
        assert_eq!(p.scheduled(6), slot);
        let r = p.report();
        assert_eq!((r.late, r.stalls, r.steps), (2, 1, 6), "{r:?}");
        assert!(r.lateness_ns.max >= 20_000_000, "{r:?}");
        // A new trial starts its own schedule.
        p.begin_trial();
        assert_eq!(p.shift, Duration::ZERO);
    }
}
