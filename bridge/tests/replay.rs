//! Replay and forgery (issue 21). A recorded run's messages sent again byte for byte: both
//! sides make the run key, so a replayed controller cannot fly a new plant (the real controller
//! then flies it to the digest it has alone) and a replayed plant cannot answer a new
//! controller. Someone who knows the key and forges: two different messages for one step end
//! the run as tampered (exit 8), never with a changed digest and exit 0.
// Test helpers: a failed unwrap here is a failed test.
#![allow(clippy::unwrap_used, clippy::panic)]

mod common;

use common::*;
use quadhil_bridge::lockstep::{drive_plant, plan_of, serve_plant, LearningFiles, NodeOptions};
use quadhil_bridge::protocol::{run_key, Message, Plan, Role, RunTerms};
use quadhil_bridge::transport::{channel, Transport, TransportError};
use quadhil_scenario::Setup;
use quadhil_sim::trace::TraceWriter;
use quadhil_sim::{Exit, Observer};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// A transport that keeps a copy of everything its side sends.
struct Recording<T> {
    inner: T,
    sent: Arc<Mutex<Vec<Vec<u8>>>>,
}

impl<T: Transport> Transport for Recording<T> {
    fn wait_for_peer(&mut self, timeout: Duration) -> Result<(), TransportError> {
        self.inner.wait_for_peer(timeout)
    }
    fn send(&mut self, message: &[u8]) -> Result<(), TransportError> {
        self.sent.lock().unwrap().push(message.to_vec());
        self.inner.send(message)
    }
    fn recv(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>, TransportError> {
        self.inner.recv(timeout)
    }
    fn name(&self) -> String {
        self.inner.name()
    }
}

struct Quiet;
impl Observer for Quiet {}

fn opts() -> NodeOptions {
    NodeOptions { timeout: Duration::from_millis(1500), ..NodeOptions::default() }
}

/// One whole run over channels, recording what the controller and the plant sent.
fn record(setup: &Setup) -> (Vec<Vec<u8>>, Vec<Vec<u8>>, String) {
    let (plant_end, controller_end) = channel::pair();
    let (from_controller, from_plant) = (Arc::new(Mutex::new(vec![])), Arc::new(Mutex::new(vec![])));
    let mut plant_end = Recording { inner: plant_end, sent: from_plant.clone() };
    let mut controller_end = Recording { inner: controller_end, sent: from_controller.clone() };
    let report = std::thread::scope(|scope| {
        let plant = scope.spawn(|| {
            let mut trace = TraceWriter::new(None, 1).unwrap();
            serve_plant(setup, &mut setup.direct_plant(), &mut plant_end, &mut trace, &opts(), None)
        });
        let c = drive_plant(setup, &mut controller_end, &opts(), &LearningFiles::default(), &mut Quiet);
        assert!(c.outcome.failure.is_none(), "{:?}", c.outcome.failure);
        plant.join().unwrap()
    });
    assert!(report.failure.is_none(), "{:?}", report.failure);
    let (c, p) = (from_controller.lock().unwrap().clone(), from_plant.lock().unwrap().clone());
    (c, p, report.digest)
}

#[test]
fn a_replayed_controller_cannot_fly_a_new_plant_and_the_real_one_then_does() {
    let d = dir("replay-controller");
    let path = scenario(&d, "replay", 0.5, 2, 1500);
    let setup = Setup::load(&path, &Default::default()).unwrap();
    let (recorded, _, digest) = record(&setup);
    assert_eq!(digest, reference_digest(&path));

    let (mut plant_end, mut controller_end) = channel::pair();
    let report = std::thread::scope(|scope| {
        let plant = scope.spawn(|| {
            let mut trace = TraceWriter::new(None, 1).unwrap();
            serve_plant(&setup, &mut setup.direct_plant(), &mut plant_end, &mut trace, &opts(), None)
        });
        // The whole recorded controller, Hello to Shutdown, byte for byte.
        for m in &recorded {
            controller_end.send(m).unwrap();
        }
        std::thread::sleep(Duration::from_millis(200));
        // Then the real controller, on the same link.
        let c = drive_plant(&setup, &mut controller_end, &opts(), &LearningFiles::default(), &mut Quiet);
        assert!(c.outcome.failure.is_none(), "the real controller after a replay: {:?}", c.outcome.failure);
        plant.join().unwrap()
    });
    assert!(report.failure.is_none(), "{:?}", report.failure);
    assert_eq!(report.trials, 2);
    assert_eq!(report.digest, digest, "the replay changed the run");
    // Every replayed message after its Hello was foreign to the new run.
    assert!(report.foreign >= recorded.len() as u64 - 1, "{} foreign of {} replayed", report.foreign, recorded.len());
}

#[test]
fn a_replayed_plant_cannot_answer_a_new_controller() {
    let d = dir("replay-plant");
    let path = scenario(&d, "replay", 0.5, 1, 1500);
    let setup = Setup::load(&path, &Default::default()).unwrap();
    let (_, recorded, _) = record(&setup);

    let (mut plant_end, mut controller_end) = channel::pair();
    // The recorded plant, Hello to the last State, queued before the new controller says Hello.
    for m in &recorded {
        plant_end.send(m).unwrap();
    }
    let c = drive_plant(&setup, &mut controller_end, &opts(), &LearningFiles::default(), &mut Quiet);
    let failure = c.outcome.failure.expect("a replayed plant answered a new controller");
    // The recorded plant's Hello answers another controller's nonce: the handshake never
    // completes, and nothing of the recording is taken.
    assert_eq!(failure.exit, Exit::PeerSilent, "{failure:?}");
    assert!(failure.message.contains("plant silent") && failure.message.contains("trial 0, step 0"), "{failure:?}");
    assert_eq!(c.outcome.trials, 0);
    drop(plant_end);
}

/// A fake plant's side of the handshake: takes the controller's Hello, answers with nonce
/// `ours`, and returns the run's key.
fn answer_hello(t: &mut dyn Transport, setup: &Setup, ours: u64) -> u64 {
    let Message::Hello { nonce: theirs, .. } = next(t) else { panic!("no Hello") };
    let timing = setup.timing();
    let terms = RunTerms { digest: setup.scenario.digest(), step_ns: timing.step_ns, steps: timing.steps };
    t.send(&Message::Hello { role: Role::Plant, terms, nonce: ours, name: String::new() }.encode(theirs)).unwrap();
    run_key(theirs, ours)
}

fn next(t: &mut dyn Transport) -> Message {
    Message::decode(&t.recv(Duration::from_secs(5)).unwrap().unwrap()).unwrap().message
}

#[test]
fn two_different_commands_for_one_step_end_the_plant_as_tampered() {
    let d = dir("tamper-command");
    let path = scenario(&d, "tamper", 0.5, 1, 1500);
    let setup = Setup::load(&path, &Default::default()).unwrap();
    let (mut plant_end, mut controller_end) = channel::pair();
    let opts = NodeOptions { any_controller: true, ..opts() };
    let report = std::thread::scope(|scope| {
        let plant = scope.spawn(|| {
            let mut trace = TraceWriter::new(None, 1).unwrap();
            serve_plant(&setup, &mut setup.direct_plant(), &mut plant_end, &mut trace, &opts, None)
        });
        let t: &mut dyn Transport = &mut controller_end;
        let ours = 0x5eed;
        t.send(&Message::Hello { role: Role::Controller, terms: RunTerms::default(), nonce: ours, name: String::new() }.encode(ours)).unwrap();
        let Message::Hello { nonce: theirs, .. } = next(t) else { panic!("no Hello") };
        let Message::Plan(_) = next(t) else { panic!("no Plan") };
        let key = run_key(ours, theirs);
        t.send(&Message::TrialRequest { trial: 0, trim: None }.encode(key)).unwrap();
        let Message::TrialStart { trial: 0, .. } = next(t) else { panic!("no TrialStart") };
        let mut told = None;
        for k in 0..20u64 {
            match next(t) {
                Message::State { step, .. } => assert_eq!(step, k),
                Message::Error { code, reason, .. } => {
                    told = Some((code, reason));
                    break;
                }
                other => panic!("{other:?}"),
            }
            t.send(&Message::Command { trial: 0, step: k, rotor_speed: [100.0; 4] }.encode(key)).unwrap();
            if k == 5 {
                // Another Command for step 5 under the same key: the forger's (or the real one
                // after the forger's).
                t.send(&Message::Command { trial: 0, step: 5, rotor_speed: [150.0, 100.0, 100.0, 100.0] }.encode(key)).unwrap();
            }
        }
        let told = told.expect("the plant never said it stopped");
        assert_eq!(told.0, Exit::Tampered.code(), "{told:?}");
        plant.join().unwrap()
    });
    let failure = report.failure.expect("the plant flew on");
    assert_eq!(failure.exit, Exit::Tampered, "{failure:?}");
    assert!(failure.message.contains("two different Commands for trial 0, step 5"), "{failure:?}");
    assert_eq!(Exit::Tampered.code(), 8);
}

#[test]
fn two_different_states_for_one_step_end_the_controller_as_tampered() {
    let d = dir("tamper-state");
    let path = scenario(&d, "tamper", 0.5, 1, 1500);
    let setup = Setup::load(&path, &Default::default()).unwrap();
    let timing = setup.timing();
    let (mut plant_end, mut controller_end) = channel::pair();
    let c = std::thread::scope(|scope| {
        let controller = scope.spawn(|| drive_plant(&setup, &mut controller_end, &opts(), &LearningFiles::default(), &mut Quiet));
        let t: &mut dyn Transport = &mut plant_end;
        let key = answer_hello(t, &setup, 0xfeed);
        let plan = plan_of(&setup, 0);
        t.send(&Message::Plan(plan).encode(key)).unwrap();
        // The controller fetches the reference, then asks for trial 0.
        let initial = loop {
            match next(t) {
                Message::ReferenceRequest { step } => {
                    let rows = setup.reference.rows()[step as usize..].iter().take(3).copied().collect();
                    t.send(&Message::Reference { step, rows }.encode(key)).unwrap();
                }
                Message::TrialRequest { trial: 0, trim } => break trim.unwrap().apply(&plan.start, &plan.limits).unwrap(),
                other => panic!("{other:?}"),
            }
        };
        t.send(&Message::TrialStart { trial: 0, initial }.encode(key)).unwrap();
        let state = |step: u64, z: f64| {
            let mut o = initial;
            o.position[2] += z;
            Message::State { trial: 0, step, time_ns: step * timing.step_ns, outputs: o, measured: o }.encode(key)
        };
        for k in 0..4u64 {
            t.send(&state(k, 0.0)).unwrap();
            let _ = next(t);
        }
        // State 3 again, other values: the controller has the first; this one contradicts it.
        t.send(&state(3, 0.5)).unwrap();
        controller.join().unwrap()
    });
    let failure = c.outcome.failure.expect("the controller flew on");
    assert_eq!(failure.exit, Exit::Tampered, "{failure:?}");
    assert!(failure.message.contains("two different States for trial 0, step 3"), "{failure:?}");
}

/// A plant (or someone with its key) whose plan claims 2^64 - 1 reference rows: the controller
/// refuses it naming the count, instead of trying to make room for them.
#[test]
fn a_plan_of_another_length_is_refused_not_allocated() {
    let d = dir("plan-rows");
    let path = scenario(&d, "rows", 0.5, 1, 1500);
    let setup = Setup::load(&path, &Default::default()).unwrap();
    let (mut plant_end, mut controller_end) = channel::pair();
    let c = std::thread::scope(|scope| {
        let controller = scope.spawn(|| drive_plant(&setup, &mut controller_end, &opts(), &LearningFiles::default(), &mut Quiet));
        let t: &mut dyn Transport = &mut plant_end;
        let key = answer_hello(t, &setup, 0xbeef);
        let plan = Plan { reference_rows: u64::MAX, ..plan_of(&setup, 0) };
        t.send(&Message::Plan(plan).encode(key)).unwrap();
        controller.join().unwrap()
    });
    let failure = c.outcome.failure.expect("the controller flew on");
    assert_eq!(failure.exit, Exit::Protocol, "{failure:?}");
    assert!(failure.message.contains(&format!("{} reference rows", u64::MAX)), "{failure:?}");
}
