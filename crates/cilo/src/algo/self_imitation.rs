//! An option beyond the paper (`self_imitation`): D judges pi's own noisy episodes, and pi also
//! learns the actions it took in those D finds most expert-like. The paper's D only chooses
//! which episodes teach M; under label searches through the simulator (`refine`) M's data hardly
//! reaches pi, so there D would otherwise change little that BCO does not have.

use rand::Rng;
use rand_distr::StandardNormal;

use super::cilo::{rng_seed, RNG_SELF_IMITATION};
use super::rollout::{rollout, Episode};
use super::steps::{self, mean_std};
use super::trainer::{rng_for, Trainer};
use super::TrainError;

/// The transitions of the kept episodes, and what they scored.
pub(super) struct OwnEpisodes {
    /// `(n, d)` states at which pi acted.
    pub states: Vec<f32>,
    /// `(n, |a|)` the actions it took there, noise included, clipped to the box.
    pub actions: Vec<f32>,
    /// Mean P of all the noisy episodes.
    pub p_all: f64,
    /// Mean P of those kept (NaN if none was).
    pub p_kept: f64,
    /// How many were kept.
    pub kept: usize,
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
        let (episodes, kept, paired, seed, depth) = (
            cfg.episodes,
            cfg.kept(),
            cfg.paired,
            self.cfg.seed,
            self.cfg.d.depth,
        );
        let (low, high) = (&self.bounds.0, &self.bounds.1);
        let scale: Vec<f64> = low
            .iter()
            .zip(high)
            .map(|(l, h)| cfg.noise * (h - l) / 2.0)
            .collect();
        let mut rng = rng_for(seed, it, RNG_SELF_IMITATION);
        let starts = rng_seed(seed, it, RNG_SELF_IMITATION);
        let (norm, nets) = (&self.norm, &mut self.nets);
        // With `paired`, pi's own noise-free episodes from the same start states (the same
        // reset seed gives episode k the same start) are each noisy episode's bar.
        let own = if paired {
            Some(rollout(
                &mut self.venv,
                episodes,
                starts,
                |obs, _rows| Ok(nets.act(&norm.apply_f64(obs), low, high)?),
                Some(depth),
            )?)
        } else {
            None
        };
        let played = rollout(
            &mut self.venv,
            episodes,
            starts,
            |obs, _rows| {
                let mut actions = nets.act(&norm.apply_f64(obs), low, high)?;
                for (v, s) in actions.iter_mut().zip(scale.iter().cycle()) {
                    let z: f64 = rng.sample(StandardNormal);
                    *v += s * z;
                }
                Ok(actions)
            },
            Some(depth),
        )?;
        self.nets.release_acting_buffers();
        let Some(d) = self.nets.d.as_mut() else {
            return Ok(None);
        };
        let scores = steps::discriminator_scores(d, &played)?;
        let bars = match &own {
            Some(own) => Some(steps::discriminator_scores(d, own)?),
            None => None,
        };
        d.release_buffers();
        let ps = self
            .refs
            .p_of(&played.iter().map(|e| e.ret).collect::<Vec<_>>());
        let chosen = chosen(&scores, kept, bars.as_deref());
        let (states, actions) =
            transitions_of(&played, &chosen, self.expert.obs_dim, self.expert.act_dim);
        Ok(Some(OwnEpisodes {
            states,
            actions,
            p_all: mean_std(&ps).0,
            p_kept: if chosen.is_empty() {
                f64::NAN
            } else {
                mean_std(&chosen.iter().map(|&i| ps[i]).collect::<Vec<_>>()).0
            },
            kept: chosen.len(),
            env_steps: played
                .iter()
                .chain(own.iter().flatten())
                .map(|e| e.len as u64)
                .sum(),
        }))
    }
}

/// The `kept` episodes D scores highest, highest first. An episode D gave no finite score is
/// never kept, nor, with `bars`, one whose score is not above its own bar (its start state's
/// noise-free episode's score), so there may be fewer.
fn chosen(scores: &[f64], kept: usize, bars: Option<&[f64]>) -> Vec<usize> {
    let eligible: Vec<f64> = match bars {
        Some(bars) => scores
            .iter()
            .zip(bars)
            .map(|(&s, &b)| if s > b { s } else { f64::NAN })
            .collect(),
        None => scores.to_vec(),
    };
    let mut best = steps::highest(&eligible, kept);
    best.retain(|&i| eligible[i].is_finite());
    best
}

/// The states of episodes `chosen` at which an action was taken (an episode's states hold its
/// last state too, where none was), as f32 rows, and those actions.
fn transitions_of(
    played: &[Episode],
    chosen: &[usize],
    obs_dim: usize,
    act_dim: usize,
) -> (Vec<f32>, Vec<f32>) {
    let (mut states, mut actions) = (Vec::new(), Vec::new());
    for &i in chosen {
        let e = &played[i];
        states.extend(e.states[..e.len * obs_dim].iter().map(|&x| x as f32));
        actions.extend(e.actions[..e.len * act_dim].iter().map(|&x| x as f32));
    }
    (states, actions)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An episode of `len` steps whose state row t is `[t, t]` plus `base` and whose action at
    /// t is `base + t + 0.5`.
    fn episode(base: f64, len: usize) -> Episode {
        Episode {
            states: (0..=len).flat_map(|t| [base + t as f64; 2]).collect(),
            actions: (0..len).map(|t| base + t as f64 + 0.5).collect(),
            ret: 0.0,
            rewards: vec![0.0; len],
            terms: Vec::new(),
            len,
            terminated: false,
            signature: Vec::new(),
        }
    }

    #[test]
    fn the_kept_episodes_are_d_s_highest_each_state_with_its_own_action() {
        let played = [episode(0.0, 3), episode(100.0, 2), episode(200.0, 4)];
        let scores = [0.2, 0.9, 0.5];
        let best = chosen(&scores, 2, None);
        assert_eq!(best, vec![1, 2]);
        let (states, actions) = transitions_of(&played, &best, 2, 1);
        // Episode 1's two steps, then episode 2's four; not their last states.
        assert_eq!(
            states,
            [100., 100., 101., 101., 200., 200., 201., 201., 202., 202., 203., 203.]
        );
        assert_eq!(actions, [100.5, 101.5, 200.5, 201.5, 202.5, 203.5]);
        // Each action is the one taken at the state beside it.
        for (s, a) in states.chunks(2).zip(&actions) {
            assert_eq!(s[0] + 0.5, *a);
        }
    }

    #[test]
    fn without_noise_each_kept_action_is_pi_s_own_at_its_state() {
        use crate::config::Config;
        use crate::demo::{demo_expert, DEMO_ENV};
        let o: Vec<String> = [
            "iterations=3",
            "random_pool.steps=3000",
            "random_pool.train=2000",
            "rollout_episodes=4",
            "m.hidden=32",
            "pi.hidden=32",
            "pi.repeat=1",
            "d.depth=3",
            "self_imitation.episodes=5",
            "self_imitation.keep=0.4",
            "self_imitation.noise=0",
        ]
        .map(String::from)
        .into();
        let cfg = Config::resolve("paper", DEMO_ENV, None, &o).unwrap();
        let (expert, random) = (
            demo_expert(0).unwrap(),
            crate::data::collect_random(DEMO_ENV, 3000, 0).unwrap(),
        );
        let tmp = tempfile::tempdir().unwrap();
        let mut t = Trainer::create(cfg, &tmp.path().join("run"), &expert, &random, 1).unwrap();
        assert!(
            t.own_episodes(0).unwrap().is_none(),
            "D is untrained at iteration 0"
        );
        t.run_for(1, |_| {}).unwrap();
        let own = t.own_episodes(1).unwrap().expect("on from iteration 1");
        let (d, a) = (t.expert.obs_dim, t.expert.act_dim);
        assert_eq!(own.states.len() / d, own.actions.len() / a);
        assert!(!own.actions.is_empty());
        assert!(own.env_steps as usize >= own.actions.len() / a);
        let (low, high) = t.bounds.clone();
        let again = t.nets.act(&t.norm.apply(&own.states), &low, &high).unwrap();
        for (k, (&taken, &pi)) in own.actions.iter().zip(&again).enumerate() {
            let pi = pi.clamp(low[k % a], high[k % a]) as f32;
            assert!(
                (taken - pi).abs() < 1e-4,
                "row {}: took {taken}, pi says {pi}",
                k / a
            );
        }
    }

    #[test]
    fn an_episode_d_could_not_score_is_never_kept() {
        assert_eq!(chosen(&[f64::NAN, 0.1, f64::NAN], 3, None), vec![1]);
        assert!(chosen(&[f64::NAN], 1, None).is_empty());
    }

    #[test]
    fn paired_a_noisy_episode_is_kept_only_above_its_own_start_s_noise_free_one() {
        let scores = [0.9, 0.5, 0.3, 0.6, 0.8];
        let bars = [0.95, 0.4, 0.2, 0.6, f64::NAN];
        // 0 is below its bar, 3 only level with it, 4's bar could not be scored.
        assert_eq!(chosen(&scores, 5, Some(&bars)), vec![1, 2]);
        assert_eq!(
            chosen(&scores, 1, Some(&bars)),
            vec![1],
            "still at most `kept`"
        );
        assert!(chosen(&scores, 5, Some(&[1.0; 5])).is_empty());
        assert_eq!(chosen(&scores, 2, None), vec![0, 4]);
    }
}
