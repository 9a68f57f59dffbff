//! `quadhil run`: one scenario end to end into a run directory.

use crate::plots;
use crate::rundir::{IterationsFile, Summary, TraceFile};
use quadhil_bridge::launch::{self, TransportArgs};
use quadhil_bridge::trace::TraceDigest;
use quadhil_controller::closed_loop::run_trial_until;
use quadhil_controller::learning::TrialMetrics;
use quadhil_scenario::{Scenario, Setup, TransportKind};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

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

fn timestamp() -> String {
    // Civil UTC date from the Unix time, only to name the run directory.
    let secs = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
    let (days, rem) = (secs / 86_400, secs % 86_400);
    let z = days as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!("{year:04}{month:02}{day:02}-{:02}{:02}{:02}", rem / 3600, rem % 3600 / 60, rem % 60)
}

pub fn run(args: &RunArgs) -> ExitCode {
    // Everything is checked before anything is written.
    let (scenario, setup) = match launch::load(&args.file, &args.transport) {
        Ok(x) => x,
        Err(e) => {
            eprintln!("quadhil: {e}");
            return ExitCode::from(2);
        }
    };
    let dir = args.out.clone().unwrap_or_else(|| Path::new(&scenario.output.dir).join(format!("{}-{}", scenario.name, timestamp())));
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    let _ = ctrlc::set_handler(move || flag.store(true, Ordering::SeqCst));
    match execute(args, &scenario, &setup, &dir, &stop) {
        Ok(summary) => {
            if args.json {
                println!("{}", serde_json::json!({"event": "done", "run": dir, "verdict": summary.verdict, "final_max_position_error": summary.final_max_position_error, "trace_digest": summary.trace_digest}));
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
            if summary.verdict == "interrupted" {
                eprintln!("quadhil: interrupted; what was done is in {}", dir.display());
                return ExitCode::from(130);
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

fn execute(args: &RunArgs, scenario: &Scenario, setup: &Setup, dir: &Path, stop: &AtomicBool) -> Result<Summary, String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    let resolved = dir.join("scenario.toml");
    std::fs::write(&resolved, scenario.to_toml()).map_err(|e| format!("{}: {e}", resolved.display()))?;
    let start = Instant::now();
    let progress = Progress::new(args, scenario.learning.iterations);
    let (metrics, digest, interrupted) = match scenario.transport.kind {
        TransportKind::InProcess => in_process(setup, dir, &progress, stop)?,
        _ => across_processes(args, scenario, setup, &resolved, dir, &progress)?,
    };
    progress.finish();
    let transport = launch::kind_name(scenario.transport.kind);
    let summary = Summary::new(scenario, transport, &metrics, start.elapsed().as_secs_f64(), digest, interrupted);
    summary.write(dir)?;
    if !metrics.is_empty() {
        // A missing font must not cost the results: say so, and `quadhil plot` can redo them.
        if let Err(e) = plots::plot_run(dir) {
            eprintln!("quadhil: plots skipped: {e}");
        }
    }
    Ok(summary)
}

type Outcome = (Vec<TrialMetrics>, String, bool);

fn in_process(setup: &Setup, dir: &Path, progress: &Progress, stop: &AtomicBool) -> Result<Outcome, String> {
    let mut session = setup.session();
    let mut digest = TraceDigest::default();
    let mut iterations = IterationsFile::create(dir)?;
    let decimation = setup.scenario.output.decimation as usize;
    let step_ns = setup.step_ns;
    let mut all = Vec::new();
    let mut last = None;
    for trial in 0..setup.scenario.learning.iterations {
        let mut trace = TraceFile::create(dir, trial, &setup.trajectory)?;
        let mut write_error = None;
        let result = run_trial_until(
            &mut session.controller,
            &mut session.plant,
            &session.wind,
            step_ns,
            setup.steps,
            |step, m, cmd| {
                let t = (step as u64 * step_ns) as f64 * 1e-9;
                let state = m.to_array();
                digest.add(t, &state, cmd);
                if step % decimation == 0 {
                    if let Err(e) = trace.row(t, &state, cmd) {
                        write_error.get_or_insert(e);
                    }
                }
                if step % 2000 == 0 {
                    progress.tick(t, last);
                }
            },
            || stop.load(Ordering::SeqCst),
        );
        trace.finish()?;
        if let Some(e) = write_error {
            return Err(e);
        }
        let Some(m) = result else { return Ok((all, digest.hex(), true)) };
        iterations.add(&m)?;
        progress.iteration(&m);
        last = Some(m.max_position_error());
        let done = setup.scenario.learning.epsilon.is_some_and(|eps| m.max_position_error() <= eps);
        all.push(m);
        if done {
            break;
        }
    }
    Ok((all, digest.hex(), false))
}

/// Plant node and controller node as two processes; their files become the run directory's.
fn across_processes(args: &RunArgs, scenario: &Scenario, setup: &Setup, resolved: &Path, dir: &Path, progress: &Progress) -> Result<Outcome, String> {
    // The nodes are this executable's own hidden subcommands: nothing else needs building.
    let programs = launch::NodePrograms::this_executable()?;
    let nodes = launch::Nodes { programs, scenario_file: resolved, fmu: None, out: dir, plant_extra: vec![], controller_extra: vec![] };
    let mut transport = args.transport.clone();
    if transport.session == "default" {
        transport.session = format!("run-{}", std::process::id());
    }
    let code = launch::run_processes(&nodes, scenario, &transport)?;
    let metrics = std::fs::read_to_string(dir.join("metrics.csv")).unwrap_or_default();
    std::fs::write(dir.join("iterations.csv"), &metrics).map_err(|e| format!("iterations.csv: {e}"))?;
    let all = crate::rundir::read_iterations(dir)?;
    for m in &all {
        progress.iteration(m);
    }
    split_trace(setup, dir)?;
    let digest = std::fs::read_to_string(dir.join("digest.txt")).unwrap_or_default().trim().to_string();
    if code != 0 {
        return Err(format!("the nodes failed (exit {code})"));
    }
    Ok((all, digest, false))
}

/// The plant's combined trace.csv into traces/iteration-NNN.csv with the reference added.
fn split_trace(setup: &Setup, dir: &Path) -> Result<(), String> {
    let path = dir.join("trace.csv");
    let Ok(text) = std::fs::read_to_string(&path) else { return Ok(()) };
    let mut current: Option<(u32, TraceFile)> = None;
    for (i, line) in text.lines().enumerate().skip(1) {
        let v: Vec<f64> = line.split(',').map(|x| x.parse::<f64>()).collect::<Result<_, _>>().map_err(|e| format!("{}:{}: {e}", path.display(), i + 1))?;
        if v.len() != 23 {
            return Err(format!("{}:{}: expected 23 columns", path.display(), i + 1));
        }
        let trial = v[0] as u32;
        if current.as_ref().is_none_or(|(t, _)| *t != trial) {
            if let Some((_, f)) = current.take() {
                f.finish()?;
            }
            current = Some((trial, TraceFile::create(dir, trial, &setup.trajectory)?));
        }
        let state: [f64; 16] = std::array::from_fn(|k| v[3 + k]);
        let cmd = [v[19], v[20], v[21], v[22]];
        if let Some((_, f)) = current.as_mut() {
            f.row(v[2], &state, &cmd)?;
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
