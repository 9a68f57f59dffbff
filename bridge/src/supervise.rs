//! Running the two node programs as child processes: where they are, how they are started with
//! the resolved scenario, and how they are supervised (one failing ends the other, nothing
//! outlives a deadline).

use crate::lifeline::{self, Lifeline};
use quadhil_sim::Stop;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// Why the node programs could not be found or started (a run ends as `Exit::Other`).
#[derive(Debug)]
pub enum SpawnError {
    /// The running executable's own path is unknown.
    Locate(std::io::Error),
    /// A node program is not next to the running executable.
    NotFound { program: String, beside: PathBuf },
    /// The operating system refused to start a node program.
    Start { program: PathBuf, source: std::io::Error },
}

impl std::fmt::Display for SpawnError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SpawnError::Locate(e) => write!(f, "cannot locate the running executable: {e}"),
            SpawnError::NotFound { program, beside } => {
                write!(f, "{program} not found next to {}: build the workspace first (cargo build --release)", beside.display())
            }
            SpawnError::Start { program, source } => write!(f, "cannot start {}: {source}", program.display()),
        }
    }
}

impl std::error::Error for SpawnError {}

impl From<SpawnError> for quadhil_sim::RunError {
    fn from(e: SpawnError) -> quadhil_sim::RunError {
        quadhil_sim::RunError::other(e.to_string())
    }
}

/// A sibling executable of the running one (cargo puts all of a workspace's binaries together).
pub fn sibling(name: &str) -> Result<PathBuf, SpawnError> {
    let exe = std::env::current_exe().map_err(SpawnError::Locate)?;
    let dir = exe.parent().unwrap_or(Path::new("."));
    for candidate in [dir.join(name), dir.join("..").join(name)] {
        if candidate.is_file() {
            return Ok(candidate);
        }
    }
    Err(SpawnError::NotFound { program: name.to_string(), beside: exe })
}

/// How to start the two node programs: an executable and the arguments that come first.
#[derive(Clone, Debug)]
pub struct NodePrograms {
    pub plant: (PathBuf, Vec<String>),
    pub controller: (PathBuf, Vec<String>),
}

impl NodePrograms {
    /// The `plant-node` and `controller-node` binaries next to the running one (`hil`, benches).
    pub fn siblings() -> Result<NodePrograms, SpawnError> {
        Ok(NodePrograms { plant: (sibling("plant-node")?, vec![]), controller: (sibling("controller-node")?, vec![]) })
    }

    /// The running executable's own `plant-node` and `controller-node` subcommands (`quadhil`).
    pub fn this_executable() -> Result<NodePrograms, SpawnError> {
        let exe = std::env::current_exe().map_err(SpawnError::Locate)?;
        Ok(NodePrograms { plant: (exe.clone(), vec!["plant-node".into()]), controller: (exe, vec!["controller-node".into()]) })
    }
}

/// Outcome of one child process.
#[derive(Debug)]
pub struct ChildResult {
    pub name: &'static str,
    pub status: Option<ExitStatus>,
    /// It had to be killed because it outlived its peer, the deadline or a stop's grace.
    pub killed: bool,
}

/// A started node: the process and the launcher's end of its lifeline.
pub struct Spawned {
    pub name: &'static str,
    pub child: Child,
    pub lifeline: Lifeline,
}

/// Waits for the children; once one has failed, the others get `grace` to end on their own
/// before they are killed, and nothing outlives `deadline`. A stop request is passed down each
/// lifeline (the children stop at a step boundary and write their files); a child still there
/// `lifeline::GRACE` later is killed.
pub fn supervise(mut children: Vec<Spawned>, grace: Duration, deadline: Duration, stop: &Stop) -> Vec<ChildResult> {
    let start = Instant::now();
    let mut results: Vec<Option<ChildResult>> = children.iter().map(|_| None).collect();
    let mut failed_at: Option<Instant> = None;
    let mut stopped_at: Option<Instant> = None;
    loop {
        for (i, c) in children.iter_mut().enumerate() {
            if results[i].is_none() {
                if let Ok(Some(status)) = c.child.try_wait() {
                    if !status.success() && failed_at.is_none() {
                        failed_at = Some(Instant::now());
                    }
                    results[i] = Some(ChildResult { name: c.name, status: Some(status), killed: false });
                }
            }
        }
        if results.iter().all(Option::is_some) {
            break;
        }
        if let (Some(why), None) = (stop.requested(), stopped_at) {
            stopped_at = Some(Instant::now());
            for c in &mut children {
                c.lifeline.stop(why);
            }
        }
        // The children's own watchdog ends them at GRACE; this is for one that cannot.
        let stop_overdue = stopped_at.is_some_and(|t| t.elapsed() > lifeline::GRACE + Duration::from_millis(300));
        let overdue = failed_at.is_some_and(|t| t.elapsed() > grace) || start.elapsed() > deadline || stop_overdue;
        if overdue {
            for (i, c) in children.iter_mut().enumerate() {
                if results[i].is_none() {
                    let _ = c.child.kill();
                    let status = c.child.wait().ok();
                    results[i] = Some(ChildResult { name: c.name, status, killed: true });
                }
            }
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    results.into_iter().flatten().collect()
}

/// How a child ended, in words: "exited with 3", "was killed by signal 9 (SIGKILL)".
pub fn describe(r: &ChildResult) -> String {
    use std::os::unix::process::ExitStatusExt;
    if r.killed {
        return "had to be killed (it outlived its peer or the deadline)".into();
    }
    match r.status {
        Some(s) => match (s.code(), s.signal()) {
            (Some(c), _) => format!("exited with {c}"),
            (None, Some(sig)) => format!("was killed by signal {sig}{}", signal_name(sig).map_or(String::new(), |n| format!(" ({n})"))),
            (None, None) => "ended without an exit code".into(),
        },
        None => "could not be waited for".into(),
    }
}

fn signal_name(sig: i32) -> Option<&'static str> {
    Some(match sig {
        1 => "SIGHUP",
        2 => "SIGINT",
        6 => "SIGABRT",
        9 => "SIGKILL",
        11 => "SIGSEGV",
        13 => "SIGPIPE",
        15 => "SIGTERM",
        _ => return None,
    })
}

/// Starts a node in a process group of its own (a Ctrl-C at the terminal reaches the launcher
/// only, which stops the node at a step boundary), with its lifeline on stdin (`--lifeline`).
pub fn spawn(name: &'static str, exe: &Path, args: &[String]) -> Result<Spawned, SpawnError> {
    let mut child = Command::new(exe)
        .args(args)
        .arg("--lifeline")
        .stdin(Stdio::piped())
        .process_group(0)
        .spawn()
        .map_err(|source| SpawnError::Start { program: exe.to_path_buf(), source })?;
    let lifeline = Lifeline::new(child.stdin.take());
    Ok(Spawned { name, child, lifeline })
}

/// What `run_processes` starts.
pub struct Nodes<'a> {
    pub programs: NodePrograms,
    /// The resolved scenario (overrides applied): both nodes read exactly this file.
    pub scenario_file: &'a Path,
    pub session: &'a str,
    /// A silent peer's timeout: how long one node may outlive the other.
    pub timeout: Duration,
    pub fmu: Option<&'a Path>,
    /// Gets trace.csv, digest.txt (on success) and metrics.csv.
    pub out: &'a Path,
    pub plant_extra: Vec<String>,
    pub controller_extra: Vec<String>,
    /// Start only the plant node, for a controller someone else starts (`--controller external`).
    pub external_controller: bool,
    /// The plant writes trace.csv (its digest needs none).
    pub trace: bool,
}

/// Runs a plant node and a controller node as child processes and waits for both (a stop
/// request stops them); returns the worst exit code (0 = both succeeded).
pub fn run_processes(nodes: &Nodes<'_>, stop: &Stop) -> Result<u8, SpawnError> {
    let (plant_exe, mut plant_args) = nodes.programs.plant.clone();
    let (controller_exe, mut controller_args) = nodes.programs.controller.clone();
    let common = ["--scenario".to_string(), nodes.scenario_file.display().to_string(), "--session".into(), nodes.session.to_string()];
    let out = |f: &str| nodes.out.join(f).display().to_string();
    plant_args.extend(common.iter().cloned());
    if nodes.trace {
        plant_args.extend(["--trace".into(), out("trace.csv")]);
    }
    plant_args.extend(["--digest-file".into(), out("digest.txt"), "--error-file".into(), out("plant.error")]);
    if let Some(f) = nodes.fmu {
        plant_args.extend(["--fmu".into(), f.display().to_string()]);
    }
    plant_args.extend(nodes.plant_extra.iter().cloned());
    controller_args.extend(common);
    controller_args.extend(["--metrics".into(), out("metrics.csv"), "--error-file".into(), out("controller.error")]);
    controller_args.extend(nodes.controller_extra.iter().cloned());
    for stale in ["digest.txt", "plant.error", "controller.error"] {
        let _ = std::fs::remove_file(nodes.out.join(stale));
    }
    let mut children = vec![spawn("plant", &plant_exe, &plant_args)?];
    if !nodes.external_controller {
        children.push(spawn("controller", &controller_exe, &controller_args)?);
    }
    let results = supervise(children, nodes.timeout * 3 + Duration::from_secs(2), Duration::from_secs(24 * 3600), stop);
    let mut code = 0u8;
    for r in results {
        let c = r.status.and_then(|s| s.code()).map_or(1, |c| c.clamp(0, 255) as u8);
        if c != 0 || r.killed || r.status.is_none() {
            // A node that stopped because it was asked to is no news.
            let asked = stop.requested().is_some() && !r.killed && quadhil_sim::Exit::from_code(c).is_interrupted();
            if !asked {
                eprintln!("{} node {}", r.name, describe(&r));
            }
            code = code.max(c.max(1));
        }
    }
    Ok(code)
}
