//! Errors of `cilo::data`: each names the file (or `<memory>`), the key and what was expected.

use thiserror::Error;

use crate::io::IoError;

/// Why a dataset could not be read, validated or written.
#[derive(Debug, Error)]
pub enum DataError {
    /// The file could not be read or written as .npz at all.
    #[error(transparent)]
    Io(#[from] IoError),
    /// A key the layout requires is absent.
    #[error("{file}: missing key '{key}' ({layout} layout; keys present: {present})")]
    MissingKey {
        /// The file.
        file: String,
        /// The missing key.
        key: &'static str,
        /// The layout being read.
        layout: &'static str,
        /// Keys that were found, comma separated.
        present: String,
    },
    /// The keys match neither layout.
    #[error("{file}: not a trajectory dataset: expected the keys states, next_states, actions and either episode_starts (experts layout) or starts / expert / random (paper layout); found: {present}")]
    UnknownLayout {
        /// The file.
        file: String,
        /// Keys that were found, comma separated.
        present: String,
    },
    /// An array has the wrong dtype.
    #[error("{file}: key '{key}' has dtype {found}, expected {expected}")]
    WrongDtype {
        /// The file.
        file: String,
        /// The key.
        key: String,
        /// The dtype found.
        found: &'static str,
        /// What was expected.
        expected: &'static str,
    },
    /// An array has the wrong number of dimensions or shape.
    #[error("{file}: key '{key}' has shape {shape:?}, expected {expected}")]
    WrongShape {
        /// The file.
        file: String,
        /// The key.
        key: String,
        /// The shape found.
        shape: Vec<usize>,
        /// What was expected.
        expected: String,
    },
    /// Two arrays that must have one row per transition differ in length.
    #[error("{file}: key '{key}' has {len} rows but '{reference}' has {expected}")]
    LengthMismatch {
        /// The file.
        file: String,
        /// The key.
        key: String,
        /// Its length.
        len: usize,
        /// The key the length was compared with.
        reference: &'static str,
        /// That key's length.
        expected: usize,
    },
    /// The dataset's dimensions do not fit the environment.
    #[error("{file}: key '{key}' has {found} columns but the environment's {what} has {expected} dimensions")]
    Dims {
        /// The file.
        file: String,
        /// The key.
        key: &'static str,
        /// Columns found.
        found: usize,
        /// Dimensions expected.
        expected: usize,
        /// "observation" or "action".
        what: &'static str,
    },
    /// NaN or infinity.
    #[error("{file}: key '{key}' holds a non-finite value ({value}) at row {row}, column {col}")]
    NonFinite {
        /// The file.
        file: String,
        /// The key.
        key: &'static str,
        /// Row.
        row: usize,
        /// Column.
        col: usize,
        /// The value.
        value: f64,
    },
    /// Episode boundaries are inconsistent with the transitions.
    #[error("{file}: episode boundaries do not line up at row {row}: {reason}")]
    Boundary {
        /// The file.
        file: String,
        /// The row.
        row: usize,
        /// What is inconsistent.
        reason: String,
    },
    /// Stored per-episode returns disagree with the rewards or the episode count.
    #[error("{file}: key 'episode_returns': {reason}")]
    Returns {
        /// The file.
        file: String,
        /// What is inconsistent.
        reason: String,
    },
    /// Collecting trajectories failed.
    #[error(transparent)]
    Collect(#[from] super::collect::CollectError),
    /// Datasets that cannot be concatenated, or a layout that cannot be written.
    #[error("{file}: {reason}")]
    Invalid {
        /// The file (or `<memory>`).
        file: String,
        /// What is wrong.
        reason: String,
    },
}
