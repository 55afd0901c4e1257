//! The agents that recorded the expert sets, played on the table's own evaluation episodes
//! (`cilo reproduce --expert-agents DIR`).
//!
//! P's expert reference is the mean return of the expert set's own episodes, whose start
//! states are not the ones the learners are scored on. The agent that recorded the set, played
//! on every seed's evaluation episodes, says what the expert itself scores there: where it is
//! under 1.0 the set's episodes were luckier than the table's, and a learner level with it is
//! as good as the expert on them. Which agent recorded which set is data
//! (`presets/expert-agents.toml`), found by the expert file's name.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::episodes_file::SeedEpisodes;
use super::intervals::{difference_interval, Interval, Verdict};
use super::ResultRow;
use crate::algo::eval::{EpisodeSpread, FAILED_BELOW};
use crate::algo::{evaluate_outside_policy, Episodes, TrainError};
use crate::policy::{load_policy, BoxBounds};

/// The agents of the expert sets, by the set's file name without `.npz`.
const AGENTS: &str = include_str!("../../presets/expert-agents.toml");

/// The name of the table of [`csv`] in a reproduction's directory.
pub const CSV_FILE: &str = "expert-agents.csv";

/// `presets/expert-agents.toml`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct AgentsFile {
    agents: BTreeMap<String, AgentEntry>,
}

/// One entry of `presets/expert-agents.toml`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct AgentEntry {
    policy: String,
    #[serde(default)]
    zero_pad: bool,
}

/// The agent that recorded one task's expert set.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ExpertAgent {
    /// The expert set, as its file is named without `.npz` (e.g. `Hopper-v5_trpo`).
    pub set: String,
    /// The agent's file under the agents' directory, as `presets/expert-agents.toml` names it.
    pub name: String,
    /// The agent's file: an SB3 zoo `.zip` or a linear controller's `.npy`.
    pub path: PathBuf,
    /// Whether the agent reads the observation zero-padded to the length it was trained on.
    pub zero_pad: bool,
}

impl ExpertAgent {
    /// The agent as [`load_policy`] and [`evaluate_outside_policy`] take it.
    pub fn spec(&self) -> String {
        self.path.display().to_string()
    }
}

/// The expert sets that `presets/expert-agents.toml` names an agent for, in order.
pub fn known_sets() -> Result<Vec<String>, TrainError> {
    Ok(parse()?.agents.into_keys().collect())
}

fn parse() -> Result<AgentsFile, TrainError> {
    toml::from_str(AGENTS)
        .map_err(|e| TrainError::Corrupt(format!("presets/expert-agents.toml (built in): {e}")))
}

/// The agent that recorded the expert set `expert` (found by its file name), with its file
/// under `root`. Errors name the set when no agent is known for it, and the file when it is not
/// under `root`.
pub fn agent_for(root: &Path, expert: &Path) -> Result<ExpertAgent, TrainError> {
    let set = expert
        .file_name()
        .and_then(|n| n.to_str())
        .and_then(|n| n.strip_suffix(".npz"))
        .ok_or_else(|| TrainError::file(expert, "expected an expert file named `TASK_AGENT.npz`"))?
        .to_string();
    let agents = parse()?.agents;
    let Some(entry) = agents.get(&set) else {
        return Err(TrainError::file(
            expert,
            format!(
                "--expert-agents: no agent is known for the expert set `{set}` (presets/expert-agents.toml names one for {}); leave out --expert-agents, or name the file after the agent that recorded it",
                agents.keys().map(|k| format!("`{k}`")).collect::<Vec<_>>().join(", ")
            ),
        ));
    };
    let path = root.join(&entry.policy);
    if !path.is_file() {
        return Err(TrainError::file(
            &path,
            format!(
                "--expert-agents: the agent that recorded `{set}` is not there (expected `{}` under {})",
                entry.policy,
                root.display()
            ),
        ));
    }
    Ok(ExpertAgent {
        set,
        name: entry.policy.clone(),
        path,
        zero_pad: entry.zero_pad,
    })
}

/// Checks, before anything is trained, that `agent` loads and acts in `env` (its observation
/// and action lengths).
pub fn check(agent: &ExpertAgent, env: &str) -> Result<(), TrainError> {
    let e = envs::make(env)?;
    let space = e.action_space();
    let bounds = BoxBounds {
        low: space.low.clone(),
        high: space.high.clone(),
    };
    load_policy(&agent.spec(), e.obs_dim(), bounds, agent.zero_pad)
        .map(drop)
        .map_err(|err| TrainError::file(&agent.path, format!("--expert-agents: {err}")))
}

/// How a task's expert agent does on the table's evaluation episodes.
#[derive(Debug, Clone, Serialize)]
pub struct AgentRow {
    /// Task.
    pub task: String,
    /// The expert set the agent recorded.
    pub set: String,
    /// The agent's file under the agents' directory.
    pub agent: String,
    /// The seeds whose episodes it played, in order.
    pub seeds: Vec<u64>,
    /// Its P on each seed's episodes.
    pub p_seeds: Vec<f64>,
    /// Mean of `p_seeds`.
    pub p_mean: f64,
    /// Their standard deviation (divisor n).
    pub p_std: f64,
    /// All seeds' episodes together: the median episode and those that went wrong.
    pub spread: EpisodeSpread,
    /// Episodes that ended by the task's rule (a fall), all seeds together.
    pub terminated: usize,
    /// Each seed's episode scores, in order.
    #[serde(skip)]
    pub episode_p: Vec<Vec<f64>>,
    /// Each seed's episodes, in order (`episodes.csv`).
    #[serde(skip)]
    pub seed_episodes: Vec<SeedEpisodes>,
}

/// Plays `agent` on the evaluation episodes of each `(seed, run directory, episodes)`, in the
/// runs' environment and against their references ([`evaluate_outside_policy`]).
pub fn evaluate_row(
    task: &str,
    agent: &ExpertAgent,
    runs: &[(u64, &Path, Episodes)],
) -> Result<AgentRow, TrainError> {
    let mut seeds = Vec::with_capacity(runs.len());
    let mut p_seeds = Vec::with_capacity(runs.len());
    let mut episode_p = Vec::with_capacity(runs.len());
    let mut seed_episodes = Vec::with_capacity(runs.len());
    let mut terminated = 0;
    for &(seed, dir, episodes) in runs {
        let s = evaluate_outside_policy(dir, &agent.spec(), agent.zero_pad, episodes)?;
        episode_p.push(s.references.p_of(&s.returns));
        seed_episodes.push(SeedEpisodes {
            seed,
            first_env_seed: s.first_seed,
            returns: s.returns,
        });
        seeds.push(seed);
        p_seeds.push(s.p_mean);
        terminated += s.terminated;
    }
    let (p_mean, p_std) = crate::algo::steps::mean_std(&p_seeds);
    Ok(AgentRow {
        task: task.to_string(),
        set: agent.set.clone(),
        agent: agent.name.clone(),
        seeds,
        p_seeds,
        p_mean,
        p_std,
        spread: EpisodeSpread::of(&episode_p.concat()),
        terminated,
        episode_p,
        seed_episodes,
    })
}

/// CILO's row of the agent's task minus the agent, with the interval of the difference (both
/// resampled as the table's rows are); `None` without a CILO row.
fn cilo_minus(agent: &AgentRow, rows: &[ResultRow]) -> Option<(f64, Interval, Option<Interval>)> {
    let cilo = rows
        .iter()
        .find(|r| r.task == agent.task && r.method == "cilo")?;
    let i = difference_interval(&cilo.episode_p, &agent.episode_p)?;
    let paired = super::episodes_file::paired_interval(
        (&cilo.seed_episodes, &cilo.episode_p),
        (&agent.seed_episodes, &agent.episode_p),
    );
    Some((cilo.p_mean - agent.p_mean, i, paired))
}

/// `expert-agents.csv`: a header and one line per agent.
pub fn csv(agents: &[AgentRow], rows: &[ResultRow]) -> String {
    let mut csv = String::from(
        "task,expert_set,agent,seeds,p_mean,p_std,p_seeds,p_episode_median,episodes_failed,episodes,episodes_terminated,cilo_minus_this,cilo_minus_this_lo95,cilo_minus_this_hi95,cilo_minus_this_paired_lo95,cilo_minus_this_paired_hi95\n",
    );
    for a in agents {
        let vs = cilo_minus(a, rows).map_or(",,,,".to_string(), |(d, i, p)| {
            let paired = p.map_or(",".to_string(), |p| format!("{:.4},{:.4}", p.lo, p.hi));
            format!("{d:.4},{:.4},{:.4},{paired}", i.lo, i.hi)
        });
        csv.push_str(&format!(
            "{},{},{},{},{:.4},{:.4},{},{:.4},{},{},{},{vs}\n",
            a.task,
            a.set,
            a.agent,
            a.seeds.len(),
            a.p_mean,
            a.p_std,
            a.p_seeds
                .iter()
                .map(|p| format!("{p:.4}"))
                .collect::<Vec<_>>()
                .join(";"),
            a.spread.p_median,
            a.spread.failed,
            a.spread.episodes,
            a.terminated,
        ));
    }
    csv
}

/// The part of `results.md` on the expert agents; empty without them.
pub fn section(agents: &[AgentRow], rows: &[ResultRow]) -> String {
    if agents.is_empty() {
        return String::new();
    }
    let mut md = format!(
        "\n**The expert agents on the same episodes.** P's expert reference is the mean return of the expert set's own episodes, whose start states are not these. The agent that recorded each set (`--expert-agents`; `presets/expert-agents.toml` names it) played each seed's evaluation episodes, the start states the rows above were scored on, against the same references: where it is under 1.0 the set's episodes were luckier than these, and a learner level with it is as good as the expert here. CILO - agent resamples both as the rows are resampled above, independently and, where the agent played every seed of CILO's row, paired (episode indices drawn for both at once, as in CILO against the other methods). Also in `{CSV_FILE}`.\n\n| task | agent (expert set) | seeds | P (mean +- std over seeds) | P of each seed | median episode P | episodes under P {FAILED_BELOW} | ended by a fall | CILO - agent | 95% interval | CILO is | paired 95% interval | CILO is, paired |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|\n"
    );
    for a in agents {
        let seeds = a
            .p_seeds
            .iter()
            .map(|p| format!("{p:.3}"))
            .collect::<Vec<_>>()
            .join(", ");
        let vs = cilo_minus(a, rows).map_or("- | - | - | - | -".to_string(), |(d, i, p)| {
            let paired = p.map_or("- | -".to_string(), |p| {
                format!("[{:+.3}, {:+.3}] | {}", p.lo, p.hi, Verdict::of(p).word())
            });
            format!(
                "{d:+.3} | [{:+.3}, {:+.3}] | {} | {paired}",
                i.lo,
                i.hi,
                Verdict::of(i).word()
            )
        });
        md.push_str(&format!(
            "| {} | `{}` ({}) | {} | {:.3} +- {:.3} | {seeds} | {:.3} | {} of {} | {} | {vs} |\n",
            a.task,
            a.agent,
            a.set,
            a.seeds.len(),
            a.p_mean,
            a.p_std,
            a.spread.p_median,
            a.spread.failed,
            a.spread.episodes,
            a.terminated,
        ));
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_built_in_agents_parse_and_name_the_shared_sets() {
        let sets = known_sets().unwrap();
        for set in [
            "Hopper-v5_trpo",
            "HalfCheetah-v5_sac",
            "Ant-v5_trpo",
            "Swimmer-v5_trpo",
            "InvertedPendulum-v5_linear",
        ] {
            assert!(sets.iter().any(|s| s == set), "{set} in {sets:?}");
        }
        let agents = parse().unwrap().agents;
        assert!(agents["Ant-v5_trpo"].zero_pad);
        assert!(!agents["Hopper-v5_trpo"].zero_pad);
    }

    #[test]
    fn an_unknown_set_and_a_missing_agent_are_named() {
        let tmp = tempfile::tempdir().unwrap();
        let e = agent_for(tmp.path(), Path::new("x/Hopper-v5_mine.npz"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("Hopper-v5_mine") && e.contains("`Hopper-v5_trpo`"),
            "{e}"
        );
        let e = agent_for(tmp.path(), Path::new("x/Hopper-v5_trpo.npz"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("zoo/trpo/Hopper-v3_1/Hopper-v3.zip") && e.contains("is not there"),
            "{e}"
        );
        let e = agent_for(tmp.path(), Path::new("x/Hopper-v5_trpo.csv"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("TASK_AGENT.npz"), "{e}");
    }
}
