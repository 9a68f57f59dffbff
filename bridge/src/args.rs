//! The command-line settings every node and launcher shares: the session name and the
//! scenario overrides (transport, endpoints, timeout, iterations), parsed once by clap.

use quadhil_scenario::{Overrides, ScenarioError, Setup};
use std::path::Path;

#[derive(Clone, Debug, clap::Args)]
pub struct TransportArgs {
    /// Names this run's topics, so runs side by side do not meet
    #[arg(long, default_value = "default")]
    pub session: String,
    #[command(flatten)]
    pub overrides: Overrides,
}

impl TransportArgs {
    /// Loads `path` with these overrides; the error (file, line, field) is the one to print
    /// before exiting with 2.
    pub fn load(&self, path: &Path) -> Result<Setup, ScenarioError> {
        Setup::load(path, &self.overrides)
    }
}

/// Whose controller flies the plant in a cross-process run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ControllerKind {
    /// Our learning controller node, started by the launcher
    #[default]
    Quadhil,
    /// Any controller that speaks docs/PROTOCOL.md, started by you: only the plant node is
    /// started, and it serves the first conforming controller that says Hello
    External,
}

/// How long a plant node started for an external controller waits for it to say Hello.
pub const EXTERNAL_WAIT: std::time::Duration = std::time::Duration::from_secs(300);
