//! An option beyond the paper: random-action transitions started from the expert's own states,
//! so that M sees the dynamics where it has to label (`random_pool.from_expert_states`).
//!
//! A random policy started from the initial state rarely gets near an expert's states (a random
//! Hopper falls within a few dozen steps), and M trained on that pool labels the expert's
//! transitions badly. Started from an expert state, a few random actions show M what the
//! actions do *there*. This uses the simulator's ability to set a state, which a real robot
//! lacks; it uses no expert action.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::transitions::Transitions;
use super::TrainError;
use crate::data::Dataset;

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
    let mut env = envs::make(spec)?;
    let (nq, nv, d) = (env.nq(), env.nv(), env.obs_dim());
    // The observation must be (qpos without its first `skipped` entries, qvel): true of every
    // task here except Ant with contact forces in its observation.
    let skipped = (nq + nv)
        .checked_sub(d)
        .filter(|&k| k <= 2 && d == expert.obs_dim)
        .ok_or_else(|| {
            TrainError::Corrupt(format!(
                "random_pool.from_expert_states: {spec}'s {d}-dim observation is not \
                 (qpos, qvel) with nq = {nq}, nv = {nv}; this option does not apply to it"
            ))
        })?;
    let (low, high) = (
        env.action_space().low.clone(),
        env.action_space().high.clone(),
    );
    let mut out = Transitions::new(d, low.len());
    let mut qpos = vec![0.0; nq];
    while out.len() < transitions {
        let s = expert.state(rng.random_range(0..expert.len()));
        // The skipped coordinates (x, and y for Swimmer and Ant) do not enter the dynamics.
        qpos[skipped..].copy_from_slice(&s[..nq - skipped]);
        let mut obs = env.reset_to_state(&qpos, &s[nq - skipped..])?;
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
            let step = env.step(&a)?;
            out.push(&obs, &a, &step.obs);
            if step.terminated || out.len() >= transitions {
                break;
            }
            obs = step.obs;
        }
    }
    Ok(out)
}
