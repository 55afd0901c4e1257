//! Policies that produce actions from observations: SB3 RL-Zoo experts ([`ZooPolicy`]),
//! linear controllers ([`LinearPolicy`]) and the uniform random policy ([`RandomPolicy`]).
//!
//! Loading never executes code from a file: pickles are read by a restricted unpickler that
//! knows only the globals a state dict or a VecNormalize file needs.

mod error;
mod linear;
mod mlp;
mod noisy;
pub mod pickle;
mod random;
mod torch;
mod vecnorm;
mod zipread;
mod zoo;

use std::path::Path;

use rand::RngCore;

pub use error::PolicyError;
pub use linear::LinearPolicy;
pub use mlp::{Activation, Dense};
pub use noisy::NoisyPolicy;
pub use random::RandomPolicy;
pub use torch::{load_state_dict, Tensor};
pub use vecnorm::{load_vecnormalize, ObsNormalizer};
pub use zoo::{Algo, ZooOptions, ZooPolicy};

/// Bounds of a box action space.
#[derive(Debug, Clone, PartialEq)]
pub struct BoxBounds {
    /// Lower bounds.
    pub low: Vec<f64>,
    /// Upper bounds.
    pub high: Vec<f64>,
}

/// Maps observations to actions.
///
/// `obs` has [`Policy::obs_dim`] entries (the environment's observation); `step` is the number
/// of environment steps already taken in the current episode (0 right after reset), which
/// time-aware agents need; `rng` is used only by stochastic policies, so runs are reproducible
/// from the caller's seed. Policies hold no per-episode state, so one instance can serve many
/// threads.
pub trait Policy: Send + Sync {
    /// Observation size expected.
    fn obs_dim(&self) -> usize;
    /// Action size produced.
    fn act_dim(&self) -> usize;
    /// The action for one observation.
    fn act(&self, obs: &[f64], step: usize, rng: &mut dyn RngCore) -> Vec<f64>;
    /// Actions for `steps.len()` observations stored row-major in `obs`, row-major out.
    fn act_batch(&self, obs: &[f64], steps: &[usize], rng: &mut dyn RngCore) -> Vec<f64> {
        let d = self.obs_dim().max(1);
        obs.chunks(d)
            .zip(steps)
            .flat_map(|(o, &s)| self.act(o, s, rng))
            .collect()
    }
}

/// Loads a policy from a command-line style spec: `random`, an SB3 zoo `.zip`, or a linear
/// controller `.npy`. `obs_dim` and `bounds` describe the environment; `zero_pad` allows feeding
/// shorter observations to zoo agents that expect more (the Ant agents).
pub fn load_policy(
    spec: &str,
    obs_dim: usize,
    bounds: BoxBounds,
    zero_pad: bool,
) -> Result<Box<dyn Policy>, PolicyError> {
    if spec == "random" {
        return Ok(Box::new(RandomPolicy::new(obs_dim, bounds)));
    }
    let path = Path::new(spec);
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().to_lowercase())
        .unwrap_or_default();
    match ext.as_str() {
        "zip" => {
            let p = ZooPolicy::load(
                path,
                &ZooOptions {
                    env_obs_dim: Some(obs_dim),
                    zero_pad,
                    ..ZooOptions::default()
                },
            )?;
            if p.act_dim() != bounds.low.len() {
                return Err(PolicyError::Dims {
                    file: spec.to_string(),
                    reason: format!(
                        "the agent produces {} actions but the environment takes {}",
                        p.act_dim(),
                        bounds.low.len()
                    ),
                });
            }
            Ok(Box::new(p))
        }
        "npy" => Ok(Box::new(LinearPolicy::load(path, bounds, Some(obs_dim))?)),
        _ => Err(PolicyError::Unsupported {
            file: spec.to_string(),
            reason: "expected 'random', an SB3 zoo .zip or a linear W .npy".into(),
        }),
    }
}
