//! Consistency checks of a dataset: lengths, finiteness, episode boundaries, returns.

use super::dataset::Dataset;
use super::error::DataError;

impl Dataset {
    /// Checks everything a dataset promises: array lengths agree, values are finite, row 0
    /// starts an episode, `states[i] == next_states[i-1]` inside episodes, terminal rows end
    /// their episode, and stored episode returns match the episode count and reward sums.
    pub fn validate(&self) -> Result<(), DataError> {
        let file = || self.source.clone();
        let n = self.len();
        let rows = |key: &'static str, len: usize, width: usize| -> Result<(), DataError> {
            if width == 0 || Some(len) != n.checked_mul(width) {
                return Err(DataError::LengthMismatch {
                    file: file(),
                    key: key.to_string(),
                    len: len.checked_div(width).unwrap_or(0),
                    reference: "episode_starts",
                    expected: n,
                });
            }
            Ok(())
        };
        rows("states", self.states.len(), self.obs_dim)?;
        rows("next_states", self.next_states.len(), self.obs_dim)?;
        rows("actions", self.actions.len(), self.act_dim)?;
        if let Some(r) = &self.rewards {
            rows("rewards", r.len(), 1)?;
        }
        if let Some(t) = &self.terminals {
            rows("terminals", t.len(), 1)?;
        }
        for (key, v, w) in [
            ("states", &self.states, self.obs_dim),
            ("next_states", &self.next_states, self.obs_dim),
            ("actions", &self.actions, self.act_dim),
        ] {
            finite(&file(), key, v, w)?;
        }
        if let Some(r) = &self.rewards {
            finite(&file(), "rewards", r, 1)?;
        }
        if let Some(r) = &self.episode_returns {
            finite(&file(), "episode_returns", r, 1)?;
        }
        if n > 0 && !self.episode_starts[0] {
            return Err(DataError::Boundary {
                file: file(),
                row: 0,
                reason: "the first row must start an episode".to_string(),
            });
        }
        for i in 1..n {
            if !self.episode_starts[i] && self.state(i) != self.next_state(i - 1) {
                return Err(DataError::Boundary {
                    file: file(),
                    row: i,
                    reason: format!(
                        "row {i} continues the episode of row {} but its state differs from that row's next state",
                        i - 1
                    ),
                });
            }
        }
        if let Some(t) = &self.terminals {
            for (i, _) in t
                .iter()
                .enumerate()
                .take(n.saturating_sub(1))
                .filter(|(_, &t)| t)
            {
                if !self.episode_starts[i + 1] {
                    return Err(DataError::Boundary {
                        file: file(),
                        row: i,
                        reason: "a terminal transition must be followed by the start of an episode"
                            .to_string(),
                    });
                }
            }
        }
        if let Some(ret) = &self.episode_returns {
            let eps: Vec<_> = self.episodes().collect();
            if ret.len() != eps.len() && ret.len() + 1 != eps.len() {
                return Err(DataError::Returns {
                    file: file(),
                    reason: format!(
                        "{} returns for {} episodes (expected one per complete episode: {} or {})",
                        ret.len(),
                        eps.len(),
                        eps.len(),
                        eps.len().saturating_sub(1)
                    ),
                });
            }
            if let Some(rw) = &self.rewards {
                for (k, (range, &stored)) in eps.iter().zip(ret).enumerate() {
                    let sum: f64 = rw[range.clone()].iter().sum();
                    let tol = 1e-3 + 1e-5 * sum.abs().max(stored.abs());
                    if (sum - stored).abs() > tol {
                        return Err(DataError::Returns {
                            file: file(),
                            reason: format!(
                                "episode {k} (rows {}..{}) stores return {stored} but its rewards sum to {sum}",
                                range.start, range.end
                            ),
                        });
                    }
                }
            }
        }
        Ok(())
    }
}

fn finite(file: &str, key: &'static str, v: &[f64], width: usize) -> Result<(), DataError> {
    match v.iter().position(|x| !x.is_finite()) {
        None => Ok(()),
        Some(i) => Err(DataError::NonFinite {
            file: file.to_string(),
            key,
            row: i / width.max(1),
            col: i % width.max(1),
            value: v[i],
        }),
    }
}
