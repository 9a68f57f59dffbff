//! Writes quadrotor.fmu: the shared library, modelDescription.xml, documentation (index.html and
//! MODEL.md) and licences.

use crate::model::Quadrotor;
use std::path::{Path, PathBuf};

/// Name of the library crate: cargo builds it as libquadrotor.so (on Linux).
pub const LIBRARY: &str = "quadrotor";

/// documentation/ of the FMU: the model's documentation and, per FMI 3.0 section 2.5, the
/// licence files in documentation/licenses/.
const DOCUMENTS: [(&str, &str); 4] = [
    ("documentation/MODEL.md", include_str!("../../docs/MODEL.md")),
    (
        "documentation/licenses/license.txt",
        "quadrotor.fmu (quadhil plant-fmu) is licensed under MIT OR Apache-2.0, at your option:\nsee LICENSE-MIT.txt and LICENSE-APACHE.txt in this folder.\n",
    ),
    ("documentation/licenses/LICENSE-MIT.txt", include_str!("../../LICENSE-MIT")),
    ("documentation/licenses/LICENSE-APACHE.txt", include_str!("../../LICENSE-APACHE")),
];

/// Finds libquadrotor.so next to the running executable (or in its deps/ folder).
pub fn library_next_to_exe() -> Result<PathBuf, String> {
    fmi_export::package::library_next_to_exe(LIBRARY, "build it first with `cargo build --release -p plant-fmu`")
}

/// Packages `library` (the built cdylib) into quadrotor.fmu at `out`.
pub fn write_fmu(library: &Path, out: &Path) -> Result<(), String> {
    // The page importers open (fmpy's GUI looks only there), made from the same MODEL.md.
    let index = fmi_export::package::markdown_page("quadrotor.fmu: the model", DOCUMENTS[0].1);
    let mut documents: Vec<(&str, &[u8])> = DOCUMENTS.iter().map(|(name, text)| (*name, text.as_bytes())).collect();
    documents.push(("documentation/index.html", index.as_bytes()));
    fmi_export::package::write_fmu::<Quadrotor>(library, out, &documents)
}
