//! A run ends on every signal, in every mode, as `interrupted` with what it wrote kept, and no
//! process outlives its launcher (issue 20): SIGINT, SIGTERM and SIGHUP to the launcher or to
//! its process group, over direct, in-process, iceoryx2 and zenoh, with an external controller
//! awaited, a fleet, a sweep and a resume; a SIGKILLed launcher leaves no node after 2 s.
//! Wall-clock bounds here are generous (5 s where the promise is 2 s): they catch a hang, not
//! a slow machine.
// Test helpers: a failed unwrap here is a failed test.
#![allow(clippy::unwrap_used, clippy::panic)]

use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

mod common;
use common::{lines, wait_for};

const PAPER: &str = include_str!("../../scenarios/paper-helix.toml");
/// How long a stopped run may take to end here (the promise is 2 s; a loaded CI host is slow).
const ENDS_WITHIN: Duration = Duration::from_secs(5);

/// A long run: 10 s trials, 5000 iterations (minutes, even direct), no epsilon stop.
fn long_scenario(d: &Path) -> PathBuf {
    let f = d.join("long.toml");
    let text = PAPER
        .replace("duration = 45.0", "duration = 10.0")
        .replace("iterations = 10", "iterations = 5000")
        .replace("epsilon = 1e-5", "epsilon = 1e-12")
        .replace("timeout_ms = 5000", "timeout_ms = 3000");
    std::fs::write(&f, text).unwrap();
    f
}

struct Launched {
    child: Child,
    session: String,
}

/// `quadhil ARGS` in a process group of its own (so that the group can be signalled).
fn launch(args: &[String], log: &Path) -> Launched {
    let session = args.iter().position(|a| a == "--session").and_then(|i| args.get(i + 1)).cloned().unwrap_or_default();
    let out = std::fs::File::create(log).unwrap();
    let child = Command::new(assert_cmd::cargo::cargo_bin("quadhil"))
        .args(args)
        .current_dir(common::root())
        .stdout(Stdio::from(out.try_clone().unwrap()))
        .stderr(Stdio::from(out))
        .process_group(0)
        .spawn()
        .unwrap();
    Launched { child, session }
}

fn signal(pid: u32, sig: &str, group: bool) {
    let target = if group { format!("-{pid}") } else { pid.to_string() };
    assert!(Command::new("kill").args([&format!("-{sig}"), "--", &target]).status().unwrap().success());
}

/// Waits for the launcher; its exit code and how long it took.
fn ends(l: &mut Launched, since: Instant) -> (Option<i32>, Duration) {
    loop {
        if let Some(status) = l.child.try_wait().unwrap() {
            return (status.code(), since.elapsed());
        }
        if since.elapsed() > Duration::from_secs(60) {
            let _ = l.child.kill();
            panic!("the launcher did not end within 60 s of the signal");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// The node processes of `session` still alive.
fn nodes_of(session: &str) -> Vec<String> {
    let out = Command::new("ps").args(["-eo", "args"]).output().unwrap();
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter(|l| (l.contains("plant-node") || l.contains("controller-node")) && l.contains(session))
        .map(str::to_string)
        .collect()
}

fn no_nodes_after(session: &str, limit: Duration) {
    let start = Instant::now();
    loop {
        let left = nodes_of(session);
        if left.is_empty() {
            return;
        }
        assert!(start.elapsed() < limit, "nodes outlived their launcher by {limit:?}: {left:?}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

fn code_of(sig: &str) -> i32 {
    if sig == "INT" {
        130
    } else {
        143
    }
}

/// One run over `transport` stopped by `sig` after its first iteration: exit code, verdict,
/// what it wrote, no node left.
fn stop_one(name: &str, transport: &str, extra: &[&str], sig: &str, group: bool) {
    let d = common::fresh_dir("signals", name);
    let f = long_scenario(&d);
    let out = d.join("run");
    let session = format!("sig-{name}-{}", std::process::id());
    let mut args: Vec<String> = ["run", "--quiet", "--transport", transport, "--session", &session].iter().map(|s| s.to_string()).collect();
    args.extend(extra.iter().map(|s| s.to_string()));
    args.extend([f.display().to_string(), "--out".into(), out.display().to_string()]);
    let mut l = launch(&args, &d.join("log.txt"));
    let rows = if matches!(transport, "direct" | "in-process") { out.join("iterations.csv") } else { out.join("metrics.csv") };
    wait_for(&rows, 2);
    let at = Instant::now();
    signal(l.child.id(), sig, group);
    let (code, took) = ends(&mut l, at);
    // The figure docs and notes quote (cargo test -- --nocapture).
    eprintln!("signals: {name}: SIG{sig} to the {} -> exit {code:?} after {took:?}", if group { "group" } else { "launcher" });
    let log = std::fs::read_to_string(d.join("log.txt")).unwrap_or_default();
    assert_eq!(code, Some(code_of(sig)), "{name}: {log}");
    assert!(took < ENDS_WITHIN, "{name}: ended {took:?} after SIG{sig}");
    let s = summary(&out);
    assert_eq!(s["verdict"], "interrupted", "{name}: {s}");
    assert!(!s["iterations"].as_array().unwrap().is_empty(), "{name}: the completed iteration is kept");
    assert!(s["trace_digest"].is_null(), "{name}");
    assert!(lines(&out.join("iterations.csv")) >= 2, "{name}: iterations.csv kept");
    no_nodes_after(&l.session, Duration::from_secs(2));
}

#[test]
fn every_signal_ends_a_direct_and_an_in_process_run_as_interrupted() {
    for sig in ["INT", "TERM", "HUP"] {
        stop_one(&format!("direct-{sig}"), "direct", &[], sig, false);
        stop_one(&format!("in-process-{sig}"), "in-process", &[], sig, sig == "HUP");
    }
}

#[test]
fn every_signal_to_the_launcher_or_its_group_stops_both_nodes_over_iceoryx2() {
    for (sig, group) in [("INT", false), ("TERM", false), ("HUP", false), ("INT", true), ("TERM", true)] {
        stop_one(&format!("iceoryx2-{sig}-{group}"), "iceoryx2", &[], sig, group);
    }
}

#[test]
fn every_signal_stops_both_nodes_over_zenoh() {
    let port = 23100 + std::process::id() % 500;
    for (i, (sig, group)) in [("INT", false), ("TERM", true), ("HUP", false)].into_iter().enumerate() {
        let endpoint = format!("tcp/127.0.0.1:{}", port + i as u32);
        stop_one(&format!("zenoh-{sig}"), "zenoh", &["--zenoh-endpoint", &endpoint], sig, group);
    }
}

#[test]
fn a_sigkilled_launcher_leaves_no_node_and_its_run_resumes() {
    let d = common::fresh_dir("signals", "kill");
    let f = d.join("short.toml");
    std::fs::write(
        &f,
        PAPER.replace("duration = 45.0", "duration = 10.0").replace("iterations = 10", "iterations = 4").replace("epsilon = 1e-5", "epsilon = 1e-12"),
    )
    .unwrap();
    let whole = d.join("whole");
    let o = common::quadhil().args(["run", "--quiet"]).arg(&f).arg("--out").arg(&whole).output().unwrap();
    assert!(o.status.success());
    for transport in ["iceoryx2", "zenoh"] {
        let out = d.join(transport);
        let session = format!("kill-{transport}-{}", std::process::id());
        let endpoint = format!("tcp/127.0.0.1:{}", 23700 + std::process::id() % 200);
        let mut args: Vec<String> =
            ["run", "--quiet", "--transport", transport, "--session", &session, "--zenoh-endpoint", &endpoint].iter().map(|s| s.to_string()).collect();
        args.extend([f.display().to_string(), "--out".into(), out.display().to_string()]);
        let mut l = launch(&args, &d.join(format!("{transport}.log")));
        wait_for(&out.join("metrics.csv"), 2);
        signal(l.child.id(), "KILL", false);
        let _ = l.child.wait();
        no_nodes_after(&session, Duration::from_secs(2));
        // Started at once: it waits for the dying nodes, never writes with them.
        let o = common::quadhil().args(["resume", "--quiet", "--session", &format!("{session}-again")]).arg(&out).output().unwrap();
        assert!(o.status.success(), "{transport}: {}", String::from_utf8_lossy(&o.stderr));
        assert_eq!(summary(&out)["trace_digest"], summary(&whole)["trace_digest"], "{transport}");
        assert_eq!(summary(&out)["iterations"], summary(&whole)["iterations"], "{transport}");
        for k in 0..4 {
            let name = format!("traces/iteration-{k:03}.csv");
            assert_eq!(std::fs::read(out.join(&name)).unwrap(), std::fs::read(whole.join(&name)).unwrap(), "{transport}: {name} restored");
        }
    }
}

#[test]
fn an_external_controller_wait_a_fleet_a_sweep_and_a_resume_end_on_signals() {
    let d = common::fresh_dir("signals", "others");
    let f = long_scenario(&d);
    // The plant waiting for an external controller's Hello.
    let out = d.join("external");
    let session = format!("sig-ext-{}", std::process::id());
    let args: Vec<String> = ["run", "--quiet", "--transport", "iceoryx2", "--controller", "external", "--session", &session]
        .iter()
        .map(|s| s.to_string())
        .chain([f.display().to_string(), "--out".into(), out.display().to_string()])
        .collect();
    let mut l = launch(&args, &d.join("external.log"));
    std::thread::sleep(Duration::from_millis(1500));
    let at = Instant::now();
    signal(l.child.id(), "INT", false);
    let (code, took) = ends(&mut l, at);
    assert_eq!(code, Some(130), "{}", std::fs::read_to_string(d.join("external.log")).unwrap_or_default());
    assert!(took < ENDS_WITHIN, "the external wait ended {took:?} after SIGINT");
    assert_eq!(summary(&out)["verdict"], "interrupted");
    assert_eq!(summary(&out)["controller"], "external");
    no_nodes_after(&session, Duration::from_secs(2));

    // A fleet: fleet.json is written, every vehicle says interrupted.
    let out = d.join("fleet");
    let session = format!("sig-fleet-{}", std::process::id());
    let args: Vec<String> = ["run", "--quiet", "--transport", "iceoryx2", "--vehicles", "2", "--session", &session]
        .iter()
        .map(|s| s.to_string())
        .chain([f.display().to_string(), "--out".into(), out.display().to_string()])
        .collect();
    let mut l = launch(&args, &d.join("fleet.log"));
    wait_for(&out.join("vehicles/v1/metrics.csv"), 2);
    let at = Instant::now();
    signal(l.child.id(), "TERM", false);
    let (code, took) = ends(&mut l, at);
    assert_eq!(code, Some(143), "{}", std::fs::read_to_string(d.join("fleet.log")).unwrap_or_default());
    assert!(took < ENDS_WITHIN, "the fleet ended {took:?} after SIGTERM");
    let fleet: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("fleet.json")).unwrap()).unwrap();
    assert_eq!(fleet["complete"], false);
    for v in fleet["vehicles"].as_array().unwrap() {
        assert_eq!(v["verdict"], "interrupted", "{v}");
    }
    no_nodes_after(&session, Duration::from_secs(2));

    // A sweep: sweep.csv of what finished, the rest not run.
    let out = d.join("sweep");
    let args: Vec<String> = ["sweep", &f.display().to_string(), "--set", "plant.mass=1.0,1.1,1.2", "--jobs", "1", "--out", &out.display().to_string()]
        .iter()
        .map(|s| s.to_string())
        .collect();
    let mut l = launch(&args, &d.join("sweep.log"));
    wait_for(&out.join("000-plant.mass=1.0/iterations.csv"), 2);
    let at = Instant::now();
    signal(l.child.id(), "INT", true);
    let (code, took) = ends(&mut l, at);
    assert_eq!(code, Some(130), "{}", std::fs::read_to_string(d.join("sweep.log")).unwrap_or_default());
    assert!(took < ENDS_WITHIN);
    let table = std::fs::read_to_string(out.join("sweep.csv")).unwrap();
    assert!(table.lines().nth(1).unwrap().contains("interrupted"), "{table}");
    assert!(table.lines().nth(3).unwrap().contains("not-run"), "{table}");

    // A resume, stopped in its turn.
    let run = out.join("000-plant.mass=1.0");
    let args: Vec<String> = ["resume", "--quiet", &run.display().to_string()].iter().map(|s| s.to_string()).collect();
    let before = lines(&run.join("iterations.csv"));
    let mut l = launch(&args, &d.join("resume.log"));
    wait_for(&run.join("iterations.csv"), before + 1);
    let at = Instant::now();
    signal(l.child.id(), "TERM", false);
    let (code, took) = ends(&mut l, at);
    assert_eq!(code, Some(143), "{}", std::fs::read_to_string(d.join("resume.log")).unwrap_or_default());
    assert!(took < ENDS_WITHIN);
    assert_eq!(summary(&run)["verdict"], "interrupted");
    assert!(summary(&run)["iterations"].as_array().unwrap().len() > before - 1);
}
