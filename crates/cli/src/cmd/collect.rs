//! `cilo collect`: run a policy (random, an SB3 zoo agent, or a linear controller) in an
//! environment and save the trajectories as an .npz dataset.

use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};

use anyhow::Context;
use cilo::data::{collect, mean_std, Budget, Layout, Precision};
use cilo::policy::{load_policy, BoxBounds};

/// Arguments of `cilo collect`.
#[derive(clap::Args)]
pub struct Args {
    /// Environment spec, e.g. `Hopper-v5` (options as `Ant-v5:option=value`).
    #[arg(long)]
    env: String,
    /// `random`, an SB3 RL-Zoo agent `.zip` (vecnormalize.pkl and config.yml are taken from
    /// the zoo's folder beside it), or a linear controller `W.npy` of shape (obs_dim + 1, act_dim).
    #[arg(long)]
    policy: String,
    /// Number of complete episodes to collect.
    #[arg(long)]
    episodes: Option<usize>,
    /// Number of transitions to collect (the episode crossing it is cut); with --episodes,
    /// whichever is reached first.
    #[arg(long)]
    steps: Option<usize>,
    /// Seed: episode k resets with seed + k; the policy's RNG uses stream k.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Feed zoo agents that expect longer observations the env's observation zero-padded
    /// (needed for the zoo's Ant agents: 27 -> 111).
    #[arg(long)]
    zero_pad: bool,
    /// Write the paper's layout (`starts`, `expert`/`random`, `std`) instead of the experts
    /// layout (`episode_starts`); the rewards, terminals and returns are stored in either.
    #[arg(long)]
    paper_layout: bool,
    /// Store states, next states, actions and rewards as float32 (default float64).
    #[arg(long)]
    f32: bool,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
    /// Output .npz.
    #[arg(short, long)]
    output: PathBuf,
}

/// Runs `cilo collect`.
pub fn run(args: Args) -> anyhow::Result<()> {
    super::init_threads(args.threads)?;
    anyhow::ensure!(
        args.episodes.is_some() || args.steps.is_some(),
        "give --episodes N or --steps S (or both)"
    );
    let env = envs::make(&args.env).with_context(|| format!("making {}", args.env))?;
    let space = env.action_space();
    let bounds = BoxBounds {
        low: space.low.clone(),
        high: space.high.clone(),
    };
    let obs_dim = env.obs_dim();
    let per_episode = env.max_episode_steps();
    drop(env);
    let policy = load_policy(&args.policy, obs_dim, bounds, args.zero_pad)
        .with_context(|| format!("loading policy {}", args.policy))?;
    let total = match (args.episodes, args.steps) {
        (Some(e), Some(s)) => s.min(e.saturating_mul(per_episode)),
        (Some(e), None) => e.saturating_mul(per_episode),
        (None, Some(s)) => s,
        (None, None) => 0,
    };
    let bar = if args.json {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(total as u64)
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{msg} [{bar:40}] {pos}/{len} steps ({per_sec}, eta {eta})",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    bar.set_message(format!("{} {}", args.env, args.policy));
    let steps_done = AtomicUsize::new(0);
    let start = std::time::Instant::now();
    let mut data = collect(
        &args.env,
        policy.as_ref(),
        Budget {
            episodes: args.episodes,
            steps: args.steps,
        },
        args.seed,
        &|n| {
            let s = steps_done.fetch_add(n, Ordering::Relaxed) + n;
            bar.set_position(s.min(total) as u64);
        },
    )?;
    bar.finish_and_clear();
    let seconds = start.elapsed().as_secs_f64();
    if args.f32 {
        data.precision = Precision::F32;
    }
    let layout = if args.paper_layout {
        Layout::Paper
    } else {
        Layout::Experts
    };
    if args.paper_layout && args.policy == "random" {
        if let Some((mean, std)) = data.returns().and_then(mean_std) {
            data.summary = Some(cilo::data::ReturnSummary {
                kind: cilo::data::SummaryKind::Random,
                mean,
                std,
            });
        }
    }
    data.write(&args.output, layout)
        .with_context(|| format!("writing {}", args.output.display()))?;
    let returns = data.returns().unwrap_or(&[]).to_vec();
    let (mean, std) = mean_std(&returns).unwrap_or((f64::NAN, f64::NAN));
    if args.json {
        let line = serde_json::json!({
            "command": "collect",
            "env": args.env,
            "policy": args.policy,
            "seed": args.seed,
            "transitions": data.len(),
            "episodes": returns.len(),
            "return_mean": if returns.is_empty() { None } else { Some(mean) },
            "return_std": if returns.is_empty() { None } else { Some(std) },
            "returns": returns,
            "seconds": seconds,
            "output": args.output.display().to_string(),
        });
        println!("{line}");
    } else {
        println!(
            "{}: {} transitions, {} complete episodes, return {:.2} +- {:.2} ({:.1} s) -> {}",
            args.env,
            data.len(),
            returns.len(),
            mean,
            std,
            seconds,
            args.output.display()
        );
    }
    Ok(())
}
