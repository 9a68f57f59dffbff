//! Hostile input, as a careful user tried it (issue 10): absurd scenario files get one clear
//! error and nothing is written; damaged run directories are plotted or refused clearly, never
//! with a panic or a hang; a diverging run says so; a failed or interrupted run is resumed to
//! exactly what an uninterrupted one gives.
// Test helpers: a failed unwrap here is a failed test.
#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::time::Duration;

mod common;
use common::quadhil;

fn dir(name: &str) -> PathBuf {
    common::fresh_dir("hostile", name)
}

const PAPER: &str = include_str!("../../scenarios/paper-helix.toml");

fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn with_plant(lines: &str) -> String {
    PAPER.replace("[controller]", &format!("[plant]\n{lines}\n\n[controller]"))
}

fn summary(run: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap()
}

#[test]
fn files_that_cannot_run_or_would_be_ignored_are_refused_with_their_field() {
    let d = dir("files");
    let cases: Vec<(&str, String, &str)> = vec![
        ("tiny-inertia", with_plant("inertia = [1e-300, 1e-300, 1e-300]"), "plant.inertia: inertia_x = 1e-300 is outside its range"),
        ("small-inertia", with_plant("inertia = [1e-8, 4e-3, 8e-3]"), "plant.inertia: inertia_x = 1e-8 is outside its range [1e-6, 100.0] kg.m2"),
        ("zero-steps", PAPER.replace("duration = 45.0", "duration = 1e-15"), "timing.duration: 1e-15 s is shorter than one step"),
        ("ignored-initial", with_plant("initial_position = [5.0, 5.0, 5.0]"), "plant.initial_position: each trial starts where the controller puts it"),
        ("key-under-paper-wind", PAPER.replace("kind = \"paper-wind\"", "kind = \"paper-wind\"\nforce = [1.0, 0.0, 0.0]"), "unknown field `force`"),
        ("key-under-none", PAPER.replace("kind = \"paper-wind\"", "kind = \"none\"\nseed = 3"), "unknown field `seed`"),
        ("too-many-steps", PAPER.replace("duration = 45.0", "duration = 1e7").replace("step = 0.001", "step = 1e-9"), "a trial has at most 10000000"),
        ("astronomic", PAPER.replace("duration = 45.0", "duration = 1e300"), "timing.duration: 1e300 s is outside its range (0, 1e7] s"),
        ("inexact", PAPER.replace("duration = 45.0", "duration = 10000.0004"), "timing.step: 0.001 s does not divide timing.duration = 10000.0004 s"),
        ("tiny-internal-step", with_plant("internal_step = 1e-300"), "plant.internal_step: internal_step = 1e-300 is outside its range"),
        ("cannot-hover", with_plant("max_rotor_speed = 90.0"), "plant.max_rotor_speed: the vehicle cannot hover: it needs 100.0 rad/s"),
        ("heavy", with_plant("mass = 1e6"), "plant.mass: mass = 1000000.0 is outside its range [0.01, 1000.0] kg"),
        (
            "no-effect",
            PAPER.replace("scheme = \"fuzzy-pid-ilc\"", "scheme = \"pid-ilc\"\nfuzzy_rate = [0.1, 0.1, 0.1, 0.1, 0.0, 0.0]"),
            "controller.fuzzy_rate: has no effect with scheme = \"pid-ilc\"",
        ),
    ];
    for (name, text, expected) in cases {
        let f = d.join(format!("{name}.toml"));
        std::fs::write(&f, text).unwrap();
        let o = quadhil().arg("check").arg(&f).output().unwrap();
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{name}: {e}");
        assert!(e.contains(&f.display().to_string()) && e.contains(expected), "{name}: {e}");
        let out = d.join(format!("run-{name}"));
        let o = quadhil().args(["run", "--quiet"]).arg(&f).arg("--out").arg(&out).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "{name}");
        assert!(!out.exists(), "{name}: run wrote {}", out.display());
    }
}

#[test]
fn fifos_devices_and_huge_files_are_refused_before_reading() {
    let d = dir("special");
    let fifo = d.join("pipe.toml");
    assert!(std::process::Command::new("mkfifo").arg(&fifo).status().unwrap().success());
    let big = d.join("big.toml");
    std::fs::write(&big, format!("{PAPER}\n# {}\n", "x".repeat(2 << 20))).unwrap();
    for (f, expected) in [(fifo.as_path(), "not a regular file"), (Path::new("/dev/zero"), "not a regular file"), (big.as_path(), "a scenario file is at most")]
    {
        let o = quadhil().arg("check").arg(f).timeout(Duration::from_secs(20)).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "{}: {}", f.display(), stderr(&o));
        assert!(stderr(&o).contains(expected), "{}: {}", f.display(), stderr(&o));
    }
}

/// A short run to damage: 2 iterations of 2 s.
fn a_run(d: &Path) -> PathBuf {
    let f = d.join("short.toml");
    std::fs::write(&f, PAPER.replace("duration = 45.0", "duration = 2.0").replace("iterations = 10", "iterations = 2")).unwrap();
    let out = d.join("run");
    let o = quadhil().args(["run", "--quiet"]).arg(&f).arg("--out").arg(&out).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    out
}

fn copy_dir(from: &Path, to: &Path) {
    let _ = std::fs::remove_dir_all(to);
    assert!(std::process::Command::new("cp").arg("-r").arg(from).arg(to).status().unwrap().success());
}

#[test]
fn damaged_run_directories_never_panic_or_hang_the_plots() {
    let d = dir("damaged");
    let run = a_run(&d);
    let header = std::fs::read_to_string(run.join("iterations.csv")).unwrap().lines().next().unwrap().to_string();
    let row = |v: &str| format!("0{}", format!(",{v}").repeat(header.split(',').count() - 1));
    let cases = [
        ("header-only", format!("{header}\n")),
        ("zeros", format!("{header}\n{}\n", row("0"))),
        ("nan", format!("{header}\n{}\n", row("NaN"))),
        ("inf", format!("{header}\n{}\n", row("inf"))),
        ("negative", format!("{header}\n{}\n", row("-1"))),
        ("huge", format!("{header}\n{}\n{}\n", row("1e308"), row("1e-308").replacen('0', "1", 1))),
    ];
    for (name, iterations) in cases {
        let r = d.join(name);
        copy_dir(&run, &r);
        std::fs::write(r.join("iterations.csv"), iterations).unwrap();
        let o = quadhil().arg("plot").arg(&r).timeout(Duration::from_secs(60)).output().unwrap();
        assert!(o.status.success(), "{name}: {}", stderr(&o));
        let o = quadhil().arg("compare").arg(&r).arg(&run).timeout(Duration::from_secs(60)).output().unwrap();
        assert!(o.status.success(), "{name}: {}", stderr(&o));
    }
    // A trace cut anywhere in its last rows, as a killed run leaves it.
    let trace = std::fs::read(run.join("traces/iteration-001.csv")).unwrap();
    for cut in (trace.len() - 400..trace.len()).step_by(13) {
        let r = d.join("cut");
        copy_dir(&run, &r);
        std::fs::write(r.join("traces/iteration-001.csv"), &trace[..cut]).unwrap();
        let o = quadhil().arg("plot").arg(&r).timeout(Duration::from_secs(60)).output().unwrap();
        assert_ne!(o.status.code(), Some(101), "cut at {cut}: a panic: {}", stderr(&o));
        assert!(o.status.success(), "cut at {cut}: {}", stderr(&o));
        let e = stderr(&o);
        assert!(trace[..cut].ends_with(b"\n") || e.contains("row cut short") || e.is_empty(), "cut at {cut}: {e}");
    }
    // A row damaged in the middle is an error that names its line.
    let r = d.join("middle");
    copy_dir(&run, &r);
    let text = String::from_utf8(trace.clone()).unwrap().replacen(",", ",x", 40);
    std::fs::write(r.join("traces/iteration-001.csv"), text).unwrap();
    let o = quadhil().arg("plot").arg(&r).output().unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("iteration-001.csv:2:"), "{}", stderr(&o));
}

#[test]
fn a_diverging_run_says_so_and_keeps_what_it_did() {
    let d = dir("diverge");
    let f = d.join("diverge.toml");
    std::fs::write(&f, with_plant("rotational_drag = [100.0, 100.0, 100.0]").replace("duration = 45.0", "duration = 2.0")).unwrap();
    for transport in ["direct", "in-process", "iceoryx2"] {
        let out = d.join(transport);
        let o = quadhil()
            .args(["run", "--quiet", "--transport", transport, "--session", &format!("div-{}", std::process::id())])
            .arg(&f)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(6), "{transport}: {}", stderr(&o));
        let s = summary(&out);
        assert_eq!(s["verdict"], "diverged", "{transport}");
        let error = s["error"].as_str().unwrap();
        assert!(error.contains("trial 0, step 7") && error.contains("vx = NaN"), "{transport}: {error}");
        assert!(s["trace_digest"].is_null(), "{transport}");
        assert!(stderr(&o).contains("diverged"), "{transport}");
    }
}

fn interrupt_after(child: &std::process::Child, dir: &Path, file: &str, rows: usize) {
    let start = std::time::Instant::now();
    while std::fs::read_to_string(dir.join(file)).map_or(0, |t| t.lines().count()) < rows + 1 {
        assert!(start.elapsed() < Duration::from_secs(120), "no iteration finished");
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(std::process::Command::new("kill").args(["-INT", &child.id().to_string()]).status().unwrap().success());
}

#[test]
fn an_interrupted_run_resumes_to_the_uninterrupted_digest_and_tables() {
    let d = dir("resume");
    let f = d.join("resume.toml");
    std::fs::write(
        &f,
        PAPER.replace("duration = 45.0", "duration = 20.0").replace("iterations = 10", "iterations = 5").replace("epsilon = 1e-5", "epsilon = 1e-12"),
    )
    .unwrap();
    let whole = d.join("whole");
    let o = quadhil().args(["run", "--quiet"]).arg(&f).arg("--out").arg(&whole).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    for transport in ["direct", "in-process"] {
        let cut = d.join(transport);
        let bin = assert_cmd::cargo::cargo_bin("quadhil");
        let child = std::process::Command::new(bin)
            .args(["run", "--quiet", "--transport", transport])
            .arg(&f)
            .arg("--out")
            .arg(&cut)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        interrupt_after(&child, &cut, "iterations.csv", 2);
        let o = child.wait_with_output().unwrap();
        assert_eq!(o.status.code(), Some(130), "{transport}: {}", stderr(&o));
        assert_eq!(summary(&cut)["verdict"], "interrupted");
        let o = quadhil().args(["resume", "--quiet"]).arg(&cut).output().unwrap();
        assert!(o.status.success(), "{transport}: {}", stderr(&o));
        assert_eq!(summary(&cut)["trace_digest"], summary(&whole)["trace_digest"], "{transport}");
        assert_eq!(summary(&cut)["iterations"], summary(&whole)["iterations"], "{transport}");
        for k in 0..5 {
            let name = format!("traces/iteration-{k:03}.csv");
            assert_eq!(std::fs::read(cut.join(&name)).unwrap(), std::fs::read(whole.join(&name)).unwrap(), "{transport}: {name}");
        }
        // Once complete, resuming again changes nothing.
        let o = quadhil().args(["resume", "--quiet"]).arg(&cut).output().unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
        assert_eq!(summary(&cut)["trace_digest"], summary(&whole)["trace_digest"]);
    }
    // A damaged checkpoint is refused with its file named, and nothing else is touched.
    let cut = d.join("direct");
    std::fs::write(cut.join("learning.bin"), b"QHLEARN1 but short").unwrap();
    let o = quadhil().args(["resume", "--quiet"]).arg(&cut).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("learning.bin"), "{}", stderr(&o));
}

#[test]
fn a_killed_node_fails_the_run_with_a_summary_and_resumes() {
    let d = dir("killed");
    let f = d.join("killed.toml");
    std::fs::write(
        &f,
        PAPER
            .replace("duration = 45.0", "duration = 20.0")
            .replace("iterations = 10", "iterations = 4")
            .replace("epsilon = 1e-5", "epsilon = 1e-12")
            .replace("timeout_ms = 5000", "timeout_ms = 1500"),
    )
    .unwrap();
    let whole = d.join("whole");
    let o = quadhil().args(["run", "--quiet"]).arg(&f).arg("--out").arg(&whole).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let cut = d.join("cut");
    let session = format!("killed-{}", std::process::id());
    let bin = assert_cmd::cargo::cargo_bin("quadhil");
    let child = std::process::Command::new(&bin)
        .args(["run", "--quiet", "--transport", "iceoryx2", "--session", &session])
        .arg(&f)
        .arg("--out")
        .arg(&cut)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let start = std::time::Instant::now();
    while std::fs::read_to_string(cut.join("metrics.csv")).map_or(0, |t| t.lines().count()) < 2 {
        assert!(start.elapsed() < Duration::from_secs(120), "no trial finished");
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(std::process::Command::new("pkill").args(["-KILL", "-f", &format!("plant-node.*{session}")]).status().unwrap().success());
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    assert!(stderr(&o).contains("plant node was killed by signal 9 (SIGKILL)"), "{}", stderr(&o));
    let s = summary(&cut);
    assert_eq!(s["verdict"], "failed");
    assert!(s["error"].as_str().unwrap().contains("plant silent"), "{s}");
    let o = quadhil().args(["resume", "--quiet", "--session", &format!("{session}-again")]).arg(&cut).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(summary(&cut)["trace_digest"], summary(&whole)["trace_digest"]);
    assert_eq!(summary(&cut)["iterations"], summary(&whole)["iterations"]);
}

/// A controller node frozen past the timeout (SIGSTOP, never continued) and one killed outright
/// end the run the same way: the plant reports the controller silent, the launcher exits 3 (it
/// was 1 for the frozen one), summary.json says why, and the frozen node is not left behind.
#[test]
fn a_frozen_or_killed_controller_ends_the_run_with_exit_3() {
    let d = dir("frozen");
    let f = d.join("frozen.toml");
    std::fs::write(&f, PAPER.replace("duration = 45.0", "duration = 20.0").replace("timeout_ms = 5000", "timeout_ms = 1000")).unwrap();
    for (how, sig) in [("frozen", "-STOP"), ("killed", "-KILL")] {
        let out = d.join(how);
        // Nothing with "killed-PID" in it: the killed-node test of this binary runs beside it
        // under that name and kills by it.
        let session = format!("ctl-{}-{}", &how[..4], std::process::id());
        let child = std::process::Command::new(assert_cmd::cargo::cargo_bin("quadhil"))
            .args(["run", "--quiet", "--transport", "iceoryx2", "--session", &session])
            .arg(&f)
            .arg("--out")
            .arg(&out)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        common::wait_for(&out.join("trace.csv"), 50);
        let pattern = format!("controller-node.*{session}");
        assert!(std::process::Command::new("pkill").args([sig, "-f", &pattern]).status().unwrap().success(), "{how}");
        let o = child.wait_with_output().unwrap();
        assert_eq!(o.status.code(), Some(3), "{how}: {}", stderr(&o));
        let s = summary(&out);
        assert_eq!(s["verdict"], "failed", "{how}: {s}");
        let error = s["error"].as_str().unwrap_or_default().to_string();
        assert!(error.contains("controller silent") || error.contains("peer gone"), "{how}: {s}");
        let left = std::process::Command::new("pgrep").args(["-f", &pattern]).output().unwrap();
        assert!(left.stdout.is_empty(), "{how}: a controller node is left: {}", String::from_utf8_lossy(&left.stdout));
    }
}

/// A plain zenoh link says what anyone who can reach it can do, on stderr and in summary.json;
/// one to another host is refused before anything is written unless `--insecure` says it is
/// meant (tls/ needs no such word).
#[test]
fn a_plain_link_warns_and_one_to_another_host_needs_insecure() {
    let d = dir("plain");
    let f = d.join("plain.toml");
    std::fs::write(&f, PAPER.replace("duration = 45.0", "duration = 1.0").replace("iterations = 10", "iterations = 1")).unwrap();
    for (args, field) in [
        (vec!["--zenoh-endpoint", "tcp/10.1.2.3:7461"], "transport.zenoh.endpoint"),
        (vec!["--zenoh-mode", "client", "--zenoh-router", "tcp/lab-router:7447"], "transport.zenoh.router"),
    ] {
        let out = d.join("refused");
        let o = quadhil().args(["run", "--quiet", "--transport", "zenoh"]).args(&args).arg(&f).arg("--out").arg(&out).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(stderr(&o).contains(field) && stderr(&o).contains("--insecure") && stderr(&o).contains("plain TCP"), "{}", stderr(&o));
        assert!(!out.exists(), "{args:?}: refused but wrote {}", out.display());
    }
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let out = d.join("local");
    let session = format!("plain-{}", std::process::id());
    let o = quadhil()
        .args(["run", "--quiet", "--no-plots", "--transport", "zenoh", "--session", &session, "--zenoh-endpoint", &format!("tcp/127.0.0.1:{port}")])
        .arg(&f)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("warning: the zenoh link tcp/127.0.0.1") && stderr(&o).contains("any process on this host"), "{}", stderr(&o));
    let warnings = summary(&out)["warnings"].as_array().cloned().unwrap_or_default();
    assert!(warnings.iter().any(|w| w.as_str().is_some_and(|w| w.contains("plain TCP"))), "{warnings:?}");
}
