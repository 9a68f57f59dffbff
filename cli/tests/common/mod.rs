//! What the CLI tests share: the repository root, `quadhil` with a hard deadline, and a fresh
//! directory per test under target/test-runs.
// Test helpers: a failed unwrap here is a failed test.
#![allow(dead_code, clippy::unwrap_used)]

use assert_cmd::Command;
use std::path::{Path, PathBuf};
use std::time::Duration;

pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// `quadhil`, run from the repository root, killed after 300 s.
pub fn quadhil() -> Command {
    let mut c = Command::cargo_bin("quadhil").unwrap();
    c.current_dir(root()).timeout(Duration::from_secs(300));
    c
}

/// A fresh directory target/test-runs/<suite>-<name>-<pid>.
pub fn fresh_dir(suite: &str, name: &str) -> PathBuf {
    let d = root().join("target").join("test-runs").join(format!("{suite}-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}
