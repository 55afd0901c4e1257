//! An option beyond the paper (`self_imitation`): D judges pi's own noisy episodes, and pi also
//! learns the actions it took in those D finds most expert-like. The paper's D only chooses
//! which episodes teach M; under label searches through the simulator (`refine`) M's data hardly
//! reaches pi, so there D would otherwise change little that BCO does not have.

use rand::Rng;
use rand_distr::StandardNormal;

use super::cilo::rng_seed;
use super::rollout::{rollout, RolloutError};
use super::steps::{self, mean_std};
use super::trainer::{rng_for, Trainer};
use super::TrainError;

/// The stream of the noise on the actions; the episodes' start states take
/// `rng_seed(seed, it, RNG_SELF_IMITATION)`.
const RNG_SELF_IMITATION: u64 = 8;

/// The transitions of the kept episodes, and what they scored.
pub(super) struct OwnEpisodes {
    /// `(n, d)` states at which pi acted.
    pub states: Vec<f32>,
    /// `(n, |a|)` the actions it took there, noise included, clipped to the box.
    pub actions: Vec<f32>,
    /// Mean P of all the noisy episodes.
    pub p_all: f64,
    /// Mean P of those kept.
    pub p_kept: f64,
    /// The environment steps they took.
    pub env_steps: u64,
}

impl Trainer {
    /// Plays iteration `it`'s noisy episodes with pi as it is and keeps those D scores highest;
    /// `None` when the option is off, the method has no D, or at iteration 0 (D untrained).
    pub(super) fn own_episodes(&mut self, it: usize) -> Result<Option<OwnEpisodes>, TrainError> {
        let cfg = &self.cfg.self_imitation;
        if cfg.episodes == 0 || it == 0 || self.nets.d.is_none() {
            return Ok(None);
        }
        let (episodes, kept, seed, depth) =
            (cfg.episodes, cfg.kept(), self.cfg.seed, self.cfg.d.depth);
        let (low, high) = (&self.bounds.0, &self.bounds.1);
        let scale: Vec<f64> = low
            .iter()
            .zip(high)
            .map(|(l, h)| cfg.noise * (h - l) / 2.0)
            .collect();
        let mut rng = rng_for(seed, it, RNG_SELF_IMITATION);
        let (norm, nets) = (&self.norm, &mut self.nets);
        let played = rollout(
            &mut self.venv,
            episodes,
            rng_seed(seed, it, RNG_SELF_IMITATION),
            |obs, _rows| {
                let mut actions = nets
                    .act(&norm.apply_f64(obs), low, high)
                    .map_err(|e| RolloutError::Policy(e.to_string()))?;
                for (v, s) in actions.iter_mut().zip(scale.iter().cycle()) {
                    let z: f64 = rng.sample(StandardNormal);
                    *v += s * z;
                }
                Ok(actions)
            },
            Some(depth),
        )?;
        self.nets.release_acting_buffers();
        let d = self.nets.d.as_mut().expect("checked above");
        let scores = steps::discriminator_scores(d, &played)?;
        d.release_buffers();
        let ps = self
            .refs
            .p_of(&played.iter().map(|e| e.ret).collect::<Vec<_>>());
        let best = steps::highest(&scores, kept);
        let (obs_dim, act_dim) = (self.expert.obs_dim, self.expert.act_dim);
        let mut own = OwnEpisodes {
            states: Vec::new(),
            actions: Vec::new(),
            p_all: mean_std(&ps).0,
            p_kept: mean_std(&best.iter().map(|&i| ps[i]).collect::<Vec<_>>()).0,
            env_steps: played.iter().map(|e| e.len as u64).sum(),
        };
        for &i in &best {
            let e = &played[i];
            // An episode's states hold its last state too, where no action was taken.
            let acted = &e.states[..e.len * obs_dim];
            own.states.extend(acted.iter().map(|&x| x as f32));
            own.actions
                .extend(e.actions[..e.len * act_dim].iter().map(|&x| x as f32));
        }
        Ok(Some(own))
    }
}
