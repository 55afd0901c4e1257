//! `Ant-v5` (Gymnasium 1.4 `AntEnv`, model `ant.xml`, frame skip 5).

use rand_chacha::ChaCha8Rng;

use crate::env::RewardTerms;
use crate::gym_env::{add_normal, add_uniform, clip, control_cost, write_pos_vel, Task};
use crate::params::{def, ParamDef, Params, Value};
use crate::sim::Sim;

/// The keyword options and their Gymnasium defaults.
pub(crate) const DEFS: &[ParamDef] = &[
    def("forward_reward_weight", Value::F64(1.0)),
    def("ctrl_cost_weight", Value::F64(0.5)),
    def("contact_cost_weight", Value::F64(5e-4)),
    def("healthy_reward", Value::F64(1.0)),
    def("terminate_when_unhealthy", Value::Bool(true)),
    def("healthy_z_range", Value::Range(0.2, 1.0)),
    def("contact_force_range", Value::Range(-1.0, 1.0)),
    def("reset_noise_scale", Value::F64(0.1)),
    def(
        "exclude_current_positions_from_observation",
        Value::Bool(true),
    ),
    def("include_cfrc_ext_in_observation", Value::Bool(true)),
];

/// The body whose frame position gives the forward velocity (Gymnasium's `main_body=1`).
const MAIN_BODY: usize = 1;

/// The Ant task.
pub(crate) struct Ant {
    forward_reward_weight: f64,
    ctrl_cost_weight: f64,
    contact_cost_weight: f64,
    healthy_reward: f64,
    terminate_when_unhealthy: bool,
    healthy_z_range: (f64, f64),
    contact_force_range: (f64, f64),
    reset_noise_scale: f64,
    exclude_xy: bool,
    include_cfrc_ext: bool,
}

impl Ant {
    /// The task with the given options.
    pub fn new(p: &Params) -> Self {
        Self {
            forward_reward_weight: p.f64("forward_reward_weight"),
            ctrl_cost_weight: p.f64("ctrl_cost_weight"),
            contact_cost_weight: p.f64("contact_cost_weight"),
            healthy_reward: p.f64("healthy_reward"),
            terminate_when_unhealthy: p.bool("terminate_when_unhealthy"),
            healthy_z_range: p.range("healthy_z_range"),
            contact_force_range: p.range("contact_force_range"),
            reset_noise_scale: p.f64("reset_noise_scale"),
            exclude_xy: p.bool("exclude_current_positions_from_observation"),
            include_cfrc_ext: p.bool("include_cfrc_ext_in_observation"),
        }
    }

    fn clipped_force(&self, f: f64) -> f64 {
        clip(f, self.contact_force_range.0, self.contact_force_range.1)
    }

    /// The whole state finite and `qpos[2]` (torso height) within the range, bounds included.
    fn is_healthy(&self, sim: &Sim) -> bool {
        let (qpos, qvel) = (sim.qpos(), sim.qvel());
        let (lo, hi) = self.healthy_z_range;
        qpos.iter().chain(qvel).all(|x| x.is_finite()) && lo <= qpos[2] && qpos[2] <= hi
    }
}

impl Task for Ant {
    fn obs_dim(&self, sim: &Sim) -> usize {
        let cfrc = if self.include_cfrc_ext {
            6 * (sim.nbody - 1)
        } else {
            0
        };
        sim.nq + sim.nv - 2 * usize::from(self.exclude_xy) + cfrc
    }

    fn write_obs(&self, sim: &Sim, out: &mut [f64]) {
        let n = write_pos_vel(sim, 2 * usize::from(self.exclude_xy), None, out);
        if self.include_cfrc_ext {
            let forces = sim.cfrc_ext()[1..].iter().flatten();
            for (o, f) in out[n..].iter_mut().zip(forces) {
                *o = self.clipped_force(*f);
            }
        }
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
        let x_before = sim.xpos(MAIN_BODY)[0];
        sim.step(action, frame_skip, true);
        let x_velocity = (sim.xpos(MAIN_BODY)[0] - x_before) / dt;
        let healthy = self.is_healthy(sim);
        let forward = x_velocity * self.forward_reward_weight;
        let survive = if healthy { self.healthy_reward } else { 0.0 };
        let ctrl = control_cost(self.ctrl_cost_weight, action);
        let contact = self.contact_cost_weight
            * sim
                .cfrc_ext()
                .iter()
                .flatten()
                .map(|f| {
                    let c = self.clipped_force(*f);
                    c * c
                })
                .sum::<f64>();
        let reward = (forward + survive) - (ctrl + contact);
        let mut terms = RewardTerms::default();
        terms.push("reward_forward", forward);
        terms.push("reward_ctrl", -ctrl);
        terms.push("reward_contact", -contact);
        terms.push("reward_survive", survive);
        (reward, !healthy && self.terminate_when_unhealthy, terms)
    }
}
