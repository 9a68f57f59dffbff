//! Every numeric field of scenario/src/fields.rs, walked: NaN, +-inf, 0, -1, 1e300 and the
//! values just beyond each bound are refused with the field named wherever they are outside its
//! range (and its section set up so that the field is read); a value inside it is not refused
//! for its range. The words and the physics that join fields are refused with their reasons.
// Test helpers: a failed unwrap here is a failed test.
#![allow(clippy::unwrap_used, clippy::panic)]

use quadhil_scenario::fields::{accepts, Bound, Kind, FIELDS};
use quadhil_scenario::{Overrides, Setup};
use toml::{Table, Value};

const PAPER: &str = include_str!("../../scenarios/paper-helix.toml");

fn table(text: &str) -> Table {
    toml::from_str(text).unwrap()
}

/// The base scenario with the section `when` needs, and the optional fields given a shape.
fn base(when: Option<&str>) -> Table {
    let mut t = table(PAPER);
    let section = |text: &str| Value::Table(table(text));
    match when {
        Some(w) if w.contains("\"hover\"") => drop(t.insert("trajectory".into(), section("kind = \"hover\"\nposition = [0.0, 0.0, 1.0]"))),
        Some(w) if w.contains("\"circle\"") => {
            drop(t.insert("trajectory".into(), section("kind = \"circle\"\ncentre = [0.0, 0.0, 1.0]\nradius = 1.0\nangular_rate = 0.5")))
        }
        Some(w) if w.contains("\"figure8\"") => {
            drop(t.insert("trajectory".into(), section("kind = \"figure8\"\namplitude_x = 1.0\namplitude_y = 0.5\nangular_rate = 0.5\nheight = 1.0")))
        }
        Some(w) if w.contains("\"step\"") => {
            drop(t.insert("trajectory".into(), section("kind = \"step\"\nfrom = [0.0, 0.0, 1.0]\nto = [1.0, 0.0, 1.0]\ntime = 5.0")))
        }
        Some(w) if w.contains("\"waypoints\"") => {
            drop(t.insert("trajectory".into(), section("kind = \"waypoints\"\npoints = [[0.0, 0.0, 1.0], [1.0, 0.0, 1.0]]\nsegment_time = 5.0")))
        }
        Some(w) if w.contains("\"constant\"") => drop(t.insert("disturbance".into(), section("kind = \"constant\"\nforce = [0.1, 0.0, 0.0]"))),
        Some(w) if w.contains("\"gust\"") => {
            drop(t.insert("disturbance".into(), section("kind = \"gust\"\nseed = 1\nmean = [0.0, 0.0, 0.0]\nintensity = 0.1\nbandwidth = 5.0")))
        }
        Some(w) if w.contains("norm-optimal-ilc") => {
            drop(t["controller"].as_table_mut().unwrap().insert("scheme".into(), Value::String("norm-optimal-ilc".into())))
        }
        _ => {}
    }
    t
}

/// The shape a field takes (arrays), from what the base has or what it would be.
fn shaped(t: &Table, path: &str, v: Value) -> Value {
    let current = path.split('.').try_fold(Value::Table(t.clone()), |at, key| at.as_table().and_then(|m| m.get(key)).cloned());
    let n = |k: usize| Value::Array(vec![v.clone(); k]);
    match current {
        Some(Value::Array(items)) if items.first().is_some_and(Value::is_array) => {
            Value::Array(items.iter().map(|i| Value::Array(vec![v.clone(); i.as_array().map_or(3, Vec::len)])).collect())
        }
        Some(Value::Array(items)) => n(items.len()),
        Some(_) => v,
        None => match path {
            "controller.position_gains" | "controller.attitude_gains" | "controller.yaw_gains" => n(2),
            "controller.base_rate" | "controller.fuzzy_rate" | "controller.shift" => n(6),
            "controller.fuzzy_sets.output_peaks" | "sensor.position_bias" => n(3),
            _ => v,
        },
    }
}

fn set(t: &mut Table, path: &str, v: Value) {
    let parts: Vec<&str> = path.split('.').collect();
    let (last, sections) = parts.split_last().unwrap();
    let mut at = t;
    for s in sections {
        at = at.entry(s.to_string()).or_insert_with(|| Value::Table(Table::new())).as_table_mut().unwrap();
    }
    if path.starts_with("controller.fuzzy_sets.") {
        at.entry("input_scale").or_insert(Value::Float(1.0));
        at.entry("output_peaks").or_insert(Value::Array(vec![Value::Float(0.0), Value::Float(0.5), Value::Float(1.0)]));
    }
    at.insert(last.to_string(), v);
}

fn load(t: &Table) -> Result<Setup, String> {
    let text = toml::to_string(t).unwrap();
    Setup::parse(&text, "probe.toml", &Overrides::default()).map_err(|e| e.to_string())
}

fn beyond(b: Bound, below: bool) -> f64 {
    let step = |m: f64| if m == 0.0 { 1e-9 } else { m.abs() * 1e-6 };
    match (b, below) {
        (Bound::Exclusive(m), _) => m,
        (Bound::Inclusive(m), true) => m - step(m),
        (Bound::Inclusive(m), false) => m + step(m),
    }
}

#[test]
fn every_numeric_field_refuses_what_is_outside_its_range_by_name() {
    let mut probed = 0;
    for f in FIELDS {
        let Kind::Number { min, max, integer } = f.kind else { continue };
        let mut probes = vec![f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 0.0, -1.0, 1e300, beyond(min, true), beyond(max, false)];
        // Inside: the midpoint of a finite range.
        probes.push(if integer { min.value().max(0.0).ceil() } else { (min.value() + max.value().min(1.0)) / 2.0 });
        for v in probes {
            let mut t = base(f.when);
            let value = if integer && v.is_finite() && v.fract() == 0.0 && v.abs() < 9e18 { Value::Integer(v as i64) } else { Value::Float(v) };
            let value = shaped(&t, f.path, value);
            set(&mut t, f.path, value);
            let result = load(&t);
            if accepts(min, max, integer, v) {
                if let Err(e) = result {
                    assert!(!e.contains("outside its range"), "{} = {v} is in its range but: {e}", f.path);
                }
            } else {
                let e = result.err().unwrap_or_else(|| panic!("{} = {v} was accepted", f.path));
                assert!(e.contains(f.path), "{} = {v}: the error does not name the field: {e}", f.path);
                probed += 1;
            }
        }
    }
    assert!(probed > 300, "only {probed} refusals probed");
}

#[test]
fn words_and_the_physics_that_joins_fields_are_refused_with_their_reasons() {
    let cases: Vec<(&str, Value, &str)> = vec![
        ("name", Value::String("../../etc/x".into()), "name"),
        ("name", Value::String(String::new()), "name"),
        ("name", Value::String(".hidden".into()), "does not start with a dot"),
        ("transport.zenoh.endpoint", Value::String("tcp/127.0.0.1:99999".into()), "the port must be 1 to 65535"),
        ("transport.zenoh.router", Value::String("carrier-pigeon".into()), "no protocol"),
        ("output.dir", Value::String(" ".into()), "output.dir"),
        ("plant.internal_step", Value::Float(0.002), "longer than the step"),
        ("controller.q_filter_hz", Value::Float(500.0), "Nyquist"),
        ("controller.command_filter", Value::Float(3200.0), "Nyquist"),
        ("controller.attitude_gains", Value::Array(vec![Value::Float(300.0), Value::Float(60.0)]), "beyond the stable range"),
        ("trajectory.climb_rate", Value::Float(3.0), "outside the workspace"),
    ];
    for (path, v, why) in cases {
        let mut t = base(None);
        set(&mut t, path, v.clone());
        let e = load(&t).err().unwrap_or_else(|| panic!("{path} = {v} was accepted"));
        assert!(e.contains(why), "{path} = {v}: {e}");
    }
    // A shift as long as a 10-step trial; a circle flown at 50 m/s.
    let mut t = base(None);
    set(&mut t, "timing.duration", Value::Float(0.01));
    set(&mut t, "controller.shift", Value::Array(vec![Value::Integer(10); 6]));
    assert!(load(&t).unwrap_err().contains("as long as the trial"));
    let mut t = base(Some("trajectory.kind = \"circle\""));
    set(&mut t, "trajectory.radius", Value::Float(50.0));
    set(&mut t, "trajectory.angular_rate", Value::Float(1.0));
    assert!(load(&t).unwrap_err().contains("faster than 20 m/s"));
    // Fields of a section the mode does not use are checked all the same.
    let mut t = base(None);
    set(&mut t, "transport.kind", Value::String("direct".into()));
    set(&mut t, "transport.zenoh.endpoint", Value::String("tcp/host:0".into()));
    assert!(load(&t).unwrap_err().contains("transport.zenoh.endpoint"));
}
