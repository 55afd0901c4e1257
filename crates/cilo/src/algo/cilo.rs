//! One CILO iteration: the six steps of SPEC.md, in order. The baselines and ablations are the
//! same loop with steps switched off (`Method`):
//!
//! | method        | M (1, 2) | exploration (3) | D (5) | I_s grows by (6) |
//! |---------------|----------|-----------------|-------|------------------|
//! | `cilo`        | yes      | yes             | yes   | D's verdict      |
//! | `cilo-greedy` | yes      | no              | yes   | D's verdict      |
//! | `cilo-no-d`   | yes      | yes             | no    | every episode    |
//! | `bco`         | yes      | no              | no    | every episode    |
//! | `bc`          | no: pi clones the expert's actions, nothing grows         |
//!
//! With `expert_replay` (an option beyond the paper), every method but `bc` also grows I_s with
//! M's labels replayed from the expert's states; with `recovery`, pi of every method but `bc`
//! also learns M's way back to the expert's path from states a few noisy steps off it; with
//! `refine`, M's labels are refined through the simulator before pi learns them; with
//! `self_imitation`, pi of a method with D also learns from its own noisy episodes that D finds
//! most expert-like.

use std::borrow::Cow;
use std::time::Instant;

use super::rollout::rollout;
use super::steps::{self, mean_std};
use super::trainer::{rng_for, Trainer};
use super::TrainError;
use crate::config::{Method, SigmaSource};
use crate::run::metrics_log::IterationMetrics;

/// Purposes of the per-iteration random streams.
const RNG_M: u64 = 1;
const RNG_PI: u64 = 2;
const RNG_D: u64 = 3;
const RNG_DROPOUT: u64 = 4;
const RNG_REPLAY: u64 = 5;
const RNG_RECOVERY: u64 = 7;
/// Policy network j >= 1's pass (`pi.members`) takes stream `RNG_PI_MEMBERS + j`.
const RNG_PI_MEMBERS: u64 = 64;
/// The fresh episodes that check a new best checkpoint (`selection_episodes`, in the trainer).
pub(super) const RNG_SELECTION: u64 = 6;
/// The noise on pi's actions in its own noisy episodes (`self_imitation`, in its module); their
/// start states take `rng_seed(seed, it, RNG_SELF_IMITATION)`. (`rng_seed` draws from stream
/// `purpose + 16`, so the purposes here stay below 16.)
pub(super) const RNG_SELF_IMITATION: u64 = 8;

impl Trainer {
    /// Runs iteration `self.progress.iteration` and returns its figures.
    pub fn iterate(&mut self) -> Result<IterationMetrics, TrainError> {
        let cfg = self.cfg.clone();
        let it = self.progress.iteration;
        let (seed, method) = (cfg.seed, cfg.method);
        let mut row = IterationMetrics {
            iteration: it,
            self_p_all: f64::NAN,
            self_p_kept: f64::NAN,
            ..Default::default()
        };
        if let Some(d) = self.nets.d.as_mut() {
            d.network_mut()
                .reseed_dropout(rng_seed(seed, it, RNG_DROPOUT));
        }

        // 1. Train M on I_pre.train + I_s.train; sigma is its per-dimension error on the
        //    validation data (I_pre.val + I_s.val), or on I_s.val alone once it holds any
        //    (`pi.sigma_from = "agent"`, an option beyond the paper).

        let clock = Instant::now();
        let mut sigma = None;
        if let Some(m) = self.nets.m.as_mut() {
            let mut rng = rng_for(seed, it, RNG_M);
            let train = [&self.pool.train, &self.agent.train];
            let max_steps = (cfg.m.max_steps > 0).then_some(cfg.m.max_steps);
            row.m_train_loss = steps::train_inverse_model(
                m,
                &train,
                &self.norm,
                cfg.m.batch,
                max_steps,
                &mut rng,
            )?;
            m.release_buffers();
            let val = [&self.pool.val, &self.agent.val];
            let (mut per_dim, mae) = steps::inverse_model_error(m, &val, &self.norm)?;
            row.m_val_error = mae;
            if cfg.pi.sigma_from == SigmaSource::Agent && !self.agent.val.is_empty() {
                per_dim = steps::inverse_model_error(m, &[&self.agent.val], &self.norm)?.0;
            }
            row.sigma = per_dim.iter().sum::<f64>() / per_dim.len() as f64;
            sigma = Some(per_dim);
        }
        row.secs_m = clock.elapsed().as_secs_f64();

        // 2. Label the expert's transitions with M (BC reads the expert's own actions instead).
        let clock = Instant::now();
        let mut refine_steps = 0;
        let labels = match self.nets.m.as_mut() {
            Some(m) => {
                let mut labels = steps::label_expert(m, &self.expert, &self.norm)?;
                m.release_buffers();
                // An option beyond the paper: the labels refined through the simulator.
                refine_steps += super::expert_starts::refine_labels(
                    &cfg.env,
                    &self.expert,
                    &mut labels,
                    cfg.refine.iterations,
                    cfg.refine.effort,
                    &self.norm.std,
                )?;
                // How far the labels pi learns from are from the expert's actions, and how far
                // from the expert's next states they lead: reported, never used.
                row.m_expert_error = steps::mean_abs_diff(&labels, &self.expert.actions);
                row.label_replay_error = super::expert_starts::replay_error(
                    &cfg.env,
                    &self.expert,
                    &labels,
                    &self.norm.std,
                )?
                .unwrap_or(f64::NAN);
                labels
            }
            None => {
                row.m_expert_error = f64::NAN;
                row.label_replay_error = f64::NAN;
                self.expert.actions.clone()
            }
        };

        // An option beyond the paper: pi also learns, at states M's noisy labels walk to off the
        // expert's path, the action M says leads back to the expert's next state.
        let mut recovery_steps = 0;
        let recovery = match self.nets.m.as_mut() {
            Some(m) if cfg.recovery.transitions > 0 => {
                let (pairs, steps_taken) = super::expert_starts::recovery_pairs(
                    &cfg.env,
                    &self.expert,
                    &labels,
                    &cfg.recovery,
                    &mut rng_for(seed, it, RNG_RECOVERY),
                )?;
                recovery_steps = steps_taken;
                let mut back = steps::label_expert(m, &pairs, &self.norm)?;
                m.release_buffers();
                refine_steps += super::expert_starts::refine_labels(
                    &cfg.env,
                    &pairs,
                    &mut back,
                    cfg.refine.iterations,
                    cfg.refine.effort,
                    &self.norm.std,
                )?;
                let mut states = self.expert.states.clone();
                states.extend_from_slice(&pairs.states);
                let mut targets = labels.clone();
                targets.extend_from_slice(&back);
                Some((states, targets))
            }
            _ => None,
        };

        // An option beyond the paper: pi also learns the actions it took in those of its own
        // noisy episodes that D, as the last iteration left it, finds most expert-like. Their
        // time counts as rollout time.
        let own_clock = Instant::now();
        let own = self.own_episodes(it)?;
        let own_secs = own_clock.elapsed().as_secs_f64();
        let mut pi_states = Cow::Borrowed(match &recovery {
            Some((states, _)) => &states[..],
            None => &self.expert.states[..],
        });
        let mut pi_labels = Cow::Borrowed(match &recovery {
            Some((_, targets)) => &targets[..],
            None => &labels[..],
        });
        let mut own_steps = 0;
        if let Some(own) = &own {
            pi_states.to_mut().extend_from_slice(&own.states);
            pi_labels.to_mut().extend_from_slice(&own.actions);
            (row.self_p_all, row.self_p_kept, row.self_kept) = (own.p_all, own.p_kept, own.kept);
            own_steps = own.env_steps;
        }

        // 3. Train pi on the labels, exploring with Normal(label, sigma) until the greedy tail.
        let greedy_from = ((1.0 - cfg.pi.greedy_fraction) * cfg.iterations as f64).ceil() as usize;
        let explores = matches!(method, Method::Cilo | Method::CiloNoD) && it < greedy_from;
        //    With several policy networks (`pi.members`, an option beyond the paper), each takes
        //    its own pass, with its own stream for the shuffle and the noise; the loss is their
        //    mean.
        let pi_lr = steps::policy_lr(&cfg.pi, it, cfg.iterations);
        let mut losses = Vec::new();
        for (j, pi) in self.nets.policies_mut().enumerate() {
            let mut rng = rng_for(seed, it, policy_stream(j));
            pi.optimizer_mut().set_lr(pi_lr);
            losses.push(steps::train_policy(
                pi,
                &pi_states,
                &pi_labels,
                sigma.as_deref().filter(|_| explores),
                (&self.bounds.0, &self.bounds.1),
                &self.norm,
                &cfg,
                &mut rng,
            )?);
            pi.release_buffers();
        }
        row.pi_loss = losses.iter().sum::<f64>() / losses.len() as f64;
        // An option beyond the paper: a running average of pi's weights acts in its place.
        if cfg.pi.average > 0.0 {
            let trained = self.nets.pi.network();
            match self.nets.pi_average.as_mut() {
                Some(avg) => avg.blend_towards(trained, cfg.pi.average)?,
                None => self.nets.pi_average = Some(trained.clone()),
            }
        }
        row.secs_pi = clock.elapsed().as_secs_f64() - own_secs;

        // 4. Roll the policy out deterministically for N episodes; their returns give AER and P.
        let clock = Instant::now();
        let uses_d = self.nets.d.is_some();
        let norm = &self.norm;
        let nets = &mut self.nets;
        let (low, high) = (&self.bounds.0, &self.bounds.1);
        let episodes = rollout(
            &mut self.venv,
            cfg.rollout_episodes,
            rng_seed(seed, it, 0),
            |obs, _rows| Ok(nets.act(&norm.apply_f64(obs), low, high)?),
            uses_d.then_some(cfg.d.depth),
        )?;
        let returns: Vec<f64> = episodes.iter().map(|e| e.ret).collect();
        let ps = self.refs.p_of(&returns);
        (row.aer_mean, row.aer_std) = mean_std(&returns);
        (row.p_mean, row.p_std) = mean_std(&ps);
        row.env_steps = self.progress.env_steps
            + recovery_steps
            + refine_steps
            + own_steps
            + episodes.iter().map(|e| e.len as u64).sum::<u64>();
        row.secs_rollout = clock.elapsed().as_secs_f64() + own_secs;
        self.nets.release_acting_buffers();

        // 5. Train D on the agent's signatures against the expert's; its verdicts pick (6).
        let clock = Instant::now();
        let verdict = match self.nets.d.as_mut() {
            Some(d) => {
                let mut rng = rng_for(seed, it, RNG_D);

                let report = steps::train_discriminator(
                    d,
                    &episodes,
                    &self.expert_signatures,
                    cfg.d.batch,
                    &mut rng,
                )?;
                row.d_accuracy = report.accuracy;
                row.fooled = report.expert_prob.iter().filter(|&&p| p > 0.5).count();
                d.release_buffers();
                Some(report.expert_prob)
            }
            None => None,
        };
        row.secs_d = clock.elapsed().as_secs_f64();

        // 6. Grow I_s with the admitted episodes' transitions (the actions pi really took).
        if method != Method::Bc {
            let admit = steps::admitted(&cfg, it, verdict.as_deref());
            for (episode, _) in episodes.iter().zip(&admit).filter(|(_, &a)| a) {
                steps::grow(
                    &mut self.agent.train,
                    &mut self.agent.val,
                    episode,
                    cfg.admission.train_fraction,
                );
                row.admitted += 1;
            }
        }
        // An option beyond the paper: M's labels replayed from the expert's states join I_s.
        if method != Method::Bc && cfg.expert_replay.transitions > 0 {
            let replayed = super::expert_starts::replay_labels(
                &cfg.env,
                &self.expert,
                &labels,
                cfg.expert_replay.transitions,
                cfg.expert_replay.noise,
                &mut rng_for(seed, it, RNG_REPLAY),
            )?;
            steps::grow_with(
                &mut self.agent.train,
                &mut self.agent.val,
                &replayed,
                cfg.admission.train_fraction,
            );
            row.env_steps += replayed.len() as u64;
        }
        steps::cap(
            &mut self.agent.train,
            &mut self.agent.val,
            cfg.admission.capacity,
            cfg.admission.train_fraction,
        );
        row.is_size = self.agent.train.len() + self.agent.val.len();
        Ok(row)
    }
}

/// The random stream of policy network `j`'s pass: the first has pi's as it always had, the
/// others one each of their own.
fn policy_stream(j: usize) -> u64 {
    if j == 0 {
        RNG_PI
    } else {
        RNG_PI_MEMBERS + j as u64
    }
}

/// A seed for iteration `it`'s stream `purpose` (env resets, dropout masks).
pub(super) fn rng_seed(seed: u64, it: usize, purpose: u64) -> u64 {
    use rand::RngCore;
    rng_for(seed, it, purpose + 16).next_u64()
}
