//! Which remedy does what: runs the paper scenario with each of them switched off in turn.
//! `cargo run --release -p quadhil-sim --example ablation -- [ITERATIONS]`

use quadhil_controller::learning::{ErrorRate, Scheme};
use quadhil_sim::session::Session;

/// A variant: its name and how it changes the default session.
type Variant = (&'static str, fn(&mut Session));

fn main() {
    let iterations: u32 = std::env::args().nth(1).and_then(|a| a.parse().ok()).unwrap_or(20);
    let variants: [Variant; 7] = [
        ("all remedies (default)", |_| {}),
        ("no initial trim", |s| s.controller.learning.learned_initial_trim = false),
        ("no Q-filter", |s| s.controller.learning.q_filter_hz = None),
        ("shift 1 step on x, y", |s| s.controller.learning.shift = [1; 6]),
        ("differenced error rate", |s| s.controller.learning.error_rate = ErrorRate::Differenced),
        ("command filter 200 rad/s", |s| s.controller.inner.command_filter_bandwidth = 200.0),
        ("as printed: none of them", |s| {
            s.controller.learning.learned_initial_trim = false;
            s.controller.learning.q_filter_hz = None;
            s.controller.learning.shift = [0; 6];
            s.controller.learning.error_rate = ErrorRate::Differenced;
        }),
    ];
    for (name, apply) in variants {
        let mut s = Session::paper(Scheme::FuzzyPidIlc);
        apply(&mut s);
        match s.run(iterations) {
            Ok(ms) => {
                let errs: Vec<String> = ms.iter().map(|m| format!("{:.1e}", m.max_position_error())).collect();
                println!("{name:>28}: {}", errs.join(" "));
            }
            Err(e) => println!("{name:>28}: failed: {e}"),
        }
    }
}
