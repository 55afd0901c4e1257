//! The [`Env`] trait and what a step returns.

use crate::{BoxSpace, EnvError};

/// The named reward terms of one step, with Gymnasium's `info` key names (`reward_forward`,
/// `reward_ctrl`, `reward_contact`, `reward_survive`); costs are stored negated, as in
/// Gymnasium. Fixed capacity, so stepping does not allocate for them.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RewardTerms {
    names: [&'static str; 4],
    values: [f64; 4],
    len: usize,
}

impl RewardTerms {
    /// Appends a term (at most four; further terms are ignored).
    pub fn push(&mut self, name: &'static str, value: f64) {
        if self.len < self.names.len() {
            self.names[self.len] = name;
            self.values[self.len] = value;
            self.len += 1;
        }
    }

    /// The value of term `name`, if the task has it.
    pub fn get(&self, name: &str) -> Option<f64> {
        self.iter().find(|(n, _)| *n == name).map(|(_, v)| v)
    }

    /// The terms in the task's order.
    pub fn iter(&self) -> impl Iterator<Item = (&'static str, f64)> + '_ {
        self.names[..self.len]
            .iter()
            .copied()
            .zip(self.values[..self.len].iter().copied())
    }

    /// The number of terms.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether there are no terms.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

/// What one step returns besides the observation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepOutcome {
    /// The reward.
    pub reward: f64,
    /// The episode ended by the task's rule (e.g. the hopper fell).
    pub terminated: bool,
    /// The episode reached the time limit (`max_episode_steps`, 1000 by default).
    pub truncated: bool,
    /// The reward's named terms.
    pub terms: RewardTerms,
}

/// The result of [`Env::step`].
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// The observation after the step.
    pub obs: Vec<f64>,
    /// The reward.
    pub reward: f64,
    /// The episode ended by the task's rule.
    pub terminated: bool,
    /// The episode reached the time limit.
    pub truncated: bool,
    /// The reward's named terms.
    pub terms: RewardTerms,
}

/// An environment in the spirit of Gymnasium's `Env` (wrapped in `TimeLimit`).
///
/// Stepping on after `terminated` or `truncated` is allowed and simulates on, exactly as MuJoCo
/// would; the flags keep reporting what Gymnasium would report.
pub trait Env: Send {
    /// The registered id, e.g. `Hopper-v5`.
    fn id(&self) -> &str;
    /// The observation space (unbounded for these tasks, as in Gymnasium).
    fn observation_space(&self) -> &BoxSpace;
    /// The action space: the actuators' control ranges.
    fn action_space(&self) -> &BoxSpace;
    /// Number of position coordinates (`model.nq`).
    fn nq(&self) -> usize;
    /// Number of velocity coordinates (`model.nv`).
    fn nv(&self) -> usize;
    /// Simulated time per step: `timestep * frame_skip`.
    fn dt(&self) -> f64;
    /// The time limit, after which steps report `truncated`.
    fn max_episode_steps(&self) -> usize;
    /// Steps since the last reset.
    fn elapsed_steps(&self) -> usize;
    /// Current generalised positions.
    fn qpos(&self) -> &[f64];
    /// Current generalised velocities.
    fn qvel(&self) -> &[f64];

    /// Resets to the initial state plus the task's reset noise, reseeding the noise generator
    /// when `seed` is given (otherwise it continues; an env never seeded draws its seed from the
    /// OS, as Gymnasium does). Writes the observation into `obs`.
    fn reset_into(&mut self, seed: Option<u64>, obs: &mut [f64]) -> Result<(), EnvError>;
    /// Resets the simulation (`mj_resetData`, step counter 0) and sets the state to
    /// `(qpos, qvel)`, with no noise: Gymnasium's `reset()` followed by `set_state`. Returns the
    /// observation.
    fn reset_to_state(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<Vec<f64>, EnvError>;
    /// Gymnasium's `set_state`: writes qpos and qvel and runs `mj_forward`; the rest of the
    /// simulation state (warm start, step counter) is kept.
    fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<(), EnvError>;
    /// Steps with `action` (MuJoCo clamps it to the control range; the control cost uses it
    /// unclamped, as Gymnasium does) and writes the new observation into `obs`.
    fn step_into(&mut self, action: &[f64], obs: &mut [f64]) -> Result<StepOutcome, EnvError>;
    /// The observation of the current state.
    fn observation(&self) -> Vec<f64>;

    /// Size of an observation.
    fn obs_dim(&self) -> usize {
        self.observation_space().dim()
    }
    /// Size of an action.
    fn action_dim(&self) -> usize {
        self.action_space().dim()
    }
    /// Like [`Env::reset_into`], returning the observation.
    fn reset(&mut self, seed: Option<u64>) -> Vec<f64> {
        let mut obs = vec![0.0; self.obs_dim()];
        // Cannot fail: the buffer has the right size.
        let _ = self.reset_into(seed, &mut obs);
        obs
    }
    /// Like [`Env::step_into`], returning the observation.
    fn step(&mut self, action: &[f64]) -> Result<Step, EnvError> {
        let mut obs = vec![0.0; self.obs_dim()];
        let o = self.step_into(action, &mut obs)?;
        Ok(Step {
            obs,
            reward: o.reward,
            terminated: o.terminated,
            truncated: o.truncated,
            terms: o.terms,
        })
    }
}
