//! Replaying an action sequence from a given state.

use crate::{Env, EnvError};

/// The result of [`replay`] for `T` actions and observations of size `d`.
#[derive(Debug, Clone, PartialEq)]
pub struct Replay {
    /// Observations, `(T + 1, d)` row-major; row 0 is the observation of the initial state.
    pub obs: Vec<f64>,
    /// Observation size `d`.
    pub obs_dim: usize,
    /// Rewards, `T`.
    pub rewards: Vec<f64>,
    /// `terminated` flags, `T`.
    pub terminated: Vec<bool>,
    /// `truncated` flags, `T` (true from step `max_episode_steps` on).
    pub truncated: Vec<bool>,
}

/// Resets `env` to `(qpos0, qvel0)` (Gymnasium: `reset()` then `set_state(qpos0, qvel0)`) and
/// applies `actions`, `(T, |a|)` row-major. Stepping goes on after a termination exactly as
/// MuJoCo simulates it; the flags say what Gymnasium would report at each step.
pub fn replay(
    env: &mut dyn Env,
    qpos0: &[f64],
    qvel0: &[f64],
    actions: &[f64],
) -> Result<Replay, EnvError> {
    let a = env.action_dim();
    if a == 0 || !actions.len().is_multiple_of(a) {
        return Err(EnvError::Shape {
            env: env.id().to_string(),
            problem: format!(
                "actions have {} entries, not a multiple of the action size {a}",
                actions.len()
            ),
        });
    }
    let t = actions.len() / a;
    let d = env.obs_dim();
    let mut obs = vec![0.0; (t + 1) * d];
    obs[..d].copy_from_slice(&env.reset_to_state(qpos0, qvel0)?);
    let mut rewards = Vec::with_capacity(t);
    let mut terminated = Vec::with_capacity(t);
    let mut truncated = Vec::with_capacity(t);
    for (i, action) in actions.chunks_exact(a).enumerate() {
        let o = env.step_into(action, &mut obs[(i + 1) * d..(i + 2) * d])?;
        rewards.push(o.reward);
        terminated.push(o.terminated);
        truncated.push(o.truncated);
    }
    Ok(Replay {
        obs,
        obs_dim: d,
        rewards,
        terminated,
        truncated,
    })
}
