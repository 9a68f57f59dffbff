//! One scenario, the same bits: over in-process, iceoryx2 and zenoh (peer and through a router),
//! run after run, with the controller or the plant randomly delayed, and equal to the controller
//! direct run (the dynamics without FMU or transport).

mod common;
use common::*;
use std::process::{Command, Stdio};
use std::time::Duration;

#[test]
fn every_transport_gives_the_reference_digest() {
    let d = dir("determinism");
    // 3 trials of 10 s of the paper scenario.
    let s = scenario(&d, "paper-short", 10.0, 3, 5000);
    let reference = reference_digest(&s);
    assert_eq!(reference.len(), 64);

    let (o, in_process) = hil(&s, "in-process", &d.join("in-process"), &[]);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(in_process, reference, "in-process bridge (FMU via fmi crate) vs direct");

    for wait in ["event", "spin-then-block"] {
        let (o, digest) = hil(&s, "iceoryx2", &d.join(format!("iceoryx2-{wait}")), &["--iceoryx-wait", wait]);
        assert!(o.status.success(), "{}", text(&o));
        assert_eq!(digest, reference, "iceoryx2 {wait}");
    }

    // Peer to peer over TCP twice, over a Unix socket, and over a Unix socket with every message
    // in zenoh's shared memory (the same-host options docs/BENCHMARKS.md compares).
    for (run, link, shared_memory) in [(0, "tcp", false), (1, "tcp", false), (2, "unixsock-stream", false), (3, "unixsock-stream", true)] {
        let endpoint = match link {
            "tcp" => format!("tcp/127.0.0.1:{}", free_port()),
            _ => format!("unixsock-stream/{}", d.join(format!("zenoh-{run}.sock")).display()),
        };
        let mut args = vec!["--zenoh-endpoint", &endpoint];
        if shared_memory {
            args.push("--zenoh-shared-memory");
        }
        let (o, digest) = hil(&s, "zenoh", &d.join(format!("zenoh-peer-{run}")), &args);
        assert!(o.status.success(), "{}", text(&o));
        assert_eq!(digest, reference, "zenoh peer, run {run}: {endpoint}, shared memory {shared_memory}");
    }

    // Client mode through the real zenoh router.
    let router_endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let mut router =
        Command::new(zenohd()).args(["-l", &router_endpoint, "--no-multicast-scouting"]).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap();
    let addr = router_endpoint.trim_start_matches("tcp/").to_string();
    let up = std::time::Instant::now();
    while std::net::TcpStream::connect(&addr).is_err() {
        assert!(up.elapsed() < Duration::from_secs(20), "the router never listened on {addr}");
        std::thread::sleep(Duration::from_millis(20));
    }
    let (o, digest) = hil(&s, "zenoh", &d.join("zenoh-client"), &["--zenoh-mode", "client", "--zenoh-router", &router_endpoint]);
    let _ = router.kill();
    let _ = router.wait();
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(digest, reference, "zenoh client through a router");
}

#[test]
fn delays_change_nothing() {
    let d = dir("chaos");
    let s = scenario(&d, "paper-chaos", 2.0, 2, 5000);
    let reference = reference_digest(&s);
    let (o, digest) = hil(&s, "iceoryx2", &d.join("controller-delayed"), &["--chaos-max-us", "300", "--chaos-seed", "11"]);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(digest, reference, "controller delayed by 0..300 us per reply");
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let (o, digest) = hil(&s, "zenoh", &d.join("plant-slowed"), &["--slow-us", "300", "--chaos-seed", "5", "--zenoh-endpoint", &endpoint]);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(digest, reference, "plant slowed by 0..300 us per step");
    let (o, digest) = hil(&s, "in-process", &d.join("in-process-delayed"), &["--chaos-max-us", "200", "--slow-us", "200"]);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(digest, reference);
}

/// The gps-grade scenario shortened (3 trials of 3 s): noise, a sensor delay the controller is
/// told, the Kalman estimator and its smoother give the direct run's bits over in-process and
/// zenoh, with the controller delayed at random.
#[test]
fn the_estimator_gives_the_same_bits_over_every_transport() {
    let d = dir("estimator");
    let toml = std::fs::read_to_string(root().join("scenarios/gps-grade.toml")).unwrap();
    let s = d.join("gps-short.toml");
    std::fs::write(&s, toml.replace("duration = 45.0", "duration = 3.0").replace("iterations = 30", "iterations = 3")).unwrap();
    let reference = reference_digest(&s);
    let (o, digest) = hil(&s, "in-process", &d.join("in-process"), &["--chaos-max-us", "100", "--chaos-seed", "3"]);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(digest, reference, "in-process vs direct");
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let (o, digest) = hil(&s, "zenoh", &d.join("zenoh"), &["--zenoh-endpoint", &endpoint]);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(digest, reference, "zenoh peer vs direct");
}
