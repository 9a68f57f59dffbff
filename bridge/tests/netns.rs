//! Plant and controller on two emulated hosts: Linux network namespaces joined by a veth pair,
//! each with its own addresses, talking over zenoh (peer to peer, then through zenohd on host A).
//! Needs root and iproute2 (scripts/test installs iproute2; without them the test fails).
// Test helpers: a failed unwrap here is a failed test.
#![allow(clippy::unwrap_used, clippy::panic)]

mod common;
use common::*;
use std::process::{Command, Stdio};

use std::time::Duration;

fn node_args(c: &mut Command, scenario: &std::path::Path, session: &str, extra: &[&str]) {
    // Plain TCP between the emulated hosts is what this test is about: said to be meant.
    c.arg("--scenario").arg(scenario).args(["--transport", "zenoh", "--insecure", "--session", session]).args(extra);
}

#[test]
fn plant_and_controller_on_separate_hosts_over_zenoh() {
    require_netns();
    let d = dir("netns");
    let s = scenario(&d, "netns", 2.0, 2, 5000);
    let reference = reference_digest(&s);
    let hosts = Hosts::new();

    // Peer to peer: the plant listens on host A's address, the controller on host B connects.
    let endpoint = format!("tcp/{}:7461", hosts.addr(1));
    let digest_file = d.join("peer-digest.txt");
    let mut plant = hosts.on(&hosts.a, PLANT);
    node_args(&mut plant, &s, "netns-peer", &["--zenoh-endpoint", &endpoint, "--digest-file", &digest_file.display().to_string()]);
    let plant = plant.stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    let mut controller = hosts.on(&hosts.b, CONTROLLER);
    node_args(&mut controller, &s, "netns-peer", &["--zenoh-endpoint", &endpoint]);
    let c = run(controller, Duration::from_secs(120));
    let p = wait(plant, Duration::from_secs(120));
    assert!(c.status.success(), "{}", text(&c));
    assert!(p.status.success(), "{}", text(&p));
    assert_eq!(std::fs::read_to_string(&digest_file).unwrap().trim(), reference);

    // Client mode: zenohd on host A; the plant (host A) and the controller (host B) connect to it.
    let zenohd = zenohd();
    let router = format!("tcp/{}:7447", hosts.addr(1));
    let mut zenohd = Command::new("ip")
        .args(["netns", "exec", &hosts.a])
        .arg(&zenohd)
        .args(["-l", &router, "--no-multicast-scouting"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let digest_file = d.join("client-digest.txt");
    let client = ["--zenoh-mode", "client", "--zenoh-router", router.as_str()];
    let mut plant = hosts.on(&hosts.a, PLANT);
    node_args(&mut plant, &s, "netns-client", &[&client[..], &["--digest-file", &digest_file.display().to_string()]].concat());
    let plant = plant.stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    let mut controller = hosts.on(&hosts.b, CONTROLLER);
    node_args(&mut controller, &s, "netns-client", &client);
    let c = run(controller, Duration::from_secs(120));
    let p = wait(plant, Duration::from_secs(120));
    let _ = zenohd.kill();
    let _ = zenohd.wait();
    assert!(c.status.success(), "{}", text(&c));
    assert!(p.status.success(), "{}", text(&p));
    assert_eq!(std::fs::read_to_string(&digest_file).unwrap().trim(), reference);
}
