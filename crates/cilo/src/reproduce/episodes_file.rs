//! `episodes.csv`: every tabled seed's evaluation episodes, one line each, so that a table's
//! rows can be compared episode by episode (or resampled) after their run directories are
//! gone.

use serde::Serialize;

use super::expert_agents::AgentRow;
use super::intervals::{paired_difference_interval, Interval};
use super::ResultRow;
use crate::algo::eval::EVAL_COPIES;

/// The name of the file in a reproduction's directory.
pub const FILE: &str = "episodes.csv";

/// The `method` column of an expert agent's episodes.
pub const AGENT_METHOD: &str = "expert-agent";

/// One seed's evaluation episodes (their P are the row's `episode_p` of the same seed).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SeedEpisodes {
    /// The run's seed.
    pub seed: u64,
    /// The environment seed of its first episode: episode `k < 50` starts from this + `k`.
    pub first_env_seed: u64,
    /// Every episode's return, in episode order.
    pub returns: Vec<f64>,
}

/// `episodes.csv`: a header, then one line per episode of every row's seeds (the agents' with
/// method [`AGENT_METHOD`]). `env_seed` is the seed its start state was drawn from, empty for
/// episodes past the 50th, which continue in the evaluation's 50 environment copies.
pub fn csv(rows: &[ResultRow], agents: &[AgentRow]) -> String {
    let mut out = String::from("task,method,seed,episode,env_seed,return,p\n");
    let all = rows
        .iter()
        .map(|r| {
            (
                r.task.as_str(),
                r.method.as_str(),
                &r.seed_episodes,
                &r.episode_p,
            )
        })
        .chain(agents.iter().map(|a| {
            (
                a.task.as_str(),
                AGENT_METHOD,
                &a.seed_episodes,
                &a.episode_p,
            )
        }));
    for (task, method, seeds, episode_p) in all {
        for (s, ps) in seeds.iter().zip(episode_p) {
            for (k, (ret, p)) in s.returns.iter().zip(ps).enumerate() {
                let env_seed = if k < EVAL_COPIES {
                    s.first_env_seed.wrapping_add(k as u64).to_string()
                } else {
                    String::new()
                };
                out.push_str(&format!(
                    "{task},{method},{},{k},{env_seed},{ret},{p}\n",
                    s.seed
                ));
            }
        }
    }
    out
}

/// The paired interval of `a - b` ([`paired_difference_interval`]) for two rows given by their
/// seeds' episodes and P (`seed_episodes`, `episode_p`), where they have the same seeds, each
/// from the same first environment seed and with as many episodes, so that episode k of a seed
/// started from the same state under both; `None` otherwise.
pub fn paired_interval(
    a: (&[SeedEpisodes], &[Vec<f64>]),
    b: (&[SeedEpisodes], &[Vec<f64>]),
) -> Option<Interval> {
    let ((a_seeds, a_p), (b_seeds, b_p)) = (a, b);
    let same = a_seeds.len() == a_p.len()
        && b_seeds.len() == b_p.len()
        && a_seeds.len() == b_seeds.len()
        && a_seeds
            .iter()
            .zip(b_seeds)
            .all(|(x, y)| x.seed == y.seed && x.first_env_seed == y.first_env_seed)
        && a_p.iter().zip(b_p).all(|(x, y)| x.len() == y.len());
    if !same {
        return None;
    }
    let pairs: Vec<(&[f64], &[f64])> = a_p.iter().zip(b_p).map(|(x, y)| (&x[..], &y[..])).collect();
    paired_difference_interval(&pairs)
}
