//! `cilo eval`: P and AER of a run's policy on fresh episodes.

use std::path::PathBuf;

use serde_json::json;

/// Arguments of `cilo eval`.
#[derive(clap::Args)]
pub struct Args {
    /// The run directory.
    dir: PathBuf,
    /// Episodes to roll out.
    #[arg(long, default_value_t = 50)]
    episodes: usize,
    /// Which checkpoint: `best` or `last`.
    #[arg(long, default_value = "best", value_parser = ["best", "last"])]
    checkpoint: String,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// How pi's weights are stored for the rollouts: `f32` as trained (the batched forward
    /// pass), or `f16` / `bf16` / `int8` in the low-latency single-state predictor, to see what
    /// deploying it that way does to P.
    #[arg(long, default_value = "f32",
          value_parser = clap::builder::PossibleValuesParser::new(
              cilo::nn::Precision::ALL.map(|p| p.name())))]
    precision: String,
    /// One JSON object instead of text.
    #[arg(long)]
    json: bool,
}

/// Runs `cilo eval`.
pub fn run(args: Args) -> anyhow::Result<()> {
    super::init_threads(args.threads)?;
    anyhow::ensure!(args.episodes >= 1, "--episodes must be at least 1");
    let threads = args.threads.unwrap_or_else(rayon::current_num_threads);
    let precision = match args.precision.as_str() {
        "f32" => None,
        name => Some(name.parse::<cilo::nn::Precision>()?),
    };
    let e = cilo::algo::evaluate_at(
        &args.dir,
        &args.checkpoint,
        args.episodes,
        threads,
        precision,
    )?;
    if args.json {
        println!("{}", json!(e));
    } else {
        println!(
            "{} checkpoint (after {} iterations), {} episodes, {} weights:",
            e.checkpoint, e.iteration, e.episodes, e.precision
        );
        println!(
            "  P   {:.4} +- {:.4}   AER {:.2} +- {:.2}",
            e.p_mean, e.p_std, e.aer_mean, e.aer_std
        );
        println!(
            "  top 10: P {:.4} +- {:.4}   AER {:.2}",
            e.p_top10_mean, e.p_top10_std, e.aer_top10_mean
        );
        println!(
            "  references: expert return {:.2}, random return {:.2}",
            e.references.expert, e.references.random
        );
    }
    Ok(())
}
