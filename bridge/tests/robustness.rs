//! What must not end a run, and what must not be mistaken for the peer (issue 10): a slow
//! learning update, a stopped and continued process, a stale duplicate, a second node on the
//! session, a plant that diverges.
// Test helpers: a failed unwrap here is a failed test.
#![allow(clippy::unwrap_used)]

mod common;
use common::*;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn node(exe: &str, scenario: &std::path::Path, session: &str, transport: &str, extra: &[&str]) -> Command {
    let mut c = Command::new(exe);
    c.args(["--scenario"]).arg(scenario).args(["--transport", transport, "--session", session]).args(extra);
    c
}

fn spawn(mut c: Command) -> Child {
    c.stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap()
}

fn wait_for_rows(trace: &std::path::Path, rows: usize) {
    let start = Instant::now();
    while trace_rows(trace) < rows {
        assert!(start.elapsed() < Duration::from_secs(60), "the run never got going");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// A 40 s fuzzy trial learns for about 2 s here, longer than the 1 s message timeout: the
/// plant must wait for the learning, not call the controller silent (it did, 7 times of 7).
#[test]
fn a_slow_learning_update_is_not_a_dead_peer() {
    let d = dir("slow-learning");
    let s = scenario(&d, "slow-learning", 40.0, 2, 1000);
    let (o, digest) = hil(&s, "in-process", &d.join("run"), &[]);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(digest, reference_digest(&s));
}

/// Ctrl-Z then fg, a debugger, a cgroup freezer: the waits of a stopped and continued node are
/// interrupted by the signal, which is no error (iceoryx2 nodes died in 7 of 8 runs).
#[test]
fn stopping_and_continuing_a_node_changes_nothing() {
    let d = dir("sigstop");
    let s = scenario(&d, "sigstop", 8.0, 2, 5000);
    let sess = session("sigstop");
    let trace = d.join("trace.csv");
    let digest = d.join("digest.txt");
    let (trace_arg, digest_arg) = (trace.display().to_string(), digest.display().to_string());
    let plant = spawn(node(PLANT, &s, &sess, "iceoryx2", &["--trace", &trace_arg, "--digest-file", &digest_arg]));
    let controller = spawn(node(CONTROLLER, &s, &sess, "iceoryx2", &[]));
    wait_for_rows(&trace, 20);
    for pid in [controller.id(), plant.id(), controller.id()] {
        for sig in ["-STOP", "-CONT"] {
            assert!(Command::new("kill").args([sig, &pid.to_string()]).status().unwrap().success());
            std::thread::sleep(Duration::from_millis(150));
        }
    }
    let (p, c) = (wait(plant, Duration::from_secs(120)), wait(controller, Duration::from_secs(120)));
    assert!(p.status.success(), "{}", text(&p));
    assert!(c.status.success(), "{}", text(&c));
    assert_eq!(std::fs::read_to_string(&digest).unwrap().trim(), reference_digest(&s));
}

/// A copy of the last command of a trial arrives while the plant waits for TrialEnd: stale,
/// dropped and counted, never a protocol error (it was exit 4).
#[test]
fn a_stale_command_after_the_trial_is_dropped() {
    let d = dir("stale");
    let s = scenario(&d, "stale", 2.0, 2, 5000);
    for transport in ["in-process", "iceoryx2"] {
        let (o, digest) = hil(&s, transport, &d.join(transport), &["--fault", "duplicate-at:1999"]);
        assert!(o.status.success(), "{transport}: {}", text(&o));
        assert_eq!(digest, reference_digest(&s), "{transport}");
    }
    let (o, _) = hil(&s, "iceoryx2", &d.join("mid-trial"), &["--fault", "duplicate-at:500"]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("1 stale"), "the copy is counted: {}", text(&o));
}

/// A second plant or controller started on a running session is refused with a clear message
/// and exit 5; the running pair carries on to the digest it would have had alone.
#[test]
fn a_second_node_on_the_session_is_refused_and_the_pair_carries_on() {
    let d = dir("duplicate");
    let s = scenario(&d, "duplicate", 3.0, 2, 5000);
    let sess = session("duplicate");
    let trace = d.join("trace.csv");
    let digest = d.join("digest.txt");
    let (trace_arg, digest_arg) = (trace.display().to_string(), digest.display().to_string());
    // Paced in real time (6 s), so the pair is still flying when the second nodes come, on a
    // loaded machine too (unpaced it ends in half a second); pacing never changes the digest.
    let plant = spawn(node(PLANT, &s, &sess, "iceoryx2", &["--trace", &trace_arg, "--digest-file", &digest_arg, "--real-time", "1.0"]));
    let controller = spawn(node(CONTROLLER, &s, &sess, "iceoryx2", &[]));
    wait_for_rows(&trace, 20);
    let second_plant = run(node(PLANT, &s, &sess, "iceoryx2", &[]), Duration::from_secs(60));
    assert_eq!(second_plant.status.code(), Some(5), "{}", text(&second_plant));
    assert!(text(&second_plant).contains("already under way"), "{}", text(&second_plant));
    let second_controller = run(node(CONTROLLER, &s, &sess, "iceoryx2", &[]), Duration::from_secs(60));
    assert_eq!(second_controller.status.code(), Some(5), "{}", text(&second_controller));
    assert!(text(&second_controller).contains("already under way"), "{}", text(&second_controller));
    let (p, c) = (wait(plant, Duration::from_secs(120)), wait(controller, Duration::from_secs(120)));
    assert!(p.status.success(), "the running plant: {}", text(&p));
    assert!(c.status.success(), "the running controller: {}", text(&c));
    assert_eq!(std::fs::read_to_string(&digest).unwrap().trim(), reference_digest(&s));
    assert!(text(&p).contains("foreign messages dropped"), "{}", text(&p));
}

/// A state that becomes non-finite ends the run with verdict diverged (exit 6) on every
/// transport, at the same trial, step and channel, with the trace so far on disk.
#[test]
fn a_diverging_plant_gives_the_same_verdict_everywhere() {
    let d = dir("diverge");
    let base = std::fs::read_to_string(scenario(&d, "base", 2.0, 2, 5000)).unwrap();
    let s = d.join("diverge.toml");
    std::fs::write(&s, base.replace("[controller]", "[plant]\nrotational_drag = [100.0, 100.0, 100.0]\n\n[controller]")).unwrap();
    for transport in ["direct", "in-process", "iceoryx2"] {
        let (o, digest) = hil(&s, transport, &d.join(transport), &[]);
        assert_eq!(o.status.code(), Some(6), "{transport}: {}", text(&o));
        assert!(digest.is_empty(), "{transport}: a diverged run has no digest");
        let log = text(&o);
        assert!(log.contains("trial 0, step 7") && log.contains("vx = NaN") && log.contains("non-finite"), "{transport}: {log}");
        assert_eq!(trace_rows(&d.join(transport).join("trace.csv")), 1, "{transport}: the samples before it are kept");
    }
}

/// Seeded sensor noise, a sensor and an actuator delay and a controller whose model is wrong:
/// still one digest over every transport, run after run.
#[test]
fn noise_delays_and_a_wrong_model_are_deterministic_everywhere() {
    let d = dir("noise");
    let base = std::fs::read_to_string(scenario(&d, "base", 2.0, 2, 5000)).unwrap();
    let s = d.join("noise.toml");
    let noisy = base.replace(
        "[learning]",
        "[controller.model]\nmass = 1.2\n\n[sensor]\nseed = 9\nposition_noise = 1e-4\nattitude_noise = 1e-4\nvelocity_noise = 1e-3\ndelay_steps = 2\n\n[actuator]\ndelay_steps = 1\n\n[learning]",
    );
    std::fs::write(&s, noisy).unwrap();
    let reference = reference_digest(&s);
    for (transport, out) in [("direct", "direct"), ("direct", "direct-again"), ("in-process", "in-process"), ("iceoryx2", "iceoryx2")] {
        let (o, digest) = hil(&s, transport, &d.join(out), &[]);
        assert!(o.status.success(), "{transport}: {}", text(&o));
        assert_eq!(digest, reference, "{transport}");
    }
    // The noise is really there: the measured columns differ from the true ones.
    let t = std::fs::read_to_string(d.join("direct").join("trace.csv")).unwrap();
    let header: Vec<&str> = t.lines().next().unwrap().split(',').collect();
    let (x, x_m) = (header.iter().position(|c| *c == "x").unwrap(), header.iter().position(|c| *c == "x_m").unwrap());
    let row: Vec<f64> = t.lines().nth(50).unwrap().split(',').map(|v| v.parse().unwrap()).collect();
    assert!((row[x] - row[x_m]).abs() > 0.0 && (row[x] - row[x_m]).abs() < 1e-2, "{} vs {}", row[x], row[x_m]);
}

/// One lost Command while a stranger floods the session's keys with garbage: the re-send timer
/// counts only messages of the run, so the controller re-sends within a period and the run ends
/// with the digest it has alone (before, the flood held the re-send back until the plant timed
/// out). The flood starts before the controller, so the handshake is flooded too.
#[test]
fn a_lost_command_in_a_strangers_flood_is_resent_and_the_run_completes() {
    use zenoh::Wait;
    let d = dir("flood");
    let s = scenario(&d, "flood", 2.0, 2, 2000);
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let sess = session("flood");
    let (trace, digest) = (d.join("trace.csv"), d.join("digest.txt"));
    let (trace_arg, digest_arg) = (trace.display().to_string(), digest.display().to_string());
    let plant = spawn(node(PLANT, &s, &sess, "zenoh", &["--zenoh-endpoint", &endpoint, "--trace", &trace_arg, "--digest-file", &digest_arg]));
    let mut config = zenoh::Config::default();
    config.insert_json5("mode", r#""client""#).unwrap();
    config.insert_json5("connect/endpoints", &format!(r#"["{endpoint}"]"#)).unwrap();
    config.insert_json5("scouting/multicast/enabled", "false").unwrap();
    config.insert_json5("connect/timeout_ms", "20000").unwrap();
    let z = zenoh::open(config).wait().unwrap();
    let flooding = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(true));
    let flood = {
        let (flooding, sess) = (flooding.clone(), sess.clone());
        std::thread::spawn(move || -> u64 {
            let (command, state) = (format!("quadhil/{sess}/command"), format!("quadhil/{sess}/state"));
            let mut puts = 0;
            while flooding.load(std::sync::atomic::Ordering::Relaxed) {
                for key in [&command, &state] {
                    if z.put(key, vec![0x51u8, 0x48, 0x03, 0x05, 0xee, 0xee]).wait().is_ok() {
                        puts += 1;
                    }
                }
                std::thread::sleep(Duration::from_micros(500));
            }
            puts
        })
    };
    std::thread::sleep(Duration::from_millis(300));
    let controller = spawn(node(CONTROLLER, &s, &sess, "zenoh", &["--zenoh-endpoint", &endpoint, "--fault", "lose-at:300"]));
    let (c, p) = (wait(controller, Duration::from_secs(120)), wait(plant, Duration::from_secs(120)));
    flooding.store(false, std::sync::atomic::Ordering::Relaxed);
    let puts = flood.join().unwrap();
    assert!(c.status.success() && p.status.success(), "{}\n{}", text(&c), text(&p));
    assert!(puts > 1000, "the flood ran ({puts} puts)");
    let (c, p) = (text(&c), text(&p));
    assert!(!p.contains(" 0 foreign messages dropped") && !c.contains(" 0 foreign messages dropped"), "the flood reached both nodes: {p}\n{c}");
    assert!(!c.contains("dropped, 0 re-sent"), "the lost command was re-sent: {c}");
    assert_eq!(std::fs::read_to_string(&digest).unwrap().trim(), reference_digest(&s));
}

/// The run's last message lost (the secure-lab CI run and one soak run of 20 ended "controller
/// silent at trial N, step 0" after all trials: the controller left right after its final
/// message): the plant ends the run and waits for the controller's answer to its Shutdown,
/// re-sending its own; the controller answers each repeat, so the answer it "loses" (the fault)
/// comes with the next, and both end the completed run with exit 0, no warning, and the digest
/// the run has alone.
#[test]
fn a_lost_final_shutdown_is_resent_until_the_plant_confirms_it() {
    let d = dir("lost-end");
    let s = scenario(&d, "lost-end", 1.0, 2, 2000);
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let sess = session("lostend");
    let digest = d.join("digest.txt");
    let digest_arg = digest.display().to_string();
    let plant = spawn(node(PLANT, &s, &sess, "zenoh", &["--zenoh-endpoint", &endpoint, "--digest-file", &digest_arg]));
    let controller = spawn(node(CONTROLLER, &s, &sess, "zenoh", &["--zenoh-endpoint", &endpoint, "--fault", "lose-shutdown"]));
    let (c, p) = (wait(controller, Duration::from_secs(60)), wait(plant, Duration::from_secs(60)));
    let (ct, pt) = (text(&c), text(&p));
    assert!(c.status.success() && p.status.success(), "{ct}\n{pt}");
    assert!(pt.contains("plant: 2 trials") && !pt.contains("dropped, 0 re-sent"), "the plant re-sent its Shutdown: {pt}");
    assert!(!pt.contains("did not confirm") && !ct.contains("did not confirm"), "the end was confirmed: {pt}\n{ct}");
    assert_eq!(std::fs::read_to_string(&digest).unwrap().trim(), reference_digest(&s));
    // In process (over channels) too.
    let (o, digest) = hil(&s, "in-process", &d.join("in-process"), &["--fault", "lose-shutdown"]);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(digest, reference_digest(&s));
}
