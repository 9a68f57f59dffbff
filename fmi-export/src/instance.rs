//! One FMU instance: the FMI state machine (3.0, which 2.0's maps onto), logging, value access and FMU states, with every
//! argument check that does not need a raw pointer. Each operation returns `Err(message)` and
//! leaves the instance unchanged.

use crate::description;
use crate::model::{Model, Refusal};
use crate::types::{Fmi2CallbackLogger, Fmi3InstanceEnvironment, Fmi3LogMessageCallback, Fmi3Status};
use crate::variable::{Causality, ValueType, Variable};
use std::ffi::CString;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Interface {
    ModelExchange,
    CoSimulation,
}

impl Interface {
    fn code(self) -> u8 {
        match self {
            Interface::ModelExchange => 0,
            Interface::CoSimulation => 1,
        }
    }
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
    const ALL: [Mode; 7] = [Mode::Instantiated, Mode::Initialization, Mode::Event, Mode::ContinuousTime, Mode::Step, Mode::Terminated, Mode::Failed];

    fn code(self) -> u8 {
        self as u8
    }

    fn from_code(c: u8) -> Option<Mode> {
        Mode::ALL.into_iter().find(|m| m.code() == c)
    }

    /// The modes a saved state of an `interface` instance can hold (a failed instance cannot
    /// be saved, so no state holds Failed).
    fn belongs_to(self, interface: Interface) -> bool {
        match self {
            Mode::Event | Mode::ContinuousTime => interface == Interface::ModelExchange,
            Mode::Step => interface == Interface::CoSimulation,
            Mode::Failed => false,
            Mode::Instantiated | Mode::Initialization | Mode::Terminated => true,
        }
    }
}

pub const LOG_CATEGORIES: &[(&str, &str)] = &[
    ("logEvents", "Mode changes: initialization, steps of Model Exchange event handling, reset, terminate"),
    ("logStatusWarning", "Calls that succeeded with a warning"),
    ("logStatusDiscard", "Steps discarded for a numerical reason (the state is as before the call; on by default)"),
    ("logStatusError", "Calls that failed, with the reason (on by default)"),
];

const EVENTS: usize = 0;
const WARNING: usize = 1;
const DISCARD: usize = 2;
const ERROR: usize = 3;

/// The host's logger, of whichever FMI version instantiated us.
#[derive(Clone, Copy)]
pub enum LogCallback {
    Fmi3(Fmi3LogMessageCallback),
    Fmi2(Fmi2CallbackLogger),
}

struct Logger {
    callback: LogCallback,
    env: Fmi3InstanceEnvironment,
    logging_on: bool,
    /// Per category of LOG_CATEGORIES: enabled?
    enabled: [bool; 4],
}

impl Logger {
    fn send(&self, instance_name: &str, status: Fmi3Status, category: usize, message: &str) {
        let not_ok = matches!(status, Fmi3Status::Warning | Fmi3Status::Discard | Fmi3Status::Error | Fmi3Status::Fatal);
        // Warnings, errors and discards are always reported (unless that category was switched
        // off explicitly); everything else only with debug logging on.
        if !(self.enabled[category] && (self.logging_on || not_ok)) {
            return;
        }
        let clean = |s: &str| CString::new(s.replace('\0', " ")).unwrap_or_default();
        let cat = clean(LOG_CATEGORIES[category].0);
        match self.callback {
            LogCallback::Fmi3(Some(cb)) => {
                let msg = clean(&format!("{instance_name}: {message}"));
                // SAFETY: the host gave us this callback and environment for exactly this use;
                // both strings are NUL-terminated and outlive the call.
                unsafe { cb(self.env, status, cat.as_ptr(), msg.as_ptr()) };
            }
            LogCallback::Fmi2(Some(cb)) => {
                // FMI 2.0's message is a printf format: a literal % must be doubled.
                let msg = clean(&message.replace('%', "%%"));
                let name = clean(instance_name);
                // SAFETY: as above; no variadic arguments are passed, and the format holds no
                // conversion (every % is escaped).
                unsafe { cb(self.env, name.as_ptr(), status, cat.as_ptr(), msg.as_ptr()) };
            }
            LogCallback::Fmi3(None) | LogCallback::Fmi2(None) => {}
        }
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

/// A Rust type an fmi3Get/Set function moves: which FMI type it is and how the model reads and
/// writes it. The model implements Float64 and Boolean access; other types are refused (a model
/// that declares none of them never gets here: value references of other types fail to resolve).
pub trait FmiValue: Copy + 'static {
    const VALUE_TYPE: ValueType;

    fn get<M: Model>(_model: &M, var: &Variable<M::Key>, _out: &mut [Self]) -> Result<(), String> {
        Err(format!("{}: {} access is not implemented by this model", var.name, Self::VALUE_TYPE.xml_name()))
    }

    fn set<M: Model>(_model: &mut M, var: &Variable<M::Key>, _values: &[Self]) -> Result<(), String> {
        Err(format!("{}: {} access is not implemented by this model", var.name, Self::VALUE_TYPE.xml_name()))
    }

    /// The independent variable's value as this type, if it is this type.
    fn from_time(_t: f64) -> Option<Self> {
        None
    }

    /// The declared range of `var`, checked on every set (Float64 only).
    fn check_range<K: Copy + PartialEq>(_var: &Variable<K>, _values: &[Self]) -> Result<(), String> {
        Ok(())
    }

    /// Whether a value read from the model may be handed out (Float64: finite only).
    fn is_finite(self) -> bool {
        true
    }
}

impl FmiValue for f64 {
    const VALUE_TYPE: ValueType = ValueType::Float64;

    fn get<M: Model>(model: &M, var: &Variable<M::Key>, out: &mut [f64]) -> Result<(), String> {
        model.get_float64(var, out)
    }

    fn set<M: Model>(model: &mut M, var: &Variable<M::Key>, values: &[f64]) -> Result<(), String> {
        model.set_float64(var, values)
    }

    fn is_finite(self) -> bool {
        f64::is_finite(self)
    }

    fn from_time(t: f64) -> Option<f64> {
        Some(t)
    }

    fn check_range<K: Copy + PartialEq>(var: &Variable<K>, values: &[f64]) -> Result<(), String> {
        var.check_range(values)
    }
}

impl FmiValue for bool {
    const VALUE_TYPE: ValueType = ValueType::Boolean;

    fn get<M: Model>(model: &M, var: &Variable<M::Key>, out: &mut [bool]) -> Result<(), String> {
        model.get_boolean(var, out)
    }

    fn set<M: Model>(model: &mut M, var: &Variable<M::Key>, values: &[bool]) -> Result<(), String> {
        model.set_boolean(var, values)
    }
}

macro_rules! unsupported_values {
    ($($t:ty => $v:ident),*) => {$(
        impl FmiValue for $t {
            const VALUE_TYPE: ValueType = ValueType::$v;
        }
    )*};
}

unsupported_values!(f32 => Float32, i8 => Int8, u8 => UInt8, i16 => Int16, u16 => UInt16, i32 => Int32, u32 => UInt32, i64 => Int64, u64 => UInt64);

pub struct Instance<M: Model> {
    pub name: String,
    pub interface: Interface,
    pub mode: Mode,
    pub time: f64,
    pub stop_time: Option<f64>,
    pub model: M,
    logger: Logger,
    /// FMI 2.0's fmi2SetupExperiment: start time and stop time, applied when initialization starts.
    pub experiment: (f64, Option<f64>),
    /// The model's warning was logged (once per instance, until reset).
    warned: bool,
    /// The current call logged a warning: it returns Warning instead of OK.
    warning_raised: bool,
    /// Table position by value reference (NO_VARIABLE where none or not indexed), for the value
    /// references below MAX_INDEXED_VR; others are searched for.
    by_vr: Vec<u16>,
    /// Made by fmi2Instantiate: its modelDescription.xml has no independent variable, so
    /// that value reference is unknown to it.
    fmi2: bool,
}

const NO_VARIABLE: u16 = u16::MAX;
/// Value references indexed per instance: a model's table numbers them densely, and an index
/// of this many entries costs 8 KB at most.
const MAX_INDEXED_VR: u32 = 4096;

fn vr_index<K>(table: &[Variable<K>], fmi2: bool) -> Vec<u16> {
    let top = table.iter().map(|v| v.vr).filter(|&vr| vr < MAX_INDEXED_VR).max().map_or(0, |m| m as usize + 1);
    let mut index = vec![NO_VARIABLE; top];
    // First wins, as the search would (rev: earlier rows overwrite later ones); a position that
    // does not fit stays NO_VARIABLE and is searched for.
    // FMI 2.0 instances leave the independent variable out (their XML has none): its value
    // reference stays NO_VARIABLE, and the search refuses it too.
    for (i, v) in table.iter().enumerate().rev().filter(|(_, v)| !(fmi2 && v.causality == Causality::Independent)) {
        if let (Some(slot), Ok(i)) = (index.get_mut(v.vr as usize), u16::try_from(i)) {
            if i != NO_VARIABLE {
                *slot = i;
            }
        }
    }
    index
}

/// Relative tolerance for "the master's time equals ours".
const TIME_TOLERANCE: f64 = 1e-9;

impl<M: Model> Instance<M> {
    pub fn new(name: String, interface: Interface, logging_on: bool, callback: LogCallback, env: Fmi3InstanceEnvironment) -> Self {
        let fmi2 = matches!(callback, LogCallback::Fmi2(_));
        Instance {
            name,
            interface,
            mode: Mode::Instantiated,
            time: 0.0,
            stop_time: None,
            model: M::default(),
            logger: Logger { callback, env, logging_on, enabled: [true; 4] },
            experiment: (0.0, None),
            warned: false,
            warning_raised: false,
            by_vr: vr_index(M::variables(), fmi2),
            fmi2,
        }
    }

    /// Whether the call that just ran logged a warning (and so returns Warning); clears it.
    pub fn take_warning(&mut self) -> bool {
        std::mem::take(&mut self.warning_raised)
    }

    /// Re-evaluates the model's discrete variables and logs its warning the first time it has one.
    fn update_discrete(&mut self) {
        self.model.update_discrete_states();
        if self.warned {
            return;
        }
        if let Some(message) = self.model.warning() {
            self.logger.send(&self.name, Fmi3Status::Warning, WARNING, &format!("at t = {}: {message}", self.time));
            self.warned = true;
            self.warning_raised = true;
        }
    }

    pub fn log_error(&self, function: &str, message: &str) {
        self.logger.send(&self.name, Fmi3Status::Error, ERROR, &format!("{function}: {message}"));
    }

    pub fn log_discard(&self, function: &str, message: &str) {
        self.logger.send(&self.name, Fmi3Status::Discard, DISCARD, &format!("{function}: {message}"));
    }

    pub fn log_event(&self, message: &str) {
        self.logger.send(&self.name, Fmi3Status::Ok, EVENTS, message);
    }

    pub fn set_debug_logging(&mut self, on: bool, categories: &[String]) -> Result<(), String> {
        let mut enabled = [categories.is_empty(); 4];
        for c in categories {
            let i = LOG_CATEGORIES.iter().position(|(n, _)| n == c).ok_or_else(|| format!("unknown log category {c:?}; known: {}", category_names()))?;
            enabled[i] = true;
        }
        if !on && categories.is_empty() {
            // Debug logging off: warnings, discards and errors still reach the host.
            enabled = [false, true, true, true];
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
        self.update_discrete();
        self.set_mode(Mode::Initialization);
        Ok(())
    }

    pub fn exit_initialization(&mut self) -> Result<(), String> {
        self.require(&[Mode::Initialization])?;
        let mut model = self.model.clone();
        model.initialize()?;
        self.model = model;
        self.update_discrete();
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
        self.experiment = (0.0, None);
        self.warned = false;
        self.set_mode(Mode::Instantiated);
    }

    // ----- values -----

    /// The variable of value reference `vr`: by the instance's index, else by a search.
    fn variable(&self, vr: u32) -> Option<&'static Variable<M::Key>> {
        let table = M::variables();
        match self.by_vr.get(vr as usize) {
            Some(&i) if i != NO_VARIABLE => table.get(usize::from(i)),
            // Not indexed (or unknown, which only an error path asks): search.
            _ => table.iter().find(|v| v.vr == vr && self.declares(v)),
        }
    }

    /// Whether this instance's modelDescription.xml declares `v` (FMI 2.0's has no time).
    fn declares(&self, v: &Variable<M::Key>) -> bool {
        !(self.fmi2 && v.causality == Causality::Independent)
    }

    /// Checks value references of one type against `n_values` (their total element count);
    /// the variables are then visited with `each` (no allocation: every step of a run comes here).
    fn resolve(&self, vrs: &[u32], value_type: ValueType, n_values: usize) -> Result<(), String> {
        let mut total = 0usize;
        for &vr in vrs {
            total += self.typed(vr, value_type)?.len;
        }
        if total != n_values {
            return Err(format!("{} value reference(s) need {total} values, nValues = {n_values}", vrs.len()));
        }
        Ok(())
    }

    /// The variables of checked value references (`resolve` first).
    fn each<'v>(&'v self, vrs: &'v [u32]) -> impl Iterator<Item = &'static Variable<M::Key>> + 'v {
        vrs.iter().filter_map(|&vr| self.variable(vr))
    }

    fn require_get(&self) -> Result<(), String> {
        self.require(&[Mode::Initialization, Mode::Event, Mode::ContinuousTime, Mode::Step, Mode::Terminated])
    }

    fn require_settable(&self, var: &Variable<M::Key>) -> Result<(), String> {
        let before_init = matches!(self.mode, Mode::Instantiated | Mode::Initialization);
        let running = matches!(self.mode, Mode::Event | Mode::ContinuousTime | Mode::Step);
        match var.causality {
            Causality::Input if before_init || running => Ok(()),
            Causality::Parameter if before_init => Ok(()),
            Causality::Parameter if running => {
                Err(format!("{} is a fixed parameter: it can only be set before fmi3ExitInitializationMode (mode is {:?})", var.name, self.mode))
            }
            Causality::Input | Causality::Parameter => Err(format!("{} cannot be set in {:?} mode", var.name, self.mode)),
            c => Err(format!("{} has causality {c:?} and cannot be set", var.name)),
        }
    }

    /// The variable of `vr`, if it is of `value_type`.
    fn typed(&self, vr: u32, value_type: ValueType) -> Result<&'static Variable<M::Key>, String> {
        let var = self.variable(vr).ok_or_else(|| format!("unknown value reference {vr}"))?;
        if var.value_type != value_type {
            return Err(format!("value reference {vr} ({}) is {}, not {}", var.name, var.value_type.xml_name(), value_type.xml_name()));
        }
        Ok(var)
    }

    /// One pass over the value references (every step of a run reads the outputs): what is
    /// written before an error is left to the caller, which the error tells to ignore it.
    ///
    /// A non-finite value is discarded (fmi3Discard / fmi2Discard), not handed out: the model
    /// was evaluated outside its domain, which the importer can still back out of.
    pub fn get<T: FmiValue>(&self, vrs: &[u32], values: &mut [T]) -> Result<(), Refusal> {
        self.require_get()?;
        let mut offset = 0;
        for &vr in vrs {
            let var = self.typed(vr, T::VALUE_TYPE)?;
            // Too few values: `resolve` counts them all and says so.
            let Some(out) = values.get_mut(offset..offset + var.len) else {
                return Ok(self.resolve(vrs, T::VALUE_TYPE, values.len())?);
            };
            if var.causality == Causality::Independent {
                out[0] = T::from_time(self.time).ok_or_else(|| format!("{} is the independent variable", var.name))?;
            } else {
                T::get(&self.model, var, out)?;
                if let Some(v) = out.iter().position(|v| !v.is_finite()) {
                    let element = if var.len > 1 { format!("[{v}]") } else { String::new() };
                    return Err(Refusal::Discard(format!("{}{element} is not finite at t = {}: the model is outside its domain", var.name, self.time)));
                }
            }
            offset += var.len;
        }
        if offset != values.len() {
            return Ok(self.resolve(vrs, T::VALUE_TYPE, values.len())?);
        }
        Ok(())
    }

    /// Sets all or nothing: a bad value anywhere in the call leaves every value as it was.
    pub fn set<T: FmiValue>(&mut self, vrs: &[u32], values: &[T]) -> Result<(), String> {
        self.resolve(vrs, T::VALUE_TYPE, values.len())?;
        let mut model = self.model.clone();
        let mut offset = 0;
        for var in self.each(vrs) {
            self.require_settable(var)?;
            let these = &values[offset..offset + var.len];
            // The model's own checks first (their messages say why), then the declared range.
            T::set(&mut model, var, these)?;
            T::check_range(var, these)?;
            offset += var.len;
        }
        self.commit(model)
    }

    fn commit(&mut self, mut model: M) -> Result<(), String> {
        // Before initialization is done the state follows the initial values as they are set.
        let initializing = matches!(self.mode, Mode::Instantiated | Mode::Initialization);
        if initializing {
            model.initialize()?;
        }
        self.model = model;
        // Discrete variables change only at events: in Co-Simulation every communication point
        // is one; in Model Exchange they wait for the event update.
        if initializing || self.interface == Interface::CoSimulation {
            self.update_discrete();
        }
        Ok(())
    }

    /// String, Binary and Clock access, which no model of this layer has: fine with no value
    /// references, else an error that names what the value reference really is.
    pub fn access_other_type(&self, value_type: ValueType, vrs: &[u32], setting: bool) -> Result<(), String> {
        if setting {
            self.require(&[Mode::Instantiated, Mode::Initialization, Mode::Event, Mode::ContinuousTime, Mode::Step])?;
        } else {
            self.require_get()?;
        }
        match vrs.first() {
            None => Ok(()),
            Some(&vr) => match self.variable(vr) {
                Some(v) => Err(format!("value reference {vr} ({}) is {}, not {}", v.name, v.value_type.xml_name(), value_type.xml_name())),
                None => Err(format!("unknown value reference {vr} (this model has no {} variables)", value_type.xml_name())),
            },
        }
    }

    // ----- Co-Simulation -----

    pub fn do_step(&mut self, current: f64, step: f64) -> Result<f64, Refusal> {
        let end = self.check_step(current, step)?;
        self.model.do_step(step)?;
        self.time = end;
        self.update_discrete();
        Ok(end)
    }

    /// Everything fmi3DoStep checks before the model steps; the step's end time.
    fn check_step(&self, current: f64, step: f64) -> Result<f64, String> {
        self.require_interface(Interface::CoSimulation)?;
        self.require(&[Mode::Step])?;
        if !(current.is_finite() && step.is_finite() && step > 0.0) {
            return Err(format!("currentCommunicationPoint = {current} and communicationStepSize = {step} must be finite, step > 0"));
        }
        if (current - self.time).abs() > TIME_TOLERANCE * self.time.abs().max(1.0) {
            return Err(format!("currentCommunicationPoint = {current} but the FMU is at t = {}", self.time));
        }
        if !M::CAPABILITIES.can_handle_variable_communication_step_size {
            if let Some(h) = self.model.fixed_internal_step() {
                if (step - h).abs() > TIME_TOLERANCE * h {
                    return Err(format!("communicationStepSize = {step}: this FMU only steps by {h} (canHandleVariableCommunicationStepSize = false)"));
                }
            }
        }
        let end = current + step;
        if let Some(stop) = self.stop_time {
            if end > stop + TIME_TOLERANCE * stop.abs().max(1.0) {
                return Err(format!("a step to t = {end} passes stopTime = {stop}"));
            }
        }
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
        // Both standards allow it in Continuous-Time Mode only (Event Mode changes states
        // through the event update, not from outside).
        self.require(&[Mode::ContinuousTime])?;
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

    /// Non-finite derivatives are discarded, not returned: the state is outside the model's
    /// domain, which FMI's fmi3Discard / fmi2Discard tells an integrator (retry with a smaller
    /// step) where an OK would hand it inf or NaN.
    pub fn state_derivatives(&self, dx: &mut [f64]) -> Result<(), Refusal> {
        self.require_state_read(dx.len())?;
        self.model.state_derivatives(dx)?;
        if let Some((i, v)) = dx.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(Refusal::Discard(format!(
                "the derivative of continuous state {i} is {v} at t = {}: the state is outside the model's domain",
                self.time
            )));
        }
        Ok(())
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

    /// Model Exchange event update: the discrete variables take their new values.
    pub fn update_discrete_states(&mut self) -> Result<(), String> {
        self.require_interface(Interface::ModelExchange)?;
        self.require(&[Mode::Event])?;
        self.update_discrete();
        Ok(())
    }

    pub fn number_of_event_indicators() -> usize {
        M::variables().iter().filter(|v| v.event_indicator).count()
    }

    pub fn event_indicators(&self, z: &mut [f64]) -> Result<(), Refusal> {
        self.require_interface(Interface::ModelExchange)?;
        self.require(&[Mode::Initialization, Mode::Event, Mode::ContinuousTime, Mode::Terminated])?;
        let n = Self::number_of_event_indicators();
        if z.len() != n {
            return Err(format!("nEventIndicators = {}, the model has {n}", z.len()).into());
        }
        for (slot, var) in z.iter_mut().zip(M::variables().iter().filter(|v| v.event_indicator)) {
            self.model.get_float64(var, std::slice::from_mut(slot))?;
            if !slot.is_finite() {
                return Err(Refusal::Discard(format!("event indicator {} is {slot} at t = {}: the model is outside its domain", var.name, self.time)));
            }
        }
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

    /// Layout: the layer's magic, its format version, the instantiation token (so a state of
    /// another model or another build of this one is refused), interface, mode, time, stop time,
    /// then the model's bytes.
    pub fn serialize(&self, s: &Snapshot<M>) -> Vec<u8> {
        let token = description::instantiation_token::<M>();
        let mut out = Vec::with_capacity(128);
        out.extend_from_slice(SERIAL_MAGIC);
        out.extend_from_slice(&SERIAL_VERSION.to_le_bytes());
        out.extend_from_slice(&(token.len() as u32).to_le_bytes());
        out.extend_from_slice(token.as_bytes());
        out.push(self.interface.code());
        out.push(s.mode.code());
        out.extend_from_slice(&s.time.to_le_bytes());
        out.push(u8::from(s.stop_time.is_some()));
        out.extend_from_slice(&s.stop_time.unwrap_or(0.0).to_le_bytes());
        s.model.serialize(&mut out);
        out
    }

    pub fn deserialize(&self, bytes: &[u8]) -> Result<Snapshot<M>, String> {
        let mut r = Reader { bytes, at: 0 };
        if r.take(SERIAL_MAGIC.len()).ok() != Some(SERIAL_MAGIC) {
            return Err("not a serialized FMU state of this layer (bad magic or too short)".into());
        }
        let version = r.u32()?;
        if version != SERIAL_VERSION {
            return Err(format!("serialized state format {version}, this FMU reads {SERIAL_VERSION}"));
        }
        let token_len = r.u32()? as usize;
        let token = r.take(token_len)?;
        if token != description::instantiation_token::<M>().as_bytes() {
            return Err("the state was serialized by another FMU (or another build of this one): instantiation tokens differ".into());
        }
        if r.u8()? != self.interface.code() {
            return Err("the state was serialized by an instance of the other interface (ME vs CS)".into());
        }
        let mode = Mode::from_code(r.u8()?).ok_or("serialized state has an unknown mode")?;
        if !mode.belongs_to(self.interface) {
            return Err(format!("serialized state is in {mode:?} mode, which a {:?} instance cannot be in", self.interface));
        }
        let time = r.f64()?;
        let stop_flag = r.u8()?;
        let stop = r.f64()?;
        if stop_flag > 1 {
            return Err(format!("serialized state has a stop-time flag of {stop_flag}"));
        }
        let stop_time = (stop_flag == 1).then_some(stop);
        if !time.is_finite() || stop_time.is_some_and(|s| !(s.is_finite() && s >= time)) {
            return Err(format!("serialized state holds an impossible time (t = {time}, stop = {stop_time:?})"));
        }
        let model = M::deserialize(&bytes[r.at..])?;
        Ok(Snapshot { mode, time, stop_time, model })
    }
}

/// Bounds-checked little-endian reading of a serialized state.
struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], String> {
        let end = self.at.checked_add(n).filter(|&e| e <= self.bytes.len()).ok_or("serialized state is too short")?;
        let s = &self.bytes[self.at..end];
        self.at = end;
        Ok(s)
    }

    fn u8(&mut self) -> Result<u8, String> {
        Ok(self.take(1)?[0])
    }

    fn u32(&mut self) -> Result<u32, String> {
        let b = self.take(4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    fn f64(&mut self) -> Result<f64, String> {
        let b = self.take(8)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(f64::from_le_bytes(a))
    }
}

/// The layer's own magic: states of models exported by it start with this, then the token.
const SERIAL_MAGIC: &[u8] = b"FMI-EXPORT-STATE";
const SERIAL_VERSION: u32 = 1;

fn category_names() -> String {
    LOG_CATEGORIES.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", ")
}
