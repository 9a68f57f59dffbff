//! `plant-node`: hosts the plant FMU and serves the lockstep to one controller node.

use clap::Parser;
use quadhil_bridge::fmu_host::{FmuPlant, FmuVariables};
use quadhil_bridge::launch::{self, TransportArgs};
use quadhil_bridge::lockstep::{run_plant, Chaos, NodeOptions};
use quadhil_bridge::trace::TraceWriter;
use quadhil_bridge::transport::Side;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

#[derive(Parser)]
#[command(about = "Plant node: hosts the FMU and steps it in lockstep with a controller node")]
struct Args {
    /// Scenario file (TOML)
    #[arg(long)]
    scenario: PathBuf,
    /// The FMU to host (default: quadrotor.fmu packaged from the build next to this binary)
    #[arg(long)]
    fmu: Option<PathBuf>,
    /// Write the trace (every output.decimation-th sample) as CSV here
    #[arg(long)]
    trace: Option<PathBuf>,
    /// Write the SHA-256 trace digest here when the run completes
    #[arg(long)]
    digest_file: Option<PathBuf>,
    /// Slow the plant down: sleep a seeded random 0..N us before each step
    #[arg(long)]
    slow_us: Option<u64>,
    #[arg(long)]
    chaos_seed: Option<u64>,
    #[command(flatten)]
    transport: TransportArgs,
}

fn main() -> ExitCode {
    let args = Args::parse();
    quadhil_bridge::log_sink::install("plant");
    let (scenario, setup) = match launch::load(&args.scenario, &args.transport) {
        Ok(x) => x,
        Err(e) => {
            eprintln!("plant-node: {e}");
            return ExitCode::from(2);
        }
    };
    let result = (|| -> Result<_, quadhil_bridge::lockstep::NodeError> {
        let other = quadhil_bridge::lockstep::NodeError::other;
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
