//! `cilo envs`: the registered environments with their sizes and bounds.

use serde_json::json;

/// Arguments of `cilo envs`.
#[derive(clap::Args)]
pub struct Args {
    /// One JSON object per environment instead of a table.
    #[arg(long)]
    json: bool,
}

/// Runs `cilo envs`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let infos = envs::registry()?;
    if args.json {
        for e in &infos {
            let line = json!({
                "id": e.id,
                "model": e.model,
                "obs_dim": e.observation_space.dim(),
                "action_dim": e.action_space.dim(),
                "action_low": e.action_space.low,
                "action_high": e.action_space.high,
                "nq": e.nq,
                "nv": e.nv,
                "dt": e.dt,
                "max_episode_steps": e.max_episode_steps,
                "options": e.options,
            });
            println!("{line}");
        }
        return Ok(());
    }
    println!(
        "{:<22} {:>4} {:>4} {:>7} {:>6}  action bounds",
        "id", "obs", "act", "dt", "limit"
    );
    for e in &infos {
        println!(
            "{:<22} {:>4} {:>4} {:>7.4} {:>6}  {}",
            e.id,
            e.observation_space.dim(),
            e.action_space.dim(),
            e.dt,
            e.max_episode_steps,
            bounds(&e.action_space.low, &e.action_space.high)
        );
    }
    println!();
    println!("Options (id:name=value:...), with their defaults:");
    for e in &infos {
        println!("  {}: {}", e.id, e.options);
    }
    Ok(())
}

/// `[lo, hi]` when every dimension has the same bounds, else one pair per dimension.
fn bounds(low: &[f64], high: &[f64]) -> String {
    let same = low.iter().all(|&l| l == low[0]) && high.iter().all(|&h| h == high[0]);
    if same && !low.is_empty() {
        format!("[{}, {}] x {}", low[0], high[0], low.len())
    } else {
        low.iter()
            .zip(high)
            .map(|(l, h)| format!("[{l}, {h}]"))
            .collect::<Vec<_>>()
            .join(" ")
    }
}
