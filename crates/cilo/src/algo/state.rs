//! Everything a run carries from one iteration to the next, and its checkpoints on disk.
//!
//! A checkpoint is a directory. A full one ([`Contents::Resumable`], the run's `last`) holds
//! `m.safetensors`, `pi.safetensors`, `d.safetensors` (PyTorch's parameter names),
//! `m.adam.safetensors` (and pi's, D's: Adam's step count and moments), `is.npz` (the agent
//! transitions `I_s`), `normaliser.npz` and `state.json`. With an average of pi's weights
//! (`pi.average`), `pi.safetensors` holds the average (the policy that acts) and
//! `pi.train.safetensors` the weights pi's training continues from. With several policy
//! networks (`pi.members`), the second and later are `pi.1.safetensors`, `pi.2.safetensors`
//! and so on (with their `pi.1.adam.safetensors`...). A policy checkpoint
//! ([`Contents::Policy`], the run's `best`) holds only what evaluating it and diagnosing its
//! labels read: `pi.safetensors` (and the other members'), `m.safetensors`, `normaliser.npz`
//! and `state.json`. Either is
//! written to a temporary directory, then renamed into place, so a kill at any moment leaves
//! either the old checkpoint or the new one.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::transitions::{Normaliser, Transitions};
use crate::io::{read_npz, write_npz, write_npz_views, ArrayData, NpyArray, NpyView};
use crate::nn::{checkpoint, Model, Network, NnError};

/// The networks of a run: M, pi (one network or `pi.members` of them) and D.
pub struct Nets {
    /// Inverse dynamics model (absent for BC).
    pub m: Option<Model<f32>>,
    /// Policy.
    pub pi: Model<f32>,
    /// The running average of pi's weights over iterations, when `pi.average` asks for one
    /// (after the first iteration): then it, not `pi`, is the policy that acts.
    pub pi_average: Option<Network<f32>>,
    /// The policy networks after the first, when `pi.members` asks for more than one: then
    /// the policy that acts is the mean of all their clipped actions ([`Nets::act`]).
    pub pi_members: Vec<Model<f32>>,
    /// Discriminator (absent for methods without one).
    pub d: Option<Model<f32>>,
}

impl Nets {
    /// The first policy network as it acts (checkpointed as `pi.safetensors`): the average of
    /// pi's weights if there is one, pi itself otherwise. With `pi.members` the others act
    /// beside it, so actions come from [`Nets::act`], never from this alone.
    fn acting_policy(&mut self) -> &mut Network<f32> {
        match self.pi_average.as_mut() {
            Some(avg) => avg,
            None => self.pi.network_mut(),
        }
    }

    /// The actions of the policy that acts for the normalised observation rows `x` (`(n, d)`
    /// row-major). One network: its outputs as they are (the rollout clips them to the box
    /// `[low, high]`). Several (`pi.members`): the mean over the networks of each one's output
    /// clipped to the box.
    pub fn act(&mut self, x: &[f32], low: &[f64], high: &[f64]) -> Result<Vec<f64>, NnError> {
        if self.pi_members.is_empty() {
            let out = self.acting_policy().predict(x)?;
            return Ok(out.iter().map(|&v| f64::from(v)).collect());
        }
        let mut sum: Vec<f64> = Vec::new();
        let count = 1 + self.pi_members.len();
        for pi in self.policies_mut() {
            add_clipped(&mut sum, pi.predict(x)?, low, high);
        }
        Ok(sum.into_iter().map(|s| s / count as f64).collect())
    }

    /// The policy networks being trained, first `pi` then the other members (`pi.members`).
    pub fn policies_mut(&mut self) -> impl Iterator<Item = &mut Model<f32>> {
        std::iter::once(&mut self.pi).chain(self.pi_members.iter_mut())
    }

    /// Frees the scratch buffers of the networks that act.
    pub fn release_acting_buffers(&mut self) {
        self.acting_policy().release_buffers();
        for pi in &mut self.pi_members {
            pi.release_buffers();
        }
    }
}

/// Adds the action rows `y` (row-major, `low.len()` per row), each value clipped to
/// `[low, high]`, to `sum` (zeros of `y`'s length when empty): what a mean of several policies'
/// clipped actions sums, here for `pi.members` and in `cilo eval`'s ensembles.
pub(crate) fn add_clipped(sum: &mut Vec<f64>, y: &[f32], low: &[f64], high: &[f64]) {
    let a = low.len();
    sum.resize(y.len(), 0.0);
    for (k, (s, &v)) in sum.iter_mut().zip(y).enumerate() {
        *s += f64::from(v).clamp(low[k % a], high[k % a]);
    }
}

/// The file of policy network `j` (0: the first, `pi`) of a checkpoint, without its extension.
pub fn member_key(j: usize) -> String {
    if j == 0 {
        "pi".to_string()
    } else {
        format!("pi.{j}")
    }
}

/// Counters of a run.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Progress {
    /// Iterations completed.
    pub iteration: usize,
    /// Best mean P so far, and the iteration that reached it. With `selection_episodes`, the P
    /// is over that iteration's rollout and its fresh episodes together.
    pub best_p: Option<(f64, usize)>,
    /// Environment steps so far: the random pool, the rollouts, and the steps of the options
    /// that take them (bursts from the expert's states, replays, recovery walks, label searches,
    /// self-imitation episodes); not those of the diagnostics or of `selection_episodes`.
    pub env_steps: u64,
    /// With `snapshots` = K: the rollout P and iteration of the (at most) K iterations with the
    /// highest rollout P so far, highest first (ties: the earlier first), whose policies are
    /// kept in `checkpoints/top/`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub top: Vec<(f64, usize)>,
}

/// The growing agent data `I_s`.
#[derive(Debug, Clone, PartialEq)]
pub struct AgentData {
    /// Training split.
    pub train: Transitions,
    /// Validation split.
    pub val: Transitions,
}

/// Errors while saving or loading a checkpoint.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// A file of the checkpoint could not be read or written.
    #[error("checkpoint {dir}: {message}")]
    Files {
        /// The checkpoint directory.
        dir: String,
        /// What went wrong.
        message: String,
    },
}

fn fail(dir: &Path, message: impl std::fmt::Display) -> CheckpointError {
    CheckpointError::Files {
        dir: dir.display().to_string(),
        message: message.to_string(),
    }
}

/// The weights pi's training continues from, when `pi.safetensors` holds their average.
const PI_TRAIN: &str = "pi.train.safetensors";

/// What a checkpoint holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Contents {
    /// Everything a run resumes from: the three networks, their optimizers' state and I_s.
    Resumable,
    /// The acting policy and M (what `cilo eval` and `cilo eval --labels` read), without
    /// optimizer state, D or I_s. On HalfCheetah it is 14 MB instead of 600 MB.
    Policy,
}

/// Writes a checkpoint holding `contents` to `dir` (replacing any there) atomically.
pub fn save(
    dir: &Path,
    contents: Contents,
    nets: &Nets,
    data: &AgentData,
    norm: &Normaliser,
    progress: &Progress,
) -> Result<(), CheckpointError> {
    let full = contents == Contents::Resumable;
    let parent = dir.parent().unwrap_or(Path::new("."));
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = parent.join(format!(".{name}.tmp"));
    let old = parent.join(format!(".{name}.old"));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).map_err(|e| fail(&tmp, e))?;
    let mut models = vec![
        ("m".to_string(), nets.m.as_ref()),
        ("pi".to_string(), Some(&nets.pi)),
        ("d".to_string(), nets.d.as_ref()),
    ];
    for (j, member) in nets.pi_members.iter().enumerate() {
        models.push((member_key(j + 1), Some(member)));
    }
    for (key, model) in models {
        let key = key.as_str();
        let Some(model) = model.filter(|_| full || key != "d") else {
            continue;
        };
        let weights = match (key, nets.pi_average.as_ref()) {
            ("pi", Some(avg)) => {
                if full {
                    checkpoint::save(model.network(), &tmp.join(PI_TRAIN))
                        .map_err(|e| fail(&tmp, e))?;
                }
                avg
            }
            _ => model.network(),
        };
        checkpoint::save(weights, &tmp.join(format!("{key}.safetensors")))
            .map_err(|e| fail(&tmp, e))?;
        if full {
            checkpoint::save_optimizer(
                model.optimizer(),
                &tmp.join(format!("{key}.adam.safetensors")),
            )
            .map_err(|e| fail(&tmp, e))?;
        }
    }
    if full {
        write_agent_data(&tmp, data)?;
    }
    let d = norm.mean.len();
    let mean = NpyArray::from_f32(vec![d], norm.mean.clone());
    let std = NpyArray::from_f32(vec![d], norm.std.clone());
    write_npz(
        &tmp.join("normaliser.npz"),
        &[("mean", &mean), ("std", &std)],
    )
    .map_err(|e| fail(&tmp, e))?;
    let json = serde_json::to_string_pretty(progress).map_err(|e| fail(&tmp, e))?;
    std::fs::write(tmp.join("state.json"), json).map_err(|e| fail(&tmp, e))?;
    // Swap: dir -> .old, tmp -> dir, drop .old. A crash in between leaves .old, which
    // `resolve` falls back to.
    let _ = std::fs::remove_dir_all(&old);
    if dir.exists() {
        std::fs::rename(dir, &old).map_err(|e| fail(dir, e))?;
    }
    std::fs::rename(&tmp, dir).map_err(|e| fail(dir, e))?;
    let _ = std::fs::remove_dir_all(&old);
    sync_dir(parent);
    Ok(())
}

/// Writes I_s to `dir/is.npz`.
fn write_agent_data(dir: &Path, data: &AgentData) -> Result<(), CheckpointError> {
    // Borrowed, not cloned: I_s is the largest thing a run holds (hundreds of MB late in a long
    // run), and a copy here was the run's memory peak.
    let (tr, va) = (&data.train, &data.val);
    let arrays = [
        (
            "train_states",
            NpyView::f32(vec![tr.len(), tr.obs_dim], &tr.states),
        ),
        (
            "train_actions",
            NpyView::f32(vec![tr.len(), tr.act_dim], &tr.actions),
        ),
        (
            "train_next_states",
            NpyView::f32(vec![tr.len(), tr.obs_dim], &tr.next_states),
        ),
        (
            "val_states",
            NpyView::f32(vec![va.len(), va.obs_dim], &va.states),
        ),
        (
            "val_actions",
            NpyView::f32(vec![va.len(), va.act_dim], &va.actions),
        ),
        (
            "val_next_states",
            NpyView::f32(vec![va.len(), va.obs_dim], &va.next_states),
        ),
    ];
    write_npz_views(&dir.join("is.npz"), &arrays).map_err(|e| fail(dir, e))
}

fn sync_dir(dir: &Path) {
    if let Ok(f) = std::fs::File::open(dir) {
        let _ = f.sync_all();
    }
}

/// The checkpoint directory to read for `dir`: itself, or the previous one if a save was
/// interrupted between its two renames.
pub fn resolve(dir: &Path) -> Option<PathBuf> {
    if dir.join("state.json").exists() {
        return Some(dir.to_path_buf());
    }
    let parent = dir.parent()?;
    let name = dir.file_name()?.to_string_lossy().into_owned();
    let old = parent.join(format!(".{name}.old"));
    old.join("state.json").exists().then_some(old)
}

/// Loads the resumable checkpoint in `dir` into `nets` (whose architectures must match) and
/// returns the agent data, the normaliser and the counters.
pub fn load(
    dir: &Path,
    nets: &mut Nets,
    obs_dim: usize,
    act_dim: usize,
) -> Result<(AgentData, Normaliser, Progress), CheckpointError> {
    let mut models = vec![
        ("m".to_string(), nets.m.as_mut()),
        ("pi".to_string(), Some(&mut nets.pi)),
        ("d".to_string(), nets.d.as_mut()),
    ];
    for (j, member) in nets.pi_members.iter_mut().enumerate() {
        models.push((member_key(j + 1), Some(member)));
    }
    let averaged = dir.join(PI_TRAIN).exists();
    let mut pi_average = None;
    for (key, model) in models {
        let key = key.as_str();
        if let Some(model) = model {
            let file = dir.join(format!("{key}.safetensors"));
            if key == "pi" && averaged {
                let mut avg = model.network().clone();
                checkpoint::load_into(&mut avg, &file).map_err(|e| fail(dir, e))?;
                pi_average = Some(avg);
                checkpoint::load_into(model.network_mut(), &dir.join(PI_TRAIN))
                    .map_err(|e| fail(dir, e))?;
            } else {
                checkpoint::load_into(model.network_mut(), &file).map_err(|e| fail(dir, e))?;
            }
            checkpoint::load_optimizer(
                model.optimizer_mut(),
                &dir.join(format!("{key}.adam.safetensors")),
            )
            .map_err(|e| fail(dir, e))?;
        }
    }
    nets.pi_average = pi_average;
    let mut arrays = read_npz(&dir.join("is.npz")).map_err(|e| fail(dir, e))?;
    // Moved out of the file's arrays, not copied: I_s is the largest thing a run holds.
    let mut take = |key: &str, width: usize| -> Result<Vec<f32>, CheckpointError> {
        let a = arrays
            .remove(key)
            .ok_or_else(|| fail(dir, format!("is.npz: missing key '{key}'")))?;
        if a.ndim() != 2 || a.shape[1] != width {
            return Err(fail(
                dir,
                format!(
                    "is.npz: {key} has shape {:?}, expected (n, {width})",
                    a.shape
                ),
            ));
        }
        match a.data {
            ArrayData::F32(v) => Ok(v),
            _ => Ok(a
                .to_f64()
                .map_err(|e| fail(dir, format!("is.npz: {key}: {e}")))?
                .into_iter()
                .map(|x| x as f32)
                .collect()),
        }
    };
    let mut split = |p: &str| -> Result<Transitions, CheckpointError> {
        let t = Transitions {
            obs_dim,
            act_dim,
            states: take(&format!("{p}_states"), obs_dim)?,
            actions: take(&format!("{p}_actions"), act_dim)?,
            next_states: take(&format!("{p}_next_states"), obs_dim)?,
        };
        if t.states.len() / obs_dim != t.len() || t.next_states.len() != t.states.len() {
            return Err(fail(
                dir,
                format!("is.npz: the {p} arrays have different lengths"),
            ));
        }
        Ok(t)
    };
    let data = AgentData {
        train: split("train")?,
        val: split("val")?,
    };
    let (norm, progress) = read_normaliser_and_progress(dir, obs_dim)?;
    Ok((data, norm, progress))
}

/// Loads only the policy networks' weights from the checkpoint in `dir` into `pis` (the first
/// from `pi.safetensors`, the others from `pi.1.safetensors`...; no optimizer state, no M, D
/// or I_s: what evaluating a policy needs) and returns the normaliser and the counters.
pub fn load_policy(
    dir: &Path,
    pis: &mut [Model<f32>],
    obs_dim: usize,
) -> Result<(Normaliser, Progress), CheckpointError> {
    let k = pis.len();
    for (j, pi) in pis.iter_mut().enumerate() {
        let file = dir.join(format!("{}.safetensors", member_key(j)));
        if j > 0 && !file.exists() {
            return Err(fail(
                dir,
                format!(
                    "{} is missing, though the run's `pi.members` is {k} (config.toml)",
                    file.display()
                ),
            ));
        }
        checkpoint::load_into(pi.network_mut(), &file).map_err(|e| fail(dir, e))?;
    }
    let extra = dir.join(format!("{}.safetensors", member_key(k)));
    if extra.exists() {
        return Err(fail(
            dir,
            format!(
                "{} is there, but the run's `pi.members` is {k} (config.toml): the checkpoint \
                 holds more policy networks than the settings say",
                extra.display()
            ),
        ));
    }
    read_normaliser_and_progress(dir, obs_dim)
}

/// Loads only M's weights from the checkpoint in `dir` and returns the normaliser and the
/// counters.
pub fn load_inverse_model(
    dir: &Path,
    m: &mut Model<f32>,
    obs_dim: usize,
) -> Result<(Normaliser, Progress), CheckpointError> {
    checkpoint::load_into(m.network_mut(), &dir.join("m.safetensors")).map_err(|e| fail(dir, e))?;
    read_normaliser_and_progress(dir, obs_dim)
}

/// The counters (`state.json`) of the checkpoint in `dir`.
pub fn read_progress(dir: &Path) -> Result<Progress, CheckpointError> {
    let text = std::fs::read_to_string(dir.join("state.json")).map_err(|e| fail(dir, e))?;
    serde_json::from_str(&text).map_err(|e| fail(dir, format!("state.json: {e}")))
}

/// `normaliser.npz` and `state.json` of the checkpoint in `dir`.
fn read_normaliser_and_progress(
    dir: &Path,
    obs_dim: usize,
) -> Result<(Normaliser, Progress), CheckpointError> {
    let n = read_npz(&dir.join("normaliser.npz")).map_err(|e| fail(dir, e))?;
    let vec = |k: &str| -> Result<Vec<f32>, CheckpointError> {
        let v = n
            .get(k)
            .ok_or_else(|| fail(dir, format!("normaliser.npz: missing key '{k}'")))?
            .to_f64()
            .map_err(|e| fail(dir, format!("normaliser.npz: {k}: {e}")))?;
        if v.len() != obs_dim {
            return Err(fail(
                dir,
                format!(
                    "normaliser.npz: {k} has {} values, expected {obs_dim}",
                    v.len()
                ),
            ));
        }
        Ok(v.into_iter().map(|x| x as f32).collect())
    };
    let norm = Normaliser {
        mean: vec("mean")?,
        std: vec("std")?,
    };
    Ok((norm, read_progress(dir)?))
}
