//! Runs the paper's scenario in one process (45 s helix, 1 ms step, the paper's wind) and prints
//! the per-iteration error table.
//!
//! paper-loop [--iterations N] [--scheme backstepping|pid-ilc|fuzzy-pid-ilc|norm-optimal-ilc] [--results FILE]
//!
//! With --results it runs every scheme and writes the comparison as Markdown into FILE's
//! `paper-loop` section (this is how docs/RESULTS.md's first part is made).

use clap::Parser;
use quadhil_controller::learning::{Scheme, TrialMetrics, CHANNELS};
use quadhil_sim::session::Session;
use quadhil_sim::RunError;
use std::fmt::Write;
use std::process::ExitCode;
use std::time::Instant;

#[derive(clap::Parser)]
#[command(about = "The paper's scenario in one process; with --results, the comparison of every scheme in docs/RESULTS.md")]
struct Args {
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u32).range(1..))]
    iterations: u32,
    #[arg(long, value_enum, default_value_t = Scheme::FuzzyPidIlc)]
    scheme: Scheme,
    /// Run every scheme and write the comparison into this Markdown file's paper-loop section
    #[arg(long)]
    results: Option<String>,
}

fn print_row(m: &TrialMetrics) {
    let cols: Vec<String> = (0..6).map(|c| format!("{:>11.3e} {:>11.3e}", m.max_abs[c], m.rms[c])).collect();
    println!("{:>4} {}", m.trial, cols.join(" "));
}

fn run(scheme: Scheme, iterations: u32, echo: bool) -> Result<(Vec<TrialMetrics>, f64), RunError> {
    let mut session = Session::paper(scheme);
    let start = Instant::now();
    let mut out = Vec::new();
    for _ in 0..iterations {
        let m = session.trial()?;
        if echo {
            print_row(&m);
        }
        out.push(m);
    }
    Ok((out, start.elapsed().as_secs_f64()))
}

fn first_below(ms: &[TrialMetrics], bound: f64) -> String {
    ms.iter().find(|m| m.max_position_error() < bound).map_or("not reached".into(), |m| m.trial.to_string())
}

fn markdown(runs: &[(Scheme, Vec<TrialMetrics>, f64)], iterations: u32) -> String {
    let mut md = String::new();
    let _ = writeln!(md, "## The paper's scenario, in process\n");
    let _ = writeln!(md, "45 s helix P_d = [t/2 cos(t/2), t/2 sin(t/2), t/10], psi_d = 0, 1 ms step, the paper's wind");
    let _ = writeln!(md, "d_f = [0.1 sin(0.1 pi t), 0.15 cos(0.1 pi t), 0.12 cos(0.1 pi t)] N, Table 1 vehicle with the");
    let _ = writeln!(md, "coefficients of docs/MODEL.md, default controller settings. Errors in metres (x, y, z) and");
    let _ = writeln!(md, "radians (psi, theta, phi); theta and phi errors are against the attitude loop's reference, the");
    let _ = writeln!(md, "position loop's command after the command filter. Iteration 0 is backstepping alone (nothing");
    let _ = writeln!(md, "learned yet).\n");
    let _ = writeln!(md, "Made by `cargo run --release -p quadhil-sim --bin paper-loop -- --iterations {iterations} --results docs/RESULTS.md`.\n");
    let _ = writeln!(md, "### Summary\n");
    let _ =
        writeln!(md, "| scheme | iterations | max position error at 0 | first below 1 mm | below 0.1 mm | below 10 um | best | last | wall time per trial |");
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|");
    for (s, ms, secs) in runs {
        let best = ms.iter().map(TrialMetrics::max_position_error).fold(f64::INFINITY, f64::min);
        let last = ms.last().map_or(f64::NAN, TrialMetrics::max_position_error);
        let _ = writeln!(
            md,
            "| {} | {} | {:.3e} m | {} | {} | {} | {:.3e} m | {:.3e} m | {:.2} s |",
            s.name(),
            ms.len(),
            ms.first().map_or(f64::NAN, TrialMetrics::max_position_error),
            first_below(ms, 1e-3),
            first_below(ms, 1e-4),
            first_below(ms, 1e-5),
            best,
            last,
            secs / ms.len().max(1) as f64
        );
    }
    for (s, ms, _) in runs {
        let _ = writeln!(md, "\n### {}\n", s.name());
        let header: Vec<String> = CHANNELS.iter().map(|c| format!("max abs e_{c} | rms e_{c}")).collect();
        let _ = writeln!(md, "| iter | {} |", header.join(" | "));
        let _ = writeln!(md, "|---|{}", "---|".repeat(12));
        for m in ms {
            let cells: Vec<String> = (0..6).map(|c| format!("{:.3e} | {:.3e}", m.max_abs[c], m.rms[c])).collect();
            let _ = writeln!(md, "| {} | {} |", m.trial, cells.join(" | "));
        }
    }
    md
}

fn main() -> ExitCode {
    let args = Args::parse();
    let header: Vec<String> = CHANNELS.iter().map(|c| format!("{:>11} {:>11}", format!("max|e_{c}|"), format!("rms e_{c}"))).collect();
    let result = (|| -> Result<String, RunError> {
        let Some(path) = args.results else {
            println!("{} over {} iterations", args.scheme.name(), args.iterations);
            println!("{:>4} {}", "iter", header.join(" "));
            run(args.scheme, args.iterations, true)?;
            return Ok(String::new());
        };
        let mut runs = Vec::new();
        for (scheme, n) in
            [(Scheme::Backstepping, 1), (Scheme::PidIlc, args.iterations), (Scheme::FuzzyPidIlc, args.iterations), (Scheme::NormOptimalIlc, args.iterations)]
        {
            eprintln!("running {} for {n} iterations", scheme.name());
            let (ms, secs) = run(scheme, n, false)?;
            runs.push((scheme, ms, secs));
        }
        quadhil_sim::report::write_section(std::path::Path::new(&path), "paper-loop", &markdown(&runs, args.iterations))?;
        Ok(format!("wrote {path}"))
    })();
    match result {
        Ok(msg) => {
            if !msg.is_empty() {
                println!("{msg}");
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("paper-loop: {e}");
            ExitCode::FAILURE
        }
    }
}
