//! `quadhil run --vehicles N`: a fleet through one zenoh router and peer to peer. Every vehicle
//! completes, its seeds are its own (the digests differ), and each vehicle's digest is the one of
//! its own scenario.toml run alone in one thread.
// Test helpers: a failed unwrap here is a failed test.
#![allow(clippy::unwrap_used, clippy::panic)]

use std::path::{Path, PathBuf};

mod common;
use common::{quadhil, root};

fn dir(name: &str) -> PathBuf {
    common::fresh_dir("fleet", name)
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// The noisy-sensor scenario cut to 2 trials of 1 s: the seeds shape every sample.
fn scenario(d: &Path) -> PathBuf {
    let text = std::fs::read_to_string(root().join("scenarios/noisy-sensor.toml")).unwrap();
    let text = text.replace("duration = 45.0", "duration = 1.0").replace("iterations = 30", "iterations = 2");
    let p = d.join("fleet.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn json(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

fn check_fleet(d: &Path, out: &Path, n: usize) {
    let fleet = json(&out.join("fleet.json"));
    assert_eq!(fleet["complete"], true, "{fleet}");
    let vehicles = fleet["vehicles"].as_array().unwrap();
    assert_eq!(vehicles.len(), n);
    let mut digests = vec![];
    for v in vehicles {
        let k = v["vehicle"].as_u64().unwrap();
        let digest = v["trace_digest"].as_str().unwrap().to_string();
        // Vehicles share a router, never messages: no foreign message reached either node.
        let own = json(&out.join(format!("vehicles/v{k}/summary.json")));
        for side in ["plant", "controller"] {
            assert_eq!(own["link"][side]["foreign"], 0, "vehicle {k}'s {side} saw another's messages: {}", own["link"]);
        }
        // The same vehicle alone, in one thread.
        let alone = d.join(format!("alone-{k}"));
        quadhil().args(["run", "-q", "--transport", "direct", "--out"]).arg(&alone).arg(out.join(format!("vehicles/v{k}/scenario.toml"))).assert().success();
        assert_eq!(json(&alone.join("summary.json"))["trace_digest"].as_str().unwrap(), digest, "vehicle {k}");
        digests.push(digest);
    }
    digests.sort();
    digests.dedup();
    assert_eq!(digests.len(), n, "two vehicles flew the same seeds");
    assert!(fleet["vehicle_steps"].as_u64().unwrap() == n as u64 * 2 * 1000);
}

#[test]
fn a_fleet_through_one_router() {
    let zenohd = std::env::var_os("PATH").and_then(|p| std::env::split_paths(&p).map(|d| d.join("zenohd")).find(|p| p.is_file()));
    let zenohd = zenohd.unwrap_or_else(|| panic!("zenohd is not on PATH: scripts/test installs it (cargo install zenohd --version 1.10.2 --locked)"));
    let d = dir("router");
    let s = scenario(&d);
    let port = free_port();
    let router = format!("tcp/127.0.0.1:{port}");
    let mut r = std::process::Command::new(zenohd)
        .args(["-l", &router, "--no-multicast-scouting"])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let out = d.join("run");
    let o = quadhil()
        .args(["run", "-q", "--transport", "zenoh", "--zenoh-mode", "client", "--zenoh-router", &router, "--vehicles", "3", "--out"])
        .arg(&out)
        .arg(&s)
        .output()
        .unwrap();
    let _ = r.kill();
    let _ = r.wait();
    assert!(o.status.success(), "{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    check_fleet(&d, &out, 3);
}

#[test]
fn a_fleet_peer_to_peer() {
    let d = dir("peer");
    let s = scenario(&d);
    let port = free_port();
    let out = d.join("run");
    let o = quadhil()
        .args(["run", "-q", "--transport", "zenoh", "--zenoh-endpoint", &format!("tcp/127.0.0.1:{port}"), "--vehicles", "2", "--out"])
        .arg(&out)
        .arg(&s)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    check_fleet(&d, &out, 2);
}

#[test]
fn a_fleet_needs_plant_nodes() {
    let d = dir("direct");
    let s = scenario(&d);
    let o = quadhil().args(["run", "-q", "--vehicles", "2", "--out"]).arg(d.join("run")).arg(&s).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--transport zenoh"));
}

/// A child process that ends with the test, however the test ends.
struct Reaped(std::process::Child);

impl Drop for Reaped {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// `quadhil lab-certs` and `quadhil run --lab`: a fleet and a watched run through the lab's
/// QUIC router, each node with its vehicle's own identity (the router's access control admits
/// nothing else: a wrong identity would leave its vehicle silent), no hand wiring.
#[test]
fn a_fleet_and_a_watched_run_through_a_secure_lab() {
    let zenohd = std::env::var_os("PATH").and_then(|p| std::env::split_paths(&p).map(|d| d.join("zenohd")).find(|p| p.is_file()));
    assert!(zenohd.is_some(), "zenohd is not on PATH: scripts/test installs it (cargo install zenohd --version 1.10.2 --locked)");
    let d = dir("lab");
    let s = scenario(&d);
    let lab = d.join("lab");
    let port = free_port();
    let made = quadhil().args(["lab-certs", "--vehicles", "3", "--san", "127.0.0.1", "--port", &port.to_string(), "--out"]).arg(&lab).output().unwrap();
    assert!(made.status.success(), "{}", String::from_utf8_lossy(&made.stderr));
    assert!(String::from_utf8_lossy(&made.stderr).contains("CA key"), "no warning about the CA key");
    let _router =
        Reaped(std::process::Command::new(lab.join("router/start")).stdout(std::process::Stdio::null()).stderr(std::process::Stdio::null()).spawn().unwrap());
    std::thread::sleep(std::time::Duration::from_millis(800));

    let out = d.join("fleet");
    let o = quadhil().args(["run", "-q", "--lab"]).arg(&lab).args(["--vehicles", "3", "--out"]).arg(&out).arg(&s).output().unwrap();
    assert!(o.status.success(), "{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    check_fleet(&d, &out, 3);
    let v0 = json(&out.join("vehicles/v0/summary.json"));
    assert_eq!(v0["warnings"].as_array().map_or(0, Vec::len), 0, "a QUIC lab run warned: {}", v0["warnings"]);

    // One run, paced, watched by the lab's read-only identity on the session's vehicle 0.
    let session = format!("watched-{}", std::process::id());
    let mut run = std::process::Command::new(assert_cmd::cargo::cargo_bin("quadhil"));
    run.current_dir(root())
        .args(["run", "-q", "--lab"])
        .arg(&lab)
        .args(["--session", &session, "--real-time", "1.0", "--iterations", "4", "--out"])
        .arg(d.join("one"))
        .arg(&s);
    let _run = Reaped(run.stdout(std::process::Stdio::null()).spawn().unwrap());
    let watch = quadhil().args(["watch", &format!("{session}/v0"), "--silence", "30", "--bundle"]).arg(lab.join("watcher")).output().unwrap();
    let said = String::from_utf8_lossy(&watch.stdout);
    assert!(watch.status.success() && said.contains("the run is done"), "{said}{}", String::from_utf8_lossy(&watch.stderr));
    // The watched run went on to the end and has its digest.
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
    while !d.join("one/summary.json").is_file() && std::time::Instant::now() < deadline {
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    assert!(json(&d.join("one/summary.json"))["trace_digest"].is_string());
}
