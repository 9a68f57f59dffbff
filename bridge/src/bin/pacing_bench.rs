//! `pacing-bench`: how well the plant keeps a wall-clock schedule on this machine
//! (docs/BENCHMARKS.md, "Pacing"). Three measurements, side by side in one run:
//! 1. the pacer alone at 1 kHz, sleep-then-spin (what the plant node does);
//! 2. the same with a plain sleep (no spin), for the ratio;
//! 3. a paced in-process run of the paper scenario (FMU, controller, lockstep over channels):
//!    the deadline statistics the plant reports.

use clap::Parser;
use quadhil_bridge::fmu_host::fmu_path;
use quadhil_bridge::lockstep::NodeOptions;
use quadhil_bridge::pacing::{Histogram, Pacing, Policy, Quantiles};
use quadhil_scenario::{Overrides, Setup};
use quadhil_sim::trace::TraceWriter;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

#[derive(Parser)]
#[command(about = "Measure wall-clock pacing jitter")]
struct Args {
    /// Steps of the pacer-alone measurements (at 1 kHz)
    #[arg(long, default_value_t = 5000)]
    steps: u64,
    /// Scenario of the paced lockstep run
    #[arg(long, default_value = "scenarios/paper-helix-pid.toml")]
    scenario: PathBuf,
    /// Trials of the paced run
    #[arg(long, default_value_t = 1)]
    iterations: u32,
}

/// Start errors [ns] of `steps` steps at 1 kHz, waiting with `wait`.
fn schedule(steps: u64, wait: impl Fn(Instant)) -> Quantiles {
    let mut h = Histogram::default();
    let origin = Instant::now() + Duration::from_millis(1);
    for k in 0..steps {
        let target = origin + Duration::from_millis(k);
        wait(target);
        h.add(Instant::now().saturating_duration_since(target));
    }
    h.quantiles()
}

fn us(ns: u64) -> String {
    format!("{:.1}", ns as f64 / 1000.0)
}

fn row(what: &str, q: &Quantiles) {
    println!("| {what} | {} | {} | {} | {} |", q.count, us(q.p50), us(q.p99), us(q.max));
}

fn main() -> ExitCode {
    let args = Args::parse();
    quadhil_bridge::log_sink::install("pacing-bench");
    println!("| schedule at 1 kHz | steps | start error p50 [us] | p99 [us] | max [us] |");
    println!("|---|---|---|---|---|");
    row("sleep then spin (200 us), pacer alone", &schedule(args.steps, quadhil_bridge::pacing::wait_until));
    row("plain sleep, pacer alone", &schedule(args.steps, |t| std::thread::sleep(t.saturating_duration_since(Instant::now()))));
    let overrides = Overrides { iterations: Some(args.iterations), ..Overrides::default() };
    let setup = match Setup::load(&args.scenario, &overrides) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("pacing-bench: {e}");
            return ExitCode::from(2);
        }
    };
    let fmu = match fmu_path(None) {
        Ok(f) => f,
        Err(e) => {
            eprintln!("pacing-bench: {e}");
            return ExitCode::FAILURE;
        }
    };
    let timeout = Duration::from_millis(setup.scenario.transport.timeout_ms);
    let plant = NodeOptions { timeout, pacing: Some(Pacing { factor: 1.0, policy: Policy::Lockstep }), ..NodeOptions::default() };
    let controller = NodeOptions { timeout, ..NodeOptions::default() };
    let Ok(trace) = TraceWriter::new(None, 1) else { return ExitCode::FAILURE };
    let began = Instant::now();
    let outcome = quadhil_bridge::in_process::run(&setup, &fmu, trace, &plant, &controller, &Default::default(), &mut ());
    let wall = began.elapsed().as_secs_f64();
    let Some(d) = outcome.plant.deadlines else {
        eprintln!("pacing-bench: the paced run failed: {:?}", outcome.plant.failure);
        return ExitCode::FAILURE;
    };
    row(&format!("paced lockstep, in-process, {} ({} trials)", setup.scenario.name, args.iterations), &d.start_error_ns);
    println!();
    println!(
        "paced run: {:.2} s wall for {:.2} s simulated; {} of {} steps late (lateness p50 {} us, p99 {} us, max {} us); response p50 {} us, p99 {} us",
        wall,
        setup.timing().time(setup.timing().steps) * f64::from(args.iterations),
        d.late,
        d.steps,
        us(d.lateness_ns.p50),
        us(d.lateness_ns.p99),
        us(d.lateness_ns.max),
        us(d.response_ns.p50),
        us(d.response_ns.p99)
    );
    ExitCode::SUCCESS
}
