//! The launcher owns its run (issue 20): one writer per run directory, batches over every
//! transport, a resume that verifies what it reads (and refuses by name what does not verify),
//! and bounded memory on everything read back.
// Test helpers: a failed unwrap here is a failed test.
#![allow(clippy::unwrap_used, clippy::panic)]

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

mod common;
use common::quadhil;
use common::{lines, wait_for};

const PAPER: &str = include_str!("../../scenarios/paper-helix.toml");

fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

fn scenario(d: &Path, name: &str, duration: f64, iterations: u32) -> PathBuf {
    let f = d.join(format!("{name}.toml"));
    let text = PAPER
        .replace("duration = 45.0", &format!("duration = {duration:?}"))
        .replace("iterations = 10", &format!("iterations = {iterations}"))
        .replace("epsilon = 1e-5", "epsilon = 1e-12")
        .replace("name = \"paper-helix\"", &format!("name = \"{name}\""));
    std::fs::write(&f, text).unwrap();
    f
}

fn spawn(args: &[&str]) -> std::process::Child {
    Command::new(assert_cmd::cargo::cargo_bin("quadhil")).args(args).current_dir(common::root()).stdout(Stdio::null()).stderr(Stdio::piped()).spawn().unwrap()
}

#[test]
fn a_second_writer_is_refused_with_the_holder_named() {
    let d = common::fresh_dir("own", "lock");
    let f = scenario(&d, "long", 10.0, 5000);
    let out = d.join("run");
    let (fs, outs) = (f.display().to_string(), out.display().to_string());
    let mut first = spawn(&["run", "--quiet", &fs, "--out", &outs]);
    wait_for(&out.join("iterations.csv"), 2);
    let pid = first.id().to_string();
    for args in [vec!["run", "--quiet", &fs, "--out", &outs], vec!["resume", "--quiet", &outs], vec!["plot", &outs]] {
        let o = quadhil().args(&args).output().unwrap();
        assert_eq!(o.status.code(), Some(7), "{args:?}: {}", stderr(&o));
        assert!(stderr(&o).contains(&format!("pid {pid}")) && stderr(&o).contains("quadhil run"), "{args:?}: {}", stderr(&o));
    }
    assert!(Command::new("kill").args(["-INT", &pid]).status().unwrap().success());
    assert_eq!(first.wait().unwrap().code(), Some(130));
    // Two resumes at once: one flies, the other is refused; the tables are not doubled.
    let rows = lines(&out.join("iterations.csv"));
    let mut a = spawn(&["resume", "--quiet", &outs]);
    wait_for(&out.join("iterations.csv"), rows + 1);
    let o = quadhil().args(["resume", "--quiet", &outs]).output().unwrap();
    assert_eq!(o.status.code(), Some(7), "{}", stderr(&o));
    assert!(stderr(&o).contains(&format!("pid {}", a.id())) && stderr(&o).contains("quadhil resume"), "{}", stderr(&o));
    assert!(Command::new("kill").args(["-TERM", &a.id().to_string()]).status().unwrap().success());
    assert_eq!(a.wait().unwrap().code(), Some(143));
    let s = summary(&out);
    let trials: Vec<u64> = s["iterations"].as_array().unwrap().iter().map(|i| i["trial"].as_u64().unwrap()).collect();
    assert_eq!(trials, (0..trials.len() as u64).collect::<Vec<_>>(), "every trial once, in order");
    assert_eq!(lines(&out.join("iterations.csv")), trials.len() + 1);
    assert_eq!(lines(&out.join("digest-chain.txt")), trials.len());
}

#[test]
fn two_point_sweeps_run_two_at_once_over_every_transport_with_the_digests_of_runs_alone() {
    let d = common::fresh_dir("own", "batches");
    let f = scenario(&d, "short", 2.0, 2);
    let port = 24100 + std::process::id() % 400;
    let mut alone = std::collections::BTreeMap::new();
    for mass in ["0.9", "1.1"] {
        let out = d.join(format!("alone-{mass}"));
        let text = std::fs::read_to_string(&f).unwrap().replace("[controller]", &format!("[plant]\nmass = {mass}\n\n[controller]"));
        let g = d.join(format!("alone-{mass}.toml"));
        std::fs::write(&g, text).unwrap();
        quadhil().args(["run", "--quiet"]).arg(&g).arg("--out").arg(&out).assert().success();
        alone.insert(mass, summary(&out)["trace_digest"].as_str().unwrap().to_string());
    }
    for transport in ["direct", "in-process", "iceoryx2", "zenoh"] {
        let out = d.join(format!("sweep-{transport}"));
        let mut text = std::fs::read_to_string(&f).unwrap().replace("kind = \"direct\"", &format!("kind = \"{transport}\""));
        if transport == "zenoh" {
            text = text.replace("[output]", &format!("[transport.zenoh]\nendpoint = \"tcp/127.0.0.1:{port}\"\n\n[output]"));
        }
        let g = d.join(format!("{transport}.toml"));
        std::fs::write(&g, text).unwrap();
        let o = quadhil()
            .args(["sweep", "--jobs", "2", "--no-plots", "--set", "plant.mass=0.9,1.1", "--session", "lab"])
            .arg(&g)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{transport}: {}", stderr(&o));
        let sweep: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("sweep.json")).unwrap()).unwrap();
        let points = sweep["points"].as_array().unwrap();
        let sessions: Vec<&str> = points.iter().map(|p| p["session"].as_str().unwrap()).collect();
        assert!(sessions.iter().all(|s| s.starts_with("lab/")) && sessions[0] != sessions[1], "{sessions:?}");
        for p in points {
            let mass = p["values"][0][1].as_str().unwrap();
            assert_eq!(p["trace_digest"].as_str(), Some(alone[mass].as_str()), "{transport}, mass {mass}: {p}");
        }
    }
    // Without trace files two runs at once hash their samples on their own threads (no writer
    // thread): the same digests.
    let out = d.join("bare");
    let o =
        quadhil().args(["sweep", "--jobs", "2", "--no-plots", "--no-traces", "--set", "plant.mass=0.9,1.1"]).arg(&f).arg("--out").arg(&out).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let sweep: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("sweep.json")).unwrap()).unwrap();
    for p in sweep["points"].as_array().unwrap() {
        let mass = p["values"][0][1].as_str().unwrap();
        assert_eq!(p["trace_digest"].as_str(), Some(alone[mass].as_str()), "without traces, mass {mass}: {p}");
    }
    // Several files over zenoh, two at once.
    let out = d.join("files");
    let g = d.join("zenoh.toml");
    let o = quadhil().args(["run", "--quiet", "--jobs", "2", "--transport", "zenoh", "--no-plots"]).arg(&g).arg(&g).arg("--out").arg(&out).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
}

/// A run of 4 iterations of 20 s and the same run interrupted (SIGINT) after two or three of
/// them: the directory to damage, and what it must resume to.
fn interrupted_run(d: &Path, transport: &str) -> (PathBuf, PathBuf) {
    let f = scenario(d, &format!("cut-{transport}"), 20.0, 4);
    // Tests run side by side in one process: the session names the test's directory too.
    let tag = d.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let session = format!("cut-{transport}-{tag}");
    let whole = d.join(format!("whole-{transport}"));
    quadhil().args(["run", "--quiet", "--transport", transport, "--session", &session]).arg(&f).arg("--out").arg(&whole).assert().success();
    let cut = d.join(format!("cut-{transport}"));
    let (fs, cuts) = (f.display().to_string(), cut.display().to_string());
    let mut child = spawn(&["run", "--quiet", "--transport", transport, "--session", &session, &fs, "--out", &cuts]);
    let rows = if transport == "direct" { "iterations.csv" } else { "metrics.csv" };
    wait_for(&cut.join(rows), 3);
    assert!(Command::new("kill").args(["-INT", &child.id().to_string()]).status().unwrap().success());
    assert_eq!(child.wait().unwrap().code(), Some(130));
    (whole, cut)
}

fn copy_dir(from: &Path, to: &Path) {
    let _ = std::fs::remove_dir_all(to);
    assert!(Command::new("cp").arg("-r").arg(from).arg(to).status().unwrap().success());
}

#[test]
fn a_resume_verifies_what_it_reads_and_refuses_damage_by_name() {
    let d = common::fresh_dir("own", "verify");
    for transport in ["direct", "iceoryx2"] {
        let (whole, cut) = interrupted_run(&d, transport);
        let resume = |dir: &Path| quadhil().args(["resume", "--quiet", "--session", &format!("verify-{}", std::process::id())]).arg(dir).output().unwrap();
        // One changed digit of the digest chain.
        let r = d.join(format!("chain-{transport}"));
        copy_dir(&cut, &r);
        let chain = std::fs::read_to_string(r.join("digest-chain.txt")).unwrap();
        let at = chain.find(' ').unwrap() + 5;
        let mut bytes = chain.into_bytes();
        bytes[at] = if bytes[at] == b'0' { b'1' } else { b'0' };
        std::fs::write(r.join("digest-chain.txt"), bytes).unwrap();
        let o = resume(&r);
        assert_eq!(o.status.code(), Some(2), "{transport}: {}", stderr(&o));
        assert!(stderr(&o).contains("digest-chain.txt:1") && stderr(&o).contains("trial 0"), "{transport}: {}", stderr(&o));
        // The trial count of learning.bin.
        let r = d.join(format!("learning-{transport}"));
        copy_dir(&cut, &r);
        let mut bin = std::fs::read(r.join("learning.bin")).unwrap();
        bin[40] = 1;
        std::fs::write(r.join("learning.bin"), bin).unwrap();
        let o = resume(&r);
        assert_eq!(o.status.code(), Some(2), "{transport}: {}", stderr(&o));
        assert!(stderr(&o).contains("learning.bin") && stderr(&o).contains("checksum"), "{transport}: {}", stderr(&o));
        // A trace row of a complete trial.
        let r = d.join(format!("trace-{transport}"));
        copy_dir(&cut, &r);
        let name = if transport == "direct" { "traces/iteration-001.csv" } else { "trace.csv" };
        let text = std::fs::read_to_string(r.join(name)).unwrap();
        let line = text.lines().nth(3).unwrap().to_string();
        std::fs::write(r.join(name), text.replacen(&line, &line.replacen('1', "2", 1), 1)).unwrap();
        let o = resume(&r);
        assert_eq!(o.status.code(), Some(2), "{transport}: {}", stderr(&o));
        assert!(stderr(&o).contains(name) && stderr(&o).contains("trial"), "{transport}: {}", stderr(&o));
        // Edited values of iterations.csv are not believed: the tables are rebuilt.
        let r = d.join(format!("iterations-{transport}"));
        copy_dir(&cut, &r);
        let text = std::fs::read_to_string(r.join("iterations.csv")).unwrap();
        let edited: String = text.lines().enumerate().map(|(i, l)| if i == 1 { l.replacen(',', ",9", 1) + "\n" } else { format!("{l}\n") }).collect();
        std::fs::write(r.join("iterations.csv"), edited).unwrap();
        // And a launcher that died wrote no per-iteration traces: they come back.
        let _ = std::fs::remove_dir_all(r.join("traces"));
        if transport == "direct" {
            copy_dir(&cut.join("traces"), &r.join("traces"));
        }
        let o = resume(&r);
        assert!(o.status.success(), "{transport}: {}", stderr(&o));
        assert_eq!(summary(&r)["trace_digest"], summary(&whole)["trace_digest"], "{transport}");
        assert_eq!(summary(&r)["iterations"], summary(&whole)["iterations"], "{transport}");
        for k in 0..4 {
            let name = format!("traces/iteration-{k:03}.csv");
            assert_eq!(std::fs::read(r.join(&name)).unwrap(), std::fs::read(whole.join(&name)).unwrap(), "{transport}: {name}");
        }
    }
}

#[test]
fn a_fleet_resumes_every_vehicle_and_an_external_run_waits_for_an_external_controller() {
    let d = common::fresh_dir("own", "fleet");
    let f = scenario(&d, "fleet", 10.0, 5000);
    let out = d.join("fleet");
    let session = format!("own-fleet-{}", std::process::id());
    let (fs, outs) = (f.display().to_string(), out.display().to_string());
    let mut l = spawn(&["run", "--quiet", "--transport", "iceoryx2", "--vehicles", "2", "--session", &session, &fs, "--out", &outs]);
    wait_for(&out.join("vehicles/v1/metrics.csv"), 2);
    assert!(Command::new("kill").args(["-INT", &l.id().to_string()]).status().unwrap().success());
    assert_eq!(l.wait().unwrap().code(), Some(130));
    // The resume flies both vehicles on (stopped in its turn: 5000 iterations are long).
    let before: Vec<usize> = (0..2).map(|k| lines(&out.join(format!("vehicles/v{k}/iterations.csv")))).collect();
    // Each vehicle's controller node writes a new metrics.csv as its trials go on.
    for k in 0..2 {
        let _ = std::fs::remove_file(out.join(format!("vehicles/v{k}/metrics.csv")));
    }
    let mut r = spawn(&["resume", "--quiet", "--session", &format!("{session}-again"), &outs]);
    for k in 0..2 {
        wait_for(&out.join(format!("vehicles/v{k}/metrics.csv")), 2);
    }
    assert!(Command::new("kill").args(["-INT", &r.id().to_string()]).status().unwrap().success());
    assert_eq!(r.wait().unwrap().code(), Some(130));
    let fleet: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("fleet.json")).unwrap()).unwrap();
    assert_eq!(fleet["vehicles"].as_array().unwrap().len(), 2, "{fleet}");
    for (k, b) in before.iter().enumerate() {
        let now = lines(&out.join(format!("vehicles/v{k}/iterations.csv")));
        assert!(now > *b, "vehicle {k} flew on: {b} -> {now} lines");
        assert_eq!(summary(&out.join(format!("vehicles/v{k}")))["verdict"], "interrupted");
    }
    assert!(!out.join("iterations.csv").exists(), "the fleet directory itself never became a run");

    // An external-controller run resumes by waiting for an external controller again.
    let out = d.join("external");
    let outs = out.display().to_string();
    let mut l = spawn(&["run", "--quiet", "--transport", "iceoryx2", "--controller", "external", "--session", &session, &fs, "--out", &outs]);
    std::thread::sleep(Duration::from_millis(1000));
    assert!(Command::new("kill").args(["-INT", &l.id().to_string()]).status().unwrap().success());
    assert_eq!(l.wait().unwrap().code(), Some(130));
    let r = spawn(&["resume", "--quiet", "--session", &session, &outs]);
    std::thread::sleep(Duration::from_millis(1500));
    assert!(Command::new("kill").args(["-INT", &r.id().to_string()]).status().unwrap().success());
    let o = r.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(130), "{}", stderr(&o));
    assert!(stderr(&o).contains("waits up to 300 s for a controller"), "{}", stderr(&o));
    assert_eq!(summary(&out)["controller"], "external");
    assert!(!out.join("learning.bin").exists(), "our controller never flew it");
}

#[test]
fn huge_files_are_streamed_or_refused_and_nothing_reads_them_whole() {
    let d = common::fresh_dir("own", "huge");
    let (whole, cut) = interrupted_run(&d, "iceoryx2");
    // A trace.csv whose rows of the kept trials are 2 GiB without a line end: refused by name,
    // at once, in constant memory.
    let r = d.join("sparse");
    copy_dir(&cut, &r);
    let header = std::fs::read_to_string(r.join("traces/iteration-000.csv")).unwrap().lines().next().unwrap().len() as u64 + 1;
    let f = std::fs::OpenOptions::new().write(true).open(r.join("trace.csv")).unwrap();
    f.set_len(header).unwrap();
    f.set_len(2 << 30).unwrap();
    let o = quadhil().args(["resume", "--quiet"]).arg(&r).output().unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("trace.csv") && stderr(&o).contains("a line of more than"), "{}", stderr(&o));
    // The cut trace grown to 2 GiB past its end: what follows the kept trials is either never
    // read (the interrupted trial's first row ends the kept part: resumed to the whole run's
    // digest) or refused like the above, depending on where the interruption fell; in bounded
    // memory either way.
    let r = d.join("sparse-tail");
    copy_dir(&cut, &r);
    std::fs::OpenOptions::new().write(true).open(r.join("trace.csv")).unwrap().set_len(2 << 30).unwrap();
    let (peak, status) = peak_rss(Command::new(assert_cmd::cargo::cargo_bin("quadhil")).args(["resume", "--quiet"]).arg(&r));
    eprintln!("huge files: resuming beside a 2 GiB trace peaked at {} MB, exit {:?}", peak / 1024, status.code());
    assert!(peak < 200 * 1024, "resuming beside a 2 GiB trace peaked at {} MB", peak / 1024);
    match status.code() {
        Some(0) => assert_eq!(summary(&r)["trace_digest"], summary(&whole)["trace_digest"]),
        Some(2) => assert!(!r.join("summary.json").exists() || summary(&r)["verdict"] == "interrupted"),
        other => panic!("resume beside a 2 GiB trace: exit {other:?}"),
    }
    // A trace of 10^7 rows plots in bounded memory (its rows are decimated as they are read).
    let run = d.join("long-trace");
    copy_dir(&cut, &run);
    let header = std::fs::read_to_string(run.join("traces/iteration-000.csv")).unwrap().lines().next().unwrap().to_string();
    {
        use std::io::Write;
        let mut w = std::io::BufWriter::new(std::fs::File::create(run.join("traces/iteration-001.csv")).unwrap());
        writeln!(w, "{header}").unwrap();
        let row = vec!["1"; header.split(',').count()].join(",");
        for _ in 0..10_000_000 {
            writeln!(w, "{row}").unwrap();
        }
    }
    let (peak, status) = peak_rss(Command::new(assert_cmd::cargo::cargo_bin("quadhil")).arg("plot").arg(&run));
    assert!(status.success(), "the plot failed");
    eprintln!("huge files: plotting a 10^7-row trace peaked at {} MB", peak / 1024);
    assert!(peak < 200 * 1024, "plotting a 10^7-row trace peaked at {} MB", peak / 1024);
}

/// Runs `c` and returns its peak resident memory [KiB] (via /proc while it runs: the highest
/// VmHWM seen) and how it ended.
fn peak_rss(c: &mut Command) -> (u64, std::process::ExitStatus) {
    let mut child = c.stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap();
    let status_file = format!("/proc/{}/status", child.id());
    let mut peak = 0;
    loop {
        if let Ok(text) = std::fs::read_to_string(&status_file) {
            if let Some(kib) = text.lines().find(|l| l.starts_with("VmHWM:")).and_then(|l| l.split_whitespace().nth(1)).and_then(|v| v.parse::<u64>().ok()) {
                peak = peak.max(kib);
            }
        }
        if let Some(status) = child.try_wait().unwrap() {
            return (peak, status);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn exit_2_means_nothing_was_written_and_a_node_that_cannot_start_leaves_a_summary() {
    let d = common::fresh_dir("own", "exit2");
    let f = scenario(&d, "short", 2.0, 2);
    let fs = f.display().to_string();
    let cases: Vec<(Vec<String>, PathBuf)> = vec![
        // A sweep whose later value is bad.
        (["sweep", &fs, "--set", "plant.mass=1.0,-5.0", "--out"].iter().map(|s| s.to_string()).collect(), d.join("sweep")),
        // A fleet whose last vehicle's port would pass 65535.
        (
            ["run", &fs, "--transport", "zenoh", "--zenoh-endpoint", "tcp/127.0.0.1:65534", "--vehicles", "3", "--out"].iter().map(|s| s.to_string()).collect(),
            d.join("fleet"),
        ),
        // Several files, the second bad.
        (["run", &fs, "/nonexistent/x.toml", "--out"].iter().map(|s| s.to_string()).collect(), d.join("files")),
        // lab-certs with an invalid router name, and too many vehicles.
        (["lab-certs", "--san", "999.1.1.1", "--out"].iter().map(|s| s.to_string()).collect(), d.join("lab")),
        (["lab-certs", "--san", "127.0.0.1", "--vehicles", "65", "--out"].iter().map(|s| s.to_string()).collect(), d.join("lab-65")),
        // A run through a lab that is not there.
        (["run", &fs, "--lab", "/nonexistent", "--out"].iter().map(|s| s.to_string()).collect(), d.join("no-lab")),
        // Free-run paced beyond what any link turns around.
        (
            ["run", &fs, "--transport", "iceoryx2", "--real-time", "1000", "--pacing", "free-run", "--out"].iter().map(|s| s.to_string()).collect(),
            d.join("free-run"),
        ),
    ];
    for (args, out) in cases {
        let o = quadhil().args(&args).arg(&out).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(!out.exists(), "{args:?} exited 2 but wrote {}", out.display());
    }
    // A plant node that cannot open its link (an address not of this host): the run fails with
    // a summary that says why.
    let out = d.join("no-link");
    let o = quadhil()
        .args(["run", "--quiet", "--transport", "zenoh", "--insecure", "--zenoh-endpoint", "tcp/192.0.2.1:7461", "--timeout-ms", "1000"])
        .arg(&f)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(!o.status.success());
    let s = summary(&out);
    assert_eq!(s["verdict"], "failed", "{s}");
    assert!(s["error"].as_str().is_some_and(|e| !e.is_empty()), "{s}");
}
