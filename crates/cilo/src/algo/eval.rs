//! `cilo eval`: a trained policy's P and AER over fresh episodes.

use std::path::Path;

use serde::Serialize;

use super::episode_parts::{episode_parts, EpisodePart};
use super::rollout::{rollout, RolloutError};
use super::state;
use super::state_distance;
use super::steps::{mean_std, performance};
use super::trainer::{build_policies, files, open_run, read_run_config, References};
use super::transitions::Normaliser;
use super::TrainError;
use crate::nn::{FastPredictor, Model, NnError, Precision};
use envs::VecEnv;

/// Added to a run's seed, the environment seed of its first evaluation episode, unless asked
/// otherwise ([`Episodes::first_seed`]). Training's rollouts and selection episodes reset
/// from seeds drawn by a generator keyed by the run's seed and iteration, so (but for a 64-bit
/// collision) these episodes are none of theirs.
pub const EVAL_SEED_OFFSET: u64 = 1 << 40;

/// The environment copies an evaluation plays its episodes in: episode `k` in copy `k mod
/// 50` (of `min(episodes, 50)`), whose first episode is reset with the evaluation's first seed
/// plus `k` and whose later ones continue its generator.
pub const EVAL_COPIES: usize = 50;

/// Which fresh episodes an evaluation plays: how many, and from which environment seed. Episode
/// `k` of the first 50 (one per environment copy) is reset with seed `first + k`; episodes past
/// 50 restart the copies without a new seed, continuing each copy's own generator.
///
/// A plain count (`Episodes::from(50)`) plays the run's own episodes, from seed `run seed +`
/// [`EVAL_SEED_OFFSET`]: what `cilo reproduce` scores. Runs whose seeds are neighbours then
/// share all but one of those start states; [`Episodes::first_seed`] picks a disjoint set.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Episodes {
    /// How many episodes (at least 1).
    pub count: usize,
    /// The seed of the first episode; `None`: the run's seed + [`EVAL_SEED_OFFSET`].
    pub first_seed: Option<u64>,
}

impl Episodes {
    /// `count` episodes from environment seed `first` on.
    pub fn from_seed(count: usize, first: u64) -> Self {
        Episodes {
            count,
            first_seed: Some(first),
        }
    }

    /// The seed of the first episode for a run of seed `run_seed`.
    pub fn first_for(&self, run_seed: u64) -> u64 {
        self.first_seed
            .unwrap_or_else(|| run_seed.wrapping_add(EVAL_SEED_OFFSET))
    }
}

impl From<usize> for Episodes {
    /// The run's own `count` episodes (from its seed + [`EVAL_SEED_OFFSET`]).
    fn from(count: usize) -> Self {
        Episodes {
            count,
            first_seed: None,
        }
    }
}

/// What `cilo eval` reports.
#[derive(Debug, Clone, Serialize)]
pub struct Evaluation {
    /// The checkpoint evaluated (`best`, `last` or a snapshot's `top/iter-NNNN`).
    pub checkpoint: String,
    /// The iteration it was saved at (iterations completed).
    pub iteration: usize,
    /// Episodes rolled out.
    pub episodes: usize,
    /// The environment seed of the first episode (episode `k` of the first 50: this + `k`).
    pub first_seed: u64,
    /// Mean P.
    pub p_mean: f64,
    /// Standard deviation of P.
    pub p_std: f64,
    /// Average episodic return.
    pub aer_mean: f64,
    /// Standard deviation of the returns.
    pub aer_std: f64,
    /// Mean P of the ten best episodes (as the authors report).
    pub p_top10_mean: f64,
    /// Standard deviation of P over the ten best episodes.
    pub p_top10_std: f64,
    /// AER of the ten best episodes.
    pub aer_top10_mean: f64,
    /// Every episode's return, in episode order (the seeds' order).
    pub returns: Vec<f64>,
    /// The typical episode's P and how many went wrong: what the mean alone hides.
    pub spread: EpisodeSpread,
    /// Where in the episode the return is earned: by part of the time limit, for the episodes
    /// that went wrong, the others and the expert's.
    pub parts: Vec<EpisodePart>,
    /// Mean episode length, steps.
    pub len_mean: f64,
    /// Episodes that ended by the task's rule (a fall) before the time limit.
    pub terminated: usize,
    /// Where the return comes from: each of the task's reward terms (Gymnasium's `info` keys,
    /// costs negative) summed over an episode, mean and standard deviation over the episodes.
    pub reward_terms: Vec<TermSummary>,
    /// How hard pi pushes on each action dimension: the root mean square of its (clipped)
    /// actions over every step of the episodes. With the expert's below, where a control cost
    /// (`reward_ctrl`) differs from the expert's, this says on which joints.
    pub action_rms: Vec<f64>,
    /// The same of the run's expert actions (clipped to the bounds, as stepping them does).
    pub expert_action_rms: Vec<f64>,
    /// The references used.
    pub references: References,
    /// How pi's weights were stored for the rollouts: `f32` (as trained), `f16` or `bf16` (the
    /// low-latency predictor of `nn::latency`).
    pub precision: String,
    /// How far pi's states are from the expert's: each visited state's distance to the nearest
    /// expert state, as a root mean square per dimension in the run's normalised units (the
    /// standard deviations of the random pool's and the expert's states; raw units where
    /// `normalise_states` is off).
    pub state_distance: DistanceSummary,
    /// The same of each expert state to the nearest state of the expert's other episodes: how
    /// far apart the expert's own episodes are (`None` with a single episode).
    pub expert_state_distance: Option<DistanceSummary>,
    /// The other runs whose policies acted with this one as an ensemble (the mean of their
    /// actions, [`evaluate_ensemble`]); empty for a policy alone.
    pub members: Vec<MemberInfo>,
    /// How many policy networks acted: 1 for a run with one pi alone, or one network of
    /// several alone ([`Play::network`]); a run of `pi.members` counts each of its networks,
    /// as does each member run of an ensemble (where a run weighs as one whatever its
    /// networks).
    pub networks: usize,
    /// The factor pi's actions were multiplied by before the clip ([`Play::action_scale`]):
    /// 1.0 for the policy as trained.
    pub action_scale: f64,
    /// The one network (0-based) of a run of several (`pi.members`) that acted alone
    /// ([`Play::network`]); `None` for the policy as trained.
    pub network_alone: Option<usize>,
}

/// One other run of an ensemble that [`evaluate_ensemble`] evaluated.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MemberInfo {
    /// The run directory.
    pub dir: String,
    /// Its checkpoint (`best`, `last`, or a snapshot's `top/iter-NNNN`).
    pub checkpoint: String,
    /// The iteration its checkpoint was saved at (iterations completed).
    pub iteration: usize,
}

/// Episodes scoring a P under this went wrong (a fall, a stall, a launch that failed), not
/// merely ran slower than the expert.
pub const FAILED_BELOW: f64 = 0.5;

/// How the episodes' P spread: the median episode, and the episodes under [`FAILED_BELOW`]. A
/// mean P of 0.9 can be every episode at 0.9 or one in ten failing; these tell which.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct EpisodeSpread {
    /// Median P over the episodes (the mean of the middle two for an even count; NaN for none).
    pub p_median: f64,
    /// Episodes whose P is under [`FAILED_BELOW`].
    pub failed: usize,
    /// Episodes.
    pub episodes: usize,
}

impl EpisodeSpread {
    /// The spread of the episodes' P values `p`, in any order.
    pub fn of(p: &[f64]) -> Self {
        let mut sorted = p.to_vec();
        sorted.sort_by(f64::total_cmp);
        EpisodeSpread {
            p_median: median(&sorted),
            failed: sorted.iter().filter(|&&x| x < FAILED_BELOW).count(),
            episodes: sorted.len(),
        }
    }
}

/// Mean and quantiles of distances to the expert's states ([`state_distance::nearest_distances`]).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DistanceSummary {
    /// Mean.
    pub mean: f64,
    /// Median.
    pub median: f64,
    /// 90% quantile.
    pub p90: f64,
}

impl DistanceSummary {
    /// The summary of `v` (zeros when empty).
    fn of(mut v: Vec<f64>) -> Self {
        if v.is_empty() {
            return DistanceSummary {
                mean: 0.0,
                median: 0.0,
                p90: 0.0,
            };
        }
        v.sort_by(f64::total_cmp);
        DistanceSummary {
            mean: v.iter().sum::<f64>() / v.len() as f64,
            median: quantile(&v, 0.5),
            p90: quantile(&v, 0.9),
        }
    }
}

/// The median of `sorted` (ascending): its middle entry, or the mean of the middle two for an
/// even count; NaN when empty.
pub fn median(sorted: &[f64]) -> f64 {
    let n = sorted.len();
    match n {
        0 => f64::NAN,
        _ if n % 2 == 1 => sorted[n / 2],
        _ => 0.5 * (sorted[n / 2 - 1] + sorted[n / 2]),
    }
}

/// The `q` quantile (0 to 1) of `sorted` (ascending, not empty): its entry nearest to rank
/// `q (n - 1)`.
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

/// One reward term over the evaluation's episodes.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TermSummary {
    /// Gymnasium's `info` key (`reward_forward`, `reward_ctrl`, `reward_contact`,
    /// `reward_survive`, ...).
    pub name: String,
    /// Mean over episodes of the term's sum over the episode.
    pub mean: f64,
    /// Standard deviation over episodes.
    pub std: f64,
}

/// Each reward term's per-episode sum, summarised over `episodes`, in the task's order.
pub fn term_summaries(episodes: &[super::rollout::Episode]) -> Vec<TermSummary> {
    let mut names: Vec<&str> = Vec::new();
    for e in episodes {
        for (name, _) in &e.terms {
            if !names.contains(name) {
                names.push(name);
            }
        }
    }
    names
        .into_iter()
        .map(|name| {
            let sums: Vec<f64> = episodes
                .iter()
                .map(|e| {
                    e.terms
                        .iter()
                        .find(|(n, _)| *n == name)
                        .map_or(0.0, |(_, v)| *v)
                })
                .collect();
            let (mean, std) = mean_std(&sums);
            TermSummary {
                name: name.to_string(),
                mean,
                std,
            }
        })
        .collect()
}

/// The root mean square of each column of `rows` (`a` columns); zeros for no rows.
pub fn action_rms(rows: &[f64], a: usize) -> Vec<f64> {
    let n = rows.len() / a.max(1);
    let mut sums = vec![0.0; a];
    for row in rows.chunks_exact(a) {
        for (s, x) in sums.iter_mut().zip(row) {
            *s += x * x;
        }
    }
    sums.iter()
        .map(|s| if n == 0 { 0.0 } else { (s / n as f64).sqrt() })
        .collect()
}

/// Evaluates the `which` checkpoint (`best`, `last` or a snapshot's `top/iter-NNNN`) of the run
/// in `dir` on `episodes` fresh episodes (a count: the run's own, from its seed +
/// [`EVAL_SEED_OFFSET`]; or an [`Episodes`] with its own first seed), on `threads` threads.
/// A run of several policy networks (`pi.members`) acts with the mean of their clipped actions.
pub fn evaluate(
    dir: &Path,
    which: &str,
    episodes: impl Into<Episodes>,
    threads: usize,
) -> Result<Evaluation, TrainError> {
    evaluate_at(dir, which, episodes, threads, None)
}

/// [`evaluate`] with pi run by the low-latency single-state predictor with its weights stored in
/// `precision` (`None`: the network as trained, in f32). It shows what f16 or bf16 weights do
/// to P before a policy is deployed that way.
pub fn evaluate_at(
    dir: &Path,
    which: &str,
    episodes: impl Into<Episodes>,
    threads: usize,
    precision: Option<Precision>,
) -> Result<Evaluation, TrainError> {
    let play = Play {
        precision,
        ..Play::default()
    };
    evaluate_play(dir, which, episodes, threads, play)
}

/// How the run's own pi plays in [`evaluate_play`]: as trained (the default), or one of the
/// variants `cilo eval` offers as diagnostics, which can be combined.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Play {
    /// pi run by the low-latency single-state predictor with its weights stored in this
    /// precision ([`evaluate_at`]); `None`: the network as trained, in f32.
    pub precision: Option<Precision>,
    /// pi's actions multiplied by this before they are clipped to the action box: a
    /// diagnostic, not the trained policy. Where pi's actions are a little smaller than the
    /// expert's, it tells whether their size is what holds the return back. 1.0 as trained; it
    /// must pass [`check_action_scale`].
    pub action_scale: f64,
    /// Of a run of several policy networks (`pi.members`), the one (0-based) that acts alone,
    /// instead of the mean of their clipped actions: what each network contributes to the
    /// ensemble. `None`: all of them, as trained.
    pub network: Option<usize>,
}

impl Default for Play {
    /// The policy as trained.
    fn default() -> Self {
        Play {
            precision: None,
            action_scale: 1.0,
            network: None,
        }
    }
}

/// [`evaluate`] with the run's pi played as `play` says (the default: as trained, which is
/// [`evaluate`] itself). Besides [`evaluate`]'s errors, it refuses an action scale that
/// [`check_action_scale`] does not take, a network the run does not have (or any, where its
/// pi is one network), and the low-latency predictor for several networks at once.
pub fn evaluate_play(
    dir: &Path,
    which: &str,
    episodes: impl Into<Episodes>,
    threads: usize,
    play: Play,
) -> Result<Evaluation, TrainError> {
    check_action_scale(play.action_scale)?;
    evaluate_with(dir, which, &[], episodes.into(), threads, play)
}

/// `scale` if [`evaluate_play`] can take it as [`Play::action_scale`] (finite and above
/// zero), else the error saying what is expected; `cilo eval --action-scale` checks its value
/// with it.
pub fn check_action_scale(scale: f64) -> Result<f64, TrainError> {
    if scale.is_finite() && scale > 0.0 {
        Ok(scale)
    } else {
        Err(TrainError::Argument(format!(
            "the action scale must be a finite number above 0, not {scale}"
        )))
    }
}

/// [`evaluate`] of an ensemble: the policy that acts takes, at every state, the mean of the
/// actions that the pi of the run in `dir` and the pis of the runs in `members` would each take
/// there (each through its own run's state normaliser, clipped to the action box, from the same
/// `which` checkpoint). A run of several policy networks (`pi.members`) takes the mean of its
/// networks' actions and counts once. The episodes, references and expert are `dir`'s, so the
/// figures compare with `evaluate(dir, ..)`'s on the same episodes. Every member must be a run
/// of `dir`'s environment; a member given twice counts twice.
pub fn evaluate_ensemble(
    dir: &Path,
    members: &[&Path],
    which: &str,
    episodes: impl Into<Episodes>,
    threads: usize,
) -> Result<Evaluation, TrainError> {
    let members: Vec<(&Path, &str)> = members.iter().map(|&m| (m, which)).collect();
    evaluate_with(
        dir,
        which,
        &members,
        episodes.into(),
        threads,
        Play::default(),
    )
}

/// [`evaluate`] of the snapshots of the run in `dir` (kept with `snapshots = K` in its settings)
/// as one ensemble: the pis of its `k` iterations with the highest rollout P, each through the
/// run's state normaliser and clipped to the action box, act with the mean of their actions.
/// The episodes are those of [`evaluate`], so the figures compare with its. With
/// `selection_episodes` the `best` checkpoint is chosen on more episodes than the rollout, so
/// the first snapshot need not be `best`.
pub fn evaluate_snapshots(
    dir: &Path,
    k: usize,
    episodes: impl Into<Episodes>,
    threads: usize,
) -> Result<Evaluation, TrainError> {
    let names = snapshot_names(dir, k)?;
    let members: Vec<(&Path, &str)> = names[1..].iter().map(|n| (dir, n.as_str())).collect();
    evaluate_with(
        dir,
        &names[0],
        &members,
        episodes.into(),
        threads,
        Play::default(),
    )
}

/// The checkpoint names (`top/iter-NNNN`) of the `k` snapshots with the highest rollout P of the
/// run in `dir`, highest first, or an error that says why there are not `k` of them.
pub fn snapshot_names(dir: &Path, k: usize) -> Result<Vec<String>, TrainError> {
    if k == 0 {
        return Err(TrainError::Corrupt(format!(
            "{}: 0 snapshots asked for; an ensemble needs at least one",
            dir.display()
        )));
    }
    let cfg = read_run_config(dir)?;
    if cfg.snapshots < k {
        return Err(TrainError::Corrupt(format!(
            "{}: `snapshots` is {}, so the run keeps at most that many snapshots of pi; the \
             request was for {k} (train with `--set snapshots=K` to keep them)",
            dir.join(files::CONFIG).display(),
            cfg.snapshots
        )));
    }
    let (kept, last) = kept_snapshots(dir)?;
    if kept.len() < k {
        return Err(TrainError::Corrupt(format!(
            "{}: `top` names {} snapshot(s); the request was for {k}",
            last.join("state.json").display(),
            kept.len()
        )));
    }
    let names: Vec<String> = kept[..k]
        .iter()
        .map(|&(_, i)| super::snapshots::name(i))
        .collect();
    for n in &names {
        let at = dir.join(files::CHECKPOINTS).join(n);
        if state::resolve(&at).is_none() {
            return Err(TrainError::Corrupt(format!(
                "{}: missing, though `top` in {} names it (was the run copied without \
                 checkpoints/top/?)",
                at.display(),
                last.join("state.json").display()
            )));
        }
    }
    Ok(names)
}

/// The snapshots the run in `dir` has kept (rollout P and 0-based iteration, highest first), as
/// its `last` checkpoint names them, with that checkpoint's directory.
pub fn kept_snapshots(dir: &Path) -> Result<(Vec<(f64, usize)>, std::path::PathBuf), TrainError> {
    let last = checkpoint_dir(dir, "last")?;
    let progress = state::read_progress(&last)?;
    Ok((progress.top, last))
}

/// One policy of an ensemble: its network and the normaliser of its run's states.
pub struct Member {
    /// The policy.
    pub pi: Model<f32>,
    /// Its run's state normaliser.
    pub norm: Normaliser,
}

/// The ensemble's actions for the observation rows `obs` (`(n, d)` row-major, raw units): the
/// mean over `members` of each one's action for its own normalised rows, each clipped to
/// `[low, high]` first, so that a member whose network output lies far outside the box counts
/// as the action it would take.
pub fn ensemble_actions(
    members: &mut [Member],
    obs: &[f64],
    low: &[f64],
    high: &[f64],
) -> Result<Vec<f64>, NnError> {
    let mut sum = Vec::new();
    for m in members.iter_mut() {
        state::add_clipped(&mut sum, m.pi.predict(&m.norm.apply_f64(obs))?, low, high);
    }
    let count = members.len().max(1) as f64;
    Ok(sum.into_iter().map(|s| s / count).collect())
}

/// The actions of an ensemble of runs: the mean over `runs` of each run's
/// [`ensemble_actions`], so that every run counts once however many policy networks
/// (`pi.members`) it has. With one network per run it is [`ensemble_actions`] of them all.
fn runs_actions(
    runs: &mut [Vec<Member>],
    obs: &[f64],
    low: &[f64],
    high: &[f64],
) -> Result<Vec<f64>, NnError> {
    let mut sum: Vec<f64> = Vec::new();
    for run in runs.iter_mut() {
        let y = ensemble_actions(run, obs, low, high)?;
        if sum.is_empty() {
            sum = y;
        } else {
            sum.iter_mut().zip(&y).for_each(|(s, v)| *s += v);
        }
    }
    let count = runs.len().max(1) as f64;
    Ok(sum.into_iter().map(|s| s / count).collect())
}

/// The policy networks of the checkpoint `ckpt` of a run configured as `cfg` (one, or its
/// `pi.members`), each with the run's normaliser, and the checkpoint's counters.
pub(crate) fn load_policies(
    cfg: &crate::config::Config,
    ckpt: &Path,
    d: usize,
    a: usize,
) -> Result<(Vec<Member>, state::Progress), TrainError> {
    let mut pis = build_policies(cfg, d, a)?;
    let (norm, progress) = state::load_policy(ckpt, &mut pis, d)?;
    let members = pis
        .into_iter()
        .map(|pi| Member {
            pi,
            norm: norm.clone(),
        })
        .collect();
    Ok((members, progress))
}

/// Loads the `which` checkpoint of the run in `member` as an ensemble member beside a policy of
/// `env` with `d` observation and `a` action dimensions, or an error naming the member and what
/// differs; with the iteration it was saved at. A run of several policy networks
/// (`pi.members`) gives them all.
fn load_member(
    member: &Path,
    env: &str,
    which: &str,
    d: usize,
    a: usize,
) -> Result<(Vec<Member>, MemberInfo), TrainError> {
    let cfg = read_run_config(member)?;
    if cfg.env != env {
        return Err(TrainError::Corrupt(format!(
            "{}: `env` is \"{}\", but an ensemble's members must all be runs of \"{env}\"",
            member.join(files::CONFIG).display(),
            cfg.env
        )));
    }
    let (members, progress) = load_policies(&cfg, &checkpoint_dir(member, which)?, d, a)?;
    let info = MemberInfo {
        dir: member.display().to_string(),
        checkpoint: which.to_string(),
        iteration: progress.iteration,
    };
    Ok((members, info))
}

/// [`evaluate_play`] of the `which` checkpoint of the run in `dir` together with `members` (run
/// directory, checkpoint) as an ensemble (none: the policy alone, played as `play` says; with
/// members, `play` must be the default).
fn evaluate_with(
    dir: &Path,
    which: &str,
    members: &[(&Path, &str)],
    episodes: Episodes,
    threads: usize,
    play: Play,
) -> Result<Evaluation, TrainError> {
    debug_assert!(members.is_empty() || play == Play::default());
    let (precision, scale) = (play.precision, play.action_scale);
    let (cfg, expert, _, refs) = open_run(dir)?;
    if let Some(k) = play.network {
        check_network(k, cfg.pi.members, &dir.join(files::CONFIG))?;
    }
    let first_seed = episodes.first_for(cfg.seed);
    let episodes = episodes.count;
    let ckpt = checkpoint_dir(dir, which)?;
    let mut venv = VecEnv::new(&cfg.env, episodes.clamp(1, EVAL_COPIES), threads.max(1))?;
    let (d, a) = (venv.obs_dim(), venv.action_dim());
    let (low, high) = {
        let s = venv.action_space();
        (s.low.clone(), s.high.clone())
    };
    // DIR's pi is the ensemble's first member (with its run's other policy networks, if
    // `pi.members` asked for several); alone, it is the whole of it.
    let (mut own, progress) = load_policies(&cfg, &ckpt, d, a)?;
    if let Some(k) = play.network {
        own = vec![own.swap_remove(k)];
    }
    let norm = own[0].norm.clone();
    if precision.is_some() && own.len() > 1 {
        return Err(TrainError::Argument(format!(
            "{}: `pi.members` is {}: the low-latency predictor (--precision) runs one policy \
             network, not several acting as one (one of them alone can: --network K)",
            dir.join(files::CONFIG).display(),
            cfg.pi.members
        )));
    }
    // One thread: the environments' workers need the other core between calls.
    let mut fast = match precision {
        Some(p) => Some(FastPredictor::new(own[0].pi.network_mut(), p, 1)?),
        None => None,
    };
    // One entry per run (or snapshot): each counts once in the ensemble's mean.
    let mut runs = vec![own];
    let mut infos = Vec::new();
    for &(m, member_which) in members {
        let (member, info) = load_member(m, &cfg.env, member_which, d, a)?;
        runs.push(member);
        infos.push(info);
    }
    let networks = runs.iter().map(Vec::len).sum::<usize>();
    let mut act = |obs: &[f64]| -> Result<Vec<f64>, RolloutError> {
        if networks > 1 {
            return Ok(runs_actions(&mut runs, obs, &low, &high)?);
        }
        let x = norm.apply_f64(obs);
        match fast.as_mut() {
            None => Ok(runs[0][0]
                .pi
                .predict(&x)?
                .iter()
                .map(|&v| f64::from(v))
                .collect()),
            Some(f) => {
                let mut out = Vec::with_capacity(x.len() / d * a);
                for row in x.chunks_exact(d) {
                    out.extend(f.predict(row)?.iter().map(|&v| f64::from(v)));
                }
                Ok(out)
            }
        }
    };
    // `scale` multiplies the actions before the rollout clips them to the box.
    let eps = rollout(
        &mut venv,
        episodes,
        first_seed,
        |obs, _| {
            let mut out = act(obs)?;
            if scale != 1.0 {
                out.iter_mut().for_each(|v| *v *= scale);
            }
            Ok(out)
        },
        None,
    )?;
    let reward_terms = term_summaries(&eps);
    let clipped: Vec<f64> = expert
        .actions
        .chunks_exact(a)
        .flat_map(|row| {
            row.iter()
                .enumerate()
                .map(|(j, &x)| x.clamp(low[j], high[j]))
        })
        .collect();
    let expert_action_rms = action_rms(&clipped, a);
    let action_rms = action_rms(
        &eps.iter()
            .flat_map(|e| e.actions.iter().copied())
            .collect::<Vec<_>>(),
        a,
    );
    let (state_distance, expert_state_distance) = state_distances(&eps, &expert, &norm);
    let len_mean = eps.iter().map(|e| e.len as f64).sum::<f64>() / eps.len().max(1) as f64;
    let terminated = eps.iter().filter(|e| e.terminated).count();
    let in_order: Vec<f64> = eps.iter().map(|e| e.ret).collect();
    let mut returns = in_order.clone();
    let p = |r: &[f64]| refs.p_of(r);
    // Each episode's P, in episode order (as `eps`, which the parts pair it with).
    let episode_p = p(&in_order);
    let (p_mean, p_std) = mean_std(&episode_p);
    let spread = EpisodeSpread::of(&episode_p);
    let limit = venv.envs()[0].max_episode_steps();
    let rewards: Vec<&[f64]> = eps.iter().map(|e| &e.rewards[..]).collect();
    let parts = episode_parts(&rewards, &episode_p, &expert, limit);
    let (aer_mean, aer_std) = mean_std(&returns);
    returns.sort_by(|x, y| y.total_cmp(x));
    let top = &returns[..returns.len().min(10)];
    let (p_top10_mean, p_top10_std) = mean_std(&p(top));
    Ok(Evaluation {
        checkpoint: which.to_string(),
        iteration: progress.iteration,
        episodes,
        first_seed,
        p_mean,
        p_std,
        aer_mean,
        aer_std,
        p_top10_mean,
        p_top10_std,
        aer_top10_mean: mean_std(top).0,
        returns: in_order,
        spread,
        parts,
        len_mean,
        terminated,
        reward_terms,
        action_rms,
        expert_action_rms,
        references: refs,
        precision: match precision {
            None => "f32",
            Some(Precision::F32) => "f32-panel",
            Some(p) => p.name(),
        }
        .to_string(),
        state_distance,
        expert_state_distance,
        members: infos,
        networks,
        action_scale: scale,
        network_alone: play.network,
    })
}

/// `Ok` if network `k` (0-based) can act alone in a run of `members` policy networks
/// (`pi.members` in its settings file `config`), else the error that says why not.
fn check_network(k: usize, members: usize, config: &Path) -> Result<(), TrainError> {
    let members = members.max(1);
    if members == 1 {
        return Err(TrainError::Argument(format!(
            "network {k} asked for, but {}'s `pi.members` is 1: the run's pi is one network, \
             not several acting as one, so there is none to pick",
            config.display()
        )));
    }
    if k >= members {
        return Err(TrainError::Argument(format!(
            "network {k} asked for, but {}'s `pi.members` is {members}: its networks are \
             numbered 0 to {}",
            config.display(),
            members - 1
        )));
    }
    Ok(())
}

/// [`Evaluation::state_distance`] and [`Evaluation::expert_state_distance`].
fn state_distances(
    eps: &[super::rollout::Episode],
    expert: &crate::data::Dataset,
    norm: &Normaliser,
) -> (DistanceSummary, Option<DistanceSummary>) {
    let d = expert.obs_dim;
    let rows = norm.apply_f64(&expert.states);
    let visited: Vec<f32> = eps.iter().flat_map(|e| norm.apply_f64(&e.states)).collect();
    let pi = DistanceSummary::of(state_distance::nearest_distances(&visited, &rows, d, None));
    let mut episode_of = Vec::with_capacity(expert.len());
    for (k, range) in expert.episodes().enumerate() {
        episode_of.extend(range.map(|_| k));
    }
    let own = (expert.n_episodes() > 1).then(|| {
        DistanceSummary::of(state_distance::nearest_distances(
            &rows,
            &rows,
            d,
            Some((&episode_of, &episode_of)),
        ))
    });
    (pi, own)
}

/// P of each of `episodes` deterministic episodes of `pi` on `venv` (reset with `seed`), in
/// order: what a run plays to check a new best checkpoint (`selection_episodes`).
pub(crate) fn episode_ps(
    venv: &mut VecEnv,
    mut act: impl FnMut(&[f32]) -> Result<Vec<f64>, NnError>,
    norm: &Normaliser,
    refs: &References,
    episodes: usize,
    seed: u64,
) -> Result<Vec<f64>, TrainError> {
    let eps = rollout(
        venv,
        episodes,
        seed,
        |obs, _| Ok(act(&norm.apply_f64(obs))?),
        None,
    )?;
    Ok(eps
        .iter()
        .map(|e| performance(e.ret, refs.expert, refs.random))
        .collect())
}

/// The directory of the run's `which` checkpoint (`best`, `last`, or a snapshot's
/// `top/iter-NNNN`), or an error naming it (for a snapshot, with those the run kept).
pub(crate) fn checkpoint_dir(dir: &Path, which: &str) -> Result<std::path::PathBuf, TrainError> {
    let ckpt_dir = dir.join(files::CHECKPOINTS).join(which);
    state::resolve(&ckpt_dir).ok_or_else(|| {
        if which.starts_with(&format!("{}/", super::snapshots::TOP)) {
            let kept = kept_snapshot_folders(dir);
            TrainError::Corrupt(format!(
                "{}: no such snapshot; the run kept {} (trained with `snapshots`, the policies \
                 of its iterations with the highest rollout P)",
                ckpt_dir.display(),
                if kept.is_empty() {
                    "none".to_string()
                } else {
                    kept.join(", ")
                }
            ))
        } else {
            TrainError::Corrupt(format!(
                "{}: no checkpoint (has the run finished an iteration?)",
                ckpt_dir.display()
            ))
        }
    })
}

/// The snapshot checkpoints (`top/iter-NNNN`) in the run directory `dir`, sorted.
fn kept_snapshot_folders(dir: &Path) -> Vec<String> {
    let top = dir.join(files::CHECKPOINTS).join(super::snapshots::TOP);
    let mut names: Vec<String> = std::fs::read_dir(top)
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| !n.starts_with('.'))
        .map(|n| format!("{}/{n}", super::snapshots::TOP))
        .collect();
    names.sort();
    names
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algo::rollout::Episode;

    #[test]
    fn the_spread_is_the_median_episode_and_the_failed_ones() {
        let s = EpisodeSpread::of(&[1.0, -0.2, 0.9, 0.49, 0.5]);
        assert_eq!((s.p_median, s.failed, s.episodes), (0.5, 2, 5));
        let s = EpisodeSpread::of(&[0.96, 0.2, 0.98, 1.0]);
        assert!((s.p_median - 0.97).abs() < 1e-12, "{s:?}");
        assert_eq!((s.failed, s.episodes), (1, 4));
        let none = EpisodeSpread::of(&[]);
        assert!(none.p_median.is_nan() && none.failed == 0 && none.episodes == 0);
    }

    /// A small policy of `d` inputs and `a` outputs, initialised from `seed`.
    fn tiny(d: usize, a: usize, seed: u64) -> Model<f32> {
        let net = crate::nn::NetConfig::policy(d, a)
            .with_hidden(8)
            .with_seed(seed);
        Model::new(net, crate::nn::TrainConfig::new(crate::nn::Loss::Mse, 1e-3)).unwrap()
    }

    /// What the ensemble tests share (3 observation and 2 action dimensions): a normaliser, two
    /// observation rows and an action box whose first dimension is narrow, so that it clips.
    fn ensemble_case() -> (Normaliser, [f64; 6], [f64; 2], [f64; 2]) {
        let norm = Normaliser {
            mean: vec![0.0, 1.0, -2.0],
            std: vec![1.0, 0.5, 4.0],
        };
        let obs = [0.3, -1.2, 2.0, 1.5, 0.0, -0.7];
        (norm, obs, [-0.05, -1.0], [0.05, 1.0])
    }

    #[test]
    fn an_ensemble_acts_with_the_mean_of_its_members_clipped_actions() {
        let (d, a) = (3, 2);
        let (first, obs, low, high) = ensemble_case();
        let norms = [
            first,
            Normaliser {
                mean: vec![3.0, -1.0, 0.5],
                std: vec![2.0, 3.0, 0.25],
            },
        ];
        // Each member alone, through its own normaliser, clipped.
        let alone: Vec<Vec<f64>> = norms
            .iter()
            .enumerate()
            .map(|(k, n)| {
                let mut pi = tiny(d, a, 10 + k as u64);
                let y = pi.predict(&n.apply_f64(&obs)).unwrap().to_vec();
                y.iter()
                    .enumerate()
                    .map(|(i, &v)| f64::from(v).clamp(low[i % a], high[i % a]))
                    .collect()
            })
            .collect();
        assert_ne!(alone[0], alone[1]);
        // The first bound is narrower than some raw output, so the clip is exercised.
        let raw = tiny(d, a, 10)
            .predict(&norms[0].apply_f64(&obs))
            .unwrap()
            .to_vec();
        assert!(raw.iter().step_by(a).any(|v| v.abs() > 0.05), "{raw:?}");
        let mut members: Vec<Member> = norms
            .iter()
            .enumerate()
            .map(|(k, n)| Member {
                pi: tiny(d, a, 10 + k as u64),
                norm: n.clone(),
            })
            .collect();
        let mean = ensemble_actions(&mut members, &obs, &low, &high).unwrap();
        assert_eq!(mean.len(), 2 * a);
        for (i, m) in mean.iter().enumerate() {
            assert!(
                (m - (alone[0][i] + alone[1][i]) / 2.0).abs() < 1e-12,
                "{mean:?} against {alone:?}"
            );
        }
        // Outputs outside the narrow first bound count as the bound: the first column's mean
        // stays within it.
        assert!(mean.iter().step_by(a).all(|m| m.abs() <= 0.05));
        // One member is that member alone.
        let one = ensemble_actions(&mut members[..1], &obs, &low, &high).unwrap();
        assert_eq!(one, alone[0]);
    }

    #[test]
    fn a_run_s_policy_networks_act_as_their_ensemble_and_one_acts_unclipped() {
        let (d, a) = (3, 2);
        let (norm, obs, low, high) = ensemble_case();
        let x = norm.apply_f64(&obs);
        let nets = |members: usize| state::Nets {
            m: None,
            pi: tiny(d, a, 10),
            pi_average: None,
            pi_members: (1..members).map(|k| tiny(d, a, 10 + k as u64)).collect(),
            d: None,
        };
        // Several: exactly what `cilo eval --ensemble` computes for the same networks.
        let mut members: Vec<Member> = (0..3)
            .map(|k| Member {
                pi: tiny(d, a, 10 + k as u64),
                norm: norm.clone(),
            })
            .collect();
        let want = ensemble_actions(&mut members, &obs, &low, &high).unwrap();
        assert_eq!(nets(3).act(&x, &low, &high).unwrap(), want);
        // One: its raw outputs (the rollout clips them), as a run with one pi always acted.
        let raw: Vec<f64> = tiny(d, a, 10)
            .predict(&x)
            .unwrap()
            .iter()
            .map(|&v| f64::from(v))
            .collect();
        assert!(raw.iter().step_by(a).any(|v| v.abs() > 0.05), "{raw:?}");
        assert_eq!(nets(1).act(&x, &low, &high).unwrap(), raw);
    }

    #[test]
    fn each_run_of_an_ensemble_counts_once_however_many_networks_it_has() {
        let (d, a) = (3, 2);
        let (norm, obs, low, high) = ensemble_case();
        let member = |k: u64| Member {
            pi: tiny(d, a, 10 + k),
            norm: norm.clone(),
        };
        let alone: Vec<Vec<f64>> = (0..3)
            .map(|k| ensemble_actions(&mut [member(k)], &obs, &low, &high).unwrap())
            .collect();
        // A run of two networks beside a run of one: the first run's mean weighs a half.
        let mut runs = vec![vec![member(0), member(1)], vec![member(2)]];
        let got = runs_actions(&mut runs, &obs, &low, &high).unwrap();
        for (i, g) in got.iter().enumerate() {
            let want = ((alone[0][i] + alone[1][i]) / 2.0 + alone[2][i]) / 2.0;
            assert!((g - want).abs() < 1e-12, "{got:?}");
        }
        let mut all: Vec<Member> = (0..3).map(member).collect();
        assert_ne!(got, ensemble_actions(&mut all, &obs, &low, &high).unwrap());
        // Runs of one network each: exactly the flat mean, as ensembles were computed before.
        let mut ones: Vec<Vec<Member>> = (0..3).map(|k| vec![member(k)]).collect();
        assert_eq!(
            runs_actions(&mut ones, &obs, &low, &high).unwrap(),
            ensemble_actions(&mut all, &obs, &low, &high).unwrap()
        );
    }

    #[test]
    fn action_rms_is_per_column() {
        let rms = action_rms(&[3.0, 1.0, -4.0, 1.0], 2);
        assert!(
            (rms[0] - 12.5f64.sqrt()).abs() < 1e-12 && rms[1] == 1.0,
            "{rms:?}"
        );
        assert_eq!(action_rms(&[], 3), vec![0.0; 3]);
    }

    #[test]
    fn a_term_missing_from_an_episode_counts_as_zero_there() {
        let ep = |terms: Vec<(&'static str, f64)>| Episode {
            states: vec![],
            actions: vec![],
            ret: 0.0,
            rewards: vec![],
            terms,
            len: 0,
            terminated: false,
            signature: vec![],
        };
        let eps = [
            ep(vec![("reward_forward", 4.0), ("reward_ctrl", -1.0)]),
            ep(vec![("reward_forward", 2.0)]),
        ];
        let t = term_summaries(&eps);
        assert_eq!(t.len(), 2);
        assert_eq!((t[0].name.as_str(), t[0].mean), ("reward_forward", 3.0));
        assert_eq!((t[1].name.as_str(), t[1].mean), ("reward_ctrl", -0.5));
    }
}
