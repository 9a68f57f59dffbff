//! `package-fmu [--fmi-version 2|3] [--add-binary FILE --platform P]... [OUT]`: packages the
//! freshly built libquadrotor.so (and libraries built on other machines) into OUT (default
//! target/fmu/quadrotor.fmu). Build first: `cargo build --release -p plant-fmu`.
//! `package-fmu --write-reference DIR` regenerates the reference result files instead.

use clap::Parser;
use quadrotor::package::PackageArgs;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(name = "package-fmu", about = "Packages quadrotor.fmu (FMI 3.0 or 2.0) from the built library")]
struct Args {
    #[command(flatten)]
    package: PackageArgs,
    /// Writes quadrotor_in.csv and quadrotor_ref.csv (the reference result, made by the model)
    /// into DIR instead of packaging.
    #[arg(long, value_name = "DIR", conflicts_with = "out")]
    write_reference: Option<PathBuf>,
    /// The FMU to write.
    #[arg(default_value = "target/fmu/quadrotor.fmu")]
    out: PathBuf,
}

fn run(args: Args) -> Result<String, String> {
    if let Some(dir) = args.write_reference {
        let result = quadrotor::reference::result_csv()?;
        std::fs::create_dir_all(&dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
        for (name, text) in [("quadrotor_in.csv", quadrotor::reference::input_csv()), ("quadrotor_ref.csv", result)] {
            let path = dir.join(name);
            std::fs::write(&path, text).map_err(|e| format!("cannot write {}: {e}", path.display()))?;
        }
        return Ok(dir.display().to_string());
    }
    let lib = quadrotor::package::library_next_to_exe()?;
    quadrotor::package::write_fmu_with(&lib, &args.package, &args.out)?;
    Ok(args.out.display().to_string())
}

fn main() -> ExitCode {
    match run(Args::parse()) {
        Ok(written) => {
            println!("{written}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("package-fmu: {e}");
            ExitCode::FAILURE
        }
    }
}
