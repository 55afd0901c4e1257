//! `cilo eval`: a trained policy's P and AER over fresh episodes.

use std::path::Path;

use serde::Serialize;

use super::rollout::{rollout, RolloutError};
use super::state;
use super::steps::{mean_std, performance};
use super::trainer::{build_policy, files, open_run, References};
use super::transitions::Normaliser;
use super::TrainError;
use crate::nn::{FastPredictor, Network, NnError, Precision};
use envs::VecEnv;

/// What `cilo eval` reports.
#[derive(Debug, Clone, Serialize)]
pub struct Evaluation {
    /// The checkpoint evaluated (`best` or `last`).
    pub checkpoint: String,
    /// The iteration it was saved at (iterations completed).
    pub iteration: usize,
    /// Episodes rolled out.
    pub episodes: usize,
    /// Mean P.
    pub p_mean: f64,
    /// Standard deviation of P.
    pub p_std: f64,
    /// Average episodic return.
    pub aer_mean: f64,
    /// Standard deviation of the returns.
    pub aer_std: f64,
    /// Mean P of the ten best episodes (as the authors report).
    pub p_top10_mean: f64,
    /// Standard deviation of P over the ten best episodes.
    pub p_top10_std: f64,
    /// AER of the ten best episodes.
    pub aer_top10_mean: f64,
    /// The references used.
    pub references: References,
    /// How pi's weights were stored for the rollouts: `f32` (as trained), `f16` or `bf16` (the
    /// low-latency predictor of `nn::latency`).
    pub precision: String,
}

/// Evaluates the `which` checkpoint (`best` or `last`) of the run in `dir` on `episodes` fresh
/// episodes (seeds disjoint from training's), on `threads` threads.
pub fn evaluate(
    dir: &Path,
    which: &str,
    episodes: usize,
    threads: usize,
) -> Result<Evaluation, TrainError> {
    evaluate_at(dir, which, episodes, threads, None)
}

/// [`evaluate`] with pi run by the low-latency single-state predictor with its weights stored in
/// `precision` (`None`: the network as trained, in f32). It shows what f16 or bf16 weights do
/// to P before a policy is deployed that way.
pub fn evaluate_at(
    dir: &Path,
    which: &str,
    episodes: usize,
    threads: usize,
    precision: Option<Precision>,
) -> Result<Evaluation, TrainError> {
    let (cfg, _, _, refs) = open_run(dir)?;
    let ckpt = checkpoint_dir(dir, which)?;
    let mut venv = VecEnv::new(&cfg.env, episodes.clamp(1, 50), threads.max(1))?;
    let (d, a) = (venv.obs_dim(), venv.action_dim());
    let mut pi = build_policy(&cfg, d, a)?;
    let (norm, progress) = state::load_policy(&ckpt, &mut pi, d)?;
    let pi = &mut pi;
    // One thread: the environments' workers need the other core between calls.
    let mut fast = match precision {
        Some(p) => Some(FastPredictor::new(pi.network_mut(), p, 1)?),
        None => None,
    };
    let eps = rollout(
        &mut venv,
        episodes,
        cfg.seed.wrapping_add(1 << 40),
        |obs, _| {
            let x = norm.apply_f64(obs);
            let policy = |e: NnError| RolloutError::Policy(e.to_string());
            match fast.as_mut() {
                None => Ok(pi
                    .predict(&x)
                    .map_err(policy)?
                    .iter()
                    .map(|&v| f64::from(v))
                    .collect()),
                Some(f) => {
                    let mut out = Vec::with_capacity(x.len() / d * a);
                    for row in x.chunks_exact(d) {
                        out.extend(
                            f.predict(row)
                                .map_err(policy)?
                                .iter()
                                .map(|&v| f64::from(v)),
                        );
                    }
                    Ok(out)
                }
            }
        },
        None,
    )?;
    let mut returns: Vec<f64> = eps.iter().map(|e| e.ret).collect();
    let p = |r: &[f64]| -> Vec<f64> {
        r.iter()
            .map(|&x| performance(x, refs.expert, refs.random))
            .collect()
    };
    let (p_mean, p_std) = mean_std(&p(&returns));
    let (aer_mean, aer_std) = mean_std(&returns);
    returns.sort_by(|x, y| y.total_cmp(x));
    let top = &returns[..returns.len().min(10)];
    let (p_top10_mean, p_top10_std) = mean_std(&p(top));
    Ok(Evaluation {
        checkpoint: which.to_string(),
        iteration: progress.iteration,
        episodes,
        p_mean,
        p_std,
        aer_mean,
        aer_std,
        p_top10_mean,
        p_top10_std,
        aer_top10_mean: mean_std(top).0,
        references: refs,
        precision: match precision {
            None => "f32",
            Some(Precision::F32) => "f32-panel",
            Some(p) => p.name(),
        }
        .to_string(),
    })
}

/// P of each of `episodes` deterministic episodes of `pi` on `venv` (reset with `seed`), in
/// order: what a run plays to check a new best checkpoint (`selection_episodes`).
pub(crate) fn episode_ps(
    venv: &mut VecEnv,
    pi: &mut Network<f32>,
    norm: &Normaliser,
    refs: &References,
    episodes: usize,
    seed: u64,
) -> Result<Vec<f64>, TrainError> {
    let eps = rollout(
        venv,
        episodes,
        seed,
        |obs, _| {
            let x = norm.apply_f64(obs);
            let out = pi
                .predict(&x)
                .map_err(|e| RolloutError::Policy(e.to_string()))?;
            Ok(out.iter().map(|&v| f64::from(v)).collect())
        },
        None,
    )?;
    Ok(eps
        .iter()
        .map(|e| performance(e.ret, refs.expert, refs.random))
        .collect())
}

/// The directory of the run's `which` checkpoint (`best` or `last`), or an error naming it.
pub(crate) fn checkpoint_dir(dir: &Path, which: &str) -> Result<std::path::PathBuf, TrainError> {
    let ckpt_dir = dir.join(files::CHECKPOINTS).join(which);
    state::resolve(&ckpt_dir).ok_or_else(|| {
        TrainError::Corrupt(format!(
            "{}: no checkpoint (has the run finished an iteration?)",
            ckpt_dir.display()
        ))
    })
}
