//! A run directory: resolved scenario, summary.json, iterations.csv, traces/iteration-NNN.csv,
//! plots/. Every file is written as the run goes, so an interrupted run keeps what it did.

use quadhil_bridge::trace::{metrics_row, METRICS_HEADER};
use quadhil_controller::learning::{TrialMetrics, CHANNELS};
use quadhil_controller::trajectory::Trajectory;
use serde::Serialize;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

pub const TRACE_HEADER: &str = "time,x,y,z,x_d,y_d,z_d,e_x,e_y,e_z,phi,theta,psi,cmd1,cmd2,cmd3,cmd4";

pub fn trace_path(dir: &Path, trial: u32) -> PathBuf {
    dir.join("traces").join(format!("iteration-{trial:03}.csv"))
}

/// One iteration's trace file.
pub struct TraceFile {
    w: BufWriter<File>,
    trajectory: Trajectory,
}

impl TraceFile {
    pub fn create(dir: &Path, trial: u32, trajectory: &Trajectory) -> Result<TraceFile, String> {
        let p = trace_path(dir, trial);
        if let Some(d) = p.parent() {
            std::fs::create_dir_all(d).map_err(|e| format!("cannot create {}: {e}", d.display()))?;
        }
        let f = File::create(&p).map_err(|e| format!("cannot create {}: {e}", p.display()))?;
        let mut w = BufWriter::new(f);
        writeln!(w, "{TRACE_HEADER}").map_err(|e| e.to_string())?;
        Ok(TraceFile { w, trajectory: trajectory.clone() })
    }

    /// `state` in the plant's output layout (position, velocity, attitude, rates, rotor speeds).
    pub fn row(&mut self, time: f64, state: &[f64; 16], command: &[f64; 4]) -> Result<(), String> {
        let r = self.trajectory.sample(time);
        let p = &state[0..3];
        let v = [
            time, p[0], p[1], p[2], r.position[0], r.position[1], r.position[2],
            r.position[0] - p[0], r.position[1] - p[1], r.position[2] - p[2],
            state[6], state[7], state[8], command[0], command[1], command[2], command[3],
        ];
        let text: Vec<String> = v.iter().map(|x| format!("{x:?}")).collect();
        writeln!(self.w, "{}", text.join(",")).map_err(|e| format!("trace write: {e}"))
    }

    pub fn finish(mut self) -> Result<(), String> {
        self.w.flush().map_err(|e| format!("trace flush: {e}"))
    }
}

pub struct IterationsFile(BufWriter<File>);

impl IterationsFile {
    pub fn create(dir: &Path) -> Result<IterationsFile, String> {
        let p = dir.join("iterations.csv");
        let f = File::create(&p).map_err(|e| format!("cannot create {}: {e}", p.display()))?;
        let mut w = BufWriter::new(f);
        writeln!(w, "{METRICS_HEADER}").map_err(|e| e.to_string())?;
        Ok(IterationsFile(w))
    }

    pub fn add(&mut self, m: &TrialMetrics) -> Result<(), String> {
        writeln!(self.0, "{}", metrics_row(m)).and_then(|_| self.0.flush()).map_err(|e| format!("iterations.csv: {e}"))
    }
}

#[derive(Serialize)]
pub struct ChannelErrors {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub psi: f64,
    pub theta: f64,
    pub phi: f64,
}

impl ChannelErrors {
    fn of(v: &[f64; 6]) -> ChannelErrors {
        ChannelErrors { x: v[0], y: v[1], z: v[2], psi: v[3], theta: v[4], phi: v[5] }
    }
}

#[derive(Serialize)]
pub struct IterationSummary {
    pub trial: u32,
    pub max_position_error: f64,
    pub max_abs: ChannelErrors,
    pub rms: ChannelErrors,
}

#[derive(Serialize)]
pub struct Summary {
    pub scenario: String,
    pub transport: String,
    pub scheme: String,
    pub iterations: Vec<IterationSummary>,
    pub epsilon: Option<f64>,
    /// First iteration whose max position error is within epsilon.
    pub iterations_to_epsilon: Option<u32>,
    /// "converged" (reached epsilon), "not converged", "diverging" (last > 2 x best) or "interrupted".
    pub verdict: String,
    pub best_max_position_error: f64,
    pub final_max_position_error: f64,
    pub wall_time_s: f64,
    pub trace_digest: String,
    pub channels: [&'static str; 6],
}

impl Summary {
    pub fn new(scenario: &quadhil_scenario::Scenario, transport: &str, metrics: &[TrialMetrics], wall: f64, digest: String, interrupted: bool) -> Summary {
        let errs: Vec<f64> = metrics.iter().map(TrialMetrics::max_position_error).collect();
        let best = errs.iter().copied().fold(f64::INFINITY, f64::min);
        let last = errs.last().copied().unwrap_or(f64::NAN);
        let epsilon = scenario.learning.epsilon;
        let to_eps = epsilon.and_then(|eps| metrics.iter().find(|m| m.max_position_error() <= eps).map(|m| m.trial));
        let verdict = if interrupted {
            "interrupted"
        } else if to_eps.is_some() {
            "converged"
        } else if last > 2.0 * best {
            "diverging"
        } else {
            "not converged"
        };
        Summary {
            scenario: scenario.name.clone(),
            transport: transport.into(),
            scheme: format!("{:?}", scenario.controller.scheme),
            iterations: metrics
                .iter()
                .map(|m| IterationSummary {
                    trial: m.trial,
                    max_position_error: m.max_position_error(),
                    max_abs: ChannelErrors::of(&m.max_abs),
                    rms: ChannelErrors::of(&m.rms),
                })
                .collect(),
            epsilon,
            iterations_to_epsilon: to_eps,
            verdict: verdict.into(),
            best_max_position_error: best,
            final_max_position_error: last,
            wall_time_s: wall,
            trace_digest: digest,
            channels: CHANNELS,
        }
    }

    pub fn write(&self, dir: &Path) -> Result<(), String> {
        let text = serde_json::to_string_pretty(self).map_err(|e| e.to_string())?;
        std::fs::write(dir.join("summary.json"), text + "\n").map_err(|e| format!("summary.json: {e}"))
    }
}

/// Reads iterations.csv back: (trial, max per channel, rms per channel).
pub fn read_iterations(dir: &Path) -> Result<Vec<TrialMetrics>, String> {
    let p = dir.join("iterations.csv");
    let text = std::fs::read_to_string(&p).map_err(|e| format!("cannot read {}: {e}", p.display()))?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        let v: Vec<f64> = line.split(',').map(|x| x.trim().parse::<f64>()).collect::<Result<_, _>>().map_err(|e| format!("{}:{}: {e}", p.display(), i + 1))?;
        if v.len() != 13 {
            return Err(format!("{}:{}: expected 13 columns, got {}", p.display(), i + 1, v.len()));
        }
        let a = |o: usize| std::array::from_fn(|c| v[o + c]);
        out.push(TrialMetrics { trial: v[0] as u32, max_abs: a(1), max_at: [0.0; 6], rms: a(7) });
    }
    Ok(out)
}

/// Reads a trace back as rows of the TRACE_HEADER columns.
pub fn read_trace(path: &Path) -> Result<Vec<Vec<f64>>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    text.lines()
        .skip(1)
        .enumerate()
        .map(|(i, l)| l.split(',').map(|x| x.parse::<f64>()).collect::<Result<Vec<_>, _>>().map_err(|e| format!("{}:{}: {e}", path.display(), i + 2)))
        .collect()
}

/// The traces of a run, by trial.
pub fn traces(dir: &Path) -> Vec<(u32, PathBuf)> {
    let mut v: Vec<(u32, PathBuf)> = std::fs::read_dir(dir.join("traces"))
        .map(|rd| {
            rd.filter_map(|e| e.ok().map(|e| e.path()))
                .filter_map(|p| {
                    let n = p.file_stem()?.to_str()?.strip_prefix("iteration-")?.parse().ok()?;
                    Some((n, p))
                })
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}
