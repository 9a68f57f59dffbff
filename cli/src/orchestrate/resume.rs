//! What an earlier run left, verified before anything goes on from it, and the cut back to its
//! last complete trial. Nothing here trusts a file: learning.bin carries its scenario digest,
//! trial count, metrics and checksum; each digest-chain line hashes the one before and names
//! the digest of its trial's trace rows; the trace files are hashed again and compared. What a
//! resumed run starts from is rebuilt from that (iterations.csv, traces/iteration-NNN.csv), and
//! every read streams (a trace of any size is checked in constant memory).

use super::{Start, CHAIN, LEARNING, STALE};
use crate::error::CliError;
use crate::rundir::{trace_path, traces, IterationsFile};
use quadhil_bridge::args::ControllerKind;
use quadhil_scenario::{Setup, TransportKind};
use quadhil_sim::checkpoint::Checkpoint;
use quadhil_sim::trace::{ChainEntry, ChainLog, Line, Lines, RowsDigest};
use std::path::Path;

/// Where a verified run goes on, and what must be cut for it.
pub struct Point {
    pub start: Start,
    /// trace.csv's length up to the first row of the first trial not complete.
    trace_csv_len: Option<u64>,
    /// digest-chain.txt's length up to the end of the last entry kept.
    chain_len: u64,
}

/// Which trace files a verification asks for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Traces {
    /// Every complete trial's (a resume goes on from them).
    All,
    /// Those there are, each checked (a finished run written with `--no-traces` has none).
    IfPresent,
}

/// Verifies `dir` (a run of `setup`, flown by `controller`) and finds its last complete trial.
pub fn verify(setup: &Setup, dir: &Path, controller: ControllerKind, wanted: Traces) -> Result<Point, CliError> {
    let chain_path = dir.join(CHAIN);
    let (entries, damage) = ChainLog::verify(&chain_path).map_err(|e| CliError::resume(&chain_path, e))?;
    let learning = dir.join(LEARNING);
    let (trials, metrics, checkpoint) = match controller {
        // An external controller keeps nothing here: the plant's chain is the whole record,
        // and its judgements are the run's metrics.
        ControllerKind::External | ControllerKind::Ros2 => {
            if let Some(d) = damage {
                return Err(CliError::resume(&chain_path, d));
            }
            let metrics: Option<Vec<_>> = entries.iter().map(|e| e.judgement.clone()).collect();
            let metrics = metrics.ok_or_else(|| CliError::resume(&chain_path, "an entry without the plant's judgement"))?;
            (entries.len() as u32, metrics, None)
        }
        ControllerKind::Quadhil => {
            let checkpoint = if learning.is_file() {
                let c = Checkpoint::read(&learning, setup.steps, setup.scenario.learning.iterations)
                    .map_err(|e| CliError::resume(&learning, strip(&e.to_string(), &learning)))?;
                if c.scenario_digest != setup.scenario.digest() {
                    return Err(CliError::resume(&learning, format!("belongs to another scenario than {}", dir.join("scenario.toml").display())));
                }
                Some(c)
            } else {
                None
            };
            let trials = checkpoint.as_ref().map_or(0, |c| c.trials);
            if (entries.len() as u32) < trials {
                let why = damage.map_or_else(|| format!("ends after trial {}", entries.len()), |d| d.to_string());
                return Err(CliError::resume(&chain_path, format!("{why}, but learning.bin has {trials} complete trials")));
            }
            let metrics = checkpoint.as_ref().map(|c| c.metrics.clone()).unwrap_or_default();
            // In a direct run the chain's judgement is the same evaluator's: the two must agree.
            if setup.scenario.transport.kind == TransportKind::Direct {
                for (k, (e, m)) in entries.iter().zip(&metrics).enumerate() {
                    if e.judgement.as_ref().is_some_and(|j| j != m) {
                        return Err(CliError::resume(&chain_path, format!("trial {k}: its judgement is not learning.bin's")));
                    }
                }
            }
            (trials, metrics, checkpoint)
        }
    };
    let kept = &entries[..trials as usize];
    let trace_csv_len = verify_traces(setup, dir, kept, wanted)?;
    let chain_len = chain_bytes(&chain_path, trials)?;
    Ok(Point { start: Start { trials, metrics, checkpoint, entry: kept.last().cloned() }, trace_csv_len, chain_len })
}

/// "PATH: why" without the path twice.
fn strip(e: &str, path: &Path) -> String {
    e.strip_prefix(&format!("{}: ", path.display())).unwrap_or(e).to_string()
}

/// The bytes of the first `trials` lines of the chain log (each verified already).
fn chain_bytes(path: &Path, trials: u32) -> Result<u64, CliError> {
    if trials == 0 {
        return Ok(0);
    }
    let mut lines = Lines::open(path).map_err(|e| CliError::resume(path, e))?;
    while lines.number < trials as usize {
        if lines.next_line().map_err(|e| CliError::resume(path, e))?.is_none() {
            break;
        }
    }
    Ok(lines.offset)
}

/// Each complete trial's trace rows against its chain entry: traces/iteration-NNN.csv (direct)
/// or trace.csv (the plant's, in the other modes). Returns trace.csv's length up to the first
/// trial not kept.
fn verify_traces(setup: &Setup, dir: &Path, kept: &[ChainEntry], wanted: Traces) -> Result<Option<u64>, CliError> {
    if setup.scenario.transport.kind == TransportKind::Direct {
        for (k, e) in kept.iter().enumerate() {
            let path = trace_path(dir, k as u32);
            if wanted == Traces::IfPresent && !path.is_file() {
                continue;
            }
            let rows = if path.is_file() { rows_digest(&path)? } else { [0; 32] };
            if rows != e.rows {
                let what = if path.is_file() { "its rows are not those the digest chain names (edited or damaged)" } else { "missing" };
                return Err(CliError::resume(&path, format!("trial {k}: {what}")));
            }
        }
        return Ok(None);
    }
    let path = dir.join("trace.csv");
    if !path.is_file() {
        if let Some(k) = kept.iter().position(|e| e.rows != [0; 32]).filter(|_| wanted == Traces::All) {
            return Err(CliError::resume(&path, format!("missing, but the digest chain has trial {k}'s rows")));
        }
        return Ok(None);
    }
    let bad = |e: quadhil_sim::FileError| CliError::resume(&path, strip(&e.to_string(), &path));
    let say = |e: String| CliError::resume(&path, e);
    let mut lines = Lines::open(&path).map_err(bad)?;
    if lines.next_line().map_err(bad)?.is_none() {
        return Ok(Some(0));
    }
    let mut cut = lines.offset;
    let mut trial = 0u32;
    let mut rows = RowsDigest::default();
    let close = |trial: u32, rows: &mut RowsDigest| -> Result<(), CliError> {
        match kept.get(trial as usize) {
            Some(e) if rows.take() == e.rows => Ok(()),
            Some(_) => Err(CliError::resume(&path, format!("trial {trial}: its rows are not those the digest chain names (edited or damaged)"))),
            None => Ok(()),
        }
    };
    loop {
        let at = lines.offset;
        let Some(Line { number, text, complete }) = lines.next_line().map_err(bad)? else { break };
        let Some(k) = text.split(',').next().and_then(|t| t.parse::<u32>().ok()) else {
            if !complete {
                break;
            }
            return Err(say(format!("line {number}: not a trace row")));
        };
        if k < trial {
            return Err(say(format!("line {number}: trial {k} after trial {trial}")));
        }
        while trial < k {
            close(trial, &mut rows)?;
            trial += 1;
        }
        if k as usize >= kept.len() {
            cut = at;
            break;
        }
        if !complete {
            return Err(say(format!("line {number}: trial {k}'s last row is cut short")));
        }
        rows.add(text);
        cut = lines.offset;
    }
    while (trial as usize) < kept.len() {
        close(trial, &mut rows)?;
        trial += 1;
    }
    Ok(Some(cut))
}

/// SHA-256 of a trace file's rows (everything after its header), as `TraceFile` wrote them.
fn rows_digest(path: &Path) -> Result<[u8; 32], CliError> {
    let bad = |e: quadhil_sim::FileError| CliError::resume(path, strip(&e.to_string(), path));
    let mut lines = Lines::open(path).map_err(bad)?;
    let mut rows = RowsDigest::default();
    if lines.next_line().map_err(bad)?.is_some() {
        while let Some(Line { text, complete, .. }) = lines.next_line().map_err(bad)? {
            if !complete {
                // A cut last row cannot match what the chain names (it names whole rows).
                return Ok([0xff; 32]);
            }
            rows.add(text);
        }
    }
    Ok(rows.take())
}

/// Cuts `dir` back to `point`: what the unfinished trial left goes, the tables are rebuilt from
/// the verified metrics, and the complete trials' per-iteration traces are restored from
/// trace.csv (a launcher that died wrote none).
pub fn cut(setup: &Setup, dir: &Path, point: &Point) -> Result<(), CliError> {
    let start = &point.start;
    let mut file = IterationsFile::create(dir)?;
    for m in &start.metrics {
        file.add(m)?;
    }
    let set_len = |name: &str, len: u64| -> Result<(), CliError> {
        let path = dir.join(name);
        let f = std::fs::OpenOptions::new().write(true).open(&path).map_err(|e| CliError::file(&path, e))?;
        f.set_len(len).map_err(|e| CliError::file(&path, e))
    };
    if let Some(len) = point.trace_csv_len {
        set_len("trace.csv", len)?;
    }
    if dir.join(CHAIN).is_file() {
        set_len(CHAIN, point.chain_len)?;
    }
    for (trial, path) in traces(dir) {
        if trial >= start.trials || setup.scenario.transport.kind != TransportKind::Direct {
            std::fs::remove_file(&path).map_err(|e| CliError::file(&path, e))?;
        }
    }
    if setup.scenario.transport.kind != TransportKind::Direct {
        super::modes::split_trace(setup, dir, 0)?;
    }
    for stale in STALE {
        let _ = std::fs::remove_file(dir.join(stale));
    }
    if start.trials == 0 {
        let _ = std::fs::remove_file(dir.join(LEARNING));
    }
    Ok(())
}

/// Clears `dir` of everything an earlier run there left, for a fresh one.
pub fn clean(dir: &Path) -> Result<(), CliError> {
    for name in ["iterations.csv", "trace.csv", CHAIN, LEARNING].iter().chain(STALE.iter()) {
        let path = dir.join(name);
        match std::fs::remove_file(&path) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(CliError::file(&path, e)),
        }
    }
    for sub in ["traces", "plots"] {
        let path = dir.join(sub);
        if path.is_dir() {
            std::fs::remove_dir_all(&path).map_err(|e| CliError::file(&path, e))?;
        }
    }
    Ok(())
}
