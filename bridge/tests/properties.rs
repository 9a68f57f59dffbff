//! The protocol decoder meets arbitrary bytes (a stranger on the network, a damaged link) with an
//! error, never a panic or a hang.
// Test helpers: a failed unwrap here is a failed test.
#![allow(clippy::unwrap_used)]

use proptest::prelude::*;
use quadhil_bridge::protocol::{Judgement, Message, Plan, Role, RunTerms, SoFar, StartLimits, Trim};
use quadhil_controller::trajectory::Reference;
use quadrotor::outputs::PlantOutputs;

fn valid() -> Vec<Vec<u8>> {
    [
        Message::Hello { role: Role::Controller, terms: RunTerms { digest: [3; 32], step_ns: 1_000_000, steps: 10 }, nonce: 0x1234, name: "ctl 1".into() },
        Message::TrialStart { trial: 1, initial: PlantOutputs::default() },
        Message::State { trial: 1, step: 7, time_ns: 7_000_000, outputs: PlantOutputs::default(), measured: PlantOutputs::default() },
        Message::Command { trial: 1, step: 7, rotor_speed: [100.0; 4] },
        Message::TrialEnd { trial: 1, judgement: Judgement { max_abs: [1.0; 4], rms: [0.5; 4], so_far: SoFar::NotConverged, another: true } },
        Message::Shutdown,
        Message::Error { trial: 0, step: 0, code: 4, reason: "why".into() },
        Message::Plan(Plan {
            trials: 3,
            first_trial: 0,
            epsilon: 1e-3,
            reference_rows: 11,
            start: PlantOutputs::default(),
            limits: StartLimits { tilt: 0.5, rate: 3.0, rotor_speed: 200.0 },
        }),
        Message::Reference { step: 3, rows: vec![Reference::default(); 3] },
        Message::ReferenceRequest { step: 3 },
        Message::TrialRequest { trial: 1, trim: Some(Trim([0.0, 0.0, 0.0, 0.0, 0.0, 100.0, 100.0, 100.0, 100.0])) },
    ]
    .iter()
    .map(|m| m.encode(0x1234))
    .collect()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
        let _ = Message::decode(&bytes);
    }

    #[test]
    fn damaged_messages_are_refused_or_decode_to_finite_values(which in 0usize..11, at in 0usize..200, value in any::<u8>(), cut in 0usize..200) {
        let mut bytes = valid()[which].clone();
        let at = at % bytes.len();
        bytes[at] = value;
        bytes.truncate(cut.max(1).min(bytes.len()));
        if let Ok(frame) = Message::decode(&bytes) {
            // Whatever decodes is a well-formed message: its numbers are finite.
            match frame.message {
                Message::State { outputs, measured, .. } => prop_assert!(outputs.is_finite() && measured.is_finite()),
                Message::TrialStart { initial, .. } => prop_assert!(initial.is_finite()),
                Message::Command { rotor_speed, .. } => prop_assert!(rotor_speed.iter().all(|v| v.is_finite())),
                Message::Error { reason, .. } => prop_assert!(reason.len() <= 400),
                Message::Plan(p) => prop_assert!(p.start.is_finite() && p.epsilon.is_finite()),
                Message::Reference { rows, .. } => prop_assert!(!rows.is_empty() && rows.len() <= 3 && rows.iter().all(|r| r.to_array().iter().all(|v| v.is_finite()))),
                Message::TrialRequest { trim: Some(t), .. } => prop_assert!(t.0.iter().all(|v| v.is_finite())),
                Message::Hello { name, .. } => prop_assert!(name.len() <= 64 * 10),
                _ => {}
            }
        }
    }
}
