//! CILO and its baselines: the six steps (`cilo.rs`), the pieces they call (`steps.rs`),
//! rollouts, the run that drives the iterations, checkpoints and evaluation.

pub mod amend;
pub mod cilo;
pub mod episode_parts;
pub mod eval;
pub mod expert_starts;
pub mod labels;
pub mod outside_policy;
pub mod rollout;
mod self_imitation;
pub mod snapshots;
pub mod state;
pub mod state_distance;
pub mod steps;
pub mod trainer;
pub mod transitions;

pub use amend::{amend_run, FIXED_ON_RESUME};
pub use eval::{
    evaluate, evaluate_at, evaluate_ensemble, evaluate_play, evaluate_snapshots, Episodes,
    Evaluation, Play, EVAL_SEED_OFFSET,
};
pub use labels::{label_report, LabelReport};
pub use outside_policy::{evaluate_outside_policy, play_run_episode, OutsideScore};
pub use trainer::{rng_for, References, Trainer};

use std::path::Path;

/// Errors of training and evaluation.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// The run directory is already in use.
    #[error("{0} already exists and is not empty; use --resume to continue that run, or pick another --out")]
    RunExists(String),
    /// An existing run directory was configured differently from what is asked of it now.
    #[error("{dir}: this run was configured with {stored}, but {asked} is asked now; use another --out (or the run's own settings) to keep runs and their table consistent, or, where only more iterations are asked, `cilo reproduce --extend` to extend the run")]
    ConfigMismatch {
        /// The run directory.
        dir: String,
        /// The stored settings that differ (`key = value`, comma-separated).
        stored: String,
        /// The asked settings that differ.
        asked: String,
    },
    /// A resumed run was asked to change a setting it must keep.
    #[error("{dir}: `{key}` cannot change when a run is resumed (it is {stored}, {asked} was asked): it fixes the run's data, its networks or what it is; start a new run instead")]
    FixedOnResume {
        /// The run directory.
        dir: String,
        /// The dotted key.
        key: String,
        /// Its stored value.
        stored: String,
        /// The asked value.
        asked: String,
    },
    /// A resumed run was asked for fewer iterations than it has done.
    #[error("{dir}: the run has done {done} iterations, so it cannot be set to {asked}")]
    IterationsDone {
        /// The run directory.
        dir: String,
        /// The asked iteration count.
        asked: usize,
        /// Iterations done.
        done: usize,
    },
    /// A file of the run could not be read or written.
    #[error("{path}: {message}")]
    File {
        /// The file or directory.
        path: String,
        /// What went wrong.
        message: String,
    },
    /// A file of the run holds something it should not.
    #[error("{0}")]
    Corrupt(String),
    /// An argument is outside the values it can take.
    #[error("{0}")]
    Argument(String),
    /// The configuration is invalid.
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    /// A dataset is invalid.
    #[error(transparent)]
    Data(#[from] crate::data::DataError),
    /// The environment failed.
    #[error(transparent)]
    Env(#[from] envs::EnvError),
    /// A network failed.
    #[error("network: {0}")]
    Nn(#[from] crate::nn::NnError),
    /// A checkpoint could not be written or read.
    #[error(transparent)]
    Checkpoint(#[from] state::CheckpointError),
    /// A rollout failed.
    #[error("rollout: {0}")]
    Rollout(#[from] rollout::RolloutError),
    /// A signature could not be computed.
    #[error("signature: {0}")]
    Signature(pathsig::SigError),
    /// The plot could not be drawn.
    #[error("plot: {0}")]
    Plot(String),
    /// Another process is training the run.
    #[error(transparent)]
    Locked(#[from] crate::run::lock::LockError),
}

impl TrainError {
    /// A file error at `path`.
    pub fn file(path: &Path, e: impl std::fmt::Display) -> TrainError {
        TrainError::File {
            path: path.display().to_string(),
            message: e.to_string(),
        }
    }
}
