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
