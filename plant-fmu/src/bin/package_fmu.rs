//! `package-fmu [OUT]`: packages the freshly built libquadrotor.so into OUT
//! (default target/fmu/quadrotor.fmu). Build first: `cargo build --release -p plant-fmu`.

use std::path::PathBuf;
use std::process::ExitCode;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.iter().any(|a| a == "-h" || a == "--help") || args.len() > 1 {
        eprintln!("usage: package-fmu [OUT.fmu]   (default: target/fmu/quadrotor.fmu)");
        return if args.len() > 1 { ExitCode::from(2) } else { ExitCode::SUCCESS };
    }
    let out = args.first().map(PathBuf::from).unwrap_or_else(|| PathBuf::from("target/fmu/quadrotor.fmu"));
    let result = quadrotor::package::library_next_to_exe().and_then(|lib| quadrotor::package::write_fmu(&lib, &out));
    match result {
        Ok(()) => {
            println!("{}", out.display());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("package-fmu: {e}");
            ExitCode::FAILURE
        }
    }
}
