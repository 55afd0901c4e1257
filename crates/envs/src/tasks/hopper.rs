//! `Hopper-v5` (Gymnasium 1.4 `HopperEnv`, model `hopper.xml`, frame skip 4).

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
    def("healthy_state_range", Value::Range(-100.0, 100.0)),
    def("healthy_z_range", Value::Range(0.7, f64::INFINITY)),
    def("healthy_angle_range", Value::Range(-0.2, 0.2)),
    def("reset_noise_scale", Value::F64(5e-3)),
    def(
        "exclude_current_positions_from_observation",
        Value::Bool(true),
    ),
];

/// The Hopper task.
pub(crate) struct Hopper {
    /// The forward reward and the control cost.
    progress: Progress,
    /// The alive bonus and termination.
    survival: Survival,
    healthy_state_range: (f64, f64),
    healthy_z_range: (f64, f64),
    healthy_angle_range: (f64, f64),
    reset_noise_scale: f64,
    exclude_x: bool,
}

impl Hopper {
    /// The task with the given options.
    pub fn new(p: &Params) -> Self {
        Self {
            progress: Progress::new(p),
            survival: Survival::new(p),
            healthy_state_range: p.range("healthy_state_range"),
            healthy_z_range: p.range("healthy_z_range"),
            healthy_angle_range: p.range("healthy_angle_range"),
            reset_noise_scale: p.f64("reset_noise_scale"),
            exclude_x: p.bool("exclude_current_positions_from_observation"),
        }
    }

    /// All of `(qpos, qvel)[2:]` strictly inside the state range, z and angle strictly inside
    /// theirs (NaN is unhealthy).
    fn is_healthy(&self, sim: &Sim) -> bool {
        let (qpos, qvel) = (sim.qpos(), sim.qvel());
        let inside = |x: f64, (lo, hi): (f64, f64)| lo < x && x < hi;
        let state_ok = qpos[2..]
            .iter()
            .chain(qvel)
            .all(|&x| inside(x, self.healthy_state_range));
        state_ok
            && inside(qpos[1], self.healthy_z_range)
            && inside(qpos[2], self.healthy_angle_range)
    }
}

impl Task for Hopper {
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
