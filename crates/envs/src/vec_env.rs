//! N copies of an env stepped together, in parallel over a few threads.

use rayon::prelude::*;

use crate::{make, BoxSpace, Env, EnvError, RewardTerms};

/// The batched result of [`VecEnv::step`]; arrays are row-major over the copies.
#[derive(Debug, Clone, Default)]
pub struct VecStep {
    /// `(N, d)`: each copy's observation after the step; for a copy whose episode just ended
    /// this is already the first observation of its next episode (automatic reset).
    pub obs: Vec<f64>,
    /// `N` rewards.
    pub rewards: Vec<f64>,
    /// `N` terminated flags.
    pub terminated: Vec<bool>,
    /// `N` truncated flags.
    pub truncated: Vec<bool>,
    /// `(N, d)`: the last observation of the episode that ended at this step, in the rows where
    /// `terminated || truncated`; other rows are left as they were.
    pub final_obs: Vec<f64>,
    /// `N` sets of reward terms (Gymnasium's `info` keys, see [`RewardTerms`]); empty for a copy
    /// that stood still.
    pub terms: Vec<RewardTerms>,
}

/// How many contiguous runs of copies each thread gets per step (rayon balances them).
pub const CHUNKS_PER_THREAD: usize = 4;

/// N copies of one env with automatic reset: when a copy's episode ends it is reset (continuing
/// its own noise generator) within the same step. Copy `i` is seeded with `seed + i` by
/// [`VecEnv::reset`]. The copies are split into a few contiguous chunks per thread
/// ([`CHUNKS_PER_THREAD`]), so that a thread that the OS delays does not hold up the others.
pub struct VecEnv {
    envs: Vec<Box<dyn Env>>,
    pool: Option<rayon::ThreadPool>,
    chunk: usize,
    obs_dim: usize,
    action_dim: usize,
    out: VecStep,
}

impl VecEnv {
    /// `n` copies of `make(spec)` stepped on `threads` threads (1: on the calling thread).
    pub fn new(spec: &str, n: usize, threads: usize) -> Result<Self, EnvError> {
        let first = make(spec)?;
        let id = first.id().to_string();
        if n == 0 {
            return Err(EnvError::Shape {
                env: id,
                problem: "a vectorised env needs at least one copy".into(),
            });
        }
        let mut envs = vec![first];
        for _ in 1..n {
            envs.push(make(spec)?);
        }
        let threads = threads.clamp(1, n);
        let pool = if threads > 1 {
            Some(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .map_err(|e| EnvError::Shape {
                        env: id,
                        problem: format!("cannot start {threads} threads: {e}"),
                    })?,
            )
        } else {
            None
        };
        let (obs_dim, action_dim) = (envs[0].obs_dim(), envs[0].action_dim());
        Ok(Self {
            out: VecStep {
                obs: vec![0.0; n * obs_dim],
                rewards: vec![0.0; n],
                terminated: vec![false; n],
                truncated: vec![false; n],
                final_obs: vec![0.0; n * obs_dim],
                terms: vec![RewardTerms::default(); n],
            },
            chunk: n.div_ceil(threads * CHUNKS_PER_THREAD),
            envs,
            pool,
            obs_dim,
            action_dim,
        })
    }

    /// The number of copies N.
    pub fn num_envs(&self) -> usize {
        self.envs.len()
    }

    /// Observation size d.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Action size.
    pub fn action_dim(&self) -> usize {
        self.action_dim
    }

    /// The action space of one copy.
    pub fn action_space(&self) -> &BoxSpace {
        self.envs[0].action_space()
    }

    /// The copies.
    pub fn envs(&self) -> &[Box<dyn Env>] {
        &self.envs
    }

    /// The copies, mutably (e.g. to put one into a given state with [`Env::reset_to_state`]).
    pub fn envs_mut(&mut self) -> &mut [Box<dyn Env>] {
        &mut self.envs
    }

    /// The observations `(N, d)` as of the last reset or step.
    pub fn obs(&self) -> &[f64] {
        &self.out.obs
    }

    /// Resets every copy (copy `i` with seed `seed + i` when a seed is given) and returns the
    /// observations `(N, d)`.
    pub fn reset(&mut self, seed: Option<u64>) -> &[f64] {
        let d = self.obs_dim;
        for (i, (env, obs)) in self
            .envs
            .iter_mut()
            .zip(self.out.obs.chunks_exact_mut(d))
            .enumerate()
        {
            // Cannot fail: the row has the right size.
            let _ = env.reset_into(seed.map(|s| s.wrapping_add(i as u64)), obs);
        }
        &self.out.obs
    }

    /// Steps every copy with its row of `actions` (`(N, |a|)` row-major). All actions are
    /// checked before any copy steps, so an error leaves every copy unchanged.
    pub fn step(&mut self, actions: &[f64]) -> Result<&VecStep, EnvError> {
        self.step_masked(actions, None)
    }

    /// [`VecEnv::step`] for the copies with `active[i]` only (all when `None`). An inactive
    /// copy does not move: its observation row stays, its reward is 0 and its flags false, and
    /// its row of `actions` is ignored (not even checked). A rollout that has what it needs from
    /// a copy stops paying for its steps this way.
    pub fn step_masked(
        &mut self,
        actions: &[f64],
        active: Option<&[bool]>,
    ) -> Result<&VecStep, EnvError> {
        let (n, a, d) = (self.envs.len(), self.action_dim, self.obs_dim);
        let id = || self.envs[0].id().to_string();
        if actions.len() != n * a {
            return Err(EnvError::Shape {
                env: id(),
                problem: format!(
                    "actions have {} entries, expected {n} copies x {a} = {}",
                    actions.len(),
                    n * a
                ),
            });
        }
        if let Some(m) = active {
            if m.len() != n {
                return Err(EnvError::Shape {
                    env: id(),
                    problem: format!("the mask has {} entries for {n} copies", m.len()),
                });
            }
        }
        let is_active = |copy: usize| active.is_none_or(|m| m[copy]);
        if let Some(i) = (0..actions.len()).find(|&i| is_active(i / a) && !actions[i].is_finite()) {
            return Err(EnvError::ActionNotFinite {
                env: format!("{} (copy {})", id(), i / a),
                index: i % a,
                value: actions[i],
            });
        }
        let out = &mut self.out;
        let c = self.chunk;
        match &self.pool {
            None => step_chunk(
                &mut self.envs,
                actions,
                active,
                &mut out.obs,
                &mut out.final_obs,
                &mut out.rewards,
                &mut out.terminated,
                &mut out.truncated,
                &mut out.terms,
            )?,
            Some(pool) => pool.install(|| {
                self.envs
                    .par_chunks_mut(c)
                    .zip(actions.par_chunks(c * a))
                    .zip(out.obs.par_chunks_mut(c * d))
                    .zip(out.final_obs.par_chunks_mut(c * d))
                    .zip(out.rewards.par_chunks_mut(c))
                    .zip(out.terminated.par_chunks_mut(c))
                    .zip(out.truncated.par_chunks_mut(c))
                    .zip(out.terms.par_chunks_mut(c))
                    .enumerate()
                    .try_for_each(|(k, (((((((e, ac), o), f), r), te), tr), ts))| {
                        let m = active.map(|m| &m[k * c..(k * c + e.len())]);
                        step_chunk(e, ac, m, o, f, r, te, tr, ts)
                    })
            })?,
        }
        Ok(&self.out)
    }
}

/// Steps a contiguous run of copies (those `active`, or all), resetting those whose episode
/// ended.
#[allow(clippy::too_many_arguments)]
fn step_chunk(
    envs: &mut [Box<dyn Env>],
    actions: &[f64],
    active: Option<&[bool]>,
    obs: &mut [f64],
    final_obs: &mut [f64],
    rewards: &mut [f64],
    terminated: &mut [bool],
    truncated: &mut [bool],
    terms: &mut [RewardTerms],
) -> Result<(), EnvError> {
    let Some(first) = envs.first() else {
        return Ok(());
    };
    let (a, d) = (first.action_dim(), first.obs_dim());
    for (i, env) in envs.iter_mut().enumerate() {
        if active.is_some_and(|m| !m[i]) {
            rewards[i] = 0.0;
            terminated[i] = false;
            truncated[i] = false;
            terms[i] = RewardTerms::default();
            continue;
        }
        let row = &mut obs[i * d..(i + 1) * d];
        let o = env.step_into(&actions[i * a..(i + 1) * a], row)?;
        rewards[i] = o.reward;
        terminated[i] = o.terminated;
        truncated[i] = o.truncated;
        terms[i] = o.terms;
        if o.terminated || o.truncated {
            final_obs[i * d..(i + 1) * d].copy_from_slice(row);
            env.reset_into(None, row)?;
        }
    }
    Ok(())
}
