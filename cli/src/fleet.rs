//! `quadhil run FILE --vehicles N`: a fleet of N plant/controller pairs, each its own run
//! (vehicles/vK/, a complete run directory) on its own session `<session>/vK`, all at once over
//! one router (client mode) or peer to peer (vehicle K's plant listens on the endpoint's port +
//! K). Vehicle K's scenario is the file's with its seeds (sensor noise, gusts) advanced by
//! K x `--seed-stride`: each vehicle is deterministic on its own, and its digest is the one of
//! its scenario.toml run alone (`quadhil run vehicles/vK/scenario.toml`).

use crate::error::CliError;
use crate::orchestrate::batch::{Batch, Engine, Kind};
use crate::orchestrate::{offset_port, Planned, Work};
use crate::rundir::{RecordKind, RunRecord};
use quadhil_scenario::{Disturbance, Scenario, Setup, TransportKind, ZenohMode};
use std::path::PathBuf;

/// The largest fleet one launcher starts (2 processes per vehicle).
/// The lab has identities for as many (one definition of the limit).
pub use quadhil_bridge::lab::MAX_VEHICLES;

/// Vehicle `k` of a fleet: the scenario with its seeds advanced and its own endpoint.
pub fn vehicle(base: &Scenario, k: u32, stride: u64) -> Result<Scenario, CliError> {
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

/// The fleet's runs, every vehicle checked before anything is written.
pub fn plan(setup: &Setup, dir: PathBuf, n: u32, stride: u64, record: &RunRecord, session: &str) -> Result<Batch, CliError> {
    let t = &setup.scenario.transport;
    if !matches!(t.kind, TransportKind::Zenoh | TransportKind::Iceoryx2) {
        return Err(CliError::Flag("--vehicles runs plant and controller nodes: use --transport zenoh (or iceoryx2)".into()));
    }
    if !(1..=MAX_VEHICLES).contains(&n) {
        return Err(CliError::Flag(format!("--vehicles {n}: want 1 to {MAX_VEHICLES}")));
    }
    let mut runs = Vec::new();
    for k in 0..n {
        let scenario = vehicle(&setup.scenario, k, stride).map_err(|e| CliError::Flag(format!("--vehicles {n}: vehicle {k}: {e}")))?;
        let vsetup = Setup::from_scenario(scenario).map_err(|(field, why)| CliError::Flag(format!("--vehicles {n}: vehicle {k}: {field}: {why}")))?;
        runs.push(Planned {
            dir: dir.join("vehicles").join(format!("v{k}")),
            session: format!("{session}/v{k}"),
            labels: vec![("vehicle".to_string(), k.to_string())],
            work: Work::fresh(vsetup, record.clone()),
        });
    }
    let fleet = RunRecord { kind: RecordKind::Fleet, vehicles: Some(n), ..record.clone() };
    Ok(Batch { dir, kind: Kind::Fleet { scenario: Box::new(setup.scenario.clone()) }, runs, jobs: n as usize, engine: Engine::Here, record: fleet })
}
