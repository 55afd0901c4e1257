//! A policy from outside a run (an SB3 zoo agent, a linear controller, the random policy)
//! scored on the run's own evaluation episodes, with the run's references: what the expert
//! that recorded the run's data scores on the episodes its learners are scored on.

use std::path::Path;

use serde::Serialize;

use super::eval::{EpisodeSpread, Episodes};
use super::steps::mean_std;
use super::trainer::{open_run, References};
use super::TrainError;
use crate::data::{collect, Budget};
use crate::policy::{load_policy, BoxBounds};

/// The most episodes an outside policy can be scored on. `cilo eval` plays a run's episodes in
/// 50 environment copies, copy `k` from seed `first + k`; later episodes continue in the same
/// copies, so only the first 50 start states can be replayed one by one.
pub const MAX_OUTSIDE_EPISODES: usize = 50;

/// What [`evaluate_outside_policy`] reports.
#[derive(Debug, Clone, Serialize)]
pub struct OutsideScore {
    /// The policy, as given (`random`, a `.zip` or a `.npy`).
    pub policy: String,
    /// The run's environment spec, which the policy was played in.
    pub env: String,
    /// Episodes played.
    pub episodes: usize,
    /// The environment seed of the first episode (episode `k`: this + `k`).
    pub first_seed: u64,
    /// Mean P.
    pub p_mean: f64,
    /// Standard deviation of P over the episodes (divisor n).
    pub p_std: f64,
    /// Average episodic return.
    pub aer_mean: f64,
    /// Standard deviation of the returns (divisor n).
    pub aer_std: f64,
    /// Every episode's return, in episode order.
    pub returns: Vec<f64>,
    /// The typical episode's P and how many went wrong.
    pub spread: EpisodeSpread,
    /// Episodes that ended by the task's rule (a fall) before the time limit.
    pub terminated: usize,
    /// The run's references, which P is measured against.
    pub references: References,
}

/// Plays `spec` (see [`load_policy`]; `zero_pad` feeds zoo agents that expect longer
/// observations the env's zero-padded) on the episodes `cilo eval` plays for the run in `dir`,
/// in the run's environment, and scores it against the run's references.
pub fn evaluate_outside_policy(
    dir: &Path,
    spec: &str,
    zero_pad: bool,
    episodes: Episodes,
) -> Result<OutsideScore, TrainError> {
    if episodes.count == 0 || episodes.count > MAX_OUTSIDE_EPISODES {
        return Err(TrainError::Corrupt(format!(
            "an outside policy plays 1 to {MAX_OUTSIDE_EPISODES} of the run's episodes (the start \
             states that can be replayed one by one), not {}",
            episodes.count
        )));
    }
    let (cfg, _, _, references) = open_run(dir)?;
    let env = envs::make(&cfg.env)?;
    let space = env.action_space();
    let bounds = BoxBounds {
        low: space.low.clone(),
        high: space.high.clone(),
    };
    let obs_dim = env.obs_dim();
    drop(env);
    let policy = load_policy(spec, obs_dim, bounds, zero_pad)
        .map_err(|e| TrainError::Corrupt(format!("--policy {spec}: {e}")))?;
    let first_seed = episodes.first_for(cfg.seed);
    let budget = Budget {
        episodes: Some(episodes.count),
        steps: None,
    };
    // `collect` resets episode k with seed first + k, as the evaluation's copy k is reset.
    let data = collect(&cfg.env, policy.as_ref(), budget, first_seed, &|_| {})
        .map_err(|e| TrainError::Corrupt(format!("playing {spec} in {}: {e}", cfg.env)))?;
    let returns = data.returns().unwrap_or(&[]).to_vec();
    if returns.len() != episodes.count {
        return Err(TrainError::Corrupt(format!(
            "playing {spec} in {}: {} episodes ended, {} were asked",
            cfg.env,
            returns.len(),
            episodes.count
        )));
    }
    let p = references.p_of(&returns);
    let (p_mean, p_std) = mean_std(&p);
    let (aer_mean, aer_std) = mean_std(&returns);
    // An episode ended by the task's rule has its last transition marked terminal.
    let terminated = match &data.terminals {
        Some(t) => data
            .episodes()
            .filter(|r| !r.is_empty() && t[r.end - 1])
            .count(),
        None => 0,
    };
    Ok(OutsideScore {
        policy: spec.to_string(),
        env: cfg.env.clone(),
        episodes: episodes.count,
        first_seed,
        p_mean,
        p_std,
        aer_mean,
        aer_std,
        spread: EpisodeSpread::of(&p),
        returns,
        terminated,
        references,
    })
}
