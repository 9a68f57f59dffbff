//! Many planned runs at once: a sweep's points, several scenario files, a fleet's vehicles.
//! Each is a whole run (`execute`: its own lock, session, summary); the batch's directory is
//! locked too and gets the table of its kind: sweep.csv, sweep.json and a plot, or fleet.json.
//! A stop ends the runs under way at a step boundary, starts no more, and writes the table of
//! what there is.

use super::ray::RayEngine;
use super::{execute, Finished, Planned, Show};
use crate::error::CliError;
use crate::rundir::{RunRecord, Verdict};
use quadhil_bridge::lock::RunLock;
use quadhil_scenario::{Scenario, TransportKind};
use quadhil_sim::{Exit, FileError, Stop};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

/// "Iterations to 1 mm": the first iteration whose max position error is within this [m].
const ONE_MM: f64 = 1e-3;

/// Which table a batch writes.
pub enum Kind {
    /// `quadhil sweep`: sweep.csv, sweep.json, plots/sweep.png.
    Sweep { scenario: String },
    /// `quadhil run A B ...`: the same table.
    Files,
    /// `--vehicles N`: fleet.json, and the fleet's scenario.toml (the one its vehicles vary).
    Fleet { scenario: Box<Scenario> },
}

pub struct Batch {
    pub dir: PathBuf,
    pub kind: Kind,
    pub runs: Vec<Planned>,
    pub jobs: usize,
    /// Where the runs fly: here (`jobs` at once), or as tasks of a Ray cluster.
    pub engine: Engine,
    /// The batch directory's run.json (what `quadhil resume` of it does).
    pub record: RunRecord,
}

/// Where a batch's runs fly.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub enum Engine {
    /// On this machine, `jobs` at once.
    #[default]
    Here,
    /// Each a task of a Ray cluster ([`super::ray`]).
    Ray(RayEngine),
}

/// `--engine` as the command line names it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum EngineKind {
    /// On this machine, --jobs at once
    #[default]
    Local,
    /// Each point a task of an existing Ray cluster (`ray start --head`; pip install "./clients/python[ray]")
    Ray,
}

/// The flags that say where a batch flies.
#[derive(Clone, Debug, Default, clap::Args)]
pub struct EngineArgs {
    /// Where the runs fly: local (--jobs at once) or ray (each a task of a Ray cluster, its run
    /// directory brought back here and verified)
    #[arg(long, value_enum, default_value_t)]
    pub engine: EngineKind,
    /// With --engine ray: the cluster's head, HOST:PORT (default: RAY_ADDRESS, else the
    /// cluster this machine is part of)
    #[arg(long, value_name = "HOST:PORT")]
    pub address: Option<String>,
}

impl EngineArgs {
    /// The engine, with `jobs` (the --jobs given) checked against it.
    pub fn engine(&self, jobs: Option<u32>) -> Result<Engine, CliError> {
        match self.engine {
            EngineKind::Local if self.address.is_some() => Err(CliError::Flag("--address is a Ray cluster's: add --engine ray".into())),
            EngineKind::Local => Ok(Engine::Here),
            EngineKind::Ray if jobs.is_some() => Err(CliError::Flag("--jobs with --engine ray: the cluster's CPUs say how many points fly at once".into())),
            EngineKind::Ray => Ok(Engine::Ray(RayEngine { address: self.address.clone() })),
        }
    }
}

/// The campaign's progress: a bar (points done, failed, ETA) on a terminal's stderr, and one
/// line per point on stdout.
pub struct Campaign {
    bar: indicatif::ProgressBar,
    failed: AtomicUsize,
}

impl Campaign {
    fn new(points: usize) -> Campaign {
        let bar = indicatif::ProgressBar::new(points as u64);
        let style = indicatif::ProgressStyle::with_template("{bar:30} {pos}/{len} points, {msg}, {elapsed} so far, ETA {eta}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar());
        bar.set_style(style);
        bar.set_message("0 failed");
        Campaign { bar, failed: AtomicUsize::new(0) }
    }

    /// A line on stdout, the bar kept below it.
    pub fn say(&self, line: &str) {
        self.bar.suspend(|| println!("{line}"));
    }

    /// Point `p` is done: `line` says how.
    pub fn point_done(&self, p: &Planned, line: &str, failed: bool) {
        if failed {
            let n = self.failed.fetch_add(1, Ordering::SeqCst) + 1;
            self.bar.set_message(format!("{n} failed"));
        }
        self.say(&format!("{}: {line}", p.labels.iter().map(|(k, v)| format!("{k}={v}")).collect::<Vec<_>>().join(" ")));
        self.bar.inc(1);
    }
}

/// The default number of runs at once: one per core when every run is direct (each is one
/// thread; its trace writer shares the core), else 1 (the other transports use two threads or
/// processes per run, and their nodes would compete for the cores they pace on).
pub fn default_jobs(all_direct: bool) -> usize {
    if all_direct {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    } else {
        1
    }
}

/// Zenoh peer-to-peer runs at once listen on their endpoint's port + their slot (0 .. jobs):
/// every such port must exist.
pub fn check_ports(runs: &[Planned], jobs: usize) -> Result<(), CliError> {
    for r in runs {
        if let super::Work::Fresh { scenario, .. } = &r.work {
            let t = &scenario.transport;
            if t.kind == TransportKind::Zenoh && t.zenoh.mode == quadhil_scenario::ZenohMode::Peer {
                super::offset_port(&t.zenoh.endpoint, jobs.saturating_sub(1) as u32).map_err(|e| CliError::Flag(format!("--jobs {jobs}: {e}")))?;
            }
        }
    }
    Ok(())
}

/// One run of a batch: what it was and what it gave.
#[derive(Serialize)]
pub struct PointSummary {
    /// The swept fields' values (or the scenario file, or the vehicle).
    pub values: Vec<(String, String)>,
    pub dir: PathBuf,
    pub session: String,
    /// The learning scheme the point flew (the statistics are per scheme).
    pub scheme: String,
    pub verdict: String,
    pub iterations: usize,
    pub final_max_position_error: f64,
    /// First iteration whose max position error is within 1 mm (None: never).
    pub iterations_to_1mm: Option<u32>,
    pub wall_time_s: f64,
    pub trace_digest: Option<String>,
    pub error: Option<String>,
    /// The run's verdict, where it finished (the statistics read it, not the text).
    #[serde(skip)]
    outcome: Option<Verdict>,
    #[serde(skip)]
    exit: Exit,
    #[serde(skip)]
    steps: u64,
}

fn summarize(p: &Planned, result: Option<Result<Finished, CliError>>, steps: u64) -> PointSummary {
    let planned_scheme = match &p.work {
        super::Work::Fresh { scenario, .. } => scenario.controller.scheme.name(),
        super::Work::Resume => String::new(),
    };
    let base = |verdict: &str, error: Option<String>, exit: Exit| PointSummary {
        values: p.labels.clone(),
        dir: p.dir.clone(),
        session: p.session.clone(),
        scheme: planned_scheme.clone(),
        verdict: verdict.into(),
        iterations: 0,
        final_max_position_error: f64::NAN,
        iterations_to_1mm: None,
        wall_time_s: 0.0,
        trace_digest: None,
        error,
        outcome: None,
        exit,
        steps: 0,
    };
    match result {
        Some(Ok(Finished { summary: s, failure })) => PointSummary {
            values: p.labels.clone(),
            dir: p.dir.clone(),
            session: p.session.clone(),
            scheme: s.scheme.map_or_else(|| planned_scheme.clone(), quadhil_controller::learning::Scheme::name),
            verdict: s.verdict.to_string(),
            iterations: s.iterations.len(),
            final_max_position_error: s.final_max_position_error,
            iterations_to_1mm: s.iterations.iter().find(|i| i.max_position_error <= ONE_MM).map(|i| i.trial),
            wall_time_s: s.wall_time_s,
            trace_digest: s.trace_digest.clone(),
            outcome: Some(s.verdict),
            exit: failure.as_ref().map_or(Exit::Done, |e| e.exit),
            error: failure.map(|e| e.message),
            steps: s.iterations.len() as u64 * steps,
        },
        Some(Err(e)) => base("failed", Some(e.to_string()), e.exit()),
        None => base("not-run", None, Exit::Done),
    }
}

/// The batch's runs on this machine, `jobs` at once.
fn fly_here(batch: &Batch, show: Show, stop: &Stop, campaign: &Campaign) -> Vec<Option<Result<Finished, CliError>>> {
    let slots = !matches!(batch.kind, Kind::Fleet { .. });
    let at_once = batch.jobs.clamp(1, batch.runs.len().max(1));
    // Runs side by side fill the cores themselves: none takes a second thread of its own.
    if at_once > 1 {
        quadhil_controller::learning::share_cores(true);
    }
    let next = AtomicUsize::new(0);
    let results: Vec<std::sync::Mutex<Option<Result<Finished, CliError>>>> = batch.runs.iter().map(|_| std::sync::Mutex::new(None)).collect();
    std::thread::scope(|scope| {
        for slot in 0..at_once {
            let (next, results, runs) = (&next, &results, &batch.runs);
            scope.spawn(move || loop {
                if stop.requested().is_some() {
                    break;
                }
                let i = next.fetch_add(1, Ordering::SeqCst);
                let Some(p) = runs.get(i) else { break };
                let result = execute(p, Show { quiet: true, json: false, ..show }, stop, if slots { slot as u32 } else { 0 });
                let line = match &result {
                    Ok(f) => format!(
                        "{}, {} iterations, final max position error {:.3e} m",
                        f.summary.verdict,
                        f.summary.iterations.len(),
                        f.summary.final_max_position_error
                    ),
                    Err(e) => format!("failed: {e}"),
                };
                campaign.point_done(p, &line, !matches!(&result, Ok(f) if f.failure.is_none()));
                if let Some(slot) = results.get(i) {
                    *slot.lock().unwrap_or_else(|p| p.into_inner()) = Some(result);
                }
            });
        }
    });
    results.into_iter().map(|slot| slot.into_inner().unwrap_or_else(|p| p.into_inner())).collect()
}

/// Runs the batch and writes its table; the exit code is the stop's, else the worst run's.
pub fn run_batch(batch: Batch, show: Show, stop: &Stop) -> ExitCode {
    let dir = &batch.dir;
    if let Err(e) = std::fs::create_dir_all(dir) {
        return crate::error::report(&CliError::file(dir, format!("cannot create: {e}")));
    }
    let lock = match RunLock::acquire(dir, "quadhil batch") {
        Ok(l) => l,
        Err(e) => return crate::error::report(&e.into()),
    };
    if let Err(e) = batch.record.write(dir) {
        return crate::error::report(&e.into());
    }
    if let Kind::Fleet { scenario } = &batch.kind {
        let file = dir.join("scenario.toml");
        if let Err(e) = std::fs::write(&file, scenario.to_toml()) {
            return crate::error::report(&CliError::file(file, e));
        }
    }
    let began = Instant::now();
    let campaign = Campaign::new(batch.runs.len());
    let results = match &batch.engine {
        Engine::Here => fly_here(&batch, show, stop, &campaign),
        Engine::Ray(engine) => match super::ray::fly(&batch, engine, show, stop, &campaign) {
            Ok(r) => r,
            Err(e) => {
                campaign.bar.finish_and_clear();
                return crate::error::report(&e);
            }
        },
    };
    campaign.bar.finish_and_clear();
    let wall = began.elapsed().as_secs_f64();
    let points: Vec<PointSummary> = results
        .into_iter()
        .zip(&batch.runs)
        .map(|(slot, p)| {
            let steps = match &p.work {
                super::Work::Fresh { steps, .. } => *steps,
                super::Work::Resume => 0,
            };
            summarize(p, slot, steps)
        })
        .collect();
    let written = match &batch.kind {
        Kind::Sweep { scenario } => write_table(dir, scenario, &batch, wall, &points),
        Kind::Files => write_table(dir, "batch", &batch, wall, &points),
        Kind::Fleet { scenario } => write_fleet(dir, scenario, wall, &points),
    };
    drop(lock);
    let mut code = match written {
        Ok(()) => Exit::Done,
        Err(e) => {
            eprintln!("quadhil: {e}");
            e.exit()
        }
    };
    for p in &points {
        if p.exit.code() > code.code() {
            code = p.exit;
        }
    }
    if code == Exit::Done && points.iter().any(|p| p.trace_digest.is_none()) {
        code = Exit::Other;
    }
    if let Some(why) = stop.requested() {
        eprintln!("quadhil: interrupted ({why}); the table has what finished, `quadhil resume` continues each run");
        code = Exit::Interrupted(why);
    }
    code.into()
}

fn csv_cell(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

#[derive(Serialize)]
struct SweepSummary<'a> {
    scenario: &'a str,
    /// Where the runs flew: local, or ray (each a task of the cluster).
    engine: &'a str,
    /// Runs at once (local; a Ray cluster's CPUs decide its own).
    jobs: Option<usize>,
    wall_time_s: f64,
    /// Sum of the runs' own wall times: what one after the other would have taken.
    serial_time_s: f64,
    /// Per scheme: quantiles of the final error and the iterations to 1 mm, the divergence rate.
    statistics: &'a [crate::statistics::SchemeStatistics],
    points: &'a [PointSummary],
}

/// sweep.csv, sweep.json and sweep.png/.svg in `dir`.
fn write_table(dir: &Path, scenario: &str, batch: &Batch, wall: f64, points: &[PointSummary]) -> Result<(), CliError> {
    let (jobs, engine) = match batch.engine {
        Engine::Here => (Some(batch.jobs), "local"),
        Engine::Ray(_) => (None, "ray"),
    };
    let keys: Vec<&str> = points.first().map(|p| p.values.iter().map(|(k, _)| k.as_str()).collect()).unwrap_or_default();
    let mut csv = keys.iter().map(|k| csv_cell(k)).collect::<Vec<_>>().join(",");
    csv.push_str(",verdict,iterations,final_max_position_error,iterations_to_1mm,wall_time_s,trace_digest,dir\n");
    for p in points {
        let mut row: Vec<String> = p.values.iter().map(|(_, v)| csv_cell(v)).collect();
        row.push(csv_cell(&p.verdict));
        row.push(p.iterations.to_string());
        row.push(format!("{:e}", p.final_max_position_error));
        row.push(p.iterations_to_1mm.map_or(String::new(), |i| i.to_string()));
        row.push(format!("{:.3}", p.wall_time_s));
        row.push(p.trace_digest.clone().unwrap_or_default());
        row.push(csv_cell(&p.dir.display().to_string()));
        csv.push_str(&row.join(","));
        csv.push('\n');
    }
    let write = |name: &str, text: String| std::fs::write(dir.join(name), text).map_err(|e| FileError::io("cannot write", dir.join(name), e));
    write("sweep.csv", csv)?;
    let serial: f64 = points.iter().map(|p| p.wall_time_s).sum();
    let outcomes: Vec<crate::statistics::Outcome> = points
        .iter()
        .map(|p| crate::statistics::Outcome {
            scheme: &p.scheme,
            finished: matches!(p.outcome, Some(Verdict::Converged | Verdict::NotConverged | Verdict::Diverging | Verdict::Diverged)),
            diverged: matches!(p.outcome, Some(Verdict::Diverging | Verdict::Diverged)),
            final_max_position_error: p.final_max_position_error,
            iterations_to_1mm: p.iterations_to_1mm,
        })
        .collect();
    let statistics = crate::statistics::per_scheme(&outcomes);
    let campaign: Vec<crate::plots::CampaignSeries> = statistics
        .iter()
        .map(|s| {
            let finished: Vec<&crate::statistics::Outcome> = outcomes.iter().filter(|o| o.finished && o.scheme == s.scheme).collect();
            crate::plots::CampaignSeries {
                scheme: &s.scheme,
                final_errors: finished.iter().map(|o| o.final_max_position_error).collect(),
                iterations_to_1mm: finished.iter().filter_map(|o| o.iterations_to_1mm.map(f64::from)).collect(),
                finished: finished.len(),
            }
        })
        .collect();
    let summary = SweepSummary { scenario, engine, jobs, wall_time_s: wall, serial_time_s: serial, statistics: &statistics, points };
    write("sweep.json", serde_json::to_string_pretty(&summary).map_err(|e| FileError::content("sweep.json", None, e.to_string()))? + "\n")?;
    let how = jobs.map_or_else(|| "as Ray tasks".to_string(), |j| format!("with {j} at once"));
    println!("{} runs in {wall:.2} s {how} ({serial:.2} s one after the other); table {}", points.len(), dir.join("sweep.csv").display());
    // One swept number: plotted against it; otherwise against the point's number.
    let numeric: Option<Vec<f64>> =
        (keys.len() == 1).then(|| points.iter().map(|p| p.values.first().and_then(|(_, v)| v.parse::<f64>().ok())).collect()).flatten();
    let (x_desc, xs) = match numeric {
        Some(xs) => (keys.first().map_or("value".to_string(), |k| k.to_string()), xs),
        None => ("point (see sweep.csv)".to_string(), (1..=points.len()).map(|i| i as f64).collect()),
    };
    let mut errors: Vec<(f64, f64)> = xs.iter().zip(points).map(|(&x, p)| (x, p.final_max_position_error)).collect();
    let mut to_1mm: Vec<(f64, f64)> = xs.iter().zip(points).filter_map(|(&x, p)| p.iterations_to_1mm.map(|i| (x, f64::from(i)))).collect();
    // Drawn left to right, whatever order the values were given in.
    errors.sort_by(|a, b| a.0.total_cmp(&b.0));
    to_1mm.sort_by(|a, b| a.0.total_cmp(&b.0));
    crate::plots::sweep_plot(&dir.join("plots"), &x_desc, &errors, &to_1mm)?;
    crate::plots::campaign_plot(&dir.join("plots"), &campaign)?;
    Ok(())
}

/// A vehicle as fleet.json lists it.
#[derive(Serialize)]
struct VehicleSummary<'a> {
    vehicle: usize,
    dir: &'a Path,
    session: &'a str,
    verdict: &'a str,
    final_max_position_error: f64,
    trace_digest: Option<&'a str>,
    error: Option<&'a str>,
}

#[derive(Serialize)]
struct FleetSummary<'a> {
    scenario: &'a str,
    transport: TransportKind,
    vehicles: Vec<VehicleSummary<'a>>,
    /// Every vehicle completed its run.
    complete: bool,
    /// The launcher's whole time, plots included.
    wall_time_s: f64,
    /// The slowest vehicle's run without its plots (its summary's wall_time_s): the fleet's
    /// flying time.
    flight_time_s: f64,
    /// Simulated steps of all vehicles (trials x steps each).
    vehicle_steps: u64,
    /// vehicle_steps / flight_time_s.
    vehicle_steps_per_s: f64,
}

fn write_fleet(dir: &Path, scenario: &Scenario, wall: f64, vehicles: &[PointSummary]) -> Result<(), CliError> {
    let flight = vehicles.iter().map(|v| v.wall_time_s).fold(0.0, f64::max);
    let steps: u64 = vehicles.iter().map(|v| v.steps).sum();
    for (k, v) in vehicles.iter().enumerate() {
        println!(
            "vehicle {k}: {}, final max position error {:.3e} m, digest {}",
            v.verdict,
            v.final_max_position_error,
            v.trace_digest.as_deref().unwrap_or("(none)")
        );
    }
    let fleet = FleetSummary {
        scenario: &scenario.name,
        transport: scenario.transport.kind,
        complete: vehicles.iter().all(|v| v.trace_digest.is_some()),
        vehicles: vehicles
            .iter()
            .enumerate()
            .map(|(k, v)| VehicleSummary {
                vehicle: k,
                dir: &v.dir,
                session: &v.session,
                verdict: &v.verdict,
                final_max_position_error: v.final_max_position_error,
                trace_digest: v.trace_digest.as_deref(),
                error: v.error.as_deref(),
            })
            .collect(),
        wall_time_s: wall,
        flight_time_s: flight,
        vehicle_steps: steps,
        vehicle_steps_per_s: steps as f64 / flight.max(1e-9),
    };
    let path = dir.join("fleet.json");
    let json = serde_json::to_string_pretty(&fleet).map_err(|e| FileError::content(path.display(), None, e.to_string()))?;
    std::fs::write(&path, json + "\n").map_err(|e| FileError::io("cannot write", &path, e))?;
    println!(
        "{}: fleet of {} over {}, {} vehicle-steps flown in {:.2} s ({:.0} vehicle-steps/s); {}",
        scenario.name,
        vehicles.len(),
        scenario.transport.kind,
        fleet.vehicle_steps,
        flight,
        fleet.vehicle_steps_per_s,
        if fleet.complete { "every vehicle completed" } else { "NOT every vehicle completed (fleet.json says which)" }
    );
    Ok(())
}
