//! `quadhil run FILE --vehicles N`: a fleet of N plant/controller pairs, each its own run
//! (vehicles/vK/, a complete run directory) on its own session `<run>/vK`, all at once over one
//! router (client mode) or peer to peer (vehicle K's plant listens on the endpoint's port + K).
//! Vehicle K's scenario is the file's with its seeds (sensor noise, gusts) advanced by
//! K x `--seed-stride`: each vehicle is deterministic on its own, and its digest is the one of
//! its scenario.toml run alone (`quadhil run vehicles/vK/scenario.toml`).

use crate::run::{execute_fresh, Launch, Show};
use quadhil_scenario::{Disturbance, Scenario, Setup, TransportKind, ZenohMode};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

/// The largest fleet one launcher starts (2 processes per vehicle).
pub const MAX_VEHICLES: u32 = 64;

/// Vehicle `k` of a fleet: the scenario with its seeds advanced and its own endpoint.
pub fn vehicle(base: &Scenario, k: u32, stride: u64) -> Result<Scenario, String> {
    let mut s = base.clone();
    s.name = format!("{}-v{k}", base.name);
    let shift = u64::from(k).wrapping_mul(stride);
    s.sensor.seed = s.sensor.seed.wrapping_add(shift);
    if let Disturbance::Gust { seed, .. } = &mut s.disturbance {
        *seed = seed.wrapping_add(shift);
    }
    if s.transport.kind == TransportKind::Zenoh && s.transport.zenoh.mode == ZenohMode::Peer {
        s.transport.zenoh.endpoint = offset_port(&base.transport.zenoh.endpoint, k)?;
    }
    Ok(s)
}

/// `tcp/host:port` with the port moved on by `k`.
fn offset_port(endpoint: &str, k: u32) -> Result<String, String> {
    let (head, port) = endpoint.rsplit_once(':').ok_or_else(|| format!("endpoint {endpoint:?} has no port"))?;
    let port: u32 = port.parse().map_err(|_| format!("endpoint {endpoint:?}: the port is not a number"))?;
    let moved = port + k;
    if moved > 65535 {
        return Err(format!("endpoint {endpoint:?}: vehicle {k} would need port {moved}"));
    }
    Ok(format!("{head}:{moved}"))
}

#[derive(Serialize)]
struct VehicleSummary {
    vehicle: u32,
    dir: PathBuf,
    session: String,
    verdict: String,
    final_max_position_error: f64,
    trace_digest: Option<String>,
    error: Option<String>,
}

#[derive(Serialize)]
struct FleetSummary {
    scenario: String,
    vehicles: Vec<VehicleSummary>,
    /// Every vehicle completed its run.
    complete: bool,
    /// The launcher's whole time, plots included.
    wall_time_s: f64,
    /// The slowest vehicle's run without its plots (its summary's wall_time_s): the fleet's
    /// flying time.
    flight_time_s: f64,
    /// Simulated steps of all vehicles (trials x steps each).
    vehicle_steps: u64,
    /// vehicle_steps / flight_time_s.
    vehicle_steps_per_s: f64,
}

/// Runs the fleet into `dir` (fleet.json and vehicles/vK/).
pub fn run_fleet(setup: &Setup, dir: &Path, n: u32, stride: u64, launch: &Launch) -> ExitCode {
    let t = &setup.scenario.transport;
    if !matches!(t.kind, TransportKind::Zenoh | TransportKind::Iceoryx2) {
        eprintln!("quadhil: --vehicles runs plant and controller nodes: use --transport zenoh (or iceoryx2)");
        return ExitCode::from(quadhil_sim::exit::INPUT);
    }
    if !(1..=MAX_VEHICLES).contains(&n) {
        eprintln!("quadhil: --vehicles {n}: want 1 to {MAX_VEHICLES}");
        return ExitCode::from(quadhil_sim::exit::INPUT);
    }
    let base = if launch.session == "default" { format!("run-{}", std::process::id()) } else { launch.session.clone() };
    let mut vehicles = vec![];
    for k in 0..n {
        let prepared = (|| -> Result<(Setup, PathBuf), String> {
            let scenario = vehicle(&setup.scenario, k, stride)?;
            let vdir = dir.join("vehicles").join(format!("v{k}"));
            std::fs::create_dir_all(&vdir).map_err(|e| format!("{}: {e}", vdir.display()))?;
            let file = vdir.join("scenario.toml");
            std::fs::write(&file, scenario.to_toml()).map_err(|e| format!("{}: {e}", file.display()))?;
            let s = Setup::load(&file, &Default::default()).map_err(|e| e.to_string())?;
            Ok((s, vdir))
        })();
        match prepared {
            Ok(v) => vehicles.push(v),
            Err(e) => {
                eprintln!("quadhil: vehicle {k}: {e}");
                return ExitCode::from(quadhil_sim::exit::INPUT);
            }
        }
    }
    let began = Instant::now();
    let stop = AtomicBool::new(false);
    let quiet = Show { quiet: true, ..Show::default() };
    let results: Vec<_> = std::thread::scope(|scope| {
        let handles: Vec<_> = vehicles
            .iter()
            .enumerate()
            .map(|(k, (s, vdir))| {
                let launch = Launch { session: format!("{base}/v{k}"), ..launch.clone() };
                let stop = &stop;
                scope.spawn(move || (launch.session.clone(), execute_fresh(s, vdir, quiet, &launch, stop)))
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap_or_else(|_| (String::new(), Err("the vehicle's thread panicked".into())))).collect()
    });
    let wall = began.elapsed().as_secs_f64();
    let mut summaries = vec![];
    let mut steps = 0u64;
    let mut flight = 0.0f64;
    let mut code = 0u8;
    for (k, ((session, result), (s, vdir))) in results.into_iter().zip(&vehicles).enumerate() {
        let k = k as u32;
        let v = match result {
            Ok((summary, failure)) => {
                steps += summary.iterations.len() as u64 * s.timing().steps;
                flight = flight.max(summary.wall_time_s);
                if let Some(e) = &failure {
                    code = code.max(e.code);
                }
                VehicleSummary {
                    vehicle: k,
                    dir: vdir.clone(),
                    session,
                    verdict: summary.verdict.to_string(),
                    final_max_position_error: summary.final_max_position_error,
                    trace_digest: summary.trace_digest.clone(),
                    error: failure.map(|e| e.message),
                }
            }
            Err(e) => {
                code = code.max(1);
                VehicleSummary {
                    vehicle: k,
                    dir: vdir.clone(),
                    session,
                    verdict: "failed".into(),
                    final_max_position_error: f64::NAN,
                    trace_digest: None,
                    error: Some(e),
                }
            }
        };
        println!(
            "vehicle {k}: {}, final max position error {:.3e} m, digest {}",
            v.verdict,
            v.final_max_position_error,
            v.trace_digest.as_deref().unwrap_or("(none)")
        );
        summaries.push(v);
    }
    let fleet = FleetSummary {
        scenario: setup.scenario.name.clone(),
        complete: summaries.iter().all(|v| v.trace_digest.is_some()),
        vehicles: summaries,
        wall_time_s: wall,
        flight_time_s: flight,
        vehicle_steps: steps,
        vehicle_steps_per_s: steps as f64 / flight.max(1e-9),
    };
    let path = dir.join("fleet.json");
    match serde_json::to_string_pretty(&fleet) {
        Ok(json) => {
            if let Err(e) = std::fs::write(&path, json + "\n") {
                eprintln!("quadhil: {}: {e}", path.display());
                code = code.max(1);
            }
        }
        Err(e) => eprintln!("quadhil: fleet.json: {e}"),
    }
    println!(
        "{}: fleet of {n} over {}, {} vehicle-steps flown in {:.2} s ({:.0} vehicle-steps/s); {}",
        setup.scenario.name,
        t.kind,
        fleet.vehicle_steps,
        flight,
        fleet.vehicle_steps_per_s,
        if fleet.complete { "every vehicle completed" } else { "NOT every vehicle completed (fleet.json says which)" }
    );
    if !fleet.complete {
        code = code.max(1);
    }
    ExitCode::from(code)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ports_move_on_and_stay_ports() {
        assert_eq!(offset_port("tcp/127.0.0.1:7447", 3).unwrap(), "tcp/127.0.0.1:7450");
        assert!(offset_port("tcp/127.0.0.1:65535", 1).is_err());
        assert!(offset_port("tcp/host", 1).is_err());
    }
}
