//! The checked-in FMI 3.0 bindings (vendor/fmi-sys, used instead of bindgen at build time) still
//! match the headers they were generated from. No libclang needed: the generator recorded each
//! header's SHA-256, and every function type the headers declare must be in `Fmi3Binding`.
// Test helpers: a failed unwrap here is a failed test.
#![allow(clippy::unwrap_used)]

use sha2::{Digest, Sha256};
use std::path::Path;

fn vendor() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../vendor/fmi-sys")
}

#[test]
fn bindings_were_generated_from_these_headers() {
    let bindings = std::fs::read_to_string(vendor().join("src/fmi3/bindings.rs")).unwrap();
    let recorded: Vec<(&str, &str)> =
        bindings.lines().take_while(|l| l.starts_with("//")).filter_map(|l| l.strip_prefix("// sha256 ")).filter_map(|l| l.split_once(' ')).collect();
    assert_eq!(recorded.len(), 3, "the bindings must record the hash of each of the three headers");
    for (hash, header) in recorded {
        let bytes = std::fs::read(vendor().join("headers").join(header)).unwrap();
        let actual: String = Sha256::digest(&bytes).iter().map(|b| format!("{b:02x}")).collect();
        assert_eq!(actual, hash, "headers/{header} changed since the bindings were generated: run scripts/regen-fmi-bindings");
    }
}

#[test]
fn every_function_the_headers_declare_is_bound() {
    let types = std::fs::read_to_string(vendor().join("headers/fmi3FunctionTypes.h")).unwrap();
    let bindings = std::fs::read_to_string(vendor().join("src/fmi3/bindings.rs")).unwrap();
    let mut functions: Vec<&str> =
        types.split(|c: char| !(c.is_ascii_alphanumeric() || c == '_')).filter_map(|w| w.strip_suffix("TYPE")).filter(|w| w.starts_with("fmi3")).collect();
    functions.sort_unstable();
    functions.dedup();
    // FMI 3.0 has 75 functions plus the callback types; the binding struct holds the functions.
    let bound: Vec<&str> = functions.iter().copied().filter(|f| bindings.contains(&format!("    pub {f}:"))).collect();
    assert_eq!(bound.len(), 75, "bound: {bound:?}");
    for f in ["fmi3InstantiateCoSimulation", "fmi3DoStep", "fmi3GetFloat64", "fmi3SerializeFMUState"] {
        assert!(bound.contains(&f), "{f} missing from Fmi3Binding");
    }
}
