//! One writer per run directory: an advisory lock (`flock`) on `RUN/.quadhil.lock`, held for the
//! whole run, resume or plot, whose file names the holder (pid, host, what, since when). A second
//! writer is refused with the holder named; a dead holder's lock is released by the kernel, so it
//! is taken over at once. The nodes of a run hold a shared lock on `RUN/.quadhil-nodes.lock`: a
//! new writer waits (briefly) until the nodes of a launcher that died are gone too.
//!
//! The lock files are never removed: removing a lock file races with the next process that
//! opens it (two holders of two inodes).

use nix::fcntl::{Flock, FlockArg};
use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

pub const LOCK_FILE: &str = ".quadhil.lock";
pub const NODES_LOCK_FILE: &str = ".quadhil-nodes.lock";

/// How long a new writer waits for the nodes of a launcher that died: they stop within
/// `lifeline::GRACE` of it.
const NODES_WAIT: Duration = Duration::from_secs(4);

#[derive(Debug)]
pub enum LockError {
    /// Another process holds the directory.
    Held {
        dir: PathBuf,
        holder: String,
    },
    /// Nodes of an earlier launcher still write there.
    NodesRunning {
        dir: PathBuf,
    },
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
}

impl std::fmt::Display for LockError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            LockError::Held { dir, holder } => write!(f, "{} is in use by {holder}; wait for it to end, or stop it", dir.display()),
            LockError::NodesRunning { dir } => {
                write!(f, "{}: nodes of an earlier run still write there {} s after its launcher ended", dir.display(), NODES_WAIT.as_secs())
            }
            LockError::Io { path, source } => write!(f, "cannot lock {}: {source}", path.display()),
        }
    }
}

impl std::error::Error for LockError {}

fn open(path: &Path) -> Result<File, LockError> {
    OpenOptions::new().read(true).write(true).create(true).truncate(false).open(path).map_err(|source| LockError::Io { path: path.to_path_buf(), source })
}

/// Who this process is, for the lock file.
fn holder(what: &str) -> String {
    let host = nix::unistd::gethostname().map_or_else(|_| "?".into(), |h| h.to_string_lossy().into_owned());
    let since = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
    format!("pid {} on {host} ({what}, since unix time {since})", std::process::id())
}

/// The exclusive lock of a run directory, held until dropped.
#[derive(Debug)]
pub struct RunLock {
    _lock: Flock<File>,
}

impl RunLock {
    /// Locks `dir` (which must exist) for `what` ("quadhil run", "quadhil resume", ...), or says
    /// who holds it.
    pub fn acquire(dir: &Path, what: &str) -> Result<RunLock, LockError> {
        let path = dir.join(LOCK_FILE);
        let file = open(&path)?;
        let mut lock = match Flock::lock(file, FlockArg::LockExclusiveNonblock) {
            Ok(l) => l,
            Err((mut file, nix::errno::Errno::EWOULDBLOCK)) => {
                // Bounded: the holder wrote one line.
                let mut text = String::new();
                let _ = (&mut file).take(4096).read_to_string(&mut text);
                let holder = if text.trim().is_empty() { "another process".to_string() } else { text.trim().to_string() };
                return Err(LockError::Held { dir: dir.to_path_buf(), holder });
            }
            Err((_, e)) => return Err(LockError::Io { path, source: e.into() }),
        };
        let who = holder(what);
        let written = lock.set_len(0).and_then(|()| lock.rewind()).and_then(|()| writeln!(lock, "{who}")).and_then(|()| lock.flush());
        written.map_err(|source| LockError::Io { path: path.clone(), source })?;
        wait_for_old_nodes(dir)?;
        Ok(RunLock { _lock: lock })
    }
}

/// Waits until no node holds `dir`'s nodes lock (the nodes of a launcher that died stop within
/// a second or two), then lets it go for this run's nodes.
fn wait_for_old_nodes(dir: &Path) -> Result<(), LockError> {
    let path = dir.join(NODES_LOCK_FILE);
    let began = Instant::now();
    let mut file = open(&path)?;
    loop {
        match Flock::lock(file, FlockArg::LockExclusiveNonblock) {
            Ok(_free) => return Ok(()),
            Err((f, nix::errno::Errno::EWOULDBLOCK)) if began.elapsed() < NODES_WAIT => {
                file = f;
                std::thread::sleep(Duration::from_millis(50));
            }
            Err((_, nix::errno::Errno::EWOULDBLOCK)) => return Err(LockError::NodesRunning { dir: dir.to_path_buf() }),
            Err((_, e)) => return Err(LockError::Io { path, source: e.into() }),
        }
    }
}

/// A node's shared hold on its run directory (see the module's doc), until dropped.
#[derive(Debug)]
pub struct NodeHold {
    _lock: Flock<File>,
}

impl NodeHold {
    /// Holds the nodes lock of the run directory that `lock_file` (RUN/.quadhil-nodes.lock) is in.
    pub fn take(lock_file: &Path) -> Result<NodeHold, LockError> {
        let file = open(lock_file)?;
        // Shared locks never wait on each other; only a new launcher's check takes it exclusively,
        // and only for a moment.
        let began = Instant::now();
        let mut file = file;
        loop {
            match Flock::lock(file, FlockArg::LockSharedNonblock) {
                Ok(l) => return Ok(NodeHold { _lock: l }),
                Err((f, nix::errno::Errno::EWOULDBLOCK)) if began.elapsed() < NODES_WAIT => {
                    file = f;
                    std::thread::sleep(Duration::from_millis(5));
                }
                Err((_, e)) => return Err(LockError::Io { path: lock_file.to_path_buf(), source: e.into() }),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_writer_is_refused_with_the_holder_named_and_a_dropped_lock_is_free() -> Result<(), String> {
        let dir = std::env::temp_dir().join(format!("quadhil-lock-{}", std::process::id()));
        std::fs::create_dir_all(&dir).map_err(|e| e.to_string())?;
        let first = RunLock::acquire(&dir, "quadhil run").map_err(|e| e.to_string())?;
        match RunLock::acquire(&dir, "quadhil resume") {
            Err(LockError::Held { holder, .. }) => {
                assert!(holder.contains(&format!("pid {}", std::process::id())) && holder.contains("quadhil run"), "{holder}")
            }
            other => return Err(format!("expected Held, got {other:?}")),
        }
        drop(first);
        let again = RunLock::acquire(&dir, "quadhil resume").map_err(|e| e.to_string())?;
        // A node's shared hold makes a new writer wait, then refuse.
        let hold = NodeHold::take(&dir.join(NODES_LOCK_FILE)).map_err(|e| e.to_string())?;
        drop(again);
        assert!(matches!(RunLock::acquire(&dir, "quadhil run"), Err(LockError::NodesRunning { .. })));
        drop(hold);
        RunLock::acquire(&dir, "quadhil run").map_err(|e| e.to_string())?;
        let _ = std::fs::remove_dir_all(&dir);
        Ok(())
    }
}
