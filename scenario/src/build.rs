//! Validation with locations, and the runtime pieces a scenario configures.

use crate::spec::*;
use crate::Overrides;
use quadhil_controller::inner_loop::InnerLoopConfig;
use quadhil_controller::learning::{LearningConfig, LearningController, Scheme};
use quadhil_controller::trajectory::{Path, ReferenceTable, Trajectory};
use quadhil_sim::{DirectPlant, Instrumented, Plant, SensorModel, Timing};
use quadrotor::model::Quadrotor;
use std::fmt;
use std::path::Path as FilePath;

#[derive(Debug, Clone, PartialEq)]
pub enum ScenarioError {
    Io {
        file: String,
        message: String,
    },
    /// Syntax, unknown key, wrong type or missing section.
    Parse {
        file: String,
        line: usize,
        column: usize,
        message: String,
    },
    /// Parsed, but a value is not acceptable.
    Invalid {
        file: String,
        line: Option<usize>,
        field: String,
        message: String,
    },
}

impl fmt::Display for ScenarioError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ScenarioError::Io { file, message } => write!(f, "{file}: {message}"),
            ScenarioError::Parse { file, line, column, message } => write!(f, "{file}:{line}:{column}: {message}"),
            ScenarioError::Invalid { file, line: Some(line), field, message } => write!(f, "{file}:{line}: {field}: {message}"),
            ScenarioError::Invalid { file, line: None, field, message } => write!(f, "{file}: {field}: {message}"),
        }
    }
}

impl std::error::Error for ScenarioError {}

fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let column = before.rfind('\n').map_or(before.len(), |i| before.len() - i - 1) + 1;
    (line, column)
}

/// The line where `field` ("section.key" or "section.sub.key") is written, if it is.
fn locate(text: &str, field: &str) -> Option<usize> {
    let parts: Vec<&str> = field.split('.').collect();
    let (key, sections) = parts.split_last()?;
    let header = format!("[{}]", sections.join("."));
    let mut in_section = sections.is_empty();
    let mut section_line = None;
    for (i, raw) in text.lines().enumerate() {
        let line = raw.trim();
        if line.starts_with('[') {
            in_section = line == header;
            if in_section {
                section_line = Some(i + 1);
            }
            continue;
        }
        let is_key = line.strip_prefix(key).is_some_and(|rest| rest.trim_start().starts_with('='));
        if in_section && is_key {
            return Some(i + 1);
        }
    }
    section_line
}

/// "section.key" for a `key = value` line, from the nearest table header above it.
fn field_at(text: &str, line: usize) -> Option<String> {
    let lines: Vec<&str> = text.lines().collect();
    let current = lines.get(line.checked_sub(1)?)?.trim();
    let key = current.split_once('=')?.0.trim();
    if key.is_empty() || key.starts_with('[') || key.starts_with('#') {
        return None;
    }
    let section = lines[..line - 1]
        .iter()
        .rev()
        .map(|l| l.trim())
        .find(|l| l.starts_with('[') && l.ends_with(']'))
        .map(|h| h.trim_matches(|c| c == '[' || c == ']').to_string());
    Some(match section {
        Some(s) => format!("{s}.{key}"),
        None => key.to_string(),
    })
}

impl ScenarioError {
    pub(crate) fn parse(file: &str, text: &str, e: &toml::de::Error) -> ScenarioError {
        let (mut line, mut column) = e.span().map_or((1, 1), |s| line_col(text, s.start));
        let message = e.message().trim().to_string();
        // toml points an unknown key at its table; point at the key itself.
        if let Some(key) = message.strip_prefix("unknown field `").and_then(|m| m.split('`').next()) {
            let found = text
                .lines()
                .enumerate()
                .skip(line.saturating_sub(1))
                .find(|(_, l)| l.trim_start().strip_prefix(key).is_some_and(|rest| rest.trim_start().starts_with('=')));
            if let Some((i, l)) = found {
                line = i + 1;
                column = l.len() - l.trim_start().len() + 1;
            }
        }
        let message = match field_at(text, line) {
            Some(field) if !message.contains(&field) => format!("{field}: {message}"),
            _ => message,
        };
        ScenarioError::Parse { file: file.into(), line, column, message }
    }

    pub(crate) fn invalid(file: &str, text: &str, field: &str, message: String) -> ScenarioError {
        ScenarioError::Invalid { file: file.into(), line: locate(text, field), field: field.into(), message }
    }
}

type Check = Result<(), (String, String)>;

/// Most steps of one trial: 1e7 (2.8 h at 1 ms). Each step keeps 96 bytes of learning records,
/// so a trial at the cap holds about 1 GB.
pub const MAX_STEPS_PER_TRIAL: u64 = 10_000_000;
/// Most internal RK4 steps of one trial (the plant's work): about two minutes here.
pub const MAX_INTERNAL_STEPS_PER_TRIAL: f64 = 1e9;
/// Longest sensor or actuator delay [steps].
pub const MAX_DELAY_STEPS: usize = 10_000;
/// Largest scenario file read: bigger ones are refused before reading.
pub const MAX_FILE_BYTES: u64 = 1 << 20;

fn fail(field: &str, message: impl Into<String>) -> Check {
    Err((field.to_string(), message.into()))
}

fn finite(field: &str, values: &[f64]) -> Check {
    match values.iter().find(|v| !v.is_finite()) {
        Some(v) => fail(field, format!("{v} is not a finite number")),
        None => Ok(()),
    }
}

/// A zenoh endpoint this build can open: tcp/, tls/ or quic/HOST:PORT (port 1-65535) or
/// unixsock-stream/PATH.
fn endpoint(field: &str, e: &str) -> Check {
    let bad = |why: &str| fail(field, format!("{e:?}: {why} (tcp/HOST:PORT, tls/HOST:PORT, quic/HOST:PORT or unixsock-stream/PATH)"));
    let Some((proto, rest)) = e.split_once('/') else { return bad("no protocol") };
    if rest.is_empty() || rest.chars().any(|c| c.is_whitespace() || c.is_control()) {
        return bad("no address, or spaces in it");
    }
    match proto {
        "unixsock-stream" => Ok(()),
        "tcp" | "tls" | "quic" => {
            let port = rest.rsplit_once(':').and_then(|(host, p)| (!host.is_empty()).then_some(p)).and_then(|p| p.split('#').next()?.parse::<u32>().ok());
            match port {
                Some(1..=65535) => Ok(()),
                _ => bad("the port must be 1 to 65535"),
            }
        }
        _ => bad("an unknown protocol"),
    }
}

fn positive(field: &str, v: f64) -> Check {
    finite(field, &[v])?;
    if v > 0.0 {
        Ok(())
    } else {
        fail(field, format!("must be > 0, got {v}"))
    }
}

impl Scenario {
    pub(crate) fn validate(&self) -> Check {
        self.validate_texts()?;
        // Every number present against its range (fields.rs), used by this mode or not.
        let value = toml::Value::try_from(self).map_err(|e| ("scenario".to_string(), e.to_string()))?;
        crate::fields::check_ranges(&value)?;
        self.validate_trajectory()?;
        finite("heading.psi", &[self.heading.psi])?;
        finite("heading.psi_rate", &[self.heading.psi_rate])?;
        self.validate_timing()?;
        match &self.disturbance {
            Disturbance::Constant { force } => finite("disturbance.force", force)?,
            Disturbance::Gust { mean, intensity, bandwidth, .. } => {
                finite("disturbance.mean", mean)?;
                finite("disturbance.intensity", &[*intensity])?;
                if *intensity < 0.0 {
                    return fail("disturbance.intensity", "must be >= 0");
                }
                positive("disturbance.bandwidth", *bandwidth)?;
            }
            Disturbance::None {} | Disturbance::PaperWind {} => {}
        }
        self.validate_controller()?;
        self.validate_instruments()?;
        if self.learning.iterations == 0 {
            return fail("learning.iterations", "must be at least 1");
        }
        if let Some(eps) = self.learning.epsilon {
            positive("learning.epsilon", eps)?;
        }
        if self.transport.timeout_ms == 0 {
            return fail("transport.timeout_ms", "must be > 0");
        }
        let z = &self.transport.zenoh;
        if self.transport.kind == TransportKind::Zenoh && z.is_plain() && !z.is_local() && !z.insecure {
            let field = if z.mode == ZenohMode::Peer { "transport.zenoh.endpoint" } else { "transport.zenoh.router" };
            return fail(
                field,
                format!(
                    "{:?} is plain TCP to another host: anyone on that network can read and forge this run; use quic/ with a lab bundle (docs/SECURITY.md) or say it is meant with --insecure (transport.zenoh.insecure = true)",
                    z.link()
                ),
            );
        }
        if self.output.decimation == 0 {
            return fail("output.decimation", "must be at least 1");
        }
        Ok(())
    }

    /// The words of a scenario: a name that can name a directory, endpoints that are endpoints.
    fn validate_texts(&self) -> Check {
        let n = &self.name;
        let ok = |c: char| c.is_ascii_alphanumeric() || "._-".contains(c);
        if n.is_empty() || n.len() > 100 || n.starts_with('.') || !n.chars().all(ok) {
            return fail("name", format!("{n:?}: a name is 1 to 100 of A-Z a-z 0-9 . _ - and does not start with a dot (run directories are named after it)"));
        }
        if self.description.chars().count() > 1000 || self.description.chars().any(|c| c.is_control() && c != '\n') {
            return fail("description", "at most 1000 characters, no control characters");
        }
        let z = &self.transport.zenoh;
        endpoint("transport.zenoh.endpoint", &z.endpoint)?;
        endpoint("transport.zenoh.router", &z.router)?;
        if z.config_file.as_deref().is_some_and(|f| f.trim().is_empty() || f.contains('\0')) {
            return fail("transport.zenoh.config_file", "not a file name");
        }
        if let Some(lab) = &z.lab {
            if lab.trim().is_empty() || lab.contains('\0') {
                return fail("transport.zenoh.lab", "not a folder name");
            }
            if z.mode != ZenohMode::Client {
                return fail("transport.zenoh.lab", "a lab's nodes connect to its router with their own bundles: mode = \"client\"");
            }
        }
        let dir = &self.output.dir;
        if dir.trim().is_empty() || dir.contains('\0') || dir.len() > 4096 {
            return fail("output.dir", format!("{dir:?} is not a directory name"));
        }
        Ok(())
    }

    /// What the physics (and the loop's discrete time) cannot honour, once the fields are in
    /// their ranges: filters above Nyquist, gains beyond the step's, a shift as long as the
    /// trial, a reference that leaves the workspace.
    fn validate_physics(&self, steps: u64) -> Check {
        let h = self.timing.step;
        let nyquist = std::f64::consts::PI / h;
        let c = &self.controller;
        if let Some(w) = c.command_filter.filter(|&w| w >= nyquist) {
            return fail("controller.command_filter", format!("{w} rad/s is at or above Nyquist ({nyquist:.1} rad/s at a step of {h} s)"));
        }
        if let Some(q) = c.q_filter_hz.filter(|&q| q >= 0.5 / h) {
            return fail("controller.q_filter_hz", format!("{q} Hz is at or above Nyquist ({} Hz at a step of {h} s)", 0.5 / h));
        }
        if let Disturbance::Gust { bandwidth, .. } = &self.disturbance {
            if *bandwidth >= nyquist {
                return fail("disturbance.bandwidth", format!("{bandwidth} rad/s is at or above Nyquist ({nyquist:.1} rad/s at a step of {h} s)"));
            }
        }
        let limit = crate::fields::MAX_GAIN_TIMES_STEP / h;
        for (field, g) in
            [("controller.position_gains", c.position_gains), ("controller.attitude_gains", c.attitude_gains), ("controller.yaw_gains", c.yaw_gains)]
        {
            if let Some(k) = g.and_then(|g| g.into_iter().find(|&k| k > limit)) {
                return fail(
                    field,
                    format!(
                        "a gain of {k} 1/s at a step of {h} s is beyond the stable range (at most {} / step = {limit} 1/s)",
                        crate::fields::MAX_GAIN_TIMES_STEP
                    ),
                );
            }
        }
        if let Some(s) = c.shift.and_then(|s| s.into_iter().find(|&s| s as u64 >= steps)) {
            return fail("controller.shift", format!("{s} steps is as long as the trial ({steps} steps) or longer"));
        }
        if let Some(n) = c.norm_optimal_terminal_steps.filter(|&n| u64::from(n) >= steps) {
            return fail("controller.norm_optimal_terminal_steps", format!("{n} steps is as long as the trial ({steps} steps) or longer"));
        }
        // The reference, at up to 10^4 instants spread over the trial and at its end.
        let trajectory = Trajectory { path: self.trajectory.clone(), yaw: self.heading.psi, yaw_rate: self.heading.psi_rate };
        let samples = steps.min(10_000);
        for i in 0..=samples {
            let t = self.timing.duration * i as f64 / samples as f64;
            let r = trajectory.sample(t);
            if let Some(x) = r.position.iter().find(|x| x.is_nan() || x.abs() > crate::fields::WORKSPACE_M) {
                return fail(
                    "trajectory",
                    format!("the reference reaches {x:.3} m at t = {t:.3} s, outside the workspace (+-{} m)", crate::fields::WORKSPACE_M),
                );
            }
            let speed = r.velocity.iter().map(|v| v * v).sum::<f64>().sqrt();
            if speed.is_nan() || speed > crate::fields::MAX_REFERENCE_SPEED {
                return fail(
                    "trajectory",
                    format!("the reference moves at {speed:.3} m/s at t = {t:.3} s, faster than {} m/s", crate::fields::MAX_REFERENCE_SPEED),
                );
            }
        }
        Ok(())
    }

    /// Time is integer nanoseconds: the step must be a whole number of them, the duration a
    /// whole number of steps, and a trial between 1 and MAX_STEPS_PER_TRIAL steps.
    fn validate_timing(&self) -> Check {
        let t = &self.timing;
        positive("timing.duration", t.duration)?;
        positive("timing.step", t.step)?;
        let ns = t.step * 1e9;
        if (ns - ns.round()).abs() > 1e-6 || ns.round() < 1.0 {
            return fail("timing.step", format!("{} s is not a whole number of nanoseconds", t.step));
        }
        let steps = (t.duration / t.step).round();
        if steps < 1.0 {
            return fail("timing.duration", format!("{:?} s is shorter than one step of {:?} s: a trial needs at least one step", t.duration, t.step));
        }
        if steps > MAX_STEPS_PER_TRIAL as f64 {
            return fail(
                "timing.duration",
                format!(
                    "{} s at steps of {} s is {steps:e} steps; a trial has at most {MAX_STEPS_PER_TRIAL} (its records take 96 bytes a step)",
                    t.duration, t.step
                ),
            );
        }
        // Exact in integers: 1000000.0004 s is not a whole number of 1 ms steps.
        let step_ns = ns.round() as u128;
        let duration_ns = t.duration * 1e9;
        let exact = (duration_ns - duration_ns.round()).abs() <= 1e-3 && duration_ns.round() as u128 == steps as u128 * step_ns;
        if !exact {
            return fail("timing.step", format!("{} s does not divide timing.duration = {} s", t.step, t.duration));
        }
        self.validate_physics(steps as u64)
    }

    fn validate_instruments(&self) -> Check {
        let s = &self.sensor;
        for (field, v) in [
            ("sensor.position_noise", s.position_noise),
            ("sensor.velocity_noise", s.velocity_noise),
            ("sensor.attitude_noise", s.attitude_noise),
            ("sensor.rate_noise", s.rate_noise),
        ] {
            finite(field, &[v])?;
            if v < 0.0 {
                return fail(field, format!("a standard deviation is >= 0, got {v}"));
            }
        }
        finite("sensor.position_bias", &s.position_bias)?;
        for (field, d) in [("sensor.delay_steps", s.delay_steps), ("actuator.delay_steps", self.actuator.delay_steps)] {
            if d > MAX_DELAY_STEPS {
                return fail(field, format!("{d} steps; at most {MAX_DELAY_STEPS}"));
            }
        }
        Ok(())
    }

    fn validate_trajectory(&self) -> Check {
        let (field, values): (&str, Vec<f64>) = match &self.trajectory {
            Path::Helix { radius_rate, angular_rate, climb_rate } => ("trajectory", vec![*radius_rate, *angular_rate, *climb_rate]),
            Path::Hover { position } => ("trajectory.position", position.to_vec()),
            Path::Circle { centre, radius, angular_rate } => ("trajectory", [centre.as_slice(), &[*radius, *angular_rate]].concat()),
            Path::Figure8 { amplitude_x, amplitude_y, angular_rate, height } => ("trajectory", vec![*amplitude_x, *amplitude_y, *angular_rate, *height]),
            Path::Step { from, to, time } => ("trajectory", [from.as_slice(), to.as_slice(), &[*time]].concat()),
            Path::Waypoints { points, segment_time } => {
                if points.len() < 2 {
                    return fail("trajectory.points", format!("needs at least 2 waypoints, got {}", points.len()));
                }
                positive("trajectory.segment_time", *segment_time)?;
                ("trajectory.points", points.iter().flatten().copied().collect())
            }
        };
        finite(field, &values)
    }

    /// The FMU model with the `[plant]` overrides applied, which checks names, sizes and ranges
    /// with the FMU's own rules.
    fn plant_model(&self) -> Result<Quadrotor, (String, String)> {
        let mut model = Quadrotor::default();
        for (name, value) in &self.plant.0 {
            let field = format!("plant.{name}");
            if name.starts_with("initial_") {
                return Err((field, "each trial starts where the controller puts it (the reference at t = 0, eq 20): this would be ignored".into()));
            }
            model.set_parameter(name, &value.values()).map_err(|e| (field, e))?;
        }
        // The vehicle must be able to hold itself up, or nothing the controller does can work.
        let p = &model.params;
        let hover = p.hover_rotor_speed();
        if hover.is_nan() || hover >= p.max_rotor_speed {
            let field = ["max_rotor_speed", "mass", "thrust_coefficient", "gravity"]
                .into_iter()
                .find(|k| self.plant.0.contains_key(*k))
                .map_or_else(|| "plant".to_string(), |k| format!("plant.{k}"));
            return Err((
                field,
                format!(
                    "the vehicle cannot hover: it needs {hover:.1} rad/s per rotor (mass {} kg, g {} m/s2, thrust_coefficient {}) but max_rotor_speed is {}",
                    p.mass, p.gravity, p.thrust_coefficient, p.max_rotor_speed
                ),
            ));
        }
        let h = model.internal_step;
        let field = if self.plant.0.contains_key("internal_step") { "plant.internal_step" } else { "timing.step" };
        if h > self.timing.step {
            return Err((
                field.into(),
                format!("the FMU's internal step of {h} s is longer than the step of {} s: it would never be taken whole", self.timing.step),
            ));
        }
        let per_step = (self.timing.step / h).ceil();
        if per_step > quadrotor::model::MAX_INTERNAL_STEPS_PER_DO_STEP as f64 {
            return Err((
                field.into(),
                format!(
                    "a step of {} s is {per_step:e} internal steps of {h} s; the FMU takes at most {} per step",
                    self.timing.step,
                    quadrotor::model::MAX_INTERNAL_STEPS_PER_DO_STEP
                ),
            ));
        }
        let per_trial = per_step * (self.timing.duration / self.timing.step).round();
        if per_trial > MAX_INTERNAL_STEPS_PER_TRIAL {
            return Err((field.into(), format!("a trial is {per_trial:e} internal steps of {h} s; at most {MAX_INTERNAL_STEPS_PER_TRIAL:e} (use a longer internal_step or a shorter trial)")));
        }
        Ok(model)
    }

    /// The controller's model of the vehicle: the FMU's defaults (Table 1) with
    /// `[controller.model]` applied, checked by the FMU's own rules. Only what the control law
    /// uses may be set: not the integrator's step, not a start state.
    fn controller_model(&self) -> Result<quadrotor::dynamics::Params, (String, String)> {
        let mut model = Quadrotor::default();
        for (name, value) in &self.controller.model.0 {
            let field = format!("controller.model.{name}");
            if name.starts_with("initial_") || name == "internal_step" {
                return Err((field, format!("{name} is the plant's simulation setting, not part of the controller's model of the vehicle")));
            }
            model.set_parameter(name, &value.values()).map_err(|e| (field, e))?;
        }
        Ok(model.params)
    }

    fn validate_controller(&self) -> Check {
        let c = &self.controller;
        let gains = [("controller.position_gains", c.position_gains), ("controller.attitude_gains", c.attitude_gains), ("controller.yaw_gains", c.yaw_gains)];
        for (field, g) in gains {
            if let Some(g) = g {
                positive(field, g[0])?;
                positive(field, g[1])?;
            }
        }
        if let Some(t) = c.max_tilt_deg {
            positive("controller.max_tilt_deg", t)?;
            if t >= 85.0 {
                return fail("controller.max_tilt_deg", format!("must be below 85 degrees, got {t}"));
            }
        }
        if let Some(w) = c.command_filter {
            positive("controller.command_filter", w)?;
        }
        for (field, rates) in [("controller.base_rate", c.base_rate), ("controller.fuzzy_rate", c.fuzzy_rate)] {
            if let Some(r) = rates {
                finite(field, &r)?;
                if let Some(bad) = r.iter().find(|&&x| !(0.0..2.0).contains(&x)) {
                    return fail(field, format!("rates must be in [0, 2) (eq 19), got {bad}"));
                }
            }
        }
        if let (Some(b), Some(f)) = (c.base_rate, c.fuzzy_rate) {
            if let Some(i) = (0..6).find(|&i| b[i] + f[i] >= 2.0) {
                return fail("controller.fuzzy_rate", format!("base + fuzzy rate of channel {i} reaches {} >= 2 (eq 19)", b[i] + f[i]));
            }
        }
        if let Some(sets) = &c.fuzzy_sets {
            sets.check().map_err(|e| ("controller.fuzzy_sets".to_string(), e))?;
        }
        if let Some(q) = c.q_filter_hz {
            finite("controller.q_filter_hz", &[q])?;
            if q < 0.0 {
                return fail("controller.q_filter_hz", "must be >= 0 (0 switches the filter off)");
            }
        }
        // Settings the scheme never reads would be ignored: refuse them instead.
        if let Some(r) = c.later_rate {
            finite("controller.later_rate", &[r])?;
            if !(0.0..=1.0).contains(&r) {
                return fail("controller.later_rate", format!("scales the rates after the fast updates: in [0, 1], got {r}"));
            }
        }
        let learns = [
            ("base_rate", c.base_rate.is_some()),
            ("q_filter_hz", c.q_filter_hz.is_some()),
            ("shift", c.shift.is_some()),
            ("fast_updates", c.fast_updates.is_some()),
            ("later_rate", c.later_rate.is_some()),
            ("sensor_delay_steps", c.sensor_delay_steps.is_some()),
            ("estimate_actuator_delay", c.estimate_actuator_delay.is_some()),
        ];
        if let Some(w) = c.norm_optimal_weight {
            positive("controller.norm_optimal_weight", w)?;
        }
        if let Some(w) = c.norm_optimal_terminal_weight {
            if !(w.is_finite() && (1.0..=1e6).contains(&w)) {
                return fail("controller.norm_optimal_terminal_weight", format!("{w}: want a weight in [1, 1e6] (1: as every other sample)"));
            }
        }

        if let Some(d) = c.sensor_delay_steps {
            if d > MAX_DELAY_STEPS {
                return fail("controller.sensor_delay_steps", format!("{d} steps; at most {MAX_DELAY_STEPS}"));
            }
        }
        if let Some(e) = &c.estimator {
            // The same call the controller makes: what passes here builds there.
            quadhil_controller::estimator::AxisFilter::new(e, self.timing.step).map_err(|m| ("controller.estimator".to_string(), m))?;
        }
        let fuzzy = [
            ("fuzzy_rate", c.fuzzy_rate.is_some()),
            ("defuzzification", c.defuzzification.is_some()),
            ("fuzzy_sets", c.fuzzy_sets.is_some()),
            ("fuzzy_law", c.fuzzy_law.is_some()),
        ];
        let pid_type = [("error_rate", c.error_rate.is_some())];
        let norm_optimal = [
            ("norm_optimal_weight", c.norm_optimal_weight.is_some()),
            ("norm_optimal_terminal_weight", c.norm_optimal_terminal_weight.is_some()),
            ("norm_optimal_terminal_steps", c.norm_optimal_terminal_steps.is_some()),
        ];
        let set = |keys: &[(&'static str, bool)]| -> Vec<&'static str> { keys.iter().filter(|(_, set)| *set).map(|(k, _)| *k).collect() };
        let unused: Vec<&str> = match c.scheme {
            Scheme::Backstepping => [set(&learns), set(&fuzzy), set(&pid_type), set(&norm_optimal)].concat(),
            Scheme::PidIlc => [set(&fuzzy), set(&norm_optimal)].concat(),
            Scheme::FuzzyPidIlc => set(&norm_optimal),
            Scheme::NormOptimalIlc => [set(&fuzzy), set(&pid_type)].concat(),
        };
        if let Some(k) = unused.first() {
            return fail(&format!("controller.{k}"), format!("has no effect with scheme = \"{}\"", serde_name(&c.scheme)));
        }
        Ok(())
    }
}

fn serde_name<T: serde::Serialize>(v: &T) -> String {
    toml::Value::try_from(v).ok().and_then(|t| t.as_str().map(str::to_string)).unwrap_or_default()
}

/// A checked scenario and the runtime pieces it configures, built once.
#[derive(Clone, Debug)]
pub struct Setup {
    /// The scenario as resolved (overrides applied): what a run directory keeps and what the
    /// launcher hands to its nodes.
    pub scenario: Scenario,
    pub steps: usize,
    pub step_ns: u64,
    pub plant: Quadrotor,
    pub inner: InnerLoopConfig,
    pub learning: LearningConfig,
    pub trajectory: Trajectory,
    /// The trajectory at every step of a trial: what the controller follows and the trial is
    /// judged against (the plant's plan sends it to a controller of another process).
    pub reference: ReferenceTable,
}

impl Setup {
    /// Reads, parses and checks a scenario file with `overrides` applied.
    /// Only regular files of at most MAX_FILE_BYTES are read: a FIFO or a device is refused
    /// before it can block or exhaust memory.
    pub fn load(path: &FilePath, overrides: &Overrides) -> Result<Setup, ScenarioError> {
        use std::io::Read;
        let origin = path.display().to_string();
        let io = |message: String| ScenarioError::Io { file: origin.clone(), message };
        let meta = std::fs::metadata(path).map_err(|e| io(e.to_string()))?;
        if !meta.is_file() {
            return Err(io("not a regular file (a scenario is a TOML file)".into()));
        }
        if meta.len() > MAX_FILE_BYTES {
            return Err(io(format!("{} bytes; a scenario file is at most {MAX_FILE_BYTES}", meta.len())));
        }
        let mut text = String::new();
        let file = std::fs::File::open(path).map_err(|e| io(e.to_string()))?;
        file.take(MAX_FILE_BYTES + 1).read_to_string(&mut text).map_err(|e| io(e.to_string()))?;
        if text.len() as u64 > MAX_FILE_BYTES {
            return Err(io(format!("grew past {MAX_FILE_BYTES} bytes while being read")));
        }
        Setup::parse(&text, &origin, overrides)
    }

    /// Parses and checks `text`; `origin` names the file in errors.
    pub fn parse(text: &str, origin: &str, overrides: &Overrides) -> Result<Setup, ScenarioError> {
        // The numbers are checked on the file as written first: a NaN seed or a fractional
        // iteration count is refused with its field named (serde would lose where it was).
        let raw: toml::Table = toml::from_str(text).map_err(|e| ScenarioError::parse(origin, text, &e))?;
        crate::fields::check_ranges(&toml::Value::Table(raw)).map_err(|(field, message)| ScenarioError::invalid(origin, text, &field, message))?;
        let mut scenario: Scenario = toml::from_str(text).map_err(|e| ScenarioError::parse(origin, text, &e))?;
        overrides.apply(&mut scenario);
        Setup::from_scenario(scenario).map_err(|(field, message)| ScenarioError::invalid(origin, text, &field, message))
    }

    /// Checks a scenario made or changed in code (every value once) and builds its pieces.
    pub fn from_scenario(scenario: Scenario) -> Result<Setup, (String, String)> {
        scenario.validate()?;
        let plant = scenario.plant_model()?;
        let c = &scenario.controller;
        let nominal = scenario.controller_model()?;
        let mut inner = InnerLoopConfig { nominal, ..InnerLoopConfig::default() };
        if let Some(g) = c.position_gains {
            inner.gains[..3].fill(g);
        }
        if let Some(g) = c.yaw_gains {
            inner.gains[3] = g;
        }
        if let Some(g) = c.attitude_gains {
            inner.gains[4..].fill(g);
        }
        if let Some(t) = c.max_tilt_deg {
            inner.max_tilt = t.to_radians();
        }
        if let Some(w) = c.command_filter {
            inner.command_filter_bandwidth = w;
        }
        let mut learning = LearningConfig { scheme: c.scheme, ..LearningConfig::default() };
        if let Some(r) = c.base_rate {
            learning.base_rate = r;
        }
        if let Some(r) = c.fuzzy_rate {
            learning.fuzzy_rate = r;
        }
        if let Some(q) = c.q_filter_hz {
            learning.q_filter_hz = (q > 0.0).then_some(q);
        }
        if let Some(d) = c.defuzzification {
            learning.defuzzification = d;
        }
        if let Some(sets) = c.fuzzy_sets {
            learning.fuzzy_sets = sets;
        }
        if let Some(law) = c.fuzzy_law {
            learning.fuzzy_law = law;
        }
        if let Some(t) = c.learned_initial_trim {
            learning.learned_initial_trim = t;
        }
        if let Some(s) = c.shift {
            learning.shift = s;
        }
        if let Some(r) = c.error_rate {
            learning.error_rate = r;
        }
        if let Some(n) = c.fast_updates {
            learning.fast_updates = n;
        }
        if let Some(w) = c.norm_optimal_weight {
            learning.norm_optimal.weight = w;
        }
        if let Some(w) = c.norm_optimal_terminal_weight {
            learning.norm_optimal.terminal_weight = w;
        }
        if let Some(n) = c.norm_optimal_terminal_steps {
            learning.norm_optimal.terminal_steps = n as usize;
        }
        if let Some(r) = c.later_rate {
            learning.later_rate = r;
        }
        if let Some(d) = c.sensor_delay_steps {
            learning.sensor_delay_steps = d;
        }
        if let Some(e) = c.estimate_actuator_delay {
            learning.estimate_actuator_delay = e;
        }
        if let Some(e) = c.estimator {
            learning.estimator = e;
        }
        let t = &scenario.timing;
        let step_ns = (t.step * 1e9).round() as u64;
        let steps = (t.duration / t.step).round() as usize;
        let trajectory = Trajectory { path: scenario.trajectory.clone(), yaw: scenario.heading.psi, yaw_rate: scenario.heading.psi_rate };
        let reference = ReferenceTable::sample(&trajectory, step_ns, steps as u64);
        Ok(Setup { scenario, steps, step_ns, plant, inner, learning, trajectory, reference })
    }

    pub fn timing(&self) -> Timing {
        Timing { step_ns: self.step_ns, steps: self.steps as u64 }
    }

    /// The plant without FMI (mode `direct`), seen through the scenario's instruments.
    pub fn direct_plant(&self) -> Instrumented<DirectPlant> {
        self.instrumented(DirectPlant::new(self.plant.params, self.plant.internal_step, self.scenario.disturbance.wind()))
    }

    /// `plant` seen through the scenario's sensors and actuators.
    pub fn instrumented<P: Plant>(&self, plant: P) -> Instrumented<P> {
        let s = &self.scenario.sensor;
        let sensor = SensorModel {
            seed: s.seed,
            position_noise: s.position_noise,
            velocity_noise: s.velocity_noise,
            attitude_noise: s.attitude_noise,
            rate_noise: s.rate_noise,
            position_bias: s.position_bias,
            delay_steps: s.delay_steps,
        };
        Instrumented::new(plant, sensor, self.scenario.actuator.delay_steps)
    }

    pub fn controller(&self) -> LearningController {
        LearningController::new(self.inner.clone(), self.learning.clone(), self.reference.clone())
    }

    /// FMU parameters to set before each trial, by FMU variable name (the scenario's plant
    /// overrides; a vector quantity such as `inertia` becomes its scalars inertia_x, ...).
    pub fn fmu_parameters(&self) -> Vec<(String, Vec<f64>)> {
        let mut out = Vec::new();
        for (name, value) in &self.scenario.plant.0 {
            let values = value.values();
            let elements = quadrotor::variables::elements(name);
            if elements.len() == values.len() {
                out.extend(elements.iter().zip(&values).map(|(v, x)| (v.name.to_string(), vec![*x])));
            } else {
                // Checked when the scenario was loaded; kept whole so the FMU names the mismatch.
                out.push((name.clone(), values));
            }
        }
        out
    }
}
