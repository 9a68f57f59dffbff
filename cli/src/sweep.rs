//! `quadhil sweep FILE --set plant.mass=0.8,1.0,1.2 [--set ...]`: one run per point of the
//! product of the values, on every core at once, each in a run directory of its own, and a sweep
//! table (sweep.csv, sweep.json) with a plot of the final error and the iterations to 1 mm per
//! point. `quadhil run A.toml B.toml ...` runs several scenario files the same way.

use crate::error::CliError;
use crate::orchestrate::batch::{self, Batch, Kind};
use crate::orchestrate::{self, own_session, Planned, Show, Work};
use crate::rundir::{RecordKind, RunRecord};
use quadhil_scenario::{Setup, TransportKind};
use quadhil_sim::Stop;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Most runs one sweep may make: a product of long value lists is refused before anything runs.
const MAX_POINTS: usize = 1000;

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
    let values = list
        .split(',')
        .map(|raw| {
            let raw = raw.trim();
            if raw.is_empty() {
                return Err(CliError::Flag(format!("--set {key}: an empty value in {list:?}")));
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
    let grid = points(&axes)?;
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
        let name = labels.iter().map(|(k, v)| format!("{k}={v}")).collect::<Vec<_>>().join("_");
        let rdir = dir.join(safe(&format!("{i:03}-{name}")));
        runs.push(Planned {
            session: orchestrate::batch_session(&prefix, &rdir),
            dir: rdir,
            labels,
            work: Work::Fresh { setup: Box::new(setup), record: RunRecord::default() },
        });
    }
    let all_direct = runs.iter().all(|r| matches!(&r.work, Work::Fresh { setup, .. } if setup.scenario.transport.kind == TransportKind::Direct));
    let jobs = args.jobs.map_or_else(|| batch::default_jobs(all_direct), |j| j as usize);
    batch::check_ports(&runs, jobs)?;
    Ok(Batch {
        dir,
        kind: Kind::Sweep { scenario: base.scenario.name.clone() },
        runs,
        jobs,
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
}
