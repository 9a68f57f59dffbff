//! `--engine ray` on a real Ray cluster: a head and a second worker node on this machine (pip
//! `ray`, pinned, as scripts/test installs it). A 4-point sweep and a 20-sample Monte Carlo give
//! the local engine's digests and statistics; a Ray worker killed mid-point is retried by Ray and
//! the sweep completes with the same digests, the killed point's run gone with its worker.
// Test helpers: a failed unwrap here is a failed test.
#![allow(clippy::unwrap_used, clippy::panic)]

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

mod common;
use common::{quadhil, root};

fn dir(name: &str) -> PathBuf {
    common::fresh_dir("ray", name)
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// `ray ARGS` as the installed package runs it (no reliance on its script being on PATH).
fn ray(args: &[&str]) -> std::process::Output {
    Command::new("python3").args(["-m", "ray.scripts.scripts"]).args(args).output().unwrap()
}

/// A Ray cluster of two nodes of one CPU each on this machine, stopped when dropped.
struct Cluster {
    address: String,
}

impl Cluster {
    fn start() -> Cluster {
        let port = free_port().to_string();
        let address = format!("127.0.0.1:{port}");
        let cluster = Cluster { address: address.clone() };
        let head = ray(&["start", "--head", "--port", &port, "--num-cpus", "1", "--include-dashboard=false", "--disable-usage-stats"]);
        assert!(head.status.success(), "ray start --head: {}", String::from_utf8_lossy(&head.stderr));
        let worker = ray(&["start", "--address", &address, "--num-cpus", "1", "--disable-usage-stats"]);
        assert!(worker.status.success(), "ray start --address: {}", String::from_utf8_lossy(&worker.stderr));
        let began = Instant::now();
        loop {
            let o = Command::new("python3")
                .args(["-c", &format!("import ray; ray.init(address='{address}', logging_level='ERROR'); print(sum(1 for n in ray.nodes() if n['Alive']))")])
                .output()
                .unwrap();
            if String::from_utf8_lossy(&o.stdout).trim() == "2" {
                return cluster;
            }
            assert!(began.elapsed() < Duration::from_secs(120), "the cluster never had 2 nodes: {}", String::from_utf8_lossy(&o.stderr));
            std::thread::sleep(Duration::from_secs(1));
        }
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        let _ = ray(&["stop", "--force"]);
    }
}

/// The checkout's driver, whatever copy of quadhil_client is installed.
fn with_driver(c: &mut assert_cmd::Command) -> &mut assert_cmd::Command {
    c.env("PYTHONPATH", root().join("clients/python"))
}

fn json(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))).unwrap()
}

fn digests(sweep: &serde_json::Value) -> Vec<String> {
    sweep["points"].as_array().unwrap().iter().map(|p| p["trace_digest"].as_str().unwrap_or("none").to_string()).collect()
}

/// The paper's helix cut to `seconds` and `trials`.
fn scenario(d: &Path, name: &str, seconds: f64, trials: u32) -> PathBuf {
    let text = std::fs::read_to_string(root().join("scenarios/paper-helix.toml")).unwrap();
    let text = text.replace("duration = 45.0", &format!("duration = {seconds:?}")).replace("iterations = 10", &format!("iterations = {trials}"));
    assert!(text.contains(&format!("iterations = {trials}")));
    let p = d.join(format!("{name}.toml"));
    std::fs::write(&p, text).unwrap();
    p
}

/// A sweep with `args` in `out`, on the cluster (Some) or here; its sweep.json.
fn sweep(file: &Path, args: &[&str], out: &Path, cluster: Option<&Cluster>) -> (serde_json::Value, String) {
    let mut c = quadhil();
    c.arg("sweep").arg(file).args(args).arg("--out").arg(out);
    if let Some(cl) = cluster {
        with_driver(c.args(["--engine", "ray", "--address", &cl.address]));
    }
    let o = c.output().unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(o.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&o.stderr));
    (json(&out.join("sweep.json")), stdout)
}

/// The pid of a `quadhil run` a Ray worker flies for the campaign, once there is one.
fn a_running_point() -> (u32, u32) {
    let began = Instant::now();
    loop {
        for entry in std::fs::read_dir("/proc").unwrap().flatten() {
            let Ok(pid) = entry.file_name().to_string_lossy().parse::<u32>() else { continue };
            let Ok(cmd) = std::fs::read(entry.path().join("cmdline")) else { continue };
            let cmd = String::from_utf8_lossy(&cmd).replace('\0', " ");
            if cmd.contains(" run ") && cmd.contains("/quadhil-point-") {
                let stat = std::fs::read_to_string(entry.path().join("stat")).unwrap_or_default();
                // pid (comm) state ppid ...: the parent is the Ray worker.
                let ppid = stat.rsplit(')').next().and_then(|rest| rest.split_whitespace().nth(1)).and_then(|p| p.parse().ok());
                if let Some(ppid) = ppid {
                    return (pid, ppid);
                }
            }
        }
        assert!(began.elapsed() < Duration::from_secs(120), "no point ever ran on the cluster");
        std::thread::sleep(Duration::from_millis(10));
    }
}

#[test]
fn sweeps_and_monte_carlo_on_a_ray_cluster_match_the_local_engine_and_survive_a_killed_worker() {
    let d = dir("cluster");
    let cluster = Cluster::start();

    // 1. A 4-point sweep: every point's digest and every file a local point writes.
    let f = scenario(&d, "grid", 2.0, 3);
    let grid = ["--set", "plant.mass=0.9,1.0", "--set", "controller.scheme=pid-ilc,fuzzy-pid-ilc", "--no-plots"];
    let (here, _) = sweep(&f, &grid, &d.join("grid-local"), None);
    let (there, out) = sweep(&f, &grid, &d.join("grid-ray"), Some(&cluster));
    assert_eq!(digests(&there).len(), 4);
    assert_eq!(digests(&there), digests(&here), "{out}");
    assert!(digests(&there).iter().all(|d| d.len() == 64), "{there}");
    assert_eq!((there["engine"].as_str(), here["engine"].as_str()), (Some("ray"), Some("local")));
    for (a, b) in here["points"].as_array().unwrap().iter().zip(there["points"].as_array().unwrap()) {
        let (a, b) = (PathBuf::from(a["dir"].as_str().unwrap()), PathBuf::from(b["dir"].as_str().unwrap()));
        assert_eq!(a.file_name(), b.file_name(), "laid out as the local sweep's");
        for file in ["scenario.toml", "iterations.csv", "digest-chain.txt", "learning.bin", "traces/iteration-002.csv"] {
            assert_eq!(std::fs::read(a.join(file)).unwrap(), std::fs::read(b.join(file)).unwrap(), "{file} of {}", b.display());
        }
    }

    // 2. A 20-sample Monte Carlo: the same draws, digests and statistics, and the plot.
    let mc = [
        "--sample",
        "plant.mass=uniform(0.8,1.2)",
        "--sample",
        "sensor.position_noise=loguniform(1e-5,1e-3)",
        "--samples",
        "20",
        "--seed",
        "11",
        "--no-traces",
    ];
    let (here, _) = sweep(&f, &mc, &d.join("mc-local"), None);
    let (there, out) = sweep(&f, &mc, &d.join("mc-ray"), Some(&cluster));
    assert_eq!(digests(&there).len(), 20);
    assert_eq!(digests(&there), digests(&here), "{out}");
    assert_eq!(there["statistics"], here["statistics"]);
    assert_eq!(there["statistics"][0]["runs"].as_u64(), Some(20), "{}", there["statistics"]);
    assert!(d.join("mc-ray/plots/campaign.png").is_file());

    // 3. A Ray worker killed while it flies a point: Ray retries the task on another worker,
    //    and the killed worker's run does not outlive it.
    let long = scenario(&d, "long", 45.0, 40);
    let kill = ["--set", "plant.mass=0.9,1.0,1.1,1.2", "--no-traces", "--no-plots"];
    let ray_out = d.join("kill-ray");
    let mut c = Command::new(assert_cmd::cargo::cargo_bin("quadhil"));
    c.current_dir(root()).env("PYTHONPATH", root().join("clients/python"));
    c.arg("sweep").arg(&long).args(kill).arg("--out").arg(&ray_out).args(["--engine", "ray", "--address", &cluster.address]);
    let child = c.stdout(std::process::Stdio::piped()).stderr(std::process::Stdio::piped()).spawn().unwrap();
    let (run, worker) = a_running_point();
    let session = String::from_utf8_lossy(&std::fs::read(format!("/proc/{run}/cmdline")).unwrap())
        .split('\0')
        .skip_while(|a| *a != "--session")
        .nth(1)
        .unwrap()
        .to_string();
    assert!(Command::new("kill").args(["-KILL", &worker.to_string()]).status().unwrap().success());
    let began = Instant::now();
    while Path::new(&format!("/proc/{run}")).exists() && std::fs::read_to_string(format!("/proc/{run}/stat")).is_ok_and(|s| !s.contains(") Z")) {
        assert!(began.elapsed() < Duration::from_secs(10), "the killed worker's quadhil run {run} outlived it");
        std::thread::sleep(Duration::from_millis(20));
    }
    let o = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(o.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&o.stderr));
    let there = json(&ray_out.join("sweep.json"));
    let (here, _) = sweep(&long, &kill, &d.join("kill-local"), None);
    assert_eq!(digests(&there), digests(&here), "{stdout}");
    // The killed point was flown again, by another worker.
    let point = there["points"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["session"].as_str() == Some(&session))
        .unwrap_or_else(|| panic!("no point of session {session}: {there}"));
    let label =
        point["values"].as_array().unwrap().iter().map(|kv| format!("{}={}", kv[0].as_str().unwrap(), kv[1].as_str().unwrap())).collect::<Vec<_>>().join(" ");
    let line = stdout.lines().find(|l| l.starts_with(&format!("{label}:"))).unwrap_or_else(|| panic!("no line for {label}: {stdout}"));
    assert!(line.contains("flown") && !line.contains(&format!("worker {worker})")), "{line}");

    // 4. The robustness table as a campaign: the local table, row for row (but the seconds).
    let table = |engine: &[&str]| {
        let mut c = assert_cmd::Command::cargo_bin("robustness").unwrap();
        c.current_dir(root()).timeout(Duration::from_secs(600));
        let o = with_driver(c.args(["--rows", "nominal,mass x1.2", "--schemes", "pid-ilc,fuzzy-pid-ilc", "--iterations", "4"]).args(engine)).output().unwrap();
        assert!(o.status.success(), "{engine:?}: {}", String::from_utf8_lossy(&o.stderr));
        // The last column is the seconds per trial: a measurement, not a result.
        String::from_utf8_lossy(&o.stdout).lines().map(|l| l.trim_end_matches('|').rsplit_once('|').map_or(l, |(a, _)| a).to_string()).collect::<Vec<_>>()
    };
    let campaign = d.join("robustness").display().to_string();
    let (here, there) = (table(&[]), table(&["--engine", "ray", "--address", &cluster.address, "--campaign", &campaign]));
    assert_eq!(here.len(), 8, "{here:?}");
    assert!(here.iter().all(|l| l.contains(" m |")), "{here:?}");
    assert_eq!(there, here);
    drop(cluster);
}

#[test]
fn the_ray_engine_refuses_what_it_cannot_fly_before_anything_runs() {
    let d = dir("refused");
    let f = scenario(&d, "refused", 1.0, 1);
    let flags: [&[&str]; 3] = [
        &["--set", "plant.mass=1.0,1.1", "--set", "transport.kind=zenoh", "--engine", "ray"],
        &["--set", "plant.mass=1.0,1.1", "--engine", "ray", "--jobs", "2"],
        &["--set", "plant.mass=1.0,1.1", "--address", "127.0.0.1:6379"],
    ];
    for args in flags {
        let out = d.join("out");
        let o = quadhil().arg("sweep").arg(&f).args(args).arg("--out").arg(&out).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", String::from_utf8_lossy(&o.stderr));
        assert!(!out.exists(), "{args:?}: nothing is written");
    }
    // Nobody at the address: a clear error at once, not Ray's minutes of retries.
    let out = d.join("nobody");
    let o = with_driver(
        quadhil().arg("sweep").arg(&f).args(["--set", "plant.mass=1.0,1.1", "--engine", "ray", "--address"]).arg(format!("127.0.0.1:{}", free_port())),
    )
    .arg("--out")
    .arg(&out)
    .timeout(Duration::from_secs(60))
    .output()
    .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("no Ray cluster at"), "{err}");
}
