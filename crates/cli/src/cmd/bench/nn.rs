//! `cilo bench nn`.

/// Arguments of `cilo bench nn`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `cilo bench nn`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("not implemented yet")
}
