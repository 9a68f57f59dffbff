//! A controller that is not ours, speaking only the protocol: the plant serves it when told to
//! (`--any-controller`), refuses it otherwise, refuses other timing, and judges its trials
//! against the scenario's trajectory itself.
// Test helpers: a failed unwrap here is a failed test.
#![allow(clippy::unwrap_used, clippy::panic)]

mod common;

use common::*;
use quadhil_bridge::lockstep::{serve_plant, NodeOptions, PlantReport};
use quadhil_bridge::protocol::{run_key, Message, Role, RunTerms};
use quadhil_bridge::transport::{channel, Transport};
use quadhil_scenario::Setup;
use quadhil_sim::trace::TraceWriter;
use quadhil_sim::Exit;
use quadrotor::outputs::PlantOutputs;
use std::time::Duration;

const NONCE: u64 = 0x5eed;

fn recv(t: &mut dyn Transport) -> Message {
    Message::decode(&t.recv(Duration::from_secs(5)).unwrap().unwrap()).unwrap().message
}

/// Serves `setup` to a hand-written controller `fly` over channels; the plant's report.
fn serve(setup: &Setup, any: bool, fly: impl FnOnce(&mut dyn Transport) + Send) -> PlantReport {
    let (mut plant_end, mut controller_end) = channel::pair();
    let opts = NodeOptions { timeout: Duration::from_secs(5), any_controller: any, ..NodeOptions::default() };
    std::thread::scope(|scope| {
        let plant = scope.spawn(|| {
            let mut trace = TraceWriter::new(None, 1).unwrap();
            serve_plant(setup, &mut setup.direct_plant(), &mut plant_end, &mut trace, &opts, None)
        });
        fly(&mut controller_end);
        drop(controller_end);
        plant.join().unwrap()
    })
}

fn setup(tag: &str) -> Setup {
    // One directory per test: tests run in parallel.
    let d = dir(tag);
    Setup::load(&scenario(&d, "foreign", 0.2, 1, 5000), &Default::default()).unwrap()
}

fn hello(t: &mut dyn Transport, terms: RunTerms) {
    t.send(&Message::Hello { role: Role::Controller, terms, nonce: NONCE }.encode(NONCE)).unwrap();
}

#[test]
fn a_zero_digest_is_served_only_with_any_controller() {
    let setup = setup("foreign-zero");
    let timing = setup.timing();
    let refused = serve(&setup, false, |t| {
        hello(t, RunTerms::default());
        match recv(t) {
            Message::Error { code, reason, .. } => assert!(code == Exit::Refused.code() && reason.contains("--any-controller"), "{reason}"),
            other => panic!("{other:?}"),
        }
    });
    assert_eq!(refused.failure.unwrap().exit, Exit::Refused);

    // Served: the plant's Hello tells the timing; one trial flown at hover speed from rest.
    let report = serve(&setup, true, |t| {
        hello(t, RunTerms::default());
        hello(t, RunTerms::default()); // a repeated Hello is dropped
        let Message::Hello { role: Role::Plant, terms, nonce: plant } = recv(t) else { panic!() };
        assert_eq!((terms.step_ns, terms.steps, terms.digest), (timing.step_ns, timing.steps, setup.scenario.digest()));
        // From here on everything travels under the run key of both nonces.
        let key = run_key(NONCE, plant);
        let initial = PlantOutputs { rotor_speed: [100.0; 4], ..PlantOutputs::default() };
        t.send(&Message::TrialStart { trial: 0, initial }.encode(key)).unwrap();
        for k in 0..=terms.steps {
            let Message::State { trial: 0, step, .. } = recv(t) else { panic!() };
            assert_eq!(step, k);
            if k == 0 {
                // As a controller's re-send on a quiet link would: the plant is in the trial already.
                t.send(&Message::TrialStart { trial: 0, initial }.encode(key)).unwrap();
            }
            if k < terms.steps {
                t.send(&Message::Command { trial: 0, step: k, rotor_speed: [100.0; 4] }.encode(key)).unwrap();
            }
        }
        t.send(&Message::TrialEnd { trial: 0 }.encode(key)).unwrap();
        t.send(&Message::Shutdown.encode(key)).unwrap();
    });
    assert!(report.failure.is_none(), "{:?}", report.failure);
    assert_eq!((report.trials, report.samples, report.dropped), (1, timing.steps, 2));
    // The plant judged the trial itself: the helix starts at the origin and climbs away.
    assert_eq!(report.metrics.len(), 1);
    assert!(report.metrics[0].max_position_error() > 1e-3);
}

#[test]
fn other_timing_is_refused() {
    let setup = setup("foreign-timing");
    let report = serve(&setup, true, |t| {
        hello(t, RunTerms { digest: [0; 32], step_ns: 2_000_000, steps: 0 });
        match recv(t) {
            Message::Error { code, reason, .. } => assert!(code == Exit::Refused.code() && reason.contains("2000000 ns"), "{reason}"),
            other => panic!("{other:?}"),
        }
    });
    assert_eq!(report.failure.unwrap().exit, Exit::Refused);
}
