//! Runs the paper's scenario in one process and prints the per-iteration error table.
//! `paper-loop [ITERATIONS] [backstepping|pid-ilc|fuzzy-pid-ilc]`

use quadhil_controller::closed_loop::{run_trial, Plant, Wind};
use quadhil_controller::inner_loop::InnerLoopConfig;
use quadhil_controller::learning::{LearningConfig, LearningController, Scheme, CHANNELS};
use quadhil_controller::trajectory::Trajectory;
use quadrotor::dynamics::Params;
use std::process::ExitCode;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let iterations: u32 = match args.first().map(|a| a.parse()) {
        None => 10,
        Some(Ok(n)) if n > 0 => n,
        Some(_) => {
            eprintln!("usage: paper-loop [ITERATIONS > 0] [backstepping|pid-ilc|fuzzy-pid-ilc]");
            return ExitCode::from(2);
        }
    };
    let scheme = match args.get(1).map(String::as_str) {
        None | Some("fuzzy-pid-ilc") => Scheme::FuzzyPidIlc,
        Some("pid-ilc") => Scheme::PidIlc,
        Some("backstepping") => Scheme::Backstepping,
        Some(other) => {
            eprintln!("unknown scheme {other:?}: backstepping, pid-ilc or fuzzy-pid-ilc");
            return ExitCode::from(2);
        }
    };
    let step_ns = 1_000_000;
    let steps = 45_000;
    let mut learning = LearningConfig { scheme, ..LearningConfig::default() };
    let list = |name: &str| -> Option<Vec<f64>> {
        std::env::var(name).ok().map(|v| v.split(',').filter_map(|x| x.parse().ok()).collect())
    };
    if let Some(v) = list("QUADHIL_BASE") { learning.base_rate.copy_from_slice(&v); }
    if let Some(v) = list("QUADHIL_FUZZY") { learning.fuzzy_rate.copy_from_slice(&v); }
    if let Some(v) = list("QUADHIL_SHIFT") { for (d, s) in learning.shift.iter_mut().zip(v) { *d = s as usize; } }
    if let Some(v) = list("QUADHIL_Q") { learning.q_filter_hz = v.first().copied().filter(|&x| x > 0.0); }
    let mut inner = InnerLoopConfig::default();
    if let Some(v) = list("QUADHIL_BW") { inner.command_filter_bandwidth = v[0]; }
    if let Some(v) = list("QUADHIL_KATT") { inner.gains[4] = [v[0], v[0]]; inner.gains[5] = [v[0], v[0]]; }
    if let Some(v) = list("QUADHIL_KPOS") { for c in 0..3 { inner.gains[c] = [v[0], v[0]]; } }
    let mut controller = LearningController::new(
        inner,
        learning,
        Trajectory::paper(),
        step_ns,
        steps,
    );
    let mut plant = Plant { params: Params::default(), internal_step: 1e-3, state: Default::default() };
    println!("{:>4} {}", "iter", CHANNELS.map(|c| format!("{:>12} {:>12}", format!("max|e_{c}|"), format!("rms e_{c}"))).join(" "));
    for _ in 0..iterations {
        let m = run_trial(&mut controller, &mut plant, &Wind::Paper, step_ns, steps, |_, _, _| {});
        let cols: Vec<String> = (0..6).map(|c| format!("{:>12.3e} {:>12.3e}", m.max_abs[c], m.rms[c])).collect();
        println!("{:>4} {}", m.trial, cols.join(" "));
        if std::env::var_os("QUADHIL_DEBUG").is_some() {
            println!("     max at {:?}", m.max_at);
        }
    }
    if let Ok(path) = std::env::var("QUADHIL_DUMP") {
        let e = controller.errors();
        let u = controller.learned();
        let rows: Vec<String> = (0..steps).step_by(5).map(|j| {
            format!("{} {} {} {} {} {} {} {} {}", j as f64 * 1e-3, e[0][j], e[1][j], e[2][j], e[4][j], e[5][j], u[0][j], u[1][j], u[2][j])
        }).collect();
        let _ = std::fs::write(path, rows.join("\n"));
    }
    ExitCode::SUCCESS
}
