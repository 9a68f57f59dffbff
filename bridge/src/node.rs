//! The two node programs as library functions: the `plant-node` and `controller-node` binaries
//! and `quadhil`'s hidden subcommands of the same names run exactly this code, so `quadhil run
//! --transport iceoryx2|zenoh` needs nothing built beyond `quadhil` itself.

use crate::args::TransportArgs;
use crate::fmu_host::{fmu_path, FmuPlant, FmuVariables};
use crate::lockstep::{drive_plant, serve_plant, Chaos, Fault, LearningFiles, NodeOptions, PlantReport};
use crate::pacing::{PacingArgs, Policy};
use crate::telemetry::Telemetry;
use crate::transport::{self, Side};
use quadhil_controller::learning::TrialMetrics;
use quadhil_sim::checkpoint::{Checkpoint, CheckpointFile};
use quadhil_sim::trace::{metrics_header, metrics_row, ChainEntry, ChainLog, TraceWriter};
use quadhil_sim::{Exit, FileError, Observer, RunError, Stop};
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

/// `plant-node`: hosts the plant FMU and serves the lockstep to one controller node.
#[derive(Clone, Debug, clap::Args)]
pub struct PlantNodeArgs {
    /// Scenario file (TOML)
    #[arg(long)]
    pub scenario: PathBuf,
    /// The FMU to host (default: quadrotor.fmu packaged from the build next to this binary)
    #[arg(long)]
    pub fmu: Option<PathBuf>,
    /// Write the trace (every output.decimation-th sample) as CSV here
    #[arg(long)]
    pub trace: Option<PathBuf>,
    /// Write the SHA-256 trace digest here when the run completes
    #[arg(long)]
    pub digest_file: Option<PathBuf>,
    /// If the run fails, write "<exit code> <reason>" here (for the launcher's summary)
    #[arg(long)]
    pub error_file: Option<PathBuf>,
    /// Append the trace digest chain after each trial here ("TRIALS HEX" lines, for resume)
    #[arg(long)]
    pub chain_log: Option<PathBuf>,
    /// Resume after this many complete trials: the digest chain goes on from the verified
    /// entry of --chain-log after them (the trace is appended to)
    #[arg(long, requires = "chain_log")]
    pub resume_trials: Option<u32>,
    /// Slow the plant down: sleep a seeded random 0..N us before each step
    #[arg(long)]
    pub slow_us: Option<u64>,
    #[arg(long)]
    pub chaos_seed: Option<u64>,
    /// Serve a controller that does not name the scenario (a zero digest in its Hello: one
    /// written by another team against docs/PROTOCOL.md)
    #[arg(long)]
    pub any_controller: bool,
    /// Write the plant's own judgement of each trial (true error against the scenario's
    /// trajectory) as metrics CSV here
    #[arg(long)]
    pub metrics: Option<PathBuf>,
    /// Write a paced run's deadline statistics (JSON) here
    #[arg(long)]
    pub deadlines: Option<PathBuf>,
    /// Write the link's counts (stale, foreign, re-sent messages; JSON) here
    #[arg(long)]
    pub link_report: Option<PathBuf>,
    /// How long to wait for a controller to say Hello [ms] (default: the scenario's timeout)
    #[arg(long)]
    pub wait_ms: Option<u64>,
    /// Telemetry period in simulated milliseconds (zenoh transports; 0 = no telemetry)
    #[arg(long, default_value_t = 20)]
    pub telemetry_ms: u64,
    /// Publish telemetry on a zenoh session of its own, listening here (e.g. tcp/0.0.0.0:7450):
    /// for iceoryx2 runs, or to keep watchers off the lockstep's session
    #[arg(long, value_name = "ENDPOINT")]
    pub telemetry_listen: Option<String>,
    #[command(flatten)]
    pub pacing: PacingArgs,
    /// A lab identity's bundle (a folder `quadhil lab-certs` wrote): its zenoh config and
    /// router, through which it flies only its own vehicle (the session gets its /vK)
    #[arg(long, value_name = "DIR")]
    pub bundle: Option<PathBuf>,
    #[command(flatten)]
    pub life: NodeLife,
    #[command(flatten)]
    pub transport: TransportArgs,
}

/// How a node started by a launcher stays tied to it and to its run directory (hidden: the
/// launcher passes them; a node started by hand has neither and stops on its own signals).
#[derive(Clone, Debug, Default, clap::Args)]
pub struct NodeLife {
    /// Stdin is the launcher's lifeline: a byte there is the signal to stop for, its end means
    /// the launcher is gone; and SIGTERM comes when the launcher dies
    #[arg(long, hide = true)]
    pub lifeline: bool,
    /// Hold this nodes lock (RUN/.quadhil-nodes.lock) while running
    #[arg(long, hide = true, value_name = "FILE")]
    pub run_lock: Option<PathBuf>,
}

impl NodeLife {
    /// Takes the lifeline and the run directory's nodes lock, as asked; what is returned must
    /// live as long as the node.
    fn hold(&self, stop: &Stop) -> Result<Option<crate::lock::NodeHold>, RunError> {
        if self.lifeline {
            crate::lifeline::hold_lifeline(stop).map_err(|e| RunError::other(e.to_string()))?;
        }
        self.run_lock.as_deref().map(crate::lock::NodeHold::take).transpose().map_err(|e| RunError::new(Exit::Busy, e.to_string()))
    }
}

/// `controller-node`: the learning controller in its own process, in lockstep with a plant node.
#[derive(Clone, Debug, clap::Args)]
pub struct ControllerNodeArgs {
    /// Scenario file (TOML)
    #[arg(long)]
    pub scenario: PathBuf,
    /// Write one CSV line of metrics per trial here
    #[arg(long)]
    pub metrics: Option<PathBuf>,
    /// Chaos: sleep a seeded random 0..N us before each reply
    #[arg(long)]
    pub chaos_max_us: Option<u64>,
    #[arg(long)]
    pub chaos_seed: Option<u64>,
    /// Inject a fault: silent-at:STEP, wrong-step-at:STEP, duplicate-at:STEP, lose-at:STEP (first trial) or lose-shutdown
    #[arg(long)]
    pub fault: Option<Fault>,
    /// If the run fails, write "<exit code> <reason>" here (for the launcher's summary)
    #[arg(long)]
    pub error_file: Option<PathBuf>,
    /// Write what learning needs after each trial here (learning.bin, for resume)
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    /// Continue from this checkpoint (its trials are done)
    #[arg(long)]
    pub resume: Option<PathBuf>,
    /// Write the link's counts (stale, foreign, re-sent messages; JSON) here
    #[arg(long)]
    pub link_report: Option<PathBuf>,
    /// A lab identity's bundle (a folder `quadhil lab-certs` wrote): its zenoh config and
    /// router, through which it flies only its own vehicle (the session gets its /vK)
    #[arg(long, value_name = "DIR")]
    pub bundle: Option<PathBuf>,
    #[command(flatten)]
    pub life: NodeLife,
    #[command(flatten)]
    pub transport: TransportArgs,
}

/// The plant node; `stop` is set by this process's signals (and its lifeline, if it has one).
pub fn plant_main(args: &PlantNodeArgs, stop: &Stop) -> ExitCode {
    crate::log_sink::install("plant");
    let (setup, session) = match args.transport.load_node(&args.scenario, args.bundle.as_deref(), crate::lab::LabRole::Plant) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("plant-node: {e}");
            write_error(args.error_file.as_deref(), &RunError::new(Exit::Input, e.to_string()));
            return Exit::Input.into();
        }
    };
    let scenario = &setup.scenario;
    let pacing = match args.pacing.pacing_for(setup.step_ns) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("plant-node: {e}");
            write_error(args.error_file.as_deref(), &RunError::new(Exit::Input, e.to_string()));
            return Exit::Input.into();
        }
    };
    let hold = args.life.hold(stop);
    let result = (|| -> Result<_, RunError> {
        let _hold = hold?;
        let fmu_path = fmu_path(args.fmu.as_deref())?;
        let fmu = FmuPlant::load(&fmu_path, &FmuVariables::default(), &setup.fmu_parameters(), scenario.disturbance.wind())?;
        let mut fmu = setup.instrumented(fmu);
        let resumed = match (args.resume_trials, &args.chain_log) {
            (Some(k), Some(log)) => Some((k, resume_entry(log, k)?)),
            _ => None,
        };
        let mut trace = match &resumed {
            Some((k, entry)) => TraceWriter::resume(args.trace.as_deref(), scenario.output.decimation, *k, entry.as_ref().map_or([0; 32], |e| e.chain)),
            None => TraceWriter::new(args.trace.as_deref(), scenario.output.decimation),
        }?;
        if pacing.is_some_and(|p| p.policy == Policy::FreeRun) {
            trace = trace.with_command_steps();
        }
        if let Some(log) = &args.chain_log {
            trace.log_chain(ChainLog::continuing(log, resumed.as_ref().and_then(|(_, e)| e.as_ref())));
        }
        let mut transport = transport::open(scenario, Side::Plant, &session)?;
        let opts = NodeOptions {
            timeout: Duration::from_millis(scenario.transport.timeout_ms),
            chaos: Chaos::new(Some(args.chaos_seed.unwrap_or(7)), args.slow_us),
            fault: None,
            any_controller: args.any_controller,
            pacing,
            first_contact: args.wait_ms.map(Duration::from_millis),
            stop: stop.clone(),
        };
        // Telemetry is best effort: a run never fails for want of it.
        let own = match &args.telemetry_listen {
            Some(endpoint) => Some(crate::telemetry::listen(endpoint, scenario.transport.zenoh.config_file.as_deref())?),
            None => None,
        };
        let mut telemetry = own.or_else(|| transport.zenoh()).filter(|_| args.telemetry_ms > 0).and_then(|zenoh_session| {
            let period = Duration::from_millis(args.telemetry_ms);
            Telemetry::declare(&zenoh_session, &session, &scenario.name, &setup.trajectory, setup.timing(), period)
                .map_err(|e| eprintln!("plant-node: no telemetry: {e}"))
                .ok()
        });
        let mut report = serve_plant(&setup, &mut fmu, transport.as_mut(), &mut trace, &opts, telemetry.as_mut());
        // Whatever happened, what was recorded stays on disk.
        if let Err(e) = trace.flush() {
            report.failure.get_or_insert(e.into());
        }
        Ok(report)
    })();
    let mut report = match result {
        Ok(r) => r,
        Err(e) => PlantReport { failure: Some(e), ..PlantReport::default() },
    };
    println!(
        "plant: {} trials, {} samples, {} stale and {} foreign messages dropped, {} re-sent, trace digest {}",
        report.trials, report.samples, report.dropped, report.foreign, report.resent, report.digest
    );
    if let Some(s) = &report.singularity {
        eprintln!("plant-node: warning: {s}");
    }
    if let Some(w) = &report.unconfirmed {
        eprintln!("plant-node: warning: {w}");
    }
    if let Err(e) = write_plant_files(args, &report) {
        eprintln!("plant-node: {e}");
        report.failure.get_or_insert(RunError::from(e));
    }
    match report.failure {
        None => {
            if let Some(p) = &args.digest_file {
                if let Err(e) = std::fs::write(p, format!("{}\n", report.digest)) {
                    eprintln!("plant-node: cannot write {}: {e}", p.display());
                    return Exit::Other.into();
                }
            }
            Exit::Done.into()
        }
        Some(e) => {
            eprintln!("plant-node: {}: {e}", if e.is_interruption() { "stopped" } else { "error" });
            write_error(args.error_file.as_deref(), &e);
            if let Some(t) = &args.trace {
                eprintln!("plant-node: the trace up to the {} is in {}", if e.is_interruption() { "stop" } else { "error" }, t.display());
            }
            e.exit.into()
        }
    }
}

/// The plant's judgement of its trials (--metrics) and a paced run's deadlines (--deadlines),
/// written whatever happened: what completed is kept.
fn write_plant_files(args: &PlantNodeArgs, report: &PlantReport) -> Result<(), FileError> {
    write_link(args.link_report.as_deref(), &report.link())?;
    if let Some(p) = &args.metrics {
        let mut text = format!("{}\n", metrics_header());
        for m in &report.metrics {
            text.push_str(&metrics_row(m));
            text.push('\n');
        }
        std::fs::write(p, text).map_err(|e| FileError::io("cannot write", p, e))?;
    }
    if let (Some(p), Some(d)) = (&args.deadlines, &report.deadlines) {
        let json = serde_json::to_string_pretty(d).map_err(|e| FileError::content(p.display(), None, e.to_string()))?;
        std::fs::write(p, json + "\n").map_err(|e| FileError::io("cannot write", p, e))?;
        println!(
            "plant: paced at {}x ({}): {} of {} steps late, lateness p50 {} us, p99 {} us, max {} us; step start error p50 {} us, p99 {} us",
            d.factor,
            d.policy,
            d.late,
            d.steps,
            d.lateness_ns.p50 / 1000,
            d.lateness_ns.p99 / 1000,
            d.lateness_ns.max / 1000,
            d.start_error_ns.p50 / 1000,
            d.start_error_ns.p99 / 1000
        );
    }
    Ok(())
}

/// A node's link counts as JSON, for the launcher's summary.
fn write_link(path: Option<&std::path::Path>, counts: &crate::lockstep::LinkCounts) -> Result<(), FileError> {
    match path {
        Some(p) => {
            let json = serde_json::to_string(counts).map_err(|e| FileError::content(p.display(), None, e.to_string()))?;
            std::fs::write(p, json + "\n").map_err(|e| FileError::io("cannot write", p, e))
        }
        None => Ok(()),
    }
}

/// Reads back what `write_link` wrote (None when the node did not live to write it).
pub fn read_link(path: &std::path::Path) -> Option<crate::lockstep::LinkCounts> {
    serde_json::from_str(&std::fs::read_to_string(path).ok()?).ok()
}

/// The controller's learning files: write the checkpoint to `checkpoint`, resume from `resume`
/// (verified).
pub fn learning_files(
    setup: &quadhil_scenario::Setup,
    checkpoint: Option<&std::path::Path>,
    resume: Option<&std::path::Path>,
) -> Result<LearningFiles, quadhil_sim::FileError> {
    let resume = resume.map(|p| Checkpoint::read(p, setup.steps, setup.scenario.learning.iterations)).transpose()?;
    let checkpoint = checkpoint.map(|p| CheckpointFile { path: p.to_path_buf(), scenario_digest: setup.scenario.digest() });
    Ok(LearningFiles { checkpoint, resume })
}

/// The verified chain entry after `trials` trials of the log at `path` (None for 0 trials).
fn resume_entry(path: &std::path::Path, trials: u32) -> Result<Option<ChainEntry>, RunError> {
    if trials == 0 {
        return Ok(None);
    }
    let (entries, damage) = ChainLog::verify(path).map_err(|e| RunError::new(Exit::Input, e.to_string()))?;
    match entries.get(trials as usize - 1) {
        Some(e) => Ok(Some(e.clone())),
        None => Err(RunError::new(
            Exit::Input,
            damage.map_or_else(|| format!("{}: {} verified entries, {trials} needed", path.display(), entries.len()), |d| d.to_string()),
        )),
    }
}

/// "<exit code> <reason>" into `path` (best effort: the reason is on stderr too).
fn write_error(path: Option<&std::path::Path>, e: &RunError) {
    if let Some(p) = path {
        let _ = std::fs::write(p, format!("{} {}\n", e.exit.code(), e.message));
    }
}

/// Reads back what `write_error` wrote.
pub fn read_error(path: &std::path::Path) -> Option<RunError> {
    let text = std::fs::read_to_string(path).ok()?;
    let (code, message) = text.trim_end().split_once(' ')?;
    Some(RunError::new(Exit::from_code(code.parse().ok()?), message))
}

/// The controller node's observer: a line per trial on stdout, and in the metrics file.
pub struct MetricsLog {
    file: Option<std::fs::File>,
}

impl MetricsLog {
    pub fn create(path: Option<&std::path::Path>) -> Result<MetricsLog, FileError> {
        let file = match path {
            Some(p) => {
                let mut f = std::fs::File::create(p).map_err(|e| FileError::io("cannot create", p, e))?;
                writeln!(f, "{}", metrics_header()).map_err(|e| FileError::io("cannot write", p, e))?;
                Some(f)
            }
            None => None,
        };
        Ok(MetricsLog { file })
    }
}

impl Observer for MetricsLog {
    fn trial_ended(&mut self, _trial: u32, metrics: Option<&TrialMetrics>) -> Result<(), RunError> {
        if let Some(m) = metrics {
            println!("trial {:>3}: max position error {:.3e} m", m.trial, m.max_position_error());
            if let Some(f) = self.file.as_mut() {
                writeln!(f, "{}", metrics_row(m)).and_then(|()| f.flush()).map_err(|e| RunError::other(format!("metrics file: {e}")))?;
            }
        }
        Ok(())
    }
}

/// The controller node; `stop` as for [`plant_main`].
pub fn controller_main(args: &ControllerNodeArgs, stop: &Stop) -> ExitCode {
    let (setup, session) = match args.transport.load_node(&args.scenario, args.bundle.as_deref(), crate::lab::LabRole::Controller) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("controller-node: {e}");
            write_error(args.error_file.as_deref(), &RunError::new(Exit::Input, e.to_string()));
            return Exit::Input.into();
        }
    };
    let hold = args.life.hold(stop);
    let result = (|| -> Result<_, RunError> {
        let _hold = hold?;
        let mut log = MetricsLog::create(args.metrics.as_deref()).map_err(RunError::from)?;
        let mut transport = transport::open(&setup.scenario, Side::Controller, &session)?;
        let opts = NodeOptions {
            timeout: Duration::from_millis(setup.scenario.transport.timeout_ms),
            chaos: Chaos::new(args.chaos_seed, args.chaos_max_us),
            fault: args.fault,
            stop: stop.clone(),
            ..NodeOptions::default()
        };
        let files = learning_files(&setup, args.checkpoint.as_deref(), args.resume.as_deref())?;
        let report = drive_plant(&setup, transport.as_mut(), &opts, &files, &mut log);
        println!(
            "controller: {} trials, {} stale and {} foreign messages dropped, {} re-sent",
            report.outcome.trials, report.stale, report.foreign, report.resent
        );
        if let Some(w) = &report.unconfirmed {
            eprintln!("controller-node: warning: {w}");
        }
        if let Err(e) = write_link(args.link_report.as_deref(), &report.link()) {
            eprintln!("controller-node: {e}");
        }
        report.outcome.into_result()
    })();
    match result {
        Ok(_) => Exit::Done.into(),
        Err(e) => {
            eprintln!("controller-node: {}: {e}", if e.is_interruption() { "stopped" } else { "error" });
            write_error(args.error_file.as_deref(), &e);
            e.exit.into()
        }
    }
}
