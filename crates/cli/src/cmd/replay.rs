//! `cilo replay`: replays an action sequence from a given state, as Gymnasium would.

use std::path::PathBuf;

use anyhow::{bail, Context};
use cilo::io::{read_npz, write_npz, NpyArray};

/// Arguments of `cilo replay`.
#[derive(clap::Args)]
pub struct Args {
    /// Environment spec, e.g. `Hopper-v5` or `Ant-v5:include_cfrc_ext_in_observation=false`.
    #[arg(long)]
    env: String,
    /// Input .npz with `qpos0` (nq), `qvel0` (nv) and `actions` (T, |a|).
    input: PathBuf,
    /// Output .npz with `obs` (T+1, d), `rewards` (T), `terminated` (T), `truncated` (T).
    #[arg(short, long)]
    output: PathBuf,
}

/// Runs `cilo replay`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let file = args.input.display().to_string();
    let arrays = read_npz(&args.input)?;
    let mut env = envs::make(&args.env)?;
    let get = |key: &str| -> anyhow::Result<&NpyArray> {
        arrays.get(key).with_context(|| {
            format!("{file}: missing key '{key}' (expected qpos0, qvel0, actions)")
        })
    };
    let vector = |key: &str, len: usize| -> anyhow::Result<Vec<f64>> {
        let a = get(key)?;
        let values = a.to_f64().with_context(|| format!("{file}: key '{key}'"))?;
        if a.ndim() != 1 || values.len() != len {
            bail!(
                "{file}: key '{key}' has shape {:?}; {} needs a vector of {len}",
                a.shape,
                args.env
            );
        }
        Ok(values)
    };
    let qpos0 = vector("qpos0", env.nq())?;
    let qvel0 = vector("qvel0", env.nv())?;
    let actions = get("actions")?;
    let a = env.action_dim();
    if actions.ndim() != 2 || actions.shape[1] != a {
        bail!(
            "{file}: key 'actions' has shape {:?}; {} needs (T, {a})",
            actions.shape,
            args.env
        );
    }
    let action_values = actions
        .to_f64()
        .with_context(|| format!("{file}: key 'actions'"))?;
    let r = envs::replay(env.as_mut(), &qpos0, &qvel0, &action_values)
        .with_context(|| format!("replaying {file}"))?;
    let t = r.rewards.len();
    let obs = NpyArray::from_f64(vec![t + 1, r.obs_dim], r.obs);
    let rewards = NpyArray::from_f64(vec![t], r.rewards);
    let terminated = NpyArray::from_bool(vec![t], r.terminated);
    let truncated = NpyArray::from_bool(vec![t], r.truncated);
    write_npz(
        &args.output,
        &[
            ("obs", &obs),
            ("rewards", &rewards),
            ("terminated", &terminated),
            ("truncated", &truncated),
        ],
    )?;
    Ok(())
}
