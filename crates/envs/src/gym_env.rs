//! The generic Gymnasium `MujocoEnv` + `TimeLimit` machinery that every task shares, and the
//! small numeric helpers the tasks use.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::env::{RewardTerms, StepOutcome};
use crate::sim::Sim;
use crate::{BoxSpace, Env, EnvError};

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
