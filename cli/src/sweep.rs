//! `quadhil sweep FILE --set plant.mass=0.8,1.0,1.2 [--set ...]`: one run per point of the
//! product of the values, on every core at once, each in a run directory of its own, and a sweep
//! table (sweep.csv, sweep.json) with a plot of the final error and the iterations to 1 mm per
//! point. `quadhil run A.toml B.toml ...` runs several scenario files the same way.

use crate::run::{execute_fresh, Launch, Show};
use quadhil_scenario::{Setup, TransportKind};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Instant;

/// Most runs one sweep may make: a product of long value lists is refused before anything runs.
const MAX_POINTS: usize = 1000;
/// "Iterations to 1 mm": the first iteration whose max position error is within this [m].
const ONE_MM: f64 = 1e-3;

#[derive(clap::Args)]
pub struct SweepArgs {
    /// Scenario file (TOML) the sweep varies
    pub file: PathBuf,
    /// KEY=V1,V2,...: a scenario field by its dotted TOML path (plant.mass, controller.base_rate,
    /// sensor.position_noise, ...) and the values it takes; several --set sweep their product
    #[arg(long = "set", value_name = "KEY=V1,V2,...", required = true)]
    pub set: Vec<String>,
    /// Directory of the sweep (default: <output.dir>/<name>-sweep-<UTC timestamp>)
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Runs at once (default: one per core; 1 for transports other than direct)
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=64))]
    pub jobs: Option<u32>,
    /// No trace files in the runs
    #[arg(long)]
    pub no_traces: bool,
    /// No plots of the single runs (the sweep's own plot is drawn)
    #[arg(long)]
    pub no_plots: bool,
}

/// One swept field and its values, as TOML values.
#[derive(Clone, Debug, PartialEq)]
struct Axis {
    key: String,
    values: Vec<toml::Value>,
}

fn parse_axis(arg: &str) -> Result<Axis, String> {
    let (key, list) = arg.split_once('=').ok_or_else(|| format!("--set {arg:?}: expected KEY=V1,V2,..."))?;
    let key = key.trim();
    if key.is_empty() || key.split('.').any(|part| part.trim().is_empty()) {
        return Err(format!("--set {arg:?}: the key must be a dotted path such as plant.mass"));
    }
    let values = list
        .split(',')
        .map(|raw| {
            let raw = raw.trim();
            if raw.is_empty() {
                return Err(format!("--set {key}: an empty value in {list:?}"));
            }
            // A TOML literal (number, boolean, quoted string), else the text as a string.
            Ok(toml::from_str::<toml::Table>(&format!("v = {raw}"))
                .ok()
                .and_then(|mut t| t.remove("v"))
                .unwrap_or_else(|| toml::Value::String(raw.to_string())))
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(Axis { key: key.to_string(), values })
}

/// The scenario text with `key` set to `value` (intermediate tables made as needed).
fn with_value(table: &toml::Table, key: &str, value: &toml::Value) -> Result<toml::Table, String> {
    let mut out = table.clone();
    let parts: Vec<&str> = key.split('.').map(str::trim).collect();
    let (last, path) = parts.split_last().ok_or_else(|| format!("--set {key}: empty key"))?;
    let mut at = &mut out;
    for (i, part) in path.iter().enumerate() {
        let entry = at.entry(part.to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
        at = entry.as_table_mut().ok_or_else(|| format!("--set {key}: {} is a value, not a table", parts[..=i].join(".")))?;
    }
    at.insert(last.to_string(), value.clone());
    Ok(out)
}

/// Every point of the product of the axes, in order (the last axis varies fastest).
fn points(axes: &[Axis]) -> Result<Vec<Vec<toml::Value>>, String> {
    let n = axes.iter().try_fold(1usize, |n, a| n.checked_mul(a.values.len()).filter(|&n| n <= MAX_POINTS));
    let n = n.ok_or_else(|| format!("the sweep has more than {MAX_POINTS} points"))?;
    Ok((0..n)
        .map(|mut i| {
            let mut point = vec![toml::Value::Boolean(false); axes.len()];
            for (slot, axis) in point.iter_mut().zip(axes).rev() {
                *slot = axis.values[i % axis.values.len()].clone();
                i /= axis.values.len();
            }
            point
        })
        .collect())
}

/// A value as a file-name part and a CSV cell.
fn shown(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

fn safe(s: &str) -> String {
    s.chars().map(|c| if c.is_ascii_alphanumeric() || "._-=".contains(c) { c } else { '_' }).collect()
}

/// One run of a sweep or of `quadhil run A B ...`: what it was and what it gave.
#[derive(Serialize)]
pub struct PointSummary {
    /// The swept fields' values (or the scenario file, for several files).
    pub values: Vec<(String, String)>,
    pub dir: PathBuf,
    pub verdict: String,
    pub iterations: usize,
    pub final_max_position_error: f64,
    /// First iteration whose max position error is within 1 mm (None: never).
    pub iterations_to_1mm: Option<u32>,
    pub wall_time_s: f64,
    pub trace_digest: Option<String>,
    pub error: Option<String>,
}

#[derive(Serialize)]
struct SweepSummary<'a> {
    scenario: &'a str,
    jobs: usize,
    wall_time_s: f64,
    /// Sum of the runs' own wall times: what one after the other would have taken.
    serial_time_s: f64,
    points: &'a [PointSummary],
}

/// One run to make: its checked scenario, its run directory, and what distinguishes it.
pub struct Planned {
    pub setup: Setup,
    pub dir: PathBuf,
    pub values: Vec<(String, String)>,
}

/// Runs `runs` with `jobs` at once; their summaries in order.
pub fn run_all(runs: &[Planned], jobs: usize, show: Show) -> Vec<PointSummary> {
    let next = AtomicUsize::new(0);
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    let _ = ctrlc::set_handler(move || flag.store(true, Ordering::SeqCst));
    let results: Vec<std::sync::Mutex<Option<PointSummary>>> = runs.iter().map(|_| std::sync::Mutex::new(None)).collect();
    std::thread::scope(|scope| {
        for _ in 0..jobs.clamp(1, runs.len().max(1)) {
            scope.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::SeqCst);
                let Some(Planned { setup, dir, values }) = runs.get(i) else { break };
                let result = execute_fresh(setup, dir, show, &Launch::default(), &stop);
                let summary = summarize(values.clone(), dir, result);
                println!(
                    "{}: {}, {} iterations, final max position error {:.3e} m",
                    values.iter().map(|(k, v)| format!("{k}={v}")).collect::<Vec<_>>().join(" "),
                    summary.verdict,
                    summary.iterations,
                    summary.final_max_position_error
                );
                if let Some(slot) = results.get(i) {
                    *slot.lock().unwrap_or_else(|p| p.into_inner()) = Some(summary);
                }
            });
        }
    });
    results
        .into_iter()
        .zip(runs)
        .map(|(slot, Planned { dir, values, .. })| {
            slot.into_inner().unwrap_or_else(|p| p.into_inner()).unwrap_or_else(|| summarize(values.clone(), dir, Err("the run's thread stopped".into())))
        })
        .collect()
}

fn summarize(values: Vec<(String, String)>, dir: &Path, result: Result<(crate::rundir::Summary, Option<quadhil_sim::RunError>), String>) -> PointSummary {
    match result {
        Ok((s, failure)) => PointSummary {
            values,
            dir: dir.to_path_buf(),
            verdict: s.verdict.to_string(),
            iterations: s.iterations.len(),
            final_max_position_error: s.final_max_position_error,
            iterations_to_1mm: s.iterations.iter().find(|i| i.max_position_error <= ONE_MM).map(|i| i.trial),
            wall_time_s: s.wall_time_s,
            trace_digest: s.trace_digest.clone(),
            error: failure.map(|e| e.message),
        },
        Err(e) => PointSummary {
            values,
            dir: dir.to_path_buf(),
            verdict: "failed".into(),
            iterations: 0,
            final_max_position_error: f64::NAN,
            iterations_to_1mm: None,
            wall_time_s: 0.0,
            trace_digest: None,
            error: Some(e),
        },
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

fn csv_cell(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// sweep.csv, sweep.json and sweep.png/.svg in `dir`.
pub fn write_table(dir: &Path, scenario: &str, jobs: usize, wall: f64, points: &[PointSummary]) -> Result<(), String> {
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
    let write = |name: &str, text: String| std::fs::write(dir.join(name), text).map_err(|e| format!("{}: {e}", dir.join(name).display()));
    write("sweep.csv", csv)?;
    let serial = points.iter().map(|p| p.wall_time_s).sum();
    let summary = SweepSummary { scenario, jobs, wall_time_s: wall, serial_time_s: serial, points };
    write("sweep.json", serde_json::to_string_pretty(&summary).map_err(|e| e.to_string())? + "\n")?;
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
    crate::plots::sweep_plot(&dir.join("plots"), &x_desc, &errors, &to_1mm).map(|_| ())
}

pub fn sweep(args: &SweepArgs) -> ExitCode {
    let input = quadhil_sim::exit::INPUT;
    let fail = |e: String| {
        eprintln!("quadhil: {e}");
        ExitCode::from(input)
    };
    let text = match std::fs::read_to_string(&args.file) {
        Ok(t) => t,
        Err(e) => return fail(format!("{}: {e}", args.file.display())),
    };
    let table: toml::Table = match toml::from_str(&text) {
        Ok(t) => t,
        Err(e) => return fail(format!("{}: {e}", args.file.display())),
    };
    let axes = match args.set.iter().map(|a| parse_axis(a)).collect::<Result<Vec<_>, _>>() {
        Ok(a) => a,
        Err(e) => return fail(e),
    };
    let grid = match points(&axes) {
        Ok(p) => p,
        Err(e) => return fail(e),
    };
    // Every point is built and checked before any runs: a bad value fails the sweep at once.
    let base = match Setup::load(&args.file, &Default::default()) {
        Ok(s) => s,
        Err(e) => return fail(e.to_string()),
    };
    let dir =
        args.out.clone().unwrap_or_else(|| Path::new(&base.scenario.output.dir).join(format!("{}-sweep-{}", base.scenario.name, crate::run::timestamp())));
    let mut runs = Vec::new();
    for (i, point) in grid.iter().enumerate() {
        let labels: Vec<(String, String)> = axes.iter().zip(point).map(|(a, v)| (a.key.clone(), shown(v))).collect();
        let origin = format!("{} with {}", args.file.display(), labels.iter().map(|(k, v)| format!("{k} = {v}")).collect::<Vec<_>>().join(", "));
        let varied = axes.iter().zip(point).try_fold(table.clone(), |t, (a, v)| with_value(&t, &a.key, v));
        let setup = varied
            .and_then(|t| toml::to_string(&t).map_err(|e| e.to_string()))
            .and_then(|t| Setup::parse(&t, &origin, &Default::default()).map_err(|e| e.to_string()));
        let setup = match setup {
            Ok(s) => s,
            Err(e) => return fail(e),
        };
        let name = labels.iter().map(|(k, v)| format!("{k}={v}")).collect::<Vec<_>>().join("_");
        let rdir = dir.join(safe(&format!("{:03}-{name}", i)));
        if let Err(e) = std::fs::create_dir_all(&rdir).and_then(|()| std::fs::write(rdir.join("scenario.toml"), setup.scenario.to_toml())) {
            return fail(format!("cannot write {}: {e}", rdir.display()));
        }
        runs.push(Planned { setup, dir: rdir, values: labels });
    }
    let jobs = args.jobs.map_or_else(|| default_jobs(base.scenario.transport.kind == TransportKind::Direct), |j| j as usize);
    let show = Show { quiet: true, no_traces: args.no_traces, no_plots: args.no_plots, ..Show::default() };
    report(&dir, &base.scenario.name, runs, jobs, show)
}

/// Runs them, writes the table, prints where; exit code the worst of the runs'.
pub fn report(dir: &Path, scenario: &str, runs: Vec<Planned>, jobs: usize, show: Show) -> ExitCode {
    let began = Instant::now();
    let points = run_all(&runs, jobs, show);
    let wall = began.elapsed().as_secs_f64();
    if let Err(e) = write_table(dir, scenario, jobs, wall, &points) {
        eprintln!("quadhil: {e}");
        return ExitCode::FAILURE;
    }
    let serial: f64 = points.iter().map(|p| p.wall_time_s).sum();
    println!("{} runs in {wall:.2} s with {jobs} at once ({serial:.2} s one after the other); table {}", points.len(), dir.join("sweep.csv").display());
    let failed = points.iter().any(|p| p.error.is_some() || p.trace_digest.is_none());
    if failed {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axes_parse_and_multiply() {
        let a = parse_axis("plant.mass=0.8, 1.0,1.2").unwrap_or_else(|e| Axis { key: e, values: vec![] });
        assert_eq!(a.key, "plant.mass");
        assert_eq!(a.values, [toml::Value::Float(0.8), toml::Value::Float(1.0), toml::Value::Float(1.2)]);
        let b = parse_axis("controller.scheme=pid-ilc,\"fuzzy-pid-ilc\"").unwrap_or_else(|e| Axis { key: e, values: vec![] });
        assert_eq!(b.values, [toml::Value::String("pid-ilc".into()), toml::Value::String("fuzzy-pid-ilc".into())]);
        let grid = points(&[a, b]).unwrap_or_default();
        assert_eq!(grid.len(), 6);
        assert_eq!(grid[1], [toml::Value::Float(0.8), toml::Value::String("fuzzy-pid-ilc".into())]);
        for bad in ["plant.mass", "=1", "plant..mass=1", "plant.mass=1,,2"] {
            assert!(parse_axis(bad).is_err(), "{bad}");
        }
        let many: Vec<Axis> = (0..4).map(|i| Axis { key: format!("k{i}"), values: vec![toml::Value::Integer(0); 10] }).collect();
        assert!(points(&many).unwrap_err().contains("more than 1000"));
    }

    #[test]
    fn a_value_lands_at_its_path() {
        let t: toml::Table = toml::from_str("[plant]\nmass = 1.0\n[learning]\niterations = 3\n").unwrap_or_default();
        let out = with_value(&t, "plant.mass", &toml::Value::Float(1.2)).unwrap_or_default();
        assert_eq!(out["plant"]["mass"], toml::Value::Float(1.2));
        let out = with_value(&t, "sensor.position_noise", &toml::Value::Float(1e-3)).unwrap_or_default();
        assert_eq!(out["sensor"]["position_noise"], toml::Value::Float(1e-3));
        assert!(with_value(&t, "learning.iterations.x", &toml::Value::Integer(1)).unwrap_err().contains("learning.iterations is a value"));
    }
}
