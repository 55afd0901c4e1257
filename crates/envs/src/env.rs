//! The [`Env`] trait and the generic Gymnasium `MujocoEnv` + `TimeLimit` machinery that every
//! task shares.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::sim::Sim;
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

/// What distinguishes one task from another; [`GymEnv`] does the rest.
pub(crate) trait Task: Send + 'static {
    /// Size of the observation given the model's sizes.
    fn obs_dim(&self, sim: &Sim) -> usize;
    /// Writes the observation of the current state.
    fn write_obs(&self, sim: &Sim, out: &mut [f64]);
    /// Draws the reset state around `(init_qpos, init_qvel)` into `(qpos, qvel)`.
    fn reset_noise(
        &self,
        rng: &mut ChaCha8Rng,
        init: (&[f64], &[f64]),
        qpos: &mut [f64],
        qvel: &mut [f64],
    );
    /// Simulates one step (`sim.step(action, frame_skip, ..)`) and returns the reward, whether
    /// the task terminates, and the reward's terms.
    fn step(
        &self,
        sim: &mut Sim,
        action: &[f64],
        frame_skip: usize,
        dt: f64,
    ) -> (f64, bool, RewardTerms);
}

/// Settings every task has.
pub(crate) struct Common {
    pub id: &'static str,
    pub frame_skip: usize,
    pub max_episode_steps: usize,
}

/// A Gymnasium `MujocoEnv` subclass (`T`) inside a `TimeLimit`.
pub(crate) struct GymEnv<T: Task> {
    id: &'static str,
    task: T,
    sim: Sim,
    obs_space: BoxSpace,
    act_space: BoxSpace,
    init_qpos: Vec<f64>,
    init_qvel: Vec<f64>,
    frame_skip: usize,
    dt: f64,
    max_episode_steps: usize,
    elapsed: usize,
    rng: Option<ChaCha8Rng>,
    scratch_qpos: Vec<f64>,
    scratch_qvel: Vec<f64>,
}

impl<T: Task> GymEnv<T> {
    /// Builds the env for `task` on the loaded simulation.
    pub fn new(common: Common, task: T, sim: Sim) -> Self {
        let (low, high) = sim.ctrl_range();
        let obs_space = BoxSpace::unbounded(task.obs_dim(&sim));
        let init_qpos = sim.qpos0();
        let init_qvel = vec![0.0; sim.nv];
        let dt = sim.timestep * common.frame_skip as f64;
        Self {
            id: common.id,
            obs_space,
            act_space: BoxSpace::new(low, high),
            scratch_qpos: init_qpos.clone(),
            scratch_qvel: init_qvel.clone(),
            init_qpos,
            init_qvel,
            frame_skip: common.frame_skip,
            dt,
            max_episode_steps: common.max_episode_steps,
            elapsed: 0,
            rng: None,
            task,
            sim,
        }
    }

    fn check_obs_buf(&self, obs: &[f64]) -> Result<(), EnvError> {
        if obs.len() != self.obs_space.dim() {
            return Err(EnvError::Shape {
                env: self.id.to_string(),
                problem: format!(
                    "observation buffer has {} entries, expected {}",
                    obs.len(),
                    self.obs_space.dim()
                ),
            });
        }
        Ok(())
    }

    fn check_state(&self, qpos: &[f64], qvel: &[f64]) -> Result<(), EnvError> {
        let bad = |problem: String| EnvError::BadState {
            env: self.id.to_string(),
            problem,
        };
        if qpos.len() != self.sim.nq {
            return Err(bad(format!(
                "qpos has {} entries, expected nq = {}",
                qpos.len(),
                self.sim.nq
            )));
        }
        if qvel.len() != self.sim.nv {
            return Err(bad(format!(
                "qvel has {} entries, expected nv = {}",
                qvel.len(),
                self.sim.nv
            )));
        }
        for (name, v) in [("qpos", qpos), ("qvel", qvel)] {
            if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                return Err(bad(format!("{name}[{i}] is not finite ({})", v[i])));
            }
        }
        Ok(())
    }
}

impl<T: Task> Env for GymEnv<T> {
    fn id(&self) -> &str {
        self.id
    }
    fn observation_space(&self) -> &BoxSpace {
        &self.obs_space
    }
    fn action_space(&self) -> &BoxSpace {
        &self.act_space
    }
    fn nq(&self) -> usize {
        self.sim.nq
    }
    fn nv(&self) -> usize {
        self.sim.nv
    }
    fn dt(&self) -> f64 {
        self.dt
    }
    fn max_episode_steps(&self) -> usize {
        self.max_episode_steps
    }
    fn elapsed_steps(&self) -> usize {
        self.elapsed
    }
    fn qpos(&self) -> &[f64] {
        self.sim.qpos()
    }
    fn qvel(&self) -> &[f64] {
        self.sim.qvel()
    }

    fn reset_into(&mut self, seed: Option<u64>, obs: &mut [f64]) -> Result<(), EnvError> {
        self.check_obs_buf(obs)?;
        if let Some(s) = seed {
            self.rng = Some(ChaCha8Rng::seed_from_u64(s));
        }
        let rng = self.rng.get_or_insert_with(ChaCha8Rng::from_os_rng);
        self.sim.reset_data();
        self.task.reset_noise(
            rng,
            (&self.init_qpos, &self.init_qvel),
            &mut self.scratch_qpos,
            &mut self.scratch_qvel,
        );
        self.sim.set_state(&self.scratch_qpos, &self.scratch_qvel);
        self.elapsed = 0;
        self.task.write_obs(&self.sim, obs);
        Ok(())
    }

    fn reset_to_state(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<Vec<f64>, EnvError> {
        self.check_state(qpos, qvel)?;
        self.sim.reset_data();
        self.sim.set_state(qpos, qvel);
        self.elapsed = 0;
        Ok(self.observation())
    }

    fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<(), EnvError> {
        self.check_state(qpos, qvel)?;
        self.sim.set_state(qpos, qvel);
        Ok(())
    }

    fn step_into(&mut self, action: &[f64], obs: &mut [f64]) -> Result<StepOutcome, EnvError> {
        if action.len() != self.act_space.dim() {
            return Err(EnvError::ActionLength {
                env: self.id.to_string(),
                got: action.len(),
                expected: self.act_space.dim(),
            });
        }
        if let Some(index) = action.iter().position(|a| !a.is_finite()) {
            return Err(EnvError::ActionNotFinite {
                env: self.id.to_string(),
                index,
                value: action[index],
            });
        }
        self.check_obs_buf(obs)?;
        let (reward, terminated, terms) =
            self.task
                .step(&mut self.sim, action, self.frame_skip, self.dt);
        self.task.write_obs(&self.sim, obs);
        self.elapsed += 1;
        Ok(StepOutcome {
            reward,
            terminated,
            truncated: self.elapsed >= self.max_episode_steps,
            terms,
        })
    }

    fn observation(&self) -> Vec<f64> {
        let mut obs = vec![0.0; self.obs_space.dim()];
        self.task.write_obs(&self.sim, &mut obs);
        obs
    }
}

/// `weight * sum(action^2)`, Gymnasium's control cost.
pub(crate) fn control_cost(weight: f64, action: &[f64]) -> f64 {
    weight * action.iter().map(|a| a * a).sum::<f64>()
}

/// `base + U(-scale, scale)` per entry, numpy's `uniform(low, high)`: `low + (high - low) * u`.
pub(crate) fn add_uniform(rng: &mut ChaCha8Rng, scale: f64, base: &[f64], out: &mut [f64]) {
    use rand::Rng;
    let (low, high) = (-scale, scale);
    for (o, b) in out.iter_mut().zip(base) {
        *o = b + (low + (high - low) * rng.random::<f64>());
    }
}

/// `base + scale * N(0, 1)` per entry.
pub(crate) fn add_normal(rng: &mut ChaCha8Rng, scale: f64, base: &[f64], out: &mut [f64]) {
    use rand::Rng;
    for (o, b) in out.iter_mut().zip(base) {
        *o = b + scale * rng.sample::<f64, _>(rand_distr::StandardNormal);
    }
}

/// Copies `qpos[skip..]` then `qvel` (each entry clipped to `[-clip, clip]` when `clip` is
/// given via `vel_clip`) into `out`; returns the number of entries written.
pub(crate) fn write_pos_vel(
    sim: &Sim,
    skip: usize,
    vel_clip: Option<f64>,
    out: &mut [f64],
) -> usize {
    let pos = &sim.qpos()[skip..];
    let vel = sim.qvel();
    out[..pos.len()].copy_from_slice(pos);
    let v = &mut out[pos.len()..pos.len() + vel.len()];
    match vel_clip {
        Some(c) => v
            .iter_mut()
            .zip(vel)
            .for_each(|(o, x)| *o = clip(*x, -c, c)),
        None => v.copy_from_slice(vel),
    }
    pos.len() + vel.len()
}

/// numpy's `clip` for one value: NaN stays NaN.
pub(crate) fn clip(x: f64, low: f64, high: f64) -> f64 {
    if x < low {
        low
    } else if x > high {
        high
    } else {
        x
    }
}
