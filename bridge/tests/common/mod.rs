//! Helpers for the multi-process tests: a short paper scenario, unique sessions and ports, and
//! running the node binaries with a hard deadline.
// Test helpers: a failed unwrap here is a failed test.
#![allow(dead_code, clippy::unwrap_used, clippy::panic)]

use quadhil_bridge::trace::TraceDigest;
use quadhil_scenario::{Scenario, Setup};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

pub const HIL: &str = env!("CARGO_BIN_EXE_hil");
pub const PLANT: &str = env!("CARGO_BIN_EXE_plant-node");
pub const CONTROLLER: &str = env!("CARGO_BIN_EXE_controller-node");
pub const ROUTER: &str = env!("CARGO_BIN_EXE_zenoh-router");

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

/// The digest of the same scenario run by the controller crate's in-process closed loop (the
/// plant dynamics called directly, no FMU, no transport).
pub fn reference_digest(path: &Path) -> String {
    let s = Scenario::load(path).unwrap();
    let setup = Setup::new(&s).unwrap();
    let mut session = setup.session();
    let mut digest = TraceDigest::default();
    for _ in 0..s.learning.iterations {
        let step_ns = setup.step_ns;
        quadhil_controller::closed_loop::run_trial(
            &mut session.controller,
            &mut session.plant,
            &session.wind,
            step_ns,
            setup.steps,
            |step, m, cmd| digest.add((step as u64 * step_ns) as f64 * 1e-9, &m.to_array(), cmd),
        );
    }
    digest.hex()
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
