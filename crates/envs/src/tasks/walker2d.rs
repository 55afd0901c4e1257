//! `Walker2d-v5` (Gymnasium 1.4 `Walker2dEnv`, model `walker2d_v5.xml`, frame skip 4).

use rand_chacha::ChaCha8Rng;

use crate::env::RewardTerms;
use crate::gym_env::{add_uniform, write_pos_vel, Task};
use crate::params::{def, ParamDef, Params, Value};
use crate::sim::Sim;
use crate::tasks::planar::{Progress, Survival};

/// The keyword options and their Gymnasium defaults.
pub(crate) const DEFS: &[ParamDef] = &[
    def("forward_reward_weight", Value::F64(1.0)),
    def("ctrl_cost_weight", Value::F64(1e-3)),
    def("healthy_reward", Value::F64(1.0)),
    def("terminate_when_unhealthy", Value::Bool(true)),
    def("healthy_z_range", Value::Range(0.8, 2.0)),
    def("healthy_angle_range", Value::Range(-1.0, 1.0)),
    def("reset_noise_scale", Value::F64(5e-3)),
    def(
        "exclude_current_positions_from_observation",
        Value::Bool(true),
    ),
];

/// The Walker2d task.
pub(crate) struct Walker2d {
    /// The forward reward and the control cost.
    progress: Progress,
    /// The alive bonus and termination.
    survival: Survival,
    healthy_z_range: (f64, f64),
    healthy_angle_range: (f64, f64),
    reset_noise_scale: f64,
    exclude_x: bool,
}

impl Walker2d {
    /// The task with the given options.
    pub fn new(p: &Params) -> Self {
        Self {
            progress: Progress::new(p),
            survival: Survival::new(p),
            healthy_z_range: p.range("healthy_z_range"),
            healthy_angle_range: p.range("healthy_angle_range"),
            reset_noise_scale: p.f64("reset_noise_scale"),
            exclude_x: p.bool("exclude_current_positions_from_observation"),
        }
    }

    /// z and angle strictly inside their ranges (NaN is unhealthy).
    fn is_healthy(&self, sim: &Sim) -> bool {
        let q = sim.qpos();
        let inside = |x: f64, (lo, hi): (f64, f64)| lo < x && x < hi;
        inside(q[1], self.healthy_z_range) && inside(q[2], self.healthy_angle_range)
    }
}

impl Task for Walker2d {
    fn obs_dim(&self, sim: &Sim) -> usize {
        sim.nq + sim.nv - usize::from(self.exclude_x)
    }

    fn write_obs(&self, sim: &Sim, out: &mut [f64]) {
        write_pos_vel(sim, usize::from(self.exclude_x), Some(10.0), out);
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
        dt: f64,
    ) -> (f64, bool, RewardTerms) {
        let healthy = |s: &Sim| self.is_healthy(s);
        self.progress
            .step_alive(&self.survival, healthy, sim, action, frame_skip, dt)
    }
}
