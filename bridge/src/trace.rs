//! The plant's trace: every sample (time, 16 outputs, 4 commands) goes into a SHA-256 over the
//! f64 bits, so runs over different transports compare bit for bit; every n-th sample also goes
//! to a CSV file that is flushed after each trial and on any error.

use sha2::{Digest, Sha256};
use std::fs::File;
use std::fmt::Write as _;
use std::io::{BufWriter, Write};
use std::path::Path;

/// SHA-256 over the little-endian bits of each sample's f64 values, in order.
#[derive(Clone, Default)]
pub struct TraceDigest(Sha256);

impl TraceDigest {
    pub fn add(&mut self, time: f64, outputs: &[f64; 16], command: &[f64; 4]) {
        self.add_state(time, outputs);
        self.add_command(command);
    }

    /// The first part of a sample; `add_command` completes it (same bytes as `add`).
    pub fn add_state(&mut self, time: f64, outputs: &[f64; 16]) {
        self.0.update(time.to_le_bytes());
        for v in outputs {
            self.0.update(v.to_le_bytes());
        }
    }

    pub fn add_command(&mut self, command: &[f64; 4]) {
        for v in command {
            self.0.update(v.to_le_bytes());
        }
    }

    pub fn hex(&self) -> String {
        self.0.clone().finalize().iter().map(|b| format!("{b:02x}")).collect()
    }
}

pub const CSV_HEADER: &str = "trial,step,time,x,y,z,vx,vy,vz,phi,theta,psi,p,q,r,w1,w2,w3,w4,cmd1,cmd2,cmd3,cmd4";

pub struct TraceWriter {
    csv: Option<BufWriter<File>>,
    decimation: u64,
    pub digest: TraceDigest,
    pub samples: u64,
    /// A sample whose state is recorded and whose command is not yet.
    awaiting_command: bool,
    /// Its CSV line so far, when the sample is one of the decimated ones.
    line: Option<String>,
}

impl TraceWriter {
    pub fn new(path: Option<&Path>, decimation: u32) -> Result<Self, String> {
        let csv = match path {
            Some(p) => {
                if let Some(dir) = p.parent().filter(|d| !d.as_os_str().is_empty()) {
                    std::fs::create_dir_all(dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
                }
                let f = File::create(p).map_err(|e| format!("cannot create trace {}: {e}", p.display()))?;
                let mut w = BufWriter::new(f);
                writeln!(w, "{CSV_HEADER}").map_err(|e| format!("trace {}: {e}", p.display()))?;
                Some(w)
            }
            None => None,
        };
        Ok(TraceWriter { csv, decimation: u64::from(decimation.max(1)), digest: TraceDigest::default(), samples: 0, awaiting_command: false, line: None })
    }

    pub fn record(&mut self, trial: u32, step: u64, time: f64, outputs: &[f64; 16], command: &[f64; 4]) -> Result<(), String> {
        self.record_state(trial, step, time, outputs)?;
        self.record_command(command)
    }

    /// The state half of a sample. The plant records it after publishing the state, while the
    /// controller computes, so the digest and the CSV formatting stay off the lockstep's path.
    pub fn record_state(&mut self, trial: u32, step: u64, time: f64, outputs: &[f64; 16]) -> Result<(), String> {
        if self.awaiting_command {
            return Err(format!("trace: state of trial {trial}, step {step} recorded before the previous sample's command"));
        }
        self.digest.add_state(time, outputs);
        self.awaiting_command = true;
        self.line = match self.csv {
            Some(_) if step.is_multiple_of(self.decimation) => {
                let mut line = format!("{trial},{step},{time:?}");
                for v in outputs {
                    let _ = write!(line, ",{v:?}");
                }
                Some(line)
            }
            _ => None,
        };
        Ok(())
    }

    /// Completes the sample `record_state` began.
    pub fn record_command(&mut self, command: &[f64; 4]) -> Result<(), String> {
        if !self.awaiting_command {
            return Err("trace: a command recorded without its state".into());
        }
        self.awaiting_command = false;
        self.digest.add_command(command);
        self.samples += 1;
        if let (Some(w), Some(mut line)) = (self.csv.as_mut(), self.line.take()) {
            for v in command {
                let _ = write!(line, ",{v:?}");
            }
            writeln!(w, "{line}").map_err(|e| format!("trace write: {e}"))?;
        }
        Ok(())
    }

    pub fn flush(&mut self) -> Result<(), String> {
        match self.csv.as_mut() {
            Some(w) => w.flush().map_err(|e| format!("trace flush: {e}")),
            None => Ok(()),
        }
    }
}

pub const METRICS_HEADER: &str = "trial,max_x,max_y,max_z,max_psi,max_theta,max_phi,rms_x,rms_y,rms_z,rms_psi,rms_theta,rms_phi";

pub fn metrics_row(m: &quadhil_controller::learning::TrialMetrics) -> String {
    let v: Vec<String> = m.max_abs.iter().chain(&m.rms).map(|x| format!("{x:?}")).collect();
    format!("{},{}", m.trial, v.join(","))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn split_samples_give_the_same_digest_and_csv_as_whole_ones() -> Result<(), String> {
        let dir = std::env::temp_dir().join(format!("quadhil-trace-{}", std::process::id()));
        let (whole_path, split_path) = (dir.join("whole.csv"), dir.join("split.csv"));
        let mut whole = TraceWriter::new(Some(&whole_path), 2)?;
        let mut split = TraceWriter::new(Some(&split_path), 2)?;
        for step in 0..5u64 {
            let outputs: [f64; 16] = std::array::from_fn(|i| step as f64 + i as f64 / 7.0);
            let command = [100.0 + step as f64, 101.0, 102.0, 103.0];
            whole.record(0, step, step as f64 * 1e-3, &outputs, &command)?;
            split.record_state(0, step, step as f64 * 1e-3, &outputs)?;
            split.record_command(&command)?;
        }
        whole.flush()?;
        split.flush()?;
        assert_eq!(whole.digest.hex(), split.digest.hex());
        assert_eq!((whole.samples, split.samples), (5, 5));
        let read = |p: &Path| std::fs::read_to_string(p).map_err(|e| e.to_string());
        let text = read(&whole_path)?;
        assert_eq!(text, read(&split_path)?);
        // Header plus steps 0, 2, 4, each with trial, step, time, 16 outputs and 4 commands.
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 4);
        assert!(lines[1..].iter().all(|l| l.split(',').count() == 23));
        let _ = std::fs::remove_dir_all(&dir);
        Ok(())
    }

    #[test]
    fn halves_out_of_order_are_an_error() -> Result<(), String> {
        let mut t = TraceWriter::new(None, 1)?;
        assert!(t.record_command(&[0.0; 4]).is_err());
        t.record_state(0, 0, 0.0, &[0.0; 16])?;
        assert!(t.record_state(0, 1, 1e-3, &[0.0; 16]).is_err());
        Ok(())
    }
}
