//! `hil-bench`: side by side per transport, (1) the raw ping-pong of lockstep-sized messages
//! (152-byte state out, 56-byte command back) through the same Transport, (2) the lockstep round
//! trip per step with the real FMU and controller, (3) the paper scenario's wall time.
//! `hil-bench [--round-trips N] [--paper-iterations K] [--write docs/BENCHMARKS.md]`

use clap::{Parser, Subcommand};
use quadhil_bridge::fmu_host::{FmuPlant, FmuVariables};
use quadhil_bridge::launch;
use quadhil_bridge::lockstep::{run_controller, run_plant, NodeOptions};
use quadhil_bridge::trace::TraceWriter;
use quadhil_bridge::transport::{Side, Transport};
use quadhil_scenario::{Scenario, Setup, TransportKind, WaitMode};
use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::{Command, ExitCode, Stdio};
use std::time::{Duration, Instant};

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
}

#[derive(Subcommand)]
enum Pong {
    /// (internal) the echo side of the raw ping-pong
    Pong {
        #[arg(long)]
        transport: String,
        #[arg(long)]
        session: String,
        #[arg(long)]
        endpoint: String,
        #[arg(long)]
        wait: String,
        #[arg(long)]
        n: usize,
    },
}

#[derive(Clone)]
struct Case {
    label: &'static str,
    kind: TransportKind,
    wait: WaitMode,
}

fn configure(base: &Scenario, case: &Case, endpoint: &str) -> Scenario {
    let mut s = base.clone();
    s.transport.kind = case.kind;
    s.transport.iceoryx2.wait = case.wait;
    s.transport.zenoh.endpoint = endpoint.to_string();
    s.transport.timeout_ms = 10_000;
    s
}

fn free_endpoint() -> String {
    let port = std::net::TcpListener::bind("127.0.0.1:0").and_then(|l| l.local_addr()).map_or(7461, |a| a.port());
    format!("tcp/127.0.0.1:{port}")
}

fn echo(t: &mut dyn Transport, n: usize) -> Result<(), String> {
    t.wait_for_peer(Duration::from_secs(10))?;
    let reply = vec![7u8; COMMAND_BYTES];
    for _ in 0..n {
        t.recv(Duration::from_secs(10))?.ok_or("ping timed out")?;
        t.send(&reply)?;
    }
    Ok(())
}

fn ping(t: &mut dyn Transport, n: usize) -> Result<Vec<f64>, String> {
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

fn raw_ping_pong(base: &Scenario, case: &Case, n: usize) -> Result<Vec<f64>, String> {
    let session = format!("bench-raw-{}", std::process::id());
    if case.kind == TransportKind::InProcess {
        let (mut a, mut b) = launch::in_process_pair();
        let pong = std::thread::spawn(move || echo(&mut b, n));
        let times = ping(&mut a, n)?;
        pong.join().map_err(|_| "pong thread panicked".to_string())??;
        return Ok(times);
    }
    let endpoint = free_endpoint();
    let s = configure(base, case, &endpoint);
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    let wait = if case.wait == WaitMode::Event { "event" } else { "spin-then-block" };
    let kind = launch::kind_name(case.kind);
    let mut child = Command::new(exe)
        .args(["pong", "--transport", kind, "--session", &session, "--endpoint", &endpoint, "--wait", wait, "--n", &n.to_string()])
        .stdout(Stdio::null())
        .spawn()
        .map_err(|e| e.to_string())?;
    let mut t = launch::open(&s, Side::Plant, &session)?;
    let times = ping(t.as_mut(), n);
    let _ = child.wait();
    times
}

/// Runs `setup` with the controller here and the plant in a thread or a plant-node process;
/// returns the wall time of each trial.
fn lockstep(setup: &Setup, case: &Case, scenario_path: &std::path::Path) -> Result<Vec<f64>, String> {
    let session = format!("bench-lockstep-{}-{}", std::process::id(), setup.scenario.learning.iterations);
    let endpoint = free_endpoint();
    let scenario = configure(&setup.scenario, case, &endpoint);
    let setup = Setup::new(&scenario).map_err(|(f, m)| format!("{f}: {m}"))?;
    let opts = NodeOptions { timeout: Duration::from_secs(10), chaos: None, fault: None };
    let mut marks = vec![Instant::now()];
    let mut record = |_: &quadhil_controller::learning::TrialMetrics| marks.push(Instant::now());
    if case.kind == TransportKind::InProcess {
        let (mut plant_end, mut controller_end) = launch::in_process_pair();
        let plant_setup = setup.clone();
        let plant_opts = opts.clone();
        let plant = std::thread::spawn(move || -> Result<(), String> {
            let fmu_path = launch::fmu_path(None)?;
            let mut fmu = FmuPlant::load(&fmu_path, &FmuVariables::default(), &plant_setup.fmu_parameters())?;
            let mut trace = TraceWriter::new(None, 1)?;
            run_plant(&plant_setup, &mut fmu, &mut plant_end, &mut trace, &plant_opts).map(|_| ()).map_err(|e| e.message)
        });
        run_controller(&setup, &mut controller_end, &opts, &mut record).map_err(|e| e.message)?;
        plant.join().map_err(|_| "plant thread panicked".to_string())??;
    } else {
        let exe = launch::sibling("plant-node")?;
        let mut args = vec!["--scenario".to_string(), scenario_path.display().to_string()];
        let targs = launch::TransportArgs {
            transport: Some(case.kind),
            session: session.clone(),
            zenoh_mode: None,
            zenoh_endpoint: Some(endpoint.clone()),
            zenoh_router: None,
            zenoh_config: None,
            iceoryx_wait: Some(case.wait),
            timeout_ms: Some(10_000),
            iterations: Some(setup.scenario.learning.iterations),
        };
        args.extend(targs.to_args(&scenario));
        let mut child = Command::new(exe).args(&args).stdout(Stdio::null()).spawn().map_err(|e| e.to_string())?;
        let mut t = launch::open(&scenario, Side::Controller, &session)?;
        let r = run_controller(&setup, t.as_mut(), &opts, &mut record);
        let _ = child.wait();
        r.map_err(|e| e.message)?;
    }
    Ok(marks.windows(2).map(|w| (w[1] - w[0]).as_secs_f64()).collect())
}

/// The same per-step work as the lockstep (FMU step and outputs, controller step, message encode
/// and decode, trace digest) in one thread with no transport: what a step costs besides the wire.
fn compute_per_step(setup: &Setup) -> Result<f64, String> {
    use quadhil_bridge::protocol::Message;
    let fmu_path = launch::fmu_path(None)?;
    let mut fmu = FmuPlant::load(&fmu_path, &FmuVariables::default(), &setup.fmu_parameters())?;
    let mut controller = setup.controller();
    let mut trace = TraceWriter::new(None, 1)?;
    let wind = setup.scenario.disturbance.wind();
    let h = setup.step_ns as f64 * 1e-9;
    let trials = 3;
    let start = Instant::now();
    for trial in 0..trials {
        let initial = controller.initial_state();
        controller.begin_trial(&initial);
        fmu.start_trial(&initial.to_array())?;
        for step in 0..=setup.steps as u64 {
            let time = (step * setup.step_ns) as f64 * 1e-9;
            let outputs = fmu.outputs()?;
            let state = Message::decode(&Message::State { trial, step, time_ns: step * setup.step_ns, outputs }.encode())?;
            let Message::State { outputs, .. } = state else { return Err("decode".into()) };
            let m = quadhil_controller::Measurement::from_array(&outputs);
            if step == setup.steps as u64 {
                controller.end_trial(&m);
                break;
            }
            let cmd = controller.step(step as usize, &m).rotor_speed_command;
            let reply = Message::decode(&Message::Command { trial, step, rotor_speed: cmd }.encode())?;
            let Message::Command { rotor_speed, .. } = reply else { return Err("decode".into()) };
            trace.record(trial, step, time, &outputs, &rotor_speed)?;
            fmu.step(time, h, &rotor_speed, &wind.force(time))?;
        }
    }
    Ok(start.elapsed().as_secs_f64() / f64::from(trials) / (setup.steps + 1) as f64 * 1e6)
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
    if let Some(Pong::Pong { transport, session, endpoint, wait, n }) = &args.pong {
        return pong(transport, session, endpoint, wait, *n);
    }
    let base = match Scenario::load(&args.scenario) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("hil-bench: {e}");
            return ExitCode::from(2);
        }
    };
    let cases = [
        Case { label: "in-process (std channel)", kind: TransportKind::InProcess, wait: WaitMode::Event },
        Case { label: "iceoryx2, event wait", kind: TransportKind::Iceoryx2, wait: WaitMode::Event },
        Case { label: "iceoryx2, spin then block", kind: TransportKind::Iceoryx2, wait: WaitMode::SpinThenBlock },
        Case { label: "zenoh peer, tcp", kind: TransportKind::Zenoh, wait: WaitMode::Event },
    ];
    let mut md = String::new();
    let _ = writeln!(
        md,
        "| transport | raw ping-pong median / mean / p99 [us] | lockstep per step, mean [us] | compute per step, no transport [us] | lockstep / raw | (lockstep - compute) / raw | paper scenario, {} x 45 s trials [s] |",
        args.paper_iterations
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|");
    for case in &cases {
        eprintln!("hil-bench: {}", case.label);
        let result = (|| -> Result<String, String> {
            let raw = raw_ping_pong(&base, case, args.round_trips)?;
            let (med, mean, p99) = stats(&raw);
            // Lockstep: 4 trials of 5 s; the first includes start-up, so it is left out.
            let mut short = base.clone();
            short.timing.duration = 5.0;
            short.learning.iterations = 4;
            short.learning.epsilon = None;
            // The fixed-gain update between trials takes a few ms; the fuzzy one ~0.1 s per 5 s
            // trial, which would pollute a per-step figure. The paper run below keeps fuzzy.
            short.controller.scheme = quadhil_scenario::SchemeSpec::PidIlc;
            let path = std::env::temp_dir().join(format!("hil-bench-{}.toml", std::process::id()));
            std::fs::write(&path, short.to_toml()).map_err(|e| e.to_string())?;
            let setup = Setup::new(&short).map_err(|(f, m)| format!("{f}: {m}"))?;
            let trials = lockstep(&setup, case, &path)?;
            let per_step = trials[1..].iter().sum::<f64>() / (trials.len() - 1) as f64 / setup.steps as f64 * 1e6;
            let compute = compute_per_step(&setup)?;
            let mut paper = base.clone();
            paper.learning.iterations = args.paper_iterations;
            paper.learning.epsilon = None;
            std::fs::write(&path, paper.to_toml()).map_err(|e| e.to_string())?;
            let setup = Setup::new(&paper).map_err(|(f, m)| format!("{f}: {m}"))?;
            let paper_trials = lockstep(&setup, case, &path)?;
            let _ = std::fs::remove_file(&path);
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

fn pong(transport: &str, session: &str, endpoint: &str, wait: &str, n: usize) -> ExitCode {
    let mut s = match Scenario::parse(include_str!("../../../scenarios/paper-helix.toml"), "paper-helix.toml") {
        Ok(s) => s,
        Err(e) => {
            eprintln!("pong: {e}");
            return ExitCode::FAILURE;
        }
    };
    s.transport.kind = if transport == "zenoh" { TransportKind::Zenoh } else { TransportKind::Iceoryx2 };
    s.transport.iceoryx2.wait = if wait == "event" { WaitMode::Event } else { WaitMode::SpinThenBlock };
    s.transport.zenoh.endpoint = endpoint.to_string();
    let r = launch::open(&s, Side::Controller, session).and_then(|mut t| echo(t.as_mut(), n));
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("pong: {e}");
            ExitCode::FAILURE
        }
    }
}
