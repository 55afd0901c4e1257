//! Reading and writing datasets as .npz in the two layouts in use.
//!
//! * Experts layout (`../shared/data/experts`): `states` (n, d), `next_states` (n, d),
//!   `actions` (n, a), `rewards` (n,), `episode_starts` (n,) bool, `terminals` (n,) bool,
//!   `episode_returns` (episodes,) float64.
//! * Paper layout (`../shared/data/cilo`, the original code's): `states`, `next_states`,
//!   `actions`, `starts` (n,) bool, a scalar `expert` or `random` (mean return) and a scalar `std`.
//!   The random pool has no `starts`; episode starts are then inferred where a state differs from
//!   the previous row's next state.
//!
//! Floats may be float32 or float64 in either. Both writers add the keys the other layout has
//! when the dataset holds them (e.g. `rewards` in the paper layout), so conversions lose nothing.

use std::collections::BTreeMap;
use std::path::Path;

use super::dataset::{mean_std, Dataset, Precision, ReturnSummary, SummaryKind};
use super::error::DataError;
use crate::io::{read_npz, write_npz, ArrayData, NpyArray};

/// The key layout of a dataset file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layout {
    /// `states, next_states, actions, rewards, episode_starts, terminals, episode_returns`.
    Experts,
    /// `states, next_states, actions, starts, expert|random, std`.
    Paper,
}

impl Layout {
    fn name(self) -> &'static str {
        match self {
            Layout::Experts => "experts",
            Layout::Paper => "paper",
        }
    }
}

struct Keys<'a> {
    file: String,
    map: &'a BTreeMap<String, NpyArray>,
    layout: Layout,
}

impl Keys<'_> {
    fn present(&self) -> String {
        self.map.keys().cloned().collect::<Vec<_>>().join(", ")
    }

    fn get(&self, key: &'static str) -> Result<&NpyArray, DataError> {
        self.map.get(key).ok_or_else(|| DataError::MissingKey {
            file: self.file.clone(),
            key,
            layout: self.layout.name(),
            present: self.present(),
        })
    }

    fn shape_err(&self, key: &str, a: &NpyArray, expected: String) -> DataError {
        DataError::WrongShape {
            file: self.file.clone(),
            key: key.to_string(),
            shape: a.shape.clone(),
            expected,
        }
    }

    fn floats(&self, key: &str, a: &NpyArray) -> Result<Vec<f64>, DataError> {
        match &a.data {
            ArrayData::F64(v) => Ok(v.clone()),
            ArrayData::F32(v) => Ok(v.iter().map(|&x| f64::from(x)).collect()),
            _ => Err(DataError::WrongDtype {
                file: self.file.clone(),
                key: key.to_string(),
                found: a.dtype_name(),
                expected: "float32 or float64",
            }),
        }
    }

    /// A (n, d) float matrix; `allow_1d` accepts (n,) as (n, 1).
    fn matrix(
        &self,
        key: &'static str,
        allow_1d: bool,
    ) -> Result<(Vec<f64>, usize, usize, bool), DataError> {
        let a = self.get(key)?;
        let (n, d) = match a.shape.as_slice() {
            [n, d] if *d > 0 => (*n, *d),
            [n] if allow_1d => (*n, 1),
            _ => {
                return Err(self.shape_err(
                    key,
                    a,
                    "a 2-D array (transitions, dimensions) with at least one column".into(),
                ))
            }
        };
        let is_f32 = matches!(a.data, ArrayData::F32(_));
        Ok((self.floats(key, a)?, n, d, is_f32))
    }

    /// A (n,) or (n, 1) vector of floats.
    fn vector(&self, key: &'static str) -> Result<Option<Vec<f64>>, DataError> {
        let Some(a) = self.map.get(key) else {
            return Ok(None);
        };
        match a.shape.as_slice() {
            [_] | [_, 1] => Ok(Some(self.floats(key, a)?)),
            _ => Err(self.shape_err(key, a, "a 1-D array".into())),
        }
    }

    /// A (n,) or (n, 1) vector of flags (bool, or integers 0/1).
    fn flags(&self, key: &'static str) -> Result<Option<Vec<bool>>, DataError> {
        let Some(a) = self.map.get(key) else {
            return Ok(None);
        };
        if !matches!(a.shape.as_slice(), [_] | [_, 1]) {
            return Err(self.shape_err(key, a, "a 1-D array of flags".into()));
        }
        a.to_bool().map(Some).map_err(|e| DataError::WrongDtype {
            file: self.file.clone(),
            key: format!("{key}' ({e})"),
            found: a.dtype_name(),
            expected: "bool (or integers 0/1)",
        })
    }

    fn scalar(&self, key: &'static str) -> Result<Option<f64>, DataError> {
        let Some(a) = self.map.get(key) else {
            return Ok(None);
        };
        if a.len() != 1 {
            return Err(self.shape_err(key, a, "a scalar".into()));
        }
        Ok(Some(self.floats(key, a)?[0]))
    }

    fn check_len(&self, key: &'static str, len: usize, n: usize) -> Result<(), DataError> {
        if len != n {
            return Err(DataError::LengthMismatch {
                file: self.file.clone(),
                key: key.to_string(),
                len,
                reference: "states",
                expected: n,
            });
        }
        Ok(())
    }
}

/// Starts inferred from continuity: row i starts an episode when its state differs from row
/// i - 1's next state.
fn infer_starts(states: &[f64], next_states: &[f64], d: usize, n: usize) -> Vec<bool> {
    (0..n)
        .map(|i| i == 0 || states[i * d..(i + 1) * d] != next_states[(i - 1) * d..i * d])
        .collect()
}

impl Dataset {
    /// Reads a dataset in either layout (detected from the keys) and validates it.
    pub fn read(path: &Path) -> Result<Dataset, DataError> {
        Self::read_with_layout(path).map(|(d, _)| d)
    }

    /// Reads a dataset and reports which layout the file used.
    pub fn read_with_layout(path: &Path) -> Result<(Dataset, Layout), DataError> {
        let file = path.display().to_string();
        let map = read_npz(path)?;
        let layout = if map.contains_key("episode_starts") {
            Layout::Experts
        } else if ["starts", "expert", "random"]
            .iter()
            .any(|k| map.contains_key(*k))
        {
            Layout::Paper
        } else {
            return Err(DataError::UnknownLayout {
                file,
                present: map.keys().cloned().collect::<Vec<_>>().join(", "),
            });
        };
        let k = Keys {
            file: file.clone(),
            map: &map,
            layout,
        };
        let (states, n, obs_dim, s32) = k.matrix("states", false)?;
        let (next_states, n2, d2, ns32) = k.matrix("next_states", false)?;
        k.check_len("next_states", n2, n)?;
        if d2 != obs_dim {
            return Err(DataError::WrongShape {
                file,
                key: "next_states".into(),
                shape: vec![n2, d2],
                expected: format!("({n}, {obs_dim}) like 'states'"),
            });
        }
        let (actions, n3, act_dim, a32) = k.matrix("actions", true)?;
        k.check_len("actions", n3, n)?;
        let starts_key = match layout {
            Layout::Experts => "episode_starts",
            Layout::Paper => "starts",
        };
        let episode_starts = match k.flags(starts_key)? {
            Some(s) => {
                k.check_len(starts_key, s.len(), n)?;
                s
            }
            None => infer_starts(&states, &next_states, obs_dim, n),
        };
        let rewards = k.vector("rewards")?;
        if let Some(r) = &rewards {
            k.check_len("rewards", r.len(), n)?;
        }
        let terminals = k.flags("terminals")?;
        if let Some(t) = &terminals {
            k.check_len("terminals", t.len(), n)?;
        }
        let episode_returns = k.vector("episode_returns")?;
        let summary = match (k.scalar("expert")?, k.scalar("random")?) {
            (Some(_), Some(_)) => {
                return Err(DataError::Invalid {
                    file,
                    reason: "both 'expert' and 'random' are present; expected one".into(),
                })
            }
            (Some(m), None) => Some((SummaryKind::Expert, m)),
            (None, Some(m)) => Some((SummaryKind::Random, m)),
            (None, None) => None,
        };
        let summary = match summary {
            Some((kind, mean)) => {
                let std = k.scalar("std")?.ok_or_else(|| DataError::MissingKey {
                    file: file.clone(),
                    key: "std",
                    layout: layout.name(),
                    present: k.present(),
                })?;
                let s = ReturnSummary { kind, mean, std };
                // A summary that only restates the per-episode returns is not kept.
                let derived = episode_returns.as_deref().and_then(mean_std);
                (kind == SummaryKind::Random || derived != Some((mean, std))).then_some(s)
            }
            None if layout == Layout::Paper => {
                return Err(DataError::MissingKey {
                    file,
                    key: "expert",
                    layout: layout.name(),
                    present: k.present(),
                })
            }
            None => None,
        };
        let precision = if s32 && ns32 && a32 {
            Precision::F32
        } else {
            Precision::F64
        };
        let data = Dataset {
            source: file.clone(),
            obs_dim,
            act_dim,
            states,
            next_states,
            actions,
            episode_starts,
            rewards,
            terminals,
            episode_returns,
            summary,
            precision,
        };
        data.validate()?;
        Ok((data, layout))
    }

    /// Writes the dataset as .npz in the given layout, atomically, after validating it.
    /// Float arrays are written in `self.precision` (episode returns and summaries in float64).
    pub fn write(&self, path: &Path, layout: Layout) -> Result<(), DataError> {
        let file = path.display().to_string();
        self.validate()?;
        let n = self.len();
        let float = |shape: Vec<usize>, v: &[f64]| match self.precision {
            Precision::F32 => NpyArray::from_f32(shape, v.iter().map(|&x| x as f32).collect()),
            Precision::F64 => NpyArray::from_f64(shape, v.to_vec()),
        };
        let mut arrays: Vec<(&str, NpyArray)> = vec![
            ("states", float(vec![n, self.obs_dim], &self.states)),
            (
                "next_states",
                float(vec![n, self.obs_dim], &self.next_states),
            ),
            ("actions", float(vec![n, self.act_dim], &self.actions)),
        ];
        let starts = NpyArray::from_bool(vec![n], self.episode_starts.clone());
        let summary = self.summary.or_else(|| {
            self.returns()
                .and_then(mean_std)
                .map(|(mean, std)| ReturnSummary {
                    kind: SummaryKind::Expert,
                    mean,
                    std,
                })
        });
        match layout {
            Layout::Experts => arrays.push(("episode_starts", starts)),
            Layout::Paper => {
                arrays.push(("starts", starts));
                if summary.is_none() {
                    return Err(DataError::Invalid {
                        file,
                        reason: "the paper layout needs a mean return ('expert' or 'random'), but the dataset has neither episode returns nor a summary".into(),
                    });
                }
            }
        }
        if let Some(r) = &self.rewards {
            arrays.push(("rewards", float(vec![n], r)));
        }
        if let Some(t) = &self.terminals {
            arrays.push(("terminals", NpyArray::from_bool(vec![n], t.clone())));
        }
        if let Some(r) = &self.episode_returns {
            arrays.push((
                "episode_returns",
                NpyArray::from_f64(vec![r.len()], r.clone()),
            ));
        }
        let write_summary = match layout {
            Layout::Paper => summary,
            Layout::Experts => self.summary,
        };
        if let Some(s) = write_summary {
            arrays.push((s.kind.key(), NpyArray::scalar_f64(s.mean)));
            arrays.push(("std", NpyArray::scalar_f64(s.std)));
        }
        let refs: Vec<(&str, &NpyArray)> = arrays.iter().map(|(k, a)| (*k, a)).collect();
        write_npz(path, &refs)?;
        Ok(())
    }
}
