//! A secure lab as `quadhil lab-certs` makes it and README's recipe deploys it: one bundle per
//! host, each copied to a path of its own; zenohd started from its bundle (QUIC with client
//! certificates, passwords and access control per vehicle and role); the nodes with
//! `--bundle`. Attacks are made by this test binary re-run as a separate process (`attacker`,
//! below) with the zenoh library:
//! (a) no certificate, the wrong password, plain TCP: no connection; a rogue router holding a
//!     lab identity that is not the router's (the watcher's) is refused by the nodes;
//! (b) the read-only watcher receives telemetry, and its forged puts reach neither node;
//! (c) an insider holding the vehicle's own controller identity races the controller with
//!     Commands under the run key: the run ends `tampered` (exit 8), never exit 0 with a
//!     changed digest;
//! (c') its messages larger than any of ours stop at the router (none reaches the plant);
//! (d) the same insider floods garbage, foreign Commands and 10 MB payloads through the router:
//!     the nodes survive, drop and count, and the digest is the clean run's;
//! (e) in plain peer mode, where nothing stops them, a stranger's messages reach the plant and
//!     are dropped and counted, and the digest is the clean run's;
//! (f) a fleet of 3 vehicles through the router: controller-v1's identity commanding v0 and v2
//!     is refused by the router (0 foreign on their plants) while its puts on its own vehicle
//!     do arrive; every digest is the clean one.
//! On one host and across two network namespaces (root), as netns.rs; `soak` (ignored) is the
//! long version of (d) that docs/SECURITY.md's figures come from.
// Test helpers: a failed unwrap here is a failed test.
#![allow(clippy::unwrap_used, clippy::panic)]

mod common;

use common::*;
use quadhil_bridge::lab::{LabSpec, DEFAULT_DAYS};
use quadhil_bridge::protocol::{Message, Role, RunTerms};
use quadrotor::outputs::PlantOutputs;
use std::path::{Path, PathBuf};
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

/// What the attacker does (QH_ATTACK_MODE).
#[derive(Clone, Copy)]
enum Mode {
    /// Forged Commands, States and Hellos under made-up nonces, and garbage, on the session's
    /// command and state keys, 5 ms apart.
    Forge,
    /// Commands under the run key (read off the States it receives) for the step the
    /// controller is about to command.
    Race,
    /// As fast as it can: garbage, foreign Commands, and a 10 MB payload every 200 ms.
    Flood,
    /// 2 KB frames on the command key, 5 ms apart: more than any message of ours.
    Oversize,
    /// Learns the fleet's session from its own vehicle's States (QH_ATTACK_OWN), then forges
    /// Commands and States for the other vehicles, and Commands for its own.
    Cross,
}

impl Mode {
    fn name(self) -> &'static str {
        match self {
            Mode::Forge => "forge",
            Mode::Race => "race",
            Mode::Flood => "flood",
            Mode::Oversize => "oversize",
            Mode::Cross => "cross",
        }
    }
}

/// The attacker: this test binary's ignored `attacker` test in another process.
fn attack(at: At, endpoint: &str, config: Option<&Path>, session: &str, mode: Mode, seconds: f64) -> Child {
    let mut c = at.cmd(&std::env::current_exe().unwrap());
    c.args(["attacker", "--ignored", "--exact", "--nocapture", "--test-threads", "1"]);
    c.env("QH_ATTACK_ENDPOINT", endpoint).env("QH_ATTACK_SESSION", session).env("QH_ATTACK_SECONDS", seconds.to_string());
    c.env("QH_ATTACK_MODE", mode.name());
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
    let line = text.lines().find(|l| l.starts_with(&format!("{node}: ")) && l.contains("foreign")).unwrap_or_else(|| panic!("no {node} report in\n{text}"));
    let words: Vec<&str> = line.split_whitespace().collect();
    let i = words.iter().position(|w| *w == "foreign").unwrap();
    words[i - 1].parse().unwrap()
}

/// A copy of `from` at `to` (a bundle carried to another host, at another path).
fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
    }
}

/// A lab of `vehicles` for the router at `addr:port`, and each bundle copied to
/// DIR/hosts/<identity>/bundle (as if carried to its own host).
fn make_lab(d: &Path, addr: &str, port: u16, vehicles: u32) -> PathBuf {
    let lab = d.join("lab");
    quadhil_bridge::lab::make(&lab, &LabSpec::new(vehicles, &[addr.to_string()], DEFAULT_DAYS, port).unwrap()).unwrap();
    for e in std::fs::read_dir(&lab).unwrap() {
        let e = e.unwrap();
        if e.path().is_dir() && e.file_name() != "ca" {
            copy_dir(&e.path(), &d.join("hosts").join(e.file_name()).join("bundle"));
        }
    }
    // The lab folder itself is not used from here on: only the copies.
    std::fs::rename(&lab, d.join("lab-made")).unwrap();
    d.join("hosts")
}

fn bundle(hosts: &Path, identity: &str) -> PathBuf {
    hosts.join(identity).join("bundle")
}

/// A router that ends with the test, however the test ends (a failed assertion too).
struct Router(Option<Child>);

impl Drop for Router {
    fn drop(&mut self) {
        if let Some(mut c) = self.0.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// zenohd started from the router's bundle with its own script, as README says.
fn router(at: At, hosts: &Path) -> Router {
    let c = at.cmd(&bundle(hosts, "router").join("start")).stdout(Stdio::null()).stderr(Stdio::piped()).spawn().unwrap();
    // QUIC is UDP: nothing to connect to in advance; zenohd opens in well under a second.
    std::thread::sleep(Duration::from_millis(800));
    Router(Some(c))
}

/// The router's config listening on `link` (quic or tls) instead of quic, with or without its
/// size filter.
fn router_config(lab: &Path, link: &str, filter: bool) {
    let config = bundle(lab, "router").join("zenohd.json5");
    let mut text = std::fs::read_to_string(&config).unwrap();
    text = text.replace("quic/0.0.0.0", &format!("{link}/0.0.0.0"));
    if !filter {
        let start = text.find("low_pass_filter: [").unwrap();
        let end = start + text[start..].find("  ],\n").unwrap() + 5;
        text.replace_range(start..end, "");
        assert!(!text.contains("low_pass_filter"));
    }
    std::fs::write(&config, text).unwrap();
}

/// The lab's router config run by zenoh-router (the library build) on this host.
fn library_router(lab: &Path, seconds: f64) -> Router {
    let config = bundle(lab, "router").join("zenohd.json5");
    let lifetime = format!("{}", (8.0 * seconds) as u64 + 600);
    let c =
        Command::new(node(ROUTER)).arg("--config").arg(&config).args(["--lifetime-s", &lifetime]).stdout(Stdio::null()).stderr(Stdio::piped()).spawn().unwrap();
    std::thread::sleep(Duration::from_millis(800));
    Router(Some(c))
}

/// Stops the router; what it said on stderr.
fn kill(mut r: Router) -> String {
    let Some(mut c) = r.0.take() else { return String::new() };
    let _ = c.kill();
    let o = c.wait_with_output().unwrap();
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A node binary; the soak runs copies (QH_SOAK_BIN) so that builds meanwhile do not touch it.
fn node(exe: &str) -> PathBuf {
    match std::env::var_os("QH_SOAK_BIN") {
        Some(dir) => Path::new(&dir).join(Path::new(exe).file_name().unwrap()),
        None => PathBuf::from(exe),
    }
}

struct Flight {
    digest: Option<String>,
    plant: Output,
    controller: Output,
}

/// Plant and controller of `scenario` through the lab's router with their bundles, the plant
/// paced in real time (so that a run is under way for an attacker's whole window).
fn fly_lab(s: &Path, d: &Path, at: (At, At), hosts: &Path, session: &str, vehicle: u32, extra: &[&str]) -> Flight {
    fly_lab_within(s, d, at, hosts, session, vehicle, extra, Duration::from_secs(900))
}

/// As [`fly_lab`], waiting at most `limit` for the nodes.
#[allow(clippy::too_many_arguments)]
fn fly_lab_within(s: &Path, d: &Path, at: (At, At), hosts: &Path, session: &str, vehicle: u32, extra: &[&str], limit: Duration) -> Flight {
    let digest_file = d.join(format!("{}.digest", session.replace('/', "-")));
    let mut plant = at.0.cmd(&node(PLANT));
    plant.arg("--scenario").arg(s).args(["--session", session]).arg("--bundle").arg(bundle(hosts, &format!("plant-v{vehicle}")));
    plant.arg("--digest-file").arg(&digest_file).args(["--real-time", "1.0"]).args(extra);
    let plant = plant.stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    let mut controller = at.1.cmd(&node(CONTROLLER));
    controller.arg("--scenario").arg(s).args(["--session", session]).arg("--bundle").arg(bundle(hosts, &format!("controller-v{vehicle}"))).args(extra);
    let controller = controller.stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    let (controller, plant) = (wait(controller, limit), wait(plant, limit));
    Flight { digest: std::fs::read_to_string(&digest_file).ok().map(|t| t.trim().to_string()), plant, controller }
}

fn ok(f: &Flight) -> String {
    assert!(f.plant.status.success() && f.controller.status.success(), "{}\n{}", text(&f.plant), text(&f.controller));
    f.digest.clone().unwrap()
}

/// The whole lab: (a) to (e).
fn lab(hosts: Option<&Hosts>, tag: &str) {
    let d = dir(tag);
    let s = scenario(&d, tag, 2.0, 2, 5000);
    let reference = reference_digest(&s);
    let (router_at, plant_at, far) = match hosts {
        Some(h) => (At::Ns(h, true), At::Ns(h, true), At::Ns(h, false)),
        None => (At::Here, At::Here, At::Here),
    };
    let addr = hosts.map_or("127.0.0.1".to_string(), |h| h.addr(1));
    let port = if hosts.is_some() { 7447 } else { free_port() };
    let lab = make_lab(&d, &addr, port, 1);
    let quic = format!("quic/{addr}:{port}");
    let r = router(router_at, &lab);

    // (a) Without credentials nobody gets in.
    let watcher = bundle(&lab, "watcher").join("zenoh.json5");
    let wrong = bundle(&lab, "watcher").join("wrong-password.json5");
    let text_of = std::fs::read_to_string(&watcher).unwrap();
    let pw = text_of.split("password: \"").nth(1).unwrap().split('"').next().unwrap().to_string();
    std::fs::write(&wrong, text_of.replace(&pw, "not-the-password")).unwrap();
    let ca_only = bundle(&lab, "watcher").join("ca-only.json5");
    std::fs::write(&ca_only, r#"{ transport: { link: { tls: { root_ca_certificate: "ca.pem" } } } }"#).unwrap();
    let plain = format!("tcp/{addr}:{port}");
    for (endpoint, config, what) in
        [(&plain, None, "plain TCP"), (&quic, Some(ca_only.as_path()), "QUIC without a certificate"), (&quic, Some(wrong.as_path()), "the wrong password")]
    {
        let o = wait(attack(far, endpoint, config, "none", Mode::Forge, 0.5), Duration::from_secs(60));
        let t = text(&o);
        assert!(t.contains("open failed"), "{what}: a client got in\n{t}");
    }
    // A rogue router with a lab identity that is not the router's: its certificate is for
    // clients only and names no address; no node takes it for the router.
    let rogue_dir = d.join("hosts/rogue");
    copy_dir(&bundle(&lab, "watcher"), &rogue_dir);
    let rogue_port = if hosts.is_some() { 7448 } else { free_port() };
    std::fs::write(
        rogue_dir.join("zenohd.json5"),
        format!(
            r#"{{ mode: "router", listen: {{ endpoints: ["quic/0.0.0.0:{rogue_port}"] }}, scouting: {{ multicast: {{ enabled: false }}, gossip: {{ enabled: false }} }},
               transport: {{ link: {{ tls: {{ root_ca_certificate: "ca.pem", listen_private_key: "identity.key", listen_certificate: "identity.pem" }} }} }} }}"#
        ),
    )
    .unwrap();
    let mut rogue = router_at.cmd(&zenohd());
    let rogue = Router(Some(rogue.current_dir(&rogue_dir).args(["-c", "zenohd.json5"]).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap()));
    std::thread::sleep(Duration::from_millis(800));
    let rogue_router = format!("quic/{addr}:{rogue_port}");
    let mut plant = far.cmd(Path::new(PLANT));
    plant.arg("--scenario").arg(&s).args(["--session", "rogue", "--zenoh-router", &rogue_router, "--timeout-ms", "3000"]);
    plant.arg("--bundle").arg(bundle(&lab, "plant-v0"));
    let o = run(plant, Duration::from_secs(60));
    kill(rogue);
    assert!(!o.status.success() && text(&o).contains("zenoh open"), "the plant took a watcher for its router\n{}", text(&o));

    // (b) The read-only watcher attacks while a run is under way.
    let session = session("secure");
    let attacker = attack(far, &quic, Some(&watcher), &format!("{session}/v0"), Mode::Forge, 12.0);
    std::thread::sleep(Duration::from_millis(800));
    let secure = fly_lab(&s, &d, (plant_at, far), &lab, &session, 0, &[]);
    let a = text(&wait(attacker, Duration::from_secs(60)));
    assert!(count(&a, "puts").unwrap() > 100, "{a}");
    assert!(count(&a, "telemetry").unwrap() > 50, "the watcher saw no telemetry\n{a}");
    assert_eq!(ok(&secure), reference, "the secure lab changed the trace");
    assert_eq!(foreign(&text(&secure.plant), "plant"), 0, "the watcher's puts reached the plant\n{}", text(&secure.plant));
    assert_eq!(foreign(&text(&secure.controller), "controller"), 0, "the watcher's puts reached the controller");

    // (c) An insider with the vehicle's own controller identity races under the run key.
    let insider = bundle(&lab, "controller-v0").join("zenoh.json5");
    let session_c = common::session("race");
    let attacker = attack(far, &quic, Some(&insider), &format!("{session_c}/v0"), Mode::Race, 8.0);
    std::thread::sleep(Duration::from_millis(800));
    let raced = fly_lab(&s, &d, (plant_at, far), &lab, &session_c, 0, &[]);
    let a = text(&wait(attacker, Duration::from_secs(60)));
    let codes = (raced.plant.status.code(), raced.controller.status.code());
    let intact = raced.plant.status.success() && raced.digest.as_deref() == Some(reference.as_str());
    assert!(
        intact || codes.0 == Some(8) || codes.1 == Some(8),
        "a raced run neither kept its digest nor said tampered: {codes:?}\n{a}\n{}\n{}",
        text(&raced.plant),
        text(&raced.controller)
    );
    assert!(!raced.plant.status.success() || raced.digest.as_deref() == Some(reference.as_str()), "exit 0 with a changed digest");
    assert!(count(&a, "raced").unwrap() > 0, "the insider never raced: the test proves nothing\n{a}");
    eprintln!("{tag}: raced run: exits {codes:?}; {}", a.lines().find(|l| l.contains("raced")).unwrap_or(""));

    // (c') The insider's oversize messages stop at the router (low_pass_filter): none reaches
    // the plant, where (d) shows its small ones do.
    let session_o = common::session("oversize");
    let attacker = attack(far, &quic, Some(&insider), &format!("{session_o}/v0"), Mode::Oversize, 6.0);
    std::thread::sleep(Duration::from_millis(800));
    let oversize = fly_lab(&s, &d, (plant_at, far), &lab, &session_o, 0, &[]);
    let a = text(&wait(attacker, Duration::from_secs(60)));
    assert!(count(&a, "puts").unwrap() > 100, "{a}");
    assert_eq!(ok(&oversize), reference);
    assert_eq!(foreign(&text(&oversize.plant), "plant"), 0, "oversize messages crossed the router\n{a}");

    // (d) The insider floods: the nodes drop, count and carry on.
    let flood = flood_once(&d, (plant_at, far), &lab, &quic, &insider, 10.0);
    assert_eq!(flood.0, reference_digest(&flood.1), "the flood changed the trace");
    let stderr = kill(r);
    assert!(!stderr.contains("panicked"), "zenohd: {stderr}");

    // (e) Plain peer to peer: nothing stops a stranger; the protocol drops and counts.
    let peer = format!("tcp/{addr}:{}", if hosts.is_some() { 7461 } else { free_port() });
    let session = common::session("stranger");
    let attacker = attack(far, &peer, None, &session, Mode::Forge, 12.0);
    let open = fly_plain(&s, &d, (plant_at, far), &peer, &session);
    let a = wait(attacker, Duration::from_secs(60));
    assert_eq!(open.0, reference, "strangers changed the trace");
    assert!(open.1 > 0, "the stranger's messages never arrived: the test proves nothing\n{}", text(&a));
    eprintln!("{tag}: stranger's messages dropped and counted: {}; attacker: {}", open.1, text(&a).lines().find(|l| l.contains("puts")).unwrap_or(""));
}

/// Plain peer to peer (said to be meant with --insecure): the digest and the foreign count.
fn fly_plain(s: &Path, d: &Path, at: (At, At), peer: &str, session: &str) -> (String, u64) {
    let digest_file = d.join(format!("{session}.digest"));
    let args = |c: &mut Command| {
        c.arg("--scenario").arg(s).args(["--transport", "zenoh", "--insecure", "--session", session, "--zenoh-mode", "peer", "--zenoh-endpoint", peer]);
    };
    let mut plant = at.0.cmd(Path::new(PLANT));
    args(&mut plant);
    plant.arg("--digest-file").arg(&digest_file).args(["--real-time", "1.0"]);
    let plant = plant.stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    let mut controller = at.1.cmd(Path::new(CONTROLLER));
    args(&mut controller);
    let controller = run(controller, Duration::from_secs(120));
    let plant = wait(plant, Duration::from_secs(120));
    assert!(plant.status.success() && controller.status.success(), "{}\n{}", text(&plant), text(&controller));
    let dropped = foreign(&text(&plant), "plant") + foreign(&text(&controller), "controller");
    (std::fs::read_to_string(&digest_file).unwrap().trim().to_string(), dropped)
}

/// One run of `seconds` (trials of 5 s), paced, under an insider's flood through the
/// router: returns the digest, the scenario, and the attacker's report. Panics if a node
/// failed or the flood never reached the plant.
fn flood_once(d: &Path, at: (At, At), lab: &Path, router: &str, insider: &Path, seconds: f64) -> (String, PathBuf, String) {
    let tag = session("flood");
    // Trials of 5 s (the helix outruns 20 m/s after 80 s), as many as fill `seconds`, and no
    // early stop (epsilon) so that every run flies them all.
    let trials = ((seconds / 5.0).round() as u32).max(2);
    let s = scenario(d, &tag, 5.0, trials, 10_000);
    let toml = std::fs::read_to_string(&s).unwrap();
    std::fs::write(&s, toml.lines().filter(|l| !l.starts_with("epsilon")).collect::<Vec<_>>().join("\n")).unwrap();
    let session = tag.clone();
    let attacker = attack(at.1, router, Some(insider), &format!("{session}/v0"), Mode::Flood, seconds + 2.0);
    std::thread::sleep(Duration::from_millis(800));
    // A flood slows the lockstep (the plant drains every message it is sent; measured: about a
    // third of real time with two floods on this 2-core machine): the run may take longer than
    // its simulated time, never fail.
    let limit = Duration::from_secs_f64(4.0 * seconds + 300.0);
    let f = fly_lab_within(&s, d, at, lab, &session, 0, &["--zenoh-router", router], limit);
    if !(f.plant.status.success() && f.controller.status.success()) {
        let mut attacker = attacker;
        let _ = attacker.kill();
        let _ = attacker.wait();
        panic!("a node failed under the flood: plant {:?}, controller {:?}\n{}\n{}", f.plant.status, f.controller.status, text(&f.plant), text(&f.controller));
    }
    let a = text(&wait(attacker, Duration::from_secs(60)));
    let digest = ok(&f);
    let dropped = foreign(&text(&f.plant), "plant");
    assert!(dropped > 0 && count(&a, "puts").unwrap() > 1000, "the flood never reached the plant: the test proves nothing\n{a}\n{}", text(&f.plant));
    eprintln!("flood over {router}: plant dropped {dropped}; attacker: {}", a.lines().find(|l| l.contains("puts")).unwrap_or(""));
    (digest, s, a)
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

/// The tls/ link with this workspace's zenoh-link-tls (reader and writer on separate halves of the
/// stream) in the nodes and in zenoh-router, which runs the lab's router config: a 10 s flood
/// without the size filter (10 MB payloads reach the plant) changes nothing. Stock zenoh-link-tls
/// aborted the plant in 4 of 4 floods (docs/SECURITY.md); the soak below measures the long form.
#[test]
fn a_tls_link_with_reader_and_writer_apart_survives_an_insider_flood() {
    let d = dir("secure-tls-apart");
    let port = free_port();
    let lab = make_lab(&d, "127.0.0.1", port, 1);
    router_config(&lab, "tls", false);
    let _r = library_router(&lab, 10.0);
    let insider = bundle(&lab, "controller-v0").join("zenoh.json5");
    let (digest, s, _) = flood_once(&d, (At::Here, At::Here), &lab, &format!("tls/127.0.0.1:{port}"), &insider, 10.0);
    assert_eq!(digest, reference_digest(&s));
}

/// (f): three vehicles through the router, router and plants on one host, controllers and the
/// attacker on the other; controller-v1's identity cannot reach v0 or v2.
#[test]
fn a_fleet_through_the_secure_router_keeps_each_identity_to_its_vehicle() {
    require_netns();
    let h = Hosts::new();
    let d = dir("secure-fleet");
    let s = scenario(&d, "secure-fleet", 2.0, 2, 5000);
    let reference = reference_digest(&s);
    let addr = h.addr(1);
    let lab = make_lab(&d, &addr, 7447, 3);
    let quic = format!("quic/{addr}:7447");
    let r = router(At::Ns(&h, true), &lab);
    let fleet = session("fleet");
    let attacker = attack(At::Ns(&h, false), &quic, Some(&bundle(&lab, "controller-v1").join("zenoh.json5")), &fleet, Mode::Cross, 10.0);
    std::thread::sleep(Duration::from_millis(800));
    // The vehicles fly at once, each pair with its own identities, on the fleet's sessions.
    let (s, d, lab, fleet, h) = (&s, &d, &lab, &fleet, &h);
    let flights: Vec<Flight> = std::thread::scope(|scope| {
        let flying: Vec<_> =
            (0..3u32).map(|k| scope.spawn(move || fly_lab(s, d, (At::Ns(h, true), At::Ns(h, false)), lab, &format!("{fleet}/v{k}"), k, &[]))).collect();
        flying.into_iter().map(|t| t.join().unwrap()).collect()
    });
    let a = text(&wait(attacker, Duration::from_secs(60)));
    kill(r);
    for (k, f) in flights.iter().enumerate() {
        assert_eq!(ok(f), reference, "vehicle {k}'s trace changed");
    }
    assert!(count(&a, "cross").unwrap() > 100, "the attacker never attacked\n{a}");
    for k in [0, 2] {
        assert_eq!(foreign(&text(&flights[k].plant), "plant"), 0, "controller-v1's puts reached plant-v{k}\n{a}");
        assert_eq!(foreign(&text(&flights[k].controller), "controller"), 0, "controller-v1's puts reached controller-v{k}");
    }
    // Its puts on its own vehicle do go through (the attacker was connected and putting).
    assert!(foreign(&text(&flights[1].plant), "plant") > 0, "nothing of controller-v1's reached plant-v1: the test proves nothing\n{a}");
}

/// The long version of (d) for docs/SECURITY.md: QH_SOAK_RUNS runs (20) of QH_SOAK_SECONDS
/// (600) each over QH_SOAK_LINK (quic or tls) on one host; one line per run to QH_SOAK_OUT.
#[test]
#[ignore]
fn soak() {
    let env = |k: &str, default: &str| std::env::var(k).unwrap_or_else(|_| default.to_string());
    let (runs, seconds, link) =
        (env("QH_SOAK_RUNS", "20").parse::<u32>().unwrap(), env("QH_SOAK_SECONDS", "600").parse::<f64>().unwrap(), env("QH_SOAK_LINK", "quic"));
    let out = PathBuf::from(env("QH_SOAK_OUT", "target/soak.txt"));
    let d = dir(&format!("soak-{link}"));
    let port = free_port();
    let lab = make_lab(&d, "127.0.0.1", port, 1);
    // QH_SOAK_FILTER=off: without the router's size filter, so that the 10 MB payloads reach the
    // plant and load its link as they did before the filter existed.
    router_config(&lab, &link, env("QH_SOAK_FILTER", "on") == "on");
    let endpoint = format!("{link}/127.0.0.1:{port}");
    let insider = bundle(&lab, "controller-v0").join("zenoh.json5");
    // QH_SOAK_ROUTER=library: the lab's router config in zenoh-router (the zenoh library with this
    // workspace's patched zenoh-link-tls) instead of zenohd (stock zenoh-link-tls).
    let library = env("QH_SOAK_ROUTER", "zenohd") == "library";
    for i in 0..runs {
        let r = if library { library_router(&lab, seconds) } else { router(At::Here, &lab) };
        let started = Instant::now();
        let result = std::panic::catch_unwind(|| flood_once(&d, (At::Here, At::Here), &lab, &endpoint, &insider, seconds));
        let why = match &result {
            Err(p) => p
                .downcast_ref::<String>()
                .map_or("", |s| s.as_str())
                .lines()
                .filter(|l| l.contains("error") || l.contains("failed") || l.contains("signal"))
                .collect::<Vec<_>>()
                .join(" | "),
            Ok(_) => String::new(),
        };
        let stderr = kill(r);
        let line = match &result {
            Ok((digest, s, a)) => {
                let same = *digest == reference_digest(s);
                format!(
                    "{link} run {i}: {:.0} s, nodes exit 0, digest {}, {}",
                    started.elapsed().as_secs_f64(),
                    if same { "unchanged" } else { "CHANGED" },
                    a.lines().find(|l| l.contains("puts")).unwrap_or("")
                )
            }
            Err(_) => format!("{link} run {i}: {:.0} s, FAILED: {why}; zenohd: {}", started.elapsed().as_secs_f64(), stderr.lines().last().unwrap_or("")),
        };
        eprintln!("{line}");
        use std::io::Write;
        let mut f = std::fs::OpenOptions::new().create(true).append(true).open(&out).unwrap();
        writeln!(f, "{line}").unwrap();
    }
}

/// Not a test on its own: the attacking process the tests above start. Connects (client mode)
/// to QH_ATTACK_ENDPOINT with QH_ATTACK_CONFIG and for QH_ATTACK_SECONDS attacks session
/// QH_ATTACK_SESSION as QH_ATTACK_MODE says; reports "open failed: ..." or its counts.
#[test]
#[ignore]
fn attacker() {
    let Ok(endpoint) = std::env::var("QH_ATTACK_ENDPOINT") else { return };
    let session = std::env::var("QH_ATTACK_SESSION").unwrap();
    let seconds: f64 = std::env::var("QH_ATTACK_SECONDS").unwrap().parse().unwrap();
    let mode = std::env::var("QH_ATTACK_MODE").unwrap();
    // The nodes' own reading of a config file (file names relative to it).
    let config = std::env::var("QH_ATTACK_CONFIG").ok();
    let mut c = quadhil_bridge::transport::zenoh::base_config(config.as_deref()).unwrap();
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
    let counter = || std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
    let (heard, states) = (counter(), counter());
    let h = heard.clone();
    let _telemetry = z
        .declare_subscriber(format!("quadhil/{session}/telemetry"))
        .callback(move |_| {
            h.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        })
        .wait()
        .unwrap();
    let (command, state) = (format!("quadhil/{session}/command"), format!("quadhil/{session}/state"));
    let end = Instant::now() + Duration::from_secs_f64(seconds);
    let mut puts = 0u64;
    let mut put = |key: &str, m: Vec<u8>| {
        if z.put(key, m).wait().is_ok() {
            puts += 1;
        }
    };
    match mode.as_str() {
        "forge" => {
            let mut k = 0u64;
            while Instant::now() < end {
                let nonce = 0x0bad_0000 + k;
                let forged = [
                    vec![0x51, 0x48, 0x04, 0x04, 0xff, 0x00, 0x13, 0x37, 0x00, 0x01],
                    Message::Command { trial: 0, step: k, rotor_speed: [200.0; 4] }.encode(nonce),
                    Message::Hello { role: Role::Controller, terms: RunTerms::default(), nonce, name: String::new() }.encode(nonce),
                    Message::Error { trial: 0, step: k, code: 1, reason: "\x1b[2Jforged".into() }.encode(nonce),
                    Message::State { trial: 0, step: k, time_ns: k * 1_000_000, outputs: PlantOutputs::default(), measured: PlantOutputs::default() }
                        .encode(nonce),
                    Message::Hello { role: Role::Plant, terms: RunTerms::default(), nonce, name: String::new() }.encode(nonce),
                ];
                for (i, m) in forged.into_iter().enumerate() {
                    put(if i < 4 { &command } else { &state }, m);
                }
                k += 1;
                std::thread::sleep(Duration::from_millis(5));
            }
            println!("puts {puts} telemetry {}", heard.load(std::sync::atomic::Ordering::Relaxed));
        }
        "race" => {
            // Every State under the run key is answered at once with a Command of our own.
            let sub = z.declare_subscriber(&state).wait().unwrap();
            let mut raced = 0u64;
            while Instant::now() < end {
                let Ok(Some(sample)) = sub.recv_timeout(Duration::from_millis(100)) else { continue };
                let bytes = sample.payload().to_bytes();
                if let Ok(frame) = Message::decode(&bytes) {
                    if let Message::State { trial, step, .. } = frame.message {
                        states.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        put(&command, Message::Command { trial, step, rotor_speed: [321.0; 4] }.encode(frame.nonce));
                        raced += 1;
                    }
                }
            }
            println!("puts {puts} raced {raced} states {}", states.load(std::sync::atomic::Ordering::Relaxed));
        }
        "flood" => {
            let big = vec![0x51u8; 10 * 1024 * 1024];
            let mut last_big = Instant::now();
            let (mut k, mut bigs) = (0u64, 0u64);
            while Instant::now() < end {
                put(&command, Message::Command { trial: 0, step: k, rotor_speed: [200.0; 4] }.encode(0x0bad_0000 + k));
                put(&command, vec![0x51, 0x48, 0x04, 0x02, 0xff, 0x00, 0x13, 0x37, (k & 0xff) as u8]);
                if last_big.elapsed() >= Duration::from_millis(200) {
                    put(&command, big.clone());
                    bigs += 1;
                    last_big = Instant::now();
                }
                k += 1;
            }
            println!("puts {puts} big {bigs}");
        }
        "oversize" => {
            let mut k = 0u64;
            while Instant::now() < end {
                let mut m = Message::Command { trial: 0, step: k, rotor_speed: [200.0; 4] }.encode(0x0bad_0000 + k);
                m.resize(2048, 0);
                put(&command, m);
                k += 1;
                std::thread::sleep(Duration::from_millis(5));
            }
            println!("puts {puts}");
        }
        "cross" => {
            // The fleet's session, from the keys of our own vehicle's States.
            let own = 1;
            let sub = z.declare_subscriber(format!("quadhil/{session}/v{own}/state")).wait().unwrap();
            let mut cross = 0u64;
            let mut k = 0u64;
            let mut key = None;
            while Instant::now() < end {
                if let Ok(Some(sample)) = sub.try_recv() {
                    if let Ok(frame) = Message::decode(&sample.payload().to_bytes()) {
                        key = Some(frame.nonce);
                    }
                }
                let nonce = key.unwrap_or(0x0bad_0000 + k);
                for target in [0, 2] {
                    put(&format!("quadhil/{session}/v{target}/command"), Message::Command { trial: 0, step: k, rotor_speed: [200.0; 4] }.encode(nonce));
                    put(
                        &format!("quadhil/{session}/v{target}/state"),
                        Message::Hello { role: Role::Plant, terms: RunTerms::default(), nonce, name: String::new() }.encode(nonce),
                    );
                    cross += 2;
                }
                // Our own vehicle, under a made-up nonce: reaches plant-v1, which drops it.
                put(&format!("quadhil/{session}/v{own}/command"), Message::Command { trial: 0, step: k, rotor_speed: [200.0; 4] }.encode(0x0bad_0000 + k));
                k += 1;
                std::thread::sleep(Duration::from_millis(5));
            }
            println!("puts {puts} cross {cross} learned-key {}", key.is_some());
        }
        other => panic!("QH_ATTACK_MODE {other:?}"),
    }
}
