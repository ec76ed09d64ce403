//! The error type of granpile. Bad input (scenario, command line, checkpoint) exits with code 2 and names the
//! field at fault and the fix, and so does a run whose state became NaN or infinite; I/O failures and a failed
//! self-check exit with code 1; a run stopped on request (SIGINT, SIGTERM, a
//! [`crate::protocol::Cancel`]) exits with code 130 and says what it kept and how to continue.

use std::path::PathBuf;

/// A granpile error.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Bad user input: a scenario field, a command-line value.
    #[error("{field}: {message}")]
    Input {
        /// Dotted path of the field, e.g. `laws.tangential.mu` or `--width`.
        field: String,
        /// What is wrong and what is allowed.
        message: String,
    },
    /// A checkpoint that cannot be read: corrupted, truncated, wrong version.
    #[error("checkpoint {path}: {message}")]
    Checkpoint {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The state of a run became NaN or infinite (MODEL §4.6): the run stopped at once; exit code 2, as for
    /// bad input, since the cause is one (a value or a stiffness too large for f64, a dt or scene beyond what
    /// the laws can step).
    #[error("{message}")]
    NonFinite {
        /// The step, the time, the grain (id and slot), the quantities, where the last good state went, the
        /// likely causes.
        message: String,
        /// The last good state, written as a checkpoint, if the run had somewhere to write it.
        checkpoint: Option<PathBuf>,
    },
    /// A check of granpile itself failed (a defect, not an input): e.g. the side-by-side bench's engines of one
    /// size ended in different states with different thread counts. Exit code 1.
    #[error("{message}")]
    SelfCheck {
        /// What failed, with the values compared.
        message: String,
    },
    /// A run stopped on request before its end: not a failure; exit code [`INTERRUPTED_EXIT`].
    #[error("interrupted: {message}")]
    Interrupted {
        /// Where it stopped, what was kept and how to continue, e.g. `the deposition stopped at step 4200
        /// (t = 4.83); checkpoint written to pile.ckpt`.
        message: String,
        /// The resumable state written at the stop, if any.
        checkpoint: Option<PathBuf>,
    },
}

/// Exit code of an interrupted run: 128 + SIGINT, the shell's code for a command stopped by Ctrl-C (SIGTERM
/// exits with it too, so that a script sees one code for "stopped, resumable").
pub const INTERRUPTED_EXIT: i32 = 130;

impl Error {
    /// A bad-input error about `field`.
    pub fn input(field: impl Into<String>, message: impl Into<String>) -> Self {
        Error::Input {
            field: field.into(),
            message: message.into(),
        }
    }

    /// An I/O error on `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }

    /// An interruption that kept `checkpoint` (if any); `message` says where the run stopped.
    pub fn interrupted(message: impl Into<String>, checkpoint: Option<PathBuf>) -> Self {
        Error::Interrupted {
            message: message.into(),
            checkpoint,
        }
    }

    /// Whether this is an [`Error::Interrupted`].
    pub fn is_interrupted(&self) -> bool {
        matches!(self, Error::Interrupted { .. })
    }

    /// Process exit code: 2 for bad input (including unreadable checkpoints) and a non-finite state, 1 for I/O
    /// failures and a failed self-check, 130 for an interruption.
    pub fn exit_code(&self) -> i32 {
        match self {
            Error::Input { .. } | Error::Checkpoint { .. } | Error::NonFinite { .. } => 2,
            Error::Io { .. } | Error::SelfCheck { .. } => 1,
            Error::Interrupted { .. } => INTERRUPTED_EXIT,
        }
    }
}

impl From<granpile_hooks::LawError> for Error {
    fn from(e: granpile_hooks::LawError) -> Self {
        Error::Input {
            field: e.field,
            message: e.message,
        }
    }
}

/// Result with a granpile [`Error`].
pub type Result<T> = std::result::Result<T, Error>;
