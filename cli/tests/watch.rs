//! An iceoryx2 run watched live: `--telemetry-listen` gives its plant node a zenoh session of its
//! own, `quadhil watch` follows the run to its end, and the digest is the unwatched run's.
// Test helpers: a failed unwrap here is a failed test.
#![allow(clippy::unwrap_used, clippy::panic)]

mod common;
use common::{quadhil, root};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

fn dir(name: &str) -> PathBuf {
    common::fresh_dir("watch", name)
}

fn digest(run: &Path) -> String {
    let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap();
    s["trace_digest"].as_str().unwrap().to_string()
}

#[test]
fn an_iceoryx2_run_watched_through_its_own_telemetry_session() {
    let d = dir("iceoryx2");
    let text = std::fs::read_to_string(root().join("scenarios/hover.toml")).unwrap().replace("duration = 10.0", "duration = 2.0");
    let s = d.join("hover2.toml");
    std::fs::write(&s, text).unwrap();
    quadhil().args(["run", "-q", "--transport", "iceoryx2", "--iterations", "2", "--out"]).arg(d.join("plain")).arg(&s).assert().success();

    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let session = format!("watched-{}", std::process::id());
    let bin = assert_cmd::cargo::cargo_bin("quadhil");
    let mut run = std::process::Command::new(&bin)
        .current_dir(root())
        .args([
            "run", "-q", "--transport", "iceoryx2", "--iterations", "2", "--real-time", "1.0", "--telemetry-listen", &endpoint, "--session", &session, "--out",
        ])
        .arg(d.join("watched"))
        .arg(&s)
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let up = Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(up.elapsed() < Duration::from_secs(30), "the plant never listened for watchers");
        std::thread::sleep(Duration::from_millis(20));
    }
    let o = quadhil().args(["watch", &session, "--connect", &endpoint, "--silence", "20"]).output().unwrap();
    assert!(run.wait().unwrap().success());
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success() && out.contains("the run is done (2 trials)"), "{out}{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(digest(&d.join("watched")), digest(&d.join("plain")), "watching changed the trace");
}
