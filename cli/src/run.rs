//! `quadhil run`: one scenario end to end into a run directory.

use crate::plots;
use crate::rundir::{IterationsFile, Summary, TraceFile};
use quadhil_bridge::args::{ControllerKind, TransportArgs, EXTERNAL_WAIT};
use quadhil_bridge::fmu_host::fmu_path;
use quadhil_bridge::lockstep::{LearningFiles, NodeOptions};
use quadhil_bridge::pacing::{DeadlineReport, PacingArgs};
use quadhil_bridge::supervise::{run_processes, NodePrograms, Nodes};
use quadhil_controller::learning::TrialMetrics;
use quadhil_scenario::{Setup, TransportKind};
use quadhil_sim::checkpoint::{Checkpoint, CheckpointFile};
use quadhil_sim::trace::{hex, read_metrics, ChainLog, Table, TraceWriter, MEASURED_SUFFIX};
use quadhil_sim::{exit, Learner, Observer, RunError, Sample};
use quadrotor::outputs::{PlantOutputs, COMMAND_COLUMNS};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

#[derive(clap::Args)]
pub struct RunArgs {
    /// Scenario file (TOML); several run at once (one run directory each in --out, and a table)
    #[arg(required = true, num_args = 1..)]
    pub files: Vec<PathBuf>,
    /// Run directory (default: <output.dir>/<name>-<UTC timestamp>); with several files, the
    /// directory that holds their runs and the table
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// With several files: runs at once (default: one per core for direct runs, else 1)
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=64))]
    pub jobs: Option<u32>,
    #[command(flatten)]
    pub show: Show,
    /// Whose controller flies the plant (external: only the plant node is started; needs
    /// --transport zenoh or iceoryx2)
    #[arg(long, value_enum, default_value_t)]
    pub controller: ControllerKind,
    #[command(flatten)]
    pub pacing: PacingArgs,
    /// Fly a fleet: N plant/controller pairs at once, each its own run in vehicles/vK/ on
    /// session <session>/vK (zenoh through one router, or peer to peer on ports + K)
    #[arg(long, value_name = "N")]
    pub vehicles: Option<u32>,
    /// With --vehicles: vehicle K's sensor and gust seeds are the scenario's + K x this
    #[arg(long, default_value_t = 1, requires = "vehicles")]
    pub seed_stride: u64,
    /// The plant node publishes telemetry on a zenoh session of its own listening here (what
    /// iceoryx2 runs need to be watched; zenoh runs publish on their own session anyway)
    #[arg(long, value_name = "ENDPOINT")]
    pub telemetry_listen: Option<String>,
    #[command(flatten)]
    pub transport: TransportArgs,
}

/// How a run's nodes are launched: the session, the plant's pacing, whose controller.
#[derive(Clone, Debug, Default)]
pub struct Launch {
    pub session: String,
    pub pacing: PacingArgs,
    pub controller: ControllerKind,
    pub telemetry_listen: Option<String>,
}

/// How a run reports as it goes, and which of its output files it writes.
#[derive(Clone, Copy, Debug, Default, clap::Args)]
pub struct Show {
    /// No progress bar; only the final line
    #[arg(long, short)]
    pub quiet: bool,
    /// One JSON object per line on stdout (per iteration, then the summary), for scripts
    #[arg(long)]
    pub json: bool,
    /// No trace files (traces/iteration-NNN.csv, trace.csv); the trace digest is computed all the same
    #[arg(long)]
    pub no_traces: bool,
    /// No plots at the end (`quadhil plot RUN` draws them later)
    #[arg(long)]
    pub no_plots: bool,
}

#[derive(clap::Args)]
pub struct ResumeArgs {
    /// The run directory of an interrupted or failed run
    pub run: PathBuf,
    #[command(flatten)]
    pub show: Show,
    /// Names the topics of a cross-process run (default: one of its own)
    #[arg(long, default_value = "default")]
    pub session: String,
}

/// Where a run starts: from nothing, or after the complete trials of an earlier one.
pub struct Start {
    /// Complete trials, their metrics, the learning after them, the digest chain after them.
    pub trials: u32,
    pub metrics: Vec<TrialMetrics>,
    pub checkpoint: Option<Checkpoint>,
    pub chain: [u8; 32],
}

impl Start {
    fn fresh() -> Start {
        Start { trials: 0, metrics: vec![], checkpoint: None, chain: [0; 32] }
    }
}

/// The files of a run directory that a resume reads.
const LEARNING: &str = "learning.bin";
const CHAIN: &str = "digest-chain.txt";

enum Progress {
    Bar(indicatif::ProgressBar),
    Json,
    Quiet,
}

impl Progress {
    fn new(show: Show, iterations: u32, done: u32) -> Progress {
        if show.json {
            return Progress::Json;
        }
        if show.quiet {
            return Progress::Quiet;
        }
        let bar = indicatif::ProgressBar::new(u64::from(iterations));
        bar.set_position(u64::from(done));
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
pub fn timestamp() -> String {
    let format = time::macros::format_description!("[year][month][day]-[hour][minute][second]");
    time::OffsetDateTime::now_utc().format(format).unwrap_or_else(|_| "now".into())
}

pub fn run(args: &RunArgs) -> ExitCode {
    if args.files.len() > 1 {
        return run_files(args);
    }
    let Some(file) = args.files.first() else { return ExitCode::from(exit::INPUT) };
    // Everything is checked before anything is written.
    let setup = match args.transport.load(file) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("quadhil: {e}");
            return ExitCode::from(exit::INPUT);
        }
    };
    let scenario = &setup.scenario;
    let cross_process = matches!(scenario.transport.kind, TransportKind::Iceoryx2 | TransportKind::Zenoh);
    let refuse = |e: String| {
        eprintln!("quadhil: {e}");
        ExitCode::from(exit::INPUT)
    };
    if let Err(e) = args.pacing.pacing() {
        return refuse(e);
    }
    if args.pacing.real_time.is_some() && scenario.transport.kind == TransportKind::Direct {
        return refuse("--real-time paces a plant node: use --transport in-process, iceoryx2 or zenoh".into());
    }
    if args.telemetry_listen.is_some() && !cross_process {
        return refuse("--telemetry-listen is the plant node's: use --transport zenoh or iceoryx2".into());
    }
    if args.telemetry_listen.is_some() && args.vehicles.is_some() {
        return refuse(
            "--telemetry-listen with --vehicles: the vehicles' plants cannot share one endpoint (fleets over zenoh publish on their sessions)".into(),
        );
    }
    if args.vehicles.is_some() && !cross_process {
        return refuse("--vehicles runs plant and controller nodes: use --transport zenoh (or iceoryx2)".into());
    }
    if args.vehicles.is_some_and(|n| !(1..=crate::fleet::MAX_VEHICLES).contains(&n)) {
        return refuse(format!("--vehicles: want 1 to {}", crate::fleet::MAX_VEHICLES));
    }
    if args.controller == ControllerKind::External && !cross_process {
        return refuse("--controller external needs a transport another process can reach: --transport zenoh or iceoryx2".into());
    }
    let dir = args.out.clone().unwrap_or_else(|| Path::new(&scenario.output.dir).join(format!("{}-{}", scenario.name, timestamp())));
    if let Err(e) = std::fs::create_dir_all(&dir).and_then(|()| std::fs::write(dir.join("scenario.toml"), scenario.to_toml())) {
        eprintln!("quadhil: cannot write {}: {e}", dir.display());
        return ExitCode::FAILURE;
    }
    // A run directory given again with --out starts clean: no trace of an older run survives.
    let start = Start::fresh();
    if let Err(e) = truncate_run(&dir, &start) {
        eprintln!("quadhil: {e}");
        return ExitCode::FAILURE;
    }
    let launch = Launch {
        session: args.transport.session.clone(),
        pacing: args.pacing.clone(),
        controller: args.controller,
        telemetry_listen: args.telemetry_listen.clone(),
    };
    if let Some(n) = args.vehicles {
        return crate::fleet::run_fleet(&setup, &dir, n, args.seed_stride, &launch);
    }
    go(&setup, &dir, args.show, &launch, start)
}

/// `quadhil run A.toml B.toml ...`: every file checked first, then all run (`--jobs` at once),
/// each in --out/<index>-<name>, with the table of sweep.csv beside them.
fn run_files(args: &RunArgs) -> ExitCode {
    let refuse = |e: String| {
        eprintln!("quadhil: {e}");
        ExitCode::from(exit::INPUT)
    };
    if args.vehicles.is_some() || args.controller == ControllerKind::External || args.telemetry_listen.is_some() || args.pacing.real_time.is_some() {
        return refuse("several scenario files run as plain runs: --vehicles, --controller external, --telemetry-listen and --real-time take one file".into());
    }
    let mut setups = Vec::new();
    for file in &args.files {
        match args.transport.load(file) {
            Ok(s) => setups.push((file, s)),
            Err(e) => return refuse(e.to_string()),
        }
    }
    let dir = args.out.clone().unwrap_or_else(|| Path::new("runs").join(format!("batch-{}", timestamp())));
    let mut runs = Vec::new();
    for (i, (file, setup)) in setups.into_iter().enumerate() {
        let rdir = dir.join(format!("{i:03}-{}", setup.scenario.name));
        if let Err(e) = std::fs::create_dir_all(&rdir).and_then(|()| std::fs::write(rdir.join("scenario.toml"), setup.scenario.to_toml())) {
            return refuse(format!("cannot write {}: {e}", rdir.display()));
        }
        runs.push(crate::sweep::Planned { setup, dir: rdir, values: vec![("file".to_string(), file.display().to_string())] });
    }
    let direct = runs.iter().all(|r| r.setup.scenario.transport.kind == TransportKind::Direct);
    let jobs = args.jobs.map_or_else(|| crate::sweep::default_jobs(direct), |j| j as usize);
    let show = Show { quiet: true, ..args.show };
    crate::sweep::report(&dir, "batch", runs, jobs, show)
}

/// One fresh run of `setup` into `dir` (its scenario.toml written), as `quadhil run` does it
/// after its checks: what each vehicle of a fleet is.
pub fn execute_fresh(setup: &Setup, dir: &Path, show: Show, launch: &Launch, stop: &AtomicBool) -> Result<(Summary, Option<RunError>), String> {
    let start = Start::fresh();
    truncate_run(dir, &start)?;
    execute(setup, dir, show, launch, stop, start)
}

/// `quadhil resume RUN`: continues an interrupted or failed run after its last complete trial,
/// with the scenario it ran; it ends with the digest and tables an uninterrupted run would have.
pub fn resume(args: &ResumeArgs) -> ExitCode {
    let prepared = (|| -> Result<(Setup, Start), (u8, String)> {
        let input = |e: String| (exit::INPUT, e);
        let setup = Setup::load(&args.run.join("scenario.toml"), &Default::default()).map_err(|e| input(e.to_string()))?;
        let start = resume_point(&setup, &args.run).map_err(input)?;
        truncate_run(&args.run, &start).map_err(|e| (exit::OTHER, e))?;
        Ok((setup, start))
    })();
    match prepared {
        Ok((setup, start)) => {
            if !args.show.json && !args.show.quiet {
                println!(
                    "resuming {} after {} of {}",
                    args.run.display(),
                    count(start.trials as usize, "complete iteration"),
                    setup.scenario.learning.iterations
                );
            }
            go(&setup, &args.run, args.show, &Launch { session: args.session.clone(), ..Launch::default() }, start)
        }
        Err((code, e)) => {
            eprintln!("quadhil: cannot resume {}: {e}", args.run.display());
            ExitCode::from(code)
        }
    }
}

/// What an earlier run left: its checkpoint (the learning after its last complete trial), the
/// digest chain then, and the metrics of those trials.
fn resume_point(setup: &Setup, dir: &Path) -> Result<Start, String> {
    let learning = dir.join(LEARNING);
    let checkpoint = if learning.is_file() { Some(Checkpoint::read(&learning, setup.steps)?) } else { None };
    if let Some(c) = &checkpoint {
        if c.scenario_digest != setup.scenario.digest() {
            return Err(format!("{} belongs to another scenario than {}", learning.display(), dir.join("scenario.toml").display()));
        }
    }
    let trials = checkpoint.as_ref().map_or(0, |c| c.trials);
    let chain = ChainLog::read(&dir.join(CHAIN), trials)?;
    // iterations.csv, or the controller node's metrics.csv when the launcher did not live to copy it.
    let read = |name: &str| -> Result<Vec<TrialMetrics>, String> {
        let p = dir.join(name);
        Ok(if p.is_file() { read_metrics(&p)?.into_iter().filter(|m| m.trial < trials).collect() } else { vec![] })
    };
    let mut metrics = read("iterations.csv")?;
    if metrics.len() < trials as usize {
        metrics = read("metrics.csv")?;
    }
    let iterations = dir.join("iterations.csv");
    if metrics.len() != trials as usize || metrics.iter().enumerate().any(|(k, m)| m.trial as usize != k) {
        return Err(format!("{} holds {} of the {trials} complete iterations the checkpoint has", iterations.display(), metrics.len()));
    }
    Ok(Start { trials, metrics, checkpoint, chain })
}

/// Removes from a run directory what trials after the resume point left: their iterations,
/// traces, trace rows and digest chain lines. What the resumed run writes then follows on.
fn truncate_run(dir: &Path, start: &Start) -> Result<(), String> {
    let mut file = IterationsFile::create(dir)?;
    for m in &start.metrics {
        file.add(m)?;
    }
    for (trial, path) in crate::rundir::traces(dir) {
        if trial >= start.trials {
            std::fs::remove_file(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        }
    }
    let trace = dir.join("trace.csv");
    if trace.is_file() {
        let text = std::fs::read_to_string(&trace).map_err(|e| format!("{}: {e}", trace.display()))?;
        let mut kept: Vec<&str> = text.lines().take(1).collect();
        kept.extend(text.lines().skip(1).filter(|l| l.split(',').next().and_then(|t| t.parse::<u32>().ok()).is_some_and(|t| t < start.trials)));
        std::fs::write(&trace, kept.join("\n") + "\n").map_err(|e| format!("{}: {e}", trace.display()))?;
    }
    let chain = dir.join(CHAIN);
    if chain.is_file() {
        let text = std::fs::read_to_string(&chain).map_err(|e| format!("{}: {e}", chain.display()))?;
        let kept: Vec<&str> = text.lines().filter(|l| l.split(' ').next().and_then(|n| n.parse::<u32>().ok()).is_some_and(|n| n <= start.trials)).collect();
        std::fs::write(&chain, kept.iter().map(|l| format!("{l}\n")).collect::<String>()).map_err(|e| format!("{}: {e}", chain.display()))?;
    }
    for stale in ["summary.json", "metrics.csv", "digest.txt", "plant.error", "controller.error"] {
        let _ = std::fs::remove_file(dir.join(stale));
    }
    if start.trials == 0 {
        let _ = std::fs::remove_file(dir.join(LEARNING));
    }
    Ok(())
}

/// Runs (or continues) the scenario into `dir` and reports.
fn go(setup: &Setup, dir: &Path, show: Show, launch: &Launch, start: Start) -> ExitCode {
    let scenario = &setup.scenario;
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    let _ = ctrlc::set_handler(move || flag.store(true, Ordering::SeqCst));
    match execute(setup, dir, show, launch, &stop, start) {
        Ok((summary, failure)) => {
            if show.json {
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
                eprintln!("quadhil: the run {}; what was done is in {} (`quadhil resume` continues it)", summary.verdict, dir.display());
                return ExitCode::from(e.code);
            }
            if summary.verdict == crate::rundir::Verdict::Interrupted {
                eprintln!("quadhil: interrupted; what was done is in {} (`quadhil resume` continues it)", dir.display());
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

/// Runs the scenario into `dir` (its scenario.toml is written); the summary is written whatever
/// happened, and the failure (a divergence, a node's error) comes back with it.
fn execute(setup: &Setup, dir: &Path, show: Show, launch: &Launch, stop: &AtomicBool, start: Start) -> Result<(Summary, Option<RunError>), String> {
    let scenario = &setup.scenario;
    let began = Instant::now();
    let progress = Progress::new(show, scenario.learning.iterations, start.trials);
    let mut metrics = start.metrics.clone();
    let done = metrics.last().is_some_and(|m| scenario.learning.epsilon.is_some_and(|eps| m.max_position_error() <= eps))
        || start.trials >= scenario.learning.iterations;
    let outcome = if done {
        // The earlier run had finished its learning: nothing is left but the summary.
        Outcome { metrics: vec![], digest: hex(&start.chain), interrupted: false, failure: None, deadlines: None, link: None, singularity: None }
    } else {
        match scenario.transport.kind {
            TransportKind::Direct => direct(setup, dir, &progress, stop, &start, show.no_traces)?,
            TransportKind::InProcess => in_process(setup, dir, &progress, stop, &start, launch, show.no_traces)?,
            TransportKind::Iceoryx2 | TransportKind::Zenoh => across_processes(setup, launch, dir, &progress, &start, show.no_traces)?,
        }
    };
    progress.finish();
    metrics.extend(outcome.metrics);
    let complete = !outcome.interrupted && outcome.failure.is_none();
    let digest = complete.then_some(outcome.digest);
    let mut summary = Summary::new(scenario, &metrics, began.elapsed().as_secs_f64(), digest, outcome.interrupted, outcome.failure.as_ref());
    summary.controller = launch.controller;
    summary.deadlines = outcome.deadlines;
    summary.link = outcome.link;
    if let Some(s) = outcome.singularity {
        eprintln!("quadhil: warning: {s}");
        summary.warnings.push(s.to_string());
    }
    summary.write(dir)?;
    if !metrics.is_empty() && !show.no_plots {
        // A plotting failure must not cost the results: say so, and `quadhil plot` can redo them.
        if let Err(e) = plots::plot_run(dir) {
            eprintln!("quadhil: plots skipped: {e}");
        }
    }
    Ok((summary, outcome.failure))
}

/// The learning files of a run in `dir`, resuming from `start`.
fn learning_files(setup: &Setup, dir: &Path, start: &Start) -> LearningFiles {
    LearningFiles {
        checkpoint: Some(CheckpointFile { path: dir.join(LEARNING), scenario_digest: setup.scenario.digest() }),
        resume: start.checkpoint.clone(),
        last: start.metrics.last().cloned(),
    }
}

/// The plant's trace of a run in `dir`: the digest (continued from `start`) with its chain
/// logged after each trial, and the combined CSV at `csv` if given.
fn plant_trace(setup: &Setup, dir: &Path, csv: Option<&Path>, start: &Start) -> Result<TraceWriter, String> {
    let mut trace = TraceWriter::resume(csv, setup.scenario.output.decimation, start.trials, start.chain)?;
    trace.log_chain(ChainLog::new(&dir.join(CHAIN)));
    Ok(trace)
}

struct Outcome {
    metrics: Vec<TrialMetrics>,
    digest: String,
    interrupted: bool,
    failure: Option<RunError>,
    /// A paced run's deadlines.
    deadlines: Option<DeadlineReport>,
    link: Option<crate::rundir::LinkSummary>,
    /// Where the run first reached the singularity (runs whose runner is in this process).
    singularity: Option<quadhil_sim::Singularity>,
}

/// The controller's side of a run in this process: iterations.csv, progress, Ctrl-C.
struct Iterations<'a> {
    file: IterationsFile,
    progress: &'a Progress,
    stop: &'a AtomicBool,
    last: Option<f64>,
}

impl Observer for Iterations<'_> {
    fn state(&mut self, _trial: u32, step: u64, time: f64, _sample: &Sample) -> Result<(), RunError> {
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
/// The simulation's thread only copies each step into a batch; a writer thread hashes the samples
/// (in order: the digest is the same as in one thread) and formats the CSV files, so the output
/// runs on the second core while the first flies.
struct Traces {
    /// Steps not yet handed to the writer.
    batch: Vec<TraceRow>,
    pending: Option<(u32, u64, f64, Sample)>,
    to_writer: Option<std::sync::mpsc::SyncSender<TraceEvent>>,
    writer: Option<std::thread::JoinHandle<Result<TraceWriter, String>>>,
}

/// One step as the trace records it.
struct TraceRow {
    trial: u32,
    step: u64,
    time: f64,
    sample: Sample,
    command: [f64; 4],
}

enum TraceEvent {
    TrialStarted(u32),
    Rows(Vec<TraceRow>),
    TrialEnded,
}

/// Steps per batch: about 1 MB, a few hand-overs per trial.
const TRACE_BATCH: usize = 4096;

impl Traces {
    /// Starts the writer: `digest` hashes every step, and unless `files` is false every
    /// `decimation`th step goes to traces/iteration-NNN.csv.
    fn start(setup: &Setup, dir: &Path, mut digest: TraceWriter, files: bool) -> Traces {
        let (tx, rx) = std::sync::mpsc::sync_channel::<TraceEvent>(4);
        let (dir, trajectory, decimation) = (dir.to_path_buf(), setup.trajectory.clone(), u64::from(setup.scenario.output.decimation));
        let writer = std::thread::spawn(move || -> Result<TraceWriter, String> {
            let mut file: Option<TraceFile> = None;
            for event in rx {
                match event {
                    TraceEvent::TrialStarted(trial) => {
                        if files {
                            file = Some(TraceFile::create(&dir, trial, &trajectory)?);
                        }
                    }
                    TraceEvent::Rows(rows) => {
                        for r in rows {
                            digest.record_state(r.trial, r.step, r.time, &r.sample)?;
                            digest.record_command(&r.command)?;
                            if let Some(f) = file.as_mut().filter(|_| r.step.is_multiple_of(decimation)) {
                                f.row(r.time, &r.sample, &r.command)?;
                            }
                        }
                    }
                    TraceEvent::TrialEnded => {
                        digest.end_trial()?;
                        if let Some(f) = file.take() {
                            f.finish()?;
                        }
                    }
                }
            }
            // A trial cut short (interrupted, failed) keeps its file as far as it went.
            if let Some(f) = file.take() {
                f.finish()?;
            }
            Ok(digest)
        });
        Traces { batch: Vec::with_capacity(TRACE_BATCH), pending: None, to_writer: Some(tx), writer: Some(writer) }
    }

    fn send(&mut self, event: TraceEvent) -> Result<(), RunError> {
        let sent = self.to_writer.as_ref().is_some_and(|tx| tx.send(event).is_ok());
        if sent {
            return Ok(());
        }
        // The writer stopped: its error says why.
        Err(RunError::other(self.join().err().unwrap_or_else(|| "the trace writer stopped".into())))
    }

    fn flush(&mut self) -> Result<(), RunError> {
        if self.batch.is_empty() {
            return Ok(());
        }
        let rows = std::mem::replace(&mut self.batch, Vec::with_capacity(TRACE_BATCH));
        self.send(TraceEvent::Rows(rows))
    }

    /// Hands over what is left, waits for the writer, and returns the digest.
    fn finish(&mut self) -> Result<TraceWriter, String> {
        self.flush().map_err(|e| e.message)?;
        self.join()
    }

    fn join(&mut self) -> Result<TraceWriter, String> {
        self.to_writer = None;
        match self.writer.take().map(std::thread::JoinHandle::join) {
            Some(Ok(result)) => result,
            Some(Err(_)) => Err("the trace writer panicked".into()),
            None => Err("the trace writer already stopped".into()),
        }
    }
}

impl Observer for Traces {
    fn trial_started(&mut self, trial: u32) -> Result<(), RunError> {
        self.flush()?;
        self.send(TraceEvent::TrialStarted(trial))
    }

    fn state(&mut self, trial: u32, step: u64, time: f64, sample: &Sample) -> Result<(), RunError> {
        self.pending = Some((trial, step, time, *sample));
        Ok(())
    }

    fn command(&mut self, _trial: u32, _step: u64, command: &[f64; 4]) -> Result<(), RunError> {
        if let Some((trial, step, time, sample)) = self.pending.take() {
            self.batch.push(TraceRow { trial, step, time, sample, command: *command });
            if self.batch.len() >= TRACE_BATCH {
                self.flush()?;
            }
        }
        Ok(())
    }

    fn trial_ended(&mut self, _trial: u32, _metrics: Option<&TrialMetrics>) -> Result<(), RunError> {
        self.flush()?;
        self.send(TraceEvent::TrialEnded)
    }
}

/// Both observers of a run whose plant and controller share this thread.
struct Both<'a, 'b>(&'a mut Traces, &'a mut Iterations<'b>);

impl Observer for Both<'_, '_> {
    fn trial_started(&mut self, trial: u32) -> Result<(), RunError> {
        self.0.trial_started(trial)?;
        self.1.trial_started(trial)
    }
    fn state(&mut self, trial: u32, step: u64, time: f64, sample: &Sample) -> Result<(), RunError> {
        self.0.state(trial, step, time, sample)?;
        self.1.state(trial, step, time, sample)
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
    Ok(Iterations { file: IterationsFile::append(dir)?, progress, stop, last: None })
}

/// Mode direct: the dynamics in this thread, no FMI.
fn direct(setup: &Setup, dir: &Path, progress: &Progress, stop: &AtomicBool, start: &Start, no_traces: bool) -> Result<Outcome, String> {
    let mut traces = Traces::start(setup, dir, plant_trace(setup, dir, None, start)?, !no_traces);
    let mut iters = iterations(dir, progress, stop)?;
    let mut controller = setup.controller();
    let files = learning_files(setup, dir, start);
    if let Some(c) = &files.resume {
        controller.restore(c.trials, c.learned.clone())?;
    }
    let l = &setup.scenario.learning;
    let mut learner = Learner::new(&mut controller, l.iterations, l.epsilon);
    learner.checkpoint = files.checkpoint.clone();
    if let Some(last) = &files.last {
        learner.stop_after(last);
    }
    let mut outcome = quadhil_sim::run(&mut setup.direct_plant(), &mut learner, setup.timing(), Some(&setup.trajectory), &mut Both(&mut traces, &mut iters));
    // An interrupted or failed trial's trace stays on disk as far as it went.
    let digest = match traces.finish() {
        Ok(writer) => writer.digest.hex(),
        Err(e) => {
            outcome.failure.get_or_insert(RunError::other(e));
            String::new()
        }
    };
    Ok(Outcome {
        metrics: outcome.metrics,
        digest,
        interrupted: outcome.interrupted,
        failure: outcome.failure,
        deadlines: None,
        link: None,
        singularity: outcome.singularity,
    })
}

/// Mode in-process: the FMU in a plant thread, the controller here, the lockstep over channels.
fn in_process(setup: &Setup, dir: &Path, progress: &Progress, stop: &AtomicBool, start: &Start, launch: &Launch, no_traces: bool) -> Result<Outcome, String> {
    quadhil_bridge::log_sink::install("quadhil");
    let fmu = fmu_path(None)?;
    let opts = NodeOptions { timeout: Duration::from_millis(setup.scenario.transport.timeout_ms), ..NodeOptions::default() };
    let plant_opts = NodeOptions { pacing: launch.pacing.pacing()?, ..opts.clone() };
    let mut iters = iterations(dir, progress, stop)?;
    let csv = dir.join("trace.csv");
    let mut trace = plant_trace(setup, dir, (!no_traces).then_some(csv.as_path()), start)?;
    if plant_opts.pacing.is_some_and(|p| p.policy == quadhil_bridge::pacing::Policy::FreeRun) {
        trace = trace.with_command_steps();
    }
    let outcome = quadhil_bridge::in_process::run(setup, &fmu, trace, &plant_opts, &opts, &learning_files(setup, dir, start), &mut iters);
    split_trace(setup, dir)?;
    let link = Some(crate::rundir::LinkSummary { plant: Some(outcome.plant.link()), controller: Some(outcome.controller.link()) });
    let controller = outcome.controller.outcome;
    // When the controller was interrupted the plant gave up waiting: that is no failure of its own.
    let plant_failure = outcome.plant.failure.filter(|_| !controller.interrupted);
    let failure = first_cause(controller.failure, plant_failure);
    let deadlines = outcome.plant.deadlines;
    if let Some(d) = &deadlines {
        write_deadlines(dir, d)?;
    }
    let singularity = controller.singularity;
    Ok(Outcome { metrics: controller.metrics, digest: outcome.plant.digest, interrupted: controller.interrupted, failure, deadlines, link, singularity })
}

/// Plant node and controller node as two processes; their files become the run directory's.
fn across_processes(setup: &Setup, launch: &Launch, dir: &Path, progress: &Progress, start: &Start, no_traces: bool) -> Result<Outcome, String> {
    let session = if launch.session == "default" { format!("run-{}", std::process::id()) } else { launch.session.clone() };
    let path = |f: &str| dir.join(f).display().to_string();
    let external = launch.controller == ControllerKind::External;
    let _ = std::fs::remove_file(dir.join(DEADLINES));
    for stale in ["plant-link.json", "controller-link.json"] {
        let _ = std::fs::remove_file(dir.join(stale));
    }
    let mut plant_extra = vec!["--chain-log".to_string(), path(CHAIN), "--deadlines".into(), path(DEADLINES), "--link-report".into(), path("plant-link.json")];
    plant_extra.extend(launch.pacing.to_args());
    if let Some(endpoint) = &launch.telemetry_listen {
        plant_extra.extend(["--telemetry-listen".into(), endpoint.clone()]);
    }
    if external {
        // The plant judges the trials itself: the controller is not ours to ask.
        plant_extra.extend(["--any-controller".into(), "--metrics".into(), path("metrics.csv")]);
        plant_extra.extend(["--wait-ms".into(), EXTERNAL_WAIT.as_millis().to_string()]);
        let t = &setup.scenario.transport;
        let at = match (t.kind, t.zenoh.mode) {
            (TransportKind::Zenoh, quadhil_scenario::ZenohMode::Peer) => format!("zenoh, the plant listening on {}", t.zenoh.endpoint),
            (TransportKind::Zenoh, quadhil_scenario::ZenohMode::Client) => format!("zenoh via the router {}", t.zenoh.router),
            _ => "iceoryx2".into(),
        };
        eprintln!("quadhil: the plant waits up to {} s for a controller on session {session:?} over {at} (docs/PROTOCOL.md)", EXTERNAL_WAIT.as_secs());
    }
    let mut controller_extra = vec!["--checkpoint".to_string(), path(LEARNING), "--link-report".into(), path("controller-link.json")];
    if start.trials > 0 {
        plant_extra.extend(["--resume-trials".into(), start.trials.to_string(), "--resume-chain".into(), hex(&start.chain)]);
        controller_extra.extend(["--resume".into(), path(LEARNING)]);
    }
    // The nodes are this executable's own hidden subcommands: nothing else needs building.
    let resolved = dir.join("scenario.toml");
    let nodes = Nodes {
        programs: NodePrograms::this_executable()?,
        scenario_file: &resolved,
        session: &session,
        timeout: Duration::from_millis(setup.scenario.transport.timeout_ms),
        fmu: None,
        out: dir,
        plant_extra,
        controller_extra,
        external_controller: external,
    };
    let code = run_processes(&nodes)?;
    let metrics_file = dir.join("metrics.csv");
    let metrics = if metrics_file.is_file() { read_metrics(&metrics_file)? } else { Vec::new() };
    let mut file = IterationsFile::append(dir)?;
    for m in &metrics {
        file.add(m)?;
        progress.iteration(m);
    }
    if no_traces {
        // The plant node writes its trace as it goes (its digest needs none): dropped here.
        let _ = std::fs::remove_file(dir.join("trace.csv"));
    } else {
        split_trace(setup, dir)?;
    }
    let digest = std::fs::read_to_string(dir.join("digest.txt")).unwrap_or_default().trim().to_string();
    let said = |node: &str| quadhil_bridge::node::read_error(&dir.join(format!("{node}.error")));
    let failure = (code != 0).then(|| {
        first_cause(said("controller"), said("plant"))
            .unwrap_or_else(|| RunError { code, message: format!("the plant and controller nodes failed (worst exit code {code}; their messages are above)") })
    });
    let deadlines = read_deadlines(dir);
    let read_link = |f: &str| quadhil_bridge::node::read_link(&dir.join(f));
    let link = Some(crate::rundir::LinkSummary { plant: read_link("plant-link.json"), controller: read_link("controller-link.json") });
    // The nodes print a singularity warning themselves (their stderr is this one).
    Ok(Outcome { metrics, digest, interrupted: false, failure, deadlines, link, singularity: None })
}

/// A paced run's deadline statistics, next to its summary.
const DEADLINES: &str = "deadlines.json";

fn write_deadlines(dir: &Path, d: &DeadlineReport) -> Result<(), String> {
    let json = serde_json::to_string_pretty(d).map_err(|e| e.to_string())?;
    std::fs::write(dir.join(DEADLINES), json + "\n").map_err(|e| format!("{DEADLINES}: {e}"))
}

/// What the plant node wrote of its deadlines (none when unpaced, or when it did not live to).
fn read_deadlines(dir: &Path) -> Option<DeadlineReport> {
    let text = std::fs::read_to_string(dir.join(DEADLINES)).ok()?;
    serde_json::from_str(&text).ok()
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
    let measured_names: Vec<String> = PlantOutputs::columns().map(|c| format!("{c}{MEASURED_SUFFIX}")).collect();
    let measured = table.columns_of(measured_names.iter().map(String::as_str))?;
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
        let truth = PlantOutputs::from_array(&std::array::from_fn(|k| row[outputs[k]]));
        let measured = PlantOutputs::from_array(&std::array::from_fn(|k| row[measured[k]]));
        let cmd = std::array::from_fn(|k| row[commands[k]]);
        if let Some((_, f)) = current.as_mut() {
            f.row(row[time_col], &Sample { truth, measured }, &cmd)?;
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
