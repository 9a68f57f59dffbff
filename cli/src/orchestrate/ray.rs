//! A batch's points as tasks of a Ray cluster (`--engine ray`). We do not schedule: Ray does.
//! The driver is Python (`quadhil_client.ray_engine`, clients/python), because Ray's API is
//! Python's; this side plans, hands it the points, reads its events and verifies every run
//! directory that comes back before it is tabled.
//!
//! - **What runs**: each point's resolved scenario (the same text a local point writes as its
//!   scenario.toml), flown by `quadhil run` of this very binary on the worker. The binary goes
//!   through Ray's object store and is cached per node under its SHA-256, checked before use: no
//!   shared file system, and no worker ever runs another build.
//! - **What comes back**: the worker's run directory, unpacked at the point's place in the batch
//!   (as a local sweep lays it out), then verified as a resume would (digest chain, learning.bin,
//!   every trace present) and its summary.json's verdict and digest compared with the ones the
//!   verified files give. A point that does not verify is failed, never tabled as flown.
//! - **Ownership**: the driver is this process's child in a process group of its own, with the
//!   lifeline on its stdin (a stop, or this process's death, ends it), and it cancels its tasks.

use super::batch::{Batch, Campaign};
use super::{resume, Finished, Planned, Show, Work};
use crate::error::CliError;
use crate::rundir::Summary;
use quadhil_bridge::args::ControllerKind;
use quadhil_bridge::lifeline::Lifeline;
use quadhil_scenario::{Setup, TransportKind};
use quadhil_sim::{Exit, RunError, Stop};
use serde::{Deserialize, Serialize};
use std::io::{BufRead, Read};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// The campaign file the driver reads, in the batch directory.
const MANIFEST: &str = "ray-points.json";
/// The Python that runs the driver (default `python3`).
const PYTHON_ENV: &str = "QUADHIL_PYTHON";
/// A worker's summary.json larger than this is not read (ours are a few hundred kB at most).
const MAX_SUMMARY: u64 = 64 << 20;
/// How long a stopped driver has to cancel its tasks and end before it is killed.
const GRACE: Duration = Duration::from_secs(10);
/// The longest event line read from the driver.
const MAX_EVENT: usize = 1 << 20;

/// The Ray engine's settings.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct RayEngine {
    /// The cluster (HOST:PORT of its head); None: RAY_ADDRESS, else the one this machine runs.
    pub address: Option<String>,
}

#[derive(Serialize)]
struct Manifest<'a> {
    binary: PathBuf,
    address: Option<&'a str>,
    points: Vec<PointTask>,
}

#[derive(Serialize)]
struct PointTask {
    index: usize,
    dir: PathBuf,
    session: String,
    scenario: String,
    flags: Vec<&'static str>,
}

/// What the driver says, one line each.
#[derive(Deserialize)]
#[serde(tag = "event", rename_all = "kebab-case")]
enum Event {
    Started { cluster_cpus: f64, nodes: u32, binary_sha256: String },
    Point { index: usize, exit: Option<u8>, node: Option<String>, worker: Option<u32>, error: Option<String> },
}

/// A point's run can fly on a worker with nothing but this binary: direct runs, and iceoryx2
/// runs (its nodes are this binary's subcommands, on the worker's own shared memory). Zenoh
/// runs need their endpoints and routers where the worker is, and FMU runs the library beside
/// the binary: refused before anything runs.
pub fn check(runs: &[Planned]) -> Result<(), CliError> {
    for r in runs {
        match &r.work {
            Work::Fresh { scenario, .. } if matches!(scenario.transport.kind, TransportKind::Direct | TransportKind::Iceoryx2) => {}
            Work::Fresh { scenario, .. } => {
                return Err(CliError::Flag(format!(
                "--engine ray: {} uses transport {}; a Ray task flies direct or iceoryx2 runs (zenoh endpoints and the FMU's library are the worker's to have)",
                r.dir.display(),
                scenario.transport.kind
            )))
            }
            Work::Resume => return Err(CliError::Flag(format!("--engine ray: {} is a resume; resumes run here", r.dir.display()))),
        }
    }
    Ok(())
}

/// Flies every point of `batch` on the cluster; what each gave (None: not run).
pub fn fly(batch: &Batch, engine: &RayEngine, show: Show, stop: &Stop, campaign: &Campaign) -> Result<Vec<Option<Result<Finished, CliError>>>, CliError> {
    check(&batch.runs)?;
    let binary = std::env::current_exe().map_err(|e| CliError::Other(format!("--engine ray: cannot locate this quadhil binary: {e}")))?;
    let mut points = Vec::new();
    for (index, p) in batch.runs.iter().enumerate() {
        let Work::Fresh { scenario, .. } = &p.work else { continue };
        // A task shares its node with the node's other tasks (one CPU each).
        let mut flags = vec!["--one-core"];
        if show.no_traces {
            flags.push("--no-traces");
        }
        if show.no_plots {
            flags.push("--no-plots");
        }
        let dir = std::path::absolute(&p.dir).map_err(|e| CliError::file(&p.dir, e))?;
        points.push(PointTask { index, dir, session: p.session.clone(), scenario: scenario.to_toml(), flags });
    }
    let manifest_path = batch.dir.join(MANIFEST);
    let manifest = Manifest { binary, address: engine.address.as_deref(), points };
    let text = serde_json::to_string_pretty(&manifest).map_err(|e| CliError::Other(e.to_string()))?;
    std::fs::write(&manifest_path, text).map_err(|e| CliError::file(&manifest_path, e))?;

    let python = std::env::var_os(PYTHON_ENV).unwrap_or_else(|| "python3".into());
    let mut child = Command::new(&python)
        .args(["-m", "quadhil_client.ray_engine", "--manifest"])
        .arg(&manifest_path)
        .arg("--owner")
        .arg(std::process::id().to_string())
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .process_group(0)
        .spawn()
        .map_err(|e| CliError::Other(format!("--engine ray: cannot start the driver ({} -m quadhil_client.ray_engine): {e}", Path::new(&python).display())))?;
    let mut lifeline = Lifeline::new(child.stdin.take());
    let (tx, rx) = mpsc::channel();
    if let Some(out) = child.stdout.take() {
        std::thread::spawn(move || {
            // Bytes, not text: a line that is not UTF-8 (or too long, cut at MAX_EVENT) is an
            // event not understood, and the pipe is read to its end so the driver never blocks.
            let mut out = std::io::BufReader::new(out);
            let mut line = Vec::new();
            loop {
                line.clear();
                match (&mut out).take(MAX_EVENT as u64).read_until(b'\n', &mut line) {
                    Ok(0) | Err(_) => break,
                    Ok(_) => {
                        if tx.send(String::from_utf8_lossy(&line).trim().to_string()).is_err() {
                            break;
                        }
                    }
                }
            }
        });
    }
    let mut told: Vec<Option<(Option<u8>, Option<String>)>> = batch.runs.iter().map(|_| None).collect();
    let mut stopping: Option<Instant> = None;
    loop {
        match stopping {
            None => {
                if let Some(why) = stop.requested() {
                    lifeline.stop(why);
                    stopping = Some(Instant::now());
                }
            }
            // A driver that does not end when told (Ray itself stuck) is killed: nothing
            // outlives this process.
            Some(since) if since.elapsed() > GRACE => {
                let _ = child.kill();
            }
            Some(_) => {}
        }
        match rx.recv_timeout(Duration::from_millis(100)) {
            Ok(line) => match serde_json::from_str::<Event>(&line) {
                Ok(Event::Started { cluster_cpus, nodes, binary_sha256 }) => {
                    campaign.say(&format!("ray: {nodes} nodes, {cluster_cpus} CPUs; quadhil {}", binary_sha256.chars().take(12).collect::<String>()));
                }
                Ok(Event::Point { index, exit, node, worker, error }) => {
                    let Some(p) = batch.runs.get(index) else { continue };
                    let on = match (node, worker) {
                        (Some(n), Some(w)) => format!(" (on {n}, worker {w})"),
                        _ => String::new(),
                    };
                    let line = match (&exit, &error) {
                        (Some(0), None) => format!("flown{on}"),
                        (Some(code), e) => format!("exit {code}{on}: {}", e.as_deref().unwrap_or("")),
                        (None, e) => format!("failed: {}", e.as_deref().unwrap_or("")),
                    };
                    campaign.point_done(p, &line, exit != Some(0));
                    if let Some(slot) = told.get_mut(index) {
                        *slot = Some((exit, error));
                    }
                }
                Err(e) => campaign.say(&format!("ray: an event not understood ({e}): {line}")),
            },
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => break,
        }
    }
    let status = child.wait().map_err(|e| CliError::Other(format!("--engine ray: the driver: {e}")))?;
    let code = status.code().and_then(|c| u8::try_from(c).ok());
    if told.iter().all(Option::is_none) && stopping.is_none() && code != Some(0) {
        return Err(CliError::Other(format!(
            "--engine ray: the driver ended ({status}) before any point ran: see its message above (pip install \"./clients/python[ray]\"; a cluster: ray start --head)"
        )));
    }
    Ok(batch
        .runs
        .iter()
        .zip(told)
        .map(|(p, told)| {
            told.map(|(exit, error)| match exit {
                Some(code) => verified(p, code, error),
                None => Err(CliError::Run(RunError::other(error.unwrap_or_else(|| "the Ray task failed".into())))),
            })
        })
        .collect())
}

/// The point's run directory as it came back, verified: its scenario is the planned one, its
/// digest chain, checkpoint and traces hold, and its summary says what they say.
fn verified(p: &Planned, code: u8, error: Option<String>) -> Result<Finished, CliError> {
    let Work::Fresh { scenario, .. } = &p.work else { return Err(CliError::Flag("--engine ray: a resume".into())) };
    let dir = &p.dir;
    let summary_path = dir.join("summary.json");
    let written = read_summary(&summary_path).map_err(|why| {
        // No run directory (or no summary) came back: the worker's own words say why.
        CliError::Run(RunError::new(
            Exit::from_code(code),
            format!("{}: {why}{}", summary_path.display(), error.as_deref().map_or(String::new(), |e| format!("; {e}"))),
        ))
    })?;
    let resolved = dir.join("scenario.toml");
    let back = std::fs::read_to_string(&resolved).map_err(|e| CliError::file(&resolved, e))?;
    if back != scenario.to_toml() {
        return Err(CliError::file(&resolved, "not the scenario the point was planned with"));
    }
    let setup = Setup::from_scenario((**scenario).clone()).map_err(|(field, why)| CliError::Flag(format!("{}: {field}: {why}", dir.display())))?;
    let point = resume::verify(&setup, dir, ControllerKind::Quadhil, resume::Traces::IfPresent)?;
    let failure = (code != 0).then(|| RunError::new(Exit::from_code(code), written.error.clone().or(error).unwrap_or_else(|| format!("exit {code}"))));
    let digest = failure.is_none().then(|| quadhil_sim::trace::hex(&point.start.chain()));
    let summary = Summary::new(&setup.scenario, &point.start.metrics, written.wall_time_s.unwrap_or(f64::NAN), digest, failure.as_ref());
    let (verdict, said) = (summary.verdict.to_string().replace(' ', "-"), written.verdict.as_str());
    if verdict != said || summary.trace_digest != written.trace_digest {
        return Err(CliError::file(
            &summary_path,
            format!(
                "says {said} with digest {}, but its verified files give {verdict} with digest {}",
                written.trace_digest.as_deref().unwrap_or("none"),
                summary.trace_digest.as_deref().unwrap_or("none")
            ),
        ));
    }
    Ok(Finished { summary, failure })
}

/// What a worker's summary.json says that the verified files are compared with.
#[derive(Deserialize)]
struct Written {
    verdict: String,
    trace_digest: Option<String>,
    error: Option<String>,
    wall_time_s: Option<f64>,
}

fn read_summary(path: &Path) -> Result<Written, String> {
    let len = std::fs::metadata(path).map_err(|e| e.to_string())?.len();
    if len > MAX_SUMMARY {
        return Err(format!("{len} bytes, more than a summary has"));
    }
    let text = std::fs::read_to_string(path).map_err(|e| e.to_string())?;
    serde_json::from_str(&text).map_err(|e| e.to_string())
}
