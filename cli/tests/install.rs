//! Nothing is written next to the executable (issue 20): `quadhil` installed in a read-only
//! directory runs every mode as a user who cannot write there (as root: the user `nobody`; as
//! anyone else: that user, with the install directory made read-only), packaging its FMU into
//! the user's cache, with the digest of the build's own direct run.
// Test helpers: a failed unwrap here is a failed test.
#![allow(clippy::unwrap_used)]

use std::os::unix::fs::PermissionsExt;
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::Command;

mod common;

const PAPER: &str = include_str!("../../scenarios/paper-helix.toml");

fn chmod(p: &Path, mode: u32) {
    std::fs::set_permissions(p, std::fs::Permissions::from_mode(mode)).unwrap();
}

fn listing(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    v.sort();
    v
}

#[test]
fn every_mode_runs_from_a_read_only_install_as_an_unprivileged_user() {
    let d = common::fresh_dir("install", "read-only");
    let built = assert_cmd::cargo::cargo_bin("quadhil");
    let install = d.join("install");
    std::fs::create_dir_all(&install).unwrap();
    std::fs::copy(&built, install.join("quadhil")).unwrap();
    std::fs::copy(built.with_file_name("libquadrotor.so"), install.join("libquadrotor.so")).unwrap();
    chmod(&install.join("quadhil"), 0o555);
    chmod(&install.join("libquadrotor.so"), 0o444);
    chmod(&install, 0o555);
    let before = listing(&install);
    // Where the user may write: the runs and the cache.
    let work = d.join("work");
    std::fs::create_dir_all(&work).unwrap();
    chmod(&d, 0o755);
    chmod(&work, 0o777);
    let scenario = work.join("short.toml");
    std::fs::write(&scenario, PAPER.replace("duration = 45.0", "duration = 2.0").replace("iterations = 10", "iterations = 2")).unwrap();
    chmod(&scenario, 0o644);
    let reference = common::quadhil().args(["run", "--quiet", "--no-plots"]).arg(&scenario).arg("--out").arg(d.join("reference")).output().unwrap();
    assert!(reference.status.success());
    let digest = |run: &Path| -> String {
        let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap();
        s["trace_digest"].as_str().unwrap_or_default().to_string()
    };
    let expected = digest(&d.join("reference"));
    let root = Command::new("id").arg("-u").output().unwrap().stdout == b"0\n";
    let port = 24600 + std::process::id() % 300;
    for transport in ["direct", "in-process", "iceoryx2", "zenoh"] {
        let out = work.join(format!("run-{transport}"));
        let mut c = Command::new(install.join("quadhil"));
        c.args(["run", "--quiet", "--no-plots", "--transport", transport, "--zenoh-endpoint", &format!("tcp/127.0.0.1:{port}")])
            .arg(&scenario)
            .arg("--out")
            .arg(&out)
            .current_dir(&work)
            .env("HOME", &work)
            .env("XDG_CACHE_HOME", work.join("cache"));
        if root {
            c.uid(65534).gid(65534);
        }
        let o = c.output().unwrap();
        assert!(o.status.success(), "{transport}: {}", String::from_utf8_lossy(&o.stderr));
        assert_eq!(digest(&out), expected, "{transport}");
    }
    assert_eq!(listing(&install), before, "something was written next to the executable");
    assert!(work.join("cache/quadhil").is_dir(), "the FMU went to the user's cache");
    chmod(&install, 0o755);
}
