//! Errors of the networks module.

/// Everything that can go wrong building, running, saving or loading a network.
#[derive(Debug, thiserror::Error)]
pub enum NnError {
    /// An input or target has the wrong length.
    #[error("{what}: expected {expected} values, got {got}")]
    Shape {
        /// Which argument.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Actual length.
        got: usize,
    },
    /// A class label is not below the number of outputs.
    #[error("class label {label} out of range for {classes} outputs")]
    Label {
        /// The label.
        label: usize,
        /// Number of outputs.
        classes: usize,
    },
    /// A configuration value is not allowed.
    #[error("invalid configuration: {0}")]
    Config(String),
    /// The loss does not fit the targets (class labels with a regression loss or the reverse).
    #[error("loss {loss} does not take {targets} targets")]
    LossTargets {
        /// Loss name.
        loss: &'static str,
        /// Kind of targets given.
        targets: &'static str,
    },
    /// A checkpoint does not match the network.
    #[error("checkpoint mismatch: {0}")]
    Checkpoint(String),
    /// File-system error.
    #[error("i/o error on {path}: {source}")]
    Io {
        /// File involved.
        path: String,
        /// Underlying error.
        source: std::io::Error,
    },
}

/// Result alias of this module.
pub type Result<T> = std::result::Result<T, NnError>;

pub(crate) fn io_err(path: &std::path::Path, source: std::io::Error) -> NnError {
    NnError::Io {
        path: path.display().to_string(),
        source,
    }
}
