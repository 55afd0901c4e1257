//! `cilo reproduce`: every task x method x seed, resumable, then the results table and curves.
//!
//! Layout of the output directory:
//! ```text
//! DIR/pools/TASK.npz                 the random pool of each task (collected once, seed 0)
//! DIR/runs/TASK/METHOD/seedS/        one run directory each (see `cilo train`)
//! DIR/results.csv, DIR/results.md    per task and method: P and AER over seeds, and more
//! DIR/curves.png                     P over iterations, one panel per task, one curve per method
//! DIR/episodes.csv                   every seed's evaluation episodes, for `cilo compare`
//! DIR/expert-agents.csv              the expert agents on the same episodes (`--expert-agents`)
//! ```

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Mutex;

use serde::Serialize;

use crate::algo::eval::{EpisodeSpread, FAILED_BELOW};
use crate::algo::trainer::files;
use crate::algo::{evaluate, evaluate_ensemble, Episodes, TrainError, Trainer, EVAL_SEED_OFFSET};
use crate::config::{Config, ConfigError, Method};
use crate::data::{Dataset, Layout};
use crate::run::machine::Machine;
use crate::run::metrics_log::{IterationMetrics, MetricsLog};
use crate::run::plot::{draw_png, Curve, Panel};

pub mod compare;
pub mod episodes_file;
pub mod expert_agents;
pub mod intervals;
pub mod keep;
pub mod snapshot_rows;
use episodes_file::SeedEpisodes;
use expert_agents::{AgentRow, ExpertAgent};
use intervals::{difference_interval, Interval, Verdict};
use snapshot_rows::SnapshotFigures;

/// What to reproduce.
#[derive(Debug, Clone)]
pub struct Plan {
    /// Task ids (preset tables), e.g. `Hopper-v5`.
    pub tasks: Vec<String>,
    /// Methods, e.g. `cilo`, `bc`, `bco`.
    pub methods: Vec<String>,
    /// The seeds of every task and method, e.g. `0..3`.
    pub seeds: std::ops::Range<u64>,
    /// Iterations per run (None: the preset's).
    pub iterations: Option<usize>,
    /// The preset.
    pub preset: String,
    /// The expert file of each task.
    pub experts: Vec<PathBuf>,
    /// Evaluation episodes per run.
    pub eval_episodes: usize,
    /// Each seed on evaluation episodes of its own ([`Plan::episodes_for`]), instead of the
    /// default's, under which neighbouring seeds share all but one start state.
    pub disjoint_episodes: bool,
    /// Worker threads of each run.
    pub threads: usize,
    /// Runs trained at once (1: one after the other).
    pub jobs: usize,
    /// Extra `key=value` overrides for every run; `TASK:key=value` for one task's runs only,
    /// applied after `iterations` (so `HalfCheetah-v5:iterations=30` gives that task its own
    /// budget). A `TASK` that is not one of `tasks` is refused.
    pub overrides: Vec<String>,
    /// Table the finished runs only: train none, collect no pool, and list in `results.md` the
    /// runs not trained or not finished (a row then holds fewer seeds).
    pub table_only: bool,
    /// Extend runs: a run directory whose settings differ from the plan's only in fewer
    /// iterations is resumed to the plan's count (its `config.toml` amended and the change
    /// logged in its `config-changes.log`, as `cilo train --resume DIR --iterations N` does)
    /// instead of refused. Such a run is not the run a fresh directory would give (the greedy
    /// tail and a falling learning rate follow the iteration count), so `results.md` names it.
    pub extend: bool,
    /// A directory holding the agents that recorded the expert sets (`../shared/experts`): each
    /// task's agent ([`expert_agents::agent_for`], found by the expert file's name) is played on
    /// every seed's evaluation episodes, and `results.md` shows what it scores there. `None`:
    /// no such part.
    pub expert_agents: Option<PathBuf>,
}

/// With [`Plan::disjoint_episodes`], how far apart the first environment seeds of two
/// neighbouring run seeds' evaluation episodes are.
pub const DISJOINT_EPISODE_STRIDE: u64 = 1 << 20;

impl Plan {
    /// The evaluation episodes of the runs of seed `seed`: from environment seed `seed +`
    /// [`EVAL_SEED_OFFSET`] (the default, what `cilo eval` plays), or with
    /// `disjoint_episodes` from `EVAL_SEED_OFFSET + seed x` [`DISJOINT_EPISODE_STRIDE`], so that
    /// no two seeds share a start state (seed 0's episodes are the same either way). Every
    /// method of a seed plays the same episodes, so their differences stay paired.
    pub fn episodes_for(&self, seed: u64) -> Episodes {
        if self.disjoint_episodes {
            Episodes::from_seed(
                self.eval_episodes,
                EVAL_SEED_OFFSET.wrapping_add(seed.wrapping_mul(DISJOINT_EPISODE_STRIDE)),
            )
        } else {
            Episodes::from(self.eval_episodes)
        }
    }
}

/// A mean P curve: (task, method, points).
type MeanCurve = (String, String, Vec<(f64, f64)>);

/// The mean P curves of the table.
type Curves = Vec<MeanCurve>;

/// One row of `results.csv`.
#[derive(Debug, Clone, Serialize)]
pub struct ResultRow {
    /// Task.
    pub task: String,
    /// Method.
    pub method: String,
    /// Seeds evaluated.
    pub seeds: usize,
    /// Mean over seeds of each seed's best checkpoint's mean P (50 episodes).
    pub p_mean: f64,
    /// Standard deviation of that over seeds, with divisor n (the population's, as numpy's
    /// default).
    pub p_std: f64,
    /// Each seed's best checkpoint's mean P, in seed order.
    pub p_seeds: Vec<f64>,
    /// The 95% bootstrap interval of `p_mean`, over seeds and their episodes
    /// ([`intervals`]); NaN when there is none.
    pub p_lo95: f64,
    /// Its upper end.
    pub p_hi95: f64,
    /// Every seed's P per evaluation episode, in seed order (what the intervals resample).
    #[serde(skip)]
    pub episode_p: Vec<Vec<f64>>,
    /// Every seed's evaluation episodes, in seed order: its seed, its episodes' first
    /// environment seed and returns (`episodes.csv`, with `episode_p`).
    #[serde(skip)]
    pub seed_episodes: Vec<SeedEpisodes>,
    /// Mean over seeds of P in the last iteration's rollouts (the trend, not the best).
    pub p_last: f64,
    /// Mean AER over seeds.
    pub aer_mean: f64,
    /// Standard deviation of AER over seeds, with divisor n.
    pub aer_std: f64,
    /// The expert's return used by P.
    pub expert_return: f64,
    /// The random policy's return used by P.
    pub random_return: f64,
    /// Iterations run per seed.
    pub iterations: usize,
    /// Mean iteration at which the rollouts first reached P >= 0.9 (None: never).
    pub iterations_to_p09: Option<f64>,
    /// Mean environment steps taken by then.
    pub env_steps_to_p09: Option<f64>,
    /// Mean wall seconds per run (sum of its iterations).
    pub wall_secs: f64,
    /// The largest peak resident memory its seeds' `metrics.csv` record, MB: the process's that
    /// trained them (see [`crate::run::memory`]); NaN when none of their iterations recorded it.
    pub peak_mb: f64,
    /// The most runs a process trained at once while these seeds recorded their peaks (more
    /// than 1: `peak_mb` is theirs together).
    pub peak_runs_in_process: usize,
    /// Iterations of these seeds that recorded their memory, of all their iterations.
    pub peak_iterations: (usize, usize),
    /// The seeds' best checkpoints acting as one policy, with the mean of their actions, on the
    /// first seed's evaluation episodes (None with one seed).
    pub ensemble: Option<EnsembleFigures>,
    /// Each seed's snapshots (`snapshots = K`) as one policy, on its own evaluation episodes
    /// (None when a seed kept none).
    pub snapshots: Option<SnapshotFigures>,
}

/// How the seeds of a row do as one ensemble ([`crate::algo::evaluate_ensemble`]).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct EnsembleFigures {
    /// Mean P over the episodes.
    pub p_mean: f64,
    /// The first seed's best checkpoint alone on the same episodes (its row's P of that seed).
    pub p_first_seed: f64,
    /// The episodes' spread: the median episode and those that went wrong.
    pub spread: EpisodeSpread,
}

impl ResultRow {
    /// How the row's evaluation episodes, all its seeds' together, spread: the median
    /// episode's P and the episodes that went wrong.
    pub fn episode_spread(&self) -> EpisodeSpread {
        EpisodeSpread::of(&self.episode_p.concat())
    }
}

/// One run of the plan.
struct RunPlan {
    label: String,
    dir: PathBuf,
    cfg: Config,
    /// The preset its directory's `config.toml` names, where that is not the plan's (the same
    /// settings reached another way, see [`check_same_config`]).
    other_preset: Option<String>,
    /// The iterations its directory is configured for, where `Plan::extend` is to raise them
    /// to the plan's.
    extend_from: Option<usize>,
}

/// The seeds of one task and method, which make one row of the table.
struct Group<'a> {
    task: &'a str,
    method: &'a str,
    expert: &'a Path,
    pool: PathBuf,
    runs: Vec<RunPlan>,
}

/// Runs (or resumes, or skips when finished) every run of the plan, `plan.jobs` at a time, then
/// writes the results. `progress` receives a line of text per finished run.
///
/// Every run's configuration is resolved, and checked against what its directory holds, before
/// any is trained. With one job the groups (task and method) are trained and tabled one after
/// the other; with more, all runs are trained first. Each run records its memory in its
/// `metrics.csv`, with how many runs shared the process.
/// With `plan.table_only` nothing is trained: the finished runs are tabled and the others
/// listed, and a plan with no finished run is an error.
pub fn reproduce(
    plan: &Plan,
    out: &Path,
    progress: impl FnMut(&str) + Send,
    on_iteration: impl FnMut(&str, &IterationMetrics) + Send,
) -> Result<Vec<ResultRow>, TrainError> {
    if plan.seeds.is_empty() || plan.eval_episodes == 0 {
        return Err(TrainError::file(
            out,
            format!(
                "nothing to reproduce: seeds {}..{} and {} evaluation episodes; expected at least one seed and one episode",
                plan.seeds.start, plan.seeds.end, plan.eval_episodes
            ),
        ));
    }
    for task in &plan.tasks {
        task_overrides(plan, task)?;
    }
    // The agents are checked before any pool is collected or run trained.
    let mut agents: Vec<(&str, ExpertAgent)> = Vec::new();
    if let Some(root) = &plan.expert_agents {
        for (task, expert) in plan.tasks.iter().zip(&plan.experts) {
            let env = Config::resolve(&plan.preset, task, None, &task_overrides(plan, task)?)?.env;
            let agent = expert_agents::agent_for(root, expert)?;
            expert_agents::check(&agent, &env)?;
            agents.push((task, agent));
        }
    }
    std::fs::create_dir_all(out.join("pools")).map_err(|e| TrainError::file(out, e))?;
    let progress = Mutex::new(progress);
    let say = |line: &str| (progress.lock().unwrap_or_else(|e| e.into_inner()))(line);
    let on_iteration = Mutex::new(on_iteration);
    let mut groups = Vec::new();
    let mut unfinished = Vec::new();
    for (task, expert) in plan.tasks.iter().zip(&plan.experts) {
        let base = Config::resolve(&plan.preset, task, None, &task_overrides(plan, task)?)?;
        let pool = out.join("pools").join(format!("{task}.npz"));
        if !pool.exists() && !plan.table_only {
            say(&format!(
                "{task}: collecting the random pool ({} steps)",
                base.random_pool.steps
            ));
            crate::data::collect_random(&base.env, base.random_pool.steps, 0)?
                .write(&pool, Layout::Experts)?;
        }
        for method in &plan.methods {
            let mut runs = plan
                .seeds
                .clone()
                .map(|seed| plan_run(plan, out, task, method, seed))
                .collect::<Result<Vec<_>, _>>()?;
            if plan.table_only {
                let (done, not): (Vec<RunPlan>, Vec<RunPlan>) =
                    runs.into_iter().partition(is_finished);
                unfinished.extend(not.into_iter().map(|r| r.label));
                runs = done;
                if runs.is_empty() {
                    continue;
                }
            }
            groups.push(Group {
                task,
                method,
                expert,
                pool: pool.clone(),
                runs,
            });
        }
    }
    if groups.is_empty() {
        return Err(TrainError::file(
            out,
            format!(
                "no finished run to table (--table-only); not finished: {}",
                unfinished.join(", ")
            ),
        ));
    }
    // Every run was checked before any is extended: a refused plan changes no directory.
    for run in groups.iter().flat_map(|g| &g.runs) {
        if let Some(from) = run.extend_from {
            crate::algo::amend_run(&run.dir, &[format!("iterations={}", run.cfg.iterations)])?;
            say(&format!(
                "{}: extending from {from} to {} iterations",
                run.label, run.cfg.iterations
            ));
        }
    }
    let mut rows = Vec::new();
    let mut curves: Curves = Vec::new();
    let mut tabled: Vec<&RunPlan> = Vec::new();
    let jobs = plan.jobs.max(1);
    // One job: each group is trained and tabled before the next. Several: all runs are trained
    // together.
    let batches: Vec<&[Group]> = if jobs == 1 {
        groups.chunks(1).collect()
    } else {
        vec![&groups[..]]
    };
    for batch in batches {
        let runs: Vec<(&Group, &RunPlan)> = batch
            .iter()
            .flat_map(|g| g.runs.iter().map(move |r| (g, r)))
            .collect();
        if !plan.table_only {
            train_runs(&runs, jobs, plan.threads, &on_iteration)?;
        }
        for group in batch {
            let (row, curve) = table_group(plan, group, &say)?;
            rows.push(row);
            curves.push(curve);
            tabled.extend(&group.runs);
            write_results(out, plan, &rows, &curves, &tabled, &unfinished, &[])?;
        }
    }
    if !agents.is_empty() {
        let agent_rows = agent_rows(plan, &groups, &agents, &say)?;
        write_results(out, plan, &rows, &curves, &tabled, &unfinished, &agent_rows)?;
    }
    Ok(rows)
}

/// Each task's expert agent on the evaluation episodes of every seed its tabled rows hold
/// (each seed's episodes played in the first run of that seed; every method of a seed plays
/// the same ones).
fn agent_rows(
    plan: &Plan,
    groups: &[Group],
    agents: &[(&str, ExpertAgent)],
    say: &impl Fn(&str),
) -> Result<Vec<AgentRow>, TrainError> {
    let mut out = Vec::new();
    for (task, agent) in agents {
        let mut by_seed: std::collections::BTreeMap<u64, &Path> = Default::default();
        for run in groups
            .iter()
            .filter(|g| g.task == *task)
            .flat_map(|g| &g.runs)
        {
            by_seed.entry(run.cfg.seed).or_insert(run.dir.as_path());
        }
        if by_seed.is_empty() {
            continue;
        }
        let runs: Vec<(u64, &Path, Episodes)> = by_seed
            .into_iter()
            .map(|(seed, dir)| (seed, dir, plan.episodes_for(seed)))
            .collect();
        let row = expert_agents::evaluate_row(task, agent, &runs)?;
        say(&format!(
            "{task}: the expert agent {} on the seeds' episodes, P {:.3} ({} of {} episodes under P {FAILED_BELOW})",
            row.agent, row.p_mean, row.spread.failed, row.spread.episodes
        ));
        out.push(row);
    }
    Ok(out)
}

/// The task a `TASK:key=value` override is scoped to, and the override itself; `None` for an
/// override of every task. A key never holds a `:` (a value may: `env="Ant-v5:..."`).
fn scope_of(item: &str) -> Option<(&str, &str)> {
    let key = item.split_once('=').map_or(item, |(key, _)| key);
    let (task, _) = key.split_once(':')?;
    Some((task.trim(), &item[task.len() + 1..]))
}

/// The overrides of `task`'s runs, in the order they apply: the plan's for every task, then
/// `--iterations`, then those scoped to `task`. Refuses a scope that names none of the plan's
/// tasks (it would silently apply to nothing).
pub fn task_overrides(plan: &Plan, task: &str) -> Result<Vec<String>, ConfigError> {
    let mut every = Vec::new();
    let mut own = Vec::new();
    for item in &plan.overrides {
        match scope_of(item) {
            None => every.push(item.clone()),
            Some((scope, _)) if !plan.tasks.iter().any(|t| t == scope) => {
                return Err(ConfigError::Invalid {
                    source_name: format!("override '{item}'"),
                    message: format!(
                        "'{scope}' is not one of the tasks reproduced ({}); write TASK:key=value with one of them, or key=value for every task",
                        plan.tasks.join(", ")
                    ),
                });
            }
            Some((scope, rest)) if scope == task => own.push(rest.to_string()),
            Some(_) => {}
        }
    }
    if let Some(n) = plan.iterations {
        every.push(format!("iterations={n}"));
    }
    every.extend(own);
    Ok(every)
}

/// Whether a planned run's directory holds all its iterations (its configuration was checked
/// against the plan's when it was planned).
fn is_finished(run: &RunPlan) -> bool {
    run.dir.join(files::CONFIG).exists()
        && MetricsLog::read(&run.dir.join(files::METRICS))
            .is_ok_and(|rows| rows.len() >= run.cfg.iterations)
}

/// Resolves one run's configuration and, when its directory already holds a run, checks that it
/// is the same.
fn plan_run(
    plan: &Plan,
    out: &Path,
    task: &str,
    method: &str,
    seed: u64,
) -> Result<RunPlan, TrainError> {
    let dir = run_dir(out, task, method, seed);
    let mut overrides = task_overrides(plan, task)?;
    overrides.push(format!("method=\"{method}\""));
    overrides.push(format!("seed={seed}"));
    let cfg = Config::resolve(&plan.preset, task, None, &overrides)?;
    let (other_preset, extend_from) = if dir.join(files::CONFIG).exists() {
        let stored = check_same_config(&dir, &cfg, plan.extend && !plan.table_only)?;
        (
            Some(stored.preset).filter(|p| *p != cfg.preset),
            stored.extend_from,
        )
    } else {
        (None, None)
    };
    Ok(RunPlan {
        label: format!("{task} {method} seed {seed}"),
        dir,
        cfg,
        other_preset,
        extend_from,
    })
}

/// Trains `runs`, `jobs` at a time. With more than one job each run gets its own pool of `threads` worker threads, so
/// it computes exactly what it would alone. After a failure no further run is started; the
/// first failure (in plan order) is returned once the running ones have finished.
fn train_runs<F>(
    runs: &[(&Group, &RunPlan)],
    jobs: usize,
    threads: usize,
    on_iteration: &Mutex<F>,
) -> Result<(), TrainError>
where
    F: FnMut(&str, &IterationMetrics) + Send,
{
    let next = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    let outcomes: Vec<Mutex<Option<Result<(), TrainError>>>> =
        runs.iter().map(|_| Mutex::new(None)).collect();
    let work = || loop {
        let i = next.fetch_add(1, Ordering::SeqCst);
        if i >= runs.len() || failed.load(Ordering::SeqCst) {
            break;
        }
        let (group, run) = runs[i];
        let outcome = if jobs == 1 {
            train_one(group, run, threads, on_iteration)
        } else {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .map_err(|e| TrainError::file(&run.dir, format!("thread pool: {e}")))
                .and_then(|pool| pool.install(|| train_one(group, run, threads, on_iteration)))
        };
        if outcome.is_err() {
            failed.store(true, Ordering::SeqCst);
        }
        *outcomes[i].lock().unwrap_or_else(|e| e.into_inner()) = Some(outcome);
    };
    if jobs == 1 {
        work();
    } else {
        std::thread::scope(|s| {
            for _ in 0..jobs.min(runs.len()) {
                s.spawn(work);
            }
        });
    }
    // A run not started because an earlier one failed holds None; that failure is returned.
    for outcome in outcomes {
        if let Some(Err(e)) = outcome.into_inner().unwrap_or_else(|e| e.into_inner()) {
            return Err(e);
        }
    }
    Ok(())
}

/// Trains (or resumes, or skips when finished) one run.
fn train_one<F>(
    group: &Group,
    run: &RunPlan,
    threads: usize,
    on_iteration: &Mutex<F>,
) -> Result<(), TrainError>
where
    F: FnMut(&str, &IterationMetrics) + Send,
{
    let mut trainer = if run.dir.join(files::CONFIG).exists() {
        Trainer::resume(&run.dir, threads)?
    } else {
        // Read per run: the trainer keeps its own copies, so these go at once.
        let expert = Dataset::read(group.expert)?;
        let pool = Dataset::read(&group.pool)?;
        Trainer::create(run.cfg.clone(), &run.dir, &expert, &pool, threads)?
    };
    trainer.run(|row| (on_iteration.lock().unwrap_or_else(|e| e.into_inner()))(&run.label, row))
}

/// Evaluates each seed's best checkpoint and makes the group's row and mean curve.
fn table_group(
    plan: &Plan,
    group: &Group,
    say: &impl Fn(&str),
) -> Result<(ResultRow, MeanCurve), TrainError> {
    let mut evals = Vec::new();
    let mut reach = Vec::new();
    let mut wall = Vec::new();
    let mut per_seed_curves = Vec::new();
    let mut memory = Memory::default();
    for run in &group.runs {
        let rows = MetricsLog::read(&run.dir.join(files::METRICS))
            .map_err(|e| TrainError::file(&run.dir, e))?;
        memory.add(&rows);
        let first = rows.iter().find(|r| r.p_mean >= 0.9);
        reach.push(first.map(|r| (r.iteration as f64, r.env_steps as f64)));
        let secs = rows.iter().map(|r| r.secs_total).sum::<f64>();
        wall.push(secs);
        per_seed_curves.push(rows.iter().map(|r| r.p_mean).collect::<Vec<_>>());
        let e = evaluate(
            &run.dir,
            "best",
            plan.episodes_for(run.cfg.seed),
            plan.threads,
        )?;
        say(&format!(
            "{}: best checkpoint P {:.3} AER {:.1} ({secs:.0} s of training)",
            run.label, e.p_mean, e.aer_mean
        ));
        evals.push(e);
    }
    // After the seeds' own evaluations: the first seed's is the ensemble's comparison.
    let ensemble = match group.runs.split_first() {
        Some((first, rest)) if !rest.is_empty() => {
            let members: Vec<&Path> = rest.iter().map(|r| r.dir.as_path()).collect();
            let e = evaluate_ensemble(
                &first.dir,
                &members,
                "best",
                plan.episodes_for(first.cfg.seed),
                plan.threads,
            )?;
            say(&format!(
                "{} {}: the {} seeds as one ensemble, P {:.3} ({} of {} episodes under P {FAILED_BELOW})",
                group.task,
                group.method,
                group.runs.len(),
                e.p_mean,
                e.spread.failed,
                e.spread.episodes
            ));
            Some(EnsembleFigures {
                p_mean: e.p_mean,
                p_first_seed: evals[0].p_mean,
                spread: e.spread,
            })
        }
        _ => None,
    };
    let dirs: Vec<(&Path, Episodes)> = group
        .runs
        .iter()
        .map(|r| (r.dir.as_path(), plan.episodes_for(r.cfg.seed)))
        .collect();
    let snapshots = snapshot_rows::evaluate_row(&dirs, plan.threads);
    let snapshots = match snapshots {
        Ok(Some(s)) => {
            say(&format!(
                "{} {}: each seed's {} snapshots as one policy, P {:.3} ({} of {} episodes under P {FAILED_BELOW})",
                group.task, group.method, s.k, s.p_mean, s.spread.failed, s.spread.episodes
            ));
            Some(s)
        }
        Ok(None) => None,
        // The row stands without them.
        Err(e) => {
            say(&format!(
                "{} {}: snapshots not tabled: {e}",
                group.task, group.method
            ));
            None
        }
    };
    let ps: Vec<f64> = evals.iter().map(|e| e.p_mean).collect();
    let episode_p: Vec<Vec<f64>> = evals
        .iter()
        .map(|e| e.references.p_of(&e.returns))
        .collect();
    let seed_episodes = group
        .runs
        .iter()
        .zip(&evals)
        .map(|(run, e)| SeedEpisodes {
            seed: run.cfg.seed,
            first_env_seed: e.first_seed,
            returns: e.returns.clone(),
        })
        .collect();
    let ci = intervals::interval(&episode_p).unwrap_or(Interval {
        lo: f64::NAN,
        hi: f64::NAN,
    });
    let aers: Vec<f64> = evals.iter().map(|e| e.aer_mean).collect();
    let (p_mean, p_std) = crate::algo::steps::mean_std(&ps);
    let (aer_mean, aer_std) = crate::algo::steps::mean_std(&aers);
    let reached: Vec<(f64, f64)> = reach.iter().flatten().copied().collect();
    let all_reached = !reach.is_empty() && reached.len() == reach.len();
    let refs = evals[0].references;
    let row = ResultRow {
        task: group.task.to_string(),
        method: group.method.to_string(),
        seeds: evals.len(),
        p_mean,
        p_std,
        p_seeds: ps,
        p_lo95: ci.lo,
        p_hi95: ci.hi,
        episode_p,
        seed_episodes,
        p_last: per_seed_curves.iter().filter_map(|c| c.last()).sum::<f64>()
            / per_seed_curves.len().max(1) as f64,
        aer_mean,
        aer_std,
        expert_return: refs.expert,
        random_return: refs.random,
        iterations: group.runs[0].cfg.iterations,
        iterations_to_p09: all_reached
            .then(|| reached.iter().map(|r| r.0).sum::<f64>() / reached.len() as f64),
        env_steps_to_p09: all_reached
            .then(|| reached.iter().map(|r| r.1).sum::<f64>() / reached.len() as f64),
        wall_secs: wall.iter().sum::<f64>() / wall.len().max(1) as f64,
        peak_mb: memory.peak_mb,
        peak_runs_in_process: memory.runs_in_process,
        peak_iterations: (memory.measured, memory.iterations),
        ensemble,
        snapshots,
    };
    let len = per_seed_curves.iter().map(Vec::len).min().unwrap_or(0);
    let mean_curve = (0..len)
        .map(|i| {
            let v =
                per_seed_curves.iter().map(|c| c[i]).sum::<f64>() / per_seed_curves.len() as f64;
            (i as f64, v)
        })
        .collect();
    Ok((
        row,
        (group.task.to_string(), group.method.to_string(), mean_curve),
    ))
}

/// What [`check_same_config`] found in a run directory.
struct StoredRun {
    /// The preset its `config.toml` names.
    preset: String,
    /// Its iterations, where `extend` allowed a run that differs only in fewer of them.
    extend_from: Option<usize>,
}

/// Refuses to resume a run whose stored configuration differs from `asked` (e.g. another
/// `--iterations`): its results would be reported under settings it never ran with; with
/// `extend`, a run that differs only in fewer iterations is accepted, to be extended. The
/// preset's name is not a setting (training never reads it): a run trained under another preset,
/// or under one with `--set`s, that resolved to the same settings is the same run, and is kept
/// (`results.md` names its preset).
///
/// Nor is the label search (`refine.*`) a setting of a BC run: BC learns the expert's own
/// actions and has no labels to refine, so a preset that turns the search on for a task keeps
/// that task's BC runs, nor are the recovery labels (`recovery.*`), which only a run with an
/// inverse model makes, nor where sigma is measured (`pi.sigma_from`), which BC, without M,
/// has none of. Nor is `pi.target_bounds` where the run's expert's actions all lie within
/// the action bounds: BC does not explore, so its targets are those actions, clipped or not.
fn check_same_config(dir: &Path, asked: &Config, extend: bool) -> Result<StoredRun, TrainError> {
    let path = dir.join(files::CONFIG);
    let text = std::fs::read_to_string(&path).map_err(|e| TrainError::file(&path, e))?;
    let mut stored = Config::from_toml(&text, &path.display().to_string())?;
    let preset = std::mem::replace(&mut stored.preset, asked.preset.clone());
    let mut asked = asked.clone();
    // Snapshots change nothing a run computes, only what it keeps: the table evaluates the
    // snapshots each run kept.
    asked.snapshots = stored.snapshots;
    if stored.method == Method::Bc && asked.method == Method::Bc {
        stored.refine = Default::default();
        asked.refine = Default::default();
        stored.recovery = Default::default();
        asked.recovery = Default::default();
        asked.pi.sigma_from = stored.pi.sigma_from;
        if stored.pi.target_bounds != asked.pi.target_bounds
            && expert_actions_within_bounds(dir, &stored.env)?
        {
            asked.pi.target_bounds = stored.pi.target_bounds;
        }
    }
    let asked = &asked;
    if stored == *asked {
        return Ok(StoredRun {
            preset,
            extend_from: None,
        });
    }
    if extend && stored.iterations < asked.iterations {
        let from = stored.iterations;
        let mut longer = stored.clone();
        longer.iterations = asked.iterations;
        if longer == *asked {
            return Ok(StoredRun {
                preset,
                extend_from: Some(from),
            });
        }
    }
    let (a, b) = (stored.settings(), asked.settings());
    let only = |x: &[String], y: &[String]| -> String {
        let v: Vec<&str> = x
            .iter()
            .filter(|l| !y.contains(l))
            .map(String::as_str)
            .collect();
        v.join(", ")
    };
    Err(TrainError::ConfigMismatch {
        dir: dir.display().to_string(),
        stored: only(&a, &b),
        asked: only(&b, &a),
    })
}

/// Whether every action of a run's expert lies within its environment's action bounds. BC does
/// not explore, so its targets are the expert's actions, and whether they are clipped to the
/// bounds (`pi.target_bounds`) changes nothing when they are all inside them: such a BC run is
/// the same run under either setting.
fn expert_actions_within_bounds(dir: &Path, env: &str) -> Result<bool, TrainError> {
    let expert = Dataset::read(&dir.join(files::EXPERT))?;
    let env = envs::make(env)?;
    let space = env.action_space();
    if expert.act_dim != space.dim() {
        return Ok(false);
    }
    Ok(expert
        .actions
        .chunks_exact(expert.act_dim)
        .all(|row| space.contains(row)))
}

/// Where `cilo reproduce` keeps a run: `OUT/runs/TASK/METHOD/seedN`.
fn run_dir(out: &Path, task: &str, method: &str, seed: u64) -> PathBuf {
    out.join("runs")
        .join(task)
        .join(method)
        .join(format!("seed{seed}"))
}

/// The machines and the builds that trained the table's runs, as `machine.json` describes
/// them, each once with the runs it trained (`unknown` for a run from before that file, or
/// from before builds were recorded).
fn machines_and_builds(tabled: &[&RunPlan]) -> (Vec<String>, Vec<(String, Vec<String>)>) {
    let mut machines: Vec<String> = Vec::new();
    let mut builds: Vec<(String, Vec<String>)> = Vec::new();
    for RunPlan { dir, label, .. } in tabled {
        let machine = std::fs::read_to_string(dir.join(files::MACHINE))
            .ok()
            .and_then(|text| serde_json::from_str::<Machine>(&text).ok());
        let described = machine
            .as_ref()
            .map_or_else(|| "unknown".to_string(), Machine::describe);
        if !machines.contains(&described) {
            machines.push(described);
        }
        let build = machine
            .as_ref()
            .map_or("unknown build", Machine::build_label)
            .to_string();
        match builds.iter_mut().find(|(b, _)| *b == build) {
            Some((_, runs)) => runs.push(label.clone()),
            None => builds.push((build, vec![label.clone()])),
        }
    }
    (machines, builds)
}

/// The sentence on the builds that trained the table's runs: the build, or each build with
/// the runs it trained.
fn builds_sentence(builds: &[(String, Vec<String>)]) -> String {
    match builds {
        [] => String::new(),
        [(build, _)] => format!("Built from: {build}.\n\n"),
        _ => format!(
            "Built from several builds, which may round differently (a change in the code can change the arithmetic), so their rows are not what one build would give: {}.\n\n",
            builds
                .iter()
                .map(|(b, runs)| format!("{b} ({})", runs.join(", ")))
                .collect::<Vec<_>>()
                .join("; ")
        ),
    }
}

/// The tabled runs whose settings were changed on resume, as `TASK METHOD seed N (from
/// iteration I: key = old -> new, ...)`, from their `config-changes.log`.
fn amended_runs(tabled: &[&RunPlan]) -> Vec<String> {
    tabled
        .iter()
        .filter_map(|r| {
            let log = std::fs::read_to_string(r.dir.join(files::CONFIG_CHANGES)).ok()?;
            let lines: Vec<&str> = log
                .lines()
                .map(str::trim)
                .filter(|l| !l.is_empty())
                .collect();
            (!lines.is_empty()).then(|| format!("{} ({})", r.label, lines.join(", ")))
        })
        .collect()
}

/// The tabled runs trained under another preset's name, as `TASK METHOD seed N (preset)`.
fn other_presets(tabled: &[&RunPlan]) -> Vec<String> {
    tabled
        .iter()
        .filter_map(|r| Some(format!("{} (`{}`)", r.label, r.other_preset.as_ref()?)))
        .collect()
}

fn write_results(
    out: &Path,
    plan: &Plan,
    rows: &[ResultRow],
    curves: &Curves,
    tabled: &[&RunPlan],
    unfinished: &[String],
    agents: &[AgentRow],
) -> Result<(), TrainError> {
    let opt = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{x:.0}"));
    let mut csv = String::from(
        "task,method,seeds,p_mean,p_std,p_last,aer_mean,aer_std,expert_return,random_return,iterations,iterations_to_p09,env_steps_to_p09,wall_secs,peak_mb,peak_runs_in_process,peak_iterations_recorded,p_lo95,p_hi95,p_seeds,cilo_minus_this,cilo_minus_this_lo95,cilo_minus_this_hi95,p_episode_median,episodes_failed,episodes,p_ensemble,p_ensemble_episode_median,ensemble_episodes_failed,ensemble_episodes,p_first_seed,snapshots,p_snapshots,p_snapshots_std,p_snapshots_lo95,p_snapshots_hi95,cilo_minus_this_paired_lo95,cilo_minus_this_paired_hi95\n",
    );
    let settings = if plan.overrides.is_empty() {
        "none".to_string()
    } else {
        plan.overrides
            .iter()
            .map(|o| format!("`{o}`"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let mut md = format!(
        "Preset `{}`; settings changed from it: {settings}. Each run's `config.toml` holds all of them. {} of each task and method.\n\n",
        plan.preset,
        seeds_named(&plan.seeds),
    );
    let (offset, stride) = (
        EVAL_SEED_OFFSET.trailing_zeros(),
        DISJOINT_EPISODE_STRIDE.trailing_zeros(),
    );
    md.push_str(&if plan.disjoint_episodes {
        format!(
            "Each seed's best checkpoint is evaluated on {} episodes of its own (`--disjoint-episodes`): seed s's start from environment seed 2^{offset} + s x 2^{stride}, so no two seeds share a start state; every method of a seed plays the same episodes.\n\n",
            plan.eval_episodes
        )
    } else {
        format!(
            "Each seed's best checkpoint is evaluated on {} episodes from environment seed 2^{offset} + s (seed s's, as `cilo eval` plays them): neighbouring seeds share all but one start state (`--disjoint-episodes` gives each seed its own); every method of a seed plays the same episodes.\n\n",
            plan.eval_episodes
        )
    });
    if !unfinished.is_empty() {
        md.push_str(&format!(
            "Tabled with `--table-only`; not trained or not finished, so not in the table: {}.\n\n",
            unfinished.join(", ")
        ));
    }
    let amended = amended_runs(tabled);
    if !amended.is_empty() {
        md.push_str(&format!(
            "Changed when a run was resumed (settings, machine or build, from each run's `config-changes.log`), so these runs are not what a fresh directory would give: {}.\n\n",
            amended.join("; ")
        ));
    }
    let others = other_presets(tabled);
    if !others.is_empty() {
        md.push_str(&format!(
            "Trained under another preset with these same settings (each run's `config.toml` names its own): {}.\n\n",
            others.join(", ")
        ));
    }
    let (machines, builds) = machines_and_builds(tabled);
    md.push_str(&format!(
        "Trained on: {}. The same seed repeats a run bit for bit on a CPU with the same SIMD features, by the same build (each run's `machine.json`).\n\n",
        machines.join("; ")
    ));
    md.push_str(&builds_sentence(&builds));
    md.push_str(
        "Peak memory: the largest peak resident memory that a row's seeds record in their `metrics.csv` (`peak_mb`), that of the process that trained them; where it trained several runs at once (`runs_in_process`), theirs together.\n\nEvery +- is the standard deviation over seeds with divisor n (numpy's default; over 3 seeds the sample standard deviation, divisor n - 1, is 1.22 times larger).\n\n",
    );
    md.push_str(
        "| task | method | seeds | P, best checkpoint (mean +- std over seeds) | AER | P, last iteration | expert / random return | iterations | iterations (env steps) to P >= 0.9 | wall time per run | peak memory |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    let against = against_cilo(rows);
    for (r, vs) in rows.iter().zip(&against) {
        let spread = r.episode_spread();
        let vs_cells = vs.map_or(",,".to_string(), |c| {
            format!("{:.4},{:.4},{:.4}", c.diff, c.interval.lo, c.interval.hi)
        });
        let ensemble_cells = r.ensemble.map_or(",,,,".to_string(), |e| {
            format!(
                "{:.4},{:.4},{},{},{:.4}",
                e.p_mean, e.spread.p_median, e.spread.failed, e.spread.episodes, e.p_first_seed
            )
        });
        let paired_cells = vs
            .and_then(|c| c.paired)
            .map_or(",".to_string(), |p| format!("{:.4},{:.4}", p.lo, p.hi));
        csv.push_str(&format!(
            "{},{},{},{:.4},{:.4},{:.4},{:.2},{:.2},{:.2},{:.2},{},{},{},{:.1},{},{},{},{:.4},{:.4},{},{},{:.4},{},{},{},{},{}\n",
            r.task,
            r.method,
            r.seeds,
            r.p_mean,
            r.p_std,
            r.p_last,
            r.aer_mean,
            r.aer_std,
            r.expert_return,
            r.random_return,
            r.iterations,
            r.iterations_to_p09
                .map_or(String::new(), |x| format!("{x:.1}")),
            r.env_steps_to_p09
                .map_or(String::new(), |x| format!("{x:.0}")),
            r.wall_secs,
            if r.peak_mb.is_finite() {
                format!("{:.0}", r.peak_mb)
            } else {
                String::new()
            },
            r.peak_runs_in_process,
            r.peak_iterations.0,
            r.p_lo95,
            r.p_hi95,
            r.p_seeds
                .iter()
                .map(|p| format!("{p:.4}"))
                .collect::<Vec<_>>()
                .join(";"),
            vs_cells,
            spread.p_median,
            spread.failed,
            spread.episodes,
            ensemble_cells,
            snapshot_rows::csv_cells(r),
            paired_cells
        ));
        md.push_str(&format!(
            "| {} | {} | {} | {:.3} +- {:.3} | {:.1} +- {:.1} | {:.3} | {:.1} / {:.1} | {} | {} ({}) | {:.0} s | {} |\n",
            r.task,
            r.method,
            r.seeds,
            r.p_mean,
            r.p_std,
            r.aer_mean,
            r.aer_std,
            r.p_last,
            r.expert_return,
            r.random_return,
            r.iterations,
            opt(r.iterations_to_p09),
            opt(r.env_steps_to_p09),
            r.wall_secs,
            memory_cell(r)
        ));
    }
    md.push_str(&uncertainty_section(rows, &against));
    md.push_str(&ensemble_section(rows));
    md.push_str(&snapshot_rows::section(rows));
    md.push_str(&expert_agents::section(agents, rows));
    let w = |name: &str, text: &str| {
        crate::run::atomic::write_atomic(&out.join(name), text.as_bytes())
            .map_err(|e| TrainError::file(out, e))
    };
    w("results.csv", &csv)?;
    w(episodes_file::FILE, &episodes_file::csv(rows, agents))?;
    let agents_csv = out.join(expert_agents::CSV_FILE);
    if agents.is_empty() {
        // A table of agents from an earlier invocation would not match this one's results.
        if agents_csv.exists() && plan.expert_agents.is_none() {
            std::fs::remove_file(&agents_csv).map_err(|e| TrainError::file(&agents_csv, e))?;
        }
    } else {
        w(expert_agents::CSV_FILE, &expert_agents::csv(agents, rows))?;
    }
    w("results.md", &md)?;
    let mut tasks: Vec<&str> = curves.iter().map(|c| c.0.as_str()).collect();
    tasks.dedup();
    let titles: Vec<String> = tasks
        .iter()
        .map(|t| format!("{t}: P over iterations (mean over seeds)"))
        .collect();
    let panels: Vec<Panel> = tasks
        .iter()
        .zip(&titles)
        .map(|(t, title)| Panel {
            title,
            y_label: "P",
            curves: curves
                .iter()
                .filter(|c| c.0 == *t)
                .map(|c| Curve {
                    label: &c.1,
                    points: &c.2,
                    // A method keeps its colour in every panel, whichever methods a task has.
                    color: plan.methods.iter().position(|m| *m == c.1).unwrap_or(0),
                })
                .collect(),
        })
        .collect();
    draw_png(&out.join("curves.png"), &panels).map_err(TrainError::Plot)
}

/// A row's P against the CILO row of its task: `CILO - this`, with its 95% interval.
#[derive(Debug, Clone, Copy)]
struct AgainstCilo {
    diff: f64,
    interval: Interval,
    /// The paired interval, episode by episode, where both rows' seeds played the same start
    /// states (within one reproduction they do, but for rows whose seeds differ).
    paired: Option<Interval>,
}

/// For each row other than a CILO one, CILO's mean P minus the row's, where the table has a
/// CILO row of the same task with episodes to resample.
fn against_cilo(rows: &[ResultRow]) -> Vec<Option<AgainstCilo>> {
    rows.iter()
        .map(|r| {
            if r.method == "cilo" {
                return None;
            }
            let cilo = rows
                .iter()
                .find(|c| c.task == r.task && c.method == "cilo")?;
            let interval = difference_interval(&cilo.episode_p, &r.episode_p)?;
            Some(AgainstCilo {
                diff: cilo.p_mean - r.p_mean,
                interval,
                paired: episodes_file::paired_interval(
                    (&cilo.seed_episodes, &cilo.episode_p),
                    (&r.seed_episodes, &r.episode_p),
                ),
            })
        })
        .collect()
}

/// The part of `results.md` that says how sure each row is: each seed's P, the row's 95%
/// interval, its median episode and its episodes under [`FAILED_BELOW`], and where CILO stands
/// against each other method of its task.
fn uncertainty_section(rows: &[ResultRow], against: &[Option<AgainstCilo>]) -> String {
    let mut md = format!(
        "\n**How sure each row is.** A 95% interval of the row's P from a two-level bootstrap ({} draws, fixed seed): the seeds drawn with replacement, then each drawn seed's evaluation episodes. With 3 seeds it is a rough measure, not a test. Against the expert: above or below where the interval leaves out P 1.0, level where it holds it. The median episode and the episodes under P {} (all seeds' together) tell a row whose every episode is a little short from one where a few go wrong.\n\n| task | method | P of each seed | P, 95% interval | against the expert | median episode P | episodes under P {} |\n|---|---|---|---|---|---|---|\n",
        intervals::RESAMPLES,
        FAILED_BELOW,
        FAILED_BELOW
    );
    for r in rows {
        let spread = r.episode_spread();
        let seeds = r
            .p_seeds
            .iter()
            .map(|p| format!("{p:.3}"))
            .collect::<Vec<_>>()
            .join(", ");
        let against_expert = Interval {
            lo: r.p_lo95 - 1.0,
            hi: r.p_hi95 - 1.0,
        };
        let expert = match Verdict::of(against_expert) {
            Verdict::Ahead => "above",
            Verdict::Behind => "below",
            Verdict::NotSeparated => "level",
        };
        md.push_str(&format!(
            "| {} | {} | {seeds} | [{:.3}, {:.3}] | {expert} | {:.3} | {} of {} |\n",
            r.task, r.method, r.p_lo95, r.p_hi95, spread.p_median, spread.failed, spread.episodes
        ));
    }
    let pairs: Vec<(&ResultRow, &AgainstCilo)> = rows
        .iter()
        .zip(against)
        .filter_map(|(r, a)| a.as_ref().map(|a| (r, a)))
        .collect();
    if !pairs.is_empty() {
        md.push_str(
            "\n**CILO against the other methods.** CILO's P minus the method's, both rows resampled as above, independently: ahead or behind where the 95% interval of the difference leaves out zero, not separated where it holds it. Every method of a seed plays the same start states, so the paired interval resamples the seeds and then episode indices, each drawn index taking both rows' episode from that start state: how hard a start state is cancels out, and what is left is the methods' difference (`-` where the rows' seeds differ).\n\n| task | method | CILO - method | 95% interval | CILO is | paired 95% interval | CILO is, paired |\n|---|---|---|---|---|---|---|\n",
        );
        for (r, a) in pairs {
            let (paired, paired_word) = a.paired.map_or(("-".to_string(), "-"), |p| {
                (
                    format!("[{:+.3}, {:+.3}]", p.lo, p.hi),
                    Verdict::of(p).word(),
                )
            });
            md.push_str(&format!(
                "| {} | {} | {:+.3} | [{:+.3}, {:+.3}] | {} | {paired} | {paired_word} |\n",
                r.task,
                r.method,
                a.diff,
                a.interval.lo,
                a.interval.hi,
                Verdict::of(a.interval).word()
            ));
        }
    }
    md
}

/// The part of `results.md` that says how each row's seeds do as one ensemble; empty when no
/// row has two seeds.
fn ensemble_section(rows: &[ResultRow]) -> String {
    let with: Vec<(&ResultRow, &EnsembleFigures)> = rows
        .iter()
        .filter_map(|r| r.ensemble.as_ref().map(|e| (r, e)))
        .collect();
    if with.is_empty() {
        return String::new();
    }
    let mut md = format!(
        "\n**The seeds as one policy.** Each row's best checkpoints acting together, with the mean of the actions each would take at every state, on the first seed's evaluation episodes, next to the first seed alone on those same episodes: one policy that cost all the seeds' training, so not a row of the table above. Above the first seed alone, the seeds' errors partly cancel; averaging also shrinks the actions, which can cost a gait as well as steady it.\n\n| task | method | seeds | P of the first seed alone | P of the ensemble | median episode P | episodes under P {FAILED_BELOW} |\n|---|---|---|---|---|---|---|\n"
    );
    for (r, e) in with {
        md.push_str(&format!(
            "| {} | {} | {} | {:.3} | {:.3} | {:.3} | {} of {} |\n",
            r.task,
            r.method,
            r.seeds,
            e.p_first_seed,
            e.p_mean,
            e.spread.p_median,
            e.spread.failed,
            e.spread.episodes
        ));
    }
    md
}

/// What the rows of some runs' `metrics.csv` say of their memory.
#[derive(Debug)]
struct Memory {
    /// The largest peak recorded (NaN: none).
    peak_mb: f64,
    /// The most runs that shared a process while a peak was recorded.
    runs_in_process: usize,
    /// Rows that recorded a peak.
    measured: usize,
    /// All rows.
    iterations: usize,
}

impl Default for Memory {
    fn default() -> Memory {
        Memory {
            peak_mb: f64::NAN,
            runs_in_process: 0,
            measured: 0,
            iterations: 0,
        }
    }
}

impl Memory {
    fn add(&mut self, rows: &[IterationMetrics]) {
        self.iterations += rows.len();
        for r in rows.iter().filter(|r| r.peak_mb.is_finite()) {
            self.measured += 1;
            self.peak_mb = self.peak_mb.max(r.peak_mb);
            self.runs_in_process = self.runs_in_process.max(r.runs_in_process);
        }
    }
}

/// A row's peak memory as `results.md` shows it: what it is, and what it is not (shared with
/// other runs of its process, or recorded on only some of its iterations).
fn memory_cell(r: &ResultRow) -> String {
    let (measured, all) = r.peak_iterations;
    if measured == 0 {
        return "- (not recorded: trained before cilo recorded it)".to_string();
    }
    let mut notes = Vec::new();
    if r.peak_runs_in_process > 1 {
        notes.push(format!("{} runs in one process", r.peak_runs_in_process));
    }
    if measured < all {
        notes.push(format!("recorded on {measured} of {all} iterations"));
    }
    if notes.is_empty() {
        format!("{:.0} MB", r.peak_mb)
    } else {
        format!("{:.0} MB ({})", r.peak_mb, notes.join("; "))
    }
}

/// The seeds of a plan as the table names them: "Seed 4" for one, "Seeds 0 to 2" for more.
fn seeds_named(seeds: &std::ops::Range<u64>) -> String {
    match seeds.end.saturating_sub(seeds.start) {
        1 => format!("Seed {}", seeds.start),
        _ => format!("Seeds {} to {}", seeds.start, seeds.end.saturating_sub(1)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_seed_is_named_alone_and_several_by_their_first_and_last() {
        assert_eq!(seeds_named(&(2..3)), "Seed 2");
        assert_eq!(seeds_named(&(0..3)), "Seeds 0 to 2");
        assert_eq!(seeds_named(&(1..3)), "Seeds 1 to 2");
    }

    fn row(peak_mb: f64, runs: usize, measured: usize, all: usize) -> ResultRow {
        ResultRow {
            task: "Hopper-v5".into(),
            method: "cilo".into(),
            seeds: 3,
            p_mean: 1.0,
            p_std: 0.0,
            p_seeds: vec![1.0; 3],
            p_lo95: 1.0,
            p_hi95: 1.0,
            episode_p: vec![vec![1.0; 4]; 3],
            seed_episodes: Vec::new(),
            p_last: 1.0,
            aer_mean: 1.0,
            aer_std: 0.0,
            expert_return: 1.0,
            random_return: 0.0,
            iterations: 10,
            iterations_to_p09: None,
            env_steps_to_p09: None,
            wall_secs: 1.0,
            peak_mb,
            peak_runs_in_process: runs,
            peak_iterations: (measured, all),
            ensemble: None,
            snapshots: None,
        }
    }

    #[test]
    fn the_snapshots_section_tables_each_row_that_kept_them_and_cilo_against_the_others() {
        let with = |method: &str, seeds: [f64; 2]| {
            let mut r = row(1.0, 1, 1, 1);
            r.method = method.into();
            r.snapshots = (method != "bco").then(|| {
                let episode_p: Vec<Vec<f64>> = seeds
                    .iter()
                    .map(|&c| (0..50).map(|i| c - 0.02 + 0.04 * i as f64 / 49.0).collect())
                    .collect();
                SnapshotFigures {
                    k: 5,
                    p_seeds: seeds.to_vec(),
                    p_mean: (seeds[0] + seeds[1]) / 2.0,
                    p_std: (seeds[0] - seeds[1]).abs() / 2.0,
                    p_lo95: seeds[0].min(seeds[1]),
                    p_hi95: seeds[0].max(seeds[1]),
                    spread: EpisodeSpread::of(&episode_p.concat()),
                    episode_p,
                }
            });
            r
        };
        let rows = vec![
            with("cilo", [0.97, 0.99]),
            with("bc", [0.90, 0.92]),
            with("bco", [0.5, 0.5]),
        ];
        let md = snapshot_rows::section(&rows);
        assert!(md.contains("| Hopper-v5 | cilo | 3 | 5 | 1.000 +- 0.000 | 0.980 +- 0.010 | 0.970, 0.990 | [0.970, 0.990] |"), "{md}");
        assert!(
            md.contains("| Hopper-v5 | bc | +0.070 |") && md.contains("| ahead |"),
            "{md}"
        );
        assert!(
            !md.contains("| bco |"),
            "a row without snapshots is left out: {md}"
        );
        assert_eq!(
            snapshot_rows::csv_cells(&rows[0]),
            "5,0.9800,0.0100,0.9700,0.9900"
        );
        assert_eq!(snapshot_rows::csv_cells(&rows[2]), ",,,,");
        assert_eq!(snapshot_rows::section(&rows[2..]), "");
    }

    #[test]
    fn cilo_is_compared_with_each_other_method_of_its_task_only() {
        let with = |task: &str, method: &str, p: [f64; 3]| {
            let mut r = row(1.0, 1, 1, 1);
            r.task = task.into();
            r.method = method.into();
            r.p_seeds = p.to_vec();
            r.p_mean = p.iter().sum::<f64>() / 3.0;
            // Each seed's 50 episodes spread evenly over its P +- 0.05.
            r.episode_p = p
                .iter()
                .map(|&c| (0..50).map(|i| c - 0.05 + 0.1 * i as f64 / 49.0).collect())
                .collect();
            r.seed_episodes = (0..3)
                .map(|s| SeedEpisodes {
                    seed: s,
                    first_env_seed: (1 << 40) + s,
                    returns: vec![0.0; 50],
                })
                .collect();
            r
        };
        let mut rows = vec![
            with("Hopper-v5", "cilo", [0.99, 1.0, 0.995]),
            with("Hopper-v5", "bc", [0.80, 0.81, 0.79]),
            with("Hopper-v5", "bco", [0.95, 1.05, 1.0]),
            with("Ant-v5", "bc", [0.5, 0.5, 0.5]),
            with("Hopper-v5", "cilo-no-d", [0.985, 0.995, 0.99]),
        ];
        // cilo-no-d's seed 2 played other start states: no paired interval.
        rows[4].seed_episodes[2].first_env_seed += 7;
        let a = against_cilo(&rows);
        // Paired, each seed's episodes are its P's difference apart (0.19, 0.19, 0.205): only
        // the draw of seeds is left.
        let p = a[1]
            .unwrap()
            .paired
            .expect("the same seeds and start states");
        assert!(
            p.lo >= 0.19 - 1e-9 && p.hi <= 0.205 + 1e-9 && p.lo < p.hi,
            "{p:?}"
        );
        // Against BCO the episodes' own spread cancels: only the seeds' differences are left.
        let p = a[2].unwrap().paired.unwrap();
        let unpaired = a[2].unwrap().interval;
        assert!(
            p.hi - p.lo < unpaired.hi - unpaired.lo,
            "{p:?} {unpaired:?}"
        );
        assert!(a[4].unwrap().paired.is_none());
        assert!(a[0].is_none() && a[3].is_none(), "no CILO row for Ant");
        let bc = a[1].unwrap();
        assert!((bc.diff - 0.195).abs() < 1e-9, "{bc:?}");
        assert_eq!(Verdict::of(bc.interval), Verdict::Ahead);
        assert_eq!(Verdict::of(a[2].unwrap().interval), Verdict::NotSeparated);
        let md = uncertainty_section(&rows, &a);
        assert!(md.contains("| Hopper-v5 | bc | +0.195 |"), "{md}");
        assert!(
            md.contains("| ahead |") && md.contains("| not separated |"),
            "{md}"
        );
        assert!(
            md.contains("| Hopper-v5 | cilo | 0.990, 1.000, 0.995 |"),
            "{md}"
        );
        // The rows' intervals are the helper's [1, 1]: level with the expert.
        assert!(md.contains("| [1.000, 1.000] | level |"), "{md}");
        assert!(!md.contains("| Ant-v5 | bc | +"), "{md}");
    }

    #[test]
    fn a_rows_spread_is_over_all_its_seeds_episodes() {
        let mut r = row(1.0, 1, 1, 1);
        r.seeds = 2;
        r.p_seeds = vec![0.727, 0.96];
        r.episode_p = vec![vec![1.0, 0.2, 0.98], vec![0.96]];
        let spread = r.episode_spread();
        assert!((spread.p_median - 0.97).abs() < 1e-12, "{spread:?}");
        assert_eq!((spread.failed, spread.episodes), (1, 4));
        let md = uncertainty_section(&[r], &[None]);
        assert!(md.contains("| level | 0.970 | 1 of 4 |"), "{md}");
    }

    #[test]
    fn a_peak_says_when_it_was_shared_or_recorded_on_part_of_the_runs() {
        assert_eq!(memory_cell(&row(216.4, 1, 30, 30)), "216 MB");
        assert_eq!(
            memory_cell(&row(424.0, 2, 30, 30)),
            "424 MB (2 runs in one process)"
        );
        assert_eq!(
            memory_cell(&row(221.0, 1, 10, 30)),
            "221 MB (recorded on 10 of 30 iterations)"
        );
        assert_eq!(
            memory_cell(&row(f64::NAN, 0, 0, 30)),
            "- (not recorded: trained before cilo recorded it)"
        );
    }

    #[test]
    fn the_peak_of_some_runs_is_the_largest_their_rows_record() {
        let rows = |peaks: &[f64], runs: usize| -> Vec<IterationMetrics> {
            peaks
                .iter()
                .enumerate()
                .map(|(iteration, &peak_mb)| IterationMetrics {
                    iteration,
                    peak_mb,
                    runs_in_process: if peak_mb.is_nan() { 0 } else { runs },
                    ..Default::default()
                })
                .collect()
        };
        let mut m = Memory::default();
        m.add(&rows(&[f64::NAN, 100.0, 150.0], 1));
        m.add(&rows(&[120.0, 130.0], 2));
        assert_eq!(
            (m.peak_mb, m.runs_in_process, m.measured, m.iterations),
            (150.0, 2, 4, 5)
        );
    }
}
