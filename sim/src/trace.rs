//! What a run records, in files any tool can read back by column name:
//! - the trace digest: SHA-256 over every sample's f64 bits (time, the 16 true outputs, the 16
//!   measured ones, the 4 commands), so runs over different transports compare bit for bit;
//! - trace CSV (`trial,step,time`, the output record's columns, the same with `_m` for what the
//!   sensors measured, the command's), every n-th sample and each trial's final one (the state
//!   after its last step, NaN for the command none follows);
//! - the per-trial metrics CSV.
//!
//! The CSV reader here is the one every reader of these files uses.

use crate::error::FileError;
use crate::instrument::Sample;
use quadhil_controller::learning::{TrialMetrics, CHANNELS};
use quadrotor::outputs::{PlantOutputs, COMMAND_COLUMNS};
use sha2::{Digest, Sha256};
use std::fmt::Write as _;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

/// The trace digest: per trial, SHA-256 over the little-endian bits of each sample's f64
/// values (time, the 16 outputs, the 16 measured, the 4 commands) in order, the final sample's
/// without a command; the run's digest chains the trials,
/// chain_k = SHA-256(chain_{k-1} || digest of trial k), chain_{-1} = 32 zero bytes. Chained so
/// that a resumed run continues it from the chain of its last complete trial.
#[derive(Clone, Default)]
pub struct TraceDigest {
    chain: [u8; 32],
    /// Completed (chained) trials.
    trials: u32,
    /// The trial being hashed, and its hash so far.
    open: Option<(u32, Sha256)>,
}

impl TraceDigest {
    /// A digest that continues after `trials` complete trials whose chain is `chain`.
    pub fn resume(trials: u32, chain: [u8; 32]) -> TraceDigest {
        TraceDigest { chain, trials, open: None }
    }

    pub fn add(&mut self, trial: u32, time: f64, sample: &Sample, command: &[f64; 4]) {
        self.add_state(trial, time, sample);
        self.add_command(command);
    }

    /// The first part of a sample; `add_command` completes it (same bytes as `add`). A sample of
    /// a new trial closes the previous one.
    pub fn add_state(&mut self, trial: u32, time: f64, sample: &Sample) {
        if self.open.as_ref().is_some_and(|(t, _)| *t != trial) {
            self.end_trial();
        }
        let (_, h) = self.open.get_or_insert_with(|| (trial, Sha256::new()));
        // One update of the whole state: the hash's per-call bookkeeping, paid for each of 33
        // values, cost as much as the compression itself.
        let mut bytes = [0u8; 8 * (1 + 2 * PlantOutputs::LEN)];
        let values = std::iter::once(time).chain(sample.truth.to_array()).chain(sample.measured.to_array());
        for (chunk, v) in bytes.chunks_exact_mut(8).zip(values) {
            chunk.copy_from_slice(&v.to_le_bytes());
        }
        h.update(bytes);
    }

    pub fn add_command(&mut self, command: &[f64; 4]) {
        if let Some((_, h)) = self.open.as_mut() {
            let mut bytes = [0u8; 32];
            for (chunk, v) in bytes.chunks_exact_mut(8).zip(command) {
                chunk.copy_from_slice(&v.to_le_bytes());
            }
            h.update(bytes);
        }
    }

    /// Trials closed into the chain.
    pub fn trials(&self) -> u32 {
        self.trials
    }

    /// Closes the open trial into the chain; the chain and the number of trials in it.
    pub fn end_trial(&mut self) -> (u32, [u8; 32]) {
        if let Some((_, h)) = self.open.take() {
            self.chain = chain(&self.chain, &h.finalize().into());
            self.trials += 1;
        }
        (self.trials, self.chain)
    }

    /// The run's digest: the chain with the open trial, if any, closed into it.
    pub fn hex(&self) -> String {
        let chain = match &self.open {
            Some((_, h)) => chain(&self.chain, &h.clone().finalize().into()),
            None => self.chain,
        };
        hex(&chain)
    }
}

fn chain(previous: &[u8; 32], trial: &[u8; 32]) -> [u8; 32] {
    let mut h = Sha256::new();
    h.update(previous);
    h.update(trial);
    h.finalize().into()
}

pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// The 32 bytes of a 64-digit hex string.
pub fn unhex(text: &str) -> Option<[u8; 32]> {
    let text = text.trim();
    if text.len() != 64 || !text.is_ascii() {
        return None;
    }
    let mut out = [0u8; 32];
    for (i, b) in out.iter_mut().enumerate() {
        *b = u8::from_str_radix(&text[2 * i..2 * i + 2], 16).ok()?;
    }
    Some(out)
}

/// The digest chain after each trial, one verified line per trial, appended as trials end: what
/// a resumed run needs of the plant's side, and what binds the run's files together
/// (docs/ARCHITECTURE.md, "Resume"). A line is
///
/// `TRIALS CHAIN ROWS JUDGEMENT ENTRY`
///
/// - TRIALS: trials complete after it (1 for the first line);
/// - CHAIN: the trace digest chain then (hex; the samples' digest, [`TraceDigest`]);
/// - ROWS: SHA-256 of the trial's trace rows exactly as written (each line with its newline;
///   `0` x 64 when no row was written);
/// - JUDGEMENT: the writer's judgement of the trial as a metrics row (`-` if none);
/// - ENTRY: SHA-256 of the previous line's ENTRY (32 zero bytes for the first) and of this
///   line's text before ENTRY, so an edited, reordered or dropped line is found.
///
/// It guards against damage and edits, not against a forger, who can recompute every hash
/// (there is no key).
pub struct ChainLog {
    path: std::path::PathBuf,
    last: [u8; 32],
}

/// One verified line of a digest chain log.
#[derive(Clone, Debug, PartialEq)]
pub struct ChainEntry {
    pub trials: u32,
    pub chain: [u8; 32],
    pub rows: [u8; 32],
    pub judgement: Option<TrialMetrics>,
    pub entry: [u8; 32],
}

/// The longest line a chain log may hold: a judgement row is about 450 bytes.
const MAX_CHAIN_LINE: usize = 4096;

/// Why a chain log cannot be trusted, with where.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ChainError {
    pub path: std::path::PathBuf,
    /// The line (1-based), 0 for the file as a whole.
    pub line: usize,
    pub reason: String,
}

impl std::fmt::Display for ChainError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.line == 0 {
            write!(f, "{}: {}", self.path.display(), self.reason)
        } else {
            write!(f, "{}:{}: {}", self.path.display(), self.line, self.reason)
        }
    }
}

impl std::error::Error for ChainError {}

fn entry_hash(previous: &[u8; 32], text: &str) -> [u8; 32] {
    let mut h = Sha256::new();
    h.update(previous);
    h.update(text.as_bytes());
    h.finalize().into()
}

fn line_text(trials: u32, chain: &[u8; 32], rows: &[u8; 32], judgement: Option<&TrialMetrics>) -> String {
    format!("{trials} {} {} {}", hex(chain), hex(rows), judgement.map_or_else(|| "-".to_string(), metrics_row))
}

impl ChainLog {
    /// A new log (the run's first trial comes next).
    pub fn new(path: &Path) -> ChainLog {
        ChainLog { path: path.to_path_buf(), last: [0; 32] }
    }

    /// A log that goes on after the verified entry `last` (a resumed run).
    pub fn continuing(path: &Path, last: Option<&ChainEntry>) -> ChainLog {
        ChainLog { path: path.to_path_buf(), last: last.map_or([0; 32], |e| e.entry) }
    }

    pub fn append(&mut self, trials: u32, chain: &[u8; 32], rows: &[u8; 32], judgement: Option<&TrialMetrics>) -> Result<(), FileError> {
        let text = line_text(trials, chain, rows, judgement);
        let entry = entry_hash(&self.last, &text);
        let mut f = std::fs::OpenOptions::new().create(true).append(true).open(&self.path).map_err(|e| FileError::io("cannot append to", &self.path, e))?;
        writeln!(f, "{text} {}", hex(&entry)).and_then(|()| f.sync_data()).map_err(|e| FileError::io("cannot write", &self.path, e))?;
        self.last = entry;
        Ok(())
    }

    /// Reads and verifies a log: every entry in order, each bound to the one before. A last
    /// line cut mid-write (no newline) is left out; any other damage ends the verified part,
    /// and is returned with it (what a resume after that point must refuse). Streams the
    /// file: each line is at most [`MAX_CHAIN_LINE`] bytes.
    pub fn verify(path: &Path) -> Result<(Vec<ChainEntry>, Option<ChainError>), ChainError> {
        use std::io::BufRead;
        let whole = |reason: String| ChainError { path: path.to_path_buf(), line: 0, reason };
        let file = match std::fs::File::open(path) {
            Ok(f) => f,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok((vec![], None)),
            Err(e) => return Err(whole(format!("cannot read: {e}"))),
        };
        let mut reader = std::io::BufReader::new(file);
        let mut entries: Vec<ChainEntry> = Vec::new();
        let mut buf = Vec::new();
        for number in 1.. {
            buf.clear();
            let n = std::io::Read::take(&mut reader, MAX_CHAIN_LINE as u64 + 1).read_until(b'\n', &mut buf).map_err(|e| whole(format!("cannot read: {e}")))?;
            if n == 0 {
                break;
            }
            let bad = |reason: String| Some(ChainError { path: path.to_path_buf(), line: number, reason });
            if buf.last() != Some(&b'\n') {
                if n > MAX_CHAIN_LINE {
                    return Ok((entries, bad(format!("a line of more than {MAX_CHAIN_LINE} bytes"))));
                }
                // Cut mid-write: what a killed plant leaves. Nothing after it.
                break;
            }
            let previous = entries.last().map_or([0; 32], |e| e.entry);
            match parse_entry(&buf[..buf.len() - 1], &previous, entries.len() as u32 + 1) {
                Ok(e) => entries.push(e),
                Err(reason) => return Ok((entries, bad(reason))),
            }
        }
        Ok((entries, None))
    }
}

fn parse_entry(line: &[u8], previous: &[u8; 32], expected: u32) -> Result<ChainEntry, String> {
    let line = std::str::from_utf8(line).map_err(|_| "not text".to_string())?;
    let (text, entry) = line.rsplit_once(' ').ok_or("not a digest chain line (TRIALS CHAIN ROWS JUDGEMENT ENTRY)")?;
    let fields: Vec<&str> = text.split(' ').collect();
    let [trials, chain, rows, judgement] = fields[..] else {
        return Err(format!("{} fields, a digest chain line has 5 (written by an older quadhil?)", fields.len() + 1));
    };
    let trials: u32 = trials.parse().map_err(|_| format!("trial count {trials:?} is not a number"))?;
    if trials != expected {
        return Err(format!("says {trials} trials where {expected} were due"));
    }
    let digest = |name: &str, v: &str| unhex(v).ok_or_else(|| format!("trial {}: {name} is not 64 hex digits", trials - 1));
    let (chain, rows, entry) = (digest("the chain", chain)?, digest("the rows' digest", rows)?, digest("the entry", entry)?);
    if entry_hash(previous, text) != entry {
        return Err(format!("trial {}: the entry does not match its line and the line before (the file was edited)", trials - 1));
    }
    let judgement = match judgement {
        "-" => None,
        row => Some(parse_metrics_row(row).map_err(|e| format!("trial {}: judgement: {e}", trials - 1))?),
    };
    Ok(ChainEntry { trials, chain, rows, judgement, entry })
}

/// A metrics row (`metrics_row`) read back.
pub fn parse_metrics_row(row: &str) -> Result<TrialMetrics, FileError> {
    let bad = |why: String| FileError::content("a metrics row", None, why);
    let mut fields = row.split(',');
    let trial = fields.next().and_then(|t| t.parse::<u32>().ok()).ok_or_else(|| bad("no trial number".into()))?;
    let values: Vec<f64> = fields.map(|v| v.parse::<f64>().map_err(|_| bad(format!("{v:?} is not a number")))).collect::<Result<_, _>>()?;
    if values.len() != 18 {
        return Err(bad(format!("{} values, a metrics row has 18", values.len())));
    }
    let six = |k: usize| std::array::from_fn(|c| values[6 * k + c]);
    Ok(TrialMetrics { trial, max_abs: six(0), rms: six(1), max_at: six(2) })
}

/// SHA-256 of a trial's trace rows as they are written, for the chain log.
#[derive(Clone, Default)]
pub struct RowsDigest(Option<Sha256>);

impl RowsDigest {
    pub fn add(&mut self, line: &str) {
        let h = self.0.get_or_insert_with(Sha256::new);
        h.update(line.as_bytes());
        h.update(b"\n");
    }

    /// The rows' digest so far (32 zero bytes for none), and a fresh start.
    pub fn take(&mut self) -> [u8; 32] {
        self.0.take().map_or([0; 32], |h| h.finalize().into())
    }
}

/// The suffix of a measured column: `x_m` is what the sensors reported of `x`.
pub const MEASURED_SUFFIX: &str = "_m";

/// The trace CSV header: trial, step, time, the true outputs' columns, the measured ones
/// (`_m`), the command's.
pub fn csv_header() -> String {
    let mut h = String::from("trial,step,time");
    for c in PlantOutputs::columns() {
        let _ = write!(h, ",{c}");
    }
    for c in PlantOutputs::columns() {
        let _ = write!(h, ",{c}{MEASURED_SUFFIX}");
    }
    for c in COMMAND_COLUMNS {
        let _ = write!(h, ",{c}");
    }
    h
}

pub struct TraceWriter {
    csv: Option<BufWriter<File>>,
    /// The CSV's path (for errors).
    path: std::path::PathBuf,
    chain_log: Option<ChainLog>,
    /// The CSV rows of the open trial, for its chain entry.
    rows: RowsDigest,
    decimation: u64,
    pub digest: TraceDigest,
    pub samples: u64,
    /// A sample whose state is recorded and whose command is not yet.
    awaiting_command: bool,
    /// Its CSV line so far, when the sample is one of the decimated ones.
    line: Option<String>,
    /// Whether the CSV has the `command_step` column (a free-running plant's trace: which
    /// step's command was applied), its header is still to be written, and this sample's value.
    command_steps: bool,
    header_due: bool,
    applied: i64,
}

/// The trace column a free-running plant adds: the step the applied command was computed for
/// (the sample's own step when it came in time, an earlier one when it was late, -1 for the
/// trial's start rotor speeds). Not part of the digest: the command values are.
pub const COMMAND_STEP_COLUMN: &str = "command_step";

impl TraceWriter {
    pub fn new(path: Option<&Path>, decimation: u32) -> Result<Self, FileError> {
        let csv = match path {
            Some(p) => {
                if let Some(dir) = p.parent().filter(|d| !d.as_os_str().is_empty()) {
                    std::fs::create_dir_all(dir).map_err(|e| FileError::io("cannot create", dir, e))?;
                }
                let f = File::create(p).map_err(|e| FileError::io("cannot create trace", p, e))?;
                Some(BufWriter::new(f))
            }
            None => None,
        };
        Ok(TraceWriter {
            csv,
            path: path.map(Path::to_path_buf).unwrap_or_default(),
            chain_log: None,
            rows: RowsDigest::default(),
            decimation: u64::from(decimation.max(1)),
            digest: TraceDigest::default(),
            samples: 0,
            awaiting_command: false,
            line: None,
            command_steps: false,
            header_due: true,
            applied: 0,
        })
    }

    /// Adds the [`COMMAND_STEP_COLUMN`] to a new trace (before anything is recorded).
    pub fn with_command_steps(mut self) -> Self {
        self.command_steps = self.header_due;
        self
    }

    /// The step the coming command was computed for (only written with `with_command_steps`).
    pub fn record_applied(&mut self, step: i64) {
        self.applied = step;
    }

    fn write_header(&mut self) -> Result<(), FileError> {
        if let (true, Some(w)) = (self.header_due, self.csv.as_mut()) {
            let extra = if self.command_steps { format!(",{COMMAND_STEP_COLUMN}") } else { String::new() };
            writeln!(w, "{}{extra}", csv_header()).map_err(|e| FileError::io("cannot write the header of", &self.path, e))?;
        }
        self.header_due = false;
        Ok(())
    }

    /// A trace that continues a run after `trials` complete trials: the CSV is appended to (a
    /// header first if it is new) and the digest continues the chain.
    pub fn resume(path: Option<&Path>, decimation: u32, trials: u32, chain: [u8; 32]) -> Result<Self, FileError> {
        let csv = match path {
            Some(p) if p.is_file() => {
                let f = std::fs::OpenOptions::new().append(true).open(p).map_err(|e| FileError::io("cannot append to trace", p, e))?;
                Some(BufWriter::new(f))
            }
            Some(p) => {
                return TraceWriter::new(Some(p), decimation).map(|mut w| {
                    w.digest = TraceDigest::resume(trials, chain);
                    w
                })
            }
            None => None,
        };
        Ok(TraceWriter {
            csv,
            path: path.map(Path::to_path_buf).unwrap_or_default(),
            chain_log: None,
            rows: RowsDigest::default(),
            decimation: u64::from(decimation.max(1)),
            digest: TraceDigest::resume(trials, chain),
            samples: 0,
            awaiting_command: false,
            line: None,
            command_steps: false,
            header_due: false,
            applied: 0,
        })
    }

    /// Appends the digest chain to `log` after each trial.
    pub fn log_chain(&mut self, log: ChainLog) {
        self.chain_log = Some(log);
    }

    /// The trial is over: the CSV is flushed and the digest chain closed, logged (if asked)
    /// with the digest of this trace's rows and the writer's `judgement` of the trial.
    pub fn end_trial(&mut self, judgement: Option<&TrialMetrics>) -> Result<(), FileError> {
        self.flush()?;
        let rows = self.rows.take();
        self.end_trial_with(&rows, judgement)
    }

    /// The same, for a trace whose rows someone else wrote (with their digest `rows`).
    pub fn end_trial_with(&mut self, rows: &[u8; 32], judgement: Option<&TrialMetrics>) -> Result<(), FileError> {
        let (trials, chain) = self.digest.end_trial();
        match &mut self.chain_log {
            Some(log) => log.append(trials, &chain, rows, judgement),
            None => Ok(()),
        }
    }

    pub fn record(&mut self, trial: u32, step: u64, time: f64, sample: &Sample, command: &[f64; 4]) -> Result<(), FileError> {
        self.record_state(trial, step, time, sample)?;
        self.record_command(command)
    }

    /// The state half of a sample. The plant records it after publishing the state, while the
    /// controller computes, so the digest and the CSV formatting stay off the lockstep's path.
    pub fn record_state(&mut self, trial: u32, step: u64, time: f64, sample: &Sample) -> Result<(), FileError> {
        if self.awaiting_command {
            return Err(FileError::Order(format!("trace: state of trial {trial}, step {step} recorded before the previous sample's command")));
        }
        self.digest.add_state(trial, time, sample);
        self.awaiting_command = true;
        self.line = match self.csv {
            Some(_) if step.is_multiple_of(self.decimation) => {
                let mut line = format!("{trial},{step},{time:?}");
                for v in sample.truth.to_array().iter().chain(&sample.measured.to_array()) {
                    let _ = write!(line, ",{v:?}");
                }
                Some(line)
            }
            _ => None,
        };
        Ok(())
    }

    /// The sample after a trial's last step, which no command follows: the metrics judge it, so
    /// the trace keeps it, whatever the decimation, with NaN where a command would be (the
    /// digest hashes its state alone). Not counted in `samples` (the steps flown).
    pub fn record_final(&mut self, trial: u32, step: u64, time: f64, sample: &Sample) -> Result<(), FileError> {
        if self.awaiting_command {
            return Err(FileError::Order(format!("trace: final state of trial {trial} recorded before the previous sample's command")));
        }
        self.digest.add_state(trial, time, sample);
        if self.csv.is_some() {
            let mut line = format!("{trial},{step},{time:?}");
            for v in sample.truth.to_array().iter().chain(&sample.measured.to_array()) {
                let _ = write!(line, ",{v:?}");
            }
            let missing = COMMAND_COLUMNS.len() + usize::from(self.command_steps);
            line.push_str(&",NaN".repeat(missing));
            self.write_header()?;
            if let Some(w) = self.csv.as_mut() {
                writeln!(w, "{line}").map_err(|e| FileError::io("cannot write", &self.path, e))?;
                self.rows.add(&line);
            }
        }
        Ok(())
    }

    /// Completes the sample `record_state` began.
    pub fn record_command(&mut self, command: &[f64; 4]) -> Result<(), FileError> {
        if !self.awaiting_command {
            return Err(FileError::Order("trace: a command recorded without its state".into()));
        }
        self.awaiting_command = false;
        self.digest.add_command(command);
        self.samples += 1;
        if let Some(mut line) = self.line.take() {
            for v in command {
                let _ = write!(line, ",{v:?}");
            }
            if self.command_steps {
                let _ = write!(line, ",{}", self.applied);
            }
            self.write_header()?;
            if let Some(w) = self.csv.as_mut() {
                writeln!(w, "{line}").map_err(|e| FileError::io("cannot write", &self.path, e))?;
                self.rows.add(&line);
            }
        }
        Ok(())
    }

    pub fn flush(&mut self) -> Result<(), FileError> {
        self.write_header()?;
        match self.csv.as_mut() {
            Some(w) => w.flush().map_err(|e| FileError::io("cannot write", &self.path, e)),
            None => Ok(()),
        }
    }
}

/// The metrics CSV header: trial, then max |e|, RMS e and the time of the max per channel.
pub fn metrics_header() -> String {
    let mut h = String::from("trial");
    for prefix in ["max", "rms", "t_max"] {
        for c in CHANNELS {
            let _ = write!(h, ",{prefix}_{c}");
        }
    }
    h
}

pub fn metrics_row(m: &TrialMetrics) -> String {
    let v: Vec<String> = m.max_abs.iter().chain(&m.rms).chain(&m.max_at).map(|x| format!("{x:?}")).collect();
    format!("{},{}", m.trial, v.join(","))
}

/// A CSV file of numbers read back by column name.
#[derive(Clone, Debug, PartialEq)]
pub struct Table {
    /// The file it was read from (for errors).
    pub origin: String,
    pub columns: Vec<String>,
    pub rows: Vec<Vec<f64>>,
    /// The line of a last row cut mid-write (no newline at its end, and incomplete), left out:
    /// what a killed run leaves behind.
    pub truncated: Option<usize>,
}

/// The longest line a CSV file of ours may have (a trace row is about 800 bytes).
pub const MAX_CSV_LINE: usize = 64 * 1024;

/// Reads a file line by line, each line at most [`MAX_CSV_LINE`] bytes: never more than one line
/// in memory, whatever the file's size.
pub struct Lines<R> {
    reader: R,
    origin: String,
    buf: Vec<u8>,
    /// The number of the line read last (1-based).
    pub number: usize,
    /// Bytes read so far: the offset where the next line starts.
    pub offset: u64,
}

impl Lines<std::io::BufReader<File>> {
    pub fn open(path: &Path) -> Result<Self, FileError> {
        let f = File::open(path).map_err(|e| FileError::io("cannot read", path, e))?;
        Ok(Lines::new(std::io::BufReader::with_capacity(1 << 16, f), &path.display().to_string()))
    }
}

impl<R: std::io::BufRead> Lines<R> {
    pub fn new(reader: R, origin: &str) -> Self {
        Lines { reader, origin: origin.to_string(), buf: Vec::new(), number: 0, offset: 0 }
    }

    /// The next line without its newline, its number, and whether it had one (a last line
    /// cut mid-write has not); None at the end.
    pub fn next_line(&mut self) -> Result<Option<Line<'_>>, FileError> {
        use std::io::BufRead;
        self.buf.clear();
        let n = std::io::Read::take(&mut self.reader, MAX_CSV_LINE as u64 + 1)
            .read_until(b'\n', &mut self.buf)
            .map_err(|e| FileError::io("cannot read", &self.origin, e))?;
        if n == 0 {
            return Ok(None);
        }
        self.number += 1;
        self.offset += n as u64;
        let complete = self.buf.last() == Some(&b'\n');
        if !complete && n > MAX_CSV_LINE {
            return Err(FileError::content(&self.origin, Some(self.number), format!("a line of more than {MAX_CSV_LINE} bytes")));
        }
        let text = if complete { &self.buf[..n - 1] } else { &self.buf[..] };
        let text = std::str::from_utf8(text).map_err(|_| FileError::content(&self.origin, Some(self.number), "not text"))?;
        Ok(Some(Line { number: self.number, text, complete }))
    }

    pub fn origin(&self) -> &str {
        &self.origin
    }
}

/// One line of a [`Lines`] reader.
pub struct Line<'a> {
    pub number: usize,
    pub text: &'a str,
    /// It ended with a newline (a last line cut mid-write did not).
    pub complete: bool,
}

/// Most rows a table is read into memory with (about 300 MB of a trace's 39 columns): beyond
/// it, readers decimate ([`Table::read_decimated`]) or stream ([`Lines`]).
pub const MAX_TABLE_ROWS: usize = 1_000_000;

impl Table {
    /// Parses `text` (from `origin`, named in errors with the line): a header, then rows of as
    /// many numbers. A malformed row is an error naming its line, except an unfinished last
    /// row, which is left out and reported in `truncated`.
    pub fn parse(text: &str, origin: &str) -> Result<Table, FileError> {
        Table::from_lines(&mut Lines::new(text.as_bytes(), origin), 1, MAX_TABLE_ROWS)
    }

    /// Reads a whole table; one of more than [`MAX_TABLE_ROWS`] rows is refused.
    pub fn read(path: &Path) -> Result<Table, FileError> {
        Table::from_lines(&mut Lines::open(path)?, 1, MAX_TABLE_ROWS)
    }

    /// Reads every row if there are at most `rows`, else every k-th (k = rows in the file /
    /// `rows`, rounded up) and the last: what a figure `rows` points wide can show, in memory
    /// of that size whatever the file's. Two passes over the file.
    pub fn read_decimated(path: &Path, rows: usize) -> Result<Table, FileError> {
        let mut lines = Lines::open(path)?;
        while lines.next_line()?.is_some() {}
        let data = lines.number.saturating_sub(1);
        let stride = data.div_ceil(rows.max(1)).max(1);
        Table::from_lines(&mut Lines::open(path)?, stride, rows.max(1) + 1)
    }

    fn from_lines<R: std::io::BufRead>(lines: &mut Lines<R>, stride: usize, max_rows: usize) -> Result<Table, FileError> {
        let origin = lines.origin().to_string();
        let Line { text: header, complete, .. } = lines.next_line()?.ok_or_else(|| FileError::content(&origin, None, "empty file, no header"))?;
        if header.trim().is_empty() {
            return Err(FileError::content(&origin, None, "empty file, no header"));
        }
        if !complete {
            return Err(FileError::content(&origin, Some(1), "the header is cut short (no end of line)"));
        }
        let columns: Vec<String> = header.split(',').map(|c| c.trim().to_string()).collect();
        let mut rows = Vec::new();
        let mut truncated = None;
        let mut last: Option<Vec<f64>> = None;
        let mut index = 0usize;
        while let Some(Line { number, text: line, complete }) = lines.next_line()? {
            let row = line
                .split(',')
                .map(|x| x.trim().parse::<f64>().map_err(|e| FileError::content(&origin, Some(number), e.to_string())))
                .collect::<Result<Vec<f64>, FileError>>()
                .and_then(|r| {
                    if r.len() == columns.len() {
                        Ok(r)
                    } else {
                        Err(FileError::content(&origin, Some(number), format!("{} values, the header has {} columns", r.len(), columns.len())))
                    }
                });
            match row {
                Ok(r) => {
                    if index.is_multiple_of(stride) {
                        if rows.len() >= max_rows {
                            return Err(FileError::content(&origin, None, format!("more than {max_rows} rows")));
                        }
                        rows.push(r);
                        last = None;
                    } else {
                        last = Some(r);
                    }
                    index += 1;
                }
                Err(_) if !complete => truncated = Some(number),
                Err(e) => return Err(e),
            }
        }
        // A decimated table ends where the file does.
        rows.extend(last);
        Ok(Table { origin, columns, rows, truncated })
    }

    /// The index of column `name`.
    pub fn column(&self, name: &str) -> Result<usize, FileError> {
        self.columns
            .iter()
            .position(|c| c == name)
            .ok_or_else(|| FileError::content(&self.origin, None, format!("no column {name:?} (columns: {})", self.columns.join(","))))
    }

    /// Indices of several columns, in the order asked.
    pub fn columns_of<'a>(&self, names: impl IntoIterator<Item = &'a str>) -> Result<Vec<usize>, FileError> {
        names.into_iter().map(|n| self.column(n)).collect()
    }
}

/// Reads a metrics CSV back (by column name).
pub fn read_metrics(path: &Path) -> Result<Vec<TrialMetrics>, FileError> {
    let t = Table::read(path)?;
    let at = |prefix: &str| t.columns_of(CHANNELS.iter().map(|c| format!("{prefix}_{c}")).collect::<Vec<_>>().iter().map(String::as_str));
    let (trial, max, rms, t_max) = (t.column("trial")?, at("max")?, at("rms")?, at("t_max")?);
    let six = |row: &[f64], idx: &[usize]| std::array::from_fn(|c| row[idx[c]]);
    Ok(t.rows.iter().map(|r| TrialMetrics { trial: r[trial] as u32, max_abs: six(r, &max), rms: six(r, &rms), max_at: six(r, &t_max) }).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn outputs(step: u64) -> Sample {
        Sample::exact(PlantOutputs::from_array(&std::array::from_fn(|i| step as f64 + i as f64 / 7.0)))
    }

    #[test]
    fn split_samples_give_the_same_digest_and_csv_as_whole_ones() -> Result<(), Box<dyn std::error::Error>> {
        let dir = std::env::temp_dir().join(format!("quadhil-trace-{}", std::process::id()));
        let (whole_path, split_path) = (dir.join("whole.csv"), dir.join("split.csv"));
        let mut whole = TraceWriter::new(Some(&whole_path), 2)?;
        let mut split = TraceWriter::new(Some(&split_path), 2)?;
        for step in 0..5u64 {
            let command = [100.0 + step as f64, 101.0, 102.0, 103.0];
            whole.record(0, step, step as f64 * 1e-3, &outputs(step), &command)?;
            split.record_state(0, step, step as f64 * 1e-3, &outputs(step))?;
            split.record_command(&command)?;
        }
        whole.flush()?;
        split.flush()?;
        assert_eq!(whole.digest.hex(), split.digest.hex());
        assert_eq!((whole.samples, split.samples), (5, 5));
        let read = |p: &Path| std::fs::read_to_string(p);
        let text = read(&whole_path)?;
        assert_eq!(text, read(&split_path)?);
        // Header plus steps 0, 2, 4, each with trial, step, time, 16 true and 16 measured outputs, 4 commands.
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 4);
        assert!(lines[1..].iter().all(|l| l.split(',').count() == 39));
        // Read back by name.
        let t = Table::parse(&text, "whole.csv")?;
        assert_eq!(t.rows[2][t.column("theta")?], outputs(4).truth.attitude[1]);
        assert_eq!(t.rows[2][t.column("theta_m")?], outputs(4).measured.attitude[1]);
        assert_eq!(t.rows[1][t.column("cmd1")?], 102.0);
        let _ = std::fs::remove_dir_all(&dir);
        Ok(())
    }

    #[test]
    fn the_final_sample_is_kept_whatever_the_decimation_with_no_command() -> Result<(), Box<dyn std::error::Error>> {
        let dir = std::env::temp_dir().join(format!("quadhil-trace-final-{}", std::process::id()));
        let path = dir.join("trace.csv");
        let mut with_final = TraceWriter::new(Some(&path), 2)?;
        let mut without = TraceWriter::new(None, 2)?;
        for step in 0..5u64 {
            with_final.record(0, step, step as f64 * 1e-3, &outputs(step), &[1.0; 4])?;
            without.record(0, step, step as f64 * 1e-3, &outputs(step), &[1.0; 4])?;
        }
        // Step 5 is not one of every 2nd: kept all the same, as the trial's last.
        with_final.record_final(0, 5, 5e-3, &outputs(5))?;
        with_final.flush()?;
        assert_eq!(with_final.samples, 5, "the steps flown; the final sample is no step");
        assert_ne!(with_final.digest.hex(), without.digest.hex(), "the digest covers the final state");
        let t = Table::read(&path)?;
        let last = t.rows.last().ok_or("no rows")?;
        assert_eq!((last[t.column("step")?], last[t.column("time")?]), (5.0, 5e-3));
        assert_eq!(last[t.column("x")?], outputs(5).truth.position[0]);
        assert!(COMMAND_COLUMNS.iter().all(|c| t.column(c).is_ok_and(|i| last[i].is_nan())));
        // A final state is a state: no second one before a command.
        assert!(with_final.record_state(1, 0, 0.0, &outputs(0)).is_ok());
        assert!(with_final.record_final(1, 5, 5e-3, &outputs(5)).is_err());
        let _ = std::fs::remove_dir_all(&dir);
        Ok(())
    }

    #[test]
    fn halves_out_of_order_are_an_error() -> Result<(), Box<dyn std::error::Error>> {
        let mut t = TraceWriter::new(None, 1)?;
        assert!(t.record_command(&[0.0; 4]).is_err());
        t.record_state(0, 0, 0.0, &Sample::default())?;
        assert!(t.record_state(0, 1, 1e-3, &Sample::default()).is_err());
        Ok(())
    }

    #[test]
    fn metrics_round_trip_through_their_csv_including_max_at() -> Result<(), Box<dyn std::error::Error>> {
        let m = TrialMetrics { trial: 3, max_abs: [1.0, 2.0, 3.0, 4.0, 5.0, 6.0], max_at: [0.5, 1.5, 2.5, 3.5, 4.5, 5.5], rms: [0.1; 6] };
        let text = format!("{}\n{}\n", metrics_header(), metrics_row(&m));
        let p = std::env::temp_dir().join(format!("quadhil-metrics-{}.csv", std::process::id()));
        std::fs::write(&p, text)?;
        assert_eq!(read_metrics(&p)?, vec![m]);
        let _ = std::fs::remove_file(&p);
        assert!(Table::parse("a,b\n1,2\n3\n", "x.csv").unwrap_err().to_string().contains("x.csv:3"));
        // A row cut mid-write at the end is left out and named; in the middle it is an error.
        let cut = Table::parse("a,b\n1,2\n3,4", "x.csv")?;
        assert_eq!((cut.rows.len(), cut.truncated), (2, None), "a complete last row without a newline is kept");
        let cut = Table::parse("a,b\n1,2\n3,", "x.csv")?;
        assert_eq!((cut.rows.len(), cut.truncated), (1, Some(3)));
        assert!(Table::parse("a,b\n1,\n3,4\n", "x.csv").unwrap_err().to_string().contains("x.csv:2"));
        assert!(Table::parse("a,", "x.csv").unwrap_err().to_string().contains("cut short"));
        Ok(())
    }
}
