//! `zenoh-router`: a zenoh router built from the zenoh library (the same routing, access control
//! and filters as zenohd), for tests and single-machine setups of client mode. Deployments across
//! hosts use the real zenohd. It is also the one router built with this workspace's patched
//! zenoh-link-tls (`--config LAB/router/zenohd.json5` runs a lab's router with it), which is how
//! docs/SECURITY.md measures a tls/ link whose reader and writer do not share one stream.
//! It exits by itself after --lifetime-s seconds, so a forgotten one never lingers.

use clap::Parser;
use std::process::ExitCode;
use std::time::Duration;
use zenoh::Wait;

#[derive(Parser)]
#[command(about = "A zenoh router (library-built zenohd) listening on one endpoint")]
struct Args {
    /// Endpoint to listen on [default: the config's, or tcp/127.0.0.1:7447 without --config]
    #[arg(long)]
    listen: Option<String>,
    /// A zenohd config file (file names in it relative to it, as the nodes read theirs)
    #[arg(long)]
    config: Option<String>,
    /// Exit after this many seconds
    #[arg(long, default_value_t = 3600)]
    lifetime_s: u64,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let mut config = match quadhil_bridge::transport::zenoh::base_config(args.config.as_deref()) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("zenoh-router: {e}");
            return ExitCode::from(2);
        }
    };
    let listen = match (&args.listen, &args.config) {
        (Some(l), _) => Some(l.clone()),
        (None, Some(_)) => None,
        (None, None) => Some("tcp/127.0.0.1:7447".to_string()),
    };
    let mut settings = vec![("mode", r#""router""#.to_string())];
    if let Some(l) = &listen {
        settings.push(("listen/endpoints", format!(r#"["{l}"]"#)));
    }
    if args.config.is_none() {
        settings.push(("scouting/multicast/enabled", "false".to_string()));
        settings.push(("scouting/gossip/enabled", "false".to_string()));
    }
    for (k, v) in settings {
        if let Err(e) = config.insert_json5(k, &v) {
            eprintln!("zenoh-router: config {k} = {v}: {e}");
            return ExitCode::from(2);
        }
    }
    let listen = listen.unwrap_or_else(|| "the config's endpoints".to_string());
    let session = match zenoh::open(config).wait() {
        Ok(s) => s,
        Err(e) => {
            eprintln!("zenoh-router: cannot open on {}: {e}", listen);
            return ExitCode::FAILURE;
        }
    };
    println!("zenoh-router: routing on {}", listen);
    std::thread::sleep(Duration::from_secs(args.lifetime_s));
    drop(session);
    ExitCode::SUCCESS
}
