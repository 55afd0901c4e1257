//! One module per subcommand.

pub mod bench;
pub mod collect;
pub mod compare;
pub mod demo;
pub mod envs;
pub mod eval;
pub mod progress;
pub mod replay;
pub mod reproduce;
pub mod signature;
pub mod train;

use anyhow::Context;

/// Limits the worker threads of every parallel part of cilo (rayon's global pool) to `threads`,
/// or leaves the default (all cores) when `None`.
pub fn init_threads(threads: Option<usize>) -> anyhow::Result<()> {
    if let Some(t) = threads {
        anyhow::ensure!(t >= 1, "--threads must be at least 1, got {t}");
        rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build_global()
            .context("setting up the thread pool")?;
    }
    Ok(())
}
