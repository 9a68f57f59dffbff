//! A run directory: resolved scenario, summary.json, iterations.csv, traces/iteration-NNN.csv,
//! plots/. Every file is written as the run goes, so an interrupted run keeps what it did, and
//! every file is read back by column name.

use quadhil_controller::learning::{Scheme, TrialMetrics, CHANNELS};
use quadhil_controller::trajectory::Trajectory;
use quadhil_scenario::TransportKind;
use quadhil_sim::trace::{metrics_header, metrics_row, read_metrics, RowsDigest, Table};
use quadhil_sim::{FileError, Sample};
use quadrotor::outputs::COMMAND_COLUMNS;
use serde::Serialize;
use sha2::Digest;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// The columns of traces/iteration-NNN.csv: time, true position, reference, true error,
/// measured position (`_m`, what the controller saw), attitude, command.
pub const TRACE_COLUMNS: [&str; 20] = [
    "time", "x", "y", "z", "x_d", "y_d", "z_d", "e_x", "e_y", "e_z", "x_m", "y_m", "z_m", "phi", "theta", "psi", COMMAND_COLUMNS[0], COMMAND_COLUMNS[1],
    COMMAND_COLUMNS[2], COMMAND_COLUMNS[3],
];

pub fn trace_path(dir: &Path, trial: u32) -> PathBuf {
    dir.join("traces").join(format!("iteration-{trial:03}.csv"))
}

/// One iteration's trace file; the digest of its rows goes into the run's chain log.
pub struct TraceFile {
    w: BufWriter<File>,
    path: PathBuf,
    trajectory: Trajectory,
    rows: RowsDigest,
}

impl TraceFile {
    pub fn create(dir: &Path, trial: u32, trajectory: &Trajectory) -> Result<TraceFile, FileError> {
        let p = trace_path(dir, trial);
        if let Some(d) = p.parent() {
            std::fs::create_dir_all(d).map_err(|e| FileError::io("cannot create", d, e))?;
        }
        let f = File::create(&p).map_err(|e| FileError::io("cannot create", &p, e))?;
        let mut w = BufWriter::new(f);
        writeln!(w, "{}", TRACE_COLUMNS.join(",")).map_err(|e| FileError::io("cannot write", &p, e))?;
        Ok(TraceFile { w, path: p, trajectory: trajectory.clone(), rows: RowsDigest::default() })
    }

    pub fn row(&mut self, time: f64, sample: &Sample, command: &[f64; 4]) -> Result<(), FileError> {
        let r = self.trajectory.sample(time);
        let p = sample.truth.position;
        let m = sample.measured.position;
        let a = sample.truth.attitude;
        #[rustfmt::skip]
        let v = [
            time, p[0], p[1], p[2], r.position[0], r.position[1], r.position[2],
            r.position[0] - p[0], r.position[1] - p[1], r.position[2] - p[2],
            m[0], m[1], m[2], a[0], a[1], a[2], command[0], command[1], command[2], command[3],
        ];
        let text: Vec<String> = v.iter().map(|x| format!("{x:?}")).collect();
        let line = text.join(",");
        writeln!(self.w, "{line}").map_err(|e| FileError::io("cannot write", &self.path, e))?;
        self.rows.add(&line);
        Ok(())
    }

    /// Flushes the file; the digest of the rows written (for the chain log).
    pub fn finish(mut self) -> Result<[u8; 32], FileError> {
        self.w.flush().map_err(|e| FileError::io("cannot write", &self.path, e))?;
        Ok(self.rows.take())
    }
}

pub struct IterationsFile(BufWriter<File>, PathBuf);

impl IterationsFile {
    pub fn create(dir: &Path) -> Result<IterationsFile, FileError> {
        let p = dir.join("iterations.csv");
        let f = File::create(&p).map_err(|e| FileError::io("cannot create", &p, e))?;
        let mut w = BufWriter::new(f);
        writeln!(w, "{}", metrics_header()).map_err(|e| FileError::io("cannot write", &p, e))?;
        Ok(IterationsFile(w, p))
    }

    /// Appends to the run's iterations.csv (created with its header if there is none).
    pub fn append(dir: &Path) -> Result<IterationsFile, FileError> {
        let p = dir.join("iterations.csv");
        if !p.is_file() {
            return IterationsFile::create(dir);
        }
        let f = std::fs::OpenOptions::new().append(true).open(&p).map_err(|e| FileError::io("cannot append to", &p, e))?;
        Ok(IterationsFile(BufWriter::new(f), p))
    }

    pub fn add(&mut self, m: &TrialMetrics) -> Result<(), FileError> {
        writeln!(self.0, "{}", metrics_row(m)).and_then(|_| self.0.flush()).map_err(|e| FileError::io("cannot write", &self.1, e))
    }
}

#[derive(Serialize)]
pub struct ChannelErrors {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub psi: f64,
    /// Pitch and roll against the attitude our controller commands: unknown for a controller
    /// of another team (its desired attitude never reaches the plant), so left out, not 0.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub theta: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub phi: Option<f64>,
}

impl ChannelErrors {
    fn of(v: &[f64; 6]) -> ChannelErrors {
        ChannelErrors { x: v[0], y: v[1], z: v[2], psi: v[3], theta: Some(v[4]), phi: Some(v[5]) }
    }

    fn forget_attitude(&mut self) {
        self.theta = None;
        self.phi = None;
    }
}

#[derive(Serialize)]
pub struct IterationSummary {
    pub trial: u32,
    pub max_position_error: f64,
    pub max_abs: ChannelErrors,
    /// When each channel's max |e| occurred [s].
    pub max_at: ChannelErrors,
    pub rms: ChannelErrors,
}

/// How a run ended, in summary.json.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Verdict {
    /// A trial reached eq 21's epsilon.
    Converged,
    /// All iterations ran without reaching epsilon (or none was set).
    NotConverged,
    /// The last trial's error is more than twice the best one's.
    Diverging,
    /// Stopped by a signal (Ctrl-C, SIGTERM, SIGHUP) or its launcher's death.
    Interrupted,
    /// The plant's state became non-finite (NaN or infinity): the trial was stopped there.
    Diverged,
    /// Two different messages of the run for one step: someone forges messages; the results
    /// are void.
    Tampered,
    /// A node or file failed (the error says which).
    Failed,
}

impl std::fmt::Display for Verdict {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let text = serde_json::to_value(self).ok().and_then(|v| v.as_str().map(str::to_string)).unwrap_or_default();
        f.write_str(&text.replace('-', " "))
    }
}

#[derive(Serialize)]
pub struct Summary {
    pub scenario: String,
    pub transport: TransportKind,
    /// Our controller's law; absent when an external controller flew (what it ran is its own).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub scheme: Option<Scheme>,
    pub iterations: Vec<IterationSummary>,
    pub epsilon: Option<f64>,
    /// First iteration whose max position error is within epsilon.
    pub iterations_to_epsilon: Option<u32>,
    pub verdict: Verdict,
    /// Why the run stopped early, for the diverged and failed verdicts.
    pub error: Option<String>,
    pub best_max_position_error: f64,
    pub final_max_position_error: f64,
    pub wall_time_s: f64,
    /// SHA-256 of every sample; only for a run that completed (null otherwise).
    pub trace_digest: Option<String>,
    pub channels: [&'static str; 6],
    /// Whose controller flew: ours (`scheme` is its law) or an external one (`scheme` is not
    /// what flew; the metrics are the plant's own judgement against the scenario's trajectory).
    pub controller: quadhil_bridge::args::ControllerKind,
    /// An external controller's name and version, as its Hello gave them to the plant.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub client: Option<String>,
    /// A paced run's deadline statistics (`bit_identical` says whether the digest still
    /// stands for the scenario: false under free-run).
    pub deadlines: Option<quadhil_bridge::pacing::DeadlineReport>,
    /// What each side's link dropped and re-sent (runs with a plant node): messages of
    /// strangers or other runs are counted here, never used.
    pub link: Option<LinkSummary>,
    /// What the user must know although the run went on (e.g. the pitch reached the Euler-angle
    /// singularity of eq 7, so attitudes from there on are not meaningful).
    pub warnings: Vec<String>,
}

#[derive(Serialize)]
pub struct LinkSummary {
    pub plant: Option<quadhil_bridge::lockstep::LinkCounts>,
    pub controller: Option<quadhil_bridge::lockstep::LinkCounts>,
}

impl Summary {
    /// The summary of a run that did `metrics` and ended with `failure` (an interruption is
    /// one: verdict `interrupted`).
    pub fn new(
        scenario: &quadhil_scenario::Scenario,
        metrics: &[TrialMetrics],
        wall: f64,
        digest: Option<String>,
        failure: Option<&quadhil_sim::RunError>,
    ) -> Summary {
        let errs: Vec<f64> = metrics.iter().map(TrialMetrics::max_position_error).collect();
        let best = errs.iter().copied().fold(f64::INFINITY, f64::min);
        let last = errs.last().copied().unwrap_or(f64::NAN);
        let epsilon = scenario.learning.epsilon;
        let to_eps = epsilon.and_then(|eps| metrics.iter().find(|m| m.max_position_error() <= eps).map(|m| m.trial));
        let verdict = if let Some(e) = failure {
            if e.is_divergence() {
                Verdict::Diverged
            } else if e.is_interruption() {
                Verdict::Interrupted
            } else if e.exit == quadhil_sim::Exit::Tampered {
                Verdict::Tampered
            } else {
                Verdict::Failed
            }
        } else {
            match quadhil_sim::evaluate::so_far(metrics, epsilon) {
                quadhil_sim::evaluate::SoFar::Converged => Verdict::Converged,
                quadhil_sim::evaluate::SoFar::Diverging => Verdict::Diverging,
                quadhil_sim::evaluate::SoFar::NotConverged => Verdict::NotConverged,
            }
        };
        Summary {
            scenario: scenario.name.clone(),
            transport: scenario.transport.kind,
            scheme: Some(scenario.controller.scheme),
            iterations: metrics
                .iter()
                .map(|m| IterationSummary {
                    trial: m.trial,
                    max_position_error: m.max_position_error(),
                    max_abs: ChannelErrors::of(&m.max_abs),
                    max_at: ChannelErrors::of(&m.max_at),
                    rms: ChannelErrors::of(&m.rms),
                })
                .collect(),
            epsilon,
            iterations_to_epsilon: to_eps,
            verdict,
            error: failure.map(|e| e.message.clone()),
            best_max_position_error: best,
            final_max_position_error: last,
            wall_time_s: wall,
            trace_digest: digest,
            channels: CHANNELS,
            controller: quadhil_bridge::args::ControllerKind::Quadhil,
            client: None,
            deadlines: None,
            link: None,
            warnings: vec![],
        }
    }

    /// An external controller flew: what the plant cannot know (the law, the attitude the
    /// controller commanded) is left out rather than reported as ours or as 0.
    pub fn flown_by(&mut self, controller: quadhil_bridge::args::ControllerKind) {
        self.controller = controller;
        if controller.is_foreign() {
            self.scheme = None;
            // Who flew: the name and version its Hello gave the plant.
            self.client = self.link.as_ref().and_then(|l| l.plant.as_ref()).map(|p| p.peer.clone()).filter(|p| !p.is_empty());
            for i in &mut self.iterations {
                for e in [&mut i.max_abs, &mut i.max_at, &mut i.rms] {
                    e.forget_attitude();
                }
            }
        }
    }

    pub fn write(&self, dir: &Path) -> Result<(), FileError> {
        let path = dir.join("summary.json");
        let text = serde_json::to_string_pretty(self).map_err(|e| FileError::content(path.display(), None, e.to_string()))?;
        std::fs::write(&path, text + "\n").map_err(|e| FileError::io("cannot write", &path, e))
    }
}

/// Reads iterations.csv back.
pub fn read_iterations(dir: &Path) -> Result<Vec<TrialMetrics>, FileError> {
    let path = dir.join("iterations.csv");
    if let Ok(t) = Table::read(&path) {
        warn_truncated(&path, &t);
    }
    read_metrics(&path)
}

/// Says that a file's last row was cut mid-write and left out (what a killed run leaves).
fn warn_truncated(path: &Path, t: &Table) {
    if let Some(line) = t.truncated {
        eprintln!("quadhil: {}:{line}: row cut short (a killed run?), left out", path.display());
    }
}

/// One iteration's trace, by column.
pub struct Trace {
    pub time: Vec<f64>,
    pub position: Vec<[f64; 3]>,
    pub reference: Vec<[f64; 3]>,
    pub error: Vec<[f64; 3]>,
}

/// Rows a plotted trace keeps: about the width of a figure in pixels, so a trace of any length
/// plots in the same memory (a 10^7-row trace in a few MB).
pub const PLOTTED_ROWS: usize = 4000;

/// Reads a traces/iteration-NNN.csv back by column name, decimated to [`PLOTTED_ROWS`].
pub fn read_trace(path: &Path) -> Result<Trace, FileError> {
    let t = Table::read_decimated(path, PLOTTED_ROWS)?;
    warn_truncated(path, &t);
    let col = |n: &str| t.column(n);
    let three = |names: [&str; 3]| -> Result<Vec<[f64; 3]>, FileError> {
        let idx = [col(names[0])?, col(names[1])?, col(names[2])?];
        Ok(t.rows.iter().map(|r| [r[idx[0]], r[idx[1]], r[idx[2]]]).collect())
    };
    let time = col("time")?;
    Ok(Trace {
        time: t.rows.iter().map(|r| r[time]).collect(),
        position: three(["x", "y", "z"])?,
        reference: three(["x_d", "y_d", "z_d"])?,
        error: three(["e_x", "e_y", "e_z"])?,
    })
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

/// What launched a run, kept in its directory as run.json so that `quadhil resume` goes on the
/// same way (whose controller, pacing, telemetry; a fleet's vehicles). Checked when read back:
/// it carries the SHA-256 of its own record.
#[derive(Clone, Debug, Default, PartialEq, Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunRecord {
    pub kind: RecordKind,
    pub controller: quadhil_bridge::args::ControllerKind,
    pub pacing: quadhil_bridge::pacing::PacingArgs,
    pub telemetry_listen: Option<String>,
    /// A fleet's vehicles (vehicles/v0 ...), each a run directory of its own.
    pub vehicles: Option<u32>,
}

/// What a directory with a run.json is.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RecordKind {
    /// One run: resumable.
    #[default]
    Run,
    /// A fleet: every vehicle's run resumes.
    Fleet,
    /// A sweep or several files: its points are runs of their own.
    Batch,
}

#[derive(Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct RecordFile {
    format: u32,
    record: RunRecord,
    /// SHA-256 (hex) of `record` as serialized.
    sha256: String,
}

pub const RECORD: &str = "run.json";

impl RunRecord {
    pub fn write(&self, dir: &Path) -> Result<(), FileError> {
        let path = dir.join(RECORD);
        let json = |e: serde_json::Error| FileError::content(path.display(), None, e.to_string());
        let record = serde_json::to_string(self).map_err(json)?;
        let sha256 = quadhil_sim::trace::hex(&sha2::Sha256::digest(record.as_bytes()));
        let file = RecordFile { format: 1, record: self.clone(), sha256 };
        let text = serde_json::to_string_pretty(&file).map_err(json)?;
        std::fs::write(&path, text + "\n").map_err(|e| FileError::io("cannot write", &path, e))
    }

    /// The record of `dir`, verified; None if it has none (a run of an older quadhil).
    pub fn read(dir: &Path) -> Result<Option<RunRecord>, FileError> {
        use std::io::Read;
        let path = dir.join(RECORD);
        let file = match File::open(&path) {
            Ok(f) => f,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(FileError::io("cannot read", &path, e)),
        };
        let mut text = String::new();
        file.take(64 * 1024).read_to_string(&mut text).map_err(|e| FileError::io("cannot read", &path, e))?;
        let bad = |reason: String| FileError::content(path.display(), None, reason);
        let parsed: RecordFile = serde_json::from_str(&text).map_err(|e| bad(e.to_string()))?;
        let record = serde_json::to_string(&parsed.record).map_err(|e| bad(e.to_string()))?;
        if parsed.format != 1 || quadhil_sim::trace::hex(&sha2::Sha256::digest(record.as_bytes())) != parsed.sha256 {
            return Err(bad("its checksum does not match its record (the file was edited)".into()));
        }
        Ok(Some(parsed.record))
    }
}
