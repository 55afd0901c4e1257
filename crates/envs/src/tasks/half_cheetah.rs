//! `HalfCheetah-v5` (Gymnasium 1.4 `HalfCheetahEnv`, model `half_cheetah.xml`, frame skip 5).

use rand_chacha::ChaCha8Rng;

use crate::env::RewardTerms;
use crate::gym_env::{add_normal, add_uniform, write_pos_vel, Task};
use crate::params::{def, ParamDef, Params, Value};
use crate::sim::Sim;
use crate::tasks::planar::Progress;

/// The keyword options and their Gymnasium defaults.
pub(crate) const DEFS: &[ParamDef] = &[
    def("forward_reward_weight", Value::F64(1.0)),
    def("ctrl_cost_weight", Value::F64(0.1)),
    def("reset_noise_scale", Value::F64(0.1)),
    def(
        "exclude_current_positions_from_observation",
        Value::Bool(true),
    ),
];

/// The HalfCheetah task: never terminates.
pub(crate) struct HalfCheetah {
    /// The forward reward and the control cost.
    progress: Progress,
    reset_noise_scale: f64,
    exclude_x: bool,
}

impl HalfCheetah {
    /// The task with the given options.
    pub fn new(p: &Params) -> Self {
        Self {
            progress: Progress::new(p),
            reset_noise_scale: p.f64("reset_noise_scale"),
            exclude_x: p.bool("exclude_current_positions_from_observation"),
        }
    }
}

impl Task for HalfCheetah {
    fn obs_dim(&self, sim: &Sim) -> usize {
        sim.nq + sim.nv - usize::from(self.exclude_x)
    }

    fn write_obs(&self, sim: &Sim, out: &mut [f64]) {
        write_pos_vel(sim, usize::from(self.exclude_x), None, out);
    }

    fn reset_noise(
        &self,
        rng: &mut ChaCha8Rng,
        init: (&[f64], &[f64]),
        qpos: &mut [f64],
        qvel: &mut [f64],
    ) {
        add_uniform(rng, self.reset_noise_scale, init.0, qpos);
        add_normal(rng, self.reset_noise_scale, init.1, qvel);
    }

    fn step(
        &self,
        sim: &mut Sim,
        action: &[f64],
        frame_skip: usize,
        dt: f64,
    ) -> (f64, bool, RewardTerms) {
        self.progress.step(sim, action, frame_skip, dt)
    }
}
