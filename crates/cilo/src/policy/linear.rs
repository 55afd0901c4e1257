//! A linear controller from a .npy matrix W of shape (obs_dim + 1, act_dim):
//! action = clip([obs, 1] @ W, low, high).

use std::path::Path;

use rand::RngCore;

use super::error::PolicyError;
use super::{BoxBounds, Policy};
use crate::io::read_npy;

/// `clip([obs, 1] @ W, low, high)`.
#[derive(Debug, Clone, PartialEq)]
pub struct LinearPolicy {
    obs_dim: usize,
    act_dim: usize,
    /// (obs_dim + 1, act_dim) row-major.
    w: Vec<f64>,
    bounds: BoxBounds,
}

impl LinearPolicy {
    /// Builds the policy from W ((obs_dim + 1) x act_dim, row-major) and action bounds.
    pub fn new(w: Vec<f64>, obs_dim: usize, bounds: BoxBounds) -> Result<Self, PolicyError> {
        let act_dim = bounds.low.len();
        if w.len() != (obs_dim + 1) * act_dim {
            return Err(PolicyError::Dims {
                file: "<memory>".into(),
                reason: format!(
                    "W has {} entries, expected ({obs_dim} + 1) x {act_dim}",
                    w.len()
                ),
            });
        }
        Ok(LinearPolicy {
            obs_dim,
            act_dim,
            w,
            bounds,
        })
    }

    /// Reads W from a .npy file of shape (obs_dim + 1, act_dim); the action bounds come from the
    /// environment. `env_obs_dim`, when given, is checked.
    pub fn load(
        path: &Path,
        bounds: BoxBounds,
        env_obs_dim: Option<usize>,
    ) -> Result<Self, PolicyError> {
        let file = path.display().to_string();
        let a = read_npy(path)?;
        let w = a.to_f64().map_err(|e| PolicyError::Invalid {
            file: file.clone(),
            reason: format!("W: {e}"),
        })?;
        let act_dim = bounds.low.len();
        let rows = match a.shape.as_slice() {
            [r, c] if *c == act_dim && *r >= 1 => *r,
            [r] if act_dim == 1 && *r >= 1 => *r,
            other => {
                return Err(PolicyError::Dims {
                    file,
                    reason: format!(
                        "W has shape {other:?}, expected (obs_dim + 1, {act_dim}) for a {act_dim}-dim action"
                    ),
                })
            }
        };
        if let Some(d) = env_obs_dim {
            if rows != d + 1 {
                return Err(PolicyError::Dims {
                    file,
                    reason: format!(
                        "W has {rows} rows but the environment's {d}-dim observation needs {}",
                        d + 1
                    ),
                });
            }
        }
        if let Some(i) = w.iter().position(|x| !x.is_finite()) {
            return Err(PolicyError::Invalid {
                file,
                reason: format!("W holds a non-finite value at index {i}"),
            });
        }
        Self::new(w, rows - 1, bounds)
    }
}

impl Policy for LinearPolicy {
    fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    fn act_dim(&self) -> usize {
        self.act_dim
    }

    fn act(&self, obs: &[f64], _step: usize, _rng: &mut dyn RngCore) -> Vec<f64> {
        (0..self.act_dim)
            .map(|j| {
                let mut y = self.w[self.obs_dim * self.act_dim + j];
                for (i, x) in obs.iter().take(self.obs_dim).enumerate() {
                    y += x * self.w[i * self.act_dim + j];
                }
                y.clamp(self.bounds.low[j], self.bounds.high[j])
            })
            .collect()
    }
}
