//! `quadhil sweep FILE --set plant.mass=0.8,1.0,1.2 [--set ...]`: one run per point of the
//! product of the values, on every core at once, each in a run directory of its own, and a sweep
//! table (sweep.csv, sweep.json) with a plot of the final error and the iterations to 1 mm per
//! point. `quadhil run A.toml B.toml ...` runs several scenario files the same way.
//!
//! Monte Carlo is a sweep too: `--set sensor.seed=1..1000` (an integer range), and
//! `--sample plant.mass=uniform(0.8,1.2) --samples 200 --seed S` (each sample a point, drawn
//! from a counter-based generator: the same campaign on every machine), times the grid of the
//! `--set` fields (every grid point gets the same samples: schemes compared on equal draws).

use crate::error::CliError;
use crate::orchestrate::batch::{self, Batch, Engine, EngineArgs, Kind};
use crate::orchestrate::{self, own_session, Planned, Show, Work};
use crate::rundir::{RecordKind, RunRecord};
use quadhil_scenario::{Setup, TransportKind};
use quadhil_sim::Stop;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Most runs one sweep may make: a product of long value lists is refused before anything runs.
const MAX_POINTS: usize = 1000;

/// The longest name a point's directory gets (ASCII after `safe`; file systems take 255 bytes).
const MAX_DIR_NAME: usize = 160;

#[derive(clap::Args)]
pub struct SweepArgs {
    /// Scenario file (TOML) the sweep varies
    pub file: PathBuf,
    /// KEY=V1,V2,...: a scenario field by its dotted TOML path (plant.mass, controller.base_rate,
    /// sensor.position_noise, ...) and the values it takes (A..B: the integers from A to B);
    /// several --set sweep their product
    #[arg(long = "set", value_name = "KEY=V1,V2,...", required_unless_present = "sample")]
    pub set: Vec<String>,
    /// KEY=uniform(A,B) or KEY=loguniform(A,B): a field drawn at random for each of --samples
    #[arg(long = "sample", value_name = "KEY=DIST(A,B)", requires = "samples")]
    pub sample: Vec<String>,
    /// How many random samples (each one point, times the --set grid)
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=MAX_POINTS as i64), requires = "sample")]
    pub samples: Option<u32>,
    /// The samples' seed: one seed, one campaign
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Directory of the sweep (default: <output.dir>/<name>-sweep-<UTC timestamp>)
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub engine: EngineArgs,
    /// Runs at once (default: one per core; 1 for transports other than direct)
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=64))]
    pub jobs: Option<u32>,
    /// No trace files in the runs
    #[arg(long)]
    pub no_traces: bool,
    /// No plots of the single runs (the sweep's own plot is drawn)
    #[arg(long)]
    pub no_plots: bool,
    /// Prefix of the points' sessions (each point gets <session>/<its directory>-<random>, so
    /// points at once never meet; default run-<pid>)
    #[arg(long)]
    pub session: Option<String>,
}

/// One swept field and its values, as TOML values.
#[derive(Clone, Debug, PartialEq)]
struct Axis {
    key: String,
    values: Vec<toml::Value>,
}

fn parse_axis(arg: &str) -> Result<Axis, CliError> {
    let (key, list) = arg.split_once('=').ok_or_else(|| CliError::Flag(format!("--set {arg:?}: expected KEY=V1,V2,...")))?;
    let key = key.trim();
    if key.is_empty() || key.split('.').any(|part| part.trim().is_empty()) {
        return Err(CliError::Flag(format!("--set {arg:?}: the key must be a dotted path such as plant.mass")));
    }
    let mut values = Vec::new();
    for raw in list.split(',') {
        let raw = raw.trim();
        if raw.is_empty() {
            return Err(CliError::Flag(format!("--set {key}: an empty value in {list:?}")));
        }
        if let Some((from, to)) = integer_range(raw) {
            // Counted before it is made: 1..10000000 is refused, not allocated.
            let n = to.checked_sub(from).and_then(|d| usize::try_from(d).ok()).and_then(|d| d.checked_add(1)).filter(|&n| values.len() + n <= MAX_POINTS);
            if to < from || n.is_none() {
                return Err(CliError::Flag(format!("--set {key}: the range {raw} is empty or longer than {MAX_POINTS} values")));
            }
            values.extend((from..=to).map(toml::Value::Integer));
            continue;
        }
        // A TOML literal (number, boolean, quoted string), else the text as a string.
        values.push(
            toml::from_str::<toml::Table>(&format!("v = {raw}")).ok().and_then(|mut t| t.remove("v")).unwrap_or_else(|| toml::Value::String(raw.to_string())),
        );
    }
    Ok(Axis { key: key.to_string(), values })
}

/// `A..B` with A and B integers (both ends included).
fn integer_range(raw: &str) -> Option<(i64, i64)> {
    let (a, b) = raw.split_once("..")?;
    Some((a.trim().parse().ok()?, b.trim().parse().ok()?))
}

/// How a sampled field is drawn.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Distribution {
    Uniform {
        low: f64,
        high: f64,
    },
    /// log-uniform: uniform in the logarithm (noise levels, spanning decades).
    LogUniform {
        low: f64,
        high: f64,
    },
}

impl Distribution {
    /// The value at u in (0, 1).
    fn at(self, u: f64) -> f64 {
        match self {
            Distribution::Uniform { low, high } => low + (high - low) * u,
            Distribution::LogUniform { low, high } => (low.ln() + (high.ln() - low.ln()) * u).exp(),
        }
    }

    fn ends(self) -> [f64; 2] {
        match self {
            Distribution::Uniform { low, high } | Distribution::LogUniform { low, high } => [low, high],
        }
    }
}

/// One sampled field.
#[derive(Clone, Debug, PartialEq)]
struct Sampled {
    key: String,
    distribution: Distribution,
}

fn parse_sample(arg: &str) -> Result<Sampled, CliError> {
    let bad = |why: &str| CliError::Flag(format!("--sample {arg:?}: {why}"));
    let (key, dist) = arg.split_once('=').ok_or_else(|| bad("expected KEY=uniform(A,B) or KEY=loguniform(A,B)"))?;
    let key = key.trim();
    if key.is_empty() || key.split('.').any(|part| part.trim().is_empty()) {
        return Err(bad("the key must be a dotted path such as plant.mass"));
    }
    let dist = dist.trim();
    let (name, args) = dist.strip_suffix(')').and_then(|d| d.split_once('(')).ok_or_else(|| bad("expected uniform(A,B) or loguniform(A,B)"))?;
    let ends: Vec<f64> = args.split(',').map(|v| v.trim().parse::<f64>()).collect::<Result<_, _>>().map_err(|e| bad(&format!("the bounds: {e}")))?;
    let [low, high] = ends[..] else { return Err(bad("two bounds, A and B")) };
    if !(low.is_finite() && high.is_finite()) || low >= high {
        return Err(bad("the bounds must be finite with A < B"));
    }
    let distribution = match name.trim() {
        "uniform" => Distribution::Uniform { low, high },
        "loguniform" if low > 0.0 => Distribution::LogUniform { low, high },
        "loguniform" => return Err(bad("loguniform needs 0 < A")),
        other => return Err(bad(&format!("unknown distribution {other:?} (uniform, loguniform)"))),
    };
    Ok(Sampled { key: key.to_string(), distribution })
}

/// Sample `i` of the fields: the same for every grid point and on every machine.
fn draw(sampled: &[Sampled], seed: u64, i: u64) -> Vec<toml::Value> {
    sampled.iter().enumerate().map(|(k, s)| toml::Value::Float(s.distribution.at(quadhil_sim::instrument::uniform(seed, i, k as u64, 0x5eed)))).collect()
}

/// The scenario text with `key` set to `value` (intermediate tables made as needed).
fn with_value(table: &toml::Table, key: &str, value: &toml::Value) -> Result<toml::Table, CliError> {
    let mut out = table.clone();
    let parts: Vec<&str> = key.split('.').map(str::trim).collect();
    let (last, path) = parts.split_last().ok_or_else(|| CliError::Flag(format!("--set {key}: empty key")))?;
    let mut at = &mut out;
    for (i, part) in path.iter().enumerate() {
        let entry = at.entry(part.to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
        at = entry.as_table_mut().ok_or_else(|| CliError::Flag(format!("--set {key}: {} is a value, not a table", parts[..=i].join("."))))?;
    }
    at.insert(last.to_string(), value.clone());
    Ok(out)
}

/// Every point of the product of the axes, in order (the last axis varies fastest).
fn points(axes: &[Axis]) -> Result<Vec<Vec<toml::Value>>, CliError> {
    let n = axes.iter().try_fold(1usize, |n, a| n.checked_mul(a.values.len()).filter(|&n| n <= MAX_POINTS));
    let n = n.ok_or_else(|| CliError::Flag(format!("the sweep has more than {MAX_POINTS} points")))?;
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

pub fn sweep(args: &SweepArgs, stop: &Stop) -> ExitCode {
    match plan(args) {
        Ok(b) => {
            let show = Show { quiet: true, no_traces: args.no_traces, no_plots: args.no_plots, ..Show::default() };
            batch::run_batch(b, show, stop)
        }
        Err(e) => crate::error::report(&e),
    }
}

/// Every point built and checked, nothing written.
fn plan(args: &SweepArgs) -> Result<Batch, CliError> {
    let read = |e: String| CliError::Flag(format!("{}: {e}", args.file.display()));
    // The base file is checked first, and read only if it is a scenario file (size, kind).
    let base = Setup::load(&args.file, &Default::default())?;
    let text = std::fs::read_to_string(&args.file).map_err(|e| read(e.to_string()))?;
    let table: toml::Table = toml::from_str(&text).map_err(|e| read(e.to_string()))?;
    let axes = args.set.iter().map(|a| parse_axis(a)).collect::<Result<Vec<_>, _>>()?;
    let sampled = args.sample.iter().map(|a| parse_sample(a)).collect::<Result<Vec<_>, _>>()?;
    let samples = if sampled.is_empty() { 1 } else { args.samples.unwrap_or(1) as usize };
    let grid = points(&axes)?;
    if grid.len().checked_mul(samples).is_none_or(|n| n > MAX_POINTS) {
        return Err(CliError::Flag(format!("{} grid points x {samples} samples: more than {MAX_POINTS} runs", grid.len())));
    }
    // A distribution is refused at its ends, before a single point is drawn or run: the field's
    // own check, with its name and range, on the base scenario with the end put in.
    for s in &sampled {
        for end in s.distribution.ends() {
            let text = toml::to_string(&with_value(&table, &s.key, &toml::Value::Float(end))?).map_err(|e| CliError::Flag(e.to_string()))?;
            Setup::parse(&text, &format!("{} with {} = {end:?} (an end of --sample)", args.file.display(), s.key), &Default::default())?;
        }
    }
    let mut axes = axes;
    axes.extend(sampled.iter().map(|s| Axis { key: s.key.clone(), values: Vec::new() }));
    let grid: Vec<Vec<toml::Value>> =
        grid.iter().flat_map(|point| (0..samples as u64).map(|i| point.iter().cloned().chain(draw(&sampled, args.seed, i)).collect::<Vec<_>>())).collect();
    let dir =
        args.out.clone().unwrap_or_else(|| Path::new(&base.scenario.output.dir).join(format!("{}-sweep-{}", base.scenario.name, orchestrate::timestamp())));
    let prefix = own_session(args.session.as_deref());
    let mut runs = Vec::new();
    for (i, point) in grid.iter().enumerate() {
        let labels: Vec<(String, String)> = axes.iter().zip(point).map(|(a, v)| (a.key.clone(), shown(v))).collect();
        let origin = format!("{} with {}", args.file.display(), labels.iter().map(|(k, v)| format!("{k} = {v}")).collect::<Vec<_>>().join(", "));
        let varied = axes.iter().zip(point).try_fold(table.clone(), |t, (a, v)| with_value(&t, &a.key, v))?;
        let text = toml::to_string(&varied).map_err(|e| CliError::Flag(e.to_string()))?;
        let setup = Setup::parse(&text, &origin, &Default::default())?;
        // The grid's values name the directory, a sample its number (its drawn values are in
        // sweep.csv and the point's scenario.toml), cut to a length every file system takes.
        let grid_labels = &labels[..labels.len() - sampled.len()];
        let mut name = grid_labels.iter().map(|(k, v)| format!("{k}={v}")).collect::<Vec<_>>();
        if !sampled.is_empty() {
            name.push(format!("sample-{}", i % samples));
        }
        let mut name = safe(&format!("{i:03}-{}", name.join("_")));
        name.truncate(MAX_DIR_NAME);
        let rdir = dir.join(name);
        runs.push(Planned { session: orchestrate::batch_session(&prefix, &rdir), dir: rdir, labels, work: Work::fresh(setup, RunRecord::default()) });
    }
    let all_direct = runs.iter().all(|r| matches!(&r.work, Work::Fresh { scenario, .. } if scenario.transport.kind == TransportKind::Direct));
    let jobs = args.jobs.map_or_else(|| batch::default_jobs(all_direct), |j| j as usize);
    let engine = args.engine.engine(args.jobs)?;
    match engine {
        Engine::Here => batch::check_ports(&runs, jobs)?,
        Engine::Ray(_) => crate::orchestrate::ray::check(&runs)?,
    }
    Ok(Batch {
        dir,
        kind: Kind::Sweep { scenario: base.scenario.name.clone() },
        runs,
        jobs,
        engine,
        record: RunRecord { kind: RecordKind::Batch, ..RunRecord::default() },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axes_parse_and_multiply() {
        let a = parse_axis("plant.mass=0.8, 1.0,1.2").unwrap_or_else(|e| Axis { key: e.to_string(), values: vec![] });
        assert_eq!(a.key, "plant.mass");
        assert_eq!(a.values, [toml::Value::Float(0.8), toml::Value::Float(1.0), toml::Value::Float(1.2)]);
        let b = parse_axis("controller.scheme=pid-ilc,\"fuzzy-pid-ilc\"").unwrap_or_else(|e| Axis { key: e.to_string(), values: vec![] });
        assert_eq!(b.values, [toml::Value::String("pid-ilc".into()), toml::Value::String("fuzzy-pid-ilc".into())]);
        let grid = points(&[a, b]).unwrap_or_default();
        assert_eq!(grid.len(), 6);
        assert_eq!(grid[1], [toml::Value::Float(0.8), toml::Value::String("fuzzy-pid-ilc".into())]);
        for bad in ["plant.mass", "=1", "plant..mass=1", "plant.mass=1,,2"] {
            assert!(parse_axis(bad).is_err(), "{bad}");
        }
        let many: Vec<Axis> = (0..4).map(|i| Axis { key: format!("k{i}"), values: vec![toml::Value::Integer(0); 10] }).collect();
        assert!(points(&many).unwrap_err().to_string().contains("more than 1000"));
    }

    #[test]
    fn a_value_lands_at_its_path() {
        let t: toml::Table = toml::from_str("[plant]\nmass = 1.0\n[learning]\niterations = 3\n").unwrap_or_default();
        let out = with_value(&t, "plant.mass", &toml::Value::Float(1.2)).unwrap_or_default();
        assert_eq!(out["plant"]["mass"], toml::Value::Float(1.2));
        let out = with_value(&t, "sensor.position_noise", &toml::Value::Float(1e-3)).unwrap_or_default();
        assert_eq!(out["sensor"]["position_noise"], toml::Value::Float(1e-3));
        assert!(with_value(&t, "learning.iterations.x", &toml::Value::Integer(1)).unwrap_err().to_string().contains("learning.iterations is a value"));
    }

    #[test]
    fn integer_ranges_expand_and_long_ones_are_refused_unmade() {
        let a = parse_axis("sensor.seed=1..4,9").unwrap_or_else(|e| Axis { key: e.to_string(), values: vec![] });
        assert_eq!(a.values, [1, 2, 3, 4, 9].map(toml::Value::Integer));
        for bad in ["sensor.seed=5..1", "sensor.seed=1..10000000", "sensor.seed=0..9223372036854775807", "sensor.seed=1..1000,1001..1001"] {
            assert!(parse_axis(bad).is_err(), "{bad}");
        }
        // Not an integer range: a text value (the scenario's own check refuses it by name).
        assert_eq!(parse_axis("k=1.5..2").map(|a| a.values).unwrap_or_default(), [toml::Value::String("1.5..2".into())]);
    }

    #[test]
    fn samples_are_drawn_within_their_bounds_the_same_every_time() {
        let s = [parse_sample("plant.mass=uniform(0.8,1.2)"), parse_sample("sensor.position_noise = loguniform(1e-4, 1e-2)")];
        let s: Vec<Sampled> = s.into_iter().collect::<Result<_, _>>().unwrap_or_default();
        assert_eq!(s.len(), 2);
        let draws: Vec<Vec<toml::Value>> = (0..500).map(|i| draw(&s, 7, i)).collect();
        let column = |k: usize| -> Vec<f64> { draws.iter().filter_map(|d| d[k].as_float()).collect() };
        let (mass, noise) = (column(0), column(1));
        assert!(mass.iter().all(|m| (0.8..1.2).contains(m)) && noise.iter().all(|n| (1e-4..1e-2).contains(n)));
        // Uniform: mean near 1.0; log-uniform: as many draws below 1e-3 (the log midpoint) as above.
        let mean = mass.iter().sum::<f64>() / 500.0;
        assert!((mean - 1.0).abs() < 0.01, "{mean}");
        let below = noise.iter().filter(|n| **n < 1e-3).count();
        assert!((200..300).contains(&below), "{below}");
        // One seed, one campaign; another seed, another.
        assert_eq!(draw(&s, 7, 3), draws[3]);
        assert_ne!(draw(&s, 8, 3), draws[3]);
        for bad in [
            "plant.mass=uniform(1,1)",
            "plant.mass=uniform(1)",
            "plant.mass=loguniform(-1,1)",
            "plant.mass=gauss(0,1)",
            "plant.mass=uniform(0,inf)",
            "=uniform(0,1)",
            "plant.mass",
        ] {
            assert!(parse_sample(bad).is_err(), "{bad}");
        }
    }
}
