//! The errors of the files a run writes and reads back (traces, metrics, the digest chain, the
//! checkpoint, generated docs): the file system's refusal, or contents that are not what they
//! must be, each with where. What a caller makes of one (an input error on resume, a failed run)
//! is the caller's: `RunError` takes it as `Exit::Other`.

use std::path::PathBuf;

#[derive(Debug)]
pub enum FileError {
    /// The file system refused: what was being done, to which file, and the OS's reason.
    Io { action: &'static str, path: PathBuf, source: std::io::Error },
    /// The contents are wrong: the file (or what it is), the line if one, and why.
    Content { origin: String, line: Option<usize>, reason: String },
    /// The writer was used out of order (a state recorded twice before its command).
    Order(String),
}

impl FileError {
    pub fn io(action: &'static str, path: impl Into<PathBuf>, source: std::io::Error) -> FileError {
        FileError::Io { action, path: path.into(), source }
    }

    pub fn content(origin: impl std::fmt::Display, line: Option<usize>, reason: impl Into<String>) -> FileError {
        FileError::Content { origin: origin.to_string(), line, reason: reason.into() }
    }
}

impl std::fmt::Display for FileError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            FileError::Io { action, path, source } => write!(f, "{action} {}: {source}", path.display()),
            FileError::Content { origin, line: Some(line), reason } => write!(f, "{origin}:{line}: {reason}"),
            FileError::Content { origin, line: None, reason } => write!(f, "{origin}: {reason}"),
            FileError::Order(e) => f.write_str(e),
        }
    }
}

impl std::error::Error for FileError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            FileError::Io { source, .. } => Some(source),
            _ => None,
        }
    }
}

impl From<FileError> for crate::RunError {
    fn from(e: FileError) -> crate::RunError {
        crate::RunError::other(e.to_string())
    }
}
