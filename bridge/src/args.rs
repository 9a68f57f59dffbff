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
