//! docs/PROTOCOL.md's worked examples are the protocol: each decodes to a message of the kind
//! it is labelled with, and encoding that message gives the same bytes back.
// Test helpers: a failed unwrap here is a failed test.
#![allow(clippy::unwrap_used, clippy::panic)]

use quadhil_bridge::protocol::{run_key, Message, HEADER, VERSION};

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
    for kind in ["Hello", "TrialStart", "State", "Command", "TrialEnd", "Shutdown", "Error"] {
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
