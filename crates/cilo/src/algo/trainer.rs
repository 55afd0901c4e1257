//! A training run: its inputs, its directory, its networks, and the loop that calls one
//! iteration after another, logging, plotting and checkpointing as it goes.

use std::path::{Path, PathBuf};
use std::time::Instant;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::snapshots;
use super::state::{self, AgentData, Nets, Progress};
use super::transitions::{Normaliser, Transitions};
use super::TrainError;
use crate::config::{Config, DiscriminatorArch, Loss as CfgLoss, Method};
use crate::data::{Dataset, Layout};
use crate::nn::{AdamConfig, Loss, Model, NetConfig, Network, StateStorage, TrainConfig};
use crate::run::lock::RunLock;
use crate::run::machine::Machine;
use crate::run::memory::{self, InProcess};
use crate::run::metrics_log::{IterationMetrics, MetricsLog};
use crate::run::plot::{draw_png, Curve, Panel};
use crate::run::tensorboard::EventWriter;
use envs::VecEnv;

/// The returns that define P = (R - random) / (expert - random).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct References {
    /// Mean return of the expert's episodes.
    pub expert: f64,
    /// Mean return of the random pool's completed episodes.
    pub random: f64,
}

impl References {
    /// The P of each of `returns`, in order.
    pub fn p_of(&self, returns: &[f64]) -> Vec<f64> {
        returns
            .iter()
            .map(|&r| super::steps::performance(r, self.expert, self.random))
            .collect()
    }
}

/// A run in progress.
pub struct Trainer {
    /// The resolved configuration.
    pub cfg: Config,
    /// The run directory.
    pub dir: PathBuf,
    /// The expert's transitions: states and next states drive CILO; the actions are read only
    /// by BC.
    pub expert: Transitions,
    /// Signatures of the expert's trajectories (or windows of them), for D.
    pub expert_signatures: Vec<Vec<f32>>,
    /// The random pool `I_pre`, split into training and validation.
    pub pool: AgentData,
    /// The agent data `I_s`.
    pub agent: AgentData,
    /// Input normalisation, fixed before training.
    pub norm: Normaliser,
    /// The networks.
    pub nets: Nets,
    /// Counters.
    pub progress: Progress,
    /// P's references.
    pub refs: References,
    /// The environment copies for rollouts.
    pub venv: VecEnv,
    /// Action bounds.
    pub bounds: (Vec<f64>, Vec<f64>),
    /// Set when this run was resumed on a machine whose kernels differ from those of the
    /// machine that trained it last (`machine.json`): what changed, in one line.
    pub machine_change: Option<String>,
    log: MetricsLog,
    events: EventWriter,
    /// Held while the trainer exists: no other trainer writes this run.
    _lock: RunLock,
    /// Counts this run among those its process trains (what `peak_mb` is shared by).
    _in_process: InProcess,
}

/// Files of a run directory.
pub mod files {
    /// The resolved configuration.
    pub const CONFIG: &str = "config.toml";
    /// Settings changed on resuming (`cilo train --resume DIR --set ...`), one per line.
    pub const CONFIG_CHANGES: &str = "config-changes.log";
    /// The expert data the run uses (a copy).
    pub const EXPERT: &str = "expert.npz";
    /// The random pool the run uses (a copy, or collected by the run).
    pub const RANDOM: &str = "random.npz";
    /// One row per iteration.
    pub const METRICS: &str = "metrics.csv";
    /// P and AER over iterations.
    pub const PLOT: &str = "curves.png";
    /// The P references.
    pub const REFERENCES: &str = "references.json";
    /// The machine that trained the run last (`crate::run::machine`).
    pub const MACHINE: &str = crate::run::machine::FILE;
    /// Checkpoints directory.
    pub const CHECKPOINTS: &str = "checkpoints";
}

/// Purpose of the stream that explores from the expert's states.
const RNG_EXPERT_STARTS: u64 = 200;

/// A seeded generator for one purpose within one iteration: the same on a resumed run.
pub fn rng_for(seed: u64, iteration: usize, purpose: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream((iteration as u64) << 8 | purpose);
    rng
}

impl Trainer {
    /// Starts a new run in `dir` (which must not exist, or be empty).
    pub fn create(
        cfg: Config,
        dir: &Path,
        expert: &Dataset,
        random: &Dataset,
        threads: usize,
    ) -> Result<Trainer, TrainError> {
        if dir.exists() && std::fs::read_dir(dir).map_or(true, |mut d| d.next().is_some()) {
            return Err(TrainError::RunExists(dir.display().to_string()));
        }
        std::fs::create_dir_all(dir.join(files::CHECKPOINTS))
            .map_err(|e| TrainError::file(dir, e))?;
        let lock = RunLock::acquire(dir)?;
        let probe = envs::make(&cfg.env)?;
        expert.validate_dims(probe.obs_dim(), probe.action_dim())?;
        random.validate_dims(probe.obs_dim(), probe.action_dim())?;
        let refs = references(expert, random)?;
        expert.write(&dir.join(files::EXPERT), Layout::Experts)?;
        random.write(&dir.join(files::RANDOM), Layout::Experts)?;
        write_text(&dir.join(files::CONFIG), &cfg.to_toml())?;
        write_text(
            &dir.join(files::REFERENCES),
            &serde_json::to_string_pretty(&refs).expect("plain numbers"),
        )?;
        write_machine(dir, &Machine::this())?;
        let log =
            MetricsLog::create(&dir.join(files::METRICS)).map_err(|e| TrainError::file(dir, e))?;
        Self::assemble(cfg, dir, expert, random, refs, log, threads, None, lock)
    }

    /// Reopens the run in `dir` at its last checkpoint (or at the start if it has none).
    /// Refused while another process trains it. If iterations remain and this machine's
    /// kernels differ from the last one's, the change is logged (see [`Trainer::machine_change`]).
    pub fn resume(dir: &Path, threads: usize) -> Result<Trainer, TrainError> {
        // Read first (which fails on a directory that holds no run), then locked before any write.
        let (cfg, expert, random, refs) = open_run(dir)?;
        let lock = RunLock::acquire(dir)?;
        let last = state::resolve(&dir.join(files::CHECKPOINTS).join("last"));
        let done = iterations_done(last.as_deref())?;
        let log = MetricsLog::resume(&dir.join(files::METRICS), done)
            .map_err(|e| TrainError::file(dir, e))?;
        let mut trainer = Self::assemble(
            cfg,
            dir,
            &expert,
            &random,
            refs,
            log,
            threads,
            last.as_deref(),
            lock,
        )?;
        // A finished run trains nothing more here, so the machine it ran on stays on record.
        if done < trainer.cfg.iterations {
            trainer.machine_change = note_machine(dir, done)?;
        }
        Ok(trainer)
    }

    #[allow(clippy::too_many_arguments)]
    fn assemble(
        cfg: Config,
        dir: &Path,
        expert: &Dataset,
        random: &Dataset,
        refs: References,
        log: MetricsLog,
        threads: usize,
        checkpoint: Option<&Path>,
        lock: RunLock,
    ) -> Result<Trainer, TrainError> {
        let venv = VecEnv::new(&cfg.env, cfg.rollout_episodes, threads.max(1))?;
        let (d, a) = (venv.obs_dim(), venv.action_dim());
        let bounds = (
            venv.action_space().low.clone(),
            venv.action_space().high.clone(),
        );
        let expert_t = dataset_transitions(expert, 0..expert.len());
        let train_rows = cfg.random_pool.train.min(random.len());
        let mut pool = AgentData {
            train: dataset_transitions(random, 0..train_rows),
            val: dataset_transitions(random, train_rows..random.len()),
        };
        let extra = cfg.random_pool.from_expert_states;
        if extra > 0 {
            let mut rng = rng_for(cfg.seed, 0, RNG_EXPERT_STARTS);
            let t = super::expert_starts::explore_from_expert_states(
                &cfg.env,
                expert,
                extra,
                cfg.random_pool.from_expert_horizon,
                cfg.random_pool.from_expert_action_scale,
                &mut rng,
            )?;
            let share = train_rows as f64 / random.len().max(1) as f64;
            let cut = (t.len() as f64 * share).round() as usize;
            let (d, a) = (t.obs_dim, t.act_dim);
            for i in 0..t.len() {
                let part = if i < cut {
                    &mut pool.train
                } else {
                    &mut pool.val
                };
                part.states.extend_from_slice(&t.states[i * d..(i + 1) * d]);
                part.actions
                    .extend_from_slice(&t.actions[i * a..(i + 1) * a]);
                part.next_states
                    .extend_from_slice(&t.next_states[i * d..(i + 1) * d]);
            }
        }
        let expert_signatures = expert_signatures(expert, cfg.d.depth, cfg.d.expert_window)?;
        let mut nets = build_nets(&cfg, d, a, expert_signatures.first().map_or(0, Vec::len))?;
        let fitted = || {
            if cfg.normalise_states {
                Normaliser::fit(&[&pool.train.states, &pool.val.states, &expert_t.states], d)
            } else {
                Normaliser::identity(d)
            }
        };
        let (agent, norm, progress) = match checkpoint {
            Some(ckpt) => state::load(ckpt, &mut nets, d, a)?,
            None => (
                AgentData {
                    train: Transitions::new(d, a),
                    val: Transitions::new(d, a),
                },
                fitted(),
                Progress {
                    env_steps: (random.len() + extra) as u64,
                    ..Default::default()
                },
            ),
        };
        let events = EventWriter::new(dir);
        Ok(Trainer {
            cfg,
            dir: dir.to_path_buf(),
            expert: expert_t,
            expert_signatures,
            pool,
            agent,
            norm,
            nets,
            progress,
            refs,
            venv,
            bounds,
            machine_change: None,
            log,
            events,
            _lock: lock,
            _in_process: InProcess::enter(),
        })
    }

    /// Runs the remaining iterations, calling `on_iteration` after each.
    pub fn run(&mut self, on_iteration: impl FnMut(&IterationMetrics)) -> Result<(), TrainError> {
        self.run_for(usize::MAX, on_iteration)
    }

    /// Runs at most `n` of the remaining iterations (each checkpointed), calling `on_iteration`
    /// after each.
    pub fn run_for(
        &mut self,
        n: usize,
        mut on_iteration: impl FnMut(&IterationMetrics),
    ) -> Result<(), TrainError> {
        let stop = self
            .progress
            .iteration
            .saturating_add(n)
            .min(self.cfg.iterations);
        while self.progress.iteration < stop {
            let start = Instant::now();
            let sharing = memory::runs_in_process();
            let mut row = self.iterate()?;
            row.secs_total = start.elapsed().as_secs_f64();
            row.peak_mb = memory::peak_rss_mb().unwrap_or(f64::NAN);
            row.runs_in_process = sharing.max(memory::runs_in_process());
            // The row goes to the log before the checkpoint: a run killed in between resumes
            // from the previous checkpoint, dropping this row and computing it again.
            self.record(&row)?;
            self.progress.iteration += 1;
            self.progress.env_steps = row.env_steps;
            let ckpts = self.dir.join(files::CHECKPOINTS);
            // A P that is not finite (a run gone wrong) is never the best: state.json could not
            // hold it.
            let beats = |p: f64, best: Option<(f64, usize)>| {
                p.is_finite() && best.is_none_or(|(b, _)| p > b)
            };
            if beats(row.p_mean, self.progress.best_p) {
                let score = self.selection_score(&row)?;
                if beats(score, self.progress.best_p) {
                    self.progress.best_p = Some((score, row.iteration));
                    self.save(&ckpts.join("best"), state::Contents::Policy)?;
                }
            }
            let k = self.cfg.snapshots;
            let snapshot = snapshots::admit(&mut self.progress.top, k, row.p_mean, row.iteration);
            if snapshot {
                let name = snapshots::name(row.iteration);
                self.save(&ckpts.join(name), state::Contents::Policy)?;
            }
            self.save(&ckpts.join("last"), state::Contents::Resumable)?;
            // Only once `last` names the new top: a run killed before resumes with the old one,
            // and the next iteration's pass removes what it left.
            if k > 0 {
                let top = ckpts.join(snapshots::TOP);
                snapshots::prune(&top, &self.progress.top)
                    .map_err(|e| TrainError::file(&top, e))?;
            }
            on_iteration(&row);
        }
        Ok(())
    }

    /// Writes the run as it stands (networks, data, normaliser and counters) to the checkpoint
    /// folder `dir`, holding `contents`.
    fn save(&self, dir: &Path, contents: state::Contents) -> Result<(), TrainError> {
        state::save(
            dir,
            contents,
            &self.nets,
            &self.agent,
            &self.norm,
            &self.progress,
        )?;
        Ok(())
    }

    /// The score that decides whether the iteration of `row`, whose rollout P beats the best
    /// so far, is the new best: that P, or with `selection_episodes` P over the rollout's
    /// episodes and that many fresh ones (seeds of their own) together. The fresh episodes touch
    /// nothing training reads.
    fn selection_score(&mut self, row: &IterationMetrics) -> Result<f64, TrainError> {
        let n = self.cfg.selection_episodes;
        if n == 0 {
            return Ok(row.p_mean);
        }
        let seed = super::cilo::rng_seed(self.cfg.seed, row.iteration, super::cilo::RNG_SELECTION);
        let nets = &mut self.nets;
        let (low, high) = (&self.bounds.0, &self.bounds.1);
        let ps = super::eval::episode_ps(
            &mut self.venv,
            |x| nets.act(x, low, high),
            &self.norm,
            &self.refs,
            n,
            seed,
        )?;
        self.nets.release_acting_buffers();
        let r = self.cfg.rollout_episodes as f64;
        let score = (row.p_mean * r + ps.iter().sum::<f64>()) / (r + n as f64);
        let dir = self.dir.clone();
        self.events
            .scalars(row.iteration as i64, &[("P/selection", score)])
            .map_err(|e| TrainError::file(&dir, e))?;
        Ok(score)
    }

    fn record(&mut self, row: &IterationMetrics) -> Result<(), TrainError> {
        let dir = self.dir.clone();
        self.log
            .push(row.clone())
            .map_err(|e| TrainError::file(&dir, e))?;
        self.events
            .scalars(
                row.iteration as i64,
                &[
                    ("P", row.p_mean),
                    ("AER", row.aer_mean),
                    ("M/train_loss", row.m_train_loss),
                    ("M/val_error", row.m_val_error),
                    ("M/expert_label_error", row.m_expert_error),
                    ("M/label_replay_error", row.label_replay_error),
                    ("pi/loss", row.pi_loss),
                    ("pi/self_imitation_p_all", row.self_p_all),
                    ("pi/self_imitation_p_kept", row.self_p_kept),
                    (
                        "pi/self_imitation_kept",
                        // Only where the option ran, as for the P figures.
                        if row.self_p_all.is_nan() {
                            f64::NAN
                        } else {
                            row.self_kept as f64
                        },
                    ),
                    ("D/accuracy", row.d_accuracy),
                    ("D/fooled", row.fooled as f64),
                    ("I_s/size", row.is_size as f64),
                ],
            )
            .map_err(|e| TrainError::file(&dir, e))?;
        let p: Vec<(f64, f64)> = self
            .log
            .rows()
            .iter()
            .map(|r| (r.iteration as f64, r.p_mean))
            .collect();
        let aer: Vec<(f64, f64)> = self
            .log
            .rows()
            .iter()
            .map(|r| (r.iteration as f64, r.aer_mean))
            .collect();
        let label = format!("{:?}", self.cfg.method).to_lowercase();
        draw_png(
            &self.dir.join(files::PLOT),
            &[
                Panel {
                    title: &format!("{}: performance P", self.cfg.task),
                    y_label: "P",
                    curves: vec![Curve {
                        label: &label,
                        points: &p,
                        color: 0,
                    }],
                },
                Panel {
                    title: "average episodic return",
                    y_label: "AER",
                    curves: vec![Curve {
                        label: &label,
                        points: &aer,
                        color: 0,
                    }],
                },
            ],
        )
        .map_err(TrainError::Plot)
    }
}

/// The configuration of the run in `dir` (its `config.toml`), and nothing else of the run.
pub fn read_run_config(dir: &Path) -> Result<Config, TrainError> {
    let cfg_path = dir.join(files::CONFIG);
    let text = std::fs::read_to_string(&cfg_path).map_err(|e| TrainError::file(&cfg_path, e))?;
    Ok(Config::from_toml(&text, &cfg_path.display().to_string())?)
}

/// What a run directory holds besides its checkpoints: the resolved configuration, the expert
/// and random data, and P's references.
pub fn open_run(dir: &Path) -> Result<(Config, Dataset, Dataset, References), TrainError> {
    let cfg = read_run_config(dir)?;
    let expert = Dataset::read(&dir.join(files::EXPERT))?;
    let random = Dataset::read(&dir.join(files::RANDOM))?;
    let refs = references(&expert, &random)?;
    Ok((cfg, expert, random, refs))
}

/// Iterations done by the run whose last checkpoint is `last` (none: 0).
pub fn iterations_done(last: Option<&Path>) -> Result<usize, TrainError> {
    let Some(ckpt) = last else {
        return Ok(0);
    };
    let text =
        std::fs::read_to_string(ckpt.join("state.json")).map_err(|e| TrainError::file(ckpt, e))?;
    Ok(serde_json::from_str::<Progress>(&text)
        .map_err(|e| TrainError::Corrupt(format!("{}: {e}", ckpt.display())))?
        .iteration)
}

/// P's references of a run's data: the expert's mean return, the random pool's.
pub fn references(expert: &Dataset, random: &Dataset) -> Result<References, TrainError> {
    let expert_r = expert
        .return_stats()
        .ok_or_else(|| TrainError::Corrupt(format!("{}: no episode returns", expert.source)))?
        .0;
    let random_r = random.return_stats().ok_or_else(|| {
        TrainError::Corrupt(format!(
            "{}: no completed episode to give a random return",
            random.source
        ))
    })?;
    if (expert_r - random_r.0).abs() < 1e-9 {
        return Err(TrainError::Corrupt(format!(
            "the expert's and the random pool's returns are both {expert_r}: P is undefined"
        )));
    }
    Ok(References {
        expert: expert_r,
        random: random_r.0,
    })
}

/// The dataset's rows `rows` as transitions (f32).
pub fn dataset_transitions(ds: &Dataset, rows: std::ops::Range<usize>) -> Transitions {
    let mut t = Transitions::new(ds.obs_dim, ds.act_dim);
    for i in rows {
        t.push(ds.state(i), ds.action(i), ds.next_state(i));
    }
    t
}

/// The signatures of the expert's episodes (states, then the last next state), or of
/// consecutive windows of `window` states when `window > 0`.
pub fn expert_signatures(
    ds: &Dataset,
    depth: usize,
    window: usize,
) -> Result<Vec<Vec<f32>>, TrainError> {
    let d = ds.obs_dim;
    let mut paths = Vec::new();
    for ep in ds.episodes() {
        let mut path: Vec<f64> = ds.states[ep.start * d..ep.end * d].to_vec();
        path.extend_from_slice(ds.next_state(ep.end - 1));
        if window == 0 {
            paths.push(path);
        } else {
            for w in path.chunks(window * d).filter(|w| w.len() >= 2 * d) {
                paths.push(w.to_vec());
            }
        }
    }
    use rayon::prelude::*;
    paths
        .par_iter()
        .map(|p| {
            pathsig::signature(p, d, depth)
                .map(|s| s.into_iter().map(|x| x as f32).collect())
                .map_err(TrainError::Signature)
        })
        .collect()
}

fn loss_of(l: CfgLoss) -> Loss {
    match l {
        CfgLoss::L1 => Loss::L1,
        CfgLoss::Mse => Loss::Mse,
    }
}

/// Parameters at least this large keep D's Adam moments in a file (16M elements = 64 MB each);
/// a first-layer weight this large is kept in a file too.
const D_FILE_STATE_MIN: usize = 1 << 24;

/// The policy networks of a run's configuration (one, or `pi.members`), freshly initialised:
/// what [`build_nets`] builds for pi, alone (evaluating a checkpoint needs nothing else).
pub fn build_policies(cfg: &Config, d: usize, a: usize) -> Result<Vec<Model<f32>>, TrainError> {
    (0..cfg.pi.members.max(1))
        .map(|j| build_policy_member(cfg, d, a, j))
        .collect()
}

/// Policy network `j` of a run's configuration, freshly initialised. The first is seeded as a
/// run with one pi always was; each other one from the same seed with `j` in its top bits, so
/// no two networks of a run start alike, nor any two of runs whose seeds are below 2^46.
fn build_policy_member(
    cfg: &Config,
    d: usize,
    a: usize,
    j: usize,
) -> Result<Model<f32>, TrainError> {
    let mut pi_train = TrainConfig::new(loss_of(cfg.pi.loss), cfg.pi.lr);
    pi_train.loss_scale = cfg.pi.loss_scale;
    pi_train.micro_batch = (cfg.pi.micro_batch > 0).then_some(cfg.pi.micro_batch);
    if cfg.pi.grad_clamp > 0.0 {
        pi_train.adam = AdamConfig::new(cfg.pi.lr).with_grad_clamp(cfg.pi.grad_clamp);
    }
    let pi_net = NetConfig::policy(d, a)
        .with_hidden(cfg.pi.hidden)
        .with_seed((cfg.seed.wrapping_mul(3) + 2) ^ ((j as u64) << 48));
    Ok(Model::new(pi_net, pi_train)?)
}

/// Builds M for a configuration (seeded from `cfg.seed`).
pub fn build_inverse_model(cfg: &Config, d: usize, a: usize) -> Result<Model<f32>, TrainError> {
    let net = NetConfig::inverse_dynamics(d, a)
        .with_hidden(cfg.m.hidden)
        .with_seed(cfg.seed.wrapping_mul(3) + 1);
    let mut train = TrainConfig::new(loss_of(cfg.m.loss), cfg.m.lr);
    train.micro_batch = (cfg.m.micro_batch > 0).then_some(cfg.m.micro_batch);
    Ok(Model::new(net, train)?)
}

/// Builds M, pi and D for a configuration (seeded from `cfg.seed`).
pub fn build_nets(cfg: &Config, d: usize, a: usize, sig_len: usize) -> Result<Nets, TrainError> {
    let uses_m = cfg.method != Method::Bc;
    let uses_d = matches!(cfg.method, Method::Cilo | Method::CiloGreedy);
    let m = if uses_m {
        Some(build_inverse_model(cfg, d, a)?)
    } else {
        None
    };
    let mut pi_members = build_policies(cfg, d, a)?;
    let pi = pi_members.remove(0);
    let dnet = if uses_d {
        let mut net = match cfg.d.arch {
            DiscriminatorArch::Table1 => NetConfig::discriminator(sig_len),
            DiscriminatorArch::Narrow => NetConfig::discriminator_narrow(sig_len),
        }
        .with_seed(cfg.seed.wrapping_mul(3) + 3);
        net.dropout = cfg.d.dropout;
        let mut train = TrainConfig::new(Loss::CrossEntropy, cfg.d.lr);
        // Adam's moments of a large first layer (HalfCheetah at depth 4: 88,740 x 512) live in an
        // unlinked temporary file rather than in the process (same values, bit for bit), and
        // so does the layer's weight (drawn into the file; its forward pass then runs in blocks
        // of 16 rows: the same up to f32 rounding).
        let dir = std::env::temp_dir();
        train.adam = AdamConfig::new(cfg.d.lr).with_state(StateStorage::File {
            dir: dir.clone(),
            min_len: D_FILE_STATE_MIN,
        });
        let net = Network::with_input_weight_in_file(net, &dir, D_FILE_STATE_MIN)?;
        Some(Model::from_network(net, train)?)
    } else {
        None
    };
    Ok(Nets {
        m,
        pi,
        pi_average: None,
        pi_members,
        d: dnet,
    })
}

/// Writes `text` to `path` atomically (a temporary file, then a rename).
fn write_machine(dir: &Path, machine: &Machine) -> Result<(), TrainError> {
    let text = serde_json::to_string_pretty(machine).expect("strings and flags");
    write_text(&dir.join(files::MACHINE), &(text + "\n"))
}

/// Compares this machine with the one in `dir`'s `machine.json` (a run from before that file
/// gets one). If their kernels or builds differ, logs it in `config-changes.log` as from
/// iteration `done` on, records this machine, and returns the change.
fn note_machine(dir: &Path, done: usize) -> Result<Option<String>, TrainError> {
    let path = dir.join(files::MACHINE);
    let now = Machine::this();
    let before: Machine = match std::fs::read_to_string(&path) {
        Ok(text) => serde_json::from_str(&text).map_err(|e| {
            TrainError::Corrupt(format!(
                "{}: {e}; expected the machine a run trained on, as `cilo train` writes it",
                path.display()
            ))
        })?,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            write_machine(dir, &now)?;
            return Ok(None);
        }
        Err(e) => return Err(TrainError::file(&path, e)),
    };
    let mut changes = Vec::new();
    if !before.same_kernels(&now) {
        changes.push(format!(
            "machine = {} -> {}: its kernels round differently, so from here on the run can differ from one trained on the first machine",
            before.describe(),
            now.describe()
        ));
    }
    if before.build != now.build {
        changes.push(format!(
            "build = {} -> {}: the code may round differently, so from here on the run can differ from one trained by the first build",
            before.build_label(),
            now.build_label()
        ));
    }
    if changes.is_empty() {
        return Ok(None);
    }
    log_changes(dir, done, &changes)?;
    write_machine(dir, &now)?;
    Ok(Some(changes.join("; ")))
}

/// Appends `changes` to `dir`'s `config-changes.log`, each as `from iteration {done}: ...`.
pub(crate) fn log_changes(dir: &Path, done: usize, changes: &[String]) -> Result<(), TrainError> {
    let path = dir.join(files::CONFIG_CHANGES);
    let mut log = match std::fs::read_to_string(&path) {
        Ok(text) => text,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
        Err(e) => return Err(TrainError::file(&path, e)),
    };
    for change in changes {
        log.push_str(&format!("from iteration {done}: {change}\n"));
    }
    write_text(&path, &log)
}

pub(crate) fn write_text(path: &Path, text: &str) -> Result<(), TrainError> {
    crate::run::atomic::write_atomic(path, text.as_bytes()).map_err(|e| TrainError::file(path, e))
}
