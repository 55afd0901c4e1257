//! `cilo demo`: CILO end to end on a built-in default, with nothing but the repository.
//!
//! InvertedPendulum-v5; the expert is an LQR controller linearised from MuJoCo itself
//! ([`crate::lqr`]) with Gaussian action noise (std [`EXPERT_NOISE`]), 10 episodes of 1000 steps; the random pool is 50,000 uniform-random steps;
//! then a short CILO run of the `paper` preset.

use std::path::Path;

use crate::algo::{TrainError, Trainer};
use crate::config::Config;
use crate::data::{collect, collect_random, Budget, Dataset};
use crate::lqr::lqr_controller;
use crate::policy::{BoxBounds, NoisyPolicy};
use crate::run::metrics_log::IterationMetrics;

/// The demo's environment.
pub const DEMO_ENV: &str = "InvertedPendulum-v5";
/// Standard deviation of the noise on the LQR expert's actions (range +-3). The noiseless
/// controller holds the pole so still (state std 0.0004-0.003) that its demonstrations teach a
/// policy almost nothing about correcting a deviation; with this noise the states spread like
/// the reference linear expert's (std 0.02-0.26) and every episode still scores 1000.
pub const EXPERT_NOISE: f64 = 0.3;
/// The demo's default number of iterations.
pub const DEMO_ITERATIONS: usize = 5;

/// The demo's expert: 10 episodes of the LQR controller, seeded.
pub fn demo_expert(seed: u64) -> Result<Dataset, TrainError> {
    let mut env = envs::make(DEMO_ENV)?;
    let ctrl = lqr_controller(env.as_mut(), &[0.0, 0.0], &[1.0, 10.0, 0.1, 0.1], &[0.1])
        .map_err(|e| TrainError::Corrupt(format!("building the LQR expert: {e}")))?;
    let budget = Budget {
        episodes: Some(10),
        steps: None,
    };
    let bounds = BoxBounds {
        low: ctrl.low.clone(),
        high: ctrl.high.clone(),
    };
    let expert = NoisyPolicy::new(ctrl, EXPERT_NOISE, bounds);
    let mut ds = collect(DEMO_ENV, &expert, budget, seed, &|_| {})
        .map_err(|e| TrainError::Corrupt(format!("collecting the LQR expert: {e}")))?;
    ds.source = "<noisy LQR expert of InvertedPendulum-v5>".into();
    Ok(ds)
}

/// Runs the demo in `dir` with `overrides` (e.g. `iterations=5`) and returns the trainer after
/// its last iteration. `status` gets lines of text; `on_iteration` each iteration's figures.
pub fn run_demo(
    dir: &Path,
    overrides: &[String],
    threads: usize,
    mut status: impl FnMut(&str),
    on_iteration: impl FnMut(&IterationMetrics),
) -> Result<Trainer, TrainError> {
    let mut all = vec![format!("iterations={DEMO_ITERATIONS}")];
    all.extend_from_slice(overrides);
    let cfg = Config::resolve("paper", DEMO_ENV, None, &all)?;
    status("making the expert: an LQR controller linearised from MuJoCo, with action noise, 10 episodes");
    let expert = demo_expert(cfg.seed)?;
    if let Some((mean, _)) = expert.return_stats() {
        status(&format!("expert return {mean:.1}"));
    }
    status(&format!(
        "collecting the random pool: {} uniform-random steps",
        cfg.random_pool.steps
    ));
    let random = collect_random(&cfg.env, cfg.random_pool.steps, cfg.seed)?;
    if let Some((mean, _)) = random.return_stats() {
        status(&format!("random return {mean:.1}"));
    }
    let mut trainer = Trainer::create(cfg, dir, &expert, &random, threads)?;
    trainer.run(on_iteration)?;
    Ok(trainer)
}
