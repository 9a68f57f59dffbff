//! Generic FMI 3.0 layer: C types, the instance state machine, argument checks and the 75
//! exported functions. A model plugs in through the `Model` trait and never sees a pointer.

pub mod exports;
pub mod instance;
pub mod types;

use crate::variables::Variable;

/// What the FMI layer needs from a model. Values are exchanged per variable, arrays flattened.
pub trait Model: Clone + Default {
    const MODEL_IDENTIFIER: &'static str;
    const NUMBER_OF_STATES: usize;

    fn variables() -> &'static [Variable];

    fn get_float64(&self, var: &Variable, out: &mut [f64]) -> Result<(), String>;
    /// Must leave the model unchanged when it returns an error.
    fn set_float64(&mut self, var: &Variable, values: &[f64]) -> Result<(), String>;
    fn get_boolean(&self, var: &Variable, out: &mut [bool]) -> Result<(), String>;
    fn set_boolean(&mut self, var: &Variable, values: &[bool]) -> Result<(), String>;

    /// Applies parameters and initial values to the state (called while initializing).
    fn initialize(&mut self) -> Result<(), String>;
    /// Co-Simulation: advance by `duration` seconds with the inputs held. Atomic on error.
    fn do_step(&mut self, duration: f64) -> Result<(), String>;

    fn continuous_states(&self, out: &mut [f64]) -> Result<(), String>;
    fn set_continuous_states(&mut self, x: &[f64]) -> Result<(), String>;
    fn state_derivatives(&self, out: &mut [f64]) -> Result<(), String>;
    fn state_nominals(&self, out: &mut [f64]) -> Result<(), String>;

    fn serialize(&self, out: &mut Vec<u8>);
    fn deserialize(bytes: &[u8]) -> Result<Self, String>;
}
