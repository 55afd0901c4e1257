//! `cilo eval --labels`: how well a run's inverse model M labels the expert's transitions, and
//! where it labels them worst, and what its labels do when replayed from the expert's states. A
//! diagnostic: CILO itself never reads the expert's actions.

use std::path::Path;

use serde::Serialize;

use super::eval::action_rms;
use super::eval::checkpoint_dir;
use super::expert_starts::replay_error;
use super::state;
use super::steps::label_expert;
use super::trainer::{build_inverse_model, dataset_transitions, open_run};
use super::TrainError;
use crate::config::Method;

/// Steps from an episode's start counted as its launch in [`LabelReport`].
pub const LAUNCH_STEPS: usize = 50;

/// M's labels against the expert's own actions (mean absolute errors, in action units).
#[derive(Debug, Clone, Serialize)]
pub struct LabelReport {
    /// The checkpoint read (`best`, `last` or a snapshot's `top/iter-NNNN`).
    pub checkpoint: String,
    /// The iteration it was saved at.
    pub iteration: usize,
    /// Expert transitions labelled.
    pub transitions: usize,
    /// Over every action entry.
    pub mae: f64,
    /// Per action dimension.
    pub mae_per_dim: Vec<f64>,
    /// Share of the expert's action entries at a bound of the action box (within 0.05% of its
    /// width).
    pub at_bound_share: f64,
    /// Over the entries at a bound.
    pub mae_at_bound: f64,
    /// Over the others.
    pub mae_inside: f64,
    /// Share of the at-bound entries whose label falls short of the bound (towards the inside).
    pub at_bound_short_share: f64,
    /// Over the first [`LAUNCH_STEPS`] steps of every episode.
    pub mae_launch: f64,
    /// Over the remaining steps.
    pub mae_after_launch: f64,
    /// M's labels replayed from the expert's states (one step each, the simulator set to `s_t`):
    /// the mean absolute difference between the state reached and the expert's `s_{t+1}`, per
    /// state entry, in units of the run's state standard deviations. An action M gets wrong
    /// without changing where it leads costs nothing here. `None` where the observation is not
    /// the simulator's state (Ant with contact forces).
    pub replay_state_error: Option<f64>,
    /// The same with the expert's own actions: the floor that the rounding of the stored states
    /// leaves (about 0).
    pub replay_state_error_expert: Option<f64>,
    /// How large the actions are, per dimension (root mean square over the expert's
    /// transitions, clipped to the action box): the expert's own.
    pub expert_rms_per_dim: Vec<f64>,
    /// The same of M's labels.
    pub label_rms_per_dim: Vec<f64>,
    /// The same of the checkpoint's pi on the expert's states: where pi pushes harder or softer
    /// than the expert on the expert's own states (its control cost), apart from where its own
    /// rollouts go.
    pub pi_rms_per_dim: Vec<f64>,
    /// pi's mean absolute error against the expert's actions on the expert's states, per
    /// dimension.
    pub pi_mae_per_dim: Vec<f64>,
}

/// Labels the expert transitions of the run in `dir` with the M of its `which` checkpoint and
/// compares them with the expert's actions.
pub fn label_report(dir: &Path, which: &str) -> Result<LabelReport, TrainError> {
    let (cfg, expert, _, _) = open_run(dir)?;
    if cfg.method == Method::Bc {
        return Err(TrainError::Corrupt(format!(
            "{}: a BC run has no inverse model to report on",
            dir.display()
        )));
    }
    let ckpt = checkpoint_dir(dir, which)?;
    let space = envs::make(&cfg.env)?.action_space().clone();
    let (d, a) = (expert.obs_dim, expert.act_dim);
    let mut m = build_inverse_model(&cfg, d, a)?;
    let (norm, progress) = state::load_inverse_model(&ckpt, &mut m, d)?;
    let pairs = dataset_transitions(&expert, 0..expert.len());
    let labels = label_expert(&mut m, &pairs, &norm)?;
    let (mut pis, _) = super::eval::load_policies(&cfg, &ckpt, d, a)?;
    let pi_actions =
        super::eval::ensemble_actions(&mut pis, &expert.states, &space.low, &space.high)
            .map_err(|e| TrainError::Corrupt(format!("{}: pi: {e}", ckpt.display())))?;
    let clip = |rows: &[f64]| -> Vec<f64> {
        rows.chunks_exact(a)
            .flat_map(|r| {
                r.iter()
                    .enumerate()
                    .map(|(j, &x)| x.clamp(space.low[j], space.high[j]))
            })
            .collect()
    };
    let expert_clipped = clip(&expert.actions);
    let pi_clipped = clip(&pi_actions);
    let label_clipped = clip(&labels.iter().map(|&v| f64::from(v)).collect::<Vec<_>>());
    let mut pi_mae = vec![0.0; a];
    for (p, y) in pi_clipped
        .chunks_exact(a)
        .zip(expert_clipped.chunks_exact(a))
    {
        for j in 0..a {
            pi_mae[j] += (p[j] - y[j]).abs() / expert.len().max(1) as f64;
        }
    }

    let mut per_dim = vec![(0.0, 0usize); a];
    // (sum of errors, count) per group.
    let zero = (0.0, 0usize);
    let (mut bound, mut inside, mut launch, mut after) = (zero, zero, zero, zero);
    let mut short = 0usize;
    let mean = |(s, n): (f64, usize)| if n == 0 { f64::NAN } else { s / n as f64 };
    let add = |acc: &mut (f64, usize), e: f64| {
        acc.0 += e;
        acc.1 += 1;
    };
    for ep in expert.episodes() {
        for i in ep.clone() {
            for j in 0..a {
                let y = expert.action(i)[j];
                let l = f64::from(labels[i * a + j]);
                let e = (l - y).abs();
                add(&mut per_dim[j], e);
                let (lo, hi) = (space.low[j], space.high[j]);
                let tol = 5e-4 * (hi - lo);
                if y <= lo + tol || y >= hi - tol {
                    add(&mut bound, e);
                    let towards_inside = if y >= hi - tol { l < y } else { l > y };
                    short += usize::from(towards_inside);
                } else {
                    add(&mut inside, e);
                }
                add(
                    if i - ep.start < LAUNCH_STEPS {
                        &mut launch
                    } else {
                        &mut after
                    },
                    e,
                );
            }
        }
    }
    let replay_state_error = replay_error(&cfg.env, &pairs, &labels, &norm.std)?;
    let replay_state_error_expert = replay_error(&cfg.env, &pairs, &pairs.actions, &norm.std)?;
    let entries = labels.len().max(1);
    let total: f64 = per_dim.iter().map(|p| p.0).sum();
    Ok(LabelReport {
        checkpoint: which.to_string(),
        iteration: progress.iteration,
        transitions: expert.len(),
        mae: total / entries as f64,
        mae_per_dim: per_dim.into_iter().map(mean).collect(),
        at_bound_share: bound.1 as f64 / entries as f64,
        mae_at_bound: mean(bound),
        mae_inside: mean(inside),
        at_bound_short_share: if bound.1 == 0 {
            f64::NAN
        } else {
            short as f64 / bound.1 as f64
        },
        mae_launch: mean(launch),
        mae_after_launch: mean(after),
        replay_state_error,
        replay_state_error_expert,
        expert_rms_per_dim: action_rms(&expert_clipped, a),
        label_rms_per_dim: action_rms(&label_clipped, a),
        pi_rms_per_dim: action_rms(&pi_clipped, a),
        pi_mae_per_dim: pi_mae,
    })
}
