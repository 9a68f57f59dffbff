//! The command-line settings every node and launcher shares: the session name and the
//! scenario overrides (transport, endpoints, timeout, iterations), parsed once by clap.

use crate::lab::{Bundle, LabError, LabRole};
use quadhil_scenario::{Overrides, ScenarioError, Setup, TransportKind, ZenohMode};
use std::path::{Path, PathBuf};

/// A node's session when none is given (`quadhil run` and `sweep` pick one of their own).
pub const DEFAULT_SESSION: &str = "default";

#[derive(Clone, Debug, clap::Args)]
pub struct TransportArgs {
    /// Names this run's topics, so runs side by side do not meet (default: `default` for a
    /// node; `quadhil run`: run-<its pid>)
    #[arg(long)]
    pub session: Option<String>,
    #[command(flatten)]
    pub overrides: Overrides,
}

/// Why a node's or launcher's settings cannot be used (exit 2: nothing was started).
#[derive(Debug)]
pub enum SettingsError {
    Scenario(ScenarioError),
    Lab(LabError),
}

impl std::fmt::Display for SettingsError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SettingsError::Scenario(e) => write!(f, "{e}"),
            SettingsError::Lab(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for SettingsError {}

impl From<ScenarioError> for SettingsError {
    fn from(e: ScenarioError) -> Self {
        SettingsError::Scenario(e)
    }
}

impl From<LabError> for SettingsError {
    fn from(e: LabError) -> Self {
        SettingsError::Lab(e)
    }
}

/// The folder of identity `name` in the lab `lab`.
pub fn lab_bundle(lab: &str, name: &str) -> PathBuf {
    Path::new(lab).join(name)
}

impl TransportArgs {
    /// The session a node uses: the one given, or [`DEFAULT_SESSION`].
    pub fn session(&self) -> &str {
        self.session.as_deref().unwrap_or(DEFAULT_SESSION)
    }

    /// Loads `path` with these overrides; with `--lab`, through the lab's router unless
    /// `--zenoh-router` says otherwise. The error (file, line, field) is the one to print before
    /// exiting with 2.
    pub fn load(&self, path: &Path) -> Result<Setup, SettingsError> {
        let mut o = self.overrides.clone();
        if let Some(lab) = &o.lab {
            let (router, _) = Bundle::load(&lab_bundle(lab, "router"))?;
            o.transport.get_or_insert(TransportKind::Zenoh);
            o.zenoh_router.get_or_insert(router.router);
            // Kept in the run directory's scenario.toml: absolute, so that `resume` finds the
            // lab from any working directory.
            if let Ok(full) = std::fs::canonicalize(lab) {
                o.lab = Some(full.display().to_string());
            }
        }
        Ok(Setup::load(path, &o)?)
    }

    /// As [`TransportArgs::load`] for a node of `role`, with its lab bundle if it has one: the
    /// bundle's config and router (unless --zenoh-router), client mode, and the session with the
    /// bundle's vehicle (returned). With `--lab` and no bundle, the lab's identity of this role
    /// for the session's vehicle (0 unless the session ends in /vK).
    pub fn load_node(&self, path: &Path, bundle: Option<&Path>, role: LabRole) -> Result<(Setup, String), SettingsError> {
        // Given the whole lab, the node takes its vehicle's identity from it.
        let from_lab = self.overrides.lab.as_deref().map(|lab| {
            let k = crate::lab::vehicle_of(self.session()).unwrap_or(0);
            lab_bundle(lab, &format!("{role}-v{k}"))
        });
        let Some(dir) = bundle.map(Path::to_path_buf).or(from_lab) else { return Ok((self.load(path)?, self.session().to_string())) };
        let (b, config) = Bundle::load(&dir)?;
        b.check_role(role)?;
        if self.overrides.zenoh_config.is_some() {
            return Err(LabError::Bundle("--bundle and --zenoh-config: the bundle brings its own config; give one of them".into()).into());
        }
        if self.overrides.transport.is_some_and(|t| t != TransportKind::Zenoh) || self.overrides.zenoh_mode == Some(ZenohMode::Peer) {
            return Err(LabError::Bundle("--bundle: a lab identity flies over zenoh through the lab's router (client mode)".into()).into());
        }
        let mut o = self.overrides.clone();
        o.lab = None;
        o.transport = Some(TransportKind::Zenoh);
        o.zenoh_mode = Some(ZenohMode::Client);
        o.zenoh_router.get_or_insert(b.router.clone());
        o.zenoh_config = Some(config.display().to_string());
        let session = b.session(self.session())?;
        let mut setup = Setup::load(path, &o)?;
        // The launcher's lab (if the scenario names one) is the launcher's business.
        setup.scenario.transport.zenoh.lab = None;
        Ok((setup, session))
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
    /// A ROS 2 node (docs/ROS2.md), started by you: the plant flies in quadhil's process and
    /// speaks ROS 2 topics in lockstep on simulated time (`quadhil run` only)
    Ros2,
}

impl ControllerKind {
    /// Someone else's controller: the plant judges the trials, and what it cannot know (the
    /// law, the attitude commanded) is left out of the summary.
    pub fn is_foreign(self) -> bool {
        self != ControllerKind::Quadhil
    }
}

/// How long a plant node started for an external controller waits for it to say Hello.
pub const EXTERNAL_WAIT: std::time::Duration = std::time::Duration::from_secs(300);
