//! `ros2-plant`: the plant as a ROS 2 simulator. Flies one trial of a scenario with a ROS 2
//! controller in deterministic lockstep on simulated time (docs/ROS2.md), writes the trace and
//! prints its digest.

use clap::Parser;
use quadhil_bridge::pacing::{PacingArgs, Policy};
use quadhil_ros2::flight::{self, FlightOptions};
use quadhil_scenario::Setup;
use quadhil_sim::trace::TraceWriter;
use quadhil_sim::{Exit, Observer, RunError, Stop, StopReason};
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
    #[command(flatten)]
    pacing: PacingArgs,
    /// Also publish telemetry on a zenoh session of its own listening here (e.g.
    /// tcp/0.0.0.0:7450), as every plant node does: `quadhil watch SESSION --connect ENDPOINT`
    #[arg(long, value_name = "ENDPOINT")]
    telemetry_listen: Option<String>,
    /// The telemetry's session name
    #[arg(long, default_value = "ros2-plant", requires = "telemetry_listen")]
    session: String,
}

/// The signals, for the flight's observer.
struct Signals<'a>(&'a Stop);

impl Observer for Signals<'_> {
    fn stop_requested(&mut self) -> Option<StopReason> {
        self.0.requested()
    }
}

fn fly(args: &Args, stop: &Stop) -> Result<String, RunError> {
    let setup = Setup::load(&args.scenario, &Default::default()).map_err(|e| RunError::new(Exit::Input, e.to_string()))?;
    flight::check(&setup, &args.scenario)?;
    let pacing = args.pacing.pacing_for(setup.step_ns).map_err(|e| RunError::new(Exit::Input, e.to_string()))?;
    let options = FlightOptions {
        domain_id: flight::domain_id(args.domain_id)?,
        namespace: args.namespace.clone(),
        first_contact: Duration::from_millis(args.first_contact_ms),
        pacing,
        stop: stop.clone(),
    };
    let mut trace = TraceWriter::new(args.trace.as_deref(), setup.scenario.output.decimation)?;
    if pacing.is_some_and(|p| p.policy == Policy::FreeRun) {
        trace = trace.with_command_steps();
    }
    let mut telemetry = args.telemetry_listen.as_deref().map(|endpoint| flight::telemetry(&setup, endpoint, &args.session)).transpose()?;
    let flight = flight::fly(&setup, &options, Some(&mut trace), telemetry.as_mut(), &mut Signals(stop))?;
    for line in flight.describe() {
        eprintln!("ros2-plant: {line}");
    }
    let flushed = trace.flush().map_err(RunError::from);
    let digest = trace.digest.hex();
    let result = match flight.outcome.failure.clone() {
        Some(e) => Err(e),
        None => flushed.map(|()| digest),
    };
    flight.announce(result.as_deref(), setup.steps as u64);
    result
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
