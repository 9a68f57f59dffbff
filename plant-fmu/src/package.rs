//! Writes quadrotor.fmu: the shared library, modelDescription.xml and documentation.

use crate::model_description;
use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};
use zip::write::SimpleFileOptions;

/// File name of the compiled cdylib on this platform, as cargo writes it.
pub const LIBRARY_FILE: &str = "libquadrotor.so";
/// Platform folder and name FMI 3 requires for it inside the FMU.
pub const FMU_BINARY: &str = "binaries/x86_64-linux/quadrotor.so";

const DOC: &str = include_str!("../../docs/MODEL.md");
/// FMI 3.0 section 2.5: licence files go in documentation/licenses/.
const LICENSES: [(&str, &str); 3] = [
    ("documentation/licenses/license.txt", "quadrotor.fmu (quadhil plant-fmu) is licensed under MIT OR Apache-2.0, at your option:\nsee LICENSE-MIT.txt and LICENSE-APACHE.txt in this folder.\n"),
    ("documentation/licenses/LICENSE-MIT.txt", include_str!("../../LICENSE-MIT")),
    ("documentation/licenses/LICENSE-APACHE.txt", include_str!("../../LICENSE-APACHE")),
];

/// Finds libquadrotor.so next to the running executable: cargo puts it in target/<profile>/ when
/// plant-fmu is built itself, and only in target/<profile>/deps/ when it is built as a dependency
/// (as `cargo run -p quadhil` does); tests and examples run one directory further down.
pub fn library_next_to_exe() -> Result<PathBuf, String> {
    let exe = std::env::current_exe().map_err(|e| format!("cannot locate the running executable: {e}"))?;
    let dir = exe.parent().ok_or("the executable has no parent directory")?;
    let candidates = [dir.join(LIBRARY_FILE), dir.join("deps").join(LIBRARY_FILE), dir.join("..").join(LIBRARY_FILE)];
    for candidate in candidates {
        if candidate.is_file() {
            return Ok(candidate);
        }
    }
    Err(format!(
        "{LIBRARY_FILE} not found next to {}: build it first with `cargo build --release -p plant-fmu`",
        exe.display()
    ))
}

/// Packages `library` (the built cdylib) into an FMU at `out`. Writes to a temporary file first,
/// so a failure never leaves a half-written FMU behind.
pub fn write_fmu(library: &Path, out: &Path) -> Result<(), String> {
    let binary = std::fs::read(library).map_err(|e| format!("cannot read {}: {e}", library.display()))?;
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    }
    // A name of its own per writer: parallel runs may package the same FMU at the same time,
    // and the final rename is atomic.
    static WRITES: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    let n = WRITES.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let tmp = out.with_extension(format!("fmu.{}.{n}.partial", std::process::id()));
    let result = (|| -> Result<(), String> {
        let file = File::create(&tmp).map_err(|e| format!("cannot create {}: {e}", tmp.display()))?;
        let mut zip = zip::ZipWriter::new(file);
        let options = SimpleFileOptions::default().compression_method(zip::CompressionMethod::Deflated);
        let xml = model_description::xml();
        let mut entries: Vec<(&str, &[u8])> =
            vec![("modelDescription.xml", xml.as_bytes()), (FMU_BINARY, &binary), ("documentation/MODEL.md", DOC.as_bytes())];
        entries.extend(LICENSES.iter().map(|(name, text)| (*name, text.as_bytes())));
        for (name, bytes) in entries {
            zip.start_file(name, options).map_err(|e| format!("zip {name}: {e}"))?;
            zip.write_all(bytes).map_err(|e| format!("zip {name}: {e}"))?;
        }
        zip.finish().map_err(|e| format!("zip: {e}"))?;
        std::fs::rename(&tmp, out).map_err(|e| format!("cannot move {} to {}: {e}", tmp.display(), out.display()))
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}
