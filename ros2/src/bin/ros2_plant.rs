//! `ros2-plant`: the plant as a ROS 2 simulator. Flies one trial of a scenario with a ROS 2
//! controller in deterministic lockstep on simulated time (docs/ROS2.md), writes the trace and
//! prints its digest.

use clap::Parser;
use quadhil_ros2::link::{LinkOptions, Ros2Controller};
use quadhil_scenario::Setup;
use quadhil_sim::trace::TraceWriter;
use quadhil_sim::{Exit, Observer, RunError, Sample, Stop, StopReason};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

#[derive(Parser)]
#[command(
    name = "ros2-plant",
    about = "The quadhil plant as a ROS 2 simulator: /clock, /odom, /imu and the reference out, /rotor_speed_command in, in lockstep"
)]
struct Args {
    /// The scenario (one trial: learning.iterations = 1).
    #[arg(long)]
    scenario: PathBuf,
    /// The DDS domain (ROS_DOMAIN_ID's meaning; default: that variable, else 0).
    #[arg(long)]
    domain_id: Option<u16>,
    /// The namespace of the node and its topics.
    #[arg(long, default_value = "/")]
    namespace: String,
    /// How long to wait for the controller's first command [ms].
    #[arg(long, default_value_t = 60_000)]
    first_contact_ms: u64,
    /// Writes the trace (CSV) here.
    #[arg(long)]
    trace: Option<PathBuf>,
    /// Writes the trace digest here when the flight completes.
    #[arg(long)]
    digest_file: Option<PathBuf>,
}

/// The trace of every sample and command, as the plant node keeps it; and the signals.
struct Recorder<'a> {
    trace: &'a mut TraceWriter,
    stop: &'a Stop,
    /// The bench's judgement of the flight (true error against the reference).
    judged: Option<quadhil_controller::learning::TrialMetrics>,
}

impl Observer for Recorder<'_> {
    fn state(&mut self, trial: u32, step: u64, time: f64, sample: &Sample) -> Result<(), RunError> {
        self.trace.record_state(trial, step, time, sample).map_err(RunError::from)
    }
    fn final_state(&mut self, trial: u32, step: u64, time: f64, sample: &Sample) -> Result<(), RunError> {
        self.trace.record_final(trial, step, time, sample).map_err(RunError::from)
    }
    fn command(&mut self, _trial: u32, _step: u64, command: &[f64; 4]) -> Result<(), RunError> {
        self.trace.record_command(command).map_err(RunError::from)
    }
    fn trial_ended(&mut self, _trial: u32, metrics: Option<&quadhil_controller::learning::TrialMetrics>) -> Result<(), RunError> {
        self.judged = metrics.cloned();
        self.trace.end_trial(metrics).map_err(RunError::from)
    }
    fn stop_requested(&mut self) -> Option<StopReason> {
        self.stop.requested()
    }
}

fn fly(args: &Args, stop: &Stop) -> Result<String, RunError> {
    let setup = Setup::load(&args.scenario, &Default::default()).map_err(|e| RunError::new(Exit::Input, e.to_string()))?;
    let s = &setup.scenario;
    if s.learning.iterations != 1 {
        return Err(RunError::new(
            Exit::Input,
            format!(
                "{}: learning.iterations = {}: a ROS 2 controller flies one trial (simulated time only runs forward); set it to 1",
                args.scenario.display(),
                s.learning.iterations
            ),
        ));
    }
    let noise = [s.sensor.position_noise, s.sensor.velocity_noise, s.sensor.attitude_noise, s.sensor.rate_noise];
    let domain_id = match (args.domain_id, std::env::var("ROS_DOMAIN_ID")) {
        (Some(d), _) => d,
        (None, Ok(text)) => text.trim().parse().map_err(|_| RunError::new(Exit::Input, format!("ROS_DOMAIN_ID = {text:?} is not a domain (0-232)")))?,
        (None, Err(_)) => 0,
    };
    let options = LinkOptions {
        domain_id,
        first_contact: Duration::from_millis(args.first_contact_ms),
        timeout: Duration::from_millis(s.transport.timeout_ms),
        noise,
        stop: stop.clone(),
    };
    let initial = setup.controller().initial_state();
    let mut link = Ros2Controller::open(&s.name, &args.namespace, setup.reference.clone(), initial, options)?;
    let mut plant = setup.direct_plant();
    let mut trace = TraceWriter::new(args.trace.as_deref(), s.output.decimation)?;
    let mut recorder = Recorder { trace: &mut trace, stop, judged: None };
    let outcome = quadhil_sim::run(&mut plant, &mut link, setup.timing(), Some(&setup.reference), &mut recorder);
    if let Some(m) = recorder.judged.take() {
        eprintln!(
            "ros2-plant: true position error max {:.3e} m (at {:.3} s), RMS x y z {:.3e} {:.3e} {:.3e} m",
            m.max_position_error(),
            m.max_at[..3].iter().zip(&m.max_abs[..3]).fold((0.0, 0.0), |best, (t, e)| if *e > best.1 { (*t, *e) } else { best }).0,
            m.rms[0],
            m.rms[1],
            m.rms[2]
        );
    }
    let flushed = trace.flush();
    let digest = trace.digest.hex();
    let c = link.counts;
    eprintln!("ros2-plant: {} commands, {} dropped (another step's), {} malformed, {} repeats while waiting", c.commands, c.dropped, c.malformed, c.repeats);
    match outcome.failure {
        Some(e) => {
            let _ = link.status("failed", 0, Some(&e.message));
            Err(e)
        }
        None => {
            flushed?;
            link.status("done", setup.steps as u64, Some(&digest))?;
            // The latched status reaches a controller that is still subscribed; give it a moment.
            std::thread::sleep(Duration::from_millis(300));
            Ok(digest)
        }
    }
}

fn main() -> ExitCode {
    let args = Args::parse();
    quadhil_bridge::lifeline::with_signals(|stop| match fly(&args, stop) {
        Ok(digest) => {
            println!("ros2-plant: 1 trial flown, trace digest {digest}");
            if let Some(p) = &args.digest_file {
                if let Err(e) = std::fs::write(p, format!("{digest}\n")) {
                    eprintln!("ros2-plant: cannot write {}: {e}", p.display());
                    return Exit::Other.into();
                }
            }
            Exit::Done.into()
        }
        Err(e) => {
            eprintln!("ros2-plant: {}: {}", if e.is_interruption() { "stopped" } else { "error" }, e.message);
            e.exit.into()
        }
    })
}
