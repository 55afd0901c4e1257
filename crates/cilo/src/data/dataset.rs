//! The trajectory dataset: transitions (state, action, next state), episode boundaries, and
//! whatever return information the source had.

use std::ops::Range;

use super::error::DataError;

/// Float precision of the state/action arrays on disk.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Precision {
    /// float32 (the shipped expert files).
    F32,
    /// float64.
    F64,
}

/// What a summary return describes (the paper's files carry one scalar: `expert` or `random`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SummaryKind {
    /// An expert's demonstrations (`expert` key).
    Expert,
    /// A random policy's pool (`random` key).
    Random,
}

impl SummaryKind {
    /// The key the paper's layout uses.
    pub fn key(self) -> &'static str {
        match self {
            SummaryKind::Expert => "expert",
            SummaryKind::Random => "random",
        }
    }
}

/// Mean and standard deviation of episode returns, as stored in the paper's files.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReturnSummary {
    /// Expert or random.
    pub kind: SummaryKind,
    /// Mean episode return.
    pub mean: f64,
    /// Standard deviation of episode returns (population, like `numpy.std`).
    pub std: f64,
}

/// Trajectories stored as `n` transitions, row-major.
///
/// Row `i` is the transition `states[i] --actions[i]--> next_states[i]`; `episode_starts[i]` marks
/// the first transition of an episode. Within an episode `states[i] == next_states[i - 1]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Dataset {
    /// Where the data came from (a path, or `<memory>`); used in error messages.
    pub source: String,
    /// Observation dimension.
    pub obs_dim: usize,
    /// Action dimension.
    pub act_dim: usize,
    /// `n * obs_dim` states.
    pub states: Vec<f64>,
    /// `n * obs_dim` next states.
    pub next_states: Vec<f64>,
    /// `n * act_dim` actions.
    pub actions: Vec<f64>,
    /// `n` flags: first transition of an episode. Row 0 is always a start.
    pub episode_starts: Vec<bool>,
    /// `n` rewards, when recorded.
    pub rewards: Option<Vec<f64>>,
    /// `n` flags: the episode terminated (not truncated) after this transition, when recorded.
    pub terminals: Option<Vec<bool>>,
    /// Returns of the complete episodes, in order, when recorded (the last episode may be
    /// incomplete and then has no entry).
    pub episode_returns: Option<Vec<f64>>,
    /// The paper's scalar summary (`expert` / `random` and `std`), when the file had one.
    pub summary: Option<ReturnSummary>,
    /// Precision the state/action arrays had on disk (and are written with).
    pub precision: Precision,
}

/// Population mean and standard deviation (like `numpy.mean` / `numpy.std`).
pub fn mean_std(x: &[f64]) -> Option<(f64, f64)> {
    if x.is_empty() {
        return None;
    }
    let n = x.len() as f64;
    let mean = x.iter().sum::<f64>() / n;
    let var = x.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n;
    Some((mean, var.sqrt()))
}

impl Dataset {
    /// An empty dataset for the given dimensions.
    pub fn empty(obs_dim: usize, act_dim: usize) -> Self {
        Dataset {
            source: "<memory>".to_string(),
            obs_dim,
            act_dim,
            states: Vec::new(),
            next_states: Vec::new(),
            actions: Vec::new(),
            episode_starts: Vec::new(),
            rewards: Some(Vec::new()),
            terminals: Some(Vec::new()),
            episode_returns: Some(Vec::new()),
            summary: None,
            precision: Precision::F64,
        }
    }

    /// Number of transitions.
    pub fn len(&self) -> usize {
        self.episode_starts.len()
    }

    /// True when there are no transitions.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// State of row `i`.
    pub fn state(&self, i: usize) -> &[f64] {
        &self.states[i * self.obs_dim..(i + 1) * self.obs_dim]
    }

    /// Next state of row `i`.
    pub fn next_state(&self, i: usize) -> &[f64] {
        &self.next_states[i * self.obs_dim..(i + 1) * self.obs_dim]
    }

    /// Action of row `i`.
    pub fn action(&self, i: usize) -> &[f64] {
        &self.actions[i * self.act_dim..(i + 1) * self.act_dim]
    }

    /// Row ranges of the episodes, in order.
    pub fn episodes(&self) -> impl Iterator<Item = Range<usize>> + '_ {
        let n = self.len();
        let mut starts: Vec<usize> = (0..n).filter(|&i| self.episode_starts[i]).collect();
        if n > 0 && starts.first() != Some(&0) {
            starts.insert(0, 0);
        }
        let ends: Vec<usize> = starts.iter().skip(1).copied().chain([n]).collect();
        starts.into_iter().zip(ends).map(|(s, e)| s..e)
    }

    /// Number of episodes (complete or not).
    pub fn n_episodes(&self) -> usize {
        self.episodes().count()
    }

    /// Returns of the complete episodes: the stored ones, else none.
    pub fn returns(&self) -> Option<&[f64]> {
        self.episode_returns.as_deref()
    }

    /// Mean and standard deviation of episode returns: from the per-episode returns when
    /// present and non-empty, else the file's summary.
    pub fn return_stats(&self) -> Option<(f64, f64)> {
        self.returns()
            .and_then(mean_std)
            .or(self.summary.map(|s| (s.mean, s.std)))
    }

    /// Checks that the observation and action dimensions fit an environment.
    pub fn validate_dims(&self, obs_dim: usize, act_dim: usize) -> Result<(), DataError> {
        for (key, found, expected, what) in [
            ("states", self.obs_dim, obs_dim, "observation"),
            ("actions", self.act_dim, act_dim, "action"),
        ] {
            if found != expected {
                return Err(DataError::Dims {
                    file: self.source.clone(),
                    key,
                    found,
                    expected,
                    what,
                });
            }
        }
        Ok(())
    }

    /// Concatenates datasets of the same dimensions; each part's first row starts an episode.
    /// Per-episode returns, rewards and terminals are kept only when every part has them.
    pub fn concat(parts: &[Dataset]) -> Result<Dataset, DataError> {
        let first = parts.first().ok_or_else(|| DataError::Invalid {
            file: "<memory>".to_string(),
            reason: "cannot concatenate zero datasets".to_string(),
        })?;
        let mut out = Dataset::empty(first.obs_dim, first.act_dim);
        out.precision = first.precision;
        for (k, p) in parts.iter().enumerate() {
            if (p.obs_dim, p.act_dim) != (first.obs_dim, first.act_dim) {
                return Err(DataError::Invalid {
                    file: p.source.clone(),
                    reason: format!(
                        "cannot concatenate: dimensions (obs {}, act {}) differ from {}'s (obs {}, act {})",
                        p.obs_dim, p.act_dim, first.source, first.obs_dim, first.act_dim
                    ),
                });
            }
            out.states.extend_from_slice(&p.states);
            out.next_states.extend_from_slice(&p.next_states);
            out.actions.extend_from_slice(&p.actions);
            let at = out.episode_starts.len();
            out.episode_starts.extend_from_slice(&p.episode_starts);
            if at < out.episode_starts.len() {
                out.episode_starts[at] = true;
            }
            out.rewards = match (out.rewards.take(), &p.rewards) {
                (Some(mut a), Some(b)) => {
                    a.extend_from_slice(b);
                    Some(a)
                }
                _ => None,
            };
            out.terminals = match (out.terminals.take(), &p.terminals) {
                (Some(mut a), Some(b)) => {
                    a.extend_from_slice(b);
                    Some(a)
                }
                _ => None,
            };
            out.episode_returns = match (out.episode_returns.take(), &p.episode_returns) {
                // Returns stay aligned with episodes only if no earlier part ends mid-episode.
                (Some(mut a), Some(b)) if k + 1 == parts.len() || b.len() == p.n_episodes() => {
                    a.extend_from_slice(b);
                    Some(a)
                }
                _ => None,
            };
            if p.precision == Precision::F64 {
                out.precision = Precision::F64;
            }
        }
        out.summary = None;
        if out.episode_returns.is_none() && parts.iter().all(|p| p.summary.is_some()) {
            // Keep a summary only when all parts agree on it.
            let s = first.summary;
            if parts.iter().all(|p| p.summary == s) {
                out.summary = s;
            }
        }
        Ok(out)
    }
}

/// Builds a dataset transition by transition (used when collecting rollouts).
#[derive(Debug, Clone)]
pub struct DatasetBuilder {
    data: Dataset,
    current_return: f64,
}

impl DatasetBuilder {
    /// A builder for the given dimensions.
    pub fn new(obs_dim: usize, act_dim: usize) -> Self {
        DatasetBuilder {
            data: Dataset::empty(obs_dim, act_dim),
            current_return: 0.0,
        }
    }

    /// Appends one transition. `start` marks the first step of an episode.
    #[allow(clippy::too_many_arguments)]
    pub fn push(
        &mut self,
        start: bool,
        state: &[f64],
        action: &[f64],
        reward: f64,
        next_state: &[f64],
        terminal: bool,
    ) {
        let d = &mut self.data;
        if start || d.episode_starts.is_empty() {
            self.current_return = 0.0;
        }
        d.states.extend_from_slice(state);
        d.actions.extend_from_slice(action);
        d.next_states.extend_from_slice(next_state);
        d.episode_starts.push(start || d.episode_starts.is_empty());
        if let Some(r) = d.rewards.as_mut() {
            r.push(reward);
        }
        if let Some(t) = d.terminals.as_mut() {
            t.push(terminal);
        }
        self.current_return += reward;
    }

    /// Marks the current episode complete (terminated or truncated) and records its return.
    pub fn end_episode(&mut self) -> f64 {
        let r = self.current_return;
        if let Some(v) = self.data.episode_returns.as_mut() {
            v.push(r);
        }
        self.current_return = 0.0;
        r
    }

    /// The dataset built so far.
    pub fn finish(self) -> Dataset {
        self.data
    }
}
