//! What learning needs to continue a run after its last complete trial (`quadhil resume`), in
//! one compact file, `learning.bin`, rewritten atomically after every trial:
//!
//! | bytes | what |
//! |---|---|
//! | 0..8 | magic `QHLEARN1` (the 1 is the format version) |
//! | 8..40 | SHA-256 scenario digest (`Scenario::digest`) the inputs belong to |
//! | 40..44 | trials completed, u32 little-endian |
//! | 44..52 | steps per trial N, u64 little-endian |
//! | 52.. | the learned input of channels x, y, z, psi, theta, phi: 6 x N f64 little-endian |

use std::path::{Path, PathBuf};

const MAGIC: &[u8; 8] = b"QHLEARN1";
const HEADER: usize = 52;

#[derive(Clone, Debug, PartialEq)]
pub struct Checkpoint {
    pub scenario_digest: [u8; 32],
    pub trials: u32,
    pub learned: [Vec<f64>; 6],
}

impl Checkpoint {
    pub fn encode(&self) -> Vec<u8> {
        let steps = self.learned[0].len();
        let mut out = Vec::with_capacity(HEADER + 6 * steps * 8);
        out.extend_from_slice(MAGIC);
        out.extend_from_slice(&self.scenario_digest);
        out.extend_from_slice(&self.trials.to_le_bytes());
        out.extend_from_slice(&(steps as u64).to_le_bytes());
        for channel in &self.learned {
            for v in channel {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
        out
    }

    /// Reads `bytes` back, refusing anything that is not exactly a checkpoint of `steps` steps
    /// with finite inputs.
    pub fn decode(bytes: &[u8], steps: usize) -> Result<Checkpoint, String> {
        if bytes.len() < HEADER || &bytes[..8] != MAGIC {
            return Err("not a quadhil learning checkpoint (bad magic or too short)".into());
        }
        let mut scenario_digest = [0u8; 32];
        scenario_digest.copy_from_slice(&bytes[8..40]);
        let trials = u32::from_le_bytes([bytes[40], bytes[41], bytes[42], bytes[43]]);
        let mut n = [0u8; 8];
        n.copy_from_slice(&bytes[44..52]);
        let stored = u64::from_le_bytes(n);
        if stored != steps as u64 {
            return Err(format!("the checkpoint is for trials of {stored} steps, the scenario has {steps}"));
        }
        let want = steps.checked_mul(48).and_then(|b| b.checked_add(HEADER)).ok_or("checkpoint size overflows")?;
        if bytes.len() != want {
            return Err(format!("the checkpoint has {} bytes, {want} expected for {steps} steps", bytes.len()));
        }
        let mut learned: [Vec<f64>; 6] = std::array::from_fn(|_| Vec::with_capacity(steps));
        for (i, chunk) in bytes[HEADER..].chunks_exact(8).enumerate() {
            let mut b = [0u8; 8];
            b.copy_from_slice(chunk);
            let v = f64::from_le_bytes(b);
            if !v.is_finite() {
                return Err(format!("learned input {} of channel {} is not finite", i % steps, i / steps));
            }
            learned[i / steps].push(v);
        }
        Ok(Checkpoint { scenario_digest, trials, learned })
    }

    /// Writes to a temporary file and renames it over `path`: a crash leaves the old one.
    pub fn write(&self, path: &Path) -> Result<(), String> {
        let tmp = path.with_extension("bin.partial");
        std::fs::write(&tmp, self.encode()).map_err(|e| format!("{}: {e}", tmp.display()))?;
        std::fs::rename(&tmp, path).map_err(|e| format!("{}: {e}", path.display()))
    }

    pub fn read(path: &Path, steps: usize) -> Result<Checkpoint, String> {
        let bytes = std::fs::read(path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
        Checkpoint::decode(&bytes, steps).map_err(|e| format!("{}: {e}", path.display()))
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

    #[test]
    fn a_checkpoint_round_trips_and_damage_is_refused() -> Result<(), String> {
        let c = Checkpoint { scenario_digest: [9; 32], trials: 3, learned: std::array::from_fn(|k| (0..5).map(|j| (k * 10 + j) as f64 * 0.5).collect()) };
        let bytes = c.encode();
        assert_eq!(bytes.len(), 52 + 6 * 5 * 8);
        assert_eq!(Checkpoint::decode(&bytes, 5)?, c);
        assert!(Checkpoint::decode(&bytes, 4).unwrap_err().contains("5 steps"));
        assert!(Checkpoint::decode(&bytes[..bytes.len() - 1], 5).is_err());
        let mut bad = bytes.clone();
        bad[60..68].copy_from_slice(&f64::NAN.to_le_bytes());
        assert!(Checkpoint::decode(&bad, 5).unwrap_err().contains("not finite"));
        assert!(Checkpoint::decode(b"QHLEARN", 5).is_err());
        Ok(())
    }
}
