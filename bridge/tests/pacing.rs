//! Wall-clock pacing (`--real-time`): a paced lockstep run keeps the reference digest and takes
//! the scenario's duration; a controller slower than the clock is accounted for, late step by
//! late step; free-run holds the last command and says the trace is no longer the reference.
//! Tolerances are for a loaded 2-core CI machine (docs/BENCHMARKS.md, "Pacing").
// Test helpers: a failed unwrap here is a failed test.
#![allow(clippy::unwrap_used, clippy::panic)]

mod common;

use common::*;
use quadhil_bridge::pacing::DeadlineReport;
use quadhil_sim::trace::{Table, COMMAND_STEP_COLUMN};
use std::time::{Duration, Instant};

fn deadlines(dir: &std::path::Path) -> DeadlineReport {
    serde_json::from_str(&std::fs::read_to_string(dir.join("deadlines.json")).unwrap()).unwrap()
}

fn consistent(d: &DeadlineReport, steps: u64) {
    assert_eq!(d.steps, steps, "{d:?}");
    assert_eq!(d.late_per_trial.iter().sum::<u64>(), d.late, "{d:?}");
    for q in [d.lateness_ns, d.start_error_ns, d.response_ns] {
        assert!(q.p50 <= q.p99 && q.p99 <= q.max, "{d:?}");
    }
    assert!(d.late <= d.steps);
}

#[test]
fn paced_runs_keep_time_and_count_late_steps() {
    let d = dir("pacing");
    let s = scenario(&d, "paced", 2.0, 1, 3000);
    let reference = reference_digest(&s);
    let steps = 2001; // 2000 steps and the trial's final sample

    // On time: the reference digest, in the scenario's 2 s of wall time.
    let began = Instant::now();
    let (o, digest) = hil(&s, "in-process", &d.join("lockstep"), &["--real-time", "1.0"]);
    let wall = began.elapsed();
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(digest, reference, "pacing changed the trace");
    assert!(wall >= Duration::from_millis(1990) && wall < Duration::from_secs(7), "2 s at real time took {wall:?}");
    let on_time = deadlines(&d.join("lockstep"));
    consistent(&on_time, steps);
    assert!(on_time.bit_identical && on_time.held == 0);
    // Half of the steps start within 1 ms of their slot even on a loaded machine.
    assert!(on_time.start_error_ns.p50 < 1_000_000, "{on_time:?}");

    // At half speed it takes twice as long.
    let began = Instant::now();
    let (o, digest) = hil(&s, "in-process", &d.join("half"), &["--real-time", "0.5"]);
    assert!(o.status.success() && digest == reference, "{}", text(&o));
    assert!(began.elapsed() >= Duration::from_millis(3990), "{:?}", began.elapsed());

    // A controller that takes 0-3 ms per reply (1.5 ms on average, the period is 1 ms): late
    // steps, counted; the lockstep waits for each, so the trace is still the reference.
    let slow = ["--real-time", "1.0", "--chaos-max-us", "3000", "--chaos-seed", "3"];
    let (o, digest) = hil(&s, "in-process", &d.join("lockstep-late"), &slow);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(digest, reference);
    let late = deadlines(&d.join("lockstep-late"));
    consistent(&late, steps);
    assert!(late.late > 500 && late.lateness_ns.count == late.late && late.lateness_ns.max > 1_000_000, "{late:?}");

    // Free-run with the same controller: the plant keeps its clock, holds the last command
    // when one is late, and the trace says which command flew.
    let began = Instant::now();
    let free: Vec<&str> = slow.iter().copied().chain(["--pacing", "free-run"]).collect();
    let (o, digest) = hil(&s, "in-process", &d.join("free-run"), &free);
    let wall = began.elapsed();
    assert!(o.status.success(), "{}", text(&o));
    let f = deadlines(&d.join("free-run"));
    consistent(&f, steps);
    assert!(!f.bit_identical && f.held == f.late && f.late > 500, "{f:?}");
    assert_ne!(digest, reference, "held commands flew, yet the trace is the reference");
    // The trial itself takes its 2 s; the plant then waits for the controller's backlog.
    assert!(wall >= Duration::from_millis(1990) && wall < Duration::from_secs(12), "{wall:?}");
    let table = Table::read(&d.join("free-run").join("trace.csv")).unwrap();
    let (step, applied) = (table.column("step").unwrap(), table.column(COMMAND_STEP_COLUMN).unwrap());
    // The trial's final sample (after its last step) has no command: NaN, and only there.
    let (last, flown) = table.rows.split_last().unwrap();
    assert!(last[applied].is_nan() && flown.iter().all(|r| !r[applied].is_nan()), "the final sample alone has no command");
    let held = flown.iter().filter(|r| r[applied] < r[step]).count();
    assert!(held > 0 && flown.iter().all(|r| r[applied] <= r[step]), "{held} held rows");
}
