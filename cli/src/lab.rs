//! `quadhil lab-certs`: a throw-away CA and one bundle per identity (router, plant-vK and
//! controller-vK per vehicle, watcher) for a secure lab (`quadhil_bridge::lab`; the config
//! templates are deploy/*.json5, compiled in).
//!
//!     quadhil lab-certs --out lab --vehicles 3 --san 10.0.0.1 --san lab-router

use quadhil_bridge::lab::{self, LabSpec};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct LabArgs {
    /// Folder to write the lab into (new, or empty: an old lab is never overwritten)
    #[arg(long, default_value = "lab")]
    pub out: PathBuf,
    /// Vehicles: a plant-vK and a controller-vK identity each (K from 0, as fleets count)
    #[arg(long, default_value_t = 1)]
    pub vehicles: u32,
    /// The router's host names and IP addresses as the nodes connect to it (the first is the
    /// endpoint written into the bundles); only the router's certificate carries them
    #[arg(long, required = true)]
    pub san: Vec<String>,
    /// How long the certificates are valid, in days from now
    #[arg(long, default_value_t = lab::DEFAULT_DAYS)]
    pub days: u32,
    /// The router's QUIC port
    #[arg(long, default_value_t = lab::DEFAULT_PORT)]
    pub port: u16,
}

pub fn lab_certs(args: &LabArgs) -> ExitCode {
    let made = LabSpec::new(args.vehicles, &args.san, args.days, args.port).and_then(|spec| lab::make(&args.out, &spec));
    match made {
        Ok(made) => {
            println!("quadhil lab-certs: wrote {} bundles into {}: {}", made.bundles.len(), made.dir.display(), made.bundles.join(", "));
            println!("quadhil lab-certs: the router listens on {}; copy each bundle to its own host only", made.router_endpoint);
            eprintln!("quadhil lab-certs: warning: {} holds the CA key, which can make any identity of this lab: keep it off the lab hosts", made.ca.display());
            ExitCode::SUCCESS
        }
        Err(e) => crate::error::report(&crate::error::CliError::Lab(e)),
    }
}
