//! Every field of a scenario file with its type, unit, accepted range and meaning: one table
//! that `Scenario::validate` enforces on every field present (whether the run's mode uses its
//! section or not), that docs/SCENARIOS.md is generated from (`quadhil check --fields`), and
//! that a test walks with NaN, infinities, 0, negatives, 1e300 and values just beyond each bound.
//! The `[plant]` and `[controller.model]` parameters take the FMU's own declared ranges (its
//! variable table); the checks that join fields (an internal step longer than the step, a
//! filter above Nyquist, a shift longer than the trial, gains and the workspace) are in
//! `build.rs`, with the limits below.

/// One end of a range.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Bound {
    Inclusive(f64),
    Exclusive(f64),
}

impl Bound {
    pub fn value(self) -> f64 {
        match self {
            Bound::Inclusive(v) | Bound::Exclusive(v) => v,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Kind {
    /// A number (an array of numbers: each), in [min, max] with the bounds' kinds.
    Number {
        min: Bound,
        max: Bound,
        integer: bool,
    },
    Text,
    /// One of these words.
    Choice(&'static [&'static str]),
    Flag,
}

#[derive(Clone, Copy, Debug)]
pub struct Field {
    /// The dotted TOML path (`timing.step`).
    pub path: &'static str,
    pub kind: Kind,
    pub unit: &'static str,
    /// The section kind the field belongs to, if only one (`trajectory.kind = "circle"`).
    pub when: Option<&'static str>,
    pub meaning: &'static str,
}

use Bound::{Exclusive as X, Inclusive as I};

const fn num(path: &'static str, min: Bound, max: Bound, unit: &'static str, when: Option<&'static str>, meaning: &'static str) -> Field {
    Field { path, kind: Kind::Number { min, max, integer: false }, unit, when, meaning }
}

const fn int(path: &'static str, min: f64, max: f64, unit: &'static str, when: Option<&'static str>, meaning: &'static str) -> Field {
    Field { path, kind: Kind::Number { min: I(min), max: I(max), integer: true }, unit, when, meaning }
}

const fn text(path: &'static str, meaning: &'static str) -> Field {
    Field { path, kind: Kind::Text, unit: "", when: None, meaning }
}

const fn choice(path: &'static str, words: &'static [&'static str], meaning: &'static str) -> Field {
    Field { path, kind: Kind::Choice(words), unit: "", when: None, meaning }
}

const fn flag(path: &'static str, meaning: &'static str) -> Field {
    Field { path, kind: Kind::Flag, unit: "", when: None, meaning }
}

/// The workspace every reference trajectory stays in over its trial: each coordinate within
/// this many metres of the origin...
pub const WORKSPACE_M: f64 = 100.0;
/// ...at no more than this speed [m/s] (the paper's helix reaches 11.3 m/s at 45 s).
pub const MAX_REFERENCE_SPEED: f64 = 20.0;
/// A backstepping gain k [1/s] times the step h stays at or below this: the loop closes once per
/// step, and a pole beyond it is no longer well inside the discrete stability region (docs/MODEL.md).
pub const MAX_GAIN_TIMES_STEP: f64 = 0.2;

const HELIX: Option<&str> = Some("trajectory.kind = \"helix\"");
const HOVER: Option<&str> = Some("trajectory.kind = \"hover\"");
const CIRCLE: Option<&str> = Some("trajectory.kind = \"circle\"");
const FIGURE8: Option<&str> = Some("trajectory.kind = \"figure8\"");
const STEP: Option<&str> = Some("trajectory.kind = \"step\"");
const WAYPOINTS: Option<&str> = Some("trajectory.kind = \"waypoints\"");
const CONSTANT: Option<&str> = Some("disturbance.kind = \"constant\"");
const GUST: Option<&str> = Some("disturbance.kind = \"gust\"");
const NORM_OPTIMAL: Option<&str> = Some("controller.scheme = \"norm-optimal-ilc\"");
const FUZZY: Option<&str> = Some("controller.scheme = \"fuzzy-pid-ilc\"");
const KALMAN: Option<&str> = Some("controller.estimator.kind = \"kalman\"");

const RATE: f64 = 5.0;
const W: f64 = WORKSPACE_M;

/// Every field but the FMU parameters of `[plant]` and `[controller.model]`.
pub const FIELDS: &[Field] = &[
    text("name", "the run's name (run directories are named after it): 1 to 100 of A-Z a-z 0-9 . _ -, not starting with a dot"),
    text("description", "what the scenario is for (at most 1000 characters)"),
    choice("trajectory.kind", &["helix", "hover", "circle", "figure8", "step", "waypoints"], "the reference path (controller/src/trajectory.rs)"),
    num("trajectory.radius_rate", I(-RATE), I(RATE), "m/s", HELIX, "helix radius growth: r(t) = radius_rate t"),
    num("trajectory.angular_rate", I(-RATE), I(RATE), "rad/s", None, "helix, circle, figure-8: the angle's rate"),
    num("trajectory.climb_rate", I(-RATE), I(RATE), "m/s", HELIX, "helix altitude rate: z(t) = climb_rate t"),
    num("trajectory.position", I(-W), I(W), "m", HOVER, "the point to hold [x, y, z]"),
    num("trajectory.centre", I(-W), I(W), "m", CIRCLE, "the circle's centre [x, y, z]"),
    num("trajectory.radius", X(0.0), I(W), "m", CIRCLE, "the circle's radius"),
    num("trajectory.amplitude_x", I(0.0), I(W), "m", FIGURE8, "the figure-8's half width along x"),
    num("trajectory.amplitude_y", I(0.0), I(W), "m", FIGURE8, "the figure-8's half width along y"),
    num("trajectory.height", I(-W), I(W), "m", FIGURE8, "the figure-8's altitude"),
    num("trajectory.from", I(-W), I(W), "m", STEP, "where the step starts [x, y, z]"),
    num("trajectory.to", I(-W), I(W), "m", STEP, "where it goes [x, y, z]"),
    num("trajectory.time", I(0.0), I(1e7), "s", STEP, "when the step happens"),
    num("trajectory.points", I(-W), I(W), "m", WAYPOINTS, "the waypoints [[x, y, z], ...], at least 2"),
    num("trajectory.segment_time", X(0.0), I(1e7), "s", WAYPOINTS, "time from one waypoint to the next"),
    num("heading.psi", I(-std::f64::consts::TAU), I(std::f64::consts::TAU), "rad", None, "the yaw reference at t = 0"),
    num("heading.psi_rate", I(-std::f64::consts::PI), I(std::f64::consts::PI), "rad/s", None, "the yaw reference's rate"),
    num("timing.duration", X(0.0), I(1e7), "s", None, "a trial's length: a whole number of steps, at most 10^7 of them"),
    num("timing.step", I(1e-9), I(1.0), "s", None, "the control and communication step: a whole number of nanoseconds"),
    choice("disturbance.kind", &["none", "paper-wind", "constant", "gust"], "the wind on the vehicle"),
    num("disturbance.force", I(-100.0), I(100.0), "N", CONSTANT, "a constant world-frame force [x, y, z]"),
    int("disturbance.seed", 0.0, i64::MAX as f64, "", GUST, "the turbulence's seed (the same gusts in every trial and run)"),
    num("disturbance.mean", I(-100.0), I(100.0), "N", GUST, "the mean force [x, y, z]"),
    num("disturbance.intensity", I(0.0), I(100.0), "N", GUST, "the turbulence's RMS per axis"),
    num("disturbance.bandwidth", X(0.0), I(1e4), "rad/s", GUST, "the turbulence's highest frequency: below Nyquist, pi / step"),
    choice("controller.scheme", &["backstepping", "pid-ilc", "fuzzy-pid-ilc", "norm-optimal-ilc"], "the control law and learning scheme"),
    num("controller.position_gains", X(0.0), I(1e4), "1/s", None, "backstepping (k1, k2) of x, y, z: at most 0.2 / step"),
    num("controller.attitude_gains", X(0.0), I(1e4), "1/s", None, "backstepping (k1, k2) of roll and pitch: at most 0.2 / step"),
    num("controller.yaw_gains", X(0.0), I(1e4), "1/s", None, "backstepping (k1, k2) of yaw: at most 0.2 / step"),
    num("controller.max_tilt_deg", X(0.0), X(85.0), "deg", None, "the largest roll or pitch the position loop asks for"),
    num("controller.command_filter", X(0.0), I(1e5), "rad/s", None, "the attitude command filter's bandwidth: below Nyquist, pi / step"),
    num("controller.base_rate", I(0.0), X(2.0), "", None, "eq 19's base learning rate per channel (x, y, z, psi, theta, phi); base + fuzzy < 2"),
    num("controller.fuzzy_rate", I(0.0), X(2.0), "", FUZZY, "the largest fuzzy increment per channel"),
    num("controller.q_filter_hz", I(0.0), I(1e5), "Hz", None, "the zero-phase Q-filter's cut-off (0: off): below Nyquist, 1 / (2 step)"),
    choice("controller.defuzzification", &["centroid", "weighted-average"], "how the fuzzy output is made crisp"),
    choice(
        "controller.fuzzy_law",
        &["table-2", "noise-floor"],
        "the paper's Table 2, or ours: one rate per channel and trial, up to base + fuzzy, falling as the error nears its noise floor",
    ),
    num("controller.fuzzy_sets.input_scale", X(0.0), I(1e6), "", FUZZY, "the fuzzy inputs' scale"),
    num("controller.fuzzy_sets.output_peaks", I(0.0), I(1.0), "", FUZZY, "the output sets' peaks, rising strictly"),
    flag("controller.learned_initial_trim", "learn the hover trim of the first trial"),
    int("controller.shift", 0.0, 1e7, "steps", None, "anticipation per channel: shorter than a trial"),
    choice("controller.error_rate", &["measured", "differenced"], "where eq 18's error rate comes from"),
    int("controller.fast_updates", 0.0, 1e6, "trials", None, "the rates hold this many updates, then are scaled by later_rate"),
    num("controller.later_rate", I(0.0), I(1.0), "", None, "the rates' scale after the fast updates"),
    num("controller.norm_optimal_weight", X(0.0), I(1e6), "", NORM_OPTIMAL, "the input-change weight relative to each channel's squared steady-state gain"),
    num(
        "controller.norm_optimal_terminal_weight",
        I(1.0),
        I(1e6),
        "",
        NORM_OPTIMAL,
        "the error weight of the trial's last norm_optimal_terminal_steps samples, which the learned input reaches least (1: as every other)",
    ),
    int(
        "controller.norm_optimal_terminal_steps",
        0.0,
        1e7,
        "steps",
        NORM_OPTIMAL,
        "how many of the trial's last samples get the terminal weight: shorter than a trial",
    ),
    int("controller.sensor_delay_steps", 0.0, 10_000.0, "steps", None, "the sensor delay the controller believes in"),
    flag("controller.estimate_actuator_delay", "add the actuator delay each trial shows (reported rotor speeds against the commands) to the learning shift"),
    choice("controller.estimator.kind", &["none", "kalman"], "between sensors and loop: nothing, or a Kalman filter (feedback) and its smoother (learning)"),
    num("controller.estimator.position_noise", X(0.0), X(1e6), "m", KALMAN, "the position noise the estimator assumes (default 1e-3)"),
    num("controller.estimator.velocity_noise", X(0.0), X(1e6), "m/s", KALMAN, "the velocity noise it assumes (default 2e-2)"),
    num("controller.estimator.acceleration_noise", X(0.0), X(1e6), "m/s^2", KALMAN, "the model acceleration's white error per step (default 1e-2)"),
    num("controller.estimator.disturbance_drift", X(0.0), X(1e6), "m/s^2/sqrt(s)", KALMAN, "how fast the unmodelled acceleration may drift (default 1e-2)"),
    num("controller.estimator.initial_disturbance", X(0.0), X(1e6), "m/s^2", KALMAN, "how large it may be at a trial's start (default 0.1)"),
    int("sensor.seed", 0.0, i64::MAX as f64, "", None, "the noise's seed (keyed by seed, trial, step and channel)"),
    num("sensor.position_noise", I(0.0), I(1.0), "m", None, "standard deviation of the position noise"),
    num("sensor.velocity_noise", I(0.0), I(10.0), "m/s", None, "standard deviation of the velocity noise"),
    num("sensor.attitude_noise", I(0.0), I(1.0), "rad", None, "standard deviation of the attitude noise"),
    num("sensor.rate_noise", I(0.0), I(10.0), "rad/s", None, "standard deviation of the body-rate noise"),
    num("sensor.position_bias", I(-10.0), I(10.0), "m", None, "added to every position measurement [x, y, z]"),
    int("sensor.delay_steps", 0.0, 10_000.0, "steps", None, "the controller measures the state of this many steps ago"),
    int("actuator.delay_steps", 0.0, 10_000.0, "steps", None, "a command acts this many steps after it was sent"),
    int("learning.iterations", 1.0, 100_000.0, "trials", None, "how many trials to fly at most"),
    num("learning.epsilon", X(0.0), I(100.0), "m", None, "eq 21: stop once a trial's max position error is within it"),
    choice("transport.kind", &["direct", "in-process", "iceoryx2", "zenoh"], "where the plant runs (the CLI's --transport)"),
    int("transport.timeout_ms", 1.0, 3_600_000.0, "ms", None, "a peer silent this long ends the run"),
    choice("transport.zenoh.mode", &["peer", "client"], "peer to peer, or through a router"),
    text("transport.zenoh.endpoint", "peer mode: where the plant listens (tcp/, tls/ or quic/HOST:PORT with a port in 1-65535, or unixsock-stream/PATH)"),
    text("transport.zenoh.router", "client mode: the router's endpoint (the same forms)"),
    text("transport.zenoh.config_file", "a zenoh JSON5 config file to start from"),
    flag("transport.zenoh.shared_memory", "the lockstep's messages through zenoh's shared memory (one host)"),
    text("transport.zenoh.lab", "a quadhil lab-certs folder: vehicle K's nodes get its bundles plant-vK and controller-vK (client mode; --lab)"),
    flag("transport.zenoh.insecure", "allow a plain tcp/ link to another host (anyone on that network can read and forge the run; --insecure)"),
    choice("transport.iceoryx2.wait", &["event", "spin-then-block"], "how an iceoryx2 receiver waits"),
    text("output.dir", "where run directories go (not empty)"),
    int("output.decimation", 1.0, 1e7, "steps", None, "the trace files keep every n-th sample and each trial's final one"),
];

/// "(0, 85) deg", "[1, 100000] trials".
pub fn range_text(min: Bound, max: Bound, unit: &str) -> String {
    let lo = match min {
        I(v) => format!("[{}", show(v)),
        X(v) => format!("({}", show(v)),
    };
    let hi = match max {
        I(v) => format!("{}]", show(v)),
        X(v) => format!("{})", show(v)),
    };
    if unit.is_empty() {
        format!("{lo}, {hi}")
    } else {
        format!("{lo}, {hi} {unit}")
    }
}

fn show(v: f64) -> String {
    if v == i64::MAX as f64 {
        "2^63 - 1".into()
    } else if v.abs() >= 1e5 || (v != 0.0 && v.abs() < 1e-3) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// Whether `v` is in the field's range.
pub fn accepts(min: Bound, max: Bound, integer: bool, v: f64) -> bool {
    let above = match min {
        I(m) => v >= m,
        X(m) => v > m,
    };
    let below = match max {
        I(m) => v <= m,
        X(m) => v < m,
    };
    v.is_finite() && above && below && (!integer || v.fract() == 0.0)
}

/// Checks every numeric field present in `value` (a scenario as TOML) against the table.
pub fn check_ranges(value: &toml::Value) -> Result<(), (String, String)> {
    for f in FIELDS {
        let Kind::Number { min, max, integer } = f.kind else { continue };
        let Some(v) = lookup(value, f.path) else { continue };
        let mut numbers = vec![];
        flatten(v, &mut numbers);
        for x in numbers {
            if !accepts(min, max, integer, x) {
                let range = range_text(min, max, f.unit);
                let unit = if f.unit.is_empty() { String::new() } else { format!(" {}", f.unit) };
                let why = if !x.is_finite() {
                    format!("{x} is not a finite number (its range is {range})")
                } else if integer && x.fract() != 0.0 {
                    format!("{x} is not a whole number (its range is {range})")
                } else {
                    format!("{}{unit} is outside its range {range}: {}", show(x), f.meaning)
                };
                return Err((f.path.to_string(), why));
            }
        }
    }
    Ok(())
}

fn lookup<'a>(value: &'a toml::Value, path: &str) -> Option<&'a toml::Value> {
    path.split('.').try_fold(value, |v, key| v.as_table()?.get(key))
}

fn flatten(v: &toml::Value, out: &mut Vec<f64>) {
    match v {
        toml::Value::Float(x) => out.push(*x),
        toml::Value::Integer(i) => out.push(*i as f64),
        toml::Value::Array(items) => items.iter().for_each(|i| flatten(i, out)),
        _ => {}
    }
}

/// docs/SCENARIOS.md: this table, and the FMU's parameters for `[plant]` and `[controller.model]`.
pub fn markdown() -> String {
    let mut s = String::from(
        "# Scenario files: every field\n\n\
         Generated from `scenario/src/fields.rs` by `quadhil check --fields > docs/SCENARIOS.md` (a test\n\
         checks that this file is its output). `quadhil check FILE` enforces every range on every field\n\
         present, whether the run's mode uses its section or not, and refuses what the physics cannot\n\
         honour with the reason:\n\n",
    );
    s.push_str(&format!(
        "- a reference trajectory that leaves the workspace: any coordinate beyond +-{WORKSPACE_M} m, or faster than {MAX_REFERENCE_SPEED} m/s, at any step of the trial;\n\
         - a backstepping gain above {MAX_GAIN_TIMES_STEP} / step (200 1/s at 1 ms): the loop closes once per step;\n\
         - a command filter or gust bandwidth at or above Nyquist (pi / step), a Q-filter cut-off at or above 1 / (2 step);\n\
         - a learning shift as long as the trial or longer;\n\
         - an FMU internal step longer than the step, or more than the FMU's internal steps per step or per trial;\n\
         - base + fuzzy rate of a channel at 2 or more (eq 19), fuzzy output peaks not rising strictly;\n\
         - a vehicle that cannot hover (hover speed not below max_rotor_speed), `initial_*` parameters;\n\
         - settings the scheme never reads (e.g. `fuzzy_rate` with `pid-ilc`).\n\n\
         | field | type | unit | accepted | when | meaning |\n|---|---|---|---|---|---|\n",
    ));
    for f in FIELDS {
        let (kind, accepted) = match f.kind {
            Kind::Number { min, max, integer } => (if integer { "integer" } else { "number" }, range_text(min, max, "")),
            Kind::Text => ("text", String::new()),
            Kind::Choice(words) => ("choice", words.iter().map(|w| format!("`{w}`")).collect::<Vec<_>>().join(", ")),
            Kind::Flag => ("boolean", "true, false".into()),
        };
        s.push_str(&format!("| `{}` | {kind} | {} | {accepted} | {} | {} |\n", f.path, f.unit, f.when.map_or(String::new(), |w| format!("`{w}`")), f.meaning));
    }
    s.push_str(
        "\n## `[plant]` and `[controller.model]`\n\n\
         The FMU's parameters by name, with the FMU's own declared range (enforced by the FMU on every set);\n\
         a vector is written whole (`inertia = [a, b, c]`) or by element. `initial_*` and, in\n\
         `[controller.model]`, `internal_step` are refused.\n\n\
         | parameter | unit | accepted | meaning |\n|---|---|---|---|\n",
    );
    for v in quadrotor::variables::VARIABLES {
        if v.causality != fmi_export::Causality::Parameter || v.name.starts_with("initial_") {
            continue;
        }
        let accepted = v.range.map_or_else(|| "any finite".to_string(), |(lo, hi)| range_text(I(lo), I(hi), ""));
        s.push_str(&format!("| `{}` | {} | {accepted} | {} |\n", v.name, v.unit.unwrap_or(""), v.description));
    }
    s
}
