//! Collecting trajectories by running a policy in an environment.
//!
//! Episode `k` resets the environment with seed `seed + k` and gives the policy an RNG
//! (ChaCha8 seeded with `seed`, stream `k`), so the result depends only on the seed, not on the
//! number of threads. Episodes run in parallel (rayon); a step budget cuts the episode that
//! crosses it, which then has no entry in `episode_returns`.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use thiserror::Error;

use super::dataset::{mean_std, Dataset, DatasetBuilder, ReturnSummary, SummaryKind};
use super::error::DataError;
use crate::policy::{BoxBounds, Policy, RandomPolicy};

/// When to stop collecting.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Budget {
    /// Stop after this many complete episodes.
    pub episodes: Option<usize>,
    /// Stop after this many transitions (the last episode may be cut).
    pub steps: Option<usize>,
}

/// Why collection failed.
#[derive(Debug, Error)]
pub enum CollectError {
    /// The environment could not be made or stepped.
    #[error("environment '{spec}': {source}")]
    Env {
        /// The env spec.
        spec: String,
        /// The error.
        source: envs::EnvError,
    },
    /// The policy does not fit the environment.
    #[error("environment '{spec}' has {what} of size {env}, but the policy uses {policy}")]
    Dims {
        /// The env spec.
        spec: String,
        /// "observations" or "actions".
        what: &'static str,
        /// The environment's size.
        env: usize,
        /// The policy's size.
        policy: usize,
    },
    /// Neither an episode nor a step budget was given, or it was zero.
    #[error("give a positive number of episodes or steps to collect")]
    NoBudget,
}

/// One finished (or cut) episode.
pub(crate) struct Episode {
    pub(crate) states: Vec<f64>,
    pub(crate) actions: Vec<f64>,
    pub(crate) rewards: Vec<f64>,
    pub(crate) next_states: Vec<f64>,
    pub(crate) terminals: Vec<bool>,
    pub(crate) complete: bool,
}

/// Where an episode starts: the environment is reset with `env_seed`, then `unseeded_resets`
/// more times without a seed (continuing its generator, as a vectorised copy resets itself
/// after each of its episodes).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Start {
    pub(crate) env_seed: u64,
    pub(crate) unseeded_resets: usize,
}

/// Plays episode `k` of `policy` in `spec` from `start`, for at most `max_steps` steps and
/// never past the environment's time limit; a stochastic policy draws from the generator
/// `seed`, stream `k`.
pub(crate) fn run_episode(
    spec: &str,
    policy: &dyn Policy,
    seed: u64,
    k: u64,
    start: Start,
    max_steps: usize,
) -> Result<Episode, CollectError> {
    let env_err = |source| CollectError::Env {
        spec: spec.to_string(),
        source,
    };
    let mut env = envs::make(spec).map_err(env_err)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(k);
    let mut obs = env.reset(Some(start.env_seed));
    for _ in 0..start.unseeded_resets {
        obs = env.reset(None);
    }
    let mut ep = Episode {
        states: Vec::new(),
        actions: Vec::new(),
        rewards: Vec::new(),
        next_states: Vec::new(),
        terminals: Vec::new(),
        complete: false,
    };
    for t in 0..max_steps.min(env.max_episode_steps().max(1)) {
        let action = policy.act(&obs, t, &mut rng);
        let step = env.step(&action).map_err(env_err)?;
        ep.states.extend_from_slice(&obs);
        ep.actions.extend_from_slice(&action);
        ep.rewards.push(step.reward);
        ep.next_states.extend_from_slice(&step.obs);
        ep.terminals.push(step.terminated);
        obs = step.obs;
        if step.terminated || step.truncated {
            ep.complete = true;
            break;
        }
    }
    Ok(ep)
}

/// Runs `policy` in the environment `spec` (an `envs::make` spec) until the budget is spent and
/// returns the transitions with rewards, terminals and the returns of complete episodes.
/// `progress` is called with the number of transitions each finished episode added.
pub fn collect(
    spec: &str,
    policy: &dyn Policy,
    budget: Budget,
    seed: u64,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<Dataset, CollectError> {
    let env = envs::make(spec).map_err(|source| CollectError::Env {
        spec: spec.to_string(),
        source,
    })?;
    let (obs_dim, act_dim) = (env.obs_dim(), env.action_dim());
    let episode_len = env.max_episode_steps().max(1);
    drop(env);
    for (what, e, p) in [
        ("observations", obs_dim, policy.obs_dim()),
        ("actions", act_dim, policy.act_dim()),
    ] {
        if e != p {
            return Err(CollectError::Dims {
                spec: spec.to_string(),
                what,
                env: e,
                policy: p,
            });
        }
    }
    let max_episodes = budget.episodes.unwrap_or(usize::MAX);
    let max_steps = budget.steps.unwrap_or(usize::MAX);
    if max_episodes == 0 || max_steps == 0 || (budget.episodes.is_none() && budget.steps.is_none())
    {
        return Err(CollectError::NoBudget);
    }
    let wave = (rayon::current_num_threads() * 2).max(1);
    let mut builder = DatasetBuilder::new(obs_dim, act_dim);
    let (mut done_eps, mut done_steps, mut next_k) = (0usize, 0usize, 0u64);
    'outer: while done_eps < max_episodes && done_steps < max_steps {
        let n = wave.min(max_episodes - done_eps) as u64;
        let eps: Vec<Episode> = (next_k..next_k + n)
            .into_par_iter()
            .map(|k| {
                let start = Start {
                    env_seed: seed.wrapping_add(k),
                    unseeded_resets: 0,
                };
                let ep = run_episode(spec, policy, seed, k, start, episode_len)?;
                progress(ep.rewards.len());
                Ok(ep)
            })
            .collect::<Result<_, CollectError>>()?;
        next_k += n;
        for ep in eps {
            let len = ep.rewards.len();
            let keep = len.min(max_steps - done_steps);
            for t in 0..keep {
                builder.push(
                    t == 0,
                    &ep.states[t * obs_dim..(t + 1) * obs_dim],
                    &ep.actions[t * act_dim..(t + 1) * act_dim],
                    ep.rewards[t],
                    &ep.next_states[t * obs_dim..(t + 1) * obs_dim],
                    ep.terminals[t],
                );
            }
            done_steps += keep;
            if keep == len && ep.complete {
                builder.end_episode();
                done_eps += 1;
            }
            if done_eps >= max_episodes || done_steps >= max_steps {
                break 'outer;
            }
        }
    }
    let mut data = builder.finish();
    data.source = format!("<collected from {spec}>");
    Ok(data)
}

/// The random pool: `steps` transitions of the uniform random policy in `spec`, seeded. The
/// returns of its complete episodes give R_random; they are also stored as the dataset's
/// `random` summary.
pub fn collect_random(spec: &str, steps: usize, seed: u64) -> Result<Dataset, DataError> {
    let env = envs::make(spec).map_err(|source| CollectError::Env {
        spec: spec.to_string(),
        source,
    })?;
    let policy = RandomPolicy::new(
        env.obs_dim(),
        BoxBounds {
            low: env.action_space().low.clone(),
            high: env.action_space().high.clone(),
        },
    );
    drop(env);
    let budget = Budget {
        episodes: None,
        steps: Some(steps),
    };
    let mut data = collect(spec, &policy, budget, seed, &|_| {})?;
    data.summary = data
        .returns()
        .and_then(mean_std)
        .map(|(mean, std)| ReturnSummary {
            kind: SummaryKind::Random,
            mean,
            std,
        });
    Ok(data)
}
