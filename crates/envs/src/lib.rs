//! Gymnasium-v5-exact MuJoCo environments, single and vectorised.
//!
//! The tasks (`Hopper-v5`, `HalfCheetah-v5`, `Ant-v5`, `Swimmer-v5`, `InvertedPendulum-v5`,
//! `Walker2d-v5`) equal Gymnasium 1.4's v5 classes with default arguments, run on MuJoCo 3.17.0
//! (the library of the PyPI wheel `mujoco==3.17.0`): the same MJCF models (embedded, copied from
//! the `gymnasium==1.4.0` wheel), frame skip, observation layout, reward terms, termination rules
//! and a 1000-step time limit reported as `truncated`. Replaying the same initial state and
//! actions gives Gymnasium's observations, rewards and flags (checked to 1e-9 by
//! `tests/parity.rs`).
//!
//! One deliberate difference: the reset noise has Gymnasium's distributions and scales but is
//! drawn from a seeded Rust generator (ChaCha8), so `reset(Some(seed))` does not reproduce
//! numpy's numbers for the same seed. Actions are `f64`; Gymnasium computes the control cost in
//! the action's dtype, so it equals ours exactly for `float64` actions.
//!
//! Building: MuJoCo comes from the PyPI wheel, unpacked into `vendor/mujoco` by
//! `scripts/setup --lib`, which the build runs by itself when the library is missing (through
//! `tools/pkg-config`, which `.cargo/config.toml` sets as `PKG_CONFIG`, and through `build.rs`).
//! The build copies the library next to the binaries and links them with the rpath
//! `$ORIGIN:$ORIGIN/..`, so they run without `LD_LIBRARY_PATH`. `scripts/setup` (no argument)
//! also makes the Python venv that `tests/parity.rs` needs.
//!
//! ```no_run
//! let mut env = envs::make("Hopper-v5").unwrap();
//! let mut obs = env.reset(Some(0));
//! let step = env.step(&[0.1, -0.2, 0.3]).unwrap();
//! obs = step.obs;
//! # let _ = obs;
//! ```

#![warn(missing_docs)]

pub mod bench;
mod env;
mod error;
mod gym_env;
mod params;
mod registry;
mod replay;
mod sim;
mod space;
mod tasks;
mod vec_env;

pub use env::{Env, RewardTerms, Step, StepOutcome};
pub use error::EnvError;
pub use registry::{ids, make, registry, EnvInfo};
pub use replay::{replay, Replay};
pub use space::BoxSpace;
pub use vec_env::{VecEnv, VecStep, CHUNKS_PER_THREAD};
