//! What the layer needs from a model: its table, its values, its equations, and which FMI
//! capabilities it offers. A model never sees a pointer, a mode or a status code.

use crate::variable::{Unit, Variable};

/// Why a step was not taken: fmi3Discard (the model is unchanged, a numerical problem the
/// importer may handle) or fmi3Error.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Refusal {
    Discard(String),
    Error(String),
}

impl From<String> for Refusal {
    fn from(message: String) -> Refusal {
        Refusal::Error(message)
    }
}

impl Refusal {
    pub fn message(&self) -> &str {
        match self {
            Refusal::Discard(m) | Refusal::Error(m) => m,
        }
    }
}

/// Static facts of a model for modelDescription.xml.
#[derive(Clone, Copy, Debug)]
pub struct ModelInfo {
    /// modelIdentifier: the name of the shared library inside the FMU and of the model.
    pub identifier: &'static str,
    pub description: &'static str,
    /// modelDescription.xml's author, copyright and license attributes.
    pub author: &'static str,
    pub copyright: &'static str,
    pub license: &'static str,
    /// The generating tool and version, e.g. "quadhil plant-fmu 0.1.0".
    pub generation_tool: &'static str,
    pub version: &'static str,
    pub default_experiment: DefaultExperiment,
}

#[derive(Clone, Copy, Debug)]
pub struct DefaultExperiment {
    pub start_time: f64,
    pub stop_time: f64,
    pub step_size: f64,
}

/// The FMI capabilities a model offers. One value drives both what modelDescription.xml declares
/// and which functions the layer refuses: an FMU never claims what it cannot do. What the layer
/// never offers (directional derivatives, clocks, Scheduled Execution, ...) is in
/// [`crate::description::NEVER_OFFERED`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Capabilities {
    pub model_exchange: bool,
    pub co_simulation: bool,
    /// fmi3GetFMUState / fmi3SetFMUState / fmi3FreeFMUState.
    pub can_get_and_set_fmu_state: bool,
    /// fmi3SerializedFMUStateSize / fmi3SerializeFMUState / fmi3DeserializeFMUState.
    pub can_serialize_fmu_state: bool,
    /// Co-Simulation: doStep accepts any communication step size (else only the fixed one).
    pub can_handle_variable_communication_step_size: bool,
}

/// A model the layer can export. Values are exchanged per variable of `variables()`, arrays
/// flattened. Every method that returns an error must leave the model unchanged.
pub trait Model: Clone + Default + 'static {
    /// The model's own name for its variables (see [`Variable::key`]).
    type Key: Copy + PartialEq + std::fmt::Debug + 'static;

    const INFO: ModelInfo;
    const CAPABILITIES: Capabilities;
    const NUMBER_OF_STATES: usize;

    fn variables() -> &'static [Variable<Self::Key>];
    fn units() -> &'static [Unit];

    fn get_float64(&self, var: &Variable<Self::Key>, out: &mut [f64]) -> Result<(), String>;
    fn set_float64(&mut self, var: &Variable<Self::Key>, values: &[f64]) -> Result<(), String>;
    fn get_boolean(&self, var: &Variable<Self::Key>, out: &mut [bool]) -> Result<(), String>;
    fn set_boolean(&mut self, var: &Variable<Self::Key>, values: &[bool]) -> Result<(), String>;

    /// What `var` (an output, a state derivative or an event indicator) depends on: the keys of
    /// inputs and continuous states, declared in ModelStructure so importers need not assume
    /// every output depends on every input. None: not declared (depends on everything).
    fn dependencies(_var: &Variable<Self::Key>) -> Option<Vec<Self::Key>> {
        None
    }

    /// Re-evaluates the discrete variables (e.g. a flag) from the continuous state and the
    /// inputs. The layer calls it only where FMI lets discrete variables change: after
    /// initialization, at Model Exchange events (fmi3UpdateDiscreteStates, fmi2NewDiscreteStates)
    /// and in Co-Simulation at communication points (after a step, after inputs are set).
    fn update_discrete_states(&mut self) {}

    /// A condition the user must hear of (e.g. a singularity reached), checked after each update
    /// of the discrete states; the layer logs it once per instance, with status Warning.
    fn warning(&self) -> Option<String> {
        None
    }

    /// The fixed internal step of Co-Simulation, if the model has one (fixedInternalStepSize).
    fn fixed_internal_step(&self) -> Option<f64> {
        None
    }

    /// Applies parameters and initial values to the state (called while initializing).
    fn initialize(&mut self) -> Result<(), String>;
    /// Co-Simulation: advance by `duration` seconds with the inputs held. `Refusal::Discard`
    /// (fmi3Discard) for a numerical failure that leaves the model as it was, e.g. a state that
    /// would become non-finite.
    fn do_step(&mut self, duration: f64) -> Result<(), Refusal>;

    fn continuous_states(&self, out: &mut [f64]) -> Result<(), String>;
    fn set_continuous_states(&mut self, x: &[f64]) -> Result<(), String>;
    fn state_derivatives(&self, out: &mut [f64]) -> Result<(), String>;
    fn state_nominals(&self, out: &mut [f64]) -> Result<(), String>;

    /// The model's part of an FMU state, in bytes; `deserialize` must accept exactly what
    /// `serialize` wrote and refuse anything `set_float64` would refuse.
    fn serialize(&self, out: &mut Vec<u8>);
    fn deserialize(bytes: &[u8]) -> Result<Self, String>;
}
