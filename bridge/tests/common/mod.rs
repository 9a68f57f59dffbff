//! Helpers for the multi-process tests: a short paper scenario, unique sessions and ports, and
//! running the node binaries with a hard deadline.
// Test helpers: a failed unwrap here is a failed test.
#![allow(dead_code, clippy::unwrap_used, clippy::panic)]

use quadhil_scenario::Setup;
use quadhil_sim::trace::TraceDigest;
use quadhil_sim::{Learner, Observer, RunError, Sample};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

pub const HIL: &str = env!("CARGO_BIN_EXE_hil");
pub const PLANT: &str = env!("CARGO_BIN_EXE_plant-node");
pub const CONTROLLER: &str = env!("CARGO_BIN_EXE_controller-node");
pub const ROUTER: &str = env!("CARGO_BIN_EXE_zenoh-router");

/// The real zenoh router. A test that needs it fails without it: scripts/test installs it.
pub fn zenohd() -> PathBuf {
    let found = std::env::var_os("PATH").and_then(|p| std::env::split_paths(&p).map(|d| d.join("zenohd")).find(|p| p.is_file()));
    found.unwrap_or_else(|| panic!("zenohd is not on PATH: scripts/test installs it (cargo install zenohd --version 1.10.2 --locked)"))
}

/// Emulated hosts need network namespaces: root and iproute2 (scripts/test installs iproute2).
pub fn require_netns() {
    let root = Command::new("id").arg("-u").output().is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "0");
    assert!(root, "the emulated-host tests make network namespaces: run them as root (CI does)");
    assert!(Command::new("ip").arg("-V").output().is_ok_and(|o| o.status.success()), "iproute2's ip is missing: scripts/test installs it");
}

pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// A fresh directory under target/test-runs.
pub fn dir(name: &str) -> PathBuf {
    let d = root().join("target").join("test-runs").join(format!("{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The paper scenario shortened for CI: `trials` trials of `seconds` s, with a short timeout.
pub fn scenario(dir: &Path, name: &str, seconds: f64, trials: u32, timeout_ms: u64) -> PathBuf {
    let text = std::fs::read_to_string(root().join("scenarios/paper-helix.toml")).unwrap();
    let text = text
        .replace("duration = 45.0", &format!("duration = {seconds:?}"))
        .replace("iterations = 10", &format!("iterations = {trials}"))
        .replace("timeout_ms = 5000", &format!("timeout_ms = {timeout_ms}"));
    let p = dir.join(format!("{name}.toml"));
    std::fs::write(&p, text).unwrap();
    p
}

struct Digest(TraceDigest);

impl Observer for Digest {
    fn state(&mut self, trial: u32, _step: u64, time: f64, sample: &Sample) -> Result<(), RunError> {
        self.0.add_state(trial, time, sample);
        Ok(())
    }
    fn final_state(&mut self, trial: u32, _step: u64, time: f64, sample: &Sample) -> Result<(), RunError> {
        self.0.add_state(trial, time, sample);
        Ok(())
    }
    fn command(&mut self, _trial: u32, _step: u64, command: &[f64; 4]) -> Result<(), RunError> {
        self.0.add_command(command);
        Ok(())
    }
}

/// The digest of the same scenario run directly (the plant dynamics called in this thread, no
/// FMU, no transport): the reference every transport must reproduce.
pub fn reference_digest(path: &Path) -> String {
    let setup = Setup::load(path, &Default::default()).unwrap();
    let mut controller = setup.controller();
    let mut learner = Learner::new(&mut controller, setup.scenario.learning.iterations, None);
    let mut digest = Digest(TraceDigest::default());
    quadhil_sim::run(&mut setup.direct_plant(), &mut learner, setup.timing(), Some(&setup.reference), &mut digest).into_result().unwrap();
    digest.0.hex()
}

static NEXT: AtomicU32 = AtomicU32::new(0);

pub fn session(tag: &str) -> String {
    format!("{tag}-{}-{}", std::process::id(), NEXT.fetch_add(1, Ordering::SeqCst))
}

pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// Runs a command, killing it if it is still alive after `limit` (then the test fails).
pub fn run(mut cmd: Command, limit: Duration) -> Output {
    let child = cmd.stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    wait(child, limit)
}

pub fn wait(mut child: Child, limit: Duration) -> Output {
    let start = Instant::now();
    loop {
        if child.try_wait().unwrap().is_some() {
            return child.wait_with_output().unwrap();
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let out = child.wait_with_output().unwrap();
            panic!("still running after {limit:?}: {}\n{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

pub fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

/// hil SCENARIO --transport T --out DIR --session S [extra], returning (output, digest or "").
pub fn hil(scenario: &Path, transport: &str, out: &Path, extra: &[&str]) -> (Output, String) {
    let mut c = Command::new(HIL);
    c.arg(scenario).args(["--transport", transport, "--out"]).arg(out).args(["--session", &session(transport)]).args(extra);
    let o = run(c, Duration::from_secs(300));
    let digest = std::fs::read_to_string(out.join("digest.txt")).unwrap_or_default().trim().to_string();
    (o, digest)
}

pub fn trace_rows(path: &Path) -> usize {
    std::fs::read_to_string(path).map(|t| t.lines().count().saturating_sub(1)).unwrap_or(0)
}

/// Two namespaces "a" and "b" with 10.213.N.1 and 10.213.N.2; removed on drop.
pub struct Hosts {
    pub a: String,
    pub b: String,
    subnet: u32,
}

fn ip(args: &[&str]) {
    let s = Command::new("ip").args(args).status().unwrap();
    assert!(s.success(), "ip {}", args.join(" "));
}

impl Hosts {
    /// A fresh pair (several tests of one binary may each have their own at once).
    pub fn new() -> Hosts {
        static PAIRS: AtomicU32 = AtomicU32::new(0);
        let n = PAIRS.fetch_add(1, Ordering::Relaxed);
        let pid = std::process::id();
        let subnet = 100 + (pid + 37 * n) % 100;
        let h = Hosts { a: format!("qh-a-{pid}-{n}"), b: format!("qh-b-{pid}-{n}"), subnet };
        let (va, vb) = (format!("qha{}x{n}", pid % 10000), format!("qhb{}x{n}", pid % 10000));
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

    pub fn addr(&self, host: u32) -> String {
        format!("10.213.{}.{host}", self.subnet)
    }

    pub fn on(&self, ns: &str, exe: &str) -> Command {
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
