//! The crate's one error type, grouped by who is at fault.

use std::path::PathBuf;

/// Everything that can go wrong in the library.
///
/// Variants are grouped by cause so that the binary can choose an exit code
/// and a user can tell whether the input, the parameters, or the machine is
/// at fault.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The input file exists but its contents are not a valid image.
    #[error("bad input file {path}: {reason}")]
    BadInput { path: PathBuf, reason: String },

    /// The file is a valid file of a kind we do not read.
    #[error("unsupported format for {path}: {reason}")]
    Unsupported { path: PathBuf, reason: String },

    /// A parameter (command line or display file) is out of range.
    #[error("invalid parameter: {0}")]
    InvalidParameter(String),

    /// The display description file could not be parsed.
    #[error("bad display file {path}: {reason}")]
    BadDisplayFile { path: PathBuf, reason: String },

    /// OpenColorIO refused a config, colourspace or transform.
    #[error("colour management: {0}")]
    Colour(String),

    /// The image would need more memory than allowed.
    #[error("{what} needs {needed_mib} MiB, more than the memory limit of {limit_mib} MiB (raise --max-memory)")]
    TooLarge {
        what: String,
        needed_mib: u64,
        limit_mib: u64,
    },

    /// The solver stopped before reaching its tolerance and the caller asked
    /// for a certified optimum.
    #[error("solver did not converge after {iterations} iterations: {reason}")]
    NotConverged { iterations: usize, reason: String },

    /// The output location is unusable (exists, not empty, ...).
    #[error("output {path}: {reason}")]
    Output { path: PathBuf, reason: String },

    /// An operating-system I/O error, with the path it concerned.
    #[error("I/O error on {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

impl Error {
    /// Shorthand for an I/O error on `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }

    /// Shorthand for a bad-input error on `path`.
    pub fn bad_input(path: impl Into<PathBuf>, reason: impl Into<String>) -> Self {
        Error::BadInput {
            path: path.into(),
            reason: reason.into(),
        }
    }

    /// Shorthand for an invalid-parameter error.
    pub fn param(reason: impl Into<String>) -> Self {
        Error::InvalidParameter(reason.into())
    }

    /// Process exit code for this error class (used by the binary).
    pub fn exit_code(&self) -> i32 {
        match self {
            Error::InvalidParameter(_) | Error::BadDisplayFile { .. } => 2,
            Error::BadInput { .. } | Error::Unsupported { .. } | Error::TooLarge { .. } => 3,
            Error::Colour(_) => 4,
            Error::NotConverged { .. } => 5,
            Error::Output { .. } | Error::Io { .. } => 6,
        }
    }
}

/// Result alias used throughout the crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;
