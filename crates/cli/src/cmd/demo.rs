//! `cilo demo`: the README's main job, a short CILO run on a built-in default.

use std::path::PathBuf;

use anyhow::Context;
use cilo::demo::{run_demo, DEMO_ENV, DEMO_ITERATIONS};
use serde_json::json;

/// Arguments of `cilo demo`.
#[derive(clap::Args)]
pub struct Args {
    /// Run directory (default: a new `cilo-demo/run-<time>` in the current directory).
    #[arg(long)]
    out: Option<PathBuf>,
    /// CILO iterations.
    #[arg(long, default_value_t = DEMO_ITERATIONS)]
    iterations: usize,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Quiet, one JSON object per iteration, and a last line with P and AER.
    #[arg(long)]
    json: bool,
}

/// Runs `cilo demo`.
pub fn run(args: Args) -> anyhow::Result<()> {
    super::init_threads(args.threads)?;
    let threads = args.threads.unwrap_or_else(rayon::current_num_threads);
    let dir = args.out.unwrap_or_else(|| {
        let secs = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs());
        PathBuf::from("cilo-demo").join(format!("run-{secs}"))
    });
    let json = args.json;
    if !json {
        eprintln!(
            "cilo demo: CILO on {DEMO_ENV}, {} iterations, run directory {}",
            args.iterations,
            dir.display()
        );
    }
    let report = super::progress::IterationReport::new(args.iterations, 0, "demo", json);
    let overrides = vec![
        format!("iterations={}", args.iterations),
        format!("seed={}", args.seed),
    ];
    let trainer = run_demo(
        &dir,
        &overrides,
        threads,
        |line| report.status(line),
        |row| report.iteration(row),
    )
    .with_context(|| format!("running the demo in {}", dir.display()))?;
    report.finish();
    let e = cilo::algo::evaluate(&dir, "best", trainer.cfg.eval_episodes, threads)?;
    if json {
        println!(
            "{}",
            json!({"P": e.p_mean, "P_std": e.p_std, "AER": e.aer_mean, "AER_std": e.aer_std,
                   "episodes": e.episodes, "checkpoint": "best", "iteration": e.iteration,
                   "expert_return": e.references.expert, "random_return": e.references.random,
                   "dir": dir.display().to_string()})
        );
    } else {
        println!(
            "best checkpoint (iteration {}), {} fresh episodes: P {:.3} +- {:.3}, AER {:.1} +- {:.1} (expert {:.1}, random {:.1})",
            e.iteration, e.episodes, e.p_mean, e.p_std, e.aer_mean, e.aer_std, e.references.expert, e.references.random
        );
        println!(
            "curves: {}   metrics: {}   TensorBoard: tensorboard --logdir {}",
            trainer.dir.join("curves.png").display(),
            trainer.dir.join("metrics.csv").display(),
            trainer.dir.display()
        );
    }
    Ok(())
}
