//! `controller-node`: runs the learning controller in its own process, in lockstep with a plant node.

use clap::Parser;
use quadhil_bridge::launch::{self, TransportArgs};
use quadhil_bridge::lockstep::{run_controller, NodeOptions};
use quadhil_bridge::transport::Side;
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

#[derive(Parser)]
#[command(about = "Controller node: the fuzzy PID-ILC controller, in lockstep with a plant node")]
struct Args {
    /// Scenario file (TOML)
    #[arg(long)]
    scenario: PathBuf,
    /// Append one CSV line of metrics per trial here
    #[arg(long)]
    metrics: Option<PathBuf>,
    /// Chaos: sleep a seeded random 0..N us before each reply
    #[arg(long)]
    chaos_max_us: Option<u64>,
    #[arg(long)]
    chaos_seed: Option<u64>,
    /// Inject a fault: silent-at:STEP or wrong-step-at:STEP (first trial)
    #[arg(long, value_parser = launch::parse_fault)]
    fault: Option<quadhil_bridge::lockstep::Fault>,
    #[command(flatten)]
    transport: TransportArgs,
}

fn main() -> ExitCode {
    let args = Args::parse();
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
                let _ = writeln!(f, "{}", quadhil_bridge::trace::METRICS_HEADER);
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
            let _ = writeln!(f, "{}", quadhil_bridge::trace::metrics_row(m));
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
