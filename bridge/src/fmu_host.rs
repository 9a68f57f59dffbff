//! Hosts an FMI 3 Co-Simulation FMU with the `fmi` crate: load from the .fmu, instantiate, set
//! parameters, reset between trials, step, read outputs. Works with any FMU whose variables it is
//! told (`FmuVariables`); the defaults are quadrotor.fmu's, named by the plant's output record.

use fmi::fmi3::import::Fmi3Import;
use fmi::fmi3::instance::InstanceCS;
use fmi::fmi3::{CoSimulation, Common, Fmi3Model, GetSet};
use fmi::schema::fmi3::{AbstractVariableTrait, ArrayableVariableTrait, Variable};
use fmi::traits::FmiImport;
use quadhil_sim::{Plant, RunError, Sample};
use quadrotor::disturbance::Wind;
use quadrotor::outputs::PlantOutputs;
use std::path::{Path, PathBuf};

/// What hosting an FMU can fail at (all of them end a run as `Exit::Other`).
#[derive(Debug)]
pub enum HostError {
    /// quadrotor.fmu could not be packaged or found.
    Package(String),
    /// The FMU could not be loaded or instantiated.
    Load(String),
    /// A variable the plant needs is missing or not what it must be.
    Variable(String),
    /// An FMI call failed (the FMU's own message with it, if it logged one).
    Call(String),
}

impl std::fmt::Display for HostError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            HostError::Package(e) | HostError::Load(e) | HostError::Variable(e) | HostError::Call(e) => f.write_str(e),
        }
    }
}

impl std::error::Error for HostError {}

impl From<HostError> for RunError {
    fn from(e: HostError) -> RunError {
        RunError::other(e.to_string())
    }
}

/// Names of the FMU variables the lockstep exchanges.
#[derive(Clone, Debug, PartialEq)]
pub struct FmuVariables {
    /// Inputs that take the 4 rotor speed commands, in order (arrays allowed).
    pub commands: Vec<String>,
    /// Inputs that take the 3 world-frame disturbance force components.
    pub disturbance: Vec<String>,
    /// Outputs that make up the plant's output record, in order.
    pub outputs: Vec<String>,
    /// Parameters that take the trial's start state (the same record), in order.
    pub initial_state: Vec<String>,
}

impl Default for FmuVariables {
    fn default() -> Self {
        let s = |v: &[&str]| v.iter().map(|x| x.to_string()).collect();
        FmuVariables {
            commands: s(&["rotor_speed_command_1", "rotor_speed_command_2", "rotor_speed_command_3", "rotor_speed_command_4"]),
            disturbance: s(&["wind_force_x", "wind_force_y", "wind_force_z"]),
            outputs: PlantOutputs::fmu_outputs().map(str::to_string).collect(),
            initial_state: PlantOutputs::fmu_initials().map(str::to_string).collect(),
        }
    }
}

/// Value references and total element count of a list of variable names.
#[derive(Clone, Debug)]
struct Resolved {
    vrs: Vec<u32>,
    len: usize,
}

pub struct FmuPlant {
    // The instance borrows the library the import loaded: drop it first.
    instance: InstanceCS,
    _import: Fmi3Import,
    commands: Resolved,
    disturbance: Resolved,
    outputs: Resolved,
    initial_state: Resolved,
    parameters: Vec<(Resolved, Vec<f64>)>,
    inputs: Vec<f64>,
    vrs_inputs: Vec<u32>,
    /// The disturbance the plant feeds its wind inputs with.
    wind: Wind,
}

fn element_count(v: &Variable) -> usize {
    let dims: &[fmi::schema::fmi3::Dimension] = match v {
        Variable::Float64(f) => f.dimensions(),
        _ => &[],
    };
    dims.iter().map(|d| d.as_fixed().unwrap_or(1) as usize).product::<usize>().max(1)
}

fn resolve(import: &Fmi3Import, names: &[String], want: Option<usize>, what: &str) -> Result<Resolved, HostError> {
    let vars = &import.model_description().model_variables;
    let mut vrs = Vec::new();
    let mut len = 0;
    for n in names {
        let var = vars
            .variables
            .iter()
            .find(|v| var_name(v) == n)
            .ok_or_else(|| HostError::Variable(format!("the FMU has no variable {n:?} (wanted for {what})")))?;
        if !matches!(var, Variable::Float64(_)) {
            return Err(HostError::Variable(format!("FMU variable {n:?} ({what}) is not Float64")));
        }
        vrs.push(var_vr(var));
        len += element_count(var);
    }
    if let Some(w) = want.filter(|&w| w != len) {
        return Err(HostError::Variable(format!("{what}: the FMU variables {names:?} have {len} elements, the protocol needs {w}")));
    }
    Ok(Resolved { vrs, len })
}

fn var_name(v: &Variable) -> &str {
    abstract_var(v).name()
}

fn var_vr(v: &Variable) -> u32 {
    abstract_var(v).value_reference()
}

fn abstract_var(v: &Variable) -> &dyn AbstractVariableTrait {
    match v {
        Variable::Int8(x) => x,
        Variable::UInt8(x) => x,
        Variable::Int16(x) => x,
        Variable::UInt16(x) => x,
        Variable::Int32(x) => x,
        Variable::UInt32(x) => x,
        Variable::Int64(x) => x,
        Variable::UInt64(x) => x,
        Variable::Float32(x) => x,
        Variable::Float64(x) => x,
        Variable::Boolean(x) => x,
        Variable::String(x) => x,
        Variable::Binary(x) => x,
        Variable::Clock(x) => x,
    }
}

fn call<T>(what: &str, r: Result<T, fmi::fmi3::Fmi3Error>) -> Result<T, HostError> {
    r.map_err(|e| match crate::log_sink::take_last_fmu_message() {
        Some(said) => HostError::Call(format!("FMU {what} failed ({e:?}): {said}")),
        None => HostError::Call(format!("FMU {what} failed: {e:?} (see the FMU's log above)")),
    })
}

impl FmuPlant {
    pub fn load(path: &Path, variables: &FmuVariables, parameters: &[(String, Vec<f64>)], wind: Wind) -> Result<Self, HostError> {
        let import: Fmi3Import = fmi::import::from_path(path).map_err(|e| HostError::Load(format!("cannot load FMU {}: {e}", path.display())))?;
        let commands = resolve(&import, &variables.commands, Some(4), "rotor speed commands")?;
        let disturbance = resolve(&import, &variables.disturbance, Some(3), "disturbance force")?;
        let outputs = resolve(&import, &variables.outputs, Some(PlantOutputs::LEN), "state outputs")?;
        let initial_state = resolve(&import, &variables.initial_state, Some(PlantOutputs::LEN), "trial start state")?;
        let mut params = Vec::new();
        for (name, values) in parameters {
            let r = resolve(&import, std::slice::from_ref(name), Some(values.len()), &format!("parameter {name}"))?;
            params.push((r, values.clone()));
        }
        let instance = import
            .instantiate_cs("plant", false, false, false, false, &[])
            .map_err(|e| HostError::Load(format!("cannot instantiate {} for Co-Simulation: {e}", path.display())))?;
        let vrs_inputs = [commands.vrs.clone(), disturbance.vrs.clone()].concat();
        Ok(FmuPlant { instance, _import: import, commands, disturbance, outputs, initial_state, parameters: params, inputs: vec![0.0; 7], vrs_inputs, wind })
    }

    /// Reset, parameters, the trial's start state, initialization: ready to step from t = 0.
    pub fn start(&mut self, initial: &PlantOutputs) -> Result<(), HostError> {
        call("fmi3Reset", self.instance.reset())?;
        for (r, values) in &self.parameters {
            call("fmi3SetFloat64 (parameters)", self.instance.set_float64(&r.vrs, values))?;
        }
        call("fmi3SetFloat64 (start state)", self.instance.set_float64(&self.initial_state.vrs, &initial.to_array()))?;
        // The first measurement reports the rotors at the start speeds, as the direct plant does.
        self.inputs[..4].copy_from_slice(&initial.rotor_speed);
        self.inputs[4..].fill(0.0);
        call("fmi3SetFloat64 (inputs)", self.instance.set_float64(&self.vrs_inputs, &self.inputs))?;
        call("fmi3EnterInitializationMode", self.instance.enter_initialization_mode(None, 0.0, None))?;
        call("fmi3ExitInitializationMode", self.instance.exit_initialization_mode())?;
        Ok(())
    }

    pub fn read_outputs(&mut self) -> Result<PlantOutputs, HostError> {
        let mut out = [0.0; PlantOutputs::LEN];
        call("fmi3GetFloat64 (outputs)", self.instance.get_float64(&self.outputs.vrs, &mut out))?;
        Ok(PlantOutputs::from_array(&out))
    }

    pub fn sizes(&self) -> (usize, usize) {
        (self.commands.len, self.disturbance.len)
    }
}

impl Plant for FmuPlant {
    fn start_trial(&mut self, _trial: u32, initial: &PlantOutputs) -> Result<PlantOutputs, RunError> {
        self.start(initial).map_err(RunError::from)?;
        Ok(*initial)
    }

    fn outputs(&mut self, _step: u64) -> Result<Sample, RunError> {
        self.read_outputs().map(Sample::exact).map_err(RunError::from)
    }

    fn step(&mut self, _step: u64, time: f64, h: f64, command: &[f64; 4]) -> Result<(), RunError> {
        self.inputs[..4].copy_from_slice(command);
        self.inputs[4..].copy_from_slice(&self.wind.force(time));
        call("fmi3SetFloat64 (inputs)", self.instance.set_float64(&self.vrs_inputs, &self.inputs))?;
        let (mut event, mut terminate, mut early, mut last) = (false, false, false, 0.0);
        match self.instance.do_step(time, h, true, &mut event, &mut terminate, &mut early, &mut last) {
            Ok(_) if terminate => Err(RunError::other(format!("the FMU asked to terminate at t = {last}"))),
            Ok(_) => Ok(()),
            // Discard: the step was not taken for a numerical reason (our FMU: a non-finite state).
            Err(fmi::fmi3::Fmi3Error::Discard) => {
                let said = crate::log_sink::take_last_fmu_message().unwrap_or_else(|| "no reason logged".into());
                Err(RunError::diverged(format!("the FMU discarded the step from t = {time} s: {said}")))
            }
            Err(e) => Err(call::<()>("fmi3DoStep", Err(e)).err().map_or_else(|| RunError::other("fmi3DoStep failed"), RunError::from)),
        }
    }
}

/// The FMU to host: the given path, or quadrotor.fmu packaged from the libquadrotor.so built
/// with this executable ([`packaged_fmu`], falling back to the temporary directory).
pub fn fmu_path(given: Option<&Path>) -> Result<PathBuf, HostError> {
    match given {
        Some(p) if p.is_file() => Ok(p.to_path_buf()),
        Some(p) => Err(HostError::Package(format!("FMU {} does not exist", p.display()))),
        None => packaged_fmu(&std::env::temp_dir().join(format!("quadhil-{}", std::env::var("USER").unwrap_or_else(|_| std::process::id().to_string())))),
    }
}

/// quadrotor.fmu packaged from the library of this build, never next to the executable (an
/// install may be read-only): in the per-user cache ($XDG_CACHE_HOME/quadhil, else
/// ~/.cache/quadhil), one folder per library (its SHA-256), reused while the FMU's own SHA-256
/// still matches; where there is no cache to write, in `fallback` (a run directory).
pub fn packaged_fmu(fallback: &Path) -> Result<PathBuf, HostError> {
    use sha2::{Digest, Sha256};
    let lib = quadrotor::package::library_next_to_exe().map_err(HostError::Package)?;
    let bytes = std::fs::read(&lib).map_err(|e| HostError::Package(format!("cannot read {}: {e}", lib.display())))?;
    let key = quadhil_sim::trace::hex(&Sha256::digest(&bytes)[..8]);
    let cache = std::env::var_os("XDG_CACHE_HOME")
        .filter(|v| !v.is_empty())
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").filter(|v| !v.is_empty()).map(|h| PathBuf::from(h).join(".cache")))
        .map(|c| c.join("quadhil").join(format!("fmu-{key}")));
    let write_in = |dir: &Path| -> Result<PathBuf, HostError> {
        let fail = HostError::Package;
        std::fs::create_dir_all(dir).map_err(|e| fail(format!("cannot create {}: {e}", dir.display())))?;
        let fmu = dir.join("quadrotor.fmu");
        let sum = dir.join("quadrotor.fmu.sha256");
        let hash = |p: &Path| std::fs::read(p).ok().map(|b| quadhil_sim::trace::hex(&Sha256::digest(&b)));
        if let (Some(have), Ok(want)) = (hash(&fmu), std::fs::read_to_string(&sum)) {
            if have == want.trim() {
                return Ok(fmu);
            }
        }
        // Written beside and renamed: a run reading the FMU meanwhile keeps the old file, and two
        // runs packaging at once each rename a whole one.
        let tmp = dir.join(format!("quadrotor.fmu.{}.partial", std::process::id()));
        quadrotor::package::write_fmu(&lib, &tmp).map_err(fail)?;
        let have = hash(&tmp).ok_or_else(|| fail(format!("cannot read {}", tmp.display())))?;
        let tmp_sum = dir.join(format!("quadrotor.fmu.sha256.{}.partial", std::process::id()));
        std::fs::write(&tmp_sum, have + "\n").map_err(|e| fail(format!("cannot write {}: {e}", tmp_sum.display())))?;
        std::fs::rename(&tmp, &fmu).map_err(|e| fail(format!("cannot write {}: {e}", fmu.display())))?;
        std::fs::rename(&tmp_sum, &sum).map_err(|e| fail(format!("cannot write {}: {e}", sum.display())))?;
        Ok(fmu)
    };
    match cache.as_deref().map(write_in) {
        Some(Ok(fmu)) => Ok(fmu),
        _ => write_in(fallback),
    }
}
