//! `cilo train`: a CILO (or baseline) run, new or resumed.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use cilo::algo::{amend_run, Trainer};
use cilo::config::Config;
use cilo::data::Dataset;

/// Arguments of `cilo train`.
#[derive(clap::Args)]
pub struct Args {
    /// Environment id, e.g. `Hopper-v5` (the preset's table for it supplies the options).
    #[arg(long, required_unless_present = "resume", conflicts_with = "resume")]
    env: Option<String>,
    /// Expert data (.npz, either layout); only its states reach CILO.
    #[arg(long, required_unless_present = "resume", conflicts_with = "resume")]
    expert: Option<PathBuf>,
    /// Random pool I_pre (.npz); collected by the run when left out.
    #[arg(long, conflicts_with = "resume")]
    random: Option<PathBuf>,
    /// Preset: `paper` (the seed's Table 2), `scripts` (the authors' shell scripts), `states`
    /// (`paper` plus the options measured to help when the simulator can be set to a state),
    /// `recovery` (`states` plus recovery labels for pi) or `refine` (`recovery` plus labels
    /// refined through the simulator on Hopper, Swimmer, Ant (with an effort term) and
    /// HalfCheetah, `selection_episodes=50`, and each task's other measured options: see
    /// `crates/cilo/presets/refine.toml`).
    #[arg(long, default_value = "paper", conflicts_with = "resume")]
    preset: String,
    /// A TOML file merged over the preset.
    #[arg(long, conflicts_with = "resume")]
    config: Option<PathBuf>,
    /// `key=value` overrides merged last, e.g. `--set m.lr=5e-4` (repeatable). With `--resume`:
    /// settings changed from the run's next iteration on (logged in its `config-changes.log`).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Learner: cilo, bc, bco, cilo-no-d, cilo-greedy.
    #[arg(long, conflicts_with = "resume")]
    method: Option<String>,
    /// Iterations (overrides the preset). With `--resume`: extends (or shortens) the run.
    #[arg(long)]
    iterations: Option<usize>,
    /// Seed of every random number in the run.
    #[arg(long, conflicts_with = "resume")]
    seed: Option<u64>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Quiet, and one JSON object per iteration on stdout.
    #[arg(long)]
    json: bool,
    /// The run directory (must not exist yet).
    #[arg(long, required_unless_present = "resume", conflicts_with = "resume")]
    out: Option<PathBuf>,
    /// Continue the run in this directory from its last checkpoint.
    #[arg(long, value_name = "DIR")]
    resume: Option<PathBuf>,
}

/// Runs `cilo train`.
pub fn run(args: Args) -> anyhow::Result<()> {
    super::init_threads(args.threads)?;
    let threads = args.threads.unwrap_or_else(rayon::current_num_threads);
    let mut trainer = match &args.resume {
        Some(dir) => {
            let mut overrides = args.set.clone();
            if let Some(n) = args.iterations {
                overrides.push(format!("iterations={n}"));
            }
            if !overrides.is_empty() {
                let changes = amend_run(dir, &overrides)
                    .with_context(|| format!("changing the settings of {}", dir.display()))?;
                for (key, from, to) in &changes {
                    eprintln!("{}: {key} = {from} -> {to}", dir.display());
                }
            }
            let trainer = Trainer::resume(dir, threads)
                .with_context(|| format!("resuming the run in {}", dir.display()))?;
            if let Some(change) = &trainer.machine_change {
                eprintln!("warning: {}: {change}", dir.display());
            }
            trainer
        }
        None => {
            let env = args.env.as_deref().expect("clap requires --env");
            let expert_path = args.expert.as_deref().expect("clap requires --expert");
            let out = args.out.as_deref().expect("clap requires --out");
            let mut overrides = args.set.clone();
            if let Some(m) = &args.method {
                overrides.push(format!("method=\"{m}\""));
            }
            if let Some(n) = args.iterations {
                overrides.push(format!("iterations={n}"));
            }
            if let Some(s) = args.seed {
                overrides.push(format!("seed={s}"));
            }
            let cfg = Config::resolve(&args.preset, env, args.config.as_deref(), &overrides)?;
            let expert = Dataset::read(expert_path)?;
            let random = random_pool(&cfg, args.random.as_deref(), args.json)?;
            Trainer::create(cfg, out, &expert, &random, threads)?
        }
    };
    train(&mut trainer, args.json)
}

/// Loads the random pool, or collects one with the configuration's size and seed.
pub fn random_pool(cfg: &Config, path: Option<&Path>, quiet: bool) -> anyhow::Result<Dataset> {
    if let Some(p) = path {
        return Ok(Dataset::read(p)?);
    }
    if !quiet {
        eprintln!(
            "collecting the random pool: {} uniform-random steps on {}",
            cfg.random_pool.steps, cfg.env
        );
    }
    let pool = cilo::data::collect_random(&cfg.env, cfg.random_pool.steps, cfg.seed)
        .context("collecting the random pool")?;
    Ok(pool)
}

/// Runs the trainer's remaining iterations with a progress bar (or JSON lines).
pub fn train(trainer: &mut Trainer, json: bool) -> anyhow::Result<()> {
    let total = trainer.cfg.iterations;
    let done = trainer.progress.iteration;
    if done >= total {
        bail!(
            "{}: the run has already completed its {total} iterations",
            trainer.dir.display()
        );
    }
    let prefix = format!("{} {:?}", trainer.cfg.task, trainer.cfg.method).to_lowercase();
    let report = super::progress::IterationReport::new(total, done, &prefix, json);
    let result = trainer.run(|row| report.iteration(row));
    report.finish();
    result?;
    if !json {
        let (best, at) = trainer.progress.best_p.unwrap_or((0.0, 0));
        eprintln!(
            "done: best P {best:.3} (iteration {at}); run directory {} (metrics.csv, curves.png, checkpoints/)",
            trainer.dir.display()
        );
    }
    Ok(())
}
