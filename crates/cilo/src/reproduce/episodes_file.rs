//! `episodes.csv`: every tabled seed's evaluation episodes, one line each, so that a table's
//! rows can be compared episode by episode (or resampled) after their run directories are
//! gone.

use serde::Serialize;

use super::expert_agents::AgentRow;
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
