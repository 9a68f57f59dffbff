//! A watcher meets a hostile telemetry publisher: oversized samples and garbage are skipped
//! unread, the next real Status is returned, and silence is a clean None.
// Test helpers: a failed unwrap here is a failed test.
#![allow(clippy::unwrap_used, clippy::panic)]

mod common;

use common::free_port;
use quadhil_bridge::telemetry::{telemetry_key, RunState, Status, Watcher, MAX_STATUS_BYTES};
use std::time::{Duration, Instant};
use zenoh::Wait;

#[test]
fn garbage_and_giants_are_skipped() {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", r#""peer""#).unwrap();
    c.insert_json5("listen/endpoints", &format!(r#"["{endpoint}"]"#)).unwrap();
    c.insert_json5("scouting/multicast/enabled", "false").unwrap();
    let z = zenoh::open(c).wait().unwrap();
    let publisher = z.declare_publisher(telemetry_key("hostile")).wait().unwrap();
    let watcher = Watcher::connect(&endpoint, None, "hostile").unwrap();
    let up = Instant::now();
    while !publisher.matching_status().wait().unwrap().matching() {
        assert!(up.elapsed() < Duration::from_secs(20), "the watcher never subscribed");
        std::thread::sleep(Duration::from_millis(10));
    }
    let real = Status { version: 1, session: "hostile".into(), state: RunState::Done, trials_done: 3, ..Status::default() };
    // A valid Status, padded past the limit (JSON allows the trailing spaces): read, it would win.
    let mut giant = serde_json::to_vec(&Status { trials_done: 99, ..real.clone() }).unwrap();
    giant.resize(MAX_STATUS_BYTES + 1, b' ');
    publisher.put(giant).wait().unwrap();
    publisher.put(vec![0xffu8; 100]).wait().unwrap();
    publisher.put(serde_json::to_vec(&real).unwrap()).wait().unwrap();
    let got = watcher.next(Duration::from_secs(10)).unwrap().unwrap();
    assert_eq!(got, real, "the first message read must be the real one");
    assert_eq!(watcher.next(Duration::from_millis(300)).unwrap(), None);
}
