//! One FMU instance: the FMI 3.0 state machine, logging, and every argument check that does not
//! need a raw pointer. Each operation returns `Err(message)` and leaves the instance unchanged.

use super::types::{Fmi3InstanceEnvironment, Fmi3LogMessageCallback, Fmi3Status};
use super::Model;
use crate::variables::{Causality, ValueType, Variable};
use std::ffi::CString;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Interface {
    ModelExchange,
    CoSimulation,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    Instantiated,
    Initialization,
    Event,
    ContinuousTime,
    Step,
    Terminated,
    /// After an internal error (a caught panic): only reset, free or restoring a state are allowed.
    Failed,
}

impl Mode {
    fn code(self) -> u8 {
        self as u8
    }

    fn from_code(c: u8) -> Option<Mode> {
        [Mode::Instantiated, Mode::Initialization, Mode::Event, Mode::ContinuousTime, Mode::Step, Mode::Terminated, Mode::Failed]
            .into_iter()
            .find(|m| m.code() == c)
    }
}

pub const LOG_CATEGORIES: &[(&str, &str)] = &[
    ("logEvents", "Mode changes: initialization, steps of Model Exchange event handling, reset, terminate"),
    ("logStatusWarning", "Calls that succeeded with a warning"),
    ("logStatusError", "Calls that failed, with the reason (on by default)"),
];

struct Logger {
    callback: Fmi3LogMessageCallback,
    env: Fmi3InstanceEnvironment,
    logging_on: bool,
    /// Per category of LOG_CATEGORIES: enabled?
    enabled: [bool; 3],
}

impl Logger {
    fn send(&self, instance_name: &str, status: Fmi3Status, category: usize, message: &str) {
        let Some(cb) = self.callback else { return };
        let is_error = matches!(status, Fmi3Status::Error | Fmi3Status::Fatal);
        // Errors are always reported (unless that category was switched off explicitly);
        // everything else only with debug logging on.
        if !(self.enabled[category] && (self.logging_on || is_error)) {
            return;
        }
        let clean = |s: &str| CString::new(s.replace('\0', " ")).unwrap_or_default();
        let cat = clean(LOG_CATEGORIES[category].0);
        let msg = clean(&format!("{instance_name}: {message}"));
        // SAFETY: the host gave us this callback and environment for exactly this use.
        unsafe { cb(self.env, status, cat.as_ptr(), msg.as_ptr()) };
    }
}

/// The part of an instance that an FMU state saves and restores.
#[derive(Clone)]
pub struct Snapshot<M> {
    pub mode: Mode,
    pub time: f64,
    pub stop_time: Option<f64>,
    pub model: M,
}

pub struct Instance<M: Model> {
    pub name: String,
    pub interface: Interface,
    pub mode: Mode,
    pub time: f64,
    pub stop_time: Option<f64>,
    pub model: M,
    logger: Logger,
}

/// Relative tolerance for "the master's time equals ours".
const TIME_TOLERANCE: f64 = 1e-9;

impl<M: Model> Instance<M> {
    pub fn new(
        name: String,
        interface: Interface,
        logging_on: bool,
        callback: Fmi3LogMessageCallback,
        env: Fmi3InstanceEnvironment,
    ) -> Self {
        Instance {
            name,
            interface,
            mode: Mode::Instantiated,
            time: 0.0,
            stop_time: None,
            model: M::default(),
            logger: Logger { callback, env, logging_on, enabled: [true; 3] },
        }
    }

    pub fn log_error(&self, function: &str, message: &str) {
        self.logger.send(&self.name, Fmi3Status::Error, 2, &format!("{function}: {message}"));
    }

    pub fn log_event(&self, message: &str) {
        self.logger.send(&self.name, Fmi3Status::Ok, 0, message);
    }

    pub fn set_debug_logging(&mut self, on: bool, categories: &[String]) -> Result<(), String> {
        let mut enabled = [categories.is_empty(); 3];
        for c in categories {
            let i = LOG_CATEGORIES
                .iter()
                .position(|(n, _)| n == c)
                .ok_or_else(|| format!("unknown log category {c:?}; known: {}", category_names()))?;
            enabled[i] = true;
        }
        if !on && categories.is_empty() {
            // Debug logging off: errors still reach the host.
            enabled = [false, false, true];
        }
        self.logger.logging_on = on;
        self.logger.enabled = enabled;
        Ok(())
    }

    pub fn require(&self, allowed: &[Mode]) -> Result<(), String> {
        if allowed.contains(&self.mode) {
            Ok(())
        } else {
            Err(format!("not allowed in {:?} mode (allowed in: {:?})", self.mode, allowed))
        }
    }

    pub fn require_interface(&self, interface: Interface) -> Result<(), String> {
        if self.interface == interface {
            Ok(())
        } else {
            Err(format!("is a {interface:?} function but this instance was instantiated for {:?}", self.interface))
        }
    }

    fn set_mode(&mut self, mode: Mode) {
        self.log_event(&format!("{:?} -> {:?} at t = {}", self.mode, mode, self.time));
        self.mode = mode;
    }

    // ----- life cycle -----

    pub fn enter_initialization(&mut self, start_time: f64, stop_time: Option<f64>) -> Result<(), String> {
        self.require(&[Mode::Instantiated])?;
        if !start_time.is_finite() {
            return Err(format!("startTime = {start_time} is not finite"));
        }
        if let Some(stop) = stop_time {
            if !(stop.is_finite() && stop >= start_time) {
                return Err(format!("stopTime = {stop} must be finite and >= startTime = {start_time}"));
            }
        }
        let mut model = self.model.clone();
        model.initialize()?;
        self.model = model;
        self.time = start_time;
        self.stop_time = stop_time;
        self.set_mode(Mode::Initialization);
        Ok(())
    }

    pub fn exit_initialization(&mut self) -> Result<(), String> {
        self.require(&[Mode::Initialization])?;
        let mut model = self.model.clone();
        model.initialize()?;
        self.model = model;
        let next = match self.interface {
            Interface::CoSimulation => Mode::Step,
            Interface::ModelExchange => Mode::Event,
        };
        self.set_mode(next);
        Ok(())
    }

    pub fn terminate(&mut self) -> Result<(), String> {
        self.require(&[Mode::Event, Mode::ContinuousTime, Mode::Step])?;
        self.set_mode(Mode::Terminated);
        Ok(())
    }

    pub fn reset(&mut self) {
        self.model = M::default();
        self.time = 0.0;
        self.stop_time = None;
        self.set_mode(Mode::Instantiated);
    }

    // ----- values -----

    /// Looks up value references of one type, checks the total element count against `n_values`.
    fn resolve(vrs: &[u32], value_type: ValueType, n_values: usize) -> Result<Vec<&'static Variable>, String> {
        let mut vars = Vec::with_capacity(vrs.len());
        let mut total = 0;
        for &vr in vrs {
            let var = M::variables()
                .iter()
                .find(|v| v.vr == vr)
                .ok_or_else(|| format!("unknown value reference {vr}"))?;
            if var.value_type != value_type {
                return Err(format!("value reference {vr} ({}) is {:?}, not {value_type:?}", var.name, var.value_type));
            }
            total += var.len;
            vars.push(var);
        }
        if total != n_values {
            return Err(format!("{} value reference(s) need {total} values, nValues = {n_values}", vrs.len()));
        }
        Ok(vars)
    }

    fn require_get(&self) -> Result<(), String> {
        self.require(&[Mode::Initialization, Mode::Event, Mode::ContinuousTime, Mode::Step, Mode::Terminated])
    }

    fn require_settable(&self, var: &Variable) -> Result<(), String> {
        let before_init = matches!(self.mode, Mode::Instantiated | Mode::Initialization);
        let running = matches!(self.mode, Mode::Event | Mode::ContinuousTime | Mode::Step);
        match var.causality {
            Causality::Input if before_init || running => Ok(()),
            Causality::Parameter if before_init => Ok(()),
            Causality::Parameter if running => Err(format!(
                "{} is a fixed parameter: it can only be set before fmi3ExitInitializationMode (mode is {:?})",
                var.name, self.mode
            )),
            Causality::Input | Causality::Parameter => Err(format!("{} cannot be set in {:?} mode", var.name, self.mode)),
            c => Err(format!("{} has causality {c:?} and cannot be set", var.name)),
        }
    }

    pub fn get_float64(&self, vrs: &[u32], values: &mut [f64]) -> Result<(), String> {
        self.require_get()?;
        let mut offset = 0;
        for var in Self::resolve(vrs, ValueType::Float64, values.len())? {
            let out = &mut values[offset..offset + var.len];
            if var.causality == Causality::Independent {
                out[0] = self.time;
            } else {
                self.model.get_float64(var, out)?;
            }
            offset += var.len;
        }
        Ok(())
    }

    pub fn get_boolean(&self, vrs: &[u32], values: &mut [bool]) -> Result<(), String> {
        self.require_get()?;
        let mut offset = 0;
        for var in Self::resolve(vrs, ValueType::Boolean, values.len())? {
            self.model.get_boolean(var, &mut values[offset..offset + var.len])?;
            offset += var.len;
        }
        Ok(())
    }

    /// Sets all or nothing: a bad value anywhere in the call leaves every value as it was.
    pub fn set_float64(&mut self, vrs: &[u32], values: &[f64]) -> Result<(), String> {
        let mut model = self.model.clone();
        let mut offset = 0;
        for var in Self::resolve(vrs, ValueType::Float64, values.len())? {
            self.require_settable(var)?;
            model.set_float64(var, &values[offset..offset + var.len])?;
            offset += var.len;
        }
        self.commit(model)
    }

    pub fn set_boolean(&mut self, vrs: &[u32], values: &[bool]) -> Result<(), String> {
        let mut model = self.model.clone();
        let mut offset = 0;
        for var in Self::resolve(vrs, ValueType::Boolean, values.len())? {
            self.require_settable(var)?;
            model.set_boolean(var, &values[offset..offset + var.len])?;
            offset += var.len;
        }
        self.commit(model)
    }

    fn commit(&mut self, mut model: M) -> Result<(), String> {
        // Before initialization is done the state follows the initial values as they are set.
        if matches!(self.mode, Mode::Instantiated | Mode::Initialization) {
            model.initialize()?;
        }
        self.model = model;
        Ok(())
    }

    /// For the types this model has no variables of: fine with no value references, else an error
    /// that names what the value reference really is.
    pub fn access_other_type(&self, type_name: &str, vrs: &[u32], setting: bool) -> Result<(), String> {
        if !setting {
            self.require_get()?;
        } else {
            self.require(&[Mode::Instantiated, Mode::Initialization, Mode::Event, Mode::ContinuousTime, Mode::Step])?;
        }
        match vrs.first() {
            None => Ok(()),
            Some(&vr) => match M::variables().iter().find(|v| v.vr == vr) {
                Some(v) => Err(format!("value reference {vr} ({}) is {:?}, not {type_name}", v.name, v.value_type)),
                None => Err(format!("unknown value reference {vr} (this model has no {type_name} variables)")),
            },
        }
    }

    // ----- Co-Simulation -----

    pub fn do_step(&mut self, current: f64, step: f64) -> Result<f64, String> {
        self.require_interface(Interface::CoSimulation)?;
        self.require(&[Mode::Step])?;
        if !(current.is_finite() && step.is_finite() && step > 0.0) {
            return Err(format!("currentCommunicationPoint = {current} and communicationStepSize = {step} must be finite, step > 0"));
        }
        if (current - self.time).abs() > TIME_TOLERANCE * self.time.abs().max(1.0) {
            return Err(format!("currentCommunicationPoint = {current} but the FMU is at t = {}", self.time));
        }
        let end = current + step;
        if let Some(stop) = self.stop_time {
            if end > stop + TIME_TOLERANCE * stop.abs().max(1.0) {
                return Err(format!("a step to t = {end} passes stopTime = {stop}"));
            }
        }
        self.model.do_step(step)?;
        self.time = end;
        Ok(end)
    }

    // ----- Model Exchange -----

    pub fn set_time(&mut self, time: f64) -> Result<(), String> {
        self.require_interface(Interface::ModelExchange)?;
        self.require(&[Mode::Event, Mode::ContinuousTime])?;
        if !time.is_finite() {
            return Err(format!("time = {time} is not finite"));
        }
        self.time = time;
        Ok(())
    }

    fn require_states_len(&self, n: usize) -> Result<(), String> {
        if n == M::NUMBER_OF_STATES {
            Ok(())
        } else {
            Err(format!("nContinuousStates = {n}, the model has {}", M::NUMBER_OF_STATES))
        }
    }

    pub fn set_continuous_states(&mut self, x: &[f64]) -> Result<(), String> {
        self.require_interface(Interface::ModelExchange)?;
        self.require(&[Mode::Event, Mode::ContinuousTime])?;
        self.require_states_len(x.len())?;
        let mut model = self.model.clone();
        model.set_continuous_states(x)?;
        self.model = model;
        Ok(())
    }

    fn require_state_read(&self, n: usize) -> Result<(), String> {
        self.require_interface(Interface::ModelExchange)?;
        self.require(&[Mode::Initialization, Mode::Event, Mode::ContinuousTime, Mode::Terminated])?;
        self.require_states_len(n)
    }

    pub fn continuous_states(&self, x: &mut [f64]) -> Result<(), String> {
        self.require_state_read(x.len())?;
        self.model.continuous_states(x)
    }

    pub fn state_derivatives(&self, dx: &mut [f64]) -> Result<(), String> {
        self.require_state_read(dx.len())?;
        self.model.state_derivatives(dx)
    }

    pub fn state_nominals(&self, n: &mut [f64]) -> Result<(), String> {
        self.require_interface(Interface::ModelExchange)?;
        self.require(&[Mode::Instantiated, Mode::Initialization, Mode::Event, Mode::ContinuousTime, Mode::Terminated])?;
        self.require_states_len(n.len())?;
        self.model.state_nominals(n)
    }

    pub fn enter_event_mode(&mut self) -> Result<(), String> {
        self.require_interface(Interface::ModelExchange)?;
        self.require(&[Mode::ContinuousTime])?;
        self.set_mode(Mode::Event);
        Ok(())
    }

    pub fn enter_continuous_time_mode(&mut self) -> Result<(), String> {
        self.require_interface(Interface::ModelExchange)?;
        self.require(&[Mode::Event])?;
        self.set_mode(Mode::ContinuousTime);
        Ok(())
    }

    // ----- FMU state -----

    pub fn snapshot(&self) -> Result<Snapshot<M>, String> {
        if self.mode == Mode::Failed {
            return Err("the instance failed; only reset, free or fmi3SetFMUState are allowed".into());
        }
        Ok(Snapshot { mode: self.mode, time: self.time, stop_time: self.stop_time, model: self.model.clone() })
    }

    pub fn restore(&mut self, s: &Snapshot<M>) {
        self.mode = s.mode;
        self.time = s.time;
        self.stop_time = s.stop_time;
        self.model = s.model.clone();
    }

    /// Layout: magic, format version, interface, mode, time, stop time, then the model's bytes.
    pub fn serialize(&self, s: &Snapshot<M>) -> Vec<u8> {
        let mut out = Vec::with_capacity(64);
        out.extend_from_slice(SERIAL_MAGIC);
        out.extend_from_slice(&SERIAL_VERSION.to_le_bytes());
        out.push(self.interface as u8);
        out.push(s.mode.code());
        out.extend_from_slice(&s.time.to_le_bytes());
        out.push(u8::from(s.stop_time.is_some()));
        out.extend_from_slice(&s.stop_time.unwrap_or(0.0).to_le_bytes());
        s.model.serialize(&mut out);
        out
    }

    pub fn deserialize(&self, bytes: &[u8]) -> Result<Snapshot<M>, String> {
        let header = SERIAL_MAGIC.len() + 4 + 2 + 8 + 1 + 8;
        if bytes.len() < header || &bytes[..SERIAL_MAGIC.len()] != SERIAL_MAGIC {
            return Err("not a serialized state of this FMU (bad magic or too short)".into());
        }
        let mut at = SERIAL_MAGIC.len();
        let version = u32::from_le_bytes([bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]]);
        at += 4;
        if version != SERIAL_VERSION {
            return Err(format!("serialized state format {version}, this FMU reads {SERIAL_VERSION}"));
        }
        if bytes[at] != self.interface as u8 {
            return Err("the state was serialized by an instance of the other interface (ME vs CS)".into());
        }
        let mode = Mode::from_code(bytes[at + 1]).ok_or("serialized state has an unknown mode")?;
        at += 2;
        let f64_at = |i: usize| {
            let mut b = [0u8; 8];
            b.copy_from_slice(&bytes[i..i + 8]);
            f64::from_le_bytes(b)
        };
        let time = f64_at(at);
        let has_stop = bytes[at + 8] == 1;
        let stop = f64_at(at + 9);
        at += 17;
        if !time.is_finite() || (has_stop && !stop.is_finite()) {
            return Err("serialized state holds a non-finite time".into());
        }
        let model = M::deserialize(&bytes[at..])?;
        Ok(Snapshot { mode, time, stop_time: has_stop.then_some(stop), model })
    }
}

const SERIAL_MAGIC: &[u8] = b"QUADHIL-FMU-STATE";
const SERIAL_VERSION: u32 = 1;

fn category_names() -> String {
    LOG_CATEGORIES.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", ")
}
