//! Errors of `cilo::policy`: each names the file and the problem.

use thiserror::Error;

use crate::io::IoError;

/// Why a policy could not be loaded.
#[derive(Debug, Error)]
pub enum PolicyError {
    /// Reading a file failed.
    #[error("{file}: {action}: {source}")]
    Os {
        /// The file.
        file: String,
        /// What was being done.
        action: &'static str,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A .npy file could not be read.
    #[error(transparent)]
    Npy(#[from] IoError),
    /// A zip archive (the agent, or the PyTorch file inside it) is unreadable.
    #[error("{file}: not a valid zip archive: {reason}")]
    Zip {
        /// The file.
        file: String,
        /// What the zip reader said.
        reason: String,
    },
    /// A zip entry whose name could escape the archive.
    #[error("{file}: refusing zip entry with unsafe path '{entry}'")]
    UnsafeEntry {
        /// The archive.
        file: String,
        /// The entry name.
        entry: String,
    },
    /// A required entry or key is missing.
    #[error("{file}: missing {what}")]
    Missing {
        /// The file.
        file: String,
        /// What is missing.
        what: String,
    },
    /// The pickle stream is malformed or uses something this reader does not support.
    #[error("{file}: pickle at byte {offset}: {reason}")]
    Pickle {
        /// The file.
        file: String,
        /// Byte offset in the pickle.
        offset: usize,
        /// What was wrong.
        reason: String,
    },
    /// The pickle names a global that is not on the allow-list; nothing was executed.
    #[error("{file}: refusing to load: the pickle references the global '{global}', which is not on the allow-list of a state dict / VecNormalize file (nothing was executed)")]
    ForbiddenGlobal {
        /// The file.
        file: String,
        /// `module.name`.
        global: String,
    },
    /// The content is structurally not what was expected.
    #[error("{file}: {reason}")]
    Invalid {
        /// The file.
        file: String,
        /// What was wrong.
        reason: String,
    },
    /// A tensor or array declares more data than its storage holds (checked before allocating).
    #[error("{file}: {what} declares {needed} bytes but its storage holds {available}")]
    TooLarge {
        /// The file.
        file: String,
        /// The tensor or storage.
        what: String,
        /// Bytes declared.
        needed: u64,
        /// Bytes available.
        available: u64,
    },
    /// The network in the file is not one of the supported shapes.
    #[error("{file}: unsupported policy: {reason}")]
    Unsupported {
        /// The file.
        file: String,
        /// What is unsupported.
        reason: String,
    },
    /// The policy does not fit the environment.
    #[error("{file}: {reason}")]
    Dims {
        /// The file.
        file: String,
        /// What does not fit.
        reason: String,
    },
}
