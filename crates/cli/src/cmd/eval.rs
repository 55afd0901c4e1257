//! `cilo eval`: P and AER of a run's policy on fresh episodes.

use std::path::PathBuf;

use serde_json::json;

/// Arguments of `cilo eval`.
#[derive(clap::Args)]
pub struct Args {
    /// The run directory.
    dir: PathBuf,
    /// Episodes to roll out (default: the run's `eval_episodes`, 50 in every preset).
    #[arg(long)]
    episodes: Option<usize>,
    /// The environment seed of the first episode (episode k of the first 50 starts from seed
    /// N + k). Default: the run's seed + 2^40, the episodes `cilo reproduce` scores; runs with
    /// neighbouring seeds then share all but one start state. N = 2^40 + seed x 2^20 gives each
    /// seed the episodes of its own that `cilo reproduce --disjoint-episodes` scores.
    #[arg(long, value_name = "N")]
    episode_seed: Option<u64>,
    /// Which checkpoint: `best`, `last`, or one snapshot of a run trained with `snapshots`,
    /// `top/iter-NNNN` (the policy after iteration NNNN, as `checkpoints/top/` names it).
    #[arg(long, default_value = "best", value_parser = checkpoint_name)]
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
    /// Instead of rolling pi out: how well the checkpoint's inverse model M labels the run's
    /// expert transitions (mean absolute errors against the expert's actions, at the action
    /// bounds and inside, at the episodes' launch and after).
    #[arg(long, conflicts_with_all = ["episodes", "episode_seed", "precision", "ensemble"])]
    labels: bool,
    /// Other runs of the same task whose policies act together with this one's: at every state
    /// the mean of the actions each would take (through its own run's state normaliser, clipped
    /// to the action box; the same `--checkpoint`). A run given twice counts twice.
    /// The episodes and the references are DIR's, so the figures compare with DIR's alone.
    /// Repeat it, or give several separated by commas.
    #[arg(long, value_name = "RUN_DIR", value_delimiter = ',')]
    ensemble: Vec<PathBuf>,
    /// Instead of one checkpoint: the pis of the run's K iterations with the highest rollout P
    /// act as one ensemble, with the mean of their actions (each clipped to the action box). The
    /// run must have kept them (`--set snapshots=K` or more when it was trained). Not with
    /// `--checkpoint`, `--ensemble` or `--labels`.
    #[arg(long, value_name = "K", conflicts_with_all = ["checkpoint", "ensemble", "labels"])]
    snapshots: Option<usize>,
    /// Instead of the run's pi: another policy, played on the run's own evaluation episodes (the
    /// same start states, past the 50th too) in the run's environment and scored with the run's references.
    /// `random`, an SB3 RL-Zoo agent `.zip`, or a linear controller `W.npy`, as `cilo collect
    /// --policy` takes them; for example the zoo agent that recorded the run's expert data.
    #[arg(long, value_name = "POLICY",
          conflicts_with_all = ["checkpoint", "labels", "ensemble", "snapshots", "precision"])]
    policy: Option<String>,
    /// Multiply pi's actions by G before they are clipped to the action box: a diagnostic, not
    /// the trained policy. Where pi's actions are smaller than the expert's (the action RMS
    /// line), it tells whether their size is what holds the return back. Not with `--labels`,
    /// `--policy`, `--ensemble` or `--snapshots`.
    #[arg(long, value_name = "G", default_value_t = 1.0, value_parser = action_scale,
          conflicts_with_all = ["labels", "policy", "ensemble", "snapshots"])]
    action_scale: f64,
    /// Of a run whose pi is several networks acting as one (`pi.members`): network K alone
    /// (0-based; `pi.safetensors` is 0, `pi.K.safetensors` is K), instead of the mean of their
    /// actions. A diagnostic of what each network contributes, not the policy as trained. Not
    /// with `--labels`, `--policy`, `--ensemble` or `--snapshots`.
    #[arg(long, value_name = "K",
          conflicts_with_all = ["labels", "policy", "ensemble", "snapshots"])]
    network: Option<usize>,
    /// With `--policy`: feed a zoo agent that expects longer observations the environment's
    /// observation zero-padded (the zoo's Ant agents: 27 -> 111).
    #[arg(long, requires = "policy")]
    zero_pad: bool,
    /// One JSON object instead of text.
    #[arg(long)]
    json: bool,
}

/// `--checkpoint`'s value: `best`, `last` or `top/iter-` and digits; nothing else, so that no
/// value reaches outside the run's `checkpoints/`.
fn checkpoint_name(s: &str) -> Result<String, String> {
    let snapshot = s
        .strip_prefix("top/iter-")
        .is_some_and(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()));
    if matches!(s, "best" | "last") || snapshot {
        Ok(s.to_string())
    } else {
        Err(format!(
            "expected `best`, `last` or a snapshot `top/iter-NNNN` (a folder of the run's \
             checkpoints/top/), got `{s}`"
        ))
    }
}

/// `--action-scale`'s value: a number that `cilo::algo::eval::check_action_scale` accepts.
fn action_scale(s: &str) -> Result<f64, String> {
    let g: f64 = s
        .parse()
        .map_err(|_| format!("expected a number, got `{s}`"))?;
    cilo::algo::eval::check_action_scale(g).map_err(|e| e.to_string())
}

/// `cilo eval DIR --policy SPEC`: another policy on the run's episodes.
fn outside(args: &Args, spec: &str, episodes: cilo::algo::Episodes) -> anyhow::Result<()> {
    let s = cilo::algo::evaluate_outside_policy(&args.dir, spec, args.zero_pad, episodes)?;
    if args.json {
        println!("{}", json!(s));
        return Ok(());
    }
    println!(
        "{} in {}, on {}'s {} episodes from environment seed {}:",
        s.policy,
        s.env,
        args.dir.display(),
        s.episodes,
        s.first_seed
    );
    println!(
        "  P {:.3} +- {:.3}   AER {:.1} +- {:.1}",
        s.p_mean, s.p_std, s.aer_mean, s.aer_std
    );
    println!(
        "  median episode P {:.3}; {} of {} episodes under P {}; {} ended by a fall",
        s.spread.p_median,
        s.spread.failed,
        s.spread.episodes,
        cilo::algo::eval::FAILED_BELOW,
        s.terminated
    );
    println!(
        "  references: expert {:.1}, random {:.1} (the run's)",
        s.references.expert, s.references.random
    );
    Ok(())
}

/// Runs `cilo eval`.
pub fn run(args: Args) -> anyhow::Result<()> {
    super::init_threads(args.threads)?;
    if args.labels {
        return labels(&args);
    }
    let count = match args.episodes {
        Some(n) => n,
        None => cilo::algo::trainer::read_run_config(&args.dir)?.eval_episodes,
    };
    anyhow::ensure!(count >= 1, "--episodes must be at least 1");
    let threads = args.threads.unwrap_or_else(rayon::current_num_threads);
    let precision = match args.precision.as_str() {
        "f32" => None,
        name => Some(name.parse::<cilo::nn::Precision>()?),
    };
    anyhow::ensure!(
        args.ensemble.iter().all(|p| !p.as_os_str().is_empty()),
        "--ensemble: an empty run directory in the list (a trailing or doubled comma?)"
    );
    anyhow::ensure!(
        (args.ensemble.is_empty() && args.snapshots.is_none()) || precision.is_none(),
        "--ensemble and --snapshots evaluate the policies with their weights as trained: leave \
         --precision at f32"
    );
    anyhow::ensure!(
        args.snapshots != Some(0),
        "--snapshots must be at least 1 (the number of the run's best iterations that act together)"
    );
    let episodes = cilo::algo::Episodes {
        count,
        first_seed: args.episode_seed,
    };
    if let Some(spec) = &args.policy {
        return outside(&args, spec, episodes);
    }
    let e = if let Some(k) = args.snapshots {
        cilo::algo::evaluate_snapshots(&args.dir, k, episodes, threads)?
    } else if args.ensemble.is_empty() {
        let play = cilo::algo::Play {
            precision,
            action_scale: args.action_scale,
            network: args.network,
        };
        cilo::algo::evaluate_play(&args.dir, &args.checkpoint, episodes, threads, play)?
    } else {
        let members: Vec<&std::path::Path> = args.ensemble.iter().map(|p| p.as_path()).collect();
        cilo::algo::evaluate_ensemble(&args.dir, &members, &args.checkpoint, episodes, threads)?
    };
    if args.json {
        println!("{}", json!(e));
    } else {
        println!(
            "{} checkpoint (after {} iterations), {} episodes from environment seed {}, {} weights:",
            e.checkpoint, e.iteration, e.episodes, e.first_seed, e.precision
        );
        if e.action_scale != 1.0 {
            println!(
                "  pi's actions multiplied by {} before the clip to the action box (--action-scale): a diagnostic, not the policy as trained",
                e.action_scale
            );
        }
        if let Some(k) = e.network_alone {
            println!(
                "  network {k} of the run's policy networks (`pi.members`) alone (--network), not the mean of their actions: a diagnostic, not the policy as trained"
            );
        }
        if e.networks > e.members.len() + 1 {
            println!(
                "  {} policy networks (`pi.members`): each run's networks act with the mean of their actions, each clipped to the action box, and count as one policy",
                e.networks
            );
        }
        if !e.members.is_empty() {
            let others: Vec<String> = e
                .members
                .iter()
                .map(|m| {
                    format!(
                        "{} {} (after {} iterations)",
                        m.dir, m.checkpoint, m.iteration
                    )
                })
                .collect();
            println!(
                "  an ensemble of {} policies, acting with the mean of their actions (each clipped to the action box; each run or snapshot counts once): this run's and {}",
                e.members.len() + 1,
                others.join(", ")
            );
        }
        println!(
            "  P   {:.4} +- {:.4}   AER {:.2} +- {:.2}",
            e.p_mean, e.p_std, e.aer_mean, e.aer_std
        );
        println!(
            "  top 10: P {:.4} +- {:.4}   AER {:.2}",
            e.p_top10_mean, e.p_top10_std, e.aer_top10_mean
        );
        println!(
            "  episodes: mean length {:.1} steps; {} of {} ended by the task's rule (a fall) before the time limit",
            e.len_mean, e.terminated, e.episodes
        );
        println!(
            "  by episode: median P {:.4}; {} of {} under P {} (went wrong, not merely slower)",
            e.spread.p_median,
            e.spread.failed,
            e.spread.episodes,
            cilo::algo::eval::FAILED_BELOW
        );
        if let Some(parts) = parts_line(&e) {
            println!("{parts}");
        }
        let mut sorted = e.returns.clone();
        sorted.sort_by(f64::total_cmp);
        if !sorted.is_empty() {
            let at = |q: f64| cilo::algo::eval::quantile(&sorted, q);
            println!(
                "  returns: min {:.1}, 10% {:.1}, median {:.1}, 90% {:.1}, max {:.1}",
                at(0.0),
                at(0.1),
                cilo::algo::eval::median(&sorted),
                at(0.9),
                at(1.0)
            );
        }
        if !e.reward_terms.is_empty() {
            let terms: Vec<String> = e
                .reward_terms
                .iter()
                .map(|t| format!("{} {:.2} +- {:.2}", t.name, t.mean, t.std))
                .collect();
            println!("  return per episode, by term: {}", terms.join(", "));
        }
        println!(
            "  action RMS per dimension: pi {}; the run's expert {}",
            per_dim(&e.action_rms),
            per_dim(&e.expert_action_rms)
        );
        let dist = |s: &cilo::algo::eval::DistanceSummary| {
            format!(
                "mean {:.3}, median {:.3}, 90% {:.3}",
                s.mean, s.median, s.p90
            )
        };
        println!(
            "  distance to the nearest expert state (RMS per dimension, in the run's normalised units): pi's states {}{}",
            dist(&e.state_distance),
            e.expert_state_distance
                .as_ref()
                .map(|s| format!("; the expert's, to its other episodes, {}", dist(s)))
                .unwrap_or_default()
        );
        println!(
            "  references: expert return {:.2}, random return {:.2}",
            e.references.expert, e.references.random
        );
    }
    Ok(())
}

/// `cilo eval --labels`.
fn labels(args: &Args) -> anyhow::Result<()> {
    let r = cilo::algo::label_report(&args.dir, &args.checkpoint)?;
    if args.json {
        println!("{}", json!(r));
        return Ok(());
    }
    let dims: Vec<String> = r.mae_per_dim.iter().map(|e| format!("{e:.3}")).collect();
    println!(
        "M of the {} checkpoint (after {} iterations) on the expert's {} transitions, mean absolute error:",
        r.checkpoint, r.iteration, r.transitions
    );
    println!(
        "  all {:.4}; per action dimension {}",
        r.mae,
        dims.join(" ")
    );
    println!(
        "  at a bound ({:.1}% of the expert's entries) {:.4}, {:.1}% of them labelled short of it; inside {:.4}",
        100.0 * r.at_bound_share,
        r.mae_at_bound,
        100.0 * r.at_bound_short_share,
        r.mae_inside
    );
    println!(
        "  first {} steps of each episode {:.4}; after {:.4}",
        cilo::algo::labels::LAUNCH_STEPS,
        r.mae_launch,
        r.mae_after_launch
    );
    match (r.replay_state_error, r.replay_state_error_expert) {
        (Some(m), Some(e)) => println!(
            "  replayed from the expert's states, the labels reach states {m:.4} state std from its next states (its own actions: {e:.4})"
        ),
        _ => println!("  not replayed: the observation is not the simulator's state"),
    }
    println!(
        "  action RMS per dimension on the expert's states: the expert {}; M's labels {}; pi {}",
        per_dim(&r.expert_rms_per_dim),
        per_dim(&r.label_rms_per_dim),
        per_dim(&r.pi_rms_per_dim)
    );
    println!(
        "  pi against the expert's actions there, per dimension: {}",
        per_dim(&r.pi_mae_per_dim)
    );
    Ok(())
}

/// The return by part of the episode, for the expert's episodes, pi's that went wrong and pi's
/// others (each where there are any); None without parts.
fn parts_line(e: &cilo::algo::Evaluation) -> Option<String> {
    if e.parts.is_empty() {
        return None;
    }
    let ranges: Vec<String> = e
        .parts
        .iter()
        .map(|q| format!("{}-{}", q.from, q.to - 1))
        .collect();
    let side =
        |name: String, pick: &dyn Fn(&cilo::algo::episode_parts::EpisodePart) -> Option<f64>| {
            let cells: Option<Vec<String>> = e
                .parts
                .iter()
                .map(|q| pick(q).map(|x| format!("{x:.1}")))
                .collect();
            cells.map(|c| format!("{name} {}", c.join(" | ")))
        };
    let failed = e.spread.failed;
    let sides: Vec<String> = [
        side("the expert's".to_string(), &|q| q.expert),
        side(
            format!("pi's {} under P {}", failed, cilo::algo::eval::FAILED_BELOW),
            &|q| q.failed,
        ),
        side(
            format!("pi's {} others", e.spread.episodes - failed),
            &|q| q.others,
        ),
    ]
    .into_iter()
    .flatten()
    .collect();
    Some(format!(
        "  return by part of the episode (steps {}), mean per episode: {}",
        ranges.join(" | "),
        sides.join("; ")
    ))
}

/// Per-dimension figures on one line, three decimals each.
fn per_dim(v: &[f64]) -> String {
    v.iter()
        .map(|x| format!("{x:.3}"))
        .collect::<Vec<_>>()
        .join(" ")
}

#[cfg(test)]
mod tests {
    use super::checkpoint_name;

    #[test]
    fn a_checkpoint_is_best_last_or_a_snapshot_and_nothing_outside_checkpoints() {
        for good in ["best", "last", "top/iter-0007", "top/iter-12345"] {
            assert_eq!(checkpoint_name(good).unwrap(), good);
        }
        for bad in [
            "",
            "top",
            "top/iter-",
            "top/iter-12a",
            "../best",
            "top/../../x",
            "Best",
        ] {
            let e = checkpoint_name(bad).unwrap_err();
            assert!(e.contains("top/iter-NNNN") && e.contains(bad), "{bad}: {e}");
        }
    }
}
