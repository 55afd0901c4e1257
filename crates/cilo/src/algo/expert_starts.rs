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

/// `transitions` recovery pairs for pi (`recovery`): each starts at an expert state `s_t` drawn
/// uniformly among those with `horizon` more transitions in the same episode, applies the
/// labels of transitions `t..t + horizon`, each plus Gaussian noise (`noise` of the box's
/// half-width, clipped to the box), and pairs the state reached with the expert's
/// `s_{t + horizon + 1}`. A walk the task ends (a fall) is drawn again, at most `10 x
/// transitions` draws in all. Returns the pairs as transitions (`states`: the states reached,
/// `next_states`: the expert's states to head for, `actions`: the last noisy label applied) and
/// the simulator steps taken.
pub fn recovery_pairs(
    spec: &str,
    expert: &Transitions,
    labels: &[f32],
    transitions: usize,
    horizon: usize,
    noise: f64,
    rng: &mut ChaCha8Rng,
) -> Result<(Transitions, u64), TrainError> {
    let (d, a) = (expert.obs_dim, expert.act_dim);
    let mut sim = StateSetter::new(spec, d, "recovery")?;
    let (low, high) = sim.bounds();
    let mut out = Transitions::new(d, a);
    // ahead[i]: how many transitions follow i in the same episode (its next state is the next
    // transition's state).
    let n = expert.len();
    let mut ahead = vec![0usize; n];
    for i in (0..n.saturating_sub(1)).rev() {
        if expert.next_states[i * d..(i + 1) * d] == expert.states[(i + 1) * d..(i + 2) * d] {
            ahead[i] = ahead[i + 1] + 1;
        }
    }
    let starts: Vec<usize> = (0..n).filter(|&i| ahead[i] >= horizon).collect();
    let mut steps = 0u64;
    if starts.is_empty() {
        return Ok((out, steps));
    }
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
        let t = starts[rng.random_range(0..starts.len())];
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
