//! `InvertedPendulum-v5` (Gymnasium 1.4 `InvertedPendulumEnv`, model `inverted_pendulum.xml`,
//! frame skip 2).

use rand_chacha::ChaCha8Rng;

use crate::env::RewardTerms;
use crate::gym_env::{add_uniform, write_pos_vel, Task};
use crate::params::{def, ParamDef, Params, Value};
use crate::sim::Sim;

/// The keyword options and their Gymnasium defaults.
pub(crate) const DEFS: &[ParamDef] = &[def("reset_noise_scale", Value::F64(0.01))];

/// The InvertedPendulum task: reward 1 while the pole angle stays within 0.2 rad,
/// terminated (reward 0) when it leaves it or the observation is not finite.
pub(crate) struct InvertedPendulum {
    reset_noise_scale: f64,
}

impl InvertedPendulum {
    /// The task with the given options.
    pub fn new(p: &Params) -> Self {
        Self {
            reset_noise_scale: p.f64("reset_noise_scale"),
        }
    }
}

impl Task for InvertedPendulum {
    fn obs_dim(&self, sim: &Sim) -> usize {
        sim.nq + sim.nv
    }

    fn write_obs(&self, sim: &Sim, out: &mut [f64]) {
        write_pos_vel(sim, 0, None, out);
    }

    fn reset_noise(
        &self,
        rng: &mut ChaCha8Rng,
        init: (&[f64], &[f64]),
        qpos: &mut [f64],
        qvel: &mut [f64],
    ) {
        add_uniform(rng, self.reset_noise_scale, init.0, qpos);
        add_uniform(rng, self.reset_noise_scale, init.1, qvel);
    }

    fn step(
        &self,
        sim: &mut Sim,
        action: &[f64],
        frame_skip: usize,
        _dt: f64,
    ) -> (f64, bool, RewardTerms) {
        sim.step(action, frame_skip, false);
        let finite = sim.qpos().iter().chain(sim.qvel()).all(|x| x.is_finite());
        let terminated = !finite || sim.qpos()[1].abs() > 0.2;
        let reward = if terminated { 0.0 } else { 1.0 };
        let mut terms = RewardTerms::default();
        terms.push("reward_survive", reward);
        (reward, terminated, terms)
    }
}
