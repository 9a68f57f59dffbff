//! `zenoh-router`: a zenoh router built from the zenoh library (the same routing as zenohd), for
//! tests and single-machine setups of client mode. Deployments across hosts use the real zenohd.
//! It exits by itself after --lifetime-s seconds, so a forgotten one never lingers.

use clap::Parser;
use std::process::ExitCode;
use std::time::Duration;
use zenoh::Wait;

#[derive(Parser)]
#[command(about = "A zenoh router (library-built zenohd) listening on one endpoint")]
struct Args {
    /// Endpoint to listen on
    #[arg(long, default_value = "tcp/127.0.0.1:7447")]
    listen: String,
    /// Exit after this many seconds
    #[arg(long, default_value_t = 3600)]
    lifetime_s: u64,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let mut config = zenoh::Config::default();
    let settings = [
        ("mode", r#""router""#.to_string()),
        ("listen/endpoints", format!(r#"["{}"]"#, args.listen)),
        ("scouting/multicast/enabled", "false".to_string()),
        ("scouting/gossip/enabled", "false".to_string()),
    ];
    for (k, v) in settings {
        if let Err(e) = config.insert_json5(k, &v) {
            eprintln!("zenoh-router: config {k} = {v}: {e}");
            return ExitCode::from(2);
        }
    }
    let session = match zenoh::open(config).wait() {
        Ok(s) => s,
        Err(e) => {
            eprintln!("zenoh-router: cannot open on {}: {e}", args.listen);
            return ExitCode::FAILURE;
        }
    };
    println!("zenoh-router: routing on {}", args.listen);
    std::thread::sleep(Duration::from_secs(args.lifetime_s));
    drop(session);
    ExitCode::SUCCESS
}
