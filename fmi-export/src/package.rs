//! Writes a `.fmu`: modelDescription.xml (generated), the shared library under its platform
//! folder, and documentation files the model supplies.

use crate::description;
use crate::model::Model;
use std::fs::File;
use std::io::Write;
use std::path::Path;
use zip::write::SimpleFileOptions;

/// The FMI 3.0 platform folder of the host this crate is compiled for (`<arch>-<os>`).
pub fn host_platform() -> Result<&'static str, String> {
    match (std::env::consts::ARCH, std::env::consts::OS) {
        ("x86_64", "linux") => Ok("x86_64-linux"),
        ("aarch64", "linux") => Ok("aarch64-linux"),
        ("x86_64", "macos") => Ok("x86_64-darwin"),
        ("aarch64", "macos") => Ok("aarch64-darwin"),
        ("x86_64", "windows") => Ok("x86_64-windows"),
        (arch, os) => Err(format!("no FMI platform folder for {arch}-{os}")),
    }
}

/// File name of a cdylib called `lib` as cargo writes it on this host, e.g. `libquadrotor.so`.
pub fn cdylib_file(lib: &str) -> String {
    format!("{}{lib}{}", std::env::consts::DLL_PREFIX, std::env::consts::DLL_SUFFIX)
}

/// The library's path inside the FMU: `binaries/<platform>/<modelIdentifier>.<so|dylib|dll>`.
pub fn binary_entry<M: Model>() -> Result<String, String> {
    Ok(format!("binaries/{}/{}{}", host_platform()?, M::INFO.identifier, std::env::consts::DLL_SUFFIX))
}

/// Finds the cdylib `lib` built next to the running executable: cargo puts it in
/// target/<profile>/ when its crate is built itself, and only in target/<profile>/deps/ when it
/// is built as a dependency (as `cargo run -p <a binary>` does); tests run in deps/.
pub fn library_next_to_exe(lib: &str, build_hint: &str) -> Result<std::path::PathBuf, String> {
    let file = cdylib_file(lib);
    let exe = std::env::current_exe().map_err(|e| format!("cannot locate the running executable: {e}"))?;
    let dir = exe.parent().ok_or("the executable has no parent directory")?;
    let candidates = [dir.join(&file), dir.join("deps").join(&file), dir.join("..").join(&file)];
    candidates.into_iter().find(|c| c.is_file()).ok_or_else(|| format!("{file} not found next to {}: {build_hint}", exe.display()))
}

/// Packages `library` (the built cdylib of model `M`) into an FMU at `out`, with `documents`
/// (path inside the FMU, content) added. Writes to a temporary file first, so a failure never
/// leaves a half-written FMU behind.
pub fn write_fmu<M: Model>(library: &Path, out: &Path, documents: &[(&str, &[u8])]) -> Result<(), String> {
    let binary = std::fs::read(library).map_err(|e| format!("cannot read {}: {e}", library.display()))?;
    let entry = binary_entry::<M>()?;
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
        let xml = description::xml::<M>();
        let mut entries: Vec<(&str, &[u8])> = vec![("modelDescription.xml", xml.as_bytes()), (&entry, &binary)];
        entries.extend_from_slice(documents);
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
