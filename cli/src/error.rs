//! The command line's errors: one enum, each variant one kind of end (`exit()`, mapped to a code
//! by `quadhil_sim::Exit`, the only table of codes). Lower layers' errors come in whole.

use quadhil_bridge::lock::LockError;
use quadhil_scenario::ScenarioError;
use quadhil_sim::{Exit, RunError};
use std::path::PathBuf;

#[derive(Debug)]
pub enum CliError {
    /// A scenario file (or a swept or derived scenario) is bad.
    Scenario(ScenarioError),
    /// A flag, or a combination of flags, cannot be honoured.
    Flag(String),
    /// A lab (`--lab`, a bundle) cannot be used, or made.
    Lab(quadhil_bridge::lab::LabError),
    /// The run directory is another process's.
    Locked(LockError),
    /// A run directory cannot be resumed: the file (and line or trial) that says why.
    Resume { path: PathBuf, reason: String },
    /// A file or directory could not be read or written.
    File { path: PathBuf, reason: String },
    /// The run itself ended early (a node, the FMU, a divergence, a signal).
    Run(RunError),
    /// A file of the run could not be written or read back (sim's file layer).
    Data(quadhil_sim::FileError),
    /// Figures could not be drawn.
    Plot(crate::plots::PlotError),
    /// Anything else, in words (a lower layer that reports only text).
    Other(String),
}

impl CliError {
    pub fn exit(&self) -> Exit {
        match self {
            CliError::Scenario(_) | CliError::Flag(_) | CliError::Resume { .. } => Exit::Input,
            CliError::Lab(quadhil_bridge::lab::LabError::Make(_)) => Exit::Other,
            CliError::Lab(_) => Exit::Input,
            CliError::Locked(LockError::Io { .. }) => Exit::Other,
            CliError::Locked(_) => Exit::Busy,
            CliError::File { .. } | CliError::Data(_) | CliError::Plot(_) | CliError::Other(_) => Exit::Other,
            CliError::Run(e) => e.exit,
        }
    }

    pub fn file(path: impl Into<PathBuf>, reason: impl std::fmt::Display) -> CliError {
        CliError::File { path: path.into(), reason: reason.to_string() }
    }

    pub fn resume(path: impl Into<PathBuf>, reason: impl std::fmt::Display) -> CliError {
        CliError::Resume { path: path.into(), reason: reason.to_string() }
    }
}

impl std::fmt::Display for CliError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CliError::Scenario(e) => write!(f, "{e}"),
            CliError::Lab(e) => write!(f, "{e}"),
            CliError::Flag(e) | CliError::Other(e) => f.write_str(e),
            CliError::Locked(e) => write!(f, "{e}"),
            CliError::Resume { path, reason } => write!(f, "cannot resume: {}: {reason}", path.display()),
            CliError::File { path, reason } => write!(f, "{}: {reason}", path.display()),
            CliError::Run(e) => write!(f, "{e}"),
            CliError::Data(e) => write!(f, "{e}"),
            CliError::Plot(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for CliError {}

impl From<ScenarioError> for CliError {
    fn from(e: ScenarioError) -> CliError {
        CliError::Scenario(e)
    }
}

impl From<quadhil_bridge::args::SettingsError> for CliError {
    fn from(e: quadhil_bridge::args::SettingsError) -> CliError {
        match e {
            quadhil_bridge::args::SettingsError::Scenario(e) => CliError::Scenario(e),
            quadhil_bridge::args::SettingsError::Lab(e) => CliError::Lab(e),
        }
    }
}

impl From<LockError> for CliError {
    fn from(e: LockError) -> CliError {
        CliError::Locked(e)
    }
}

impl From<quadhil_sim::FileError> for CliError {
    fn from(e: quadhil_sim::FileError) -> CliError {
        CliError::Data(e)
    }
}

impl From<String> for CliError {
    fn from(e: String) -> CliError {
        CliError::Other(e)
    }
}

/// Hosting the FMU failed (packaging, loading, a call): the run could not go on.
impl From<quadhil_bridge::fmu_host::HostError> for CliError {
    fn from(e: quadhil_bridge::fmu_host::HostError) -> CliError {
        CliError::Run(RunError::from(e))
    }
}

/// The node programs could not be found or started.
impl From<quadhil_bridge::supervise::SpawnError> for CliError {
    fn from(e: quadhil_bridge::supervise::SpawnError) -> CliError {
        CliError::Run(RunError::from(e))
    }
}

/// `--real-time` / `--pacing` that cannot be honoured.
impl From<quadhil_bridge::pacing::PacingError> for CliError {
    fn from(e: quadhil_bridge::pacing::PacingError) -> CliError {
        CliError::Flag(e.to_string())
    }
}

impl From<crate::plots::PlotError> for CliError {
    fn from(e: crate::plots::PlotError) -> CliError {
        CliError::Plot(e)
    }
}

impl From<RunError> for CliError {
    fn from(e: RunError) -> CliError {
        CliError::Run(e)
    }
}

/// Says what went wrong on stderr and gives the exit code.
pub fn report(e: &CliError) -> std::process::ExitCode {
    eprintln!("quadhil: {e}");
    e.exit().into()
}
