//! What learning needs to continue a run after its last complete trial (`quadhil resume`), in
//! one compact file, `learning.bin`, rewritten atomically after every trial and verified
//! whole when read back:
//!
//! | bytes | what |
//! |---|---|
//! | 0..8 | magic `QHLEARN2` (the 2 is the format version) |
//! | 8..40 | SHA-256 scenario digest (`Scenario::digest`) the inputs belong to |
//! | 40..44 | trials completed K, u32 little-endian |
//! | 44..52 | steps per trial N, u64 little-endian |
//! | 52.. | the learned input of channels x, y, z, psi, theta, phi: 6 x N f64 little-endian |
//! | then | the K trials' metrics: per trial its number (u32) and max, RMS, time of max (18 f64) |
//! | last 32 | SHA-256 of every byte before it |
//!
//! The checksum finds damage and edits (a changed trial count, a changed value); it is no
//! signature (anyone can recompute it). The metrics are what iterations.csv and summary.json
//! are rebuilt from on resume.

use crate::error::FileError;
use quadhil_controller::learning::TrialMetrics;
use sha2::{Digest, Sha256};
use std::io::Read;
use std::path::{Path, PathBuf};

const MAGIC: &[u8; 8] = b"QHLEARN2";
const HEADER: usize = 52;
/// One trial's metrics: its number and 18 values.
const METRICS_BYTES: usize = 4 + 18 * 8;
const CHECKSUM: usize = 32;

#[derive(Clone, Debug, PartialEq)]
pub struct Checkpoint {
    pub scenario_digest: [u8; 32],
    pub trials: u32,
    pub learned: [Vec<f64>; 6],
    /// The metrics of trials 0..trials, in order.
    pub metrics: Vec<TrialMetrics>,
}

impl Checkpoint {
    pub fn encode(&self) -> Vec<u8> {
        let steps = self.learned[0].len();
        let mut out = Vec::with_capacity(HEADER + 6 * steps * 8 + self.metrics.len() * METRICS_BYTES + CHECKSUM);
        out.extend_from_slice(MAGIC);
        out.extend_from_slice(&self.scenario_digest);
        out.extend_from_slice(&self.trials.to_le_bytes());
        out.extend_from_slice(&(steps as u64).to_le_bytes());
        for channel in &self.learned {
            for v in channel {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
        for m in &self.metrics {
            out.extend_from_slice(&m.trial.to_le_bytes());
            for v in m.max_abs.iter().chain(&m.rms).chain(&m.max_at) {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
        let sum: [u8; 32] = Sha256::digest(&out).into();
        out.extend_from_slice(&sum);
        out
    }

    /// The size of a checkpoint of `steps` steps after `trials` trials.
    fn size(steps: usize, trials: u32) -> Option<usize> {
        steps.checked_mul(48)?.checked_add(HEADER)?.checked_add((trials as usize).checked_mul(METRICS_BYTES)?)?.checked_add(CHECKSUM)
    }

    /// Reads `bytes` back, refusing anything that is not exactly an intact checkpoint of `steps`
    /// steps with finite inputs and one metrics record per trial, in order.
    pub fn decode(bytes: &[u8], steps: usize) -> Result<Checkpoint, FileError> {
        Checkpoint::decode_bytes(bytes, steps).map_err(|reason| FileError::content("learning.bin", None, reason))
    }

    fn decode_bytes(bytes: &[u8], steps: usize) -> Result<Checkpoint, String> {
        if bytes.len() < HEADER + CHECKSUM || &bytes[..8] != MAGIC {
            let old = bytes.starts_with(b"QHLEARN1");
            return Err(if old {
                "a checkpoint of an older quadhil (format 1, without metrics and checksum): it cannot be verified".into()
            } else {
                "not a quadhil learning checkpoint (bad magic or too short)".into()
            });
        }
        let (body, sum) = bytes.split_at(bytes.len() - CHECKSUM);
        if Sha256::digest(body).as_slice() != sum {
            return Err("the checksum does not match its contents: the file was damaged or edited".into());
        }
        let mut scenario_digest = [0u8; 32];
        scenario_digest.copy_from_slice(&body[8..40]);
        let trials = u32::from_le_bytes([body[40], body[41], body[42], body[43]]);
        let mut n = [0u8; 8];
        n.copy_from_slice(&body[44..52]);
        let stored = u64::from_le_bytes(n);
        if stored != steps as u64 {
            return Err(format!("the checkpoint is for trials of {stored} steps, the scenario has {steps}"));
        }
        let want = Checkpoint::size(steps, trials).ok_or("checkpoint size overflows")?;
        if bytes.len() != want {
            return Err(format!("the checkpoint has {} bytes, {want} expected for {steps} steps after {trials} trials", bytes.len()));
        }
        let f64_at = |at: usize| {
            let mut b = [0u8; 8];
            b.copy_from_slice(&body[at..at + 8]);
            f64::from_le_bytes(b)
        };
        let mut learned: [Vec<f64>; 6] = std::array::from_fn(|_| Vec::with_capacity(steps));
        for i in 0..6 * steps {
            let v = f64_at(HEADER + 8 * i);
            if !v.is_finite() {
                return Err(format!("learned input {} of channel {} is not finite", i % steps, i / steps));
            }
            learned[i / steps].push(v);
        }
        let at = HEADER + 48 * steps;
        let mut metrics = Vec::with_capacity(trials as usize);
        for k in 0..trials as usize {
            let base = at + k * METRICS_BYTES;
            let trial = u32::from_le_bytes([body[base], body[base + 1], body[base + 2], body[base + 3]]);
            if trial as usize != k {
                return Err(format!("metrics record {k} is of trial {trial}"));
            }
            let six = |part: usize| std::array::from_fn(|c| f64_at(base + 4 + 8 * (6 * part + c)));
            metrics.push(TrialMetrics { trial, max_abs: six(0), rms: six(1), max_at: six(2) });
        }
        Ok(Checkpoint { scenario_digest, trials, learned, metrics })
    }

    /// Writes to a temporary file and renames it over `path`: a crash leaves the old one.
    pub fn write(&self, path: &Path) -> Result<(), FileError> {
        let tmp = path.with_extension("bin.partial");
        std::fs::write(&tmp, self.encode()).map_err(|e| FileError::io("cannot write", &tmp, e))?;
        std::fs::rename(&tmp, path).map_err(|e| FileError::io("cannot replace", path, e))
    }

    /// Reads and verifies `path`; a file larger than any checkpoint of `steps` steps (at most
    /// `max_trials` trials) is refused before it is read.
    pub fn read(path: &Path, steps: usize, max_trials: u32) -> Result<Checkpoint, FileError> {
        let fail = |reason: String| FileError::content(path.display(), None, reason);
        let limit = Checkpoint::size(steps, max_trials).ok_or_else(|| fail("checkpoint size overflows".into()))?;
        let file = std::fs::File::open(path).map_err(|e| FileError::io("cannot read", path, e))?;
        let len = file.metadata().map_err(|e| FileError::io("cannot read", path, e))?.len();
        if len > limit as u64 {
            return Err(fail(format!("{len} bytes, more than a checkpoint of this scenario can have ({limit})")));
        }
        let mut bytes = Vec::with_capacity(len as usize);
        file.take(limit as u64).read_to_end(&mut bytes).map_err(|e| FileError::io("cannot read", path, e))?;
        Checkpoint::decode_bytes(&bytes, steps).map_err(fail)
    }
}

/// Where the learner writes its checkpoint, and for which scenario.
#[derive(Clone, Debug)]
pub struct CheckpointFile {
    pub path: PathBuf,
    pub scenario_digest: [u8; 32],
}

#[cfg(test)]
mod tests {
    use super::*;

    fn metrics(k: u32) -> TrialMetrics {
        TrialMetrics { trial: k, max_abs: [f64::from(k) + 0.5; 6], max_at: [1.0; 6], rms: [0.25; 6] }
    }

    #[test]
    fn a_checkpoint_round_trips_and_damage_is_refused() -> Result<(), FileError> {
        let c = Checkpoint {
            scenario_digest: [9; 32],
            trials: 2,
            learned: std::array::from_fn(|k| (0..5).map(|j| (k * 10 + j) as f64 * 0.5).collect()),
            metrics: vec![metrics(0), metrics(1)],
        };
        let bytes = c.encode();
        assert_eq!(bytes.len(), 52 + 6 * 5 * 8 + 2 * 148 + 32);
        assert_eq!(Checkpoint::decode(&bytes, 5)?, c);
        assert!(Checkpoint::decode(&bytes, 4).unwrap_err().to_string().contains("5 steps"));
        assert!(Checkpoint::decode(&bytes[..bytes.len() - 1], 5).is_err());
        // Any changed byte, the trial count among them, breaks the checksum.
        for at in [40, 60, bytes.len() - 40, bytes.len() - 1] {
            let mut bad = bytes.clone();
            bad[at] ^= 1;
            assert!(Checkpoint::decode(&bad, 5).unwrap_err().to_string().contains("checksum"), "byte {at}");
        }
        assert!(Checkpoint::decode(b"QHLEARN1 and some more bytes than a header has, say fifty-two or so!!", 5).unwrap_err().to_string().contains("older"));
        Ok(())
    }
}
