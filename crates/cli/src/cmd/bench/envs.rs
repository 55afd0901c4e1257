//! `cilo bench envs`: environment steps per second with random actions, one env on one thread
//! and the vectorised env on several threads, for every task; and the two ceilings they are
//! measured against: the rate libmujoco's own calls allow one env, and independent envs on as
//! many threads as the vectorised env has.

/// Arguments of `cilo bench envs`.
#[derive(clap::Args)]
pub struct Args {
    /// Print one JSON object per line instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Threads of the vectorised env.
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// Env steps timed per measurement (summed over the copies for the vectorised env).
    #[arg(long, default_value_t = 20_000)]
    pub steps: usize,
    /// Copies in the vectorised env.
    #[arg(long, default_value_t = 16)]
    pub copies: usize,
    /// Only these env ids, comma-separated (default: every registered env).
    #[arg(long, value_delimiter = ',')]
    pub envs: Vec<String>,
}

/// Runs `cilo bench envs`.
pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(args.threads >= 1, "--threads must be at least 1");
    anyhow::ensure!(args.copies >= 1, "--copies must be at least 1");
    anyhow::ensure!(args.steps >= 1, "--steps must be at least 1");
    let ids: Vec<String> = if args.envs.is_empty() {
        envs::ids().into_iter().map(String::from).collect()
    } else {
        args.envs.clone()
    };
    if !args.json {
        println!(
            "{:<22} {:>14} {:>14} {:>22} {:>8} {:>18}",
            "env",
            "single steps/s",
            "mujoco only",
            format!("vec {}x{}thr steps/s", args.copies, args.threads),
            "speedup",
            format!("{} independent", args.threads),
        );
    }
    for id in &ids {
        let one = envs::bench::single_env_rate(id, args.steps)?;
        // The share of libmujoco's calls, from a second (timed) run, applied to the first.
        let (profiled, mujoco_profiled) = envs::bench::mujoco_only_rate(id, args.steps)?;
        let mujoco = one * mujoco_profiled / profiled;
        let vec = envs::bench::vec_env_rate(id, args.copies, args.threads, args.steps)?;
        let free = envs::bench::independent_rate(id, args.threads, args.steps)?;
        if args.json {
            let line = serde_json::json!({
                "env": id, "single_steps_per_s": one, "vec_steps_per_s": vec,
                "vec_threads": args.threads, "vec_copies": args.copies,
                "steps": args.steps, "vec_speedup": vec / one,
                "mujoco_only_steps_per_s": mujoco, "independent_steps_per_s": free,
            });
            println!("{line}");
        } else {
            println!(
                "{id:<22} {one:>14.0} {mujoco:>14.0} {vec:>22.0} {:>7.2}x {free:>18.0}",
                vec / one
            );
        }
    }
    Ok(())
}
