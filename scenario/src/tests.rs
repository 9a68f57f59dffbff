use super::*;

const PAPER: &str = include_str!("../../scenarios/paper-helix.toml");

fn err(text: &str) -> ScenarioError {
    match Scenario::parse(text, "bad.toml") {
        Ok(_) => panic!("accepted:\n{text}"),
        Err(e) => e,
    }
}

#[test]
fn the_paper_scenario_parses_and_builds() {
    let s = Scenario::parse(PAPER, "paper-helix.toml").unwrap();
    let setup = Setup::from_scenario(s.clone()).unwrap();
    assert_eq!(setup.steps, 45_000);
    assert_eq!(setup.step_ns, 1_000_000);
    assert_eq!(setup.trajectory, quadhil_controller::trajectory::Trajectory::paper());
    // The resolved scenario reads back as the same scenario.
    assert_eq!(Scenario::parse(&s.to_toml(), "resolved").unwrap(), s);
}

#[test]
fn digest_covers_physics_but_not_transport() {
    let a = Scenario::parse(PAPER, "a").unwrap();
    let mut b = a.clone();
    b.transport.kind = TransportKind::Zenoh;
    b.output.dir = "elsewhere".into();
    assert_eq!(a.digest(), b.digest());
    b.learning.iterations = 11;
    assert_ne!(a.digest(), b.digest());
    let mut c = a.clone();
    c.plant.0.insert("mass".into(), ParamValue::Scalar(1.1));
    assert_ne!(a.digest(), c.digest());
}

#[test]
fn unknown_key_names_line_and_key() {
    let text = PAPER.replace("climb_rate = 0.1", "climb_rate = 0.1\nclimb = 2");
    let e = err(&text).to_string();
    assert!(e.starts_with("bad.toml:10:1: trajectory.climb: unknown field `climb`"), "{e}");
}

#[test]
fn wrong_type_and_missing_section() {
    let e = err(&PAPER.replace("duration = 45.0", "duration = \"long\"")).to_string();
    assert!(e.starts_with("bad.toml:15:12: timing.duration: invalid type"), "{e}");
    let without_timing = PAPER.replace("[timing]\nduration = 45.0\nstep = 0.001\n", "");
    let e = err(&without_timing).to_string();
    assert!(e.contains("timing"), "{e}");
}

#[test]
fn out_of_range_values_name_the_field_and_line() {
    let e = err(&PAPER.replace("iterations = 10", "iterations = 0"));
    assert!(e.to_string().starts_with("bad.toml:25: learning.iterations: 0 trials is outside its range [1, 1e5] trials"), "{e}");
    let e = err(&PAPER.replace("step = 0.001", "step = 0.0007")).to_string();
    assert!(e.contains("bad.toml:16: timing.step") && e.contains("does not divide"), "{e}");
    let e = err(&PAPER.replace("duration = 45.0", "duration = nan")).to_string();
    assert!(e.contains("timing.duration") && e.contains("finite"), "{e}");
    let e = err(&PAPER.replace("[controller]", "[plant]\nmass = -1.0\n\n[controller]")).to_string();
    assert!(e.contains("plant.mass") && e.contains("> 0"), "{e}");
    let e = err(&PAPER.replace("[controller]", "[plant]\nmas = 1.0\n\n[controller]")).to_string();
    assert!(e.contains("plant.mas") && e.contains("not a parameter"), "{e}");
    let e = err(&PAPER.replace("[controller]", "[plant]\ninertia = [1.0, 2.0]\n\n[controller]")).to_string();
    assert!(e.contains("plant.inertia") && e.contains("3 value"), "{e}");
    let e = err(&PAPER.replace("scheme = \"fuzzy-pid-ilc\"", "scheme = \"fuzzy-pid-ilc\"\nbase_rate = [2.5, 1, 1, 1, 0, 0]")).to_string();
    assert!(e.contains("controller.base_rate") && e.contains("eq 19"), "{e}");
}

#[test]
fn fuzzy_sets_are_configurable_and_checked() {
    let with = |sets: &str| PAPER.replace("scheme = \"fuzzy-pid-ilc\"", &format!("scheme = \"fuzzy-pid-ilc\"\nfuzzy_sets = {sets}"));
    let s = Scenario::parse(&with("{ input_scale = 2.0, output_peaks = [0.1, 0.4, 0.9] }"), "ok").unwrap();
    let setup = Setup::from_scenario(s.clone()).unwrap();
    assert_eq!(setup.learning.fuzzy_sets.output_peaks, [0.1, 0.4, 0.9]);
    let e = err(&with("{ input_scale = 1.0, output_peaks = [0.5, 0.4, 0.9] }")).to_string();
    assert!(e.contains("bad.toml:23: controller.fuzzy_sets: output_peaks must rise"), "{e}");
}
