//! The plant's trace: every sample (time, 16 outputs, 4 commands) goes into a SHA-256 over the
//! f64 bits, so runs over different transports compare bit for bit; every n-th sample also goes
//! to a CSV file that is flushed after each trial and on any error.

use sha2::{Digest, Sha256};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

/// SHA-256 over the little-endian bits of each sample's f64 values, in order.
#[derive(Clone, Default)]
pub struct TraceDigest(Sha256);

impl TraceDigest {
    pub fn add(&mut self, time: f64, outputs: &[f64; 16], command: &[f64; 4]) {
        self.0.update(time.to_le_bytes());
        for v in outputs.iter().chain(command) {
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
        Ok(TraceWriter { csv, decimation: u64::from(decimation.max(1)), digest: TraceDigest::default(), samples: 0 })
    }

    pub fn record(&mut self, trial: u32, step: u64, time: f64, outputs: &[f64; 16], command: &[f64; 4]) -> Result<(), String> {
        self.digest.add(time, outputs, command);
        self.samples += 1;
        if let Some(w) = self.csv.as_mut().filter(|_| step.is_multiple_of(self.decimation)) {
            let values: Vec<String> = outputs.iter().chain(command).map(|v| format!("{v:?}")).collect();
            writeln!(w, "{trial},{step},{time:?},{}", values.join(",")).map_err(|e| format!("trace write: {e}"))?;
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
