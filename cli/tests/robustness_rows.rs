//! The headline rows of docs/RESULTS.md's robustness table, pinned with short runs of the same
//! `robustness` binary that writes the table (the table itself runs 300 iterations a row).

// A test that cannot find its row fails with the table in its message.
#![allow(clippy::panic)]

use std::process::Command;

/// One parsed row of the table.
#[derive(Debug)]
struct Row {
    scheme: String,
    name: String,
    to_1mm: Option<u32>,
    to_01mm: Option<u32>,
    floor: f64,
    /// The late window's smallest and largest RMS.
    late_rms: (f64, f64),
    ratio: f64,
    bounded: bool,
}

fn metres(cell: &str) -> f64 {
    cell.trim_end_matches(" m").parse().unwrap_or(f64::NAN)
}

fn table(args: &[&str]) -> Vec<Row> {
    let out = Command::new(env!("CARGO_BIN_EXE_robustness")).args(args).output().unwrap_or_else(|e| panic!("robustness: {e}"));
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(out.status.success(), "robustness {args:?} failed:\n{text}\n{}", String::from_utf8_lossy(&out.stderr));
    text.lines()
        .filter(|l| l.starts_with("| ") && !l.starts_with("| scheme"))
        .map(|l| {
            let c: Vec<&str> = l.trim_matches('|').split('|').map(str::trim).collect();
            assert!(c.len() >= 13, "short row: {l}");
            Row {
                scheme: c[0].to_string(),
                name: c[1].to_string(),
                to_1mm: c[2].parse().ok(),
                to_01mm: c[3].parse().ok(),
                floor: metres(c[4]),
                late_rms: c[8].trim_end_matches(" m").split_once("..").map_or((f64::NAN, f64::NAN), |(a, b)| (metres(a), metres(b))),
                ratio: c[10].parse().unwrap_or(f64::NAN),
                bounded: c[11] == "yes",
            }
        })
        .collect()
}

fn find<'a>(rows: &'a [Row], scheme: &str, name: &str) -> &'a Row {
    rows.iter().find(|r| r.scheme == scheme && r.name == name).unwrap_or_else(|| panic!("no row {scheme} / {name} in {rows:?}"))
}

/// Issue 11's target for the defaults: fuzzy PID-ILC below 1 mm by iteration 2, below 0.1 mm by
/// 3, a floor of at most 1 um (the x start-up transient fixed).
#[test]
fn the_default_fuzzy_scheme_meets_its_nominal_target() {
    let rows = table(&["--rows", "nominal", "--schemes", "fuzzy-pid-ilc", "--iterations", "10"]);
    let r = find(&rows, "fuzzy-pid-ilc", "nominal");
    assert!(r.to_1mm.is_some_and(|k| k <= 2) && r.to_01mm.is_some_and(|k| k <= 3), "{r:?}");
    assert!(r.floor <= 1e-6, "{r:?}");
}

/// A controller whose model is 20 % too light learns what its model gets wrong, with and
/// without 0.1 mm of noise.
#[test]
fn a_wrong_mass_is_learned_by_every_scheme() {
    let rows = table(&["--rows", "mass x1.2", "--iterations", "8"]);
    for name in ["mass x1.2", "mass x1.2, noise 0.1 mm"] {
        let pid = find(&rows, "pid-ilc", name);
        let fuzzy = find(&rows, "fuzzy-pid-ilc", name);
        assert!(pid.to_01mm.is_some_and(|k| k <= 6), "{pid:?}");
        assert!(fuzzy.to_01mm.is_some_and(|k| k <= 4), "{fuzzy:?}");
        assert!(fuzzy.to_01mm <= pid.to_01mm, "the tuner learns faster at the same base rate: {fuzzy:?} vs {pid:?}");
        let optimal = find(&rows, "norm-optimal-ilc", name);
        assert!(optimal.floor < 1e-2 && optimal.ratio > 100.0, "{optimal:?}");
    }
}

/// 1 mm / 1 mrad of sensor noise: every scheme stays bounded and ends at least 100x below
/// backstepping alone (RMS true error).
#[test]
fn one_millimetre_of_noise_is_survived_by_every_scheme() {
    let rows = table(&["--rows", "noise 1 mm", "--iterations", "30"]);
    for scheme in ["pid-ilc", "fuzzy-pid-ilc", "norm-optimal-ilc"] {
        let r = find(&rows, scheme, "noise 1 mm / 1 mrad");
        assert!(r.bounded, "{r:?}");
        assert!(r.ratio >= 100.0, "{r:?}");
    }
}

/// A sensor 2 steps late: a controller that does not know learns to track the delayed
/// measurement (the true error stays at the speed times the delay); told, it learns the truth.
#[test]
fn a_sensor_delay_is_learned_only_when_the_controller_knows_it() {
    let rows = table(&["--rows", "sensor delay", "--schemes", "pid-ilc", "--iterations", "8"]);
    let unaware = find(&rows, "pid-ilc", "sensor delay 2 steps");
    assert!(unaware.ratio < 5.0 && unaware.to_1mm.is_none(), "{unaware:?}");
    let known = find(&rows, "pid-ilc", "sensor delay 2 steps, known");
    assert!(known.to_01mm.is_some_and(|k| k <= 5), "{known:?}");
}

/// Issue 23: GPS-grade sensors (2 cm/s velocity, 1 mm position, 1 mrad attitude noise) make
/// eq 18 diverge when it learns from the measured velocity; with the Kalman estimator between
/// sensors and controller the PID-type schemes stay bounded and end 50x below iteration 0.
#[test]
fn an_estimator_keeps_learning_bounded_under_gps_grade_noise() {
    let rows = table(&["--rows", "gps-grade", "--schemes", "pid-ilc,fuzzy-pid-ilc", "--iterations", "16"]);
    for scheme in ["pid-ilc", "fuzzy-pid-ilc"] {
        let with = find(&rows, scheme, "gps-grade 2 cm/s / 1 mm / 1 mrad, estimator");
        assert!(with.bounded && with.ratio >= 50.0 && with.to_1mm.is_some(), "{with:?}");
        let without = find(&rows, scheme, "gps-grade 2 cm/s / 1 mm / 1 mrad, no estimator");
        assert!(!without.bounded || without.ratio < 1.0, "the row without an estimator no longer diverges: {without:?}");
    }
}

/// Issue 23: rotor commands 1-3 steps late, and the controller not told. The rotors start at the
/// speeds of the first command (until a command arrives the start speeds act), so the floor stays
/// within 3x of the nominal one: it was 3e-6 to 5e-5 m with the rotors starting at hover.
#[test]
fn an_unknown_actuator_delay_keeps_the_nominal_floor() {
    let rows = table(&["--rows", "nominal,actuator delay", "--schemes", "pid-ilc", "--iterations", "12"]);
    let nominal = find(&rows, "pid-ilc", "nominal");
    for name in ["actuator delay 1 step", "actuator delay 2 steps", "actuator delay 3 steps"] {
        let r = find(&rows, "pid-ilc", name);
        assert!(r.floor <= 3.0 * nominal.floor && r.to_01mm.is_some_and(|k| k <= 5), "{r:?} vs {nominal:?}");
    }
}

/// Issue 23: our fuzzy law (one rate per channel and trial, falling as the error nears the noise
/// floor) learns as fast as the fastest fixed gain where the error is large, and under 1 mm of
/// noise ends with a lower late RMS than the paper's Table 2 (which learns at up to 1.2 on every
/// sample whatever the noise). Measured at 300 iterations: 4.0e-5..6.3e-5 m against
/// 5.6e-5..8.0e-5 m (docs/RESULTS.md, "Fuzzy laws against the best fixed gain").
#[test]
fn our_fuzzy_law_is_fast_and_slows_near_the_noise_floor() {
    let ours = table(&["--rows", "nominal,noise 1 mm", "--schemes", "fuzzy-pid-ilc", "--controller", "fuzzy_law = \"noise-floor\"", "--iterations", "30"]);
    let paper = table(&["--rows", "noise 1 mm", "--schemes", "fuzzy-pid-ilc", "--iterations", "30"]);
    let nominal = find(&ours, "fuzzy-pid-ilc", "nominal");
    assert!(nominal.to_1mm.is_some_and(|k| k <= 1) && nominal.to_01mm.is_some_and(|k| k <= 2), "{nominal:?}");
    let (ours, paper) = (find(&ours, "fuzzy-pid-ilc", "noise 1 mm / 1 mrad"), find(&paper, "fuzzy-pid-ilc", "noise 1 mm / 1 mrad"));
    assert!(ours.bounded && ours.to_1mm <= paper.to_1mm, "{ours:?} vs {paper:?}");
    assert!(ours.late_rms.0 < paper.late_rms.0 && ours.late_rms.1 < paper.late_rms.1, "{ours:?} vs {paper:?}");
}

/// The comparison table itself: every row of issue 23, each fuzzy law beside the best fixed gain
/// of rates 0.5-1.0.
#[test]
fn the_fuzzy_laws_are_tabled_beside_the_best_fixed_gain() {
    let out =
        Command::new(env!("CARGO_BIN_EXE_robustness")).args(["--versus-fixed", "--iterations", "6"]).output().unwrap_or_else(|e| panic!("robustness: {e}"));
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(out.status.success(), "{text}{}", String::from_utf8_lossy(&out.stderr));
    let rows: Vec<Vec<&str>> =
        text.lines().filter(|l| l.starts_with("| ") && !l.starts_with("| row")).map(|l| l.trim_matches('|').split('|').map(str::trim).collect()).collect();
    assert_eq!(rows.len(), 10, "5 rows x 2 laws:\n{text}");
    for r in &rows {
        let best: f64 = r[1].parse().unwrap_or(f64::NAN);
        assert!((0.5..=1.0).contains(&best), "{r:?}");
        assert!(r[5].starts_with("fuzzy, "), "{r:?}");
        assert!(r[9] == "yes" || r[9] == "**no**", "{r:?}");
    }
}
