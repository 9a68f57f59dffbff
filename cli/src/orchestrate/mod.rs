//! Orchestration: the one path every run takes, whatever asked for it (`quadhil run`, several
//! files, a sweep, a fleet, `quadhil resume`):
//!
//! 1. **plan**: the commands turn scenario files, overrides, sweep values and vehicle numbers
//!    into [`Planned`] runs, every one checked; nothing is written (exit 2 on bad input);
//! 2. **lock**: each run directory (and a batch's own) is locked for the run's life
//!    (`quadhil_bridge::lock`): one writer, the holder named to any other;
//! 3. **launch**: a fresh run's directory is cleared and gets its resolved scenario and
//!    run.json; a resumed one is verified and cut back ([`resume`]); then it flies in its mode
//!    ([`modes`]), its nodes with lifelines in process groups of their own;
//! 4. **supervise**: a signal sets the [`Stop`]; every mode ends at a step boundary with what it
//!    wrote kept, and no node outlives its launcher (`quadhil_bridge::supervise`, `lifeline`);
//! 5. **summarise**: summary.json from verified data, the verdict, one exit code ([`Exit`]).
//!
//! [`batch`] runs many planned runs at once (sweeps, several files, fleets) with the table of
//! each kind. The commands (run, sweep, fleet) use this module; it uses none of them.

pub mod batch;
mod modes;
pub mod ray;
mod resume;

use crate::error::CliError;
use crate::plots;
use crate::rundir::{RecordKind, RunRecord, Summary, Verdict};
use quadhil_bridge::args::ControllerKind;
use quadhil_bridge::lock::RunLock;
use quadhil_controller::learning::TrialMetrics;
use quadhil_scenario::{Scenario, Setup, TransportKind, ZenohMode};
use quadhil_sim::checkpoint::Checkpoint;
use quadhil_sim::trace::ChainEntry;
use quadhil_sim::{Exit, RunError, Stop};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

/// The files of a run directory that a resume reads.
const LEARNING: &str = "learning.bin";
const CHAIN: &str = "digest-chain.txt";
/// A paced run's deadline statistics, next to its summary.
const DEADLINES: &str = "deadlines.json";
/// What a run writes at its end or its nodes write for the launcher: gone before a run goes on.
const STALE: [&str; 9] =
    ["summary.json", "metrics.csv", "digest.txt", "plant.error", "controller.error", "plant-link.json", "controller-link.json", DEADLINES, "fleet.json"];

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

/// Where a run starts: from nothing, or after the complete trials of an earlier one (verified).
#[derive(Clone, Debug, Default)]
pub struct Start {
    pub trials: u32,
    pub metrics: Vec<TrialMetrics>,
    pub checkpoint: Option<Checkpoint>,
    /// The digest chain's entry after those trials.
    pub entry: Option<ChainEntry>,
}

impl Start {
    /// The trace digest chain after the complete trials (32 zero bytes before any).
    pub fn chain(&self) -> [u8; 32] {
        self.entry.as_ref().map_or([0; 32], |e| e.chain)
    }
}

/// One run to make: where, on which session, what distinguishes it in a batch, and what to do.
pub struct Planned {
    pub dir: PathBuf,
    /// Names its zenoh keys and iceoryx2 services: no two runs at once share one.
    pub session: String,
    pub labels: Vec<(String, String)>,
    pub work: Work,
}

pub enum Work {
    /// A new run of this checked scenario (its steps per trial), launched this way. The scenario
    /// alone, not its built setup: a planned point is a few kB, where a setup with its reference
    /// table is megabytes (1000 points of the 45 s helix held 5.3 GB); the setup is built again
    /// when the point runs, from the same checked scenario (what a resume does too).
    Fresh { scenario: Box<Scenario>, steps: u64, record: RunRecord },
    /// Go on with the run in the directory: its scenario.toml, run.json and files, verified.
    Resume,
}

impl Work {
    /// A new run of `setup`.
    pub fn fresh(setup: Setup, record: RunRecord) -> Work {
        let steps = setup.timing().steps;
        Work::Fresh { scenario: Box::new(setup.scenario), steps, record }
    }
}

/// How a run ended: its summary (written to summary.json), and why it stopped early.
pub struct Finished {
    pub summary: Summary,
    pub failure: Option<RunError>,
}

/// The session of run `dir` in a batch: the prefix the user gave (or this launcher's own), the
/// directory's name and a random part, so that batches side by side never meet.
pub fn batch_session(prefix: &str, dir: &Path) -> String {
    let name: String = dir
        .file_name()
        .map(|n| n.to_string_lossy().chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' { c } else { '_' }).take(40).collect())
        .unwrap_or_default();
    let mut random = [0u8; 4];
    let r = getrandom::fill(&mut random).map_or_else(|_| std::process::id(), |()| u32::from_le_bytes(random));
    format!("{prefix}/{name}-{r:08x}")
}

/// The session a launcher uses: the one given (even `default`), else its own.
pub fn own_session(given: Option<&str>) -> String {
    given.map_or_else(|| format!("run-{}", std::process::id()), str::to_string)
}

/// `tcp/host:port` with the port moved on by `k` (refused past 65535).
pub fn offset_port(endpoint: &str, k: u32) -> Result<String, CliError> {
    let (head, port) = endpoint.rsplit_once(':').ok_or_else(|| CliError::Flag(format!("endpoint {endpoint:?} has no port")))?;
    let port: u32 = port.parse().map_err(|_| CliError::Flag(format!("endpoint {endpoint:?}: the port is not a number")))?;
    let moved = port.saturating_add(k);
    if moved > 65535 {
        return Err(CliError::Flag(format!("endpoint {endpoint:?}: run {k} would need port {moved}")));
    }
    Ok(format!("{head}:{moved}"))
}

/// A zenoh peer-to-peer run in worker slot `slot` of a batch listens on the endpoint's port +
/// slot: runs at once never share a port, and a batch uses as many ports as it runs at once.
fn in_slot(setup: &mut Setup, slot: u32) -> Result<(), CliError> {
    let t = &mut setup.scenario.transport;
    if slot > 0 && t.kind == TransportKind::Zenoh && t.zenoh.mode == ZenohMode::Peer {
        t.zenoh.endpoint = offset_port(&t.zenoh.endpoint, slot)?;
    }
    Ok(())
}

/// Locks, launches, supervises and summarises one planned run (`slot`: its place among the runs
/// of a batch flying at once, 0 alone). Errors before the run flies (the lock, a resume that
/// does not verify, a file) come back as such; a run that flew always has its summary written.
pub fn execute(planned: &Planned, show: Show, stop: &Stop, slot: u32) -> Result<Finished, CliError> {
    let dir = &planned.dir;
    std::fs::create_dir_all(dir).map_err(|e| CliError::file(dir, format!("cannot create: {e}")))?;
    let what = if matches!(planned.work, Work::Resume) { "quadhil resume" } else { "quadhil run" };
    let _lock = RunLock::acquire(dir, what)?;
    let (setup, record, start) = match &planned.work {
        Work::Fresh { scenario, record, .. } => {
            let mut setup = Setup::from_scenario((**scenario).clone()).map_err(|(field, why)| CliError::Flag(format!("{}: {field}: {why}", dir.display())))?;
            in_slot(&mut setup, slot)?;
            // A run directory given again starts clean: no trace of an older run survives.
            resume::clean(dir)?;
            let resolved = dir.join("scenario.toml");
            std::fs::write(&resolved, setup.scenario.to_toml()).map_err(|e| CliError::file(&resolved, e))?;
            record.write(dir)?;
            (setup, record.clone(), Start::default())
        }
        Work::Resume => {
            let setup = Setup::load(&dir.join("scenario.toml"), &Default::default())?;
            let record = RunRecord::read(dir).map_err(|e| CliError::resume(dir, e))?.unwrap_or_default();
            if record.kind != RecordKind::Run {
                return Err(CliError::resume(dir, format!("a {} directory, not one run", if record.kind == RecordKind::Fleet { "fleet" } else { "sweep" })));
            }
            let point = resume::verify(&setup, dir, record.controller, resume::Traces::All)?;
            resume::cut(&setup, dir, &point)?;
            (setup, record, point.start)
        }
    };
    let began = Instant::now();
    let scenario = &setup.scenario;
    let done = start.metrics.last().is_some_and(|m| scenario.learning.epsilon.is_some_and(|eps| m.max_position_error() <= eps))
        || start.trials >= scenario.learning.iterations;
    let outcome = if done {
        // The earlier run had finished its learning: nothing is left but the summary.
        modes::Outcome { metrics: vec![], digest: quadhil_sim::trace::hex(&start.chain()), failure: None, deadlines: None, link: None, singularity: None }
    } else {
        // A mode that could not even start (a node that does not start, the FMU that cannot be
        // packaged) still ends with a summary that says so.
        modes::fly(&setup, dir, show, &record, &planned.session, stop, &start).unwrap_or_else(|e| modes::Outcome {
            metrics: vec![],
            digest: String::new(),
            failure: Some(RunError::new(e.exit(), e.to_string())),
            deadlines: None,
            link: None,
            singularity: None,
        })
    };
    let mut failure = outcome.failure;
    // Whatever a node said, a stop asked of this launcher is why the run ended (unless the run
    // diverged first).
    if let Some(why) = stop.requested() {
        if failure.as_ref().is_some_and(|f| !f.is_divergence()) {
            failure = Some(RunError::interrupted(why));
        }
    }
    let mut metrics = start.metrics.clone();
    metrics.extend(outcome.metrics);
    let digest = failure.is_none().then_some(outcome.digest);
    let mut summary = Summary::new(scenario, &metrics, began.elapsed().as_secs_f64(), digest, failure.as_ref());
    summary.deadlines = outcome.deadlines;
    summary.link = outcome.link;
    summary.flown_by(record.controller);
    if let Some(s) = outcome.singularity {
        eprintln!("quadhil: warning: {s}");
        summary.warnings.push(s.to_string());
    }
    // The nodes said it on stderr as they opened the link; the summary keeps it.
    if scenario.transport.kind == TransportKind::Zenoh {
        summary.warnings.extend(scenario.transport.zenoh.link_warning());
    }
    summary.write(dir)?;
    let interrupted = failure.as_ref().is_some_and(RunError::is_interruption);
    if !metrics.is_empty() && !show.no_plots && !interrupted {
        // A plotting failure must not cost the results: say so, and `quadhil plot` can redo them.
        if let Err(e) = plots::plot_run(dir) {
            eprintln!("quadhil: plots skipped: {e}");
        }
    }
    Ok(Finished { summary, failure })
}

/// Runs one planned run and says how it went: the last line, and the exit code.
pub fn single(planned: &Planned, show: Show, stop: &Stop) -> ExitCode {
    let dir = &planned.dir;
    // The link the run flew over: a ROS 2 controller's is DDS, whatever the scenario's transport.
    let over = |s: &Summary| if s.controller == ControllerKind::Ros2 { "ROS 2".to_string() } else { s.transport.to_string() };
    match execute(planned, show, stop, 0) {
        Ok(Finished { summary, failure }) => {
            if show.json {
                println!(
                    "{}",
                    serde_json::json!({"event": "done", "run": dir, "verdict": summary.verdict, "final_max_position_error": summary.final_max_position_error, "trace_digest": summary.trace_digest})
                );
            } else if summary.iterations.is_empty() {
                println!("{}: no iteration completed over {} ({}); run directory {}", summary.scenario, over(&summary), summary.verdict, dir.display());
            } else {
                println!(
                    "{}: {} over {}, final max position error {:.3e} m ({}); run directory {}",
                    summary.scenario,
                    count(summary.iterations.len(), "iteration"),
                    over(&summary),
                    summary.final_max_position_error,
                    summary.verdict,
                    dir.display()
                );
            }
            match failure {
                Some(e) if summary.verdict == Verdict::Interrupted => {
                    eprintln!("quadhil: {e}; what was done is in {} (`quadhil resume` continues it)", dir.display());
                    e.exit.into()
                }
                Some(e) => {
                    eprintln!("quadhil: {e}");
                    eprintln!("quadhil: the run {}; what was done is in {} (`quadhil resume` continues it)", summary.verdict, dir.display());
                    e.exit.into()
                }
                None => Exit::Done.into(),
            }
        }
        Err(e) => crate::error::report(&e),
    }
}

/// How a run reports as it goes: a progress bar, JSON lines, or nothing.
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

/// "1 iteration", "7 iterations".
pub fn count(n: usize, noun: &str) -> String {
    format!("{n} {noun}{}", if n == 1 { "" } else { "s" })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ports_move_on_and_stay_ports_and_sessions_differ() {
        assert_eq!(offset_port("tcp/127.0.0.1:7447", 3).ok().as_deref(), Some("tcp/127.0.0.1:7450"));
        assert!(offset_port("tcp/127.0.0.1:65535", 1).is_err());
        assert!(offset_port("tcp/host", 1).is_err());
        let (a, b) = (batch_session("lab", Path::new("runs/x/000-plant.mass=0.9")), batch_session("lab", Path::new("runs/x/000-plant.mass=0.9")));
        assert!(a.starts_with("lab/000-plant_mass_0_9-") && a != b, "{a} {b}");
    }
}
