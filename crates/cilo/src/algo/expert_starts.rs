//! An option beyond the paper: random-action transitions started from the expert's own states,
//! so that M sees the dynamics where it has to label (`random_pool.from_expert_states`).
//!
//! A random policy started from the initial state rarely gets near an expert's states (a random
//! Hopper falls within a few dozen steps), and M trained on that pool labels the expert's
//! transitions badly. Started from an expert state, a few random actions show M what the
//! actions do *there*. This uses the simulator's ability to set a state, which a real robot
//! lacks; it uses no expert action.
//!
//! The same simulator also replays M's labels of the expert's transitions from the expert's
//! states (`expert_replay`): where a label is wrong, the state it leads to is not the expert's
//! next state, and the transition teaches M what that label does there.
//!
//! And it walks M's noisy labels a few steps off the expert's path (`recovery`), to the states
//! pi's own errors lead to, where pi then learns the action M says leads back.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use super::transitions::Transitions;
use super::TrainError;
use crate::config::RecoveryConfig;
use crate::data::Dataset;

/// An environment that can be put in any of the expert's states.
struct StateSetter {
    env: Box<dyn envs::Env>,
    /// Leading qpos coordinates the observation leaves out (x, and y for Swimmer and Ant).
    skipped: usize,
    qpos: Vec<f64>,
}

impl StateSetter {
    /// `spec`'s environment, if it observes (qpos without its first entries, qvel) with
    /// `obs_dim` dimensions, so that an observation can be set as its state; `None` if not.
    fn try_new(spec: &str, obs_dim: usize) -> Result<Option<StateSetter>, TrainError> {
        let env = envs::make(spec)?;
        let (nq, nv, d) = (env.nq(), env.nv(), env.obs_dim());
        // True of every task here except Ant with contact forces in its observation.
        let skipped = (nq + nv).checked_sub(d).filter(|&k| k <= 2 && d == obs_dim);
        Ok(skipped.map(|skipped| StateSetter {
            env,
            skipped,
            qpos: vec![0.0; nq],
        }))
    }

    /// As [`StateSetter::try_new`], with an error naming `option` (the setting that asked for
    /// it) where the observation is not the state.
    fn new(spec: &str, obs_dim: usize, option: &str) -> Result<StateSetter, TrainError> {
        Self::try_new(spec, obs_dim)?.ok_or_else(|| {
            TrainError::Corrupt(format!(
                "{option}: {spec}'s observation is not its (qpos, qvel) state with {obs_dim} \
                 dimensions; this option does not apply to it"
            ))
        })
    }

    /// Sets the simulator to the observed state `s` and returns the observation there. The
    /// skipped coordinates do not enter the dynamics, so they are set to 0.
    fn set(&mut self, s: &[f64]) -> Result<Vec<f64>, TrainError> {
        let nq = self.qpos.len();
        let k = self.skipped;
        self.qpos[k..].copy_from_slice(&s[..nq - k]);
        Ok(self.env.reset_to_state(&self.qpos, &s[nq - k..])?)
    }

    /// Sets the simulator to the stored (f32) state `s` and steps once with `action`; returns
    /// the observation at `s` and the one reached.
    fn step_from(&mut self, s: &[f32], action: &[f64]) -> Result<(Vec<f64>, Vec<f64>), TrainError> {
        let state: Vec<f64> = s.iter().map(|&x| f64::from(x)).collect();
        let obs = self.set(&state)?;
        Ok((obs, self.env.step(action)?.obs))
    }

    /// The action box.
    fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
        let space = self.env.action_space();
        (space.low.clone(), space.high.clone())
    }
}

/// Explores `transitions` random-action transitions in `spec`, each burst of at most `horizon`
/// steps starting from an expert state drawn uniformly (and ending early at termination).
/// The actions are uniform in the action box stretched by `action_scale` (>= 1) about its centre
/// and clipped back to the box; at 1, uniform in the box.
pub fn explore_from_expert_states(
    spec: &str,
    expert: &Dataset,
    transitions: usize,
    horizon: usize,
    action_scale: f64,
    rng: &mut ChaCha8Rng,
) -> Result<Transitions, TrainError> {
    let mut sim = StateSetter::new(spec, expert.obs_dim, "random_pool.from_expert_states")?;
    let (low, high) = sim.bounds();
    let mut out = Transitions::new(expert.obs_dim, low.len());
    while out.len() < transitions {
        let mut obs = sim.set(expert.state(rng.random_range(0..expert.len())))?;
        for _ in 0..horizon.max(1) {
            let a: Vec<f64> = low
                .iter()
                .zip(&high)
                .map(|(&l, &h)| {
                    if action_scale == 1.0 {
                        return rng.random_range(l..=h);
                    }
                    let (c, r) = ((l + h) / 2.0, (h - l) / 2.0 * action_scale);
                    rng.random_range(c - r..=c + r).clamp(l, h)
                })
                .collect();
            let step = sim.env.step(&a)?;
            out.push(&obs, &a, &step.obs);
            if step.terminated || out.len() >= transitions {
                break;
            }
            obs = step.obs;
        }
    }
    Ok(out)
}

/// Replays M's `labels` of the expert's `pairs` from the expert's own states: `transitions`
/// pairs drawn uniformly, each by setting the simulator to its `s_t` and stepping once with
/// the label plus `Normal(0, noise * half-width)`, clipped to the box. Returns the transitions
/// `(s_t, action applied, s')` (`expert_replay`).
pub fn replay_labels(
    spec: &str,
    pairs: &Transitions,
    labels: &[f32],
    transitions: usize,
    noise: f64,
    rng: &mut ChaCha8Rng,
) -> Result<Transitions, TrainError> {
    let (d, a) = (pairs.obs_dim, pairs.act_dim);
    let mut sim = StateSetter::new(spec, d, "expert_replay")?;
    let (low, high) = sim.bounds();
    let mut out = Transitions::new(d, a);
    if pairs.is_empty() {
        return Ok(out);
    }
    for _ in 0..transitions {
        let i = rng.random_range(0..pairs.len());
        let action: Vec<f64> = (0..a)
            .map(|j| {
                let half = (high[j] - low[j]) / 2.0;
                let z: f64 = rng.sample(StandardNormal);
                (f64::from(labels[i * a + j]) + noise * half * z).clamp(low[j], high[j])
            })
            .collect();
        let (obs, next) = sim.step_from(&pairs.states[i * d..(i + 1) * d], &action)?;
        out.push(&obs, &action, &next);
    }
    Ok(out)
}

/// Steps once from each of the expert's states `pairs.states` with the matching row of
/// `actions` (clipped to the box) and returns the states reached, `(n, d)`: what those actions
/// do where the expert was. Replaying the expert's own actions gives back its next states.
/// `None` where `spec`'s observation is not its state, so cannot be set.
pub fn replay_actions(
    spec: &str,
    pairs: &Transitions,
    actions: &[f32],
) -> Result<Option<Vec<f64>>, TrainError> {
    let (d, a) = (pairs.obs_dim, pairs.act_dim);
    let Some(mut sim) = StateSetter::try_new(spec, d)? else {
        return Ok(None);
    };
    let (low, high) = sim.bounds();
    let mut reached = Vec::with_capacity(pairs.len() * d);
    for i in 0..pairs.len() {
        let action: Vec<f64> = (0..a)
            .map(|j| f64::from(actions[i * a + j]).clamp(low[j], high[j]))
            .collect();
        reached.extend(sim.step_from(&pairs.states[i * d..(i + 1) * d], &action)?.1);
    }
    Ok(Some(reached))
}

/// How close `actions` lead from the expert's states to where the expert went: the mean over
/// every state entry of `|reached - next| / scale` (`scale`: a per-dimension standard deviation),
/// with `reached` from [`replay_actions`]. It needs no expert action, so it measures labels the
/// way learning from observation can. `None` where `spec`'s observation cannot be set.
pub fn replay_error(
    spec: &str,
    pairs: &Transitions,
    actions: &[f32],
    scale: &[f32],
) -> Result<Option<f64>, TrainError> {
    let d = pairs.obs_dim;
    if scale.len() != d {
        return Err(TrainError::Corrupt(format!(
            "replay error: {} scales for {d}-dim states",
            scale.len()
        )));
    }
    let Some(reached) = replay_actions(spec, pairs, actions)? else {
        return Ok(None);
    };
    let sum: f64 = reached
        .chunks_exact(d)
        .zip(pairs.next_states.chunks_exact(d))
        .flat_map(|(r, n)| r.iter().zip(n).zip(scale))
        .map(|((&r, &n), &sd)| (r - f64::from(n)).abs() / f64::from(sd))
        .sum();
    Ok(Some(sum / (pairs.len() * d).max(1) as f64))
}

/// `cfg.transitions` recovery pairs for pi (`recovery`): each starts at an expert state `s_t`
/// drawn uniformly among those with `cfg.horizon` more transitions in the same episode (with
/// probability `cfg.launch_share`, among those of them in an episode's first
/// `cfg.launch_steps` steps), applies the labels of transitions `t..t + horizon`, each plus
/// Gaussian noise (`cfg.noise` of the box's half-width, clipped to the box), and pairs the
/// state reached with the expert's `s_{t + horizon + 1}`. A walk the task ends (a fall) is
/// drawn again, at most `10 x transitions` draws in all. Returns the pairs as transitions
/// (`states`: the states reached, `next_states`: the expert's states to head for, `actions`:
/// the last noisy label applied) and the simulator steps taken.
pub fn recovery_pairs(
    spec: &str,
    expert: &Transitions,
    labels: &[f32],
    cfg: &RecoveryConfig,
    rng: &mut ChaCha8Rng,
) -> Result<(Transitions, u64), TrainError> {
    let (transitions, horizon, noise) = (cfg.transitions, cfg.horizon, cfg.noise);
    let (d, a) = (expert.obs_dim, expert.act_dim);
    let mut sim = StateSetter::new(spec, d, "recovery")?;
    let (low, high) = sim.bounds();
    let mut out = Transitions::new(d, a);
    // ahead[i]: how many transitions follow i in the same episode.
    let n = expert.len();
    let mut ahead = vec![0usize; n];
    for i in (0..n.saturating_sub(1)).rev() {
        if expert.continues(i) {
            ahead[i] = ahead[i + 1] + 1;
        }
    }
    let starts: Vec<usize> = (0..n).filter(|&i| ahead[i] >= horizon).collect();
    let mut steps = 0u64;
    if starts.is_empty() {
        return Ok((out, steps));
    }
    // The starts in an episode's launch: since[i] counts the transitions before i in its
    // episode.
    let launch: Vec<usize> = if cfg.launch_share > 0.0 {
        let mut since = vec![0usize; n];
        for i in 1..n {
            if expert.continues(i - 1) {
                since[i] = since[i - 1] + 1;
            }
        }
        starts
            .iter()
            .copied()
            .filter(|&i| since[i] < cfg.launch_steps)
            .collect()
    } else {
        Vec::new()
    };
    // Label k plus noise, clipped to the box.
    let noisy = |k: usize, action: &mut [f64], rng: &mut ChaCha8Rng| {
        for j in 0..a {
            let half = (high[j] - low[j]) / 2.0;
            let z: f64 = rng.sample(StandardNormal);
            action[j] = (f64::from(labels[k * a + j]) + noise * half * z).clamp(low[j], high[j]);
        }
    };
    let mut action = vec![0.0; a];
    let mut draws = 0;
    while out.len() < transitions && draws < 10 * transitions {
        draws += 1;
        // No draw for the share when it is off, so that such runs keep their random stream.
        let from = if !launch.is_empty() && rng.random::<f64>() < cfg.launch_share {
            &launch
        } else {
            &starts
        };
        let t = from[rng.random_range(0..from.len())];
        let start: Vec<f64> = expert.states[t * d..(t + 1) * d]
            .iter()
            .map(|&x| f64::from(x))
            .collect();
        sim.set(&start)?;
        let mut state = Vec::new();
        let mut ended = false;
        for k in t..t + horizon {
            noisy(k, &mut action, rng);
            let step = sim.env.step(&action)?;
            steps += 1;
            if step.terminated {
                ended = true;
                break;
            }
            state = step.obs;
        }
        if ended {
            continue;
        }
        let target = &expert.next_states[(t + horizon) * d..(t + horizon + 1) * d];
        let target: Vec<f64> = target.iter().map(|&x| f64::from(x)).collect();
        out.push(&state, &action, &target);
    }
    Ok((out, steps))
}

/// Labels per rayon task in [`refine_labels`] (each task builds its own simulator).
const REFINE_CHUNK: usize = 256;

/// Refines `labels` of `pairs` through the simulator (`refine`): for each pair `(s_t,
/// s_{t+1})`, the label is the starting point of `iterations` projected Gauss-Newton steps on
/// `|(step(s_t, a) - s_{t+1}) / scale|^2` over the action box, each with a forward-difference
/// Jacobian (one simulator step per action dimension, the difference taken inwards at a bound)
/// and accepted only if it lowers the residual (else halved, twice at most). So the label
/// becomes an action that leads where the expert went, as far as the simulator can tell. With
/// `effort` w > 0 the search minimises `|r|^2 + w |a|^2` instead: of the actions that lead about
/// as close, the smallest, so a direction the next state hardly depends on (where the residual
/// cannot tell actions apart) is pulled towards zero instead of keeping M's guess. It reads no
/// expert action; it needs a simulator that can be set to a state. Returns the simulator steps
/// taken. The same labels and `pairs` give the same result in any thread
/// count: every pair starts from a reset simulator.
pub fn refine_labels(
    spec: &str,
    pairs: &Transitions,
    labels: &mut [f32],
    iterations: usize,
    effort: f64,
    scale: &[f32],
) -> Result<u64, TrainError> {
    use rayon::prelude::*;
    let (d, a) = (pairs.obs_dim, pairs.act_dim);
    if iterations == 0 || pairs.is_empty() {
        return Ok(0);
    }
    if labels.len() != pairs.len() * a || scale.len() != d {
        return Err(TrainError::Corrupt(format!(
            "refine: {} labels and {} scales for {} pairs of {d}-dim states and {a}-dim actions",
            labels.len(),
            scale.len(),
            pairs.len()
        )));
    }
    let steps = labels
        .par_chunks_mut(REFINE_CHUNK * a)
        .enumerate()
        .map(|(c, chunk)| -> Result<u64, TrainError> {
            let mut sim = StateSetter::new(spec, d, "refine")?;
            let (low, high) = sim.bounds();
            let mut steps = 0;
            for (k, label) in chunk.chunks_exact_mut(a).enumerate() {
                let i = c * REFINE_CHUNK + k;
                let s = &pairs.states[i * d..(i + 1) * d];
                let target = &pairs.next_states[i * d..(i + 1) * d];
                let search = Search {
                    iterations,
                    effort,
                    scale,
                };
                steps += refine_one(&mut sim, (&low, &high), s, target, label, &search)?;
            }
            Ok(steps)
        })
        .collect::<Result<Vec<u64>, TrainError>>()?;
    Ok(steps.iter().sum())
}

/// The settings of one label's search in [`refine_labels`].
struct Search<'a> {
    iterations: usize,
    effort: f64,
    scale: &'a [f32],
}

/// [`refine_labels`] for one pair; returns the simulator steps taken.
fn refine_one(
    sim: &mut StateSetter,
    (low, high): (&[f64], &[f64]),
    s: &[f32],
    target: &[f32],
    label: &mut [f32],
    search: &Search,
) -> Result<u64, TrainError> {
    let Search {
        iterations,
        effort,
        scale,
    } = *search;
    let a = label.len();
    let mut steps = 0u64;
    let mut residual = |sim: &mut StateSetter, action: &[f64]| -> Result<Vec<f64>, TrainError> {
        steps += 1;
        let (_, next) = sim.step_from(s, action)?;
        Ok(next
            .iter()
            .zip(target)
            .zip(scale)
            .map(|((&x, &t), &sd)| (x - f64::from(t)) / f64::from(sd))
            .collect())
    };
    let cost = |r: &[f64], act: &[f64]| {
        r.iter().map(|x| x * x).sum::<f64>() + effort * act.iter().map(|x| x * x).sum::<f64>()
    };
    let mut act: Vec<f64> = (0..a)
        .map(|j| f64::from(label[j]).clamp(low[j], high[j]))
        .collect();
    let mut r0 = residual(sim, &act)?;
    let mut c0 = cost(&r0, &act);
    for _ in 0..iterations {
        // Forward differences, inwards at a bound.
        let mut jac = vec![0.0; r0.len() * a];
        for j in 0..a {
            let h = 1e-3 * (high[j] - low[j]) / 2.0;
            let h = if act[j] + h > high[j] { -h } else { h };
            let mut probe = act.clone();
            probe[j] += h;
            let r = residual(sim, &probe)?;
            for (row, (&x, &y)) in r.iter().zip(&r0).enumerate() {
                jac[row * a + j] = (x - y) / h;
            }
        }
        let Some(delta) = gauss_newton_step(&jac, &r0, &act, effort) else {
            break;
        };
        let mut accepted = false;
        let mut step = 1.0;
        for _ in 0..3 {
            let cand: Vec<f64> = (0..a)
                .map(|j| (act[j] + step * delta[j]).clamp(low[j], high[j]))
                .collect();
            let r = residual(sim, &cand)?;
            let c = cost(&r, &cand);
            if c < c0 {
                (act, r0, c0, accepted) = (cand, r, c, true);
                break;
            }
            step /= 2.0;
        }
        if !accepted {
            break;
        }
    }
    for (l, &x) in label.iter_mut().zip(&act) {
        *l = x as f32;
    }
    Ok(steps)
}

/// The Gauss-Newton step of `|r|^2 + effort |act|^2`, that is
/// `-(J^T J + (lambda + effort) I)^{-1} (J^T r + effort act)`, for a row-major `(rows, a)`
/// Jacobian, with `lambda` a millionth of the mean diagonal (so without effort a direction the
/// state does not depend on moves nothing); `None` if the system is singular anyway.
fn gauss_newton_step(jac: &[f64], r: &[f64], act: &[f64], effort: f64) -> Option<Vec<f64>> {
    let (rows, a) = (r.len(), act.len());
    let mut m = vec![0.0; a * a];
    let mut g = vec![0.0; a];
    for row in 0..rows {
        let jr = &jac[row * a..(row + 1) * a];
        for p in 0..a {
            g[p] -= jr[p] * r[row];
            for q in 0..a {
                m[p * a + q] += jr[p] * jr[q];
            }
        }
    }
    let lambda = 1e-6 * (0..a).map(|p| m[p * a + p]).sum::<f64>() / a as f64 + 1e-12;
    for p in 0..a {
        m[p * a + p] += lambda + effort;
        g[p] -= effort * act[p];
    }
    // Cholesky, in place (lower triangle), then the two triangular solves.
    for p in 0..a {
        for q in 0..=p {
            let mut v = m[p * a + q];
            for k in 0..q {
                v -= m[p * a + k] * m[q * a + k];
            }
            if p == q {
                if v <= 0.0 || !v.is_finite() {
                    return None;
                }
                m[p * a + p] = v.sqrt();
            } else {
                m[p * a + q] = v / m[q * a + q];
            }
        }
    }
    for p in 0..a {
        let mut v = g[p];
        for k in 0..p {
            v -= m[p * a + k] * g[k];
        }
        g[p] = v / m[p * a + p];
    }
    for p in (0..a).rev() {
        let mut v = g[p];
        for k in p + 1..a {
            v -= m[k * a + p] * g[k];
        }
        g[p] = v / m[p * a + p];
    }
    Some(g)
}
