//! The uniform random policy (the random pool and R_random).

use rand::{Rng, RngCore};

use super::{BoxBounds, Policy};

/// Samples each action dimension uniformly in [low, high] from the caller's RNG.
#[derive(Debug, Clone, PartialEq)]
pub struct RandomPolicy {
    obs_dim: usize,
    bounds: BoxBounds,
}

impl RandomPolicy {
    /// A random policy for an environment with these sizes and bounds.
    pub fn new(obs_dim: usize, bounds: BoxBounds) -> Self {
        RandomPolicy { obs_dim, bounds }
    }
}

impl Policy for RandomPolicy {
    fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    fn act_dim(&self) -> usize {
        self.bounds.low.len()
    }

    fn act(&self, _obs: &[f64], _step: usize, rng: &mut dyn RngCore) -> Vec<f64> {
        self.bounds
            .low
            .iter()
            .zip(&self.bounds.high)
            .map(|(&lo, &hi)| {
                if hi > lo && (hi - lo).is_finite() {
                    rng.random_range(lo..=hi)
                } else {
                    lo
                }
            })
            .collect()
    }
}
