//! The router dies mid-run. Restarted within the timeout, the nodes reconnect and the lockstep
//! resumes (each re-sends its last message on a quiet link; the copies are dropped as stale):
//! the digest of an uninterrupted run. Gone for longer than the timeout: both nodes end with
//! exit 3 and the trace so far stays on disk.
// Test helpers: a failed unwrap here is a failed test.
#![allow(clippy::unwrap_used, clippy::panic)]

mod common;

use common::*;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// A zenoh router on `port` (zenohd when installed, else the library-built one), listening.
fn router(port: u16) -> Child {
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let zenohd = std::env::var_os("PATH").and_then(|p| std::env::split_paths(&p).map(|d| d.join("zenohd")).find(|p| p.is_file()));
    let child = match zenohd {
        Some(path) => Command::new(path).args(["-l", &endpoint, "--no-multicast-scouting"]).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap(),
        None => Command::new(ROUTER).args(["--listen", &endpoint, "--lifetime-s", "600"]).stdout(Stdio::null()).spawn().unwrap(),
    };
    let up = Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(up.elapsed() < Duration::from_secs(20), "the router never listened on {port}");
        std::thread::sleep(Duration::from_millis(20));
    }
    child
}

fn kill(mut c: Child) {
    let _ = c.kill();
    let _ = c.wait();
}

/// hil through the router on `port`, paced at real time so that the run is under way when the
/// router goes.
fn start(s: &std::path::Path, out: &std::path::Path, port: u16) -> Child {
    Command::new(HIL)
        .arg(s)
        .args(["--transport", "zenoh", "--zenoh-mode", "client", "--zenoh-router", &format!("tcp/127.0.0.1:{port}")])
        .args(["--real-time", "1.0", "--session", &session("outage"), "--out"])
        .arg(out)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn resent(text: &str) -> u64 {
    text.lines().filter_map(|l| l.split(" re-sent").next()?.rsplit(' ').next()?.parse::<u64>().ok()).sum()
}

#[test]
fn a_router_restarted_within_the_timeout_costs_nothing() {
    let d = dir("outage-short");
    let s = scenario(&d, "outage", 3.0, 2, 4000);
    let reference = reference_digest(&s);
    let port = free_port();
    let r = router(port);
    let run = start(&s, &d.join("run"), port);
    std::thread::sleep(Duration::from_millis(1500));
    kill(r);
    std::thread::sleep(Duration::from_millis(300));
    let r = router(port);
    let o = wait(run, Duration::from_secs(120));
    kill(r);
    let out = text(&o);
    assert!(o.status.success(), "{out}");
    let digest = std::fs::read_to_string(d.join("run").join("digest.txt")).unwrap();
    assert_eq!(digest.trim(), reference, "the outage changed the trace\n{out}");
    assert!(resent(&out) > 0, "nothing was re-sent: was the router really down mid-run?\n{out}");
}

#[test]
fn a_router_gone_past_the_timeout_ends_the_run_with_exit_3() {
    let d = dir("outage-long");
    let s = scenario(&d, "outage", 3.0, 2, 2000);
    let port = free_port();
    let r = router(port);
    let run = start(&s, &d.join("run"), port);
    std::thread::sleep(Duration::from_millis(1500));
    kill(r);
    let o = wait(run, Duration::from_secs(60));
    let out = text(&o);
    assert_eq!(o.status.code(), Some(3), "{out}");
    assert!(out.contains("silent"), "{out}");
    assert!(trace_rows(&d.join("run").join("trace.csv")) > 50, "the trace so far was lost\n{out}");
    assert!(!d.join("run").join("digest.txt").exists());
}
