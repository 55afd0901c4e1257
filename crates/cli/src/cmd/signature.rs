//! `cilo signature`: signatures of paths in a .npy file.

/// Arguments of `cilo signature`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `cilo signature`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("not implemented yet")
}
