//! A controller that is not ours, speaking only the protocol: the plant serves it when told to
//! (`--any-controller`), refuses it otherwise, refuses other timing, and judges its trials
//! against the scenario's trajectory itself.
// Test helpers: a failed unwrap here is a failed test.
#![allow(clippy::unwrap_used, clippy::panic)]

mod common;

use common::*;
use quadhil_bridge::lockstep::{serve_plant, NodeOptions, PlantReport};
use quadhil_bridge::protocol::{run_key, Message, Plan, Role, RunTerms, Trim, HEADER, VERSION};
use quadhil_bridge::transport::{channel, Transport};
use quadhil_scenario::Setup;
use quadhil_sim::trace::TraceWriter;
use quadhil_sim::Exit;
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
    t.send(&Message::Hello { role: Role::Controller, terms, nonce: NONCE, name: "a foreign controller 1.0".into() }.encode(NONCE)).unwrap();
}

/// The plant's Hello and Plan after ours: its terms, the run key and the plan.
fn opened(t: &mut dyn Transport) -> (RunTerms, u64, Plan) {
    let Message::Hello { role: Role::Plant, terms, nonce: plant, name } = recv(t) else { panic!() };
    assert!(name.starts_with("quadhil plant-node "), "{name}");
    let Message::Plan(plan) = recv(t) else { panic!("no Plan") };
    (terms, run_key(NONCE, plant), plan)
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

    // Served: the plant's Hello tells the timing, its Plan the run; one trial flown at hover
    // speed from the plan's start with a trim of our own.
    let report = serve(&setup, true, |t| {
        hello(t, RunTerms::default());
        hello(t, RunTerms::default()); // a repeated Hello is dropped
        let (terms, key, plan) = opened(t);
        assert_eq!((terms.step_ns, terms.steps, terms.digest), (timing.step_ns, timing.steps, setup.scenario.digest()));
        assert_eq!((plan.trials, plan.first_trial, plan.reference_rows), (1, 0, timing.steps + 1));
        // The reference, chunk by chunk, is the scenario's trajectory at every step.
        let mut rows = vec![];
        while (rows.len() as u64) < plan.reference_rows {
            t.send(&Message::ReferenceRequest { step: rows.len() as u64 }.encode(key)).unwrap();
            let Message::Reference { step, rows: chunk } = recv(t) else { panic!("no Reference") };
            assert_eq!(step, rows.len() as u64);
            rows.extend(chunk);
        }
        assert_eq!(rows, setup.reference.rows());
        let trim = Trim([0.0, 0.0, 0.0, 0.0, 0.0, 100.0, 100.0, 100.0, 100.0]);
        t.send(&Message::TrialRequest { trial: 0, trim: Some(trim) }.encode(key)).unwrap();
        let Message::TrialStart { trial: 0, initial } = recv(t) else { panic!("no TrialStart") };
        assert_eq!((initial.position, initial.rotor_speed), (plan.start.position, [100.0; 4]));
        for k in 0..=terms.steps {
            let Message::State { trial: 0, step, .. } = recv(t) else { panic!() };
            assert_eq!(step, k);
            if k == 0 {
                // As a controller's re-send on a quiet link would: the plant is in the trial already.
                t.send(&Message::TrialRequest { trial: 0, trim: Some(trim) }.encode(key)).unwrap();
            }
            if k < terms.steps {
                t.send(&Message::Command { trial: 0, step: k, rotor_speed: [100.0; 4] }.encode(key)).unwrap();
            }
        }
        // The plant judges the trial, and its plan of one trial is done: it ends the run.
        let Message::TrialEnd { trial: 0, judgement } = recv(t) else { panic!("no TrialEnd") };
        assert!(!judgement.another && judgement.max_abs[2] > 1e-3, "{judgement:?}");
        assert_eq!(recv(t), Message::Shutdown);
        t.send(&Message::Shutdown.encode(key)).unwrap();
    });
    assert!(report.failure.is_none(), "{:?}", report.failure);
    assert_eq!((report.trials, report.samples, report.dropped), (1, timing.steps, 2));
    assert_eq!(report.controller, "a foreign controller 1.0");
    assert_eq!(report.unconfirmed, None);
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

/// A controller of protocol version 3 (the header and Error layout are the same since then)
/// hears at once, in its own version, why it is refused: both version numbers.
#[test]
fn an_old_version_hello_is_answered_at_once_in_its_version() {
    let setup = setup("foreign-version");
    let report = serve(&setup, true, |t| {
        let mut old = Message::Hello { role: Role::Controller, terms: RunTerms::default(), nonce: NONCE, name: String::new() }.encode(NONCE);
        old[2] = 3;
        t.send(&old).unwrap();
        // Within a second (the plant answers as it reads it; an old client used to time out).
        let bytes = t.recv(Duration::from_secs(1)).unwrap().expect("no answer within a second");
        assert_eq!(bytes[2], 3, "the refusal is not in the client's version");
        let (version, frame) = Message::decode_error_of_any_version(&bytes).unwrap();
        assert_eq!((version, frame.nonce), (3, NONCE));
        match frame.message {
            Message::Error { code, reason, .. } => {
                assert_eq!(code, Exit::Refused.code());
                assert!(reason.contains("version 3") && reason.contains(&format!("this plant {VERSION}")), "{reason}");
            }
            other => panic!("{other:?}"),
        }
    });
    let failure = report.failure.unwrap();
    assert_eq!(failure.exit, Exit::Refused);
    assert!(failure.message.contains("version 3"), "{}", failure.message);
}

/// The run's own malformed messages end the run naming the value, not as a silent controller: a
/// NaN rotor command as diverged (what the same command does to a direct run), a NaN trim as a
/// protocol error.
#[test]
fn a_non_finite_command_or_trim_is_refused_naming_it() {
    for (what, slot, exit) in [("Command", 2usize, Exit::Diverged), ("TrialRequest", 5, Exit::Protocol)] {
        let setup = setup(&format!("foreign-nan-{what}"));
        let report = serve(&setup, true, |t| {
            hello(t, RunTerms::default());
            let (_, key, _) = opened(t);
            let trim = Trim([0.0, 0.0, 0.0, 0.0, 0.0, 100.0, 100.0, 100.0, 100.0]);
            let mut start = Message::TrialRequest { trial: 0, trim: Some(trim) }.encode(key);
            let mut command = Message::Command { trial: 0, step: 0, rotor_speed: [100.0; 4] }.encode(key);
            let bad = if what == "Command" { &mut command } else { &mut start };
            bad[HEADER + 8 * slot..HEADER + 8 * slot + 8].copy_from_slice(&f64::NAN.to_le_bytes());
            t.send(&start).unwrap();
            if what == "Command" {
                let Message::TrialStart { trial: 0, .. } = recv(t) else { panic!() };
                let Message::State { step: 0, .. } = recv(t) else { panic!() };
                t.send(&command).unwrap();
            }
            match recv(t) {
                Message::Error { code, reason, .. } => {
                    assert_eq!(code, exit.code(), "{reason}");
                    assert!(reason.contains(&format!("{what} value {slot} is not finite (NaN)")), "{reason}");
                }
                other => panic!("{other:?}"),
            }
        });
        let failure = report.failure.unwrap();
        assert_eq!(failure.exit, exit, "{}", failure.message);
        assert!(failure.message.contains("malformed message of this run"), "{}", failure.message);
    }
}

/// The plant decides where a trial starts: a trim out of the plan's limits (an 88.8 degree
/// pitch used to be accepted and scored) is refused naming the field and the bound, and a
/// trial asked for out of the plan's order is a protocol error.
#[test]
fn a_start_out_of_the_plans_limits_or_order_is_refused() {
    let setup = setup("foreign-trim");
    let report = serve(&setup, true, |t| {
        hello(t, RunTerms::default());
        let (_, key, plan) = opened(t);
        let pitch = 88.8f64.to_radians();
        assert!(pitch > plan.limits.tilt);
        let trim = Trim([0.0, pitch, 0.0, 0.0, 0.0, 100.0, 100.0, 100.0, 100.0]);
        t.send(&Message::TrialRequest { trial: 0, trim: Some(trim) }.encode(key)).unwrap();
        match recv(t) {
            Message::Error { code, reason, .. } => assert!(code == Exit::Refused.code() && reason.contains("theta = 1.549"), "{reason}"),
            other => panic!("{other:?}"),
        }
    });
    let failure = report.failure.unwrap();
    assert_eq!(failure.exit, Exit::Refused);
    assert!(failure.message.contains("out of the plan's limits"), "{}", failure.message);
    let report = serve(&setup, true, |t| {
        hello(t, RunTerms::default());
        let (_, key, _) = opened(t);
        t.send(&Message::TrialRequest { trial: 3, trim: None }.encode(key)).unwrap();
        let Message::Error { code, .. } = recv(t) else { panic!("no Error") };
        assert_eq!(code, Exit::Protocol.code());
    });
    assert!(report.failure.unwrap().message.contains("asked for trial 3; the plan's next is 0"));
}
