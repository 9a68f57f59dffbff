//! `hil`: runs a scenario across a plant node and a controller node for one transport and collects
//! the result. For iceoryx2 and zenoh the nodes are two child processes; for in-process they are
//! two threads of this process (the reference).

use clap::Parser;
use quadhil_bridge::fmu_host::{FmuPlant, FmuVariables};
use quadhil_bridge::launch::{self, TransportArgs};
use quadhil_bridge::lockstep::{run_controller, run_plant, NodeError, NodeOptions};
use quadhil_bridge::trace::{metrics_row, TraceWriter, METRICS_HEADER};
use quadhil_scenario::{Scenario, Setup, TransportKind};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

#[derive(Parser)]
#[command(about = "Run a scenario across plant and controller nodes over one transport")]
struct Args {
    /// Scenario file (TOML)
    scenario: PathBuf,
    /// Output directory for trace.csv, metrics.csv and digest.txt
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
    /// Controller fault: silent-at:STEP or wrong-step-at:STEP
    #[arg(long)]
    fault: Option<String>,
    #[command(flatten)]
    transport: TransportArgs,
}

fn main() -> ExitCode {
    let args = Args::parse();
    quadhil_bridge::log_sink::install("hil");
    let (scenario, setup) = match launch::load(&args.scenario, &args.transport) {
        Ok(x) => x,
        Err(e) => {
            eprintln!("hil: {e}");
            return ExitCode::from(2);
        }
    };
    if let Err(e) = std::fs::create_dir_all(&args.out) {
        eprintln!("hil: cannot create {}: {e}", args.out.display());
        return ExitCode::FAILURE;
    }
    let start = Instant::now();
    let code = if scenario.transport.kind == TransportKind::InProcess { in_process(&args, &scenario, &setup) } else { processes(&args, &scenario) };
    let digest = std::fs::read_to_string(args.out.join("digest.txt")).unwrap_or_default();
    println!(
        "hil: {} over {} in {:.2} s, exit {code}; trace digest {}",
        scenario.name,
        launch::kind_name(scenario.transport.kind),
        start.elapsed().as_secs_f64(),
        if digest.trim().is_empty() { "(none: the run did not complete)" } else { digest.trim() }
    );
    ExitCode::from(code)
}

fn in_process(args: &Args, scenario: &Scenario, setup: &Setup) -> u8 {
    let opts = NodeOptions {
        timeout: Duration::from_millis(scenario.transport.timeout_ms),
        chaos: launch::parse_chaos(args.chaos_seed, args.chaos_max_us),
        fault: match args.fault.as_deref().map(launch::parse_fault).transpose() {
            Ok(f) => f,
            Err(e) => {
                eprintln!("hil: {e}");
                return 2;
            }
        },
    };
    let (mut plant_end, mut controller_end) = launch::in_process_pair();
    let out = args.out.clone();
    let fmu = args.fmu.clone();
    let plant_setup = setup.clone();
    let plant_opts = NodeOptions { chaos: launch::parse_chaos(args.chaos_seed, args.slow_us), fault: None, ..opts.clone() };
    let decimation = scenario.output.decimation;
    let plant = std::thread::spawn(move || -> Result<String, NodeError> {
        let other = NodeError::other;
        let fmu_path = launch::fmu_path(fmu.as_deref()).map_err(other)?;
        let mut fmu = FmuPlant::load(&fmu_path, &FmuVariables::default(), &plant_setup.fmu_parameters()).map_err(other)?;
        let mut trace = TraceWriter::new(Some(&out.join("trace.csv")), decimation).map_err(other)?;
        let r = run_plant(&plant_setup, &mut fmu, &mut plant_end, &mut trace, &plant_opts);
        trace.flush().map_err(other)?;
        let report = r?;
        std::fs::write(out.join("digest.txt"), format!("{}\n", report.digest)).map_err(|e| other(e.to_string()))?;
        Ok(report.digest)
    });
    let mut rows = vec![METRICS_HEADER.to_string()];
    let controller = run_controller(setup, &mut controller_end, &opts, |m| {
        println!("trial {:>3}: max position error {:.3e} m", m.trial, m.max_position_error());
        rows.push(metrics_row(m));
    });
    drop(controller_end);
    let _ = std::fs::write(args.out.join("metrics.csv"), rows.join("\n") + "\n");
    let plant = plant.join().unwrap_or_else(|_| Err(NodeError::other("the plant thread panicked".into())));
    let mut code = 0;
    if let Err(e) = &controller {
        eprintln!("hil: controller: {e}");
        code = e.code;
    }
    if let Err(e) = &plant {
        eprintln!("hil: plant: {e}");
        code = code.max(e.code);
    }
    code
}

fn processes(args: &Args, scenario: &Scenario) -> u8 {
    let mut plant_extra = Vec::new();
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
    if let Some(f) = &args.fault {
        controller_extra.extend(["--fault".into(), f.clone()]);
    }
    let programs = match launch::NodePrograms::siblings() {
        Ok(p) => p,
        Err(e) => {
            eprintln!("hil: {e}");
            return 1;
        }
    };
    let nodes = launch::Nodes { programs, scenario_file: &args.scenario, fmu: args.fmu.as_deref(), out: &args.out, plant_extra, controller_extra };
    launch::run_processes(&nodes, scenario, &args.transport).unwrap_or_else(|e| {
        eprintln!("hil: {e}");
        1
    })
}
