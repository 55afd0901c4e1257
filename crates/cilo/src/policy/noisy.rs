//! A policy with Gaussian noise on its actions: a "noisy expert" whose demonstrations cover
//! more of the state space than the noiseless controller's.

use rand::RngCore;
use rand_distr::{Distribution, StandardNormal};

use super::{BoxBounds, Policy};

/// `clip(inner(obs) + sigma * N(0, 1), bounds)`, per action dimension.
pub struct NoisyPolicy<P> {
    inner: P,
    sigma: f64,
    bounds: BoxBounds,
}

impl<P: Policy> NoisyPolicy<P> {
    /// Wraps `inner` with noise of standard deviation `sigma` (in action units).
    pub fn new(inner: P, sigma: f64, bounds: BoxBounds) -> Self {
        NoisyPolicy {
            inner,
            sigma,
            bounds,
        }
    }
}

impl<P: Policy> Policy for NoisyPolicy<P> {
    fn obs_dim(&self) -> usize {
        self.inner.obs_dim()
    }

    fn act_dim(&self) -> usize {
        self.inner.act_dim()
    }

    fn act(&self, obs: &[f64], step: usize, rng: &mut dyn RngCore) -> Vec<f64> {
        let mut a = self.inner.act(obs, step, rng);
        for (j, x) in a.iter_mut().enumerate() {
            let n: f64 = StandardNormal.sample(rng);
            *x = (*x + self.sigma * n).clamp(self.bounds.low[j], self.bounds.high[j]);
        }
        a
    }
}
