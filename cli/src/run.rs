//! `quadhil run`: one scenario end to end into a run directory.

use crate::plots;
use crate::rundir::{IterationsFile, Summary, TraceFile};
use quadhil_bridge::args::TransportArgs;
use quadhil_bridge::fmu_host::fmu_path;
use quadhil_bridge::lockstep::NodeOptions;
use quadhil_bridge::supervise::{run_processes, NodePrograms, Nodes};
use quadhil_controller::learning::TrialMetrics;
use quadhil_scenario::{Setup, TransportKind};
use quadhil_sim::trace::{read_metrics, Table, TraceDigest};
use quadhil_sim::{exit, Learner, Observer, RunError};
use quadrotor::outputs::{PlantOutputs, COMMAND_COLUMNS};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

#[derive(clap::Args)]
pub struct RunArgs {
    /// Scenario file (TOML)
    pub file: PathBuf,
    /// Run directory (default: <output.dir>/<name>-<UTC timestamp>)
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// No progress bar; only the final line
    #[arg(long, short)]
    pub quiet: bool,
    /// One JSON object per line on stdout (per iteration, then the summary), for scripts
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub transport: TransportArgs,
}

enum Progress {
    Bar(indicatif::ProgressBar),
    Json,
    Quiet,
}

impl Progress {
    fn new(args: &RunArgs, iterations: u32) -> Progress {
        if args.json {
            return Progress::Json;
        }
        if args.quiet {
            return Progress::Quiet;
        }
        let bar = indicatif::ProgressBar::new(u64::from(iterations));
        let style = indicatif::ProgressStyle::with_template("{prefix} [{bar:30}] iteration {pos}/{len} {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> ");
        bar.set_style(style);
        bar.set_prefix("quadhil run");
        Progress::Bar(bar)
    }

    fn tick(&self, time: f64, last: Option<f64>) {
        if let Progress::Bar(b) = self {
            let last = last.map_or(String::new(), |e| format!(", last max |e| {e:.2e} m"));
            b.set_message(format!("t = {time:5.1} s{last}"));
        }
    }

    fn iteration(&self, m: &TrialMetrics) {
        match self {
            Progress::Bar(b) => {
                b.inc(1);
                b.println(format!("iteration {:>3}: max position error {:.3e} m", m.trial, m.max_position_error()));
            }
            Progress::Json => println!(
                "{}",
                serde_json::json!({"event": "iteration", "trial": m.trial, "max_position_error": m.max_position_error(), "max_abs": m.max_abs, "rms": m.rms})
            ),
            Progress::Quiet => {}
        }
    }

    fn finish(&self) {
        if let Progress::Bar(b) = self {
            b.finish_and_clear();
        }
    }
}

/// UTC time of day to name a run directory: 20261216-101146.
fn timestamp() -> String {
    let format = time::macros::format_description!("[year][month][day]-[hour][minute][second]");
    time::OffsetDateTime::now_utc().format(format).unwrap_or_else(|_| "now".into())
}

pub fn run(args: &RunArgs) -> ExitCode {
    // Everything is checked before anything is written.
    let setup = match args.transport.load(&args.file) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("quadhil: {e}");
            return ExitCode::from(2);
        }
    };
    let scenario = &setup.scenario;
    let dir = args.out.clone().unwrap_or_else(|| Path::new(&scenario.output.dir).join(format!("{}-{}", scenario.name, timestamp())));
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    let _ = ctrlc::set_handler(move || flag.store(true, Ordering::SeqCst));
    match execute(args, &setup, &dir, &stop) {
        Ok((summary, failure)) => {
            if args.json {
                println!(
                    "{}",
                    serde_json::json!({"event": "done", "run": dir, "verdict": summary.verdict, "final_max_position_error": summary.final_max_position_error, "trace_digest": summary.trace_digest})
                );
            } else if summary.iterations.is_empty() {
                println!("{}: no iteration completed over {} ({}); run directory {}", scenario.name, summary.transport, summary.verdict, dir.display());
            } else {
                println!(
                    "{}: {} over {}, final max position error {:.3e} m ({}); run directory {}",
                    scenario.name,
                    count(summary.iterations.len(), "iteration"),
                    summary.transport,
                    summary.final_max_position_error,
                    summary.verdict,
                    dir.display()
                );
            }
            if let Some(e) = failure {
                eprintln!("quadhil: {e}");
                eprintln!("quadhil: the run {}; what was done is in {}", summary.verdict, dir.display());
                return ExitCode::from(e.code);
            }
            if summary.verdict == crate::rundir::Verdict::Interrupted {
                eprintln!("quadhil: interrupted; what was done is in {}", dir.display());
                return ExitCode::from(exit::INTERRUPTED);
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("quadhil: {e}");
            if dir.exists() {
                eprintln!("quadhil: what was written is in {}", dir.display());
            }
            ExitCode::FAILURE
        }
    }
}

/// Runs the scenario into `dir`; the summary is written whatever happened, and the failure (a
/// divergence, a node's error) comes back with it.
fn execute(args: &RunArgs, setup: &Setup, dir: &Path, stop: &AtomicBool) -> Result<(Summary, Option<RunError>), String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    let scenario = &setup.scenario;
    let resolved = dir.join("scenario.toml");
    std::fs::write(&resolved, scenario.to_toml()).map_err(|e| format!("{}: {e}", resolved.display()))?;
    let start = Instant::now();
    let progress = Progress::new(args, scenario.learning.iterations);
    let outcome = match scenario.transport.kind {
        TransportKind::Direct => direct(setup, dir, &progress, stop)?,
        TransportKind::InProcess => in_process(setup, dir, &progress, stop)?,
        TransportKind::Iceoryx2 | TransportKind::Zenoh => across_processes(args, setup, &resolved, dir, &progress)?,
    };
    progress.finish();
    let complete = !outcome.interrupted && outcome.failure.is_none();
    let digest = complete.then_some(outcome.digest);
    let summary = Summary::new(scenario, &outcome.metrics, start.elapsed().as_secs_f64(), digest, outcome.interrupted, outcome.failure.as_ref());
    summary.write(dir)?;
    if !outcome.metrics.is_empty() {
        // A plotting failure must not cost the results: say so, and `quadhil plot` can redo them.
        if let Err(e) = plots::plot_run(dir) {
            eprintln!("quadhil: plots skipped: {e}");
        }
    }
    Ok((summary, outcome.failure))
}

struct Outcome {
    metrics: Vec<TrialMetrics>,
    digest: String,
    interrupted: bool,
    failure: Option<RunError>,
}

/// The controller's side of a run in this process: iterations.csv, progress, Ctrl-C.
struct Iterations<'a> {
    file: IterationsFile,
    progress: &'a Progress,
    stop: &'a AtomicBool,
    last: Option<f64>,
}

impl Observer for Iterations<'_> {
    fn state(&mut self, _trial: u32, step: u64, time: f64, _outputs: &PlantOutputs) -> Result<(), RunError> {
        if step.is_multiple_of(2000) {
            self.progress.tick(time, self.last);
        }
        Ok(())
    }

    fn trial_ended(&mut self, _trial: u32, metrics: Option<&TrialMetrics>) -> Result<(), RunError> {
        if let Some(m) = metrics {
            self.file.add(m).map_err(RunError::other)?;
            self.progress.iteration(m);
            self.last = Some(m.max_position_error());
        }
        Ok(())
    }

    fn should_stop(&mut self) -> bool {
        self.stop.load(Ordering::SeqCst)
    }
}

/// The plant's side of a direct run: the digest of every sample and the per-iteration traces.
struct Traces<'a> {
    setup: &'a Setup,
    dir: &'a Path,
    digest: TraceDigest,
    file: Option<TraceFile>,
    decimation: u64,
    pending: Option<(f64, PlantOutputs)>,
}

impl Observer for Traces<'_> {
    fn trial_started(&mut self, trial: u32) -> Result<(), RunError> {
        self.file = Some(TraceFile::create(self.dir, trial, &self.setup.trajectory).map_err(RunError::other)?);
        Ok(())
    }

    fn state(&mut self, _trial: u32, step: u64, time: f64, outputs: &PlantOutputs) -> Result<(), RunError> {
        self.digest.add_state(time, outputs);
        self.pending = step.is_multiple_of(self.decimation).then_some((time, *outputs));
        Ok(())
    }

    fn command(&mut self, _trial: u32, _step: u64, command: &[f64; 4]) -> Result<(), RunError> {
        self.digest.add_command(command);
        if let (Some((time, outputs)), Some(file)) = (self.pending.take(), self.file.as_mut()) {
            file.row(time, &outputs, command).map_err(RunError::other)?;
        }
        Ok(())
    }

    fn trial_ended(&mut self, _trial: u32, _metrics: Option<&TrialMetrics>) -> Result<(), RunError> {
        self.finish()
    }
}

impl Traces<'_> {
    fn finish(&mut self) -> Result<(), RunError> {
        match self.file.take() {
            Some(f) => f.finish().map_err(RunError::other),
            None => Ok(()),
        }
    }
}

/// Both observers of a run whose plant and controller share this thread.
struct Both<'a, 'b>(&'a mut Traces<'b>, &'a mut Iterations<'b>);

impl Observer for Both<'_, '_> {
    fn trial_started(&mut self, trial: u32) -> Result<(), RunError> {
        self.0.trial_started(trial)?;
        self.1.trial_started(trial)
    }
    fn state(&mut self, trial: u32, step: u64, time: f64, outputs: &PlantOutputs) -> Result<(), RunError> {
        self.0.state(trial, step, time, outputs)?;
        self.1.state(trial, step, time, outputs)
    }
    fn command(&mut self, trial: u32, step: u64, command: &[f64; 4]) -> Result<(), RunError> {
        self.0.command(trial, step, command)?;
        self.1.command(trial, step, command)
    }
    fn trial_ended(&mut self, trial: u32, metrics: Option<&TrialMetrics>) -> Result<(), RunError> {
        self.0.trial_ended(trial, metrics)?;
        self.1.trial_ended(trial, metrics)
    }
    fn should_stop(&mut self) -> bool {
        self.1.should_stop()
    }
}

fn iterations<'a>(dir: &Path, progress: &'a Progress, stop: &'a AtomicBool) -> Result<Iterations<'a>, String> {
    Ok(Iterations { file: IterationsFile::create(dir)?, progress, stop, last: None })
}

/// Mode direct: the dynamics in this thread, no FMI.
fn direct(setup: &Setup, dir: &Path, progress: &Progress, stop: &AtomicBool) -> Result<Outcome, String> {
    let mut traces = Traces { setup, dir, digest: TraceDigest::default(), file: None, decimation: u64::from(setup.scenario.output.decimation), pending: None };
    let mut iters = iterations(dir, progress, stop)?;
    let mut controller = setup.controller();
    let l = &setup.scenario.learning;
    let mut learner = Learner::new(&mut controller, l.iterations, l.epsilon);
    let mut outcome = quadhil_sim::run(&mut setup.direct_plant(), &mut learner, setup.timing(), &mut Both(&mut traces, &mut iters));
    // An interrupted or failed trial's trace stays on disk as far as it went.
    if let Err(e) = traces.finish() {
        outcome.failure.get_or_insert(e);
    }
    Ok(Outcome { metrics: outcome.metrics, digest: traces.digest.hex(), interrupted: outcome.interrupted, failure: outcome.failure })
}

/// Mode in-process: the FMU in a plant thread, the controller here, the lockstep over channels.
fn in_process(setup: &Setup, dir: &Path, progress: &Progress, stop: &AtomicBool) -> Result<Outcome, String> {
    quadhil_bridge::log_sink::install("quadhil");
    let fmu = fmu_path(None)?;
    let opts = NodeOptions { timeout: Duration::from_millis(setup.scenario.transport.timeout_ms), chaos: None, fault: None };
    let mut iters = iterations(dir, progress, stop)?;
    let outcome = quadhil_bridge::in_process::run(setup, &fmu, Some(&dir.join("trace.csv")), &opts, &opts, &mut iters);
    split_trace(setup, dir)?;
    let controller = outcome.controller.outcome;
    // When the controller was interrupted the plant gave up waiting: that is no failure of its own.
    let plant_failure = outcome.plant.failure.filter(|_| !controller.interrupted);
    let failure = first_cause(controller.failure, plant_failure);
    Ok(Outcome { metrics: controller.metrics, digest: outcome.plant.digest, interrupted: controller.interrupted, failure })
}

/// Plant node and controller node as two processes; their files become the run directory's.
fn across_processes(args: &RunArgs, setup: &Setup, resolved: &Path, dir: &Path, progress: &Progress) -> Result<Outcome, String> {
    let session = if args.transport.session == "default" { format!("run-{}", std::process::id()) } else { args.transport.session.clone() };
    // The nodes are this executable's own hidden subcommands: nothing else needs building.
    let nodes = Nodes {
        programs: NodePrograms::this_executable()?,
        scenario_file: resolved,
        session: &session,
        timeout: Duration::from_millis(setup.scenario.transport.timeout_ms),
        fmu: None,
        out: dir,
        plant_extra: vec![],
        controller_extra: vec![],
    };
    let code = run_processes(&nodes)?;
    let metrics_file = dir.join("metrics.csv");
    let metrics = if metrics_file.is_file() { read_metrics(&metrics_file)? } else { Vec::new() };
    let mut file = IterationsFile::create(dir)?;
    for m in &metrics {
        file.add(m)?;
        progress.iteration(m);
    }
    split_trace(setup, dir)?;
    let digest = std::fs::read_to_string(dir.join("digest.txt")).unwrap_or_default().trim().to_string();
    let said = |node: &str| quadhil_bridge::node::read_error(&dir.join(format!("{node}.error")));
    let failure = (code != 0).then(|| {
        first_cause(said("controller"), said("plant"))
            .unwrap_or_else(|| RunError { code, message: format!("the plant and controller nodes failed (worst exit code {code}; their messages are above)") })
    });
    Ok(Outcome { metrics, digest, interrupted: false, failure })
}

/// Of the two sides' failures, the one that says what happened: a divergence (or a refusal)
/// over the other side's report of its peer stopping.
fn first_cause(controller: Option<RunError>, plant: Option<RunError>) -> Option<RunError> {
    match (controller, plant) {
        (_, Some(p)) if p.is_divergence() => Some(p),
        (Some(c), _) => Some(c),
        (None, p) => p,
    }
}

/// The plant's combined trace.csv into traces/iteration-NNN.csv with the reference added, read
/// by column name.
fn split_trace(setup: &Setup, dir: &Path) -> Result<(), String> {
    let path = dir.join("trace.csv");
    if !path.is_file() {
        return Ok(());
    }
    let table = Table::read(&path)?;
    let (trial_col, time_col) = (table.column("trial")?, table.column("time")?);
    let outputs = table.columns_of(PlantOutputs::columns())?;
    let commands = table.columns_of(COMMAND_COLUMNS)?;
    let mut current: Option<(u32, TraceFile)> = None;
    for row in &table.rows {
        let trial = row[trial_col] as u32;
        if current.as_ref().is_none_or(|(t, _)| *t != trial) {
            if let Some((_, f)) = current.take() {
                f.finish()?;
            }
            current = Some((trial, TraceFile::create(dir, trial, &setup.trajectory)?));
        }
        let state = PlantOutputs::from_array(&std::array::from_fn(|k| row[outputs[k]]));
        let cmd = std::array::from_fn(|k| row[commands[k]]);
        if let Some((_, f)) = current.as_mut() {
            f.row(row[time_col], &state, &cmd)?;
        }
    }
    if let Some((_, f)) = current {
        f.finish()?;
    }
    Ok(())
}

/// "1 iteration", "7 iterations".
pub fn count(n: usize, noun: &str) -> String {
    format!("{n} {noun}{}", if n == 1 { "" } else { "s" })
}
