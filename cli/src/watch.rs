//! `quadhil watch SESSION`: a live terminal view of a running session's telemetry.

use quadhil_bridge::telemetry::{RunState, Status, Watcher};
use std::io::{IsTerminal, Write};
use std::process::ExitCode;
use std::time::{Duration, Instant};

#[derive(clap::Args)]
pub struct WatchArgs {
    /// The session to watch (the nodes' --session)
    pub session: String,
    /// Where to reach it: the plant's peer endpoint or the zenoh router (default: the bundle's
    /// router, else tcp/127.0.0.1:7447)
    #[arg(long)]
    pub connect: Option<String>,
    /// A zenoh JSON5 config file to start from (TLS, credentials)
    #[arg(long, conflicts_with = "bundle")]
    pub zenoh_config: Option<String>,
    /// A lab's watcher bundle (`quadhil lab-certs`): its config and router
    #[arg(long, value_name = "DIR")]
    pub bundle: Option<std::path::PathBuf>,
    /// Give up after this many seconds without telemetry
    #[arg(long, default_value_t = 30)]
    pub silence: u64,
}

fn line(s: &Status) -> String {
    let last = s.last_trial_max_error.map_or(String::new(), |e| format!("  last trial max {e:.3e} m"));
    format!(
        "{}  trial {:>3}  step {:>7}  t {:>7.3} s  error {:.3e} m  max {:.3e} m  {:>8.0} steps/s  late {}{}  [{}]",
        s.scenario,
        s.trial,
        s.step,
        s.time,
        s.error,
        s.max_error,
        s.steps_per_s,
        s.late_steps,
        last,
        serde_json::to_value(s.state).ok().and_then(|v| v.as_str().map(str::to_string)).unwrap_or_default()
    )
}

pub fn watch(args: &WatchArgs, stop: &quadhil_sim::Stop) -> ExitCode {
    let (connect, config) = match &args.bundle {
        Some(dir) => match quadhil_bridge::lab::Bundle::load(dir) {
            Ok((b, config)) => (args.connect.clone().unwrap_or(b.router), Some(config.display().to_string())),
            Err(e) => return crate::error::report(&crate::error::CliError::Lab(e)),
        },
        None => (args.connect.clone().unwrap_or_else(|| "tcp/127.0.0.1:7447".into()), args.zenoh_config.clone()),
    };
    let watcher = match Watcher::connect(&connect, config.as_deref(), &args.session) {
        Ok(w) => w,
        Err(e) => {
            eprintln!("quadhil watch: {e}");
            return quadhil_sim::Exit::PeerSilent.into();
        }
    };
    match watcher.status(Duration::from_secs(2)) {
        Ok(Some(s)) => println!("{}", line(&s)),
        Ok(None) => println!("quadhil watch: no status from session {:?} yet; waiting for telemetry", args.session),
        Err(e) => eprintln!("quadhil watch: {e}"),
    }
    // On a terminal one line, redrawn 10 times a second; into a file or pipe a line a second.
    let tty = std::io::stdout().is_terminal();
    let every = if tty { Duration::from_millis(100) } else { Duration::from_secs(1) };
    let mut shown = Instant::now() - every;
    let silence = Duration::from_secs(args.silence);
    let mut heard = Instant::now();
    loop {
        if let Some(why) = stop.requested() {
            println!();
            return quadhil_sim::Exit::Interrupted(why).into();
        }
        // In slices, so that a signal is seen within one.
        match watcher.next(silence.saturating_sub(heard.elapsed()).min(Duration::from_millis(200))) {
            Ok(None) if heard.elapsed() < silence => continue,
            Ok(Some(s)) => {
                heard = Instant::now();
                let end = matches!(s.state, RunState::Done | RunState::Failed);
                if end || shown.elapsed() >= every {
                    shown = Instant::now();
                    if tty {
                        print!("\r\x1b[2K{}", line(&s));
                        let _ = std::io::stdout().flush();
                    } else {
                        println!("{}", line(&s));
                    }
                }
                if end {
                    if tty {
                        println!();
                    }
                    if let Some(r) = &s.reason {
                        println!("quadhil watch: the run failed: {r}");
                        return ExitCode::FAILURE;
                    }
                    println!("quadhil watch: the run is done ({} trials)", s.trials_done);
                    return ExitCode::SUCCESS;
                }
            }
            Ok(None) => {
                eprintln!("\nquadhil watch: no telemetry from session {:?} for {} s", args.session, args.silence);
                return quadhil_sim::Exit::PeerSilent.into();
            }
            Err(e) => {
                eprintln!("\nquadhil watch: {e}");
                return ExitCode::FAILURE;
            }
        }
    }
}
