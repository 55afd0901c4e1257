//! `cilo bench iteration`: one full CILO iteration of a preset, timed by phase.

use std::path::PathBuf;

use anyhow::Context;
use cilo::algo::Trainer;
use cilo::config::Config;
use cilo::data::Dataset;
use serde_json::json;

/// Arguments of `cilo bench iteration`.
#[derive(clap::Args)]
pub struct Args {
    /// Task (preset table), e.g. `Hopper-v5`.
    #[arg(long, default_value = "Hopper-v5")]
    env: String,
    /// Preset.
    #[arg(long, default_value = "paper")]
    preset: String,
    /// Expert data (.npz).
    #[arg(long)]
    expert: PathBuf,
    /// Random pool (.npz); collected when left out (not timed).
    #[arg(long)]
    random: Option<PathBuf>,
    /// Iterations to time (each reported; the first includes no warm-up).
    #[arg(long, default_value_t = 2)]
    iterations: usize,
    /// `key=value` overrides (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// One JSON object per iteration.
    #[arg(long)]
    json: bool,
}

/// Runs `cilo bench iteration`.
pub fn run(args: Args) -> anyhow::Result<()> {
    crate::cmd::init_threads(args.threads)?;
    let threads = args.threads.unwrap_or_else(rayon::current_num_threads);
    let mut overrides = args.set.clone();
    overrides.push(format!("iterations={}", args.iterations.max(1)));
    let cfg = Config::resolve(&args.preset, &args.env, None, &overrides)?;
    let expert = Dataset::read(&args.expert)?;
    let random = crate::cmd::train::random_pool(&cfg, args.random.as_deref(), args.json)?;
    let tmp = std::env::temp_dir().join(format!("cilo-bench-iteration-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    let mut trainer = Trainer::create(cfg, &tmp, &expert, &random, threads)
        .context("setting up the benchmark run")?;
    // The trainer holds its own (f32) copies; the run's memory should not include these.
    let mut steps_before = random.len() as u64;
    drop((expert, random));
    let mut rows = Vec::new();
    let result = trainer.run(|row| rows.push(row.clone()));
    let _ = std::fs::remove_dir_all(&tmp);
    result?;
    let peak_mb = cilo::run::memory::peak_rss_mb().unwrap_or(f64::NAN);
    for r in &rows {
        let rollout_steps = r.env_steps - steps_before;
        steps_before = r.env_steps;
        if args.json {
            println!(
                "{}",
                json!({"env": args.env, "preset": args.preset, "iteration": r.iteration, "threads": threads,
                       "secs_m": r.secs_m, "secs_pi": r.secs_pi, "secs_rollout": r.secs_rollout,
                       "secs_d": r.secs_d, "secs_total": r.secs_total, "is_size": r.is_size,
                       "rollout_steps": rollout_steps,
                       "peak_mb": peak_mb})
            );
        } else {
            println!(
                "{} {} iteration {}: total {:.2} s = M {:.2} + label & pi {:.2} + rollouts {:.2} ({rollout_steps} steps) + D {:.2} (+ {:.2} checkpoint/log); |I_s| {}",
                args.env,
                args.preset,
                r.iteration,
                r.secs_total,
                r.secs_m,
                r.secs_pi,
                r.secs_rollout,
                r.secs_d,
                r.secs_total - r.secs_m - r.secs_pi - r.secs_rollout - r.secs_d,
                r.is_size
            );
        }
    }
    if !args.json {
        println!("peak resident memory: {peak_mb:.0} MB");
    }
    Ok(())
}
