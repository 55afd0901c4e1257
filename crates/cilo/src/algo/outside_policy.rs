//! A policy from outside a run (an SB3 zoo agent, a linear controller, the random policy)
//! scored on the run's own evaluation episodes, with the run's references: what the expert
//! that recorded the run's data scores on the episodes its learners are scored on.

use std::path::Path;

use rayon::prelude::*;
use serde::Serialize;

use super::eval::{EpisodeSpread, Episodes, EVAL_COPIES};
use super::steps::mean_std;
use super::trainer::{open_run, References};
use super::TrainError;
use crate::data::collect::{run_episode, CollectError, Start};
use crate::policy::{load_policy, BoxBounds, Policy};

/// What [`evaluate_outside_policy`] reports.
#[derive(Debug, Clone, Serialize)]
pub struct OutsideScore {
    /// The policy, as given (`random`, a `.zip` or a `.npy`).
    pub policy: String,
    /// The run's environment spec, which the policy was played in.
    pub env: String,
    /// Episodes played.
    pub episodes: usize,
    /// The environment seed of the first episode (episode `k < 50`: this + `k`; later ones
    /// continue in the 50 copies, see [`play_run_episode`]).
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
    if episodes.count == 0 {
        return Err(TrainError::Corrupt(
            "an outside policy plays at least one of the run's episodes, not 0".into(),
        ));
    }
    let (cfg, _, _, references) = open_run(dir)?;
    let env = envs::make(&cfg.env)?;
    let space = env.action_space();
    let bounds = BoxBounds {
        low: space.low.clone(),
        high: space.high.clone(),
    };
    let (obs_dim, space_dim) = (env.obs_dim(), env.action_dim());
    drop(env);
    let policy = load_policy(spec, obs_dim, bounds, zero_pad)
        .map_err(|e| TrainError::Corrupt(format!("--policy {spec}: {e}")))?;
    if policy.obs_dim() != obs_dim || policy.act_dim() != space_dim {
        return Err(TrainError::Corrupt(format!(
            "--policy {spec}: it maps {} observations to {} actions, and {} has {obs_dim} and \
             {space_dim}",
            policy.obs_dim(),
            policy.act_dim(),
            cfg.env
        )));
    }
    let first_seed = episodes.first_for(cfg.seed);
    let played: Vec<(f64, bool)> = (0..episodes.count)
        .into_par_iter()
        .map(|k| play_run_episode(&cfg.env, policy.as_ref(), first_seed, episodes.count, k))
        .collect::<Result<_, _>>()
        .map_err(|e| TrainError::Corrupt(format!("playing {spec} in {}: {e}", cfg.env)))?;
    let returns: Vec<f64> = played.iter().map(|&(r, _)| r).collect();
    let terminated = played.iter().filter(|&&(_, t)| t).count();
    let p = references.p_of(&returns);
    let (p_mean, p_std) = mean_std(&p);
    let (aer_mean, aer_std) = mean_std(&returns);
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

/// Plays episode `k` of an evaluation of `count` episodes from environment seed `first` as
/// `cilo eval` plays it: in environment copy `i = k mod n` of `n = min(count, 50)`, which is
/// reset with seed `first + i` and, after each of its episodes, without a seed (continuing its
/// generator), so that its `k div n`-th episode starts after as many unseeded resets. Returns
/// the episode's return and whether it ended by the task's rule (a fall) before the time limit.
/// A stochastic policy draws from a generator of its own per episode.
pub fn play_run_episode(
    spec: &str,
    policy: &dyn Policy,
    first: u64,
    count: usize,
    k: usize,
) -> Result<(f64, bool), CollectError> {
    play_copy_episode(spec, policy, first, count.clamp(1, EVAL_COPIES), k)
}

/// Episode `k` of a rollout over `n` environment copies reset with seeds `first + i`: copy
/// `k mod n`'s episode `k div n` (see [`super::rollout::rollout`]), played as `cilo collect`
/// plays an episode.
fn play_copy_episode(
    spec: &str,
    policy: &dyn Policy,
    first: u64,
    n: usize,
    k: usize,
) -> Result<(f64, bool), CollectError> {
    let start = Start {
        env_seed: first.wrapping_add((k % n) as u64),
        unseeded_resets: k / n,
    };
    // The whole episode: run_episode stops at the environment's time limit.
    let ep = run_episode(spec, policy, first, k as u64, start, usize::MAX)?;
    Ok((ep.rewards.iter().sum(), ep.terminals.last() == Some(&true)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algo::rollout::{rollout, Episode};
    use envs::VecEnv;
    use rand::{RngCore, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A deterministic controller of InvertedPendulum that keeps the pole up for a while,
    /// longer from some start states than from others.
    struct Lean(f64);

    impl Policy for Lean {
        fn obs_dim(&self) -> usize {
            4
        }
        fn act_dim(&self) -> usize {
            1
        }
        fn act(&self, obs: &[f64], _step: usize, _rng: &mut dyn RngCore) -> Vec<f64> {
            vec![(self.0 * (obs[1] + 0.3 * obs[3]) + 0.2 * obs[0]).clamp(-3.0, 3.0)]
        }
    }

    fn rolled_out(policy: &Lean, copies: usize, episodes: usize, seed: u64) -> Vec<Episode> {
        let mut venv = VecEnv::new("InvertedPendulum-v5", copies, 1).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        rollout(
            &mut venv,
            episodes,
            seed,
            |rows, n| {
                Ok((0..n)
                    .flat_map(|i| policy.act(&rows[i * 4..(i + 1) * 4], 0, &mut rng))
                    .collect())
            },
            None,
        )
        .unwrap()
    }

    #[test]
    fn an_episode_past_the_copies_starts_where_the_rollout_starts_it_whatever_the_policy() {
        let (copies, episodes, seed) = (3, 8, 100);
        let a = rolled_out(&Lean(2.0), copies, episodes, seed);
        let b = rolled_out(&Lean(6.0), copies, episodes, seed);
        // The episodes end at different steps, so copies free up in another order.
        let lens: Vec<usize> = a.iter().map(|e| e.len).collect();
        assert!(lens.iter().any(|&l| l != lens[0]), "{lens:?}");
        assert_ne!(lens, b.iter().map(|e| e.len).collect::<Vec<_>>());
        for k in 0..episodes {
            assert_eq!(a[k].states[..4], b[k].states[..4], "episode {k}'s start");
            // Replayed alone, episode k is the rollout's, return and fall.
            let alone = play_copy_episode("InvertedPendulum-v5", &Lean(2.0), seed, copies, k);
            assert_eq!(alone.unwrap(), (a[k].ret, a[k].terminated), "episode {k}");
        }
        let other = rolled_out(&Lean(2.0), copies, episodes, seed + 1);
        assert_ne!(
            other[0].states[..4],
            a[0].states[..4],
            "another seed, other starts"
        );
    }
}
