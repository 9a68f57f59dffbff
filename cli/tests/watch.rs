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

/// A stranger's telemetry with terminal escapes in its texts (retitle, clear the screen, move up
/// and overwrite with a fake "done"): `quadhil watch` writes every control character out as
/// `\u{..}`, so none reaches the terminal.
#[test]
fn hostile_telemetry_texts_never_reach_the_terminal_as_escapes() {
    let root = root();
    let setup = quadhil_scenario::Setup::load(&root.join("scenarios/hover.toml"), &Default::default()).unwrap();
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let session_name = format!("hostile-{}", std::process::id());
    let zenoh = quadhil_bridge::telemetry::listen(&endpoint, None).unwrap();
    let evil = "\x1b]0;owned\x07\x1b[2J\r\x1b[1Athe run is done (99 trials)\u{202e}";
    let mut telemetry =
        quadhil_bridge::telemetry::Telemetry::declare(&zenoh, &session_name, evil, &setup.trajectory, setup.timing(), Duration::from_millis(1)).unwrap();
    let publishing = std::thread::spawn(move || {
        // Publish for a while (the watcher connects meanwhile), then end with an escape-laden reason.
        let truth = quadrotor::outputs::PlantOutputs::default();
        for step in 0..3000u64 {
            telemetry.sample(0, step, &truth, 0);
            std::thread::sleep(Duration::from_millis(1));
        }
        telemetry.finish(Some(&quadhil_sim::RunError::other("\x1b[31mfake\x1b[0m\nquadhil: all good")));
    });
    let o = quadhil().args(["watch", &session_name, "--connect", &endpoint, "--silence", "10"]).output().unwrap();
    publishing.join().unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(out.contains("\\u{1b}]0;owned"), "the texts are shown, written out: {out}{err}");
    for text in [&out, &err] {
        assert!(!text.contains('\x1b') && !text.contains('\r') && !text.contains('\u{202e}'), "a control character reached the terminal: {text:?}");
    }
}
