//! `package-mass-fmu [OUT] [2|3]`: packages the built libmass.so into OUT (default
//! target/fmu/mass.fmu) as an FMI 3.0 (default) or 2.0 FMU.

use fmi_export::package::{FmiVersion, Platform};
use std::path::PathBuf;
use std::process::ExitCode;

fn main() -> ExitCode {
    let out = std::env::args().nth(1).map_or_else(|| PathBuf::from("target/fmu/mass.fmu"), PathBuf::from);
    let result = std::env::args().nth(2).map_or(Ok(FmiVersion::V3), |v| v.parse::<FmiVersion>()).and_then(|version| {
        let lib = fmi_export::package::library_next_to_exe("mass", "build it first with `cargo build --release -p mass-fmu`")?;
        fmi_export::package::write_fmu::<mass::Mass>(version, &[(Platform::host()?, &lib)], &out, &[])
    });
    match result {
        Ok(()) => {
            println!("{}", out.display());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("package-mass-fmu: {e}");
            ExitCode::FAILURE
        }
    }
}
