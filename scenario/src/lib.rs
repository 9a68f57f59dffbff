//! A scenario file says everything about one run: trajectory, timing, disturbance, plant
//! parameters, controller, learning, transport and outputs. Parsing rejects unknown keys, wrong
//! types, missing sections and out-of-range numbers with an error naming file, line and field.

mod build;
mod spec;

pub use build::{ScenarioError, Setup};
pub use spec::*;

use sha2::{Digest, Sha256};
use std::path::Path;

impl Scenario {
    /// Parses and validates `text`; `origin` names the file in errors.
    pub fn parse(text: &str, origin: &str) -> Result<Scenario, ScenarioError> {
        let scenario: Scenario = toml::from_str(text).map_err(|e| ScenarioError::parse(origin, text, &e))?;
        scenario.validate().map_err(|(field, message)| ScenarioError::invalid(origin, text, &field, message))?;
        Ok(scenario)
    }

    pub fn load(path: &Path) -> Result<Scenario, ScenarioError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ScenarioError::Io { file: origin.clone(), message: e.to_string() })?;
        Scenario::parse(&text, &origin)
    }

    /// The resolved scenario as TOML (what a run directory keeps).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_else(|e| format!("# cannot serialize: {e}\n"))
    }

    /// SHA-256 of everything that shapes the simulated signals (not transport, outputs or name):
    /// two nodes with different digests must not run together.
    pub fn digest(&self) -> [u8; 32] {
        let physics = Physics {
            trajectory: &self.trajectory,
            heading: &self.heading,
            timing: &self.timing,
            disturbance: &self.disturbance,
            plant: &self.plant,
            controller: &self.controller,
            learning: &self.learning,
        };
        let text = toml::to_string(&physics).unwrap_or_default();
        Sha256::digest(text.as_bytes()).into()
    }
}

#[derive(serde::Serialize)]
struct Physics<'a> {
    trajectory: &'a quadhil_controller::trajectory::Path,
    heading: &'a Heading,
    timing: &'a Timing,
    disturbance: &'a Disturbance,
    plant: &'a PlantSpec,
    controller: &'a ControllerSpec,
    learning: &'a LearningSpec,
}

#[cfg(test)]
mod tests;
