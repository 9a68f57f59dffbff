//! A secure lab (deploy/*.json5 filled by `quadhil lab-certs`): zenohd with TLS and client
//! certificates, user/password authentication and access control; plant and controller with
//! their own identities. Attacks are made by this test binary re-run as a separate process
//! (`attacker`, below) with the zenoh library:
//! (a) a client without credentials (plain TCP; TLS without a certificate; a certificate with the
//!     wrong password) cannot connect;
//! (b) an authenticated read-only watcher receives telemetry, but its forged and garbage puts on
//!     the command and state keys never reach the nodes (foreign count 0 on both);
//! (c) in plain peer mode, where nothing stops them, a stranger's forged and garbage messages
//!     reach the plant and are dropped and counted, and the digest is the clean run's;
//! (d) over TLS the digest is the plain run's, through the router and peer to peer (mutual TLS,
//!     where a client without a certificate is refused too).
//! Every run asserts the digest and the counts. On one host with the real zenohd (required);
//! across two network namespaces (root), as netns.rs.
// Test helpers: a failed unwrap here is a failed test.
#![allow(clippy::unwrap_used, clippy::panic)]

mod common;

use common::*;
use quadhil_bridge::protocol::{Message, Role, RunTerms};
use quadrotor::outputs::PlantOutputs;
use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};
use zenoh::Wait;

/// Where a process runs: this host, or a network namespace.
#[derive(Clone, Copy)]
enum At<'h> {
    Here,
    Ns(&'h Hosts, bool),
}

impl At<'_> {
    fn cmd(&self, exe: &Path) -> Command {
        match self {
            At::Here => Command::new(exe),
            At::Ns(h, a) => {
                let mut c = Command::new("ip");
                c.args(["netns", "exec", if *a { &h.a } else { &h.b }]).arg(exe);
                c
            }
        }
    }
}

/// The attacker: this test binary's ignored `attacker` test in another process.
fn attack(at: At, endpoint: &str, config: Option<&Path>, session: &str, seconds: f64) -> Child {
    let mut c = at.cmd(&std::env::current_exe().unwrap());
    c.args(["attacker", "--ignored", "--exact", "--nocapture", "--test-threads", "1"]);
    c.env("QH_ATTACK_ENDPOINT", endpoint).env("QH_ATTACK_SESSION", session).env("QH_ATTACK_SECONDS", seconds.to_string());
    if let Some(p) = config {
        c.env("QH_ATTACK_CONFIG", p);
    }
    c.stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap()
}

/// "key N" from the attacker's report.
fn count(text: &str, key: &str) -> Option<u64> {
    text.split_whitespace().skip_while(|w| *w != key).nth(1)?.parse().ok()
}

/// The foreign messages a node reports ("... M foreign messages dropped").
fn foreign(text: &str, node: &str) -> u64 {
    let line = text.lines().find(|l| l.starts_with(&format!("{node}: "))).unwrap_or_else(|| panic!("no {node} report in\n{text}"));
    let words: Vec<&str> = line.split_whitespace().collect();
    let i = words.iter().position(|w| *w == "foreign").unwrap();
    words[i - 1].parse().unwrap()
}

struct Run {
    digest: String,
    plant: Output,
    controller: Output,
}

/// Plant and controller of `scenario` in client mode through `router` (or peer to peer when
/// `router` is None: the plant listens on `peer`), with their zenoh configs.
fn fly(s: &Path, d: &Path, at: (At, At), link: (&str, &str), configs: (Option<&Path>, Option<&Path>), session: &str) -> Run {
    let digest_file = d.join(format!("{session}.digest"));
    let args = |c: &mut Command, config: Option<&Path>| {
        // Case (c) flies plain TCP between hosts on purpose: said to be meant.
        c.arg("--scenario").arg(s).args(["--transport", "zenoh", "--insecure", "--session", session]);
        match link {
            ("client", router) => c.args(["--zenoh-mode", "client", "--zenoh-router", router]),
            (_, endpoint) => c.args(["--zenoh-mode", "peer", "--zenoh-endpoint", endpoint]),
        };
        if let Some(p) = config {
            c.arg("--zenoh-config").arg(p);
        }
    };
    let mut plant = at.0.cmd(Path::new(PLANT));
    args(&mut plant, configs.0);
    // Paced, so that the run is under way for the attacker's whole window.
    plant.arg("--digest-file").arg(&digest_file).args(["--real-time", "1.0"]);
    let plant = plant.stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    let mut controller = at.1.cmd(Path::new(CONTROLLER));
    args(&mut controller, configs.1);
    let controller = run(controller, Duration::from_secs(120));
    let plant = wait(plant, Duration::from_secs(120));
    assert!(plant.status.success() && controller.status.success(), "{}\n{}", text(&plant), text(&controller));
    Run { digest: std::fs::read_to_string(&digest_file).unwrap().trim().to_string(), plant, controller }
}

fn router(at: At, zenohd: &Path, config: &Path, listen: &str) -> Child {
    at.cmd(zenohd).arg("-c").arg(config).args(["-l", listen]).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap()
}

fn kill(mut c: Child) {
    let _ = c.kill();
    let _ = c.wait();
}

/// The whole lab: (a), (b), (d) through the TLS router; (c) peer to peer in plain TCP.
fn lab(hosts: Option<&Hosts>, tag: &str) {
    let zenohd = zenohd();
    let d = dir(tag);
    let s = scenario(&d, tag, 2.0, 2, 5000);
    let reference = reference_digest(&s);
    let (router_at, plant_at, far) = match hosts {
        Some(h) => (At::Ns(h, true), At::Ns(h, true), At::Ns(h, false)),
        None => (At::Here, At::Here, At::Here),
    };
    let addr = hosts.map_or("127.0.0.1".to_string(), |h| h.addr(1));
    let lab = d.join("lab");
    quadhil_bridge::lab::make(&lab, std::slice::from_ref(&addr), &root().join("deploy")).unwrap();
    let port = if hosts.is_some() { 7447 } else { free_port() };
    let tls = format!("tls/{addr}:{port}");
    let r = router(router_at, &zenohd, &lab.join("zenohd.json5"), &tls);
    std::thread::sleep(Duration::from_millis(500));

    // (a) Without credentials nobody gets in.
    let wrong = d.join("wrong-password.json5");
    let watcher = std::fs::read_to_string(lab.join("watcher.json5")).unwrap();
    let pw = std::fs::read_to_string(lab.join("users.txt")).unwrap().lines().find_map(|l| l.strip_prefix("watcher:").map(str::to_string)).unwrap();
    std::fs::write(&wrong, watcher.replace(&pw, "not-the-password")).unwrap();
    let ca_only = d.join("ca-only.json5");
    std::fs::write(&ca_only, format!("{{ transport: {{ link: {{ tls: {{ root_ca_certificate: \"{}\" }} }} }} }}", lab.join("ca.pem").display())).unwrap();
    let plain = format!("tcp/{addr}:{port}");
    for (endpoint, config, what) in
        [(&plain, None, "plain TCP"), (&tls, Some(ca_only.as_path()), "TLS without a certificate"), (&tls, Some(wrong.as_path()), "the wrong password")]
    {
        let o = wait(attack(far, endpoint, config, "none", 0.5), Duration::from_secs(60));
        let t = text(&o);
        assert!(t.contains("open failed"), "{what}: a client got in\n{t}");
    }

    // (b) + (d): a read-only watcher attacks while a run is under way over TLS.
    let secure_session = session("secure");
    let attacker = attack(far, &tls, Some(&lab.join("watcher.json5")), &secure_session, 12.0);
    std::thread::sleep(Duration::from_millis(800));
    let secure = fly(&s, &d, (plant_at, far), ("client", &tls), (Some(&lab.join("plant.json5")), Some(&lab.join("controller.json5"))), &secure_session);
    let a = wait(attacker, Duration::from_secs(60));
    kill(r);
    let at = text(&a);
    assert!(count(&at, "puts").unwrap() > 100, "{at}");
    assert!(count(&at, "telemetry").unwrap() > 50, "the watcher saw no telemetry\n{at}");
    assert_eq!(secure.digest, reference, "TLS changed the trace");
    assert_eq!(foreign(&text(&secure.plant), "plant"), 0, "the watcher's puts reached the plant\n{}", text(&secure.plant));
    assert_eq!(foreign(&text(&secure.controller), "controller"), 0, "the watcher's puts reached the controller");

    // (c) Plain peer to peer: nothing stops a stranger; the protocol drops and counts.
    let peer = format!("tcp/{addr}:{}", if hosts.is_some() { 7461 } else { free_port() });
    let session = session("stranger");
    let attacker = attack(far, &peer, None, &session, 12.0);
    let open = fly(&s, &d, (plant_at, far), ("peer", &peer), (None, None), &session);
    let a = wait(attacker, Duration::from_secs(60));
    assert_eq!(open.digest, reference, "strangers changed the trace");
    let dropped = foreign(&text(&open.plant), "plant") + foreign(&text(&open.controller), "controller");
    assert!(dropped > 0, "the stranger's messages never arrived: the test proves nothing\n{}\n{}", text(&open.plant), text(&a));
    eprintln!("{tag}: stranger's messages dropped and counted: {dropped}; attacker: {}", text(&a).lines().find(|l| l.contains("puts")).unwrap_or(""));

    // Peer to peer over mutual TLS: the plant listens with its certificate and asks for the
    // controller's; the digest is the plain one, and a client without a certificate is refused.
    let peer_tls = format!("tls/{addr}:{}", if hosts.is_some() { 7462 } else { free_port() });
    let session = common::session("peer-tls");
    let plant_cfg = lab.join("plant.json5");
    let mut plant = plant_at.cmd(Path::new(PLANT));
    plant.arg("--scenario").arg(&s).args(["--transport", "zenoh", "--session", &session, "--zenoh-mode", "peer", "--zenoh-endpoint", &peer_tls]);
    plant.arg("--zenoh-config").arg(&plant_cfg).arg("--digest-file").arg(d.join("peer-tls.digest"));
    let plant = plant.stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    std::thread::sleep(Duration::from_millis(500));
    let o = wait(attack(far, &peer_tls, Some(&ca_only), "none", 0.5), Duration::from_secs(60));
    assert!(text(&o).contains("open failed"), "a client without a certificate reached the plant\n{}", text(&o));
    let mut controller = far.cmd(Path::new(CONTROLLER));
    controller.arg("--scenario").arg(&s).args(["--transport", "zenoh", "--session", &session, "--zenoh-mode", "peer", "--zenoh-endpoint", &peer_tls]);
    controller.arg("--zenoh-config").arg(lab.join("controller.json5"));
    let c = run(controller, Duration::from_secs(120));
    let p = wait(plant, Duration::from_secs(120));
    assert!(p.status.success() && c.status.success(), "{}\n{}", text(&p), text(&c));
    assert_eq!(std::fs::read_to_string(d.join("peer-tls.digest")).unwrap().trim(), reference, "mutual TLS peer to peer changed the trace");
}

#[test]
fn a_secure_lab_on_one_host() {
    lab(None, "secure-local");
}

#[test]
fn a_secure_lab_across_two_hosts() {
    require_netns();
    let hosts = Hosts::new();
    lab(Some(&hosts), "secure-netns");
}

/// Not a test on its own: the attacking process the tests above start. Connects (client mode)
/// to QH_ATTACK_ENDPOINT with QH_ATTACK_CONFIG, subscribes to the session's telemetry and for
/// QH_ATTACK_SECONDS puts garbage, forged Commands, States and Hellos on its command and state
/// keys; reports "open failed: ..." or "puts N telemetry M".
#[test]
#[ignore]
fn attacker() {
    let Ok(endpoint) = std::env::var("QH_ATTACK_ENDPOINT") else { return };
    let session = std::env::var("QH_ATTACK_SESSION").unwrap();
    let seconds: f64 = std::env::var("QH_ATTACK_SECONDS").unwrap().parse().unwrap();
    let mut c = match std::env::var("QH_ATTACK_CONFIG") {
        Ok(p) => zenoh::Config::from_file(p).unwrap(),
        Err(_) => zenoh::Config::default(),
    };
    c.insert_json5("mode", r#""client""#).unwrap();
    c.insert_json5("connect/endpoints", &format!(r#"["{endpoint}"]"#)).unwrap();
    c.insert_json5("scouting/multicast/enabled", "false").unwrap();
    c.insert_json5("connect/timeout_ms", "3000").unwrap();
    let z = match zenoh::open(c).wait() {
        Ok(z) => z,
        Err(e) => {
            println!("open failed: {e}");
            return;
        }
    };
    let heard = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
    let h = heard.clone();
    let _sub = z
        .declare_subscriber(format!("quadhil/{session}/telemetry"))
        .callback(move |_| {
            h.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        })
        .wait()
        .unwrap();
    let (command, state) = (format!("quadhil/{session}/command"), format!("quadhil/{session}/state"));
    let forged = |k: u64| -> Vec<Vec<u8>> {
        let nonce = 0x0bad_0000 + k;
        vec![
            vec![0x51, 0x48, 0x03, 0x04, 0xff, 0x00, 0x13, 0x37, 0x00, 0x01],
            Message::Command { trial: 0, step: k, rotor_speed: [200.0; 4] }.encode(nonce),
            Message::Command { trial: 0, step: k + 1, rotor_speed: [0.0; 4] }.encode(nonce),
            Message::Hello { role: Role::Controller, terms: RunTerms::default(), nonce }.encode(nonce),
            Message::State { trial: 0, step: k, time_ns: k * 1_000_000, outputs: PlantOutputs::default(), measured: PlantOutputs::default() }.encode(nonce),
            Message::Hello { role: Role::Plant, terms: RunTerms::default(), nonce }.encode(nonce),
        ]
    };
    let end = Instant::now() + Duration::from_secs_f64(seconds);
    let mut puts = 0u64;
    let mut k = 0u64;
    while Instant::now() < end {
        for (i, m) in forged(k).into_iter().enumerate() {
            let key = if i < 4 { &command } else { &state };
            if z.put(key, m).wait().is_ok() {
                puts += 1;
            }
        }
        k += 1;
        std::thread::sleep(Duration::from_millis(5));
    }
    println!("puts {puts} telemetry {}", heard.load(std::sync::atomic::Ordering::Relaxed));
}
