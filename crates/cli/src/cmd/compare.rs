//! `cilo compare`: rows of several reproductions side by side, from their `episodes.csv`.

use std::path::PathBuf;

use anyhow::Context;
use cilo::reproduce::compare::{markdown, read_seeds, SeedFilter, Source};

/// Arguments of `cilo compare`.
#[derive(clap::Args)]
pub struct Args {
    /// Reproduction directories (their `episodes.csv`) or `episodes.csv` files, each `PATH` or
    /// `LABEL=PATH`. A row is a label's seeds of one task and method; sources of one label are
    /// pooled (each seed from one of them only), and a source without a label is labelled by
    /// its path.
    #[arg(required = true, value_name = "[LABEL=]PATH")]
    sources: Vec<String>,
    /// Compare only these seeds of every source: a seed `S` or a range `A..B` (seeds A to B-1),
    /// repeated or comma-separated (`--seed 0`, `--seed 0,2`, `--seed 1..3`). Unlike
    /// `reproduce --seeds N`, a number here is a seed, not a count. Every seed when absent.
    #[arg(long = "seed", value_name = "SEEDS")]
    seeds: Vec<String>,
    /// Write the Markdown here (whole, by rename) instead of printing it.
    #[arg(long)]
    out: Option<PathBuf>,
}

/// Runs `cilo compare`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let sources = args
        .sources
        .iter()
        .map(|s| Source::parse(s))
        .collect::<Result<Vec<_>, _>>()?;
    let md = markdown(&read_seeds(&sources, &SeedFilter::parse(&args.seeds)?)?);
    match args.out {
        Some(path) => cilo::run::atomic::write_atomic(&path, md.as_bytes())
            .with_context(|| format!("writing {}", path.display()))?,
        None => print!("{md}"),
    }
    Ok(())
}
