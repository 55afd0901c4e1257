//! `cilo reproduce`: every task x method x seed, then the results table and the curves.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use cilo::reproduce::{reproduce, Plan};

/// Arguments of `cilo reproduce`.
#[derive(clap::Args)]
pub struct Args {
    /// Tasks (comma-separated).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "Hopper-v5,HalfCheetah-v5,Ant-v5,Swimmer-v5,InvertedPendulum-v5"
    )]
    tasks: Vec<String>,
    /// Methods (comma-separated): cilo, bc, bco, cilo-no-d, cilo-greedy.
    #[arg(long, value_delimiter = ',', default_value = "cilo,bc,bco")]
    methods: Vec<String>,
    /// Seeds per task and method: `N` for seeds 0 to N-1, or `A..B` for seeds A to B-1 (to add
    /// seeds to a reproduction, or to share its seeds among machines).
    #[arg(long, default_value = "3", value_parser = parse_seeds)]
    seeds: std::ops::Range<u64>,
    /// Iterations per run (default: the preset's, 1000).
    #[arg(long)]
    iterations: Option<usize>,
    /// Preset: `paper`, `scripts`, `states`, `recovery` or `refine` (see `cilo train --help`).
    #[arg(long, default_value = "paper")]
    preset: String,
    /// Directory with one expert file per task, named `TASK_*.npz` (e.g. `Hopper-v5_trpo.npz`).
    #[arg(long)]
    experts: PathBuf,
    /// Evaluation episodes of each seed's best checkpoint.
    #[arg(long, default_value_t = 50)]
    episodes: usize,
    /// Evaluate each seed on episodes of its own (seed s's from environment seed 2^40 + s x
    /// 2^20) instead of seed s's default ones (from 2^40 + s), which neighbouring seeds share
    /// all but one of. Every method of a seed plays the same episodes either way.
    #[arg(long)]
    disjoint_episodes: bool,
    /// `key=value` overrides for every run, or `TASK:key=value` for one task's runs (repeatable),
    /// e.g. `--iterations 20 --set HalfCheetah-v5:iterations=30`.
    #[arg(long = "set", value_name = "[TASK:]KEY=VALUE")]
    set: Vec<String>,
    /// Worker threads of each run (default: the cores divided among the jobs, at least 1).
    #[arg(long)]
    threads: Option<usize>,
    /// Runs trained at once, each with its own `--threads` workers. Every run computes what it
    /// would alone; only the wall time changes.
    #[arg(long, default_value_t = 1)]
    jobs: usize,
    /// Train nothing: table the finished runs and list the others (rows then hold the seeds
    /// that are done). For a look at a long reproduction while it runs, or in parts.
    #[arg(long)]
    table_only: bool,
    /// Extend finished runs to more iterations: a run whose settings differ from the plan's
    /// only in fewer iterations is resumed to the plan's count (as `cilo train --resume DIR
    /// --iterations N` would) instead of refused. An extended run is not a fresh run of that
    /// length (the greedy tail and a falling `pi.lr_final` follow the count), and `results.md`
    /// lists it.
    #[arg(long, conflicts_with = "table_only")]
    extend: bool,
    /// Directory with the agents that recorded the expert sets (`../shared/experts`): each
    /// task's agent, found by the expert file's name (`presets/expert-agents.toml`), plays every
    /// seed's evaluation episodes, and `results.md` and `expert-agents.csv` show what it scores
    /// on the start states the methods were scored on.
    #[arg(long, value_name = "DIR")]
    expert_agents: Option<PathBuf>,
    /// Output directory (re-running skips finished runs and resumes interrupted ones).
    #[arg(long)]
    out: PathBuf,
    /// Also keep the table files under this name once they are written, each whole by rename:
    /// `PREFIX.md`, `PREFIX.csv`, `PREFIX-episodes.csv`, `PREFIX-expert-agents.csv` (when
    /// `--expert-agents` gave one) and `PREFIX-curves.png`, e.g. `--keep-as
    /// docs/results/hopper-2026-12-24`. The directory must exist, and a name ending in `.md`,
    /// `.csv` or `.png` is refused; files there are replaced.
    #[arg(long, value_name = "PREFIX")]
    keep_as: Option<PathBuf>,
}

/// Runs `cilo reproduce`.
pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.jobs >= 1,
        "--jobs must be at least 1, got {}",
        args.jobs
    );
    let threads = match args.threads {
        Some(t) => Some(t),
        None if args.jobs > 1 => {
            let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
            Some((cores / args.jobs).max(1))
        }
        None => None,
    };
    if let Some(prefix) = &args.keep_as {
        // Refused before anything is trained rather than after hours of it.
        cilo::reproduce::keep::check_prefix(prefix, &args.out)?;
    }
    super::init_threads(threads)?;
    let threads = threads.unwrap_or_else(rayon::current_num_threads);
    let experts = args
        .tasks
        .iter()
        .map(|t| expert_file(&args.experts, t))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let plan = Plan {
        tasks: args.tasks,
        methods: args.methods,
        seeds: args.seeds,
        iterations: args.iterations,
        preset: args.preset,
        experts,
        eval_episodes: args.episodes,
        disjoint_episodes: args.disjoint_episodes,
        threads,
        jobs: args.jobs,
        overrides: args.set,
        table_only: args.table_only,
        extend: args.extend,
        expert_agents: args.expert_agents,
    };
    let rows = reproduce(
        &plan,
        &args.out,
        |line| eprintln!("{line}"),
        |label, row| {
            if row.iteration % 10 == 0 {
                eprintln!(
                    "  {label}: iteration {} P {:.3} AER {:.1} |I_s| {}",
                    row.iteration, row.p_mean, row.aer_mean, row.is_size
                );
            }
        },
    )?;
    let md = std::fs::read_to_string(args.out.join("results.md"))
        .with_context(|| format!("reading {}", args.out.join("results.md").display()))?;
    println!("{md}");
    eprintln!(
        "{} rows; {} and {} written",
        rows.len(),
        args.out.join("results.csv").display(),
        args.out.join("curves.png").display()
    );
    if let Some(prefix) = &args.keep_as {
        let kept = cilo::reproduce::keep::keep(&args.out, prefix)?;
        let names: Vec<String> = kept.iter().map(|p| p.display().to_string()).collect();
        eprintln!("kept as {}", names.join(", "));
    }
    Ok(())
}

/// The one `TASK_*.npz` in `dir`.
fn expert_file(dir: &Path, task: &str) -> anyhow::Result<PathBuf> {
    let prefix = format!("{task}_");
    let mut found: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("reading the experts directory {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with(&prefix) && n.ends_with(".npz"))
        })
        .collect();
    found.sort();
    match found.len() {
        1 => Ok(found.remove(0)),
        0 => bail!(
            "{}: no expert file {prefix}*.npz for task {task}",
            dir.display()
        ),
        _ => bail!(
            "{}: several expert files for {task}: {:?}; keep one",
            dir.display(),
            found
        ),
    }
}

/// `--seeds`: `N` (seeds 0 to N-1) or `A..B` (seeds A to B-1), never empty.
fn parse_seeds(s: &str) -> Result<std::ops::Range<u64>, String> {
    let number = |t: &str| {
        t.trim()
            .parse::<u64>()
            .map_err(|_| format!("expected N or A..B with whole numbers, got {s:?}"))
    };
    let range = match s.split_once("..") {
        Some((a, b)) => number(a)?..number(b)?,
        None => 0..number(s)?,
    };
    if range.is_empty() {
        return Err(format!(
            "{s:?} holds no seed: N must be at least 1, and A..B needs A < B"
        ));
    }
    Ok(range)
}

#[cfg(test)]
mod tests {
    use super::parse_seeds;

    #[test]
    fn seeds_are_a_count_or_a_range() {
        assert_eq!(parse_seeds("3"), Ok(0..3));
        assert_eq!(parse_seeds("1..3"), Ok(1..3));
        for bad in ["0", "2..2", "3..1", "x", "1..", "-1", "1...3"] {
            let e = parse_seeds(bad).expect_err(bad);
            assert!(e.contains(bad), "{e}");
        }
    }
}
