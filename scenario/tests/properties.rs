//! The scenario loader meets arbitrary TOML values in every place of a scenario, and arbitrary
//! text, with an error naming the file, never a panic.
// Test helpers: a failed unwrap here is a failed test.
#![allow(clippy::unwrap_used)]

use proptest::prelude::*;
use quadhil_scenario::{Overrides, Setup};

const PAPER: &str = include_str!("../../scenarios/paper-helix.toml");

/// A TOML value of any shape: numbers at the edges, strings, booleans, arrays, tables.
fn value() -> impl Strategy<Value = String> {
    prop_oneof![
        any::<f64>().prop_map(|v| if v.is_nan() {
            "nan".to_string()
        } else if v.is_infinite() {
            if v > 0.0 {
                "inf".into()
            } else {
                "-inf".into()
            }
        } else {
            format!("{v:?}")
        }),
        prop_oneof![Just(0.0f64), Just(-0.0), Just(1e-300), Just(1e300), Just(1e-15), Just(4.5e15), Just(-1.0)].prop_map(|v| format!("{v:?}")),
        any::<i64>().prop_map(|v| v.to_string()),
        "[a-z\\-]{0,12}".prop_map(|s| format!("{s:?}")),
        any::<bool>().prop_map(|b| b.to_string()),
        proptest::collection::vec(any::<f64>().prop_map(|v| if v.is_finite() { format!("{v:?}") } else { "0.5".into() }), 0..8)
            .prop_map(|v| format!("[{}]", v.join(", "))),
        Just("{ input_scale = 0.0, output_peaks = [1.0, 0.5, 0.0] }".to_string()),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1500))]

    #[test]
    fn any_value_anywhere_is_an_error_or_a_valid_setup(line in 0usize..40, v in value()) {
        let lines: Vec<&str> = PAPER.lines().collect();
        let line = line % lines.len();
        let text: Vec<String> = lines
            .iter()
            .enumerate()
            .map(|(i, l)| match l.split_once(" = ") {
                Some((k, _)) if i == line => format!("{k} = {v}"),
                _ => l.to_string(),
            })
            .collect();
        match Setup::parse(&text.join("\n"), "fuzz.toml", &Overrides::default()) {
            Ok(setup) => {
                prop_assert!(setup.steps >= 1 && setup.steps <= 10_000_000);
                prop_assert!(setup.step_ns >= 1);
            }
            Err(e) => prop_assert!(e.to_string().starts_with("fuzz.toml"), "{e}"),
        }
    }

    #[test]
    fn extra_plant_and_controller_keys_never_panic(key in "[a-z_]{1,24}", v in value(), section in prop_oneof![Just("plant"), Just("controller"), Just("disturbance"), Just("transport")]) {
        let text = PAPER.replace("[output]", &format!("[{section}.extra]\n{key} = {v}\n\n[output]"));
        let _ = Setup::parse(&text, "fuzz.toml", &Overrides::default());
        let text = PAPER.replace("[controller]", &format!("[plant]\n{key} = {v}\n\n[controller]"));
        let _ = Setup::parse(&text, "fuzz.toml", &Overrides::default());
    }

    #[test]
    fn arbitrary_text_never_panics(text in "\\PC{0,400}") {
        let _ = Setup::parse(&text, "fuzz.toml", &Overrides::default());
    }
}
