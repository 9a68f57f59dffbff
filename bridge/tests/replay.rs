//! Replay (issue 21): a recorded run's messages sent again byte for byte. Both sides make the
//! run key, so a replayed controller cannot fly a new plant (the real controller then flies it
//! to the digest it has alone) and a replayed plant cannot answer a new controller.
// Test helpers: a failed unwrap here is a failed test.
#![allow(clippy::unwrap_used, clippy::panic)]

mod common;

use common::*;
use quadhil_bridge::lockstep::{drive_plant, serve_plant, LearningFiles, NodeOptions};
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
