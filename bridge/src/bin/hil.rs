//! `hil`: runs a scenario across a plant node and a controller node for one transport and collects
//! the result. For iceoryx2 and zenoh the nodes are two child processes; for in-process they are
//! two threads of this process; direct runs the dynamics in this thread (no FMU).

use clap::Parser;
use quadhil_bridge::args::{ControllerKind, TransportArgs, EXTERNAL_WAIT};
use quadhil_bridge::fmu_host::fmu_path;
use quadhil_bridge::lockstep::{Chaos, Fault, NodeOptions};
use quadhil_bridge::node::MetricsLog;
use quadhil_bridge::pacing::PacingArgs;
use quadhil_bridge::supervise::{run_processes, NodePrograms, Nodes};
use quadhil_scenario::{Setup, TransportKind};
use quadhil_sim::trace::TraceWriter;
use quadhil_sim::{Learner, Observer, RunError, Stop};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

#[derive(Parser)]
#[command(about = "Run a scenario across plant and controller nodes over one transport")]
struct Args {
    /// Scenario file (TOML)
    scenario: PathBuf,
    /// Output directory for scenario.toml (resolved), trace.csv, metrics.csv and digest.txt
    #[arg(long, default_value = "runs/hil")]
    out: PathBuf,
    /// The FMU to host (default: quadrotor.fmu packaged from this build)
    #[arg(long)]
    fmu: Option<PathBuf>,
    /// Controller chaos: random 0..N us sleep before each reply
    #[arg(long)]
    chaos_max_us: Option<u64>,
    /// Plant chaos: random 0..N us sleep before each step
    #[arg(long)]
    slow_us: Option<u64>,
    #[arg(long)]
    chaos_seed: Option<u64>,
    /// Controller fault: silent-at:STEP, wrong-step-at:STEP, duplicate-at:STEP, lose-at:STEP (first trial) or lose-shutdown
    #[arg(long)]
    fault: Option<Fault>,
    /// Whose controller flies the plant (external: only the plant node is started)
    #[arg(long, value_enum, default_value_t)]
    controller: ControllerKind,
    #[command(flatten)]
    pacing: PacingArgs,
    #[command(flatten)]
    transport: TransportArgs,
}

fn main() -> ExitCode {
    let args = Args::parse();
    quadhil_bridge::lifeline::with_signals(|stop| hil(&args, stop))
}

fn hil(args: &Args, stop: &Stop) -> ExitCode {
    quadhil_bridge::log_sink::install("hil");
    let setup = match args.transport.load(&args.scenario) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("hil: {e}");
            return ExitCode::from(2);
        }
    };
    let resolved = args.out.join("scenario.toml");
    if let Err(e) = std::fs::create_dir_all(&args.out).and_then(|()| std::fs::write(&resolved, setup.scenario.to_toml())) {
        eprintln!("hil: cannot write {}: {e}", resolved.display());
        return ExitCode::FAILURE;
    }
    let _ = std::fs::remove_file(args.out.join("deadlines.json"));
    let kind = setup.scenario.transport.kind;
    let pacing = match args.pacing.pacing_for(setup.step_ns) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("hil: {e}");
            return ExitCode::from(2);
        }
    };
    let refuse = |what: &str| {
        eprintln!("hil: {what} needs a plant node in another process or thread: --transport in-process, iceoryx2 or zenoh");
        ExitCode::from(2)
    };
    if kind == TransportKind::Direct && pacing.is_some() {
        return refuse("--real-time");
    }
    if args.controller == ControllerKind::External && matches!(kind, TransportKind::Direct | TransportKind::InProcess) {
        return refuse("--controller external");
    }
    if args.controller == ControllerKind::Ros2 {
        eprintln!("hil: --controller ros2 is quadhil run's (or ros2-plant's): hil flies over the bench's own links");
        return ExitCode::from(2);
    }
    let start = Instant::now();
    let code = match kind {
        TransportKind::Direct => direct(args, &setup, stop),
        TransportKind::InProcess => in_process(args, &setup, stop),
        TransportKind::Iceoryx2 | TransportKind::Zenoh => processes(args, &setup, &resolved, stop),
    };
    let digest = std::fs::read_to_string(args.out.join("digest.txt")).unwrap_or_default();
    println!(
        "hil: {} over {kind} in {:.2} s, exit {code}; trace digest {}",
        setup.scenario.name,
        start.elapsed().as_secs_f64(),
        if digest.trim().is_empty() { "(none: the run did not complete)" } else { digest.trim() }
    );
    ExitCode::from(code)
}

fn report(side: &str, r: Result<(), RunError>) -> u8 {
    match r {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("hil: {side}: {e}");
            e.exit.code()
        }
    }
}

/// Both observers of a direct run: the plant's trace and the controller's metrics.
struct Both<'a>(&'a mut TraceWriter, &'a mut MetricsLog, &'a Stop);

impl Observer for Both<'_> {
    fn state(&mut self, trial: u32, step: u64, time: f64, sample: &quadhil_sim::Sample) -> Result<(), RunError> {
        self.0.record_state(trial, step, time, sample).map_err(RunError::from)
    }
    fn final_state(&mut self, trial: u32, step: u64, time: f64, sample: &quadhil_sim::Sample) -> Result<(), RunError> {
        self.0.record_final(trial, step, time, sample).map_err(RunError::from)
    }
    fn command(&mut self, _trial: u32, _step: u64, command: &[f64; 4]) -> Result<(), RunError> {
        self.0.record_command(command).map_err(RunError::from)
    }
    fn trial_ended(&mut self, trial: u32, metrics: Option<&quadhil_controller::learning::TrialMetrics>) -> Result<(), RunError> {
        self.0.end_trial(metrics)?;
        self.1.trial_ended(trial, metrics)
    }
    fn stop_requested(&mut self) -> Option<quadhil_sim::StopReason> {
        self.2.requested()
    }
}

fn direct(args: &Args, setup: &Setup, stop: &Stop) -> u8 {
    report(
        "direct",
        (|| {
            let mut trace = TraceWriter::new(Some(&args.out.join("trace.csv")), setup.scenario.output.decimation)?;
            let mut log = MetricsLog::create(Some(&args.out.join("metrics.csv"))).map_err(RunError::from)?;
            let mut controller = setup.controller();
            let l = &setup.scenario.learning;
            let mut learner = Learner::new(&mut controller, l.iterations, l.epsilon);
            quadhil_sim::run(&mut setup.direct_plant(), &mut learner, setup.timing(), Some(&setup.reference), &mut Both(&mut trace, &mut log, stop))
                .into_result()?;
            std::fs::write(args.out.join("digest.txt"), format!("{}\n", trace.digest.hex())).map_err(|e| RunError::other(e.to_string()))
        })(),
    )
}

fn in_process(args: &Args, setup: &Setup, stop: &Stop) -> u8 {
    let timeout = Duration::from_millis(setup.scenario.transport.timeout_ms);
    let controller_opts =
        NodeOptions { timeout, chaos: Chaos::new(args.chaos_seed, args.chaos_max_us), fault: args.fault, stop: stop.clone(), ..NodeOptions::default() };
    let plant_opts = NodeOptions {
        timeout,
        chaos: Chaos::new(args.chaos_seed, args.slow_us),
        pacing: args.pacing.pacing_for(setup.step_ns).ok().flatten(),
        stop: stop.clone(),
        ..NodeOptions::default()
    };
    let fmu = match fmu_path(args.fmu.as_deref()) {
        Ok(f) => f,
        Err(e) => return report("plant", Err(RunError::from(e))),
    };
    let mut log = match MetricsLog::create(Some(&args.out.join("metrics.csv"))) {
        Ok(l) => l,
        Err(e) => return report("controller", Err(RunError::from(e))),
    };
    let _ = std::fs::remove_file(args.out.join("digest.txt"));
    let free_run = plant_opts.pacing.is_some_and(|p| p.policy == quadhil_bridge::pacing::Policy::FreeRun);
    let trace = match TraceWriter::new(Some(&args.out.join("trace.csv")), setup.scenario.output.decimation) {
        Ok(t) if free_run => t.with_command_steps(),
        Ok(t) => t,
        Err(e) => return report("plant", Err(e.into())),
    };
    let outcome = quadhil_bridge::in_process::run(setup, &fmu, trace, &plant_opts, &controller_opts, &Default::default(), &mut log);
    if let Some(d) = &outcome.plant.deadlines {
        let path = args.out.join("deadlines.json");
        if let Err(e) = serde_json::to_string_pretty(d).map_err(|e| e.to_string()).and_then(|j| std::fs::write(&path, j + "\n").map_err(|e| e.to_string())) {
            eprintln!("hil: cannot write {}: {e}", path.display());
        }
    }
    let controller = report("controller", outcome.controller.outcome.into_result().map(|_| ()));
    let plant = report(
        "plant",
        match outcome.plant.failure {
            Some(e) => Err(e),
            None => std::fs::write(args.out.join("digest.txt"), format!("{}\n", outcome.plant.digest)).map_err(|e| RunError::other(e.to_string())),
        },
    );
    controller.max(plant)
}

fn processes(args: &Args, setup: &Setup, resolved: &std::path::Path, stop: &Stop) -> u8 {
    let mut plant_extra = args.pacing.to_args();
    plant_extra.extend(["--deadlines".into(), args.out.join("deadlines.json").display().to_string()]);
    let external = args.controller == ControllerKind::External;
    if external {
        plant_extra.extend(["--any-controller".into(), "--wait-ms".into(), EXTERNAL_WAIT.as_millis().to_string()]);
        plant_extra.extend(["--metrics".into(), args.out.join("metrics.csv").display().to_string()]);
    }
    let mut controller_extra = Vec::new();
    if let Some(us) = args.slow_us {
        plant_extra.extend(["--slow-us".into(), us.to_string()]);
    }
    if let Some(us) = args.chaos_max_us {
        controller_extra.extend(["--chaos-max-us".into(), us.to_string()]);
    }
    if let Some(s) = args.chaos_seed {
        controller_extra.extend(["--chaos-seed".into(), s.to_string()]);
        plant_extra.extend(["--chaos-seed".into(), s.to_string()]);
    }
    if let Some(f) = args.fault {
        controller_extra.extend(["--fault".into(), f.to_string()]);
    }
    let programs = match NodePrograms::siblings() {
        Ok(p) => p,
        Err(e) => {
            eprintln!("hil: {e}");
            return 1;
        }
    };
    let nodes = Nodes {
        programs,
        scenario_file: resolved,
        session: args.transport.session(),
        timeout: Duration::from_millis(setup.scenario.transport.timeout_ms),
        fmu: args.fmu.as_deref(),
        out: &args.out,
        plant_extra,
        controller_extra,
        external_controller: external,
        trace: true,
    };
    run_processes(&nodes, stop).unwrap_or_else(|e| {
        eprintln!("hil: {e}");
        1
    })
}
