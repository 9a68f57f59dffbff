//! One flight of a scenario with a ROS 2 controller: the model's dynamics in this process, the
//! controller on DDS. `ros2-plant` and `quadhil run --controller ros2` both fly through here,
//! so the two give the same trace for the same scenario.

use crate::link::{LinkCounts, LinkOptions, Ros2Controller};
use quadhil_bridge::pacing::{DeadlineReport, Pacing};
use quadhil_bridge::telemetry::Telemetry;
use quadhil_controller::learning::TrialMetrics;
use quadhil_scenario::Setup;
use quadhil_sim::trace::TraceWriter;
use quadhil_sim::{Exit, Observer, RunError, RunOutcome, Sample, Stop, StopReason};
use std::cell::Cell;
use std::path::Path;
use std::rc::Rc;
use std::time::Duration;

/// How the plant meets its controller.
#[derive(Clone, Debug)]
pub struct FlightOptions {
    /// The DDS domain (ROS_DOMAIN_ID's meaning).
    pub domain_id: u16,
    /// The namespace of the node and its topics (`/` by default).
    pub namespace: String,
    /// How long the plant waits for the controller's first command.
    pub first_contact: Duration,
    pub pacing: Option<Pacing>,
    pub stop: Stop,
}

/// The domain: the flag's, else ROS_DOMAIN_ID's, else 0 (as ROS 2 itself).
pub fn domain_id(flag: Option<u16>) -> Result<u16, RunError> {
    match (flag, std::env::var("ROS_DOMAIN_ID")) {
        (Some(d), _) => Ok(d),
        (None, Ok(text)) => text.trim().parse().map_err(|_| RunError::new(Exit::Input, format!("ROS_DOMAIN_ID = {text:?} is not a domain (0-232)"))),
        (None, Err(_)) => Ok(0),
    }
}

/// What a ROS 2 controller can fly, checked before anything starts: one trial, since simulated
/// time only runs forward and a node with `use_sim_time` does not expect its clock to jump back.
pub fn check(setup: &Setup, file: &Path) -> Result<(), RunError> {
    let iterations = setup.scenario.learning.iterations;
    if iterations != 1 {
        return Err(RunError::new(
            Exit::Input,
            format!(
                "{}: learning.iterations = {iterations}: a ROS 2 controller flies one trial (simulated time only runs forward); set it to 1",
                file.display()
            ),
        ));
    }
    Ok(())
}

/// How often telemetry goes out, in simulated time (as the plant node's default).
pub const TELEMETRY_PERIOD: Duration = Duration::from_millis(20);

/// Telemetry as every plant node publishes it (`quadhil watch SESSION --connect ENDPOINT`), on
/// a zenoh session of its own listening on `endpoint`: ROS 2 has the status, a lab's watchers
/// have zenoh.
pub fn telemetry(setup: &Setup, endpoint: &str, session: &str) -> Result<Telemetry, RunError> {
    let zenoh = quadhil_bridge::telemetry::listen(endpoint, setup.scenario.transport.zenoh.config_file.as_deref())?;
    Ok(Telemetry::declare(&zenoh, session, &setup.scenario.name, &setup.trajectory, setup.timing(), TELEMETRY_PERIOD)?)
}

/// What a flight did; `link` stays open for the final status.
pub struct Flight {
    pub outcome: RunOutcome,
    /// The bench's judgement of the trial (true error against the reference).
    pub judged: Option<TrialMetrics>,
    pub counts: LinkCounts,
    pub deadlines: Option<DeadlineReport>,
    pub link: Ros2Controller,
}

impl Flight {
    /// The latched `/quadhil/status` says how the run ended (with the trace digest when done);
    /// a controller still subscribed gets it before the node goes.
    pub fn announce(&self, result: Result<&str, &RunError>, steps: u64) {
        let _ = match result {
            Ok(digest) => self.link.status("done", steps, Some(digest)),
            Err(e) if e.is_interruption() => self.link.status("interrupted", 0, Some(&e.message)),
            Err(e) => self.link.status("failed", 0, Some(&e.message)),
        };
        std::thread::sleep(Duration::from_millis(300));
    }

    /// One line for the log: the true error and what the link saw.
    pub fn describe(&self) -> Vec<String> {
        let mut lines = vec![];
        if let Some(m) = &self.judged {
            let (at, _) = m.max_at[..3].iter().zip(&m.max_abs[..3]).fold((0.0, 0.0), |best, (t, e)| if *e > best.1 { (*t, *e) } else { best });
            lines.push(format!(
                "true position error max {:.3e} m (at {at:.3} s), RMS x y z {:.3e} {:.3e} {:.3e} m",
                m.max_position_error(),
                m.rms[0],
                m.rms[1],
                m.rms[2]
            ));
        }
        let c = self.counts;
        lines.push(format!(
            "{} commands ({} thrust-and-torques), {} dropped (another step's), {} malformed, {} repeats while waiting",
            c.commands, c.wrenches, c.dropped, c.malformed, c.repeats
        ));
        if let Some(d) = &self.deadlines {
            lines.push(format!("paced x{} {}: {} of {} steps late, {} flew a held command", d.factor, d.policy, d.late, d.steps, d.held));
        }
        lines
    }
}

/// Flies `setup`'s one trial with the controller on ROS 2, every sample into `trace` if given
/// (with the step each command was computed for, in its command-step column when it has one)
/// and into `observer`.
pub fn fly(
    setup: &Setup,
    options: &FlightOptions,
    trace: Option<&mut TraceWriter>,
    mut telemetry: Option<&mut Telemetry>,
    observer: &mut dyn Observer,
) -> Result<Flight, RunError> {
    let s = &setup.scenario;
    let link_options = LinkOptions {
        domain_id: options.domain_id,
        first_contact: options.first_contact,
        timeout: Duration::from_millis(s.transport.timeout_ms),
        noise: [s.sensor.position_noise, s.sensor.velocity_noise, s.sensor.attitude_noise, s.sensor.rate_noise],
        stop: options.stop.clone(),
        pacing: options.pacing,
        airframe: setup.plant.params,
    };
    let initial = setup.controller().initial_state();
    let mut link = Ros2Controller::open(&s.name, &options.namespace, setup.reference.clone(), initial, link_options)?;
    let mut recorder =
        Recorder { trace, telemetry: telemetry.as_deref_mut(), applied: link.applied_steps(), inner: observer, stop: &options.stop, judged: None };
    let outcome = quadhil_sim::run(&mut setup.direct_plant(), &mut link, setup.timing(), Some(&setup.reference), &mut recorder);
    let judged = recorder.judged.take();
    if let Some(t) = telemetry {
        t.finish(outcome.failure.as_ref());
    }
    Ok(Flight { outcome, judged, counts: link.counts, deadlines: link.deadlines(), link })
}

/// Every sample and command into the trace (with the step each command was computed for), and
/// on to the caller's observer.
struct Recorder<'a> {
    trace: Option<&'a mut TraceWriter>,
    telemetry: Option<&'a mut Telemetry>,
    applied: Rc<Cell<(i64, u64)>>,
    inner: &'a mut dyn Observer,
    stop: &'a Stop,
    judged: Option<TrialMetrics>,
}

impl Observer for Recorder<'_> {
    fn trial_started(&mut self, trial: u32) -> Result<(), RunError> {
        if let Some(t) = self.telemetry.as_deref_mut() {
            t.trial_started(trial);
        }
        self.inner.trial_started(trial)
    }
    fn state(&mut self, trial: u32, step: u64, time: f64, sample: &Sample) -> Result<(), RunError> {
        if let Some(t) = self.trace.as_deref_mut() {
            t.record_state(trial, step, time, sample)?;
        }
        if let Some(t) = self.telemetry.as_deref_mut() {
            t.sample(trial, step, &sample.truth, self.applied.get().1);
        }
        self.inner.state(trial, step, time, sample)
    }
    fn final_state(&mut self, trial: u32, step: u64, time: f64, sample: &Sample) -> Result<(), RunError> {
        if let Some(t) = self.trace.as_deref_mut() {
            t.record_final(trial, step, time, sample)?;
        }
        self.inner.final_state(trial, step, time, sample)
    }
    fn command(&mut self, trial: u32, step: u64, command: &[f64; 4]) -> Result<(), RunError> {
        if let Some(t) = self.trace.as_deref_mut() {
            t.record_applied(self.applied.get().0);
            t.record_command(command)?;
        }
        self.inner.command(trial, step, command)
    }
    fn trial_ended(&mut self, trial: u32, metrics: Option<&TrialMetrics>) -> Result<(), RunError> {
        self.judged = metrics.cloned();
        if let Some(t) = self.trace.as_deref_mut() {
            t.end_trial(metrics)?;
        }
        if let Some(t) = self.telemetry.as_deref_mut() {
            t.trial_ended(trial);
        }
        self.inner.trial_ended(trial, metrics)
    }
    fn stop_requested(&mut self) -> Option<StopReason> {
        self.stop.requested().or_else(|| self.inner.stop_requested())
    }
}
