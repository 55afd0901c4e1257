//! Rolling a policy out in the vectorised environment: whole episodes, with their signatures
//! computed on the worker threads as each episode finishes.

use std::sync::Mutex;

use envs::{EnvError, VecEnv};

/// One finished episode.
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    /// The visited states, `(len + 1, d)`: the initial observation, then one per step.
    pub states: Vec<f64>,
    /// The actions taken (after clipping to the bounds), `(len, |a|)`.
    pub actions: Vec<f64>,
    /// The undiscounted return.
    pub ret: f64,
    /// The reward of each step, `len` of them: where in the episode the return was earned.
    pub rewards: Vec<f64>,
    /// The return's named terms summed over the episode (Gymnasium's `info` keys, e.g.
    /// `reward_forward`, `reward_ctrl`; costs negative), in the task's order.
    pub terms: Vec<(&'static str, f64)>,
    /// The number of steps.
    pub len: usize,
    /// Whether it ended by termination (not the time limit).
    pub terminated: bool,
    /// The signature of `states` at the requested depth (empty when none was asked for).
    pub signature: Vec<f32>,
}

/// Runs `episodes` episodes with `policy` on `venv` (reset with `seed`), copy `i` running
/// episodes `i, i + N, ...`. `policy` maps observation rows `(rows, d)` to action rows; actions
/// are clipped to the action space. With `signature_depth`, each episode's state signature is
/// computed on rayon's pool as soon as the episode ends. Episodes are returned in order.
pub fn rollout<P>(
    venv: &mut VecEnv,
    episodes: usize,
    seed: u64,
    mut policy: P,
    signature_depth: Option<usize>,
) -> Result<Vec<Episode>, RolloutError>
where
    P: FnMut(&[f64], usize) -> Result<Vec<f64>, RolloutError>,
{
    let n = venv.num_envs();
    let (d, a) = (venv.obs_dim(), venv.action_dim());
    let (low, high) = {
        let s = venv.action_space();
        (s.low.clone(), s.high.clone())
    };
    let results: Mutex<Vec<Option<Episode>>> = Mutex::new(vec![None; episodes]);
    let sig_error: Mutex<Option<pathsig::SigError>> = Mutex::new(None);
    rayon::in_place_scope(|scope| -> Result<(), RolloutError> {
        let mut obs = venv.reset(Some(seed)).to_vec();
        // Which episode each copy is running (None: finished its share). Copy i runs episodes
        // i, i + n, ... whatever their lengths, so that episode k's start state (copy k mod n
        // after k div n automatic resets) is the same for every policy.
        let mut current: Vec<Option<usize>> = (0..n).map(|i| (i < episodes).then_some(i)).collect();
        let mut paths: Vec<Vec<f64>> = (0..n).map(|i| obs[i * d..(i + 1) * d].to_vec()).collect();
        let mut acts: Vec<Vec<f64>> = vec![Vec::new(); n];
        let mut rets = vec![0.0; n];
        let mut rewards: Vec<Vec<f64>> = vec![Vec::new(); n];
        let mut terms: Vec<Vec<(&'static str, f64)>> = vec![Vec::new(); n];
        let mut actions = vec![0.0; n * a];
        while current.iter().any(Option::is_some) {
            let active: Vec<usize> = (0..n).filter(|&i| current[i].is_some()).collect();
            let mut rows = Vec::with_capacity(active.len() * d);
            for &i in &active {
                rows.extend_from_slice(&obs[i * d..(i + 1) * d]);
            }
            let out = policy(&rows, active.len())?;
            if out.len() != active.len() * a {
                return Err(RolloutError::Policy(format!(
                    "the policy returned {} values for {} rows of {a} actions",
                    out.len(),
                    active.len()
                )));
            }
            actions.fill(0.0);
            for (k, &i) in active.iter().enumerate() {
                for j in 0..a {
                    actions[i * a + j] = out[k * a + j].clamp(low[j], high[j]);
                }
            }
            // Copies that have run their share of episodes stand still.
            let mask: Vec<bool> = current.iter().map(Option::is_some).collect();
            let all = mask.iter().all(|&m| m);
            let step = venv.step_masked(&actions, (!all).then_some(&mask[..]))?;
            obs.copy_from_slice(&step.obs);
            for &i in &active {
                acts[i].extend_from_slice(&actions[i * a..(i + 1) * a]);
                rets[i] += step.rewards[i];
                rewards[i].push(step.rewards[i]);
                add_terms(&mut terms[i], &step.terms[i]);
                let done = step.terminated[i] || step.truncated[i];
                let last = if done {
                    &step.final_obs[i * d..(i + 1) * d]
                } else {
                    &step.obs[i * d..(i + 1) * d]
                };
                paths[i].extend_from_slice(last);
                if !done {
                    continue;
                }
                let episode = Episode {
                    len: acts[i].len() / a,
                    states: std::mem::replace(&mut paths[i], step.obs[i * d..(i + 1) * d].to_vec()),
                    actions: std::mem::take(&mut acts[i]),
                    ret: std::mem::replace(&mut rets[i], 0.0),
                    rewards: std::mem::take(&mut rewards[i]),
                    terms: std::mem::take(&mut terms[i]),
                    terminated: step.terminated[i],
                    signature: Vec::new(),
                };
                let index = current[i].expect("active copies run an episode");
                current[i] = (index + n < episodes).then_some(index + n);
                let (results, sig_error) = (&results, &sig_error);
                scope.spawn(move |_| {
                    let mut episode = episode;
                    if let Some(depth) = signature_depth {
                        match pathsig::signature(&episode.states, d, depth) {
                            Ok(s) => episode.signature = s.into_iter().map(|x| x as f32).collect(),
                            Err(e) => *sig_error.lock().unwrap() = Some(e),
                        }
                    }
                    results.lock().unwrap()[index] = Some(episode);
                });
            }
        }
        Ok(())
    })?;
    if let Some(e) = sig_error.into_inner().unwrap() {
        return Err(RolloutError::Signature(e));
    }
    Ok(results
        .into_inner()
        .unwrap()
        .into_iter()
        .map(|e| e.expect("every episode finished"))
        .collect())
}

/// Adds one step's reward terms to an episode's sums.
fn add_terms(sums: &mut Vec<(&'static str, f64)>, step: &envs::RewardTerms) {
    for (name, value) in step.iter() {
        match sums.iter_mut().find(|(n, _)| *n == name) {
            Some((_, sum)) => *sum += value,
            None => sums.push((name, value)),
        }
    }
}

/// Errors of a rollout.
#[derive(Debug, thiserror::Error)]
pub enum RolloutError {
    /// The environment refused a step.
    #[error(transparent)]
    Env(#[from] EnvError),
    /// The policy failed or returned the wrong shape.
    #[error("policy: {0}")]
    Policy(String),
    /// A signature could not be computed.
    #[error("signature of an episode: {0}")]
    Signature(pathsig::SigError),
}

/// A network's failure while acting is the policy's.
impl From<crate::nn::NnError> for RolloutError {
    fn from(e: crate::nn::NnError) -> Self {
        RolloutError::Policy(e.to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_episodes_reward_terms_add_up_to_its_return() {
        for (task, a) in [("Hopper-v5", 3), ("Ant-v5", 8), ("Swimmer-v5", 2)] {
            let mut venv = VecEnv::new(task, 3, 1).unwrap();
            let eps = rollout(&mut venv, 4, 7, |_, rows| Ok(vec![0.4; rows * a]), None).unwrap();
            for e in &eps {
                let names: Vec<&str> = e.terms.iter().map(|(n, _)| *n).collect();
                assert!(names.contains(&"reward_ctrl"), "{task}: {names:?}");
                let sum: f64 = e.terms.iter().map(|(_, v)| v).sum();
                assert!(
                    (sum - e.ret).abs() <= 1e-9 * e.ret.abs().max(1.0),
                    "{task}: terms {:?} sum to {sum}, the return is {}",
                    e.terms,
                    e.ret
                );
                // A constant action of 0.4 costs the same every step.
                let ctrl = e.terms.iter().find(|(n, _)| *n == "reward_ctrl").unwrap().1;
                assert!(ctrl < 0.0, "{task}: {ctrl}");
                // One reward per step, adding up to the return.
                assert_eq!(e.rewards.len(), e.len, "{task}");
                let by_step: f64 = e.rewards.iter().sum();
                assert!(
                    (by_step - e.ret).abs() <= 1e-9 * e.ret.abs().max(1.0),
                    "{task}"
                );
            }
        }
    }
}
