//! Faults end the run within the timeout with a clear error and a non-zero exit; nothing hangs;
//! the trace up to the fault is on disk.

mod common;
use common::*;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const TIMEOUT_MS: u64 = 1000;

/// Waits until the lockstep is under way: the plant's trace has `rows` samples on disk.
fn wait_for_rows(trace: &std::path::Path, rows: usize) {
    let start = Instant::now();
    while trace_rows(trace) < rows {
        assert!(start.elapsed() < Duration::from_secs(60), "the run never got going");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn node(exe: &str, scenario: &std::path::Path, session: &str, transport: &str, extra: &[&str]) -> Command {
    let mut c = Command::new(exe);
    c.args(["--scenario"]).arg(scenario).args(["--transport", transport, "--session", session]).args(extra);
    c
}

#[test]
fn killing_the_controller_mid_trial_ends_the_plant_with_an_error() {
    let d = dir("kill");
    let s = scenario(&d, "kill", 45.0, 2, TIMEOUT_MS);
    let sess = session("kill");
    let trace = d.join("trace.csv");
    let trace_arg = trace.display().to_string();
    let plant = node(PLANT, &s, &sess, "iceoryx2", &["--trace", &trace_arg]).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    let mut controller = node(CONTROLLER, &s, &sess, "iceoryx2", &[]).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap();
    wait_for_rows(&trace, 20);
    controller.kill().unwrap();
    let killed_at = Instant::now();
    let _ = controller.wait();
    let out = wait(plant, Duration::from_secs(30));
    let log = text(&out);
    assert_eq!(out.status.code(), Some(3), "{log}");
    // Either the plant waits out the timeout, or its next send finds the controller's end gone.
    assert!(log.contains("controller silent for 1000 ms at trial 0, step") || log.contains("peer gone: cannot send State at trial 0, step"), "{log}");
    assert!(killed_at.elapsed() < Duration::from_secs(10), "the plant took {:?} to give up", killed_at.elapsed());
    assert!(trace_rows(&trace) > 10, "the trace up to the fault is on disk");
    assert!(log.contains("the trace up to the error is in"), "{log}");
}

#[test]
fn killing_the_plant_ends_the_controller_with_an_error() {
    let d = dir("kill-plant");
    let s = scenario(&d, "kill-plant", 45.0, 2, TIMEOUT_MS);
    let sess = session("killp");
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let trace = d.join("trace.csv");
    let trace_arg = trace.display().to_string();
    let mut plant =
        node(PLANT, &s, &sess, "zenoh", &["--zenoh-endpoint", &endpoint, "--trace", &trace_arg]).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap();
    let controller = node(CONTROLLER, &s, &sess, "zenoh", &["--zenoh-endpoint", &endpoint]).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    wait_for_rows(&trace, 20);
    plant.kill().unwrap();
    let _ = plant.wait();
    let out = wait(controller, Duration::from_secs(30));
    let log = text(&out);
    assert_eq!(out.status.code(), Some(3), "{log}");
    assert!(log.contains("plant silent for 1000 ms at trial 0, step") || log.contains("peer gone: cannot send Command at trial 0"), "{log}");
}

#[test]
fn a_controller_that_stops_answering_is_reported() {
    let d = dir("silent");
    let s = scenario(&d, "silent", 2.0, 1, TIMEOUT_MS);
    let (o, digest) = hil(&s, "iceoryx2", &d.join("run"), &["--fault", "silent-at:500"]);
    let log = text(&o);
    assert!(!o.status.success(), "{log}");
    assert!(digest.is_empty());
    assert!(log.contains("controller silent for 1000 ms at trial 0, step 500"), "{log}");
    // Steps 0..499 were recorded (every 10th sample: 50 rows).
    assert_eq!(trace_rows(&d.join("run").join("trace.csv")), 50);
}

#[test]
fn a_command_for_the_wrong_step_is_a_protocol_error() {
    let d = dir("wrong-step");
    let s = scenario(&d, "wrong", 2.0, 1, TIMEOUT_MS);
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let (o, _) = hil(&s, "zenoh", &d.join("run"), &["--fault", "wrong-step-at:300", "--zenoh-endpoint", &endpoint]);
    let log = text(&o);
    assert_eq!(o.status.code(), Some(4), "{log}");
    assert!(log.contains("command for trial 0, step 301 while waiting for trial 0, step 300"), "{log}");
    assert_eq!(trace_rows(&d.join("run").join("trace.csv")), 30);
    // In process too.
    let (o, _) = hil(&s, "in-process", &d.join("in-process"), &["--fault", "wrong-step-at:300"]);
    assert_eq!(o.status.code(), Some(4), "{}", text(&o));
}

#[test]
fn nodes_with_different_scenarios_refuse_to_start() {
    let d = dir("mismatch");
    let a = scenario(&d, "a", 2.0, 2, TIMEOUT_MS);
    let b = scenario(&d, "b", 2.0, 3, TIMEOUT_MS);
    let sess = session("mismatch");
    let plant = node(PLANT, &a, &sess, "iceoryx2", &[]).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    let controller = node(CONTROLLER, &b, &sess, "iceoryx2", &[]).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    let (p, c) = (wait(plant, Duration::from_secs(30)), wait(controller, Duration::from_secs(30)));
    assert_eq!(p.status.code(), Some(5), "{}", text(&p));
    assert_eq!(c.status.code(), Some(5), "{}", text(&c));
    assert!(text(&p).contains("different scenario"), "{}", text(&p));
    assert!(text(&c).contains("different scenario") || text(&c).contains("refused"), "{}", text(&c));
}

#[test]
fn a_node_alone_gives_up_instead_of_waiting_forever() {
    let d = dir("alone");
    let s = scenario(&d, "alone", 2.0, 1, TIMEOUT_MS);
    let out = run(node(CONTROLLER, &s, &session("alone"), "iceoryx2", &[]), Duration::from_secs(30));
    assert_eq!(out.status.code(), Some(3), "{}", text(&out));
    assert!(text(&out).contains("the plant did not appear"), "{}", text(&out));
}

#[test]
fn a_crashed_iceoryx2_run_does_not_block_the_next_one() {
    let d = dir("crash");
    let s = scenario(&d, "crash", 20.0, 1, TIMEOUT_MS);
    let sess = session("crash");
    // Both nodes die hard in the middle of a trial, leaving their shared-memory resources behind.
    let mut plant = node(PLANT, &s, &sess, "iceoryx2", &[]).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap();
    let mut controller = node(CONTROLLER, &s, &sess, "iceoryx2", &[]).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap();
    std::thread::sleep(Duration::from_millis(1200));
    plant.kill().unwrap();
    controller.kill().unwrap();
    let _ = (plant.wait(), controller.wait());
    // The same session again: the dead nodes are cleaned up and the run completes correctly.
    let short = scenario(&d, "crash-again", 2.0, 1, TIMEOUT_MS);
    let trace = d.join("again.csv").display().to_string();
    let digest_file = d.join("digest.txt");
    let digest_arg = digest_file.display().to_string();
    let plant = node(PLANT, &short, &sess, "iceoryx2", &["--trace", &trace, "--digest-file", &digest_arg])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let controller = node(CONTROLLER, &short, &sess, "iceoryx2", &[]).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    let (p, c) = (wait(plant, Duration::from_secs(60)), wait(controller, Duration::from_secs(60)));
    assert!(p.status.success(), "{}", text(&p));
    assert!(c.status.success(), "{}", text(&c));
    let digest = std::fs::read_to_string(&digest_file).unwrap();
    assert_eq!(digest.trim(), reference_digest(&short));
}
