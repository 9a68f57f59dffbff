//! docs/PROTOCOL.md's worked examples are the protocol: each decodes to a message of the kind
//! it is labelled with, and encoding that message gives the same bytes back.
// Test helpers: a failed unwrap here is a failed test.
#![allow(clippy::unwrap_used, clippy::panic)]

use quadhil_bridge::protocol::{run_key, Judgement, Message, Plan, Role, RunTerms, SoFar, StartLimits, Trim, HEADER, VERSION};
use quadhil_controller::trajectory::Reference;
use quadrotor::outputs::PlantOutputs;

const DOC: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/PROTOCOL.md");

/// The worked examples: what each shows, the message and the nonce it travels under.
fn worked() -> Vec<(String, Message, u64)> {
    let key = run_key(CONTROLLER, PLANT);
    let rest = PlantOutputs { position: [0.0, 0.0, 1.0], rotor_speed: [100.0; 4], ..PlantOutputs::default() };
    let digest: [u8; 32] = std::array::from_fn(|i| 0xa0 + i as u8);
    let hover = |z: f64| Reference { position: [0.0, 0.0, z], ..Reference::default() };
    let limits = StartLimits { tilt: 30f64.to_radians(), rate: 3.0, rotor_speed: 200.0 };
    vec![
        (
            "a controller of another team: zero digest and timing (take whatever the plant runs), its nonce 0123456789abcdef, its name \"pid 1.0\"".into(),
            Message::Hello { role: Role::Controller, terms: RunTerms::default(), nonce: CONTROLLER, name: "pid 1.0".into() },
            CONTROLLER,
        ),
        (
            "the plant's answer: its scenario digest (here a0 a1 ... bf), 1 ms steps (1 000 000 ns), 45 000 steps per trial, its own nonce fedcba9876543210, its name \"quadhil plant-node 0.1.0\"".into(),
            Message::Hello { role: Role::Plant, terms: RunTerms { digest, step_ns: 1_000_000, steps: 45_000 }, nonce: PLANT, name: "quadhil plant-node 0.1.0".into() },
            CONTROLLER,
        ),
        (
            "the plant's plan: 10 trials from trial 0, stop at 1 mm (epsilon 0.001), 45 001 reference rows, every trial from rest at [0, 0, 1] m with the rotors at 100 rad/s; trims within 30 degrees (0.5236 rad), 3 rad/s and 200 rad/s".into(),
            Message::Plan(Plan { trials: 10, first_trial: 0, epsilon: 1e-3, reference_rows: 45_001, start: rest, limits }),
            key,
        ),
        ("the controller asks for the reference from step 0".into(), Message::ReferenceRequest { step: 0 }, key),
        (
            "the plant's answer: steps 0, 1 and 2 of a hover at 1 m (position, velocity, acceleration, jerk, yaw and its two rates)".into(),
            Message::Reference { step: 0, rows: vec![hover(1.0); 3] },
            key,
        ),
        (
            "the controller is ready for trial 0 and asks to start level and at rest with the rotors at 100.5 rad/s".into(),
            Message::TrialRequest { trial: 0, trim: Some(Trim([0.0, 0.0, 0.0, 0.0, 0.0, 100.5, 100.5, 100.5, 100.5])) },
            key,
        ),
        (
            "the plant starts trial 0 from its plan's start with that trim: at rest at [0, 0, 1] m, rotors at 100.5 rad/s".into(),
            Message::TrialStart { trial: 0, initial: PlantOutputs { rotor_speed: [100.5; 4], ..rest } },
            key,
        ),
        (
            "trial 0, step 1, t = 1 ms (1 000 000 ns): the vehicle at rest at [0, 0, 1] m, rotors at 100 rad/s; truth, then the same measured".into(),
            Message::State { trial: 0, step: 1, time_ns: 1_000_000, outputs: rest, measured: rest },
            key,
        ),
        ("trial 0, step 1: rotor speeds 100.5, 99.5, 100.5, 99.5 rad/s".into(), Message::Command { trial: 0, step: 1, rotor_speed: [100.5, 99.5, 100.5, 99.5] }, key),
        (
            "the plant's judgement of trial 0: max |e| 0.5, 0.25, 0.125 m and 0 rad, RMS 0.25, 0.125, 0.0625 m and 0 rad; not converged so far; another trial follows".into(),
            Message::TrialEnd {
                trial: 0,
                judgement: Judgement { max_abs: [0.5, 0.25, 0.125, 0.0], rms: [0.25, 0.125, 0.0625, 0.0], so_far: SoFar::NotConverged, another: true },
            },
            key,
        ),
        ("the run is over (the side that ends it says so, the other answers with the same bytes)".into(), Message::Shutdown, key),
        ("the sender stops at trial 0, step 7 with exit code 6 (diverged), reason \"diverged\"".into(), Message::Error { trial: 0, step: 7, code: 6, reason: "diverged".into() }, key),
    ]
}

/// The "Worked examples" section as `worked` makes it.
fn section() -> String {
    let mut out = String::from("## Worked examples\n\nEach message below is shown as its bytes in hex, 16 per line (`cargo test -p quadhil-bridge --test protocol_doc -- --ignored write_the_worked_examples` writes this section).\n");
    for (what, m, nonce) in worked() {
        let bytes = m.encode(nonce);
        let under = if nonce == CONTROLLER { "nonce 0123456789abcdef".to_string() } else { format!("run key {nonce:016x}") };
        out.push_str(&format!("\n**{}**: {what} ({} bytes, {under}):\n\n<!-- example: {} -->\n```text\n", m.name(), bytes.len(), m.name()));
        for line in bytes.chunks(16) {
            out.push_str(&line.iter().map(|b| format!("{b:02x}")).collect::<Vec<_>>().join(" "));
            out.push('\n');
        }
        out.push_str("```\n");
    }
    out
}

/// Rewrites the section (the doc's own test then checks it).
#[test]
#[ignore]
fn write_the_worked_examples() {
    let doc = std::fs::read_to_string(DOC).unwrap();
    let start = doc.find("## Worked examples").unwrap();
    let end = doc[start + 3..].find("\n## ").map_or(doc.len(), |i| start + 3 + i + 1);
    std::fs::write(DOC, format!("{}{}{}", &doc[..start], section(), &doc[end..])).unwrap();
}

#[test]
fn the_worked_examples_are_the_codecs() {
    let doc = std::fs::read_to_string(DOC).unwrap();
    assert!(doc.contains(&section()), "docs/PROTOCOL.md's worked examples are stale: run write_the_worked_examples (see the section)");
}

fn examples() -> Vec<(String, Vec<u8>)> {
    let doc = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/PROTOCOL.md")).unwrap();
    let mut out = vec![];
    let mut lines = doc.lines();
    while let Some(line) = lines.next() {
        let Some(name) = line.strip_prefix("<!-- example: ").and_then(|r| r.strip_suffix(" -->")) else { continue };
        assert_eq!(lines.next(), Some("```text"), "example {name}");
        let mut bytes = vec![];
        for l in lines.by_ref().take_while(|l| *l != "```") {
            bytes.extend(l.split_whitespace().map(|b| u8::from_str_radix(b, 16).unwrap()));
        }
        out.push((name.to_string(), bytes));
    }
    out
}

#[test]
fn every_worked_example_decodes_and_encodes_back() {
    let ex = examples();
    let names: Vec<&str> = ex.iter().map(|(n, _)| n.as_str()).collect();
    for kind in ["Hello", "TrialStart", "State", "Command", "TrialEnd", "Shutdown", "Error", "Plan", "Reference", "ReferenceRequest", "TrialRequest"] {
        assert!(names.contains(&kind), "no worked example of {kind}");
    }
    for (name, bytes) in &ex {
        assert!(bytes.len() >= HEADER && bytes[2] == VERSION, "{name}");
        let frame = Message::decode(bytes).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(frame.message.name(), name);
        assert_eq!(&frame.message.encode(frame.nonce), bytes, "{name} does not encode back to the documented bytes");
        // Hellos under the controller's nonce, the rest under the run key of both.
        let want = if name == "Hello" { CONTROLLER } else { run_key(CONTROLLER, PLANT) };
        assert_eq!(frame.nonce, want, "{name}");
    }
    let nonces: Vec<u64> = ex
        .iter()
        .filter_map(|(_, b)| match Message::decode(b).ok()?.message {
            Message::Hello { nonce, .. } => Some(nonce),
            _ => None,
        })
        .collect();
    assert_eq!(nonces, [CONTROLLER, PLANT], "the controller's Hello, then the plant's answer");
    let doc = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/PROTOCOL.md")).unwrap();
    assert!(doc.contains(&format!("it is {:016x}, the key of the examples below", run_key(CONTROLLER, PLANT))), "the documented run key");
}

const CONTROLLER: u64 = 0x0123_4567_89ab_cdef;
const PLANT: u64 = 0xfedc_ba98_7654_3210;

#[test]
fn run_keys_are_of_both_nonces() {
    assert_ne!(run_key(1, 2), run_key(1, 3));
    assert_ne!(run_key(1, 2), run_key(2, 1));
    assert_ne!(run_key(1, 2), 0);
}

#[test]
fn the_documented_version_is_the_one_spoken() {
    let doc = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/PROTOCOL.md")).unwrap();
    assert!(doc.starts_with(&format!("# The quadhil lockstep protocol, version {VERSION}\n")));
}
