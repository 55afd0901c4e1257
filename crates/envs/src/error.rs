//! The error type of this crate.

/// Everything that can go wrong when making, stepping or replaying an environment.
#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    /// The id before the first `:` is not a registered environment.
    #[error("unknown environment id '{id}'; valid ids: {valid}")]
    UnknownId {
        /// The id that was asked for.
        id: String,
        /// The registered ids, comma separated.
        valid: String,
    },
    /// A keyword option that the environment does not have.
    #[error("{env}: unknown option '{option}'; valid options: {valid}")]
    UnknownOption {
        /// The environment id.
        env: String,
        /// The option that was given.
        option: String,
        /// The valid options with their defaults.
        valid: String,
    },
    /// A keyword option whose value could not be parsed or is out of range.
    #[error("{env}: bad value '{value}' for option '{option}': expected {expected}")]
    BadOption {
        /// The environment id.
        env: String,
        /// The option name.
        option: String,
        /// The value that was given.
        value: String,
        /// What a valid value looks like.
        expected: String,
    },
    /// An action with the wrong number of entries.
    #[error("{env}: action has {got} entries, expected {expected}")]
    ActionLength {
        /// The environment id.
        env: String,
        /// The number of entries given.
        got: usize,
        /// The size of the action space.
        expected: usize,
    },
    /// An action with a NaN or infinite entry.
    #[error("{env}: action entry {index} is not finite ({value})")]
    ActionNotFinite {
        /// The environment id.
        env: String,
        /// The index of the first bad entry.
        index: usize,
        /// Its value.
        value: f64,
    },
    /// A state (qpos/qvel) of the wrong size or with non-finite entries.
    #[error("{env}: bad state: {problem}")]
    BadState {
        /// The environment id.
        env: String,
        /// What is wrong.
        problem: String,
    },
    /// Batched input of the wrong shape (vectorised env, replay).
    #[error("{env}: {problem}")]
    Shape {
        /// The environment id.
        env: String,
        /// What is wrong.
        problem: String,
    },
    /// MuJoCo could not load or allocate the model.
    #[error("{env}: MuJoCo failed: {message}")]
    Mujoco {
        /// The environment id.
        env: String,
        /// MuJoCo's message.
        message: String,
    },
}
