//! `hil-bench`: side by side per transport, (1) the raw ping-pong of lockstep-sized messages
//! (152-byte state out, 56-byte command back) through the same Transport, (2) the lockstep round
//! trip per step with the real FMU and controller, (3) the paper scenario's wall time.
//! `hil-bench [--round-trips N] [--paper-iterations K] [--write docs/BENCHMARKS.md]`

use clap::{Parser, Subcommand};
use quadhil_bridge::fmu_host::{fmu_path, FmuPlant, FmuVariables};
use quadhil_bridge::lockstep::{drive_plant, NodeOptions};
use quadhil_bridge::protocol::Message;
use quadhil_bridge::supervise::sibling;
use quadhil_bridge::transport::{self, channel, Side, Transport};
use quadhil_controller::learning::TrialMetrics;
use quadhil_scenario::{Scenario, Setup, TransportKind, WaitMode};
use quadhil_sim::trace::TraceWriter;
use quadhil_sim::{Learner, Observer, Plant, RunError, Sample};
use quadrotor::outputs::PlantOutputs;
use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::{Command, ExitCode, Stdio};
use std::time::{Duration, Instant};

/// Whatever a benchmark step failed at, in words (a bench reports and exits; nothing matches on it).
type BenchError = Box<dyn std::error::Error + Send + Sync>;

const STATE_BYTES: usize = 152;
const COMMAND_BYTES: usize = 56;

#[derive(Parser)]
struct Args {
    #[command(subcommand)]
    pong: Option<Pong>,
    /// Raw ping-pong round trips per transport
    #[arg(long, default_value_t = 20_000)]
    round_trips: usize,
    /// Trials of the full paper scenario (45 s each) per transport
    #[arg(long, default_value_t = 2)]
    paper_iterations: u32,
    /// Write the results as Markdown here
    #[arg(long)]
    write: Option<PathBuf>,
    /// Scenario to take the paper setup from
    #[arg(long, default_value = "scenarios/paper-helix.toml")]
    scenario: PathBuf,
    /// Only the transports whose label contains this (e.g. "in-process", "spin")
    #[arg(long)]
    only: Option<String>,
}

#[derive(Subcommand)]
enum Pong {
    /// (internal) the echo side of the raw ping-pong
    Pong {
        #[arg(long, value_enum)]
        transport: TransportKind,
        #[arg(long)]
        session: String,
        #[arg(long)]
        endpoint: String,
        #[arg(long, value_enum)]
        wait: WaitMode,
        #[arg(long)]
        n: usize,
        #[arg(long)]
        shared_memory: bool,
    },
}

/// How a zenoh pair on one host is linked.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Link {
    Tcp,
    /// A Unix domain socket (`unixsock-stream/PATH`).
    UnixSocket,
}

#[derive(Clone)]
struct Case {
    label: &'static str,
    kind: TransportKind,
    wait: WaitMode,
    link: Link,
    /// zenoh: every message through shared memory.
    shared_memory: bool,
}

fn configure(base: &Scenario, case: &Case, endpoint: &str) -> Scenario {
    let mut s = base.clone();
    s.transport.kind = case.kind;
    s.transport.iceoryx2.wait = case.wait;
    s.transport.zenoh.endpoint = endpoint.to_string();
    s.transport.zenoh.shared_memory = case.shared_memory;
    s.transport.timeout_ms = 10_000;
    s
}

fn free_endpoint(link: Link) -> String {
    match link {
        Link::Tcp => {
            let port = std::net::TcpListener::bind("127.0.0.1:0").and_then(|l| l.local_addr()).map_or(7461, |a| a.port());
            format!("tcp/127.0.0.1:{port}")
        }
        Link::UnixSocket => {
            static NEXT: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
            let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            let path = std::env::temp_dir().join(format!("hil-bench-{}-{n}.sock", std::process::id()));
            let _ = std::fs::remove_file(&path);
            format!("unixsock-stream/{}", path.display())
        }
    }
}

fn echo(t: &mut dyn Transport, n: usize) -> Result<(), BenchError> {
    t.wait_for_peer(Duration::from_secs(10))?;
    let reply = vec![7u8; COMMAND_BYTES];
    for _ in 0..n {
        t.recv(Duration::from_secs(10))?.ok_or("ping timed out")?;
        t.send(&reply)?;
    }
    Ok(())
}

fn ping(t: &mut dyn Transport, n: usize) -> Result<Vec<f64>, BenchError> {
    t.wait_for_peer(Duration::from_secs(10))?;
    let msg = vec![1u8; STATE_BYTES];
    let mut times = Vec::with_capacity(n);
    for _ in 0..n {
        let start = Instant::now();
        t.send(&msg)?;
        t.recv(Duration::from_secs(10))?.ok_or("pong timed out")?;
        times.push(start.elapsed().as_secs_f64() * 1e6);
    }
    Ok(times)
}

fn raw_ping_pong(base: &Scenario, case: &Case, n: usize) -> Result<Vec<f64>, BenchError> {
    let session = format!("bench-raw-{}", std::process::id());
    if case.kind == TransportKind::InProcess {
        let (mut a, mut b) = channel::pair();
        let pong = std::thread::spawn(move || echo(&mut b, n));
        let times = ping(&mut a, n)?;
        pong.join().map_err(|_| "pong thread panicked".to_string())??;
        return Ok(times);
    }
    let endpoint = free_endpoint(case.link);
    let s = configure(base, case, &endpoint);
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    let (kind, wait) = (case.kind.to_string(), case.wait.to_string());
    let mut pong = Command::new(exe);
    pong.args(["pong", "--transport", &kind, "--session", &session, "--endpoint", &endpoint, "--wait", &wait, "--n", &n.to_string()]);
    if case.shared_memory {
        pong.arg("--shared-memory");
    }
    let mut child = pong.stdout(Stdio::null()).spawn().map_err(|e| e.to_string())?;
    let mut t = transport::open(&s, Side::Plant, &session)?;
    let times = ping(t.as_mut(), n);
    let _ = child.wait();
    times
}

/// Marks the wall time at the end of each trial.
struct Marks(Vec<Instant>);

impl Observer for Marks {
    fn trial_ended(&mut self, _trial: u32, _metrics: Option<&TrialMetrics>) -> Result<(), RunError> {
        self.0.push(Instant::now());
        Ok(())
    }
}

/// Runs `setup` with the controller here and the plant in a thread or a plant-node process;
/// returns the wall time of each trial.
fn lockstep(setup: &Setup, case: &Case) -> Result<Vec<f64>, BenchError> {
    let session = format!("bench-lockstep-{}-{}", std::process::id(), setup.scenario.learning.iterations);
    let endpoint = free_endpoint(case.link);
    let setup = Setup::from_scenario(configure(&setup.scenario, case, &endpoint)).map_err(|(f, m)| format!("{f}: {m}"))?;
    let opts = NodeOptions { timeout: Duration::from_secs(10), chaos: None, fault: None, ..NodeOptions::default() };
    let mut marks = Marks(vec![Instant::now()]);
    if case.kind == TransportKind::InProcess {
        let fmu = fmu_path(None)?;
        let trace = TraceWriter::new(None, 1).map_err(|e| e.to_string())?;
        let outcome = quadhil_bridge::in_process::run(&setup, &fmu, trace, &opts, &opts, &Default::default(), &mut marks);
        outcome.controller.outcome.into_result().map_err(|e| e.message)?;
        if let Some(e) = outcome.plant.failure {
            return Err(e.message.into());
        }
    } else {
        let resolved = std::env::temp_dir().join(format!("hil-bench-{}-{}.toml", std::process::id(), setup.scenario.learning.iterations));
        std::fs::write(&resolved, setup.scenario.to_toml()).map_err(|e| e.to_string())?;
        let exe = sibling("plant-node")?;
        let args = ["--scenario".to_string(), resolved.display().to_string(), "--session".into(), session.clone()];
        let mut child = Command::new(exe).args(&args).stdout(Stdio::null()).spawn().map_err(|e| e.to_string())?;
        let mut t = transport::open(&setup.scenario, Side::Controller, &session)?;
        let r = drive_plant(&setup, t.as_mut(), &opts, &Default::default(), &mut marks);
        let _ = child.wait();
        let _ = std::fs::remove_file(&resolved);
        r.outcome.into_result().map_err(|e| e.message)?;
    }
    Ok(marks.0.windows(2).map(|w| (w[1] - w[0]).as_secs_f64()).collect())
}

/// The FMU plant with each State and Command round-tripped through the wire format, as the
/// lockstep does, but in one thread.
struct Encoded(FmuPlant);

impl Plant for Encoded {
    fn start_trial(&mut self, trial: u32, initial: &PlantOutputs) -> Result<PlantOutputs, RunError> {
        self.0.start_trial(trial, initial)
    }

    fn outputs(&mut self, step: u64) -> Result<Sample, RunError> {
        let s = self.0.outputs(step)?;
        match Message::decode(&Message::State { trial: 0, step, time_ns: 0, outputs: s.truth, measured: s.measured }.encode(1)).map(|f| f.message) {
            Ok(Message::State { outputs, measured, .. }) => Ok(Sample { truth: outputs, measured }),
            other => Err(RunError::other(format!("State round trip: {other:?}"))),
        }
    }

    fn step(&mut self, step: u64, time: f64, h: f64, command: &[f64; 4]) -> Result<(), RunError> {
        match Message::decode(&Message::Command { trial: 0, step, rotor_speed: *command }.encode(1)).map(|f| f.message) {
            Ok(Message::Command { rotor_speed, .. }) => self.0.step(step, time, h, &rotor_speed),
            other => Err(RunError::other(format!("Command round trip: {other:?}"))),
        }
    }
}

/// The trace digest of every sample, as the plant node keeps it, and when each trial ended.
struct Digest(TraceWriter, Marks);

impl Observer for Digest {
    fn state(&mut self, trial: u32, step: u64, time: f64, sample: &Sample) -> Result<(), RunError> {
        self.0.record_state(trial, step, time, sample).map_err(RunError::from)
    }

    fn final_state(&mut self, trial: u32, step: u64, time: f64, sample: &Sample) -> Result<(), RunError> {
        self.0.record_final(trial, step, time, sample).map_err(RunError::from)
    }

    fn command(&mut self, _trial: u32, _step: u64, command: &[f64; 4]) -> Result<(), RunError> {
        self.0.record_command(command).map_err(RunError::from)
    }

    fn trial_ended(&mut self, trial: u32, metrics: Option<&TrialMetrics>) -> Result<(), RunError> {
        self.1.trial_ended(trial, metrics)
    }
}

/// The same per-step work as the lockstep (FMU step and outputs, controller step, message encode
/// and decode, trace digest) in one thread with no transport: what a step costs besides the wire.
fn compute_per_step(setup: &Setup) -> Result<f64, BenchError> {
    let fmu = FmuPlant::load(&fmu_path(None)?, &FmuVariables::default(), &setup.fmu_parameters(), setup.scenario.disturbance.wind())?;
    let mut controller = setup.controller();
    let trials = 3;
    let mut learner = Learner::new(&mut controller, trials, None);
    let mut digest = Digest(TraceWriter::new(None, 1).map_err(|e| e.to_string())?, Marks(vec![Instant::now()]));
    quadhil_sim::run(&mut Encoded(fmu), &mut learner, setup.timing(), Some(&setup.reference), &mut digest).into_result().map_err(|e| e.message)?;
    let trials: Vec<f64> = digest.1 .0.windows(2).map(|w| (w[1] - w[0]).as_secs_f64()).collect();
    Ok(best(&trials) / (setup.steps + 1) as f64 * 1e6)
}

/// The fastest of several trials: this VM's speed drifts from second to second (other guests),
/// and the lockstep and the compute are timed a few seconds apart, so each takes its best trial.
fn best(trials: &[f64]) -> f64 {
    trials.iter().copied().fold(f64::INFINITY, f64::min)
}

fn stats(v: &[f64]) -> (f64, f64, f64) {
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let mean = s.iter().sum::<f64>() / s.len().max(1) as f64;
    let at = |q: f64| s.get(((s.len() as f64 - 1.0) * q).round() as usize).copied().unwrap_or(f64::NAN);
    (at(0.5), mean, at(0.99))
}

fn main() -> ExitCode {
    let args = Args::parse();
    if let Some(Pong::Pong { transport, session, endpoint, wait, n, shared_memory }) = &args.pong {
        return pong(*transport, session, endpoint, *wait, *n, *shared_memory);
    }
    let base = match Setup::load(&args.scenario, &Default::default()) {
        Ok(s) => s.scenario,
        Err(e) => {
            eprintln!("hil-bench: {e}");
            return ExitCode::from(2);
        }
    };
    let case = |label, kind, wait| Case { label, kind, wait, link: Link::Tcp, shared_memory: false };
    let zenoh = |label, link, shared_memory| Case { label, kind: TransportKind::Zenoh, wait: WaitMode::Event, link, shared_memory };
    let cases = [
        case("in-process (std channel)", TransportKind::InProcess, WaitMode::Event),
        case("iceoryx2, event wait", TransportKind::Iceoryx2, WaitMode::Event),
        case("iceoryx2, spin then block", TransportKind::Iceoryx2, WaitMode::SpinThenBlock),
        zenoh("zenoh peer, tcp", Link::Tcp, false),
        zenoh("zenoh peer, tcp, shared memory", Link::Tcp, true),
        zenoh("zenoh peer, unix socket", Link::UnixSocket, false),
        zenoh("zenoh peer, unix socket, shared memory", Link::UnixSocket, true),
    ];
    let mut md = String::new();
    let _ = writeln!(
        md,
        "| transport | raw ping-pong median / mean / p99 [us] | lockstep per step, mean [us] | compute per step, no transport [us] | lockstep / raw | (lockstep - compute) / raw | paper scenario, {} x 45 s trials [s] |",
        args.paper_iterations
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|");
    for case in cases.iter().filter(|c| args.only.as_deref().is_none_or(|o| c.label.contains(o))) {
        eprintln!("hil-bench: {}", case.label);
        let result = (|| -> Result<String, BenchError> {
            let raw = raw_ping_pong(&base, case, args.round_trips)?;
            let (med, mean, p99) = stats(&raw);
            // Lockstep: 4 trials of 5 s; the first includes start-up, so it is left out; the
            // best of the other three counts (as for the compute).
            let mut short = base.clone();
            short.timing.duration = 5.0;
            short.learning.iterations = 4;
            short.learning.epsilon = None;
            // The fixed-gain update between trials takes a few ms; the fuzzy one ~0.1 s per 5 s
            // trial, which would pollute a per-step figure. The paper run below keeps fuzzy.
            short.controller.scheme = quadhil_scenario::Scheme::PidIlc;
            let setup = Setup::from_scenario(short).map_err(|(f, m)| format!("{f}: {m}"))?;
            let trials = lockstep(&setup, case)?;
            let per_step = best(&trials[1..]) / setup.steps as f64 * 1e6;
            let compute = compute_per_step(&setup)?;
            let mut paper = base.clone();
            paper.learning.iterations = args.paper_iterations;
            paper.learning.epsilon = None;
            let setup = Setup::from_scenario(paper).map_err(|(f, m)| format!("{f}: {m}"))?;
            let paper_trials = lockstep(&setup, case)?;
            Ok(format!(
                "| {} | {med:.1} / {mean:.1} / {p99:.1} | {per_step:.1} | {compute:.1} | {:.2} | {:.2} | {:.2} |",
                case.label,
                per_step / mean,
                (per_step - compute) / mean,
                paper_trials.iter().sum::<f64>()
            ))
        })();
        let row = result.unwrap_or_else(|e| format!("| {} | failed: {e} | | | | | |", case.label));
        println!("{row}");
        let _ = writeln!(md, "{row}");
    }
    if let Some(p) = &args.write {
        if let Err(e) = std::fs::write(p, md) {
            eprintln!("hil-bench: cannot write {}: {e}", p.display());
            return ExitCode::FAILURE;
        }
    }
    ExitCode::SUCCESS
}

fn pong(transport: TransportKind, session: &str, endpoint: &str, wait: WaitMode, n: usize, shared_memory: bool) -> ExitCode {
    let mut s = match Scenario::parse(include_str!("../../../scenarios/paper-helix.toml"), "paper-helix.toml") {
        Ok(s) => s,
        Err(e) => {
            eprintln!("pong: {e}");
            return ExitCode::FAILURE;
        }
    };
    s.transport.kind = transport;
    s.transport.iceoryx2.wait = wait;
    s.transport.zenoh.endpoint = endpoint.to_string();
    s.transport.zenoh.shared_memory = shared_memory;
    let r = transport::open(&s, Side::Controller, session).map_err(BenchError::from).and_then(|mut t| echo(t.as_mut(), n));
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("pong: {e}");
            ExitCode::FAILURE
        }
    }
}
