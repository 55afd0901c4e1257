//! An option beyond the paper: tracking labels at the states pi's own rollouts reach
//! (`tracking`).
//!
//! pi learns its actions where the expert was, and a deterministic policy that is a little off
//! drifts to states the expert never visited, where nothing taught it (`cilo eval`'s distance
//! from the expert's states). `recovery` guesses those states by a noisy step off the expert's
//! path; this takes them from pi's own rollouts, as DAgger does, with a teacher made of the
//! simulator and the expert's states: from each drawn state `s`, with `s_j` the expert state
//! nearest to it, a plan of `horizon` actions is searched that brings the simulator from `s`
//! through the expert's next states `s_{j+1}, ..., s_{j+horizon}`, and pi learns the plan's first
//! action at `s`. A one-step target asks for the whole correction at once, and an offset that
//! one step cannot remove then gets a large label; a plan spreads it over several steps. The
//! search starts from the labels of the expert's transitions `j, ..., j + horizon - 1`, so it
//! reads no expert action, and it needs a simulator that can be set to a state.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::expert_starts::{gauss_newton_step, successors, StateSetter};
use super::rollout::Episode;
use super::transitions::{Normaliser, Transitions};
use super::TrainError;
use crate::config::TrackingConfig;

/// Labels per rayon task (each task builds its own simulator).
const CHUNK: usize = 64;

/// What [`tracking_labels`] made.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TrackingLabels {
    /// The drawn states pi visited that had an expert state near enough, `(n, d)`.
    pub states: Vec<f32>,
    /// The first action of each state's plan, `(n, |a|)`.
    pub labels: Vec<f32>,
    /// Simulator steps taken by the searches.
    pub steps: u64,
}

/// Tracking labels (`tracking`): `cfg.transitions` states drawn uniformly (with replacement)
/// from those `episodes` visited before their last step, each paired with the nearest (after
/// `norm`) expert state `s_j` that has `cfg.horizon - 1` successors in its episode, and kept if
/// that state is within `cfg.max_distance` (root mean square per normalised dimension; 0: any).
/// For each kept state a plan of `cfg.horizon` actions, started at `labels[j..j + horizon]`, takes
/// `cfg.iterations` projected Gauss-Newton steps on `sum_m |(x_m - s_{j+m}) / std|^2 + effort
/// |plan|^2`, with `x_m` the state the simulator reaches after `m` of its actions from the drawn
/// state (forward differences, inwards at a bound; a step is kept only if it lowers the cost,
/// else halved, twice at most). The result is the same in any thread count.
pub fn tracking_labels(
    spec: &str,
    episodes: &[Episode],
    expert: &Transitions,
    labels: &[f32],
    norm: &Normaliser,
    cfg: &TrackingConfig,
    rng: &mut ChaCha8Rng,
) -> Result<TrackingLabels, TrainError> {
    let (d, a) = (expert.obs_dim, expert.act_dim);
    let horizon = cfg.horizon.max(1);
    if labels.len() != expert.len() * a || norm.std.len() != d {
        return Err(TrainError::Corrupt(format!(
            "tracking: {} labels and {} scales for {} expert transitions of {d}-dim states and \
             {a}-dim actions",
            labels.len(),
            norm.std.len(),
            expert.len()
        )));
    }
    // Expert states with a path of `horizon` transitions ahead of them in their episode.
    let ahead = successors(expert);
    let eligible: Vec<usize> = (0..expert.len())
        .filter(|&j| ahead[j] + 1 >= horizon)
        .collect();
    let visited: Vec<(usize, usize)> = episodes
        .iter()
        .enumerate()
        .flat_map(|(e, ep)| (0..ep.len).map(move |t| (e, t)))
        .collect();
    if eligible.is_empty() || visited.is_empty() || cfg.transitions == 0 {
        return Ok(TrackingLabels::default());
    }
    let drawn: Vec<&[f64]> = (0..cfg.transitions)
        .map(|_| {
            let (e, t) = visited[rng.random_range(0..visited.len())];
            &episodes[e].states[t * d..(t + 1) * d]
        })
        .collect();
    let expert_norm: Vec<f32> = eligible
        .iter()
        .flat_map(|&j| norm.apply(&expert.states[j * d..(j + 1) * d]))
        .collect();
    // The nearest eligible expert state of each drawn state, if near enough.
    let nearest: Vec<Option<usize>> = drawn
        .par_iter()
        .map(|s| {
            let x = norm.apply_f64(s);
            let (mut best, mut at) = (f32::INFINITY, 0);
            for (k, row) in expert_norm.chunks_exact(d).enumerate() {
                let sq: f32 = row.iter().zip(&x).map(|(r, v)| (r - v) * (r - v)).sum();
                if sq < best {
                    (best, at) = (sq, k);
                }
            }
            let dist = (f64::from(best) / d as f64).sqrt();
            (cfg.max_distance <= 0.0 || dist <= cfg.max_distance).then_some(eligible[at])
        })
        .collect();
    let kept: Vec<(&[f64], usize)> = drawn
        .into_iter()
        .zip(nearest)
        .filter_map(|(s, j)| j.map(|j| (s, j)))
        .collect();
    let search = PlanSearch {
        horizon,
        iterations: cfg.iterations,
        effort: cfg.effort,
        scale: &norm.std,
    };
    let planned = kept
        .par_chunks(CHUNK)
        .map(|chunk| -> Result<(Vec<f32>, u64), TrainError> {
            let mut sim = StateSetter::new(spec, d, "tracking")?;
            let (low, high) = sim.bounds();
            let (mut out, mut steps) = (Vec::with_capacity(chunk.len() * a), 0);
            for &(s, j) in chunk {
                let start: Vec<f64> = (0..horizon * a)
                    .map(|v| f64::from(labels[j * a + v]).clamp(low[v % a], high[v % a]))
                    .collect();
                let targets = &expert.next_states[j * d..(j + horizon) * d];
                let (plan, taken) = search.run(&mut sim, (&low, &high), s, targets, start)?;
                out.extend(plan[..a].iter().map(|&x| x as f32));
                steps += taken;
            }
            Ok((out, steps))
        })
        .collect::<Result<Vec<_>, TrainError>>()?;
    let mut result = TrackingLabels {
        states: kept
            .iter()
            .flat_map(|(s, _)| s.iter().map(|&x| x as f32))
            .collect(),
        ..Default::default()
    };
    for (chunk, steps) in planned {
        result.labels.extend(chunk);
        result.steps += steps;
    }
    Ok(result)
}

/// The settings of one plan's search in [`tracking_labels`].
struct PlanSearch<'a> {
    horizon: usize,
    iterations: usize,
    effort: f64,
    scale: &'a [f32],
}

impl PlanSearch<'_> {
    /// The residuals, in state standard deviations, of the `horizon` states the simulator reaches
    /// from `s` under `plan` against `targets` (`(horizon, d)`). After a step that ends the task
    /// (a fall) the simulation goes on as the physics does.
    fn residual(
        &self,
        sim: &mut StateSetter,
        s: &[f64],
        targets: &[f32],
        plan: &[f64],
    ) -> Result<Vec<f64>, TrainError> {
        let d = s.len();
        let a = plan.len() / self.horizon;
        sim.set(s)?;
        let mut r = Vec::with_capacity(self.horizon * d);
        for m in 0..self.horizon {
            let next = sim.env.step(&plan[m * a..(m + 1) * a])?.obs;
            let target = &targets[m * d..(m + 1) * d];
            r.extend(
                next.iter()
                    .zip(target)
                    .zip(self.scale)
                    .map(|((&x, &t), &sd)| (x - f64::from(t)) / f64::from(sd)),
            );
        }
        Ok(r)
    }

    fn cost(&self, r: &[f64], plan: &[f64]) -> f64 {
        r.iter().map(|x| x * x).sum::<f64>() + self.effort * plan.iter().map(|x| x * x).sum::<f64>()
    }

    /// The searched plan from `plan` and the simulator steps taken.
    fn run(
        &self,
        sim: &mut StateSetter,
        (low, high): (&[f64], &[f64]),
        s: &[f64],
        targets: &[f32],
        mut plan: Vec<f64>,
    ) -> Result<(Vec<f64>, u64), TrainError> {
        let a = low.len();
        let n = plan.len();
        let per_call = self.horizon as u64;
        let mut steps = per_call;
        let mut r0 = self.residual(sim, s, targets, &plan)?;
        let mut c0 = self.cost(&r0, &plan);
        for _ in 0..self.iterations {
            let mut jac = vec![0.0; r0.len() * n];
            for v in 0..n {
                let (lo, hi) = (low[v % a], high[v % a]);
                let h = 1e-3 * (hi - lo) / 2.0;
                let h = if plan[v] + h > hi { -h } else { h };
                let mut probe = plan.clone();
                probe[v] += h;
                let r = self.residual(sim, s, targets, &probe)?;
                steps += per_call;
                for (row, (&x, &y)) in r.iter().zip(&r0).enumerate() {
                    jac[row * n + v] = (x - y) / h;
                }
            }
            let Some(delta) = gauss_newton_step(&jac, &r0, &plan, self.effort) else {
                break;
            };
            let mut accepted = false;
            let mut step = 1.0;
            for _ in 0..3 {
                let cand: Vec<f64> = (0..n)
                    .map(|v| (plan[v] + step * delta[v]).clamp(low[v % a], high[v % a]))
                    .collect();
                let r = self.residual(sim, s, targets, &cand)?;
                steps += per_call;
                let c = self.cost(&r, &cand);
                if c < c0 {
                    (plan, r0, c0, accepted) = (cand, r, c, true);
                    break;
                }
                step /= 2.0;
            }
            if !accepted {
                break;
            }
        }
        Ok((plan, steps))
    }
}
