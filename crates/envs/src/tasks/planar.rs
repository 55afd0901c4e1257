//! The reward that the planar runners share (Hopper, Walker2d, HalfCheetah, Swimmer): the
//! velocity of `qpos[0]` over the step times a weight, less the control cost, plus an alive bonus
//! on the tasks that have one. The arithmetic is Gymnasium 1.4's, in its order.

use crate::env::RewardTerms;
use crate::gym_env::control_cost;
use crate::params::Params;
use crate::sim::Sim;

/// The forward and control weights, from the task's options.
pub(crate) struct Progress {
    forward_reward_weight: f64,
    ctrl_cost_weight: f64,
}

/// The alive bonus, and whether an unhealthy state ends the episode, from the task's options.
pub(crate) struct Survival {
    healthy_reward: f64,
    terminate_when_unhealthy: bool,
}

impl Survival {
    /// `healthy_reward` and `terminate_when_unhealthy` of the task's options.
    pub fn new(p: &Params) -> Self {
        Self {
            healthy_reward: p.f64("healthy_reward"),
            terminate_when_unhealthy: p.bool("terminate_when_unhealthy"),
        }
    }
}

impl Progress {
    /// `forward_reward_weight` and `ctrl_cost_weight` of the task's options.
    pub fn new(p: &Params) -> Self {
        Self {
            forward_reward_weight: p.f64("forward_reward_weight"),
            ctrl_cost_weight: p.f64("ctrl_cost_weight"),
        }
    }

    /// Steps `sim` by `frame_skip` substeps; the reward (forward less control), never terminal.
    pub fn step(
        &self,
        sim: &mut Sim,
        action: &[f64],
        frame_skip: usize,
        dt: f64,
    ) -> (f64, bool, RewardTerms) {
        let (forward, ctrl) = self.advance(sim, action, frame_skip, dt);
        let mut terms = RewardTerms::default();
        terms.push("reward_forward", forward);
        terms.push("reward_ctrl", -ctrl);
        (forward - ctrl, false, terms)
    }

    /// Steps `sim` as [`Progress::step`] does, adding `survival`'s bonus when `is_healthy` holds
    /// after the step; an unhealthy state is terminal if `survival` says so.
    pub fn step_alive(
        &self,
        survival: &Survival,
        is_healthy: impl Fn(&Sim) -> bool,
        sim: &mut Sim,
        action: &[f64],
        frame_skip: usize,
        dt: f64,
    ) -> (f64, bool, RewardTerms) {
        let (forward, ctrl) = self.advance(sim, action, frame_skip, dt);
        let healthy = is_healthy(sim);
        let survive = if healthy {
            survival.healthy_reward
        } else {
            0.0
        };
        let reward = (forward + survive) - ctrl;
        let mut terms = RewardTerms::default();
        terms.push("reward_forward", forward);
        terms.push("reward_ctrl", -ctrl);
        terms.push("reward_survive", survive);
        (reward, !healthy && survival.terminate_when_unhealthy, terms)
    }

    /// Steps `sim`; the forward reward from `qpos[0]`'s velocity, and the control cost.
    fn advance(&self, sim: &mut Sim, action: &[f64], frame_skip: usize, dt: f64) -> (f64, f64) {
        let x_before = sim.qpos()[0];
        sim.step(action, frame_skip, false);
        let x_velocity = (sim.qpos()[0] - x_before) / dt;
        let forward = self.forward_reward_weight * x_velocity;
        (forward, control_cost(self.ctrl_cost_weight, action))
    }
}
