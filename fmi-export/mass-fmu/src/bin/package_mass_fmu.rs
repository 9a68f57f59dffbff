//! `package-mass-fmu [OUT]`: packages the built libmass.so into OUT (default target/fmu/mass.fmu).

use std::path::PathBuf;
use std::process::ExitCode;

fn main() -> ExitCode {
    let out = std::env::args().nth(1).map_or_else(|| PathBuf::from("target/fmu/mass.fmu"), PathBuf::from);
    let result = fmi_export::package::library_next_to_exe("mass", "build it first with `cargo build --release -p mass-fmu`")
        .and_then(|lib| fmi_export::package::write_fmu::<mass::Mass>(&lib, &out, &[]));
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
