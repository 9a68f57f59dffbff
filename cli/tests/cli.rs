//! What a user types and sees: every subcommand, every bad-input case, the files a run leaves.
// Test helpers: a failed unwrap here is a failed test.
#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::time::Duration;

mod common;
use common::{quadhil, root};

fn dir(name: &str) -> PathBuf {
    common::fresh_dir("cli", name)
}

const PAPER: &str = include_str!("../../scenarios/paper-helix.toml");

/// The paper scenario, short: 2 s trials, `n` iterations.
fn short(d: &Path, name: &str, n: u32, scheme: &str) -> PathBuf {
    let text = PAPER
        .replace("duration = 45.0", "duration = 2.0")
        .replace("iterations = 10", &format!("iterations = {n}"))
        .replace("scheme = \"fuzzy-pid-ilc\"", &format!("scheme = \"{scheme}\""))
        .replace("name = \"paper-helix\"", &format!("name = \"{name}\""));
    let p = d.join(format!("{name}.toml"));
    std::fs::write(&p, text).unwrap();
    p
}

fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn every_shipped_scenario_passes_check() {
    let mut files: Vec<PathBuf> = std::fs::read_dir(root().join("scenarios")).unwrap().map(|e| e.unwrap().path()).collect();
    files.sort();
    let names: Vec<String> = files.iter().map(|p| p.file_stem().unwrap().to_string_lossy().into_owned()).collect();
    for want in ["paper-helix", "paper-helix-pid", "no-wind", "hover", "figure-8", "gust", "saturation", "mismatch", "noisy-sensor"] {
        assert!(names.iter().any(|n| n == want), "scenarios/{want}.toml is missing");
    }
    let o = quadhil().arg("check").args(&files).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(String::from_utf8_lossy(&o.stdout).matches(": ok (").count(), files.len());
}

#[test]
fn bad_scenarios_get_one_clear_error_and_exit_2_and_nothing_is_written() {
    let d = dir("bad");
    let cases: [(&str, String, &str); 8] = [
        ("unknown-key", PAPER.replace("climb_rate = 0.1", "climb_rate = 0.1\nspin = 3"), ":10:1: trajectory.spin: unknown field `spin`"),
        ("wrong-type", PAPER.replace("step = 0.001", "step = \"fast\""), ":16:8: timing.step: invalid type"),
        ("missing-section", PAPER.replace("[learning]\niterations = 10\nepsilon = 1e-5\n", ""), "missing field `learning`"),
        ("non-finite", PAPER.replace("duration = 45.0", "duration = inf"), "timing.duration: inf is not a finite number"),
        (
            "out-of-range",
            PAPER.replace("[controller]", "[plant]\nmax_rotor_speed = -5.0\n\n[controller]"),
            "plant.max_rotor_speed: max_rotor_speed must be finite and > 0",
        ),
        ("zero-iterations", PAPER.replace("iterations = 10", "iterations = 0"), ":25: learning.iterations: 0 trials is outside its range [1, 1e5] trials"),
        ("step-not-dividing", PAPER.replace("duration = 45.0", "duration = 45.0005"), "timing.step: 0.001 s does not divide timing.duration = 45.0005 s"),
        ("bad-kind", PAPER.replace("kind = \"paper-wind\"", "kind = \"hurricane\""), ":19:"),
    ];
    for (name, text, expected) in cases {
        let f = d.join(format!("{name}.toml"));
        std::fs::write(&f, text).unwrap();
        let o = quadhil().args(["check"]).arg(&f).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "{name}: {}", stderr(&o));
        let e = stderr(&o);
        assert!(e.contains(&f.display().to_string()) && e.contains(expected), "{name}: {e}");
        assert_eq!(e.lines().count(), 1, "{name}: one error line, got {e}");
        // run refuses the same file before writing anything.
        let out = d.join(format!("run-{name}"));
        let o = quadhil().args(["run", "--quiet"]).arg(&f).arg("--out").arg(&out).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "{name}");
        assert!(!out.exists(), "{name}: run wrote {}", out.display());
    }
    let o = quadhil().args(["check", "no/such/file.toml"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("no/such/file.toml"));
}

fn png(p: &Path) -> bool {
    std::fs::read(p).is_ok_and(|b| b.starts_with(b"\x89PNG\r\n\x1a\n") && b.len() > 10_000)
}

#[test]
fn run_writes_a_complete_run_directory_and_plot_regenerates_it() {
    let d = dir("run");
    let f = short(&d, "short", 3, "fuzzy-pid-ilc");
    let out = d.join("run");
    let o = quadhil().args(["run", "--quiet"]).arg(&f).arg("--out").arg(&out).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("3 iterations over direct"));
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["iterations"].as_array().unwrap().len(), 3);
    assert_eq!(summary["transport"], "direct");
    assert_eq!(summary["scheme"], "fuzzy-pid-ilc");
    assert!(summary["iterations"][0]["max_at"]["x"].as_f64().unwrap() > 0.0, "max_at is kept");
    assert_eq!(summary["trace_digest"].as_str().unwrap().len(), 64);
    let errs: Vec<f64> = summary["iterations"].as_array().unwrap().iter().map(|i| i["max_position_error"].as_f64().unwrap()).collect();
    assert!(errs[2] < errs[0] / 10.0, "learning shows in the summary: {errs:?}");
    assert!(summary["wall_time_s"].as_f64().unwrap() > 0.0);
    let iterations = std::fs::read_to_string(out.join("iterations.csv")).unwrap();
    assert_eq!(iterations.lines().count(), 4);
    for k in 0..3 {
        let t = std::fs::read_to_string(out.join(format!("traces/iteration-{k:03}.csv"))).unwrap();
        assert_eq!(t.lines().count(), 202, "2000 steps at decimation 10, the final sample and the header");
        // The final sample (after the last step, which the metrics judge) is there, and no command follows it.
        let last: Vec<&str> = t.lines().last().unwrap().split(',').collect();
        assert_eq!(last[0].parse::<f64>().unwrap(), 2.0, "the trace ends at the trial's end");
        assert_eq!(&last[last.len() - 4..], ["NaN"; 4]);
    }
    assert!(std::fs::read_to_string(out.join("scenario.toml")).unwrap().contains("name = \"short\""));
    for plot in ["path_3d", "max_error", "errors_last"] {
        assert!(png(&out.join(format!("plots/{plot}.png"))), "{plot}.png");
        let svg = std::fs::read_to_string(out.join(format!("plots/{plot}.svg"))).unwrap();
        assert!(svg.contains("<svg") && svg.contains("</svg>"), "{plot}.svg");
    }
    // The axes say what they show.
    let svg = std::fs::read_to_string(out.join("plots/errors_last.svg")).unwrap();
    assert!(svg.contains("time [s]") && svg.contains("error [m]") && svg.contains("e_x"));

    std::fs::remove_dir_all(out.join("plots")).unwrap();
    let o = quadhil().arg("plot").arg(&out).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(png(&out.join("plots/max_error.png")));
    let o = quadhil().arg("plot").arg(d.join("nothing-here")).output().unwrap();
    assert!(!o.status.success());
    assert!(stderr(&o).contains("iterations.csv"));
}

#[test]
fn json_mode_prints_one_object_per_line() {
    let d = dir("json");
    let f = short(&d, "json", 2, "pid-ilc");
    let o = quadhil().args(["run", "--json"]).arg(&f).arg("--out").arg(d.join("run")).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&o.stdout).lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 3);
    assert_eq!(lines[0]["event"], "iteration");
    assert_eq!(lines[2]["event"], "done");
}

#[test]
fn flags_override_the_file_and_the_transports_agree() {
    let d = dir("override");
    let f = short(&d, "ov", 5, "fuzzy-pid-ilc");
    let a = d.join("a");
    let o = quadhil().args(["run", "--quiet", "--iterations", "2"]).arg(&f).arg("--out").arg(&a).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let sa: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(a.join("summary.json")).unwrap()).unwrap();
    assert_eq!(sa["iterations"].as_array().unwrap().len(), 2);
    // The same run with the plant FMU and the controller in two processes over iceoryx2.
    let b = d.join("b");
    let o = quadhil()
        .args(["run", "--quiet", "--iterations", "2", "--transport", "iceoryx2", "--session", &format!("cli-{}", std::process::id())])
        .arg(&f)
        .arg("--out")
        .arg(&b)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let sb: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(b.join("summary.json")).unwrap()).unwrap();
    assert_eq!(sb["transport"], "iceoryx2");
    assert_eq!(sa["trace_digest"], sb["trace_digest"], "bit-identical across transports");
    assert_eq!(sa["iterations"], sb["iterations"]);
    assert!(png(&b.join("plots/path_3d.png")));
    // And with the FMU in a second thread of this process.
    let c = d.join("c");
    let o = quadhil().args(["run", "--quiet", "--iterations", "2", "--transport", "in-process"]).arg(&f).arg("--out").arg(&c).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let sc: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(c.join("summary.json")).unwrap()).unwrap();
    assert_eq!(sc["transport"], "in-process");
    assert_eq!(sa["trace_digest"], sc["trace_digest"], "bit-identical with the FMU in process");
    assert_eq!(sa["iterations"], sc["iterations"]);
    for other in [&b, &c] {
        assert_eq!(
            std::fs::read_to_string(other.join("traces/iteration-001.csv")).unwrap(),
            std::fs::read_to_string(a.join("traces/iteration-001.csv")).unwrap()
        );
    }
    // Without trace files and plots: the same digest and metrics, and neither written. Also on
    // one core (taskset), where a run hashes its samples itself (no writer thread), and told to
    // keep to one core (as a Ray task is).
    let bin = assert_cmd::cargo::cargo_bin("quadhil");
    let variants: [(&str, &[&str], &[&str]); 4] = [
        ("direct", &[], &["--transport", "direct"]),
        ("in-process", &[], &["--transport", "in-process"]),
        ("on-one-core", &["taskset", "-c", "0"], &[]),
        ("one-core-flag", &[], &["--one-core"]),
    ];
    for (name, wrapper, flags) in variants {
        let n = d.join(format!("bare-{name}"));
        let mut c = match wrapper.split_first() {
            Some((w, rest)) => {
                let mut c = std::process::Command::new(w);
                c.args(rest).arg(&bin);
                c
            }
            None => std::process::Command::new(&bin),
        };
        let o = c.args(["run", "--quiet", "--iterations", "2", "--no-traces", "--no-plots"]).args(flags).arg(&f).arg("--out").arg(&n).output().unwrap();
        assert!(o.status.success(), "{name}: {}", stderr(&o));
        let sn: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(n.join("summary.json")).unwrap()).unwrap();
        assert_eq!((&sa["trace_digest"], &sa["iterations"]), (&sn["trace_digest"], &sn["iterations"]), "{name}");
        let traces = std::fs::read_dir(n.join("traces")).map(|d| d.count()).unwrap_or(0);
        assert_eq!(traces, 0, "{name}: no trace files");
        assert!(!n.join("trace.csv").exists() && !n.join("plots/path_3d.png").exists(), "{name}");
    }
}

#[test]
fn compare_overlays_two_runs() {
    let d = dir("compare");
    let fuzzy = d.join("fuzzy");
    let pid = d.join("pid");
    for (scheme, out) in [("fuzzy-pid-ilc", &fuzzy), ("pid-ilc", &pid)] {
        let f = short(&d, scheme, 3, scheme);
        let o = quadhil().args(["run", "--quiet"]).arg(&f).arg("--out").arg(out).output().unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
    }
    let o = quadhil().arg("compare").arg(&fuzzy).arg(&pid).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(png(&fuzzy.join("compare/compare_max_error.png")));
    let svg = std::fs::read_to_string(fuzzy.join("compare/compare_errors_last.svg")).unwrap();
    assert!(svg.contains("fuzzy") && svg.contains("pid"));
}

#[test]
fn list_build_fmu_and_help() {
    let o = quadhil().arg("list").output().unwrap();
    assert!(o.status.success());
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("paper-helix.toml") && out.contains("Helix"), "{out}");
    let d = dir("fmu");
    let fmu = d.join("q.fmu");
    let o = quadhil().arg("build-fmu").arg("--out").arg(&fmu).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(std::fs::read(&fmu).unwrap().starts_with(b"PK"));
    // FMI 2.0 from the same library: its platform folder (zip entry names are stored as is).
    let fmu2 = d.join("q2.fmu");
    let o = quadhil().args(["build-fmu", "--fmi-version", "2", "--out"]).arg(&fmu2).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let bytes = std::fs::read(&fmu2).unwrap();
    assert!(bytes.windows(29).any(|w| w == b"binaries/linux64/quadrotor.so"));
    let o = quadhil().args(["build-fmu", "--fmi-version", "4", "--out"]).arg(d.join("q4.fmu")).output().unwrap();
    assert!(!o.status.success() && stderr(&o).contains("use 2 or 3"), "{}", stderr(&o));
    for sub in ["run", "check", "list", "plot", "compare", "build-fmu"] {
        let o = quadhil().args([sub, "--help"]).output().unwrap();
        assert!(o.status.success(), "{sub} --help");
        assert!(String::from_utf8_lossy(&o.stdout).contains("Usage"), "{sub}");
    }
}

#[test]
fn ctrl_c_stops_cleanly_and_keeps_what_was_written() {
    let d = dir("ctrlc");
    let f = d.join("long.toml");
    std::fs::write(&f, PAPER.replace("iterations = 10", "iterations = 50").replace("epsilon = 1e-5", "epsilon = 1e-12")).unwrap();
    let out = d.join("run");
    let bin = assert_cmd::cargo::cargo_bin("quadhil");
    let child = std::process::Command::new(bin)
        .args(["run", "--quiet"])
        .arg(&f)
        .arg("--out")
        .arg(&out)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Wait for the first iteration to land, then interrupt.
    let start = std::time::Instant::now();
    while std::fs::read_to_string(out.join("iterations.csv")).map_or(0, |t| t.lines().count()) < 2 {
        assert!(start.elapsed() < Duration::from_secs(60), "no iteration finished");
        std::thread::sleep(Duration::from_millis(50));
    }
    let status = std::process::Command::new("kill").args(["-INT", &child.id().to_string()]).status().unwrap();
    assert!(status.success());
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(130), "{}", stderr(&o));
    assert!(stderr(&o).contains("interrupted (SIGINT); what was done is in"), "{}", stderr(&o));
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["verdict"], "interrupted");
    assert!(!summary["iterations"].as_array().unwrap().is_empty());
}

#[test]
fn every_shipped_scenario_runs() {
    let d = dir("all");
    let mut files: Vec<PathBuf> = std::fs::read_dir(root().join("scenarios")).unwrap().map(|e| e.unwrap().path()).collect();
    files.sort();
    for f in files {
        let name = f.file_stem().unwrap().to_string_lossy().into_owned();
        let out = d.join(&name);
        let o = quadhil().args(["run", "--quiet", "--iterations", "2"]).arg(&f).arg("--out").arg(&out).output().unwrap();
        assert!(o.status.success(), "{name}: {}", stderr(&o));
        let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
        let first = summary["iterations"][0]["max_position_error"].as_f64().unwrap();
        assert!(first.is_finite(), "{name}");
        assert!(png(&out.join("plots/path_3d.png")), "{name}");
    }
}

/// The two issue-11 scenarios as shipped: a wrong model is learned to epsilon; through 1 mm of
/// sensor noise the true error still falls far below backstepping's, and the trace shows the
/// measurement apart from the truth.
#[test]
fn the_mismatch_and_noisy_sensor_scenarios_do_what_they_say() {
    let d = dir("issue11");
    let out = d.join("mismatch");
    let o = quadhil().args(["run", "--quiet"]).arg(root().join("scenarios/mismatch.toml")).arg("--out").arg(&out).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["verdict"], "converged", "{summary}");
    let errors: Vec<f64> = summary["iterations"].as_array().unwrap().iter().map(|i| i["max_position_error"].as_f64().unwrap()).collect();
    assert!(errors[0] > 0.3, "backstepping with the wrong mass misses by decimetres: {errors:?}");

    let out = d.join("noisy");
    let o = quadhil().args(["run", "--quiet", "--iterations", "5"]).arg(root().join("scenarios/noisy-sensor.toml")).arg("--out").arg(&out).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let errors: Vec<f64> = summary["iterations"].as_array().unwrap().iter().map(|i| i["max_position_error"].as_f64().unwrap()).collect();
    assert!(errors[4] < errors[0] / 50.0, "{errors:?}");
    let trace = std::fs::read_to_string(out.join("traces/iteration-004.csv")).unwrap();
    let header: Vec<&str> = trace.lines().next().unwrap().split(',').collect();
    let (x, xm) = (header.iter().position(|c| *c == "x").unwrap(), header.iter().position(|c| *c == "x_m").unwrap());
    let apart = trace.lines().skip(2).filter(|l| {
        let v: Vec<f64> = l.split(',').map(|c| c.parse().unwrap_or(f64::NAN)).collect();
        (v[x] - v[xm]).abs() > 1e-5
    });
    assert!(apart.count() > 1000, "the measurement differs from the truth by the noise");
}

#[test]
fn a_sweep_runs_every_point_and_tables_them_and_several_files_run_together() {
    let d = dir("sweep");
    let f = short(&d, "sw", 2, "pid-ilc");
    let out = d.join("sweep");
    let o = quadhil().args(["sweep"]).arg(&f).args(["--set", "plant.mass=0.9,1.0", "--set", "learning.iterations=1,2", "--out"]).arg(&out).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let table = std::fs::read_to_string(out.join("sweep.csv")).unwrap();
    let rows: Vec<&str> = table.lines().collect();
    assert_eq!(rows[0], "plant.mass,learning.iterations,verdict,iterations,final_max_position_error,iterations_to_1mm,wall_time_s,trace_digest,dir");
    assert_eq!(rows.len(), 5, "{table}");
    assert!(rows[1].starts_with("0.9,1,") && rows[4].starts_with("1.0,2,"), "{table}");
    // Each point is a complete run of its own, with what was swept in its scenario.toml.
    let kept = std::fs::read_to_string(out.join("001-plant.mass=0.9_learning.iterations=2/scenario.toml")).unwrap();
    assert!(kept.contains("mass = 0.9") && kept.contains("iterations = 2"), "{kept}");
    let digests: std::collections::HashSet<&str> = rows[1..].iter().map(|r| r.split(',').nth(7).unwrap()).collect();
    assert_eq!(digests.len(), 4, "different points fly differently: {table}");
    assert!(png(&out.join("plots/sweep.png")));
    // The nominal point equals a plain run of the same scenario.
    let alone = d.join("alone");
    let patched = d.join("patched.toml");
    std::fs::write(&patched, std::fs::read_to_string(out.join("003-plant.mass=1.0_learning.iterations=2/scenario.toml")).unwrap()).unwrap();
    let o = quadhil().args(["run", "--quiet"]).arg(&patched).arg("--out").arg(&alone).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(alone.join("summary.json")).unwrap()).unwrap();
    assert_eq!(rows[4].split(',').nth(7), s["trace_digest"].as_str());
    // Bad sweeps fail before anything runs, naming what is wrong.
    for (args, expected) in [
        (vec!["--set", "plant.mass=0.9,-1"], "mass = -1"),
        (vec!["--set", "plant.mass"], "expected KEY=V1,V2"),
        (vec!["--set", "plant.nonsense=1"], "nonsense"),
    ] {
        let bad = d.join("bad");
        let o = quadhil().arg("sweep").arg(&f).args(&args).arg("--out").arg(&bad).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(stderr(&o).contains(expected), "{args:?}: {}", stderr(&o));
        assert!(!bad.join("sweep.csv").exists());
    }
    // Several files: one run each, at once, and the same table.
    let g = short(&d, "other", 2, "fuzzy-pid-ilc");
    let both = d.join("both");
    let o = quadhil().args(["run", "--quiet"]).arg(&f).arg(&g).arg("--out").arg(&both).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let table = std::fs::read_to_string(both.join("sweep.csv")).unwrap();
    assert_eq!(table.lines().count(), 3, "{table}");
    assert!(both.join("000-sw/summary.json").is_file() && both.join("001-other/summary.json").is_file());
}

#[test]
fn the_readme_exit_code_table_is_the_one_every_program_uses() {
    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    let start = readme.find("| code | meaning |").unwrap();
    let rows: Vec<(u8, String)> = readme[start..]
        .lines()
        .skip(2)
        .take_while(|l| l.starts_with('|'))
        .map(|l| {
            let (code, meaning) = l.trim_matches('|').split_once('|').unwrap();
            (code.trim().parse().unwrap(), meaning.trim().to_string())
        })
        .collect();
    let table: Vec<(u8, String)> = quadhil_sim::Exit::TABLE.iter().map(|(c, m)| (*c, m.to_string())).collect();
    assert_eq!(rows, table, "README.md's exit codes are not quadhil_sim::Exit::TABLE");
}

#[test]
fn docs_scenarios_md_is_the_field_table_check_prints() {
    let o = quadhil().args(["check", "--fields"]).output().unwrap();
    assert!(o.status.success());
    let doc = std::fs::read_to_string(root().join("docs/SCENARIOS.md")).unwrap();
    assert_eq!(String::from_utf8_lossy(&o.stdout), doc, "docs/SCENARIOS.md is stale: quadhil check --fields > docs/SCENARIOS.md");
    assert!(doc.contains("| `timing.step` |") && doc.contains("| `mass` |"), "the table and the FMU's parameters");
}

/// README's secure-deployment recipe runs only what exists: every `./target/release/quadhil`
/// line of it names a subcommand and flags that `quadhil SUB --help` lists, and the router's
/// line is the bundle's own start script (which lab-certs writes, tested in fleet.rs).
#[test]
fn the_readme_lab_recipe_uses_only_flags_that_exist() {
    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    let start = readme.find("### Secure deployments").unwrap();
    let block = readme[start..].split("```sh").nth(1).unwrap().split("```").next().unwrap();
    let commands: Vec<&str> = block.lines().filter_map(|l| l.trim().strip_prefix("./target/release/quadhil ")).collect();
    assert!(commands.len() >= 5, "the recipe lost its commands:\n{block}");
    for c in &commands {
        let words: Vec<&str> = c.split_whitespace().collect();
        let help = quadhil().args([words[0], "--help"]).output().unwrap();
        assert!(help.status.success(), "README recipe: no subcommand {:?}", words[0]);
        let help = String::from_utf8_lossy(&help.stdout).into_owned();
        for flag in words.iter().filter(|w| w.starts_with("--")) {
            assert!(help.contains(&format!("{flag} ")) || help.contains(&format!("{flag}\n")), "README recipe: `quadhil {}` has no {flag}", words[0]);
        }
    }
    for sub in ["lab-certs", "plant-node", "controller-node", "watch", "run"] {
        assert!(commands.iter().any(|c| c.starts_with(sub)), "the recipe does not show {sub}");
    }
    assert!(block.lines().any(|l| l.trim() == "router/start") && block.contains("cargo install zenohd --version 1.10.2 --locked"));
    // scripts/test installs that very zenohd.
    assert!(std::fs::read_to_string(root().join("scripts/test")).unwrap().contains("cargo install zenohd --version 1.10.2 --locked"));
}

/// `quadhil SUB --help`, and the flags it lists with their `[default: X]` where it shows one.
fn flags_of(sub: &str) -> std::collections::BTreeMap<String, Option<String>> {
    let o = quadhil().args([sub, "--help"]).output().unwrap();
    assert!(o.status.success(), "quadhil {sub} --help");
    let help = String::from_utf8_lossy(&o.stdout).into_owned();
    let mut flags = std::collections::BTreeMap::new();
    let mut last: Option<String> = None;
    for line in help.lines() {
        let t = line.trim_start();
        if let Some(rest) = t.strip_prefix("--").or_else(|| t.split_once(", --").map(|(_, r)| r)) {
            let name = format!("--{}", rest.split([' ', '\t', '=']).next().unwrap());
            flags.insert(name.clone(), None);
            last = Some(name);
        }
        if let (Some(name), Some(d)) = (&last, t.strip_prefix("[default: ")) {
            flags.insert(name.clone(), Some(d.trim_end_matches(']').to_string()));
        }
    }
    flags
}

/// PROTOCOL.md's table of defaults and flags says what each command takes and what its default
/// is: every flag it names exists on that command, every default it states is the command's
/// (`[default: X]` in --help) or the scenario's (the code's defaults), and every flag the page
/// names anywhere exists on the plant node, the controller node or `quadhil run`.
#[test]
fn protocol_md_flags_and_defaults_are_the_commands() {
    let doc = std::fs::read_to_string(root().join("docs/PROTOCOL.md")).unwrap();
    let start = doc.find("## Defaults and flags").unwrap();
    let table: Vec<Vec<String>> = doc[start..]
        .lines()
        .skip_while(|l| !l.starts_with('|'))
        .take_while(|l| l.starts_with('|'))
        .skip(2)
        .map(|l| l.trim_matches('|').split('|').map(|c| c.trim().to_string()).collect())
        .collect();
    assert!(table.len() >= 14, "the table lost rows: {table:?}");
    let commands = [flags_of("plant-node"), flags_of("controller-node"), flags_of("run")];
    let flag_in = |cell: &str| cell.split('`').nth(1).filter(|f| f.starts_with("--")).map(str::to_string);
    let mut row_of = std::collections::BTreeMap::new();
    for row in &table {
        assert_eq!(row.len(), 5, "{row:?}");
        row_of.insert(row[0].clone(), row[4].clone());
        for (cell, (flags, name)) in row[1..4].iter().zip(commands.iter().zip(["plant node", "controller node", "quadhil run"])) {
            let Some(flag) = flag_in(cell) else {
                assert!(cell.is_empty(), "{row:?}: a cell is a flag or empty");
                continue;
            };
            assert!(flags.contains_key(&flag), "PROTOCOL.md: the {name} has no {flag} ({row:?})");
            if let Some(Some(default)) = flags.get(&flag) {
                assert!(row[4].contains(&format!("`{default}`")), "PROTOCOL.md says {flag} defaults to {:?}; `quadhil` --help says {default}", row[4]);
            }
        }
    }
    // Defaults that live in the scenario code, not in --help.
    let zenoh = quadhil_scenario::ZenohSpec::default();
    let expect = [
        ("peer endpoint (the plant listens)", zenoh.endpoint),
        ("router endpoint (client mode)", zenoh.router),
        ("timeout per message [ms]", quadhil_scenario::TransportSpec::default().timeout_ms.to_string()),
        ("session", quadhil_bridge::args::DEFAULT_SESSION.to_string()),
    ];
    for (row, value) in expect {
        let cell = row_of.get(row).unwrap_or_else(|| panic!("PROTOCOL.md's table has no row {row:?}"));
        assert!(cell.starts_with(&format!("`{value}`")), "PROTOCOL.md: {row} defaults to {cell:?}; the code says {value}");
    }
    // Every flag the page names is one of the three commands'.
    for flag in doc.split('`').filter(|w| w.starts_with("--")).map(|w| w.split([' ', '=']).next().unwrap()) {
        assert!(flag == "--help" || commands.iter().any(|c| c.contains_key(flag)), "PROTOCOL.md names {flag}, which no node and not `quadhil run` takes");
    }
}

/// An external controller's run (here our own controller node, started by hand as another
/// team's would be): summary.json says who flew and leaves out what the plant cannot know (the
/// law, the attitude errors) instead of naming the scenario's scheme and reporting 0.0.
#[test]
fn an_external_runs_summary_leaves_out_what_the_plant_cannot_know() {
    let d = dir("external-summary");
    let f = short(&d, "external-summary", 2, "fuzzy-pid-ilc");
    let out = d.join("run");
    let session = format!("ext-summary-{}", std::process::id());
    let (fs, outs) = (f.display().to_string(), out.display().to_string());
    let plant = std::process::Command::new(assert_cmd::cargo::cargo_bin("quadhil"))
        .args(["run", "--quiet", "--no-plots", "--transport", "iceoryx2", "--controller", "external", "--session", &session, &fs, "--out", &outs])
        .current_dir(root())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let controller = quadhil().args(["controller-node", "--scenario", &fs, "--transport", "iceoryx2", "--session", &session]).output().unwrap();
    let plant = plant.wait_with_output().unwrap();
    assert!(controller.status.success() && plant.status.success(), "{}\n{}", stderr(&controller), stderr(&plant));
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["controller"], "external");
    assert!(summary.get("scheme").is_none(), "{summary}");
    let first = &summary["iterations"][0];
    for which in ["max_abs", "max_at", "rms"] {
        let e = &first[which];
        assert!(e["x"].as_f64().unwrap() > 0.0 && e["psi"].is_number(), "{which}: {e}");
        assert!(e.get("theta").is_none() && e.get("phi").is_none(), "{which}: {e}");
    }
}

/// Issue 24: Monte Carlo as a sweep. Seeded samples times a grid of schemes: the same draws for
/// each scheme, the same campaign on another run with the same seed, statistics per scheme in
/// sweep.json and a plot; bad campaigns are refused before anything runs.
#[test]
fn a_monte_carlo_sweep_is_reproducible_and_gives_statistics_per_scheme() {
    let d = dir("monte-carlo");
    let f = short(&d, "mc", 2, "pid-ilc");
    let campaign = |out: &Path, seed: &str| {
        let o = quadhil()
            .arg("sweep")
            .arg(&f)
            .args([
                "--set",
                "controller.scheme=pid-ilc,fuzzy-pid-ilc",
                "--sample",
                "plant.mass=uniform(0.9,1.1)",
                "--sample",
                "sensor.position_noise=loguniform(1e-6,1e-4)",
            ])
            .args(["--set", "sensor.seed=1..2", "--samples", "3", "--seed", seed, "--no-traces", "--no-plots", "--out"])
            .arg(out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
        let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("sweep.json")).unwrap()).unwrap();
        json
    };
    let (a, b, other) = (campaign(&d.join("a"), "5"), campaign(&d.join("b"), "5"), campaign(&d.join("c"), "6"));
    let points = |j: &serde_json::Value| j["points"].as_array().unwrap().clone();
    assert_eq!(points(&a).len(), 12, "2 schemes x 2 seeds x 3 samples");
    let digests = |j: &serde_json::Value| points(j).iter().map(|p| p["trace_digest"].as_str().unwrap_or("").to_string()).collect::<Vec<_>>();
    assert_eq!(digests(&a), digests(&b), "one seed, one campaign");
    assert_ne!(digests(&a), digests(&other));
    // Every scheme flies the same draws.
    let values = |p: &serde_json::Value| p["values"].as_array().unwrap()[1..].to_vec();
    let (pa, pb) = (points(&a), points(&a));
    assert_eq!(values(&pa[0]), values(&pb[6]));
    let stats = a["statistics"].as_array().unwrap();
    assert_eq!(stats.len(), 2);
    for s in stats {
        assert_eq!((s["runs"].as_u64(), s["unfinished"].as_u64(), s["diverged"].as_u64()), (Some(6), Some(0), Some(0)), "{s}");
        let [lo, hi] = [0, 1].map(|i| s["divergence_rate_95"][i].as_f64().unwrap());
        assert!(lo == 0.0 && hi > 0.3 && hi < 0.5, "Wilson's 0 of 6: [0, 0.39]: {s}");
        let q: Vec<f64> = s["final_max_position_error"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
        assert!(q.len() == 5 && q.windows(2).all(|w| w[0] <= w[1]) && q[0] > 0.0, "{s}");
    }
    assert!(png(&d.join("a/plots/campaign.png")));
    for (args, expected) in [
        (vec!["--sample", "plant.mass=uniform(0.5,50)", "--samples", "3"], "plant.mass"),
        (vec!["--sample", "plant.nonsense=uniform(0,1)", "--samples", "3"], "nonsense"),
        (vec!["--sample", "plant.mass=uniform(0.9,1.1)", "--samples", "10000000"], "10000000"),
        (vec!["--set", "sensor.seed=1..10000000"], "longer than"),
        (vec!["--set", "sensor.seed=1..600", "--sample", "plant.mass=uniform(0.9,1.1)", "--samples", "2"], "more than 1000 runs"),
    ] {
        let bad = d.join("bad");
        let o = quadhil().arg("sweep").arg(&f).args(&args).arg("--out").arg(&bad).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(stderr(&o).contains(expected), "{args:?}: {}", stderr(&o));
        assert!(!bad.exists(), "{args:?}: nothing written");
    }
}

/// `--controller ros2` flies one trial of a direct scenario: anything else is refused with
/// exit 2 before a run directory is made (the flights themselves are clients/ros2/tests').
#[test]
fn a_ros2_controller_run_refuses_what_a_ros2_node_cannot_fly() {
    let d = dir("ros2-refusals");
    let five = short(&d, "five", 5, "fuzzy-pid-ilc");
    let one = short(&d, "one", 1, "fuzzy-pid-ilc");
    let cases: [(&str, Vec<&str>, &Path, &str); 4] = [
        ("trials", vec![], &five, "learning.iterations = 5: a ROS 2 controller flies one trial"),
        ("transport", vec!["--transport", "zenoh"], &one, "--controller ros2 flies the model in quadhil's process"),
        ("fleet", vec!["--vehicles", "2"], &one, "--controller ros2 flies one vehicle"),
        ("pacing", vec!["--real-time", "5000"], &one, "--real-time 5000"),
    ];
    for (name, flags, file, expected) in cases {
        let out = d.join(format!("run-{name}"));
        let o = quadhil().args(["run", "--quiet", "--controller", "ros2"]).args(&flags).arg(file).arg("--out").arg(&out).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "{name}: {}", stderr(&o));
        assert!(stderr(&o).contains(expected), "{name}: {}", stderr(&o));
        assert!(!out.exists(), "{name}: run wrote {}", out.display());
    }
    let o = quadhil().args(["run", "--quiet", "--controller", "ros2"]).arg(&one).arg(&one).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--controller external or ros2"), "{}", stderr(&o));
}

/// Issue 23, item 4: the robust norm-optimal ILC of scenarios/mismatch-noilc.toml gets below
/// 0.1 mm within 10 iterations under the shipped mismatch, and it is the terminal weight that
/// does it (the same scenario without it is still above 0.2 mm at iteration 9).
#[test]
fn the_robust_norm_optimal_ilc_is_below_a_tenth_of_a_millimetre_under_the_shipped_mismatch() {
    let d = dir("noilc-mismatch");
    let out = d.join("sweep");
    let o = quadhil()
        .args(["sweep", "scenarios/mismatch-noilc.toml", "--set", "controller.norm_optimal_terminal_weight=1,1000", "--no-traces", "--no-plots", "--out"])
        .arg(&out)
        .current_dir(root())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let worst = |point: &str| -> Vec<f64> {
        let dir = std::fs::read_dir(&out).unwrap().map(|e| e.unwrap().path()).find(|p| p.to_string_lossy().ends_with(point)).unwrap();
        let text = std::fs::read_to_string(dir.join("iterations.csv")).unwrap();
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next().unwrap().split(',').collect();
        let at = |name: &str| header.iter().position(|h| *h == name).unwrap();
        let xyz = [at("max_x"), at("max_y"), at("max_z")];
        lines.map(|l| l.split(',').collect::<Vec<_>>()).map(|v| xyz.iter().map(|&i| v[i].parse::<f64>().unwrap()).fold(0.0, f64::max)).collect()
    };
    let robust = worst("terminal_weight=1000");
    let plain = worst("terminal_weight=1");
    assert_eq!((robust.len(), plain.len()), (10, 10));
    let first = robust.iter().position(|&e| e < 1e-4).unwrap_or(usize::MAX);
    assert!(first <= 9, "never below 0.1 mm in 10 iterations: {robust:?}");
    // And it stays there, still falling.
    assert!(robust[first..].windows(2).all(|w| w[1] < 1e-4 && w[1] <= w[0] * 1.05), "{robust:?}");
    assert!(plain[9] > 2e-4, "without the terminal weight: {plain:?}");
}

/// The terminal weight's fields are checked as every field is: in range, shorter than a trial,
/// and only where the norm-optimal scheme reads them.
#[test]
fn the_terminal_weight_fields_are_checked() {
    let d = dir("noilc-fields");
    let shipped = std::fs::read_to_string(root().join("scenarios/mismatch-noilc.toml")).unwrap();
    let cases = [
        (
            "other-scheme",
            shipped.replace("scheme = \"norm-optimal-ilc\"\nnorm_optimal_weight = 1e-5\n", "scheme = \"pid-ilc\"\n"),
            "controller.norm_optimal_terminal_weight: has no effect with scheme = \"pid-ilc\"",
        ),
        (
            "too-long",
            shipped.replace("norm_optimal_terminal_steps = 20", "norm_optimal_terminal_steps = 45000"),
            "controller.norm_optimal_terminal_steps: 45000 steps is as long as the trial",
        ),
        (
            "too-light",
            shipped.replace("norm_optimal_terminal_weight = 1000.0", "norm_optimal_terminal_weight = 0.5"),
            "controller.norm_optimal_terminal_weight: 0.5 is outside its range [1, 1e6]",
        ),
    ];
    for (name, text, expected) in cases {
        let f = d.join(format!("{name}.toml"));
        std::fs::write(&f, text).unwrap();
        let o = quadhil().args(["check"]).arg(&f).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "{name}: {}", stderr(&o));
        assert!(stderr(&o).contains(expected), "{name}: {}", stderr(&o));
    }
}
