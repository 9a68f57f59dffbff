//! `quadhil lab-certs`: a throw-away CA, certificates, passwords and filled zenoh configs for a
//! secure lab (`quadhil_bridge::lab`; the templates are deploy/*.json5).
//!
//!     quadhil lab-certs --out deploy/lab --san 10.0.0.1 --san lab-router

use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct LabArgs {
    /// Directory to write into (created; existing files are replaced)
    #[arg(long, default_value = "deploy/lab")]
    pub out: PathBuf,
    /// Host names and IP addresses the certificates are valid for (the router's and the plant's
    /// addresses as the others connect to them); localhost and 127.0.0.1 are always in
    #[arg(long)]
    pub san: Vec<String>,
    /// Where the config templates are
    #[arg(long, default_value = "deploy")]
    pub templates: PathBuf,
}

pub fn lab_certs(args: &LabArgs) -> ExitCode {
    match quadhil_bridge::lab::make(&args.out, &args.san, &args.templates) {
        Ok((lab, names)) => {
            println!(
                "quadhil lab-certs: wrote a CA, {} certificates and keys, users.txt and the filled configs into {}",
                quadhil_bridge::lab::IDENTITIES.len(),
                lab.display()
            );
            println!("quadhil lab-certs: valid for {}", names.join(", "));
            ExitCode::SUCCESS
        }
        Err(quadhil_bridge::lab::LabError::Input(e)) => crate::error::report(&crate::error::CliError::Flag(format!("lab-certs: {e}"))),
        Err(e) => crate::error::report(&crate::error::CliError::Other(format!("lab-certs: {e}"))),
    }
}
