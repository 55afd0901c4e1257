//! `cilo bench sig`.

/// Arguments of `cilo bench sig`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `cilo bench sig`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("not implemented yet")
}
