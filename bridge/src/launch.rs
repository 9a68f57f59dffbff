//! Command-line pieces shared by the node binaries and the launcher: transport settings, opening
//! a transport, and running both nodes as child processes.

use crate::lockstep::{Chaos, Fault};
use crate::transport::{channel, iceoryx, zenoh, Side, Transport};
use quadhil_scenario::{Scenario, TransportKind, WaitMode, ZenohMode};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus};
use std::time::{Duration, Instant};

/// Transport settings: the scenario's, with command-line overrides applied.
#[derive(Clone, Debug, clap::Args)]
pub struct TransportArgs {
    /// in-process, iceoryx2 or zenoh (default: the scenario's [transport] kind)
    #[arg(long, value_parser = parse_kind)]
    pub transport: Option<TransportKind>,
    /// Names this run's topics, so runs side by side do not meet
    #[arg(long, default_value = "default")]
    pub session: String,
    /// zenoh: peer or client (default: the scenario's)
    #[arg(long, value_parser = parse_zenoh_mode)]
    pub zenoh_mode: Option<ZenohMode>,
    /// zenoh peer mode: where the plant listens and the controller connects (e.g. tcp/127.0.0.1:7461)
    #[arg(long)]
    pub zenoh_endpoint: Option<String>,
    /// zenoh client mode: the router's endpoint (e.g. tcp/10.0.0.1:7447)
    #[arg(long)]
    pub zenoh_router: Option<String>,
    /// zenoh: a JSON5 config file to start from
    #[arg(long)]
    pub zenoh_config: Option<String>,
    /// iceoryx2: event or spin-then-block
    #[arg(long, value_parser = parse_wait)]
    pub iceoryx_wait: Option<WaitMode>,
    /// A silent peer ends the run after this many ms (default: the scenario's)
    #[arg(long)]
    pub timeout_ms: Option<u64>,
    /// Override the scenario's learning.iterations (both nodes must agree)
    #[arg(long)]
    pub iterations: Option<u32>,
}

fn parse_kind(s: &str) -> Result<TransportKind, String> {
    match s {
        "in-process" => Ok(TransportKind::InProcess),
        "iceoryx2" => Ok(TransportKind::Iceoryx2),
        "zenoh" => Ok(TransportKind::Zenoh),
        _ => Err(format!("{s:?}: want in-process, iceoryx2 or zenoh")),
    }
}

fn parse_zenoh_mode(s: &str) -> Result<ZenohMode, String> {
    match s {
        "peer" => Ok(ZenohMode::Peer),
        "client" => Ok(ZenohMode::Client),
        _ => Err(format!("{s:?}: want peer or client")),
    }
}

fn parse_wait(s: &str) -> Result<WaitMode, String> {
    match s {
        "event" => Ok(WaitMode::Event),
        "spin-then-block" | "spin" => Ok(WaitMode::SpinThenBlock),
        _ => Err(format!("{s:?}: want event or spin-then-block")),
    }
}

pub fn kind_name(k: TransportKind) -> &'static str {
    match k {
        TransportKind::InProcess => "in-process",
        TransportKind::Iceoryx2 => "iceoryx2",
        TransportKind::Zenoh => "zenoh",
    }
}

impl TransportArgs {
    /// Applies the overrides to the scenario (iterations change its digest: pass them to both).
    pub fn apply(&self, scenario: &mut Scenario) {
        let t = &mut scenario.transport;
        if let Some(k) = self.transport {
            t.kind = k;
        }
        if let Some(m) = self.zenoh_mode {
            t.zenoh.mode = m;
        }
        if let Some(e) = &self.zenoh_endpoint {
            t.zenoh.endpoint = e.clone();
        }
        if let Some(r) = &self.zenoh_router {
            t.zenoh.router = r.clone();
        }
        if let Some(c) = &self.zenoh_config {
            t.zenoh.config_file = Some(c.clone());
        }
        if let Some(w) = self.iceoryx_wait {
            t.iceoryx2.wait = w;
        }
        if let Some(ms) = self.timeout_ms {
            t.timeout_ms = ms;
        }
        if let Some(n) = self.iterations {
            scenario.learning.iterations = n;
        }
    }

    /// The arguments that reproduce these settings on a child node's command line.
    pub fn to_args(&self, scenario: &Scenario) -> Vec<String> {
        let t = &scenario.transport;
        let mut a = vec![
            "--transport".into(),
            kind_name(t.kind).into(),
            "--session".into(),
            self.session.clone(),
            "--timeout-ms".into(),
            t.timeout_ms.to_string(),
            "--iterations".into(),
            scenario.learning.iterations.to_string(),
            "--zenoh-mode".into(),
            match t.zenoh.mode {
                ZenohMode::Peer => "peer".into(),
                ZenohMode::Client => "client".into(),
            },
            "--zenoh-endpoint".into(),
            t.zenoh.endpoint.clone(),
            "--zenoh-router".into(),
            t.zenoh.router.clone(),
            "--iceoryx-wait".into(),
            match t.iceoryx2.wait {
                WaitMode::Event => "event".into(),
                WaitMode::SpinThenBlock => "spin-then-block".into(),
            },
        ];
        if let Some(c) = &t.zenoh.config_file {
            a.extend(["--zenoh-config".into(), c.clone()]);
        }
        a
    }
}

/// Loads a scenario file, applies the command-line overrides and builds its runtime pieces; the
/// error (file, line, field) is the one to print before exiting with 2.
pub fn load(path: &Path, overrides: &TransportArgs) -> Result<(Scenario, quadhil_scenario::Setup), String> {
    let mut scenario = Scenario::load(path).map_err(|e| e.to_string())?;
    overrides.apply(&mut scenario);
    let setup = quadhil_scenario::Setup::new(&scenario).map_err(|(field, message)| format!("{}: {field}: {message}", path.display()))?;
    Ok((scenario, setup))
}

/// Opens this node's end of the scenario's (cross-process) transport.
pub fn open(scenario: &Scenario, side: Side, session: &str) -> Result<Box<dyn Transport>, String> {
    let t = &scenario.transport;
    match t.kind {
        TransportKind::InProcess => Err("in-process runs both sides in one process: use the launcher (hil) for it".into()),
        TransportKind::Iceoryx2 => {
            let wait = match t.iceoryx2.wait {
                WaitMode::Event => iceoryx::Wait::Event,
                WaitMode::SpinThenBlock => iceoryx::Wait::SpinThenBlock,
            };
            Ok(Box::new(iceoryx::IceoryxTransport::open(side, session, wait)?))
        }
        TransportKind::Zenoh => {
            let mode = match t.zenoh.mode {
                ZenohMode::Peer => zenoh::ZenohMode::Peer { endpoint: t.zenoh.endpoint.clone() },
                ZenohMode::Client => zenoh::ZenohMode::Client { router: t.zenoh.router.clone() },
            };
            let patience = Duration::from_millis(t.timeout_ms);
            Ok(Box::new(zenoh::ZenohTransport::open(side, session, &mode, t.zenoh.config_file.as_deref(), patience)?))
        }
    }
}

pub fn in_process_pair() -> (channel::ChannelTransport, channel::ChannelTransport) {
    channel::pair()
}

pub fn parse_chaos(seed: Option<u64>, max_us: Option<u64>) -> Option<Chaos> {
    max_us.filter(|&m| m > 0).map(|max_us| Chaos { seed: seed.unwrap_or(1), max_us })
}

pub fn parse_fault(s: &str) -> Result<Fault, String> {
    let (kind, step) = s.split_once(':').ok_or_else(|| format!("{s:?}: want silent-at:STEP or wrong-step-at:STEP"))?;
    let step: u64 = step.parse().map_err(|_| format!("{s:?}: STEP must be an integer"))?;
    match kind {
        "silent-at" => Ok(Fault::SilentAt(step)),
        "wrong-step-at" => Ok(Fault::WrongStepAt(step)),
        _ => Err(format!("{s:?}: want silent-at:STEP or wrong-step-at:STEP")),
    }
}

/// A sibling executable of the running one (cargo puts all of a workspace's binaries together).
pub fn sibling(name: &str) -> Result<PathBuf, String> {
    let exe = std::env::current_exe().map_err(|e| format!("cannot locate the running executable: {e}"))?;
    let dir = exe.parent().ok_or("the executable has no directory")?;
    for candidate in [dir.join(name), dir.join("..").join(name)] {
        if candidate.is_file() {
            return Ok(candidate);
        }
    }
    Err(format!("{name} not found next to {}: build the workspace first (cargo build --release)", exe.display()))
}

/// The FMU to host: the given path, or target/fmu/quadrotor.fmu packaged on the spot from the
/// libquadrotor.so built next to this executable.
pub fn fmu_path(given: Option<&Path>) -> Result<PathBuf, String> {
    if let Some(p) = given {
        return if p.is_file() { Ok(p.to_path_buf()) } else { Err(format!("FMU {} does not exist", p.display())) };
    }
    let lib = quadrotor::package::library_next_to_exe()?;
    let out = lib.parent().map_or_else(|| PathBuf::from("quadrotor.fmu"), |d| d.join("quadrotor.fmu"));
    quadrotor::package::write_fmu(&lib, &out)?;
    Ok(out)
}

/// Outcome of one child process.
#[derive(Debug)]
pub struct ChildResult {
    pub name: &'static str,
    pub status: Option<ExitStatus>,
    /// It had to be killed because it outlived its peer or the deadline.
    pub killed: bool,
}

/// Waits for both children; once one has failed, the other gets `grace` to end on its own before
/// it is killed, and nothing outlives `deadline`.
pub fn supervise(mut children: Vec<(&'static str, Child)>, grace: Duration, deadline: Duration) -> Vec<ChildResult> {
    let start = Instant::now();
    let mut results: Vec<Option<ChildResult>> = children.iter().map(|_| None).collect();
    let mut failed_at: Option<Instant> = None;
    loop {
        for (i, (name, child)) in children.iter_mut().enumerate() {
            if results[i].is_none() {
                if let Ok(Some(status)) = child.try_wait() {
                    if !status.success() && failed_at.is_none() {
                        failed_at = Some(Instant::now());
                    }
                    results[i] = Some(ChildResult { name, status: Some(status), killed: false });
                }
            }
        }
        if results.iter().all(Option::is_some) {
            break;
        }
        let overdue = failed_at.is_some_and(|t| t.elapsed() > grace) || start.elapsed() > deadline;
        if overdue {
            for (i, (name, child)) in children.iter_mut().enumerate() {
                if results[i].is_none() {
                    let _ = child.kill();
                    let status = child.wait().ok();
                    results[i] = Some(ChildResult { name, status, killed: true });
                }
            }
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    results.into_iter().flatten().collect()
}

pub fn spawn(name: &'static str, exe: &Path, args: &[String]) -> Result<(&'static str, Child), String> {
    Command::new(exe).args(args).spawn().map(|c| (name, c)).map_err(|e| format!("cannot start {}: {e}", exe.display()))
}

/// How to start the two node programs: an executable and the arguments that come first.
#[derive(Clone, Debug)]
pub struct NodePrograms {
    pub plant: (PathBuf, Vec<String>),
    pub controller: (PathBuf, Vec<String>),
}

impl NodePrograms {
    /// The `plant-node` and `controller-node` binaries next to the running one (`hil`, benches).
    pub fn siblings() -> Result<NodePrograms, String> {
        Ok(NodePrograms { plant: (sibling("plant-node")?, vec![]), controller: (sibling("controller-node")?, vec![]) })
    }

    /// The running executable's own `plant-node` and `controller-node` subcommands (`quadhil`).
    pub fn this_executable() -> Result<NodePrograms, String> {
        let exe = std::env::current_exe().map_err(|e| format!("cannot locate the running executable: {e}"))?;
        Ok(NodePrograms { plant: (exe.clone(), vec!["plant-node".into()]), controller: (exe, vec!["controller-node".into()]) })
    }
}

/// What `run_processes` starts.
pub struct Nodes<'a> {
    pub programs: NodePrograms,
    pub scenario_file: &'a Path,
    pub fmu: Option<&'a Path>,
    /// Gets trace.csv, digest.txt (on success) and metrics.csv.
    pub out: &'a Path,
    pub plant_extra: Vec<String>,
    pub controller_extra: Vec<String>,
}

/// Runs a plant node and a controller node as child processes for the scenario's transport and
/// waits for both; returns the worst exit code (0 = both succeeded).
pub fn run_processes(nodes: &Nodes<'_>, scenario: &Scenario, transport: &TransportArgs) -> Result<u8, String> {
    let (plant_exe, mut plant_args) = nodes.programs.plant.clone();
    let (controller_exe, mut controller_args) = nodes.programs.controller.clone();
    let common = transport.to_args(scenario);
    let path = nodes.scenario_file.display().to_string();
    let out = |f: &str| nodes.out.join(f).display().to_string();
    plant_args.extend(["--scenario".into(), path.clone(), "--trace".into(), out("trace.csv"), "--digest-file".into(), out("digest.txt")]);
    if let Some(f) = nodes.fmu {
        plant_args.extend(["--fmu".into(), f.display().to_string()]);
    }
    plant_args.extend(nodes.plant_extra.iter().cloned());
    plant_args.extend(common.iter().cloned());
    controller_args.extend(["--scenario".into(), path, "--metrics".into(), out("metrics.csv")]);
    controller_args.extend(nodes.controller_extra.iter().cloned());
    controller_args.extend(common);
    let _ = std::fs::remove_file(nodes.out.join("digest.txt"));
    let children = vec![spawn("plant", &plant_exe, &plant_args)?, spawn("controller", &controller_exe, &controller_args)?];
    let timeout = Duration::from_millis(scenario.transport.timeout_ms);
    let results = supervise(children, timeout * 3 + Duration::from_secs(2), Duration::from_secs(24 * 3600));
    let mut code = 0u8;
    for r in results {
        let c = r.status.and_then(|s| s.code()).map_or(1, |c| c.clamp(0, 255) as u8);
        if c != 0 || r.killed {
            eprintln!("{} node {}", r.name, if r.killed { "had to be killed".to_string() } else { format!("exited with {c}") });
            code = code.max(c.max(1));
        }
    }
    Ok(code)
}
