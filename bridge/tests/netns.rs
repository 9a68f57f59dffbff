//! Plant and controller on two emulated hosts: Linux network namespaces joined by a veth pair,
//! each with its own addresses, talking over zenoh (peer to peer, then through zenohd on host A).
//! Needs root and iproute2; CI sets QUADHIL_NETNS=1 to run it.
// Test helpers: a failed unwrap here is a failed test.
#![allow(clippy::unwrap_used, clippy::panic)]

mod common;
use common::*;
use std::process::{Command, Stdio};
use std::time::Duration;

/// Two namespaces "a" and "b" with 10.213.N.1 and 10.213.N.2; removed on drop.
struct Hosts {
    a: String,
    b: String,
    subnet: u32,
}

fn ip(args: &[&str]) {
    let s = Command::new("ip").args(args).status().unwrap();
    assert!(s.success(), "ip {}", args.join(" "));
}

impl Hosts {
    fn new() -> Hosts {
        let subnet = 100 + std::process::id() % 100;
        let h = Hosts { a: format!("qh-a-{}", std::process::id()), b: format!("qh-b-{}", std::process::id()), subnet };
        let (va, vb) = (format!("qha{}", std::process::id() % 10000), format!("qhb{}", std::process::id() % 10000));
        ip(&["netns", "add", &h.a]);
        ip(&["netns", "add", &h.b]);
        ip(&["link", "add", &va, "netns", &h.a, "type", "veth", "peer", "name", &vb, "netns", &h.b]);
        for (ns, dev, host) in [(&h.a, &va, 1), (&h.b, &vb, 2)] {
            ip(&["-n", ns, "addr", "add", &format!("10.213.{subnet}.{host}/24"), "dev", dev]);
            ip(&["-n", ns, "link", "set", dev, "up"]);
            ip(&["-n", ns, "link", "set", "lo", "up"]);
        }
        h
    }

    fn addr(&self, host: u32) -> String {
        format!("10.213.{}.{host}", self.subnet)
    }

    fn on(&self, ns: &str, exe: &str) -> Command {
        let mut c = Command::new("ip");
        c.args(["netns", "exec", ns, exe]);
        c
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        let _ = Command::new("ip").args(["netns", "del", &self.a]).status();
        let _ = Command::new("ip").args(["netns", "del", &self.b]).status();
    }
}

fn node_args(c: &mut Command, scenario: &std::path::Path, session: &str, extra: &[&str]) {
    c.arg("--scenario").arg(scenario).args(["--transport", "zenoh", "--session", session]).args(extra);
}

#[test]
fn plant_and_controller_on_separate_hosts_over_zenoh() {
    if std::env::var_os("QUADHIL_NETNS").is_none() {
        eprintln!("skipped: set QUADHIL_NETNS=1 to run (needs root and iproute2)");
        return;
    }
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
    let Some(zenohd) = std::env::var_os("PATH").and_then(|p| std::env::split_paths(&p).map(|d| d.join("zenohd")).find(|p| p.is_file())) else {
        panic!("QUADHIL_NETNS is set but zenohd is not on PATH");
    };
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
