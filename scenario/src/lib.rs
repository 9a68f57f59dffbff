//! A scenario file says everything about one run: trajectory, timing, disturbance, plant
//! parameters, controller, learning, transport and outputs. Loading parses the TOML, applies the
//! command line's overrides, checks every value once and builds the runtime pieces ([`Setup`]);
//! unknown keys, wrong types, missing sections and out-of-range numbers get an error naming
//! file, line and field.

mod build;
pub mod fields;
mod spec;

pub use build::{ScenarioError, Setup};
pub use spec::*;

use sha2::{Digest, Sha256};

/// What the command line may change in a scenario (each flag overrides the file). Both nodes of
/// a run must see the same values: the launcher hands them the resolved scenario file.
#[derive(Clone, Debug, Default, PartialEq, clap::Args)]
pub struct Overrides {
    /// direct, in-process, iceoryx2 or zenoh (default: the scenario's [transport] kind)
    #[arg(long, value_enum)]
    pub transport: Option<TransportKind>,
    /// zenoh: peer or client (default: the scenario's)
    #[arg(long, value_enum)]
    pub zenoh_mode: Option<ZenohMode>,
    /// zenoh peer mode: where the plant listens and the controller connects (e.g. tcp/127.0.0.1:7461)
    #[arg(long)]
    pub zenoh_endpoint: Option<String>,
    /// zenoh client mode: the router's endpoint (e.g. tcp/10.0.0.1:7447)
    #[arg(long)]
    pub zenoh_router: Option<String>,
    /// zenoh: a JSON5 config file to start from
    #[arg(long)]
    pub zenoh_config: Option<String>,
    /// zenoh: the lockstep's messages through zenoh's shared memory (both nodes on one host)
    #[arg(long)]
    pub zenoh_shared_memory: bool,
    /// zenoh: allow a plain tcp/ link to another host (anyone on that network can read and forge the run)
    #[arg(long)]
    pub insecure: bool,
    /// zenoh: a `quadhil lab-certs` folder; each node gets its vehicle's bundle from it, through
    /// the lab's router (client mode; the router's endpoint from the lab unless --zenoh-router)
    #[arg(long, value_name = "DIR")]
    pub lab: Option<String>,
    /// iceoryx2: event or spin-then-block
    #[arg(long, value_enum)]
    pub iceoryx_wait: Option<WaitMode>,
    /// A silent peer ends the run after this many ms (default: the scenario's)
    #[arg(long)]
    pub timeout_ms: Option<u64>,
    /// Override the scenario's learning.iterations
    #[arg(long)]
    pub iterations: Option<u32>,
}

impl Overrides {
    pub fn apply(&self, scenario: &mut Scenario) {
        let t = &mut scenario.transport;
        if let Some(k) = self.transport {
            t.kind = k;
        }
        if let Some(m) = self.zenoh_mode {
            t.zenoh.mode = m;
        }
        if let Some(e) = &self.zenoh_endpoint {
            t.zenoh.endpoint = e.clone();
        }
        if let Some(r) = &self.zenoh_router {
            t.zenoh.router = r.clone();
        }
        if let Some(c) = &self.zenoh_config {
            t.zenoh.config_file = Some(c.clone());
        }
        if self.zenoh_shared_memory {
            t.zenoh.shared_memory = true;
        }
        if self.insecure {
            t.zenoh.insecure = true;
        }
        if let Some(lab) = &self.lab {
            t.zenoh.lab = Some(lab.clone());
            t.zenoh.mode = ZenohMode::Client;
        }
        if let Some(w) = self.iceoryx_wait {
            t.iceoryx2.wait = w;
        }
        if let Some(ms) = self.timeout_ms {
            t.timeout_ms = ms;
        }
        if let Some(n) = self.iterations {
            scenario.learning.iterations = n;
        }
    }
}

impl Scenario {
    /// Parses and checks `text` (`origin` names the file in errors): the scenario of
    /// `Setup::parse` with no overrides.
    pub fn parse(text: &str, origin: &str) -> Result<Scenario, ScenarioError> {
        Setup::parse(text, origin, &Overrides::default()).map(|s| s.scenario)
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
            sensor: &self.sensor,
            actuator: &self.actuator,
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
    #[serde(skip_serializing_if = "SensorSpec::is_ideal")]
    sensor: &'a SensorSpec,
    #[serde(skip_serializing_if = "ActuatorSpec::is_ideal")]
    actuator: &'a ActuatorSpec,
}

#[cfg(test)]
mod tests;
