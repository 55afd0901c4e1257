//! `cilo bench envs`.

/// Arguments of `cilo bench envs`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `cilo bench envs`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("not implemented yet")
}
