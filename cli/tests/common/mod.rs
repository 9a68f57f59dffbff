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

/// Lines of a text file (0 when it is not there yet).
pub fn lines(path: &Path) -> usize {
    std::fs::read_to_string(path).map_or(0, |t| t.lines().count())
}

/// Waits until `file` has `n` lines (a header and n - 1 rows), at most 120 s.
pub fn wait_for(file: &Path, n: usize) {
    let start = std::time::Instant::now();
    while lines(file) < n {
        assert!(start.elapsed() < Duration::from_secs(120), "{} never got {n} lines", file.display());
        std::thread::sleep(Duration::from_millis(20));
    }
}
