//! Writes quadrotor.fmu (FMI 3.0 or 2.0): the shared libraries, modelDescription.xml,
//! documentation (index.html: the FMU's own page, its tables generated from the variable
//! table), the reference result and licences.

use crate::model::Quadrotor;
use fmi_export::package::{FmiVersion, Platform};
use std::path::{Path, PathBuf};

/// Name of the library crate: cargo builds it as libquadrotor.so (on Linux).
pub const LIBRARY: &str = "quadrotor";

/// documentation/ of the FMU: the model's documentation, the reference result and, per FMI 3.0
/// section 2.5, the licence files in documentation/licenses/.
const DOCUMENTS: [(&str, &str); 5] = [
    ("documentation/quadrotor_in.csv", crate::reference::INPUT_FILE),
    ("documentation/quadrotor_ref.csv", crate::reference::RESULT_FILE),
    (
        "documentation/licenses/license.txt",
        "quadrotor.fmu (quadhil plant-fmu) is licensed under MIT OR Apache-2.0, at your option:\nsee LICENSE-MIT.txt and LICENSE-APACHE.txt in this folder.\n",
    ),
    ("documentation/licenses/LICENSE-MIT.txt", include_str!("../../LICENSE-MIT")),
    ("documentation/licenses/LICENSE-APACHE.txt", include_str!("../../LICENSE-APACHE")),
];

/// The FMU's own documentation page (Markdown), with `{{generated}}` and `{{variables}}` filled
/// in when it is packaged.
const PAGE: &str = include_str!("../documentation/index.md");

/// What to package: `package-fmu` and `quadhil build-fmu` take the same arguments.
#[derive(clap::Args, Clone, Debug, PartialEq)]
pub struct PackageArgs {
    /// FMI version of the FMU: 3 (3.0) or 2 (2.0, Model Exchange and Co-Simulation).
    #[arg(long = "fmi-version", value_name = "2|3", default_value = "3")]
    pub fmi_version: FmiVersion,
    /// A library of this model built on another machine or for another target, to merge into the
    /// FMU next to this host's (e.g. libquadrotor.dylib from a Mac); give one --platform per
    /// --add-binary, in order. One for this host's platform replaces the host's library
    /// (scripts/build-fmu-all-platforms gives an x86_64 Linux library for glibc 2.17).
    #[arg(long = "add-binary", value_name = "FILE")]
    pub add_binary: Vec<PathBuf>,
    /// The platform of the --add-binary at the same position: an FMI 3.0 tuple (aarch64-darwin)
    /// or a Rust target (aarch64-apple-darwin).
    #[arg(long, value_name = "PLATFORM")]
    pub platform: Vec<Platform>,
}

impl Default for PackageArgs {
    fn default() -> Self {
        PackageArgs { fmi_version: FmiVersion::V3, add_binary: vec![], platform: vec![] }
    }
}

/// Finds libquadrotor.so next to the running executable (or in its deps/ folder).
pub fn library_next_to_exe() -> Result<PathBuf, String> {
    fmi_export::package::library_next_to_exe(LIBRARY, "build it first with `cargo build --release -p plant-fmu`")
}

/// Packages `library` (the cdylib built for this host) into quadrotor.fmu at `out`, as FMI 3.0.
pub fn write_fmu(library: &Path, out: &Path) -> Result<(), String> {
    write_fmu_with(library, &PackageArgs::default(), out)
}

/// Packages `library` and the other platforms' libraries `args` names into an FMU of the FMI
/// version `args` names.
pub fn write_fmu_with(library: &Path, args: &PackageArgs, out: &Path) -> Result<(), String> {
    if args.add_binary.len() != args.platform.len() {
        return Err(format!("{} --add-binary but {} --platform: give one platform per binary", args.add_binary.len(), args.platform.len()));
    }
    // An --add-binary for this host's own platform replaces the host's library (the multi-platform
    // FMU carries an x86_64 Linux library linked against an older glibc than this machine's).
    let host = Platform::host()?;
    let mut libraries: Vec<(Platform, &Path)> = if args.platform.contains(&host) { vec![] } else { vec![(host, library)] };
    libraries.extend(args.platform.iter().copied().zip(args.add_binary.iter().map(PathBuf::as_path)));
    let date = fmi_export::package::packaging_date()?;
    let index = index_page(args.fmi_version, &date);
    let mut documents: Vec<(&str, &[u8])> = DOCUMENTS.iter().map(|(name, text)| (*name, text.as_bytes())).collect();
    documents.push(("documentation/index.html", index.as_bytes()));
    fmi_export::package::write_fmu_dated::<Quadrotor>(args.fmi_version, &libraries, out, &documents, &date)
}

/// The page importers open (fmpy's GUI looks only there): plant-fmu/documentation/index.md,
/// with the variable and state tables generated from the table the XML is made from.
pub fn index_page(version: FmiVersion, date: &str) -> String {
    let info = <Quadrotor as fmi_export::Model>::INFO;
    let (fmi, note) = match version {
        FmiVersion::V3 => ("FMI 3.0", ""),
        FmiVersion::V2 => ("FMI 2.0", " FMI 2.0 has no `time` variable: value reference 0 is unknown to it."),
    };
    let generated = format!(
        "**This FMU:** {fmi}, version {}, generated {date} by {}. Author: {}. {}. Licence: {}.{note}",
        info.version, info.generation_tool, info.author, info.copyright, info.license
    );
    let tables = fmi_export::description::variables_markdown::<Quadrotor>(version == FmiVersion::V2);
    let page = PAGE.replace("{{generated}}", &generated).replace("{{variables}}", &tables);
    fmi_export::package::markdown_page("quadrotor.fmu", &page)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The first code block under `## Equations` of a Markdown text.
    fn equations(markdown: &str) -> &str {
        let section = markdown.split("## Equations").nth(1).unwrap_or_default();
        section.split("```").nth(1).unwrap_or_default()
    }

    #[test]
    fn the_fmu_page_states_the_equations_docs_model_md_states() {
        let model_md = include_str!("../../docs/MODEL.md");
        assert!(equations(PAGE).contains("(eq 7)"), "the page has the equations block");
        assert_eq!(equations(PAGE), equations(model_md), "plant-fmu/documentation/index.md and docs/MODEL.md disagree on the equations");
    }

    #[test]
    fn the_page_fills_every_placeholder() {
        for version in [FmiVersion::V3, FmiVersion::V2] {
            let page = index_page(version, "2026-12-24T00:00:00Z");
            assert!(!page.contains("{{"), "a placeholder is left");
            assert!(page.contains("generated 2026-12-24T00:00:00Z"));
            assert_eq!(page.contains("<td><code>time</code></td>"), version == FmiVersion::V3);
        }
    }
}
