//! The two node programs as library functions: the `plant-node` and `controller-node` binaries
//! and `quadhil`'s hidden subcommands of the same names run exactly this code, so `quadhil run
//! --transport iceoryx2|zenoh` needs nothing built beyond `quadhil` itself.

use crate::fmu_host::{FmuPlant, FmuVariables};
use crate::launch::{self, TransportArgs};
use crate::lockstep::{run_controller, run_plant, Chaos, NodeError, NodeOptions};
use crate::trace::TraceWriter;
use crate::transport::Side;
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

/// `plant-node`: hosts the plant FMU and serves the lockstep to one controller node.
#[derive(Clone, Debug, clap::Args)]
pub struct PlantNodeArgs {
    /// Scenario file (TOML)
    #[arg(long)]
    pub scenario: PathBuf,
    /// The FMU to host (default: quadrotor.fmu packaged from the build next to this binary)
    #[arg(long)]
    pub fmu: Option<PathBuf>,
    /// Write the trace (every output.decimation-th sample) as CSV here
    #[arg(long)]
    pub trace: Option<PathBuf>,
    /// Write the SHA-256 trace digest here when the run completes
    #[arg(long)]
    pub digest_file: Option<PathBuf>,
    /// Slow the plant down: sleep a seeded random 0..N us before each step
    #[arg(long)]
    pub slow_us: Option<u64>,
    #[arg(long)]
    pub chaos_seed: Option<u64>,
    #[command(flatten)]
    pub transport: TransportArgs,
}

/// `controller-node`: the learning controller in its own process, in lockstep with a plant node.
#[derive(Clone, Debug, clap::Args)]
pub struct ControllerNodeArgs {
    /// Scenario file (TOML)
    #[arg(long)]
    pub scenario: PathBuf,
    /// Append one CSV line of metrics per trial here
    #[arg(long)]
    pub metrics: Option<PathBuf>,
    /// Chaos: sleep a seeded random 0..N us before each reply
    #[arg(long)]
    pub chaos_max_us: Option<u64>,
    #[arg(long)]
    pub chaos_seed: Option<u64>,
    /// Inject a fault: silent-at:STEP or wrong-step-at:STEP (first trial)
    #[arg(long, value_parser = launch::parse_fault)]
    pub fault: Option<crate::lockstep::Fault>,
    #[command(flatten)]
    pub transport: TransportArgs,
}

pub fn plant_main(args: &PlantNodeArgs) -> ExitCode {
    crate::log_sink::install("plant");
    let (scenario, setup) = match launch::load(&args.scenario, &args.transport) {
        Ok(x) => x,
        Err(e) => {
            eprintln!("plant-node: {e}");
            return ExitCode::from(2);
        }
    };
    let result = (|| -> Result<_, NodeError> {
        let other = NodeError::other;
        let fmu_path = launch::fmu_path(args.fmu.as_deref()).map_err(other)?;
        let mut fmu = FmuPlant::load(&fmu_path, &FmuVariables::default(), &setup.fmu_parameters()).map_err(other)?;
        let mut trace = TraceWriter::new(args.trace.as_deref(), scenario.output.decimation).map_err(other)?;
        let mut transport = launch::open(&scenario, Side::Plant, &args.transport.session).map_err(other)?;
        let opts = NodeOptions {
            timeout: Duration::from_millis(scenario.transport.timeout_ms),
            chaos: args.slow_us.map(|max_us| Chaos { seed: args.chaos_seed.unwrap_or(7), max_us }),
            fault: None,
        };
        let report = run_plant(&setup, &mut fmu, transport.as_mut(), &mut trace, &opts);
        // Whatever happened, what was recorded stays on disk.
        let flushed = trace.flush();
        let report = report?;
        flushed.map_err(other)?;
        Ok(report)
    })();
    match result {
        Ok(report) => {
            println!(
                "plant: {} trials, {} samples, {} stale messages dropped, trace digest {}",
                report.trials, report.samples, report.dropped, report.digest
            );
            if let Some(p) = &args.digest_file {
                if let Err(e) = std::fs::write(p, format!("{}\n", report.digest)) {
                    eprintln!("plant-node: cannot write {}: {e}", p.display());
                    return ExitCode::FAILURE;
                }
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("plant-node: error: {e}");
            if let Some(t) = &args.trace {
                eprintln!("plant-node: the trace up to the error is in {}", t.display());
            }
            ExitCode::from(e.code)
        }
    }
}

pub fn controller_main(args: &ControllerNodeArgs) -> ExitCode {
    let (scenario, setup) = match launch::load(&args.scenario, &args.transport) {
        Ok(x) => x,
        Err(e) => {
            eprintln!("controller-node: {e}");
            return ExitCode::from(2);
        }
    };
    let mut metrics_file = match &args.metrics {
        Some(p) => match std::fs::File::create(p) {
            Ok(mut f) => {
                let _ = writeln!(f, "{}", crate::trace::METRICS_HEADER);
                Some(f)
            }
            Err(e) => {
                eprintln!("controller-node: cannot create {}: {e}", p.display());
                return ExitCode::FAILURE;
            }
        },
        None => None,
    };
    let mut transport = match launch::open(&scenario, Side::Controller, &args.transport.session) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("controller-node: error: {e}");
            return ExitCode::FAILURE;
        }
    };
    let opts = NodeOptions {
        timeout: Duration::from_millis(scenario.transport.timeout_ms),
        chaos: launch::parse_chaos(args.chaos_seed, args.chaos_max_us),
        fault: args.fault,
    };
    let result = run_controller(&setup, transport.as_mut(), &opts, |m| {
        println!("trial {:>3}: max position error {:.3e} m", m.trial, m.max_position_error());
        if let Some(f) = metrics_file.as_mut() {
            let _ = writeln!(f, "{}", crate::trace::metrics_row(m));
            let _ = f.flush();
        }
    });
    match result {
        Ok(all) => {
            println!("controller: {} trials", all.len());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("controller-node: error: {e}");
            ExitCode::from(e.code)
        }
    }
}
