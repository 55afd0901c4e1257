//! Run configuration: typed settings of a CILO run, resolved from a preset (data, in `presets/`),
//! an optional TOML file and `key=value` overrides, in that order.
//!
//! A preset file has a `[defaults]` table and one `[tasks."ENV-ID"]` table per task; the task's table
//! is merged over the defaults key by key. A preset may instead `extends = "other"`: it starts from
//! the other preset's settings for the task and merges its own tables over them. The resolved
//! [`Config`] is what a run directory records.
//!
//! Settings that suit one method only go in a `methods.METHOD` table, in `[defaults]`, in a task's
//! table (`[tasks."HalfCheetah-v5".methods.bc]`) or in a file: they are merged over the others'
//! settings for a run of that method alone. A file's settings, its own `methods` tables and the
//! overrides still come after the preset's, so the order is: preset, the preset's entry for the
//! method, file, the file's entry for the method, overrides. The method is the last one named by
//! the overrides, the file or the preset (`cilo` if none).

use std::path::Path;

use serde::{Deserialize, Serialize};
use thiserror::Error;
use toml::{Table, Value};

/// The presets shipped with cilo, as `(name, TOML text)`.
pub const PRESETS: &[(&str, &str)] = &[
    ("paper", include_str!("../presets/paper.toml")),
    ("scripts", include_str!("../presets/scripts.toml")),
    ("states", include_str!("../presets/states.toml")),
    ("recovery", include_str!("../presets/recovery.toml")),
    ("refine", include_str!("../presets/refine.toml")),
];

/// Errors while resolving a configuration.
#[derive(Debug, Error)]
pub enum ConfigError {
    /// The preset name is not one of [`PRESETS`].
    #[error("unknown preset '{name}'; the presets are: {known}")]
    UnknownPreset {
        /// The name asked for.
        name: String,
        /// The names that exist, comma-separated.
        known: String,
    },
    /// The preset has no table for this task.
    #[error("preset '{preset}' has no settings for task '{task}'; it covers: {known}")]
    UnknownTask {
        /// The preset.
        preset: String,
        /// The task asked for.
        task: String,
        /// The tasks the preset covers, comma-separated.
        known: String,
    },
    /// A TOML document could not be parsed or does not describe a valid configuration.
    #[error("{source_name}: {message}")]
    Invalid {
        /// Where the text came from (a file, a preset, an override).
        source_name: String,
        /// What is wrong.
        message: String,
    },
    /// A file could not be read.
    #[error("{path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// The underlying error.
        source: std::io::Error,
    },
}

/// Which learner a run trains.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// CILO as in the paper.
    Cilo,
    /// Behavioural cloning on the expert's actions.
    Bc,
    /// BCO(alpha): inverse model and cloning, every agent transition appended, no discriminator.
    Bco,
    /// CILO whose discriminator accepts every agent episode.
    CiloNoD,
    /// CILO without exploration: the policy's targets are M's labels themselves.
    CiloGreedy,
}

impl Method {
    /// Every method.
    pub const ALL: [Method; 5] = [
        Method::Cilo,
        Method::Bc,
        Method::Bco,
        Method::CiloNoD,
        Method::CiloGreedy,
    ];

    /// The method's name, as a configuration's `method` spells it.
    pub fn name(self) -> &'static str {
        match self {
            Method::Cilo => "cilo",
            Method::Bc => "bc",
            Method::Bco => "bco",
            Method::CiloNoD => "cilo-no-d",
            Method::CiloGreedy => "cilo-greedy",
        }
    }
}

/// Regression loss of M and pi.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Loss {
    /// Mean absolute error (the original code).
    L1,
    /// Mean squared error.
    Mse,
}

/// What pi is trained towards.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PolicyTargets {
    /// M's labels of the expert's transitions (with exploration noise): CILO.
    #[default]
    Labels,
    /// Uniform random actions within the bounds: a deliberately broken variant, kept to check
    /// that learning comes from the labels.
    UniformRandom,
}

/// How pi's noisy targets meet the action box.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TargetBounds {
    /// Each target (label plus noise) is clipped to the box: the paper. With the mean squared
    /// error pi then learns the clipped noise's mean, which near a bound lies inside the label.
    #[default]
    Clip,
    /// Targets are left as drawn, so their mean is the label itself; the rollouts still clip
    /// pi's actions to the box. An option beyond the paper.
    Free,
}

/// Which transitions sigma, the spread of pi's exploration noise, is measured on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SigmaSource {
    /// M's error on the whole validation data, `I_pre.val + I_s.val`: the paper. While `I_s` is
    /// small the random pool's transitions, far from the expert's, dominate it.
    #[default]
    Validation,
    /// M's error on the agent's own admitted transitions alone, `I_s.val`, once it holds any
    /// (before that, as `validation`). An option beyond the paper: the noise then follows how
    /// well M knows the states pi visits rather than the random pool's.
    Agent,
}

/// Form of the discriminator.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DiscriminatorArch {
    /// The seed's Table 1: 512 wide, Tanh, dropout.
    Table1,
    /// The original code's: 32 wide, LeakyReLU.
    Narrow,
}

/// How agent episodes are admitted into `I_s` (SPEC.md, step 6, and its open question).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AdmissionRule {
    /// Episodes D classifies as expert (the paper).
    Fooled,
    /// The `fraction` of episodes with the highest expert probability under D.
    TopFraction,
    /// Every episode until iteration `until`, then `fooled`.
    AllThenFooled,
}

/// The random pool `I_pre`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RandomPoolConfig {
    /// Transitions collected with uniform random actions.
    pub steps: usize,
    /// The first `train` transitions train M; the rest validate it.
    pub train: usize,
    /// An option beyond the paper: this many more random-action transitions, in bursts that
    /// start from the expert's own states (the simulator is set to them), split between M's
    /// training and validation data in the same proportion. 0 (the default) turns it off.
    /// The random reference return of P still comes from the plain pool.
    #[serde(default)]
    pub from_expert_states: usize,
    /// Random steps per burst of `from_expert_states` (fewer when the episode terminates).
    #[serde(default = "default_expert_horizon")]
    pub from_expert_horizon: usize,
    /// The random actions of `from_expert_states` are drawn uniformly from the action box
    /// stretched by this factor about its centre, then clipped to the box: each bound then gets
    /// `(s - 1) / 2s` of the draws (1/6 at 1.5), where an expert's saturated actions are. 1 (the
    /// default): uniform in the box.
    #[serde(default = "default_action_scale")]
    pub from_expert_action_scale: f64,
}

fn default_expert_horizon() -> usize {
    10
}

fn default_action_scale() -> f64 {
    1.0
}

/// Settings of a regression network (M or pi).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetConfig {
    /// Adam's learning rate.
    pub lr: f64,
    /// Mini-batch size.
    pub batch: usize,
    /// Regression loss.
    pub loss: Loss,
    /// Hidden width.
    pub hidden: usize,
    /// Rows per forward/backward slice of a mini-batch (gradients summed, one Adam step):
    /// bounds the activation memory; 0 runs the whole batch at once.
    #[serde(default)]
    pub micro_batch: usize,
    /// An option beyond the paper: at most this many mini-batches (Adam steps) per iteration,
    /// the first ones of the pass's shuffled order, so a uniform sample of the data without
    /// replacement. It keeps the iteration's cost flat while `I_s` grows, without dropping any
    /// of `I_s`. 0 (the default, the paper): one whole pass.
    #[serde(default)]
    pub max_steps: usize,
}

/// The most policy networks `pi.members` may ask for.
pub const MAX_POLICY_MEMBERS: usize = 16;

/// Settings of the policy's training pass.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyConfig {
    /// Adam's learning rate.
    pub lr: f64,
    /// Mini-batch size.
    pub batch: usize,
    /// Regression loss.
    pub loss: Loss,
    /// Hidden width.
    pub hidden: usize,
    /// Rows per forward/backward slice of a mini-batch (gradients summed, one Adam step):
    /// bounds the activation memory; 0 runs the whole batch at once.
    #[serde(default)]
    pub micro_batch: usize,
    /// How many times each labelled expert pair is repeated in one pass (the original: 10).
    pub repeat: usize,
    /// Fraction of the last iterations whose targets are greedy (M's labels, no noise).
    pub greedy_fraction: f64,
    /// Elementwise gradient clamp to `[-grad_clamp, grad_clamp]`; 0 disables it.
    pub grad_clamp: f64,
    /// Factor on the loss before the backward pass (the original: 100).
    pub loss_scale: f64,
    /// What pi is trained towards (`labels`; `uniform-random` is a broken variant for checks).
    #[serde(default)]
    pub targets: PolicyTargets,
    /// An option beyond the paper: the weight an average of pi's weights over iterations keeps
    /// at each iteration (`avg = average * avg + (1 - average) * pi` after pi's pass). The
    /// average is the policy that acts: in the rollouts, in the checkpoints' `pi.safetensors`
    /// and so in `cilo eval`. Training continues from pi's own weights. 0 (the default, the
    /// paper): no average, pi acts.
    #[serde(default)]
    pub average: f64,
    /// An option beyond the paper: pi's learning rate at the last iteration. From `lr` at
    /// iteration 0 it falls geometrically, `lr * (lr_final / lr)^(it / (iterations - 1))`, so
    /// late passes, where pi's loss is small, take smaller Adam steps. 0 (the default, the
    /// paper): `lr` throughout.
    #[serde(default)]
    pub lr_final: f64,
    /// Whether pi's targets are clipped to the action box (`clip`, the default and the
    /// paper) or left as drawn (`free`, an option beyond the paper): see [`TargetBounds`].
    #[serde(default)]
    pub target_bounds: TargetBounds,
    /// An option beyond the paper: how many policy networks act as one. Each starts from its
    /// own initial weights and takes its own pass over the same labels (its own shuffle and
    /// exploration noise); at every state the policy that acts takes the mean of their
    /// actions, each clipped to the action box first (as `cilo eval --ensemble` does with
    /// several runs). The checkpoints hold the first in `pi.safetensors` and the others in
    /// `pi.1.safetensors`, `pi.2.safetensors` and so on. 1 (the default, the paper): one pi.
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub members: usize,
    /// Which transitions sigma, the spread of the exploration noise on pi's targets, is M's
    /// error on: `validation` (the default, the paper) or `agent`, an option beyond the paper:
    /// see [`SigmaSource`]. M's validation error in `metrics.csv` stays the whole set's.
    #[serde(default, skip_serializing_if = "is_validation")]
    pub sigma_from: SigmaSource,
}

fn is_validation(v: &SigmaSource) -> bool {
    *v == SigmaSource::Validation
}

fn one() -> usize {
    1
}

fn is_one(v: &usize) -> bool {
    *v == 1
}

/// Settings of the discriminator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DiscriminatorConfig {
    /// Adam's learning rate.
    pub lr: f64,
    /// Mini-batch size.
    pub batch: usize,
    /// Signature depth k.
    pub depth: usize,
    /// Network form.
    pub arch: DiscriminatorArch,
    /// Dropout probability in training mode.
    pub dropout: f64,
    /// Length of the windows the expert's trajectories are cut into for their signatures; 0 means
    /// whole trajectories.
    pub expert_window: usize,
}

/// How `I_s` grows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdmissionConfig {
    /// The rule.
    pub rule: AdmissionRule,
    /// Share of an admitted episode's transitions that go to M's training split (the rest validate).
    pub train_fraction: f64,
    /// For `top-fraction`: the share of episodes admitted each iteration.
    #[serde(default = "default_top_fraction")]
    pub fraction: f64,
    /// For `all-then-fooled`: the iteration from which only fooling episodes are admitted.
    #[serde(default)]
    pub until: usize,
    /// Most transitions `I_s` keeps (train and validation together, split by `train_fraction`);
    /// beyond it the oldest go first. 0 (the default, as in the paper): no limit. M's pass and
    /// the memory both grow with `I_s`, so a long run needs one.
    #[serde(default)]
    pub capacity: usize,
}

fn default_top_fraction() -> f64 {
    0.2
}

/// An option beyond the paper: each iteration, M's labels of the expert's transitions are
/// replayed from the expert's own states (the simulator is set to `s_t`, the label plus noise
/// applied for one step), and the transitions that result join `I_s`. Their actions are the ones
/// really applied, so where M's label is wrong the transition shows M what its label does there.
/// Like `random_pool.from_expert_states`, it needs a simulator that can be set to a state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExpertReplayConfig {
    /// Expert transitions replayed per iteration, drawn uniformly; 0 (the default) turns it off.
    #[serde(default)]
    pub transitions: usize,
    /// Standard deviation of the Gaussian noise added to each label, as a fraction of the action
    /// box's half-width; the action is then clipped to the box.
    #[serde(default = "default_replay_noise")]
    pub noise: f64,
}

impl Default for ExpertReplayConfig {
    fn default() -> Self {
        ExpertReplayConfig {
            transitions: 0,
            noise: default_replay_noise(),
        }
    }
}

fn default_replay_noise() -> f64 {
    0.1
}

/// An option beyond the paper: recovery labels for pi. Every iteration, `transitions` times, the
/// simulator is set to an expert state `s_t` and M's labels of the next `horizon` expert
/// transitions, each plus Gaussian noise, are applied: the state reached, `s~`, is off the
/// expert's path by the kind of error pi makes. pi then also trains, at `s~`, towards M's label
/// of `(s~, s_{t+horizon+1})`: the action M says leads back to the expert's next state. It needs
/// a simulator that can be set to a state, and reads no expert action.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecoveryConfig {
    /// Recovery states per iteration; 0 (the default) turns it off.
    #[serde(default)]
    pub transitions: usize,
    /// Noisy labelled steps from the expert's state to the recovery state (default 1: on Hopper,
    /// 5 and 10 steps left states one step could not bring back to the expert's path).
    #[serde(default = "default_recovery_horizon")]
    pub horizon: usize,
    /// Standard deviation of the noise added to each step's label, as a fraction of the action
    /// box's half-width; the action is then clipped to the box.
    #[serde(default = "default_replay_noise")]
    pub noise: f64,
    /// The first steps of each expert episode counted as its launch (from rest to the gait), for
    /// `launch_share`; 0 (the default) with it.
    #[serde(default)]
    pub launch_steps: usize,
    /// The share of the walks that start in an expert episode's launch (its first
    /// `launch_steps` steps) instead of anywhere: the launch is a few per cent of the expert's
    /// states, and there the expert's episodes lie farthest apart. 0 (the default): every walk
    /// starts at a uniformly drawn expert state.
    #[serde(default)]
    pub launch_share: f64,
}

impl Default for RecoveryConfig {
    fn default() -> Self {
        RecoveryConfig {
            transitions: 0,
            horizon: default_recovery_horizon(),
            noise: default_replay_noise(),
            launch_steps: 0,
            launch_share: 0.0,
        }
    }
}

fn default_recovery_horizon() -> usize {
    1
}

/// An option beyond the paper: M's labels refined through the simulator. Each label of an
/// expert transition `(s_t, s_{t+1})` (and each recovery label) starts `iterations` projected
/// Gauss-Newton steps that look, by setting the simulator to `s_t`, for an action in the box
/// whose next state is `s_{t+1}`. With it the labels come from the simulator more than from M,
/// which only gives the starting point: it measures how much of the distance to BC is M's label
/// error, and is not the paper's method. It needs a simulator that can be set to a state, and
/// reads no expert action.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RefineConfig {
    /// Gauss-Newton steps per label (each costs one simulator step per action dimension, plus
    /// one or more to check it); 0 (the default) turns it off.
    #[serde(default)]
    pub iterations: usize,
    /// Weight w of an effort term: each search minimises `|r|^2 + w |a|^2` (the residual in
    /// state standard deviations), so that of the actions leading about as close to the expert's
    /// next state it keeps the smallest, and a direction the next state hardly depends on is not
    /// left at M's guess. 0 (the default): the residual alone.
    #[serde(default)]
    pub effort: f64,
}

/// An option beyond the paper: D judges pi's own noisy episodes, and pi also learns the actions
/// it took in those D finds most expert-like (self-imitation with D as the judge, where the
/// paper's D only chooses which episodes teach M). Every iteration but the first (D is untrained
/// before it), before pi trains, pi plays `episodes` episodes with Gaussian noise on its actions;
/// D, as the previous iteration left it, gives each the probability that it is the expert's; the
/// `keep` share with the highest probability join pi's training data for this iteration, each
/// state with the action taken there as its label (which, while pi explores, gets the same
/// Normal(0, sigma) noise as every label). With `paired`, pi also plays each start state
/// without noise, and a noisy episode is kept only if D scores it above pi's own noise-free
/// episode from the same start. Only methods with D read it (`cilo`, `cilo-greedy`). It reads
/// no reward and no expert action; its steps count in `env_steps`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SelfImitationConfig {
    /// Noisy episodes per iteration; 0 (the default) turns it off.
    #[serde(default)]
    pub episodes: usize,
    /// The share of them, those D scores highest, whose transitions pi learns (at least one).
    #[serde(default = "default_self_imitation_keep")]
    pub keep: f64,
    /// Standard deviation of the noise on each action, as a fraction of the action box's
    /// half-width; the action is then clipped to the box.
    #[serde(default = "default_replay_noise")]
    pub noise: f64,
    /// Also play each start state without noise, and keep a noisy episode only if D scores it
    /// above that noise-free episode of pi's (of those, still at most the `keep` share); off by
    /// default (and then left out of `config.toml`). With `noise` 0 the noisy episodes are
    /// pi's own, so none is kept.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub paired: bool,
}

impl Default for SelfImitationConfig {
    fn default() -> Self {
        SelfImitationConfig {
            episodes: 0,
            keep: default_self_imitation_keep(),
            noise: default_replay_noise(),
            paired: false,
        }
    }
}

impl SelfImitationConfig {
    /// Whether it is off and at its defaults: then it is left out of `config.toml`, which reads
    /// as it did before the option existed.
    fn is_default(&self) -> bool {
        *self == SelfImitationConfig::default()
    }

    /// How many of the noisy episodes pi learns from: the `keep` share, at least one.
    pub fn kept(&self) -> usize {
        ((self.keep * self.episodes as f64).round() as usize).clamp(1, self.episodes.max(1))
    }
}

fn default_self_imitation_keep() -> f64 {
    0.1
}

/// A fully resolved configuration of one run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// The preset it was resolved from.
    pub preset: String,
    /// The task's name in the preset (e.g. `Hopper-v5`).
    pub task: String,
    /// The environment spec handed to `envs::make` (id with options).
    pub env: String,
    /// The learner.
    pub method: Method,
    /// Seed of every random number in the run.
    pub seed: u64,
    /// CILO iterations.
    pub iterations: usize,
    /// Agent episodes rolled out per iteration (step 4).
    pub rollout_episodes: usize,
    /// Episodes that `cilo eval` plays when not told otherwise (`--episodes`), and that `cilo
    /// demo` plays; `cilo reproduce` plays its own `--episodes`, the same for every run it
    /// tables, and does not write it here.
    pub eval_episodes: usize,
    /// Fresh episodes that check a new best checkpoint (0, the default: the best checkpoint is
    /// the iteration with the best rollout P, as SPEC.md has it). With N > 0, an iteration whose
    /// rollout P beats the best so far also plays N episodes on seeds of its own, and it becomes
    /// the best if P over its rollout and these episodes together does. Training is unchanged.
    #[serde(default)]
    pub selection_episodes: usize,
    /// Snapshots of pi kept (0, the default: none). With K > 0 the policies of the K iterations
    /// with the highest rollout P are kept in `checkpoints/top/`, for `cilo eval --snapshots`,
    /// which lets them act as one ensemble. Training is unchanged.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub snapshots: usize,
    /// Z-score the networks' inputs with statistics fixed before training.
    pub normalise_states: bool,
    /// The random pool.
    pub random_pool: RandomPoolConfig,
    /// The inverse dynamics model.
    pub m: NetConfig,
    /// The policy.
    pub pi: PolicyConfig,
    /// The discriminator.
    pub d: DiscriminatorConfig,
    /// Growth of `I_s`.
    pub admission: AdmissionConfig,
    /// M's labels replayed from the expert's states (off by default).
    #[serde(default)]
    pub expert_replay: ExpertReplayConfig,
    /// Recovery labels for pi from perturbed expert states (off by default).
    #[serde(default)]
    pub recovery: RecoveryConfig,
    /// M's labels refined through the simulator (off by default).
    #[serde(default)]
    pub refine: RefineConfig,
    /// pi also learns from its own noisy episodes that D finds most expert-like (off by
    /// default).
    #[serde(default, skip_serializing_if = "SelfImitationConfig::is_default")]
    pub self_imitation: SelfImitationConfig,
}

/// Whether a count is 0: such a setting is left out of `config.toml`, which then reads as it did
/// before the setting existed (to builds that do not know it, too).
fn is_zero(v: &usize) -> bool {
    *v == 0
}

impl Config {
    /// Resolves `preset` for `task`, then merges the TOML file `file` (if any) and the `key=value`
    /// overrides (dotted keys, TOML values: `m.lr=5e-4`, `admission.rule="top-fraction"`).
    pub fn resolve(
        preset: &str,
        task: &str,
        file: Option<&Path>,
        overrides: &[String],
    ) -> Result<Config, ConfigError> {
        resolve_in(PRESETS, preset, task, file, overrides)
    }

    /// Reads a resolved configuration, as a run directory's `config.toml` holds it.
    pub fn from_toml(text: &str, source_name: &str) -> Result<Config, ConfigError> {
        let table = parse_table(text, source_name)?;
        let config = from_table(table, source_name)?;
        config.validate()?;
        Ok(config)
    }

    /// The configuration as TOML text.
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("a Config always serialises")
    }

    /// Every setting as a `key = value` line, nested keys dotted (`m.lr = 0.005`): what two
    /// configurations differ in is the lines one has and the other does not.
    pub fn settings(&self) -> Vec<String> {
        fn walk(prefix: &str, value: &Value, out: &mut Vec<String>) {
            match value {
                Value::Table(t) => {
                    for (k, v) in t {
                        let key = if prefix.is_empty() {
                            k.clone()
                        } else {
                            format!("{prefix}.{k}")
                        };
                        walk(&key, v, out);
                    }
                }
                other => out.push(format!("{prefix} = {other}")),
            }
        }
        let value = Value::try_from(self).expect("a Config always serialises");
        let mut out = Vec::new();
        walk("", &value, &mut out);
        out
    }

    /// This configuration with `key=value` overrides merged over it, as [`Config::resolve`]
    /// merges them, and validated.
    pub fn with_overrides(&self, overrides: &[String]) -> Result<Config, ConfigError> {
        let Value::Table(mut table) = Value::try_from(self).expect("a Config always serialises")
        else {
            unreachable!("a Config serialises to a table")
        };
        for item in overrides {
            apply_override(&mut table, item)?;
        }
        let config = from_table(table, &format!("the overrides {}", overrides.join(" ")))?;
        config.validate()?;
        Ok(config)
    }

    /// The settings `other` has other values for, in the order of [`Config::settings`]: each as
    /// (dotted key, this value, other's value).
    pub fn changes_to(&self, other: &Config) -> Vec<(String, String, String)> {
        let split = |line: &String| {
            let (k, v) = line
                .split_once(" = ")
                .expect("settings are `key = value` lines");
            (k.to_string(), v.to_string())
        };
        let before: Vec<(String, String)> = self.settings().iter().map(split).collect();
        let after: Vec<(String, String)> = other.settings().iter().map(split).collect();
        let find = |list: &[(String, String)], key: &str| {
            list.iter()
                .find(|(k, _)| k == key)
                .map_or_else(|| "-".to_string(), |(_, v)| v.clone())
        };
        let mut keys: Vec<&String> = before.iter().map(|(k, _)| k).collect();
        keys.extend(
            after
                .iter()
                .map(|(k, _)| k)
                .filter(|k| !before.iter().any(|(b, _)| b == *k)),
        );
        keys.into_iter()
            .map(|k| (k.clone(), find(&before, k), find(&after, k)))
            .filter(|(_, a, b)| a != b)
            .collect()
    }

    /// Checks the ranges that the types do not.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let fail = |message: String| {
            Err(ConfigError::Invalid {
                source_name: format!("configuration for {}", self.task),
                message,
            })
        };
        for (name, v) in [
            ("m.lr", self.m.lr),
            ("pi.lr", self.pi.lr),
            ("d.lr", self.d.lr),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return fail(format!("{name} must be a positive number, got {v}"));
            }
        }
        for (name, v) in [
            ("m.batch", self.m.batch),
            ("pi.batch", self.pi.batch),
            ("d.batch", self.d.batch),
            ("d.depth", self.d.depth),
            ("m.hidden", self.m.hidden),
            ("pi.hidden", self.pi.hidden),
            ("pi.repeat", self.pi.repeat),
            ("rollout_episodes", self.rollout_episodes),
            ("eval_episodes", self.eval_episodes),
            ("random_pool.steps", self.random_pool.steps),
        ] {
            if v == 0 {
                return fail(format!("{name} must be at least 1"));
            }
        }
        if self.random_pool.train == 0 || self.random_pool.train >= self.random_pool.steps {
            return fail(format!(
                "random_pool.train must be between 1 and random_pool.steps - 1 ({}), got {}",
                self.random_pool.steps - 1,
                self.random_pool.train
            ));
        }
        for (name, v, lo, hi) in [
            ("pi.greedy_fraction", self.pi.greedy_fraction, 0.0, 1.0),
            ("d.dropout", self.d.dropout, 0.0, 0.999),
            (
                "admission.train_fraction",
                self.admission.train_fraction,
                0.0,
                1.0,
            ),
            ("admission.fraction", self.admission.fraction, 0.0, 1.0),
            ("pi.average", self.pi.average, 0.0, 0.999),
            ("expert_replay.noise", self.expert_replay.noise, 0.0, 10.0),
            ("recovery.noise", self.recovery.noise, 0.0, 10.0),
            ("self_imitation.noise", self.self_imitation.noise, 0.0, 10.0),
            (
                "recovery.launch_share",
                self.recovery.launch_share,
                0.0,
                1.0,
            ),
            (
                "random_pool.from_expert_action_scale",
                self.random_pool.from_expert_action_scale,
                1.0,
                100.0,
            ),
        ] {
            if !(lo..=hi).contains(&v) {
                return fail(format!("{name} must be in [{lo}, {hi}], got {v}"));
            }
        }
        if !(1..=MAX_POLICY_MEMBERS).contains(&self.pi.members) {
            return fail(format!(
                "pi.members must be between 1 and {MAX_POLICY_MEMBERS}, got {}",
                self.pi.members
            ));
        }
        if self.pi.members > 1 && self.pi.average > 0.0 {
            return fail(format!(
                "pi.members is {} and pi.average is {}: an average of pi's weights over \
                 iterations is for one pi; set one of them (pi.members = 1 or pi.average = 0)",
                self.pi.members, self.pi.average
            ));
        }
        if self.recovery.horizon == 0 {
            return fail("recovery.horizon must be at least 1".into());
        }
        if self.recovery.launch_share > 0.0 && self.recovery.launch_steps == 0 {
            return fail(format!(
                "recovery.launch_share is {} but recovery.launch_steps is 0: say how many of \
                 each expert episode's first steps are its launch",
                self.recovery.launch_share
            ));
        }
        if !(self.self_imitation.keep > 0.0 && self.self_imitation.keep <= 1.0) {
            return fail(format!(
                "self_imitation.keep must be in (0, 1], the share of the noisy episodes pi \
                 learns from, got {}",
                self.self_imitation.keep
            ));
        }
        if !(self.refine.effort.is_finite() && self.refine.effort >= 0.0) {
            return fail(format!(
                "refine.effort must be 0 (off) or a positive number, got {}",
                self.refine.effort
            ));
        }
        if !(self.pi.lr_final.is_finite() && self.pi.lr_final >= 0.0) {
            return fail(format!(
                "pi.lr_final must be 0 (off) or a positive number, got {}",
                self.pi.lr_final
            ));
        }
        if !(self.pi.grad_clamp >= 0.0 && self.pi.loss_scale > 0.0) {
            return fail("pi.grad_clamp must be >= 0 and pi.loss_scale > 0".into());
        }
        Ok(())
    }
}

/// [`Config::resolve`] over the presets `presets`.
fn resolve_in(
    presets: &[(&str, &str)],
    preset: &str,
    task: &str,
    file: Option<&Path>,
    overrides: &[String],
) -> Result<Config, ConfigError> {
    let preset_source = format!("preset '{preset}'");
    let mut table = preset_table(presets, preset, task, 0)?;
    table
        .entry("env")
        .or_insert_with(|| Value::String(task.to_string()));
    table.insert("preset".into(), Value::String(preset.to_string()));
    table.insert("task".into(), Value::String(task.to_string()));
    table.entry("seed").or_insert(Value::Integer(0));
    let mut preset_methods = take_methods(&mut table, &preset_source)?;
    let file = match file {
        Some(path) => {
            let name = path.display().to_string();
            let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
                path: name.clone(),
                source,
            })?;
            let mut own = parse_table(&text, &name)?;
            let methods = take_methods(&mut own, &name)?;
            Some((own, methods))
        }
        None => None,
    };
    // The method: the one the preset, the file and the overrides resolve to (`cilo` if none).
    let mut probe = table.clone();
    if let Some((own, _)) = &file {
        merge(&mut probe, own.clone());
    }
    for item in overrides {
        apply_override(&mut probe, item)?;
    }
    let method = probe
        .remove("method")
        .unwrap_or_else(|| Value::String("cilo".into()));
    let name = method.as_str().unwrap_or_default().to_string();
    table.insert("method".into(), method);
    if let Some(Value::Table(entry)) = preset_methods.remove(&name) {
        merge(&mut table, entry);
    }
    if let Some((own, mut methods)) = file {
        merge(&mut table, own);
        if let Some(Value::Table(entry)) = methods.remove(&name) {
            merge(&mut table, entry);
        }
    }
    for item in overrides {
        apply_override(&mut table, item)?;
    }
    if table.contains_key("methods") {
        return Err(ConfigError::Invalid {
            source_name: "overrides".into(),
            message: "methods: a method's own settings belong in a preset or a file; \
                      to change one run's, override the setting itself (e.g. pi.repeat=40)"
                .into(),
        });
    }
    let config = from_table(
        table,
        &format!("configuration for {task} (preset '{preset}')"),
    )?;
    config.validate()?;
    Ok(config)
}

/// Takes `table`'s `methods` table out of it (empty if it has none), checking that each of its
/// keys names a method and holds a table of settings other than the method itself.
fn take_methods(table: &mut Table, source: &str) -> Result<Table, ConfigError> {
    let invalid = |message: String| ConfigError::Invalid {
        source_name: source.to_string(),
        message,
    };
    let methods = match table.remove("methods") {
        None => return Ok(Table::new()),
        Some(Value::Table(t)) => t,
        Some(other) => {
            return Err(invalid(format!(
                "methods: expected a table of methods (e.g. [methods.bc]), found {}",
                other.type_str()
            )))
        }
    };
    for (name, entry) in &methods {
        if !Method::ALL.iter().any(|m| m.name() == name) {
            return Err(invalid(format!(
                "methods.{name}: unknown method; expected one of {}",
                Method::ALL.map(Method::name).join(", ")
            )));
        }
        match entry {
            Value::Table(t) if t.contains_key("method") || t.contains_key("methods") => {
                return Err(invalid(format!(
                    "methods.{name}: holds settings for {name} runs, not `method` or `methods`"
                )))
            }
            Value::Table(_) => {}
            other => {
                return Err(invalid(format!(
                    "methods.{name}: expected a table of settings, found {}",
                    other.type_str()
                )))
            }
        }
    }
    Ok(methods)
}

/// The most presets an `extends` chain may pass through (a guard against cycles).
const MAX_EXTENDS: usize = 4;

fn preset_text<'a>(presets: &[(&str, &'a str)], preset: &str) -> Result<&'a str, ConfigError> {
    presets
        .iter()
        .find(|(name, _)| *name == preset)
        .map(|(_, text)| *text)
        .ok_or_else(|| ConfigError::UnknownPreset {
            name: preset.to_string(),
            known: presets
                .iter()
                .map(|(n, _)| *n)
                .collect::<Vec<_>>()
                .join(", "),
        })
}

/// The name of the preset `preset` extends, if any (its top-level `extends` key).
fn preset_base(doc: &Table, source: &str) -> Result<Option<String>, ConfigError> {
    match doc.get("extends") {
        None => Ok(None),
        Some(Value::String(base)) => Ok(Some(base.clone())),
        Some(other) => Err(ConfigError::Invalid {
            source_name: source.to_string(),
            message: format!(
                "extends: expected the name of a preset, found {}",
                other.type_str()
            ),
        }),
    }
}

/// The tasks `preset` covers: its own `[tasks]` tables, and those of the preset it extends.
pub fn preset_tasks(preset: &str) -> Result<Vec<String>, ConfigError> {
    tasks_of(PRESETS, preset, 0)
}

fn tasks_of(
    presets: &[(&str, &str)],
    preset: &str,
    depth: usize,
) -> Result<Vec<String>, ConfigError> {
    let source = format!("preset '{preset}'");
    let doc = parse_table(preset_text(presets, preset)?, &source)?;
    let mut tasks = match preset_base(&doc, &source)? {
        Some(_) if depth >= MAX_EXTENDS => return Err(too_deep(&source)),
        Some(base) => tasks_of(presets, &base, depth + 1)?,
        None => Vec::new(),
    };
    if let Some(Value::Table(own)) = doc.get("tasks") {
        for task in own.keys() {
            if !tasks.contains(task) {
                tasks.push(task.clone());
            }
        }
    }
    Ok(tasks)
}

/// The settings `preset` gives `task`, before any file or override. A preset that `extends`
/// another starts from the other's settings for the task (its defaults and task table), then
/// merges its own `[defaults]`, then its own task table if it has one; the task must be covered
/// by one of the two.
fn preset_table(
    presets: &[(&str, &str)],
    preset: &str,
    task: &str,
    depth: usize,
) -> Result<Table, ConfigError> {
    let source = format!("preset '{preset}'");
    let doc = parse_table(preset_text(presets, preset)?, &source)?;
    let base = preset_base(&doc, &source)?;
    let (mut table, inherited) = match &base {
        Some(_) if depth >= MAX_EXTENDS => return Err(too_deep(&source)),
        Some(base) => match preset_table(presets, base, task, depth + 1) {
            Ok(t) => (t, true),
            Err(ConfigError::UnknownTask { .. }) => (Table::new(), false),
            Err(e) => return Err(e),
        },
        None => (Table::new(), false),
    };
    match (doc.get("defaults"), &base) {
        (Some(Value::Table(d)), _) => merge(&mut table, d.clone()),
        (None, Some(_)) => {}
        _ => {
            return Err(ConfigError::Invalid {
                source_name: source,
                message: "expected a [defaults] table".into(),
            })
        }
    }
    let own = match doc.get("tasks") {
        Some(Value::Table(t)) => t.get(task).cloned(),
        None if base.is_some() => None,
        _ => {
            return Err(ConfigError::Invalid {
                source_name: source,
                message: "expected a [tasks] table".into(),
            })
        }
    };
    match own {
        Some(Value::Table(t)) => merge(&mut table, t),
        Some(_) => {
            return Err(ConfigError::Invalid {
                source_name: source,
                message: format!("tasks.\"{task}\": expected a table"),
            })
        }
        None if inherited => {}
        None => {
            return Err(ConfigError::UnknownTask {
                preset: preset.to_string(),
                task: task.to_string(),
                known: tasks_of(presets, preset, depth)?.join(", "),
            })
        }
    }
    Ok(table)
}

fn too_deep(source: &str) -> ConfigError {
    ConfigError::Invalid {
        source_name: source.to_string(),
        message: format!("extends: a chain of more than {MAX_EXTENDS} presets (a cycle?)"),
    }
}

/// A configuration from its TOML table; an error names the setting it is about (dotted, e.g.
/// `pi.target_bounds: unknown variant ...`).
fn from_table(table: toml::Table, source_name: &str) -> Result<Config, ConfigError> {
    serde_path_to_error::deserialize(Value::Table(table)).map_err(
        |e: serde_path_to_error::Error<toml::de::Error>| {
            // The empty path (an error about the whole table) prints as ".".
            let path = e.path().to_string();
            let message = e.inner().message();
            ConfigError::Invalid {
                source_name: source_name.to_string(),
                message: if path == "." {
                    message.to_string()
                } else {
                    format!("{path}: {message}")
                },
            }
        },
    )
}

fn parse_table(text: &str, source_name: &str) -> Result<Table, ConfigError> {
    text.parse::<Table>().map_err(|e| ConfigError::Invalid {
        source_name: source_name.to_string(),
        message: e.message().to_string(),
    })
}

/// Merges `over` into `base`: tables recursively, every other value replaced.
fn merge(base: &mut Table, over: Table) {
    for (key, value) in over {
        match (base.get_mut(&key), value) {
            (Some(Value::Table(b)), Value::Table(o)) => merge(b, o),
            (_, v) => {
                base.insert(key, v);
            }
        }
    }
}

fn apply_override(table: &mut Table, item: &str) -> Result<(), ConfigError> {
    let invalid = |message: String| ConfigError::Invalid {
        source_name: format!("override '{item}'"),
        message,
    };
    let (key, raw) = item
        .split_once('=')
        .ok_or_else(|| invalid("expected KEY=VALUE, e.g. m.lr=5e-4".into()))?;
    let key = key.trim();
    let raw = raw.trim();
    // A TOML value if it parses as one, otherwise the text as a string (so `method=bc` works).
    let value = format!("v = {raw}")
        .parse::<Table>()
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| Value::String(raw.to_string()));
    let parts: Vec<&str> = key.split('.').collect();
    if parts.iter().any(|p| p.is_empty()) {
        return Err(invalid(format!("'{key}' is not a dotted key")));
    }
    let mut cursor = table;
    for part in &parts[..parts.len() - 1] {
        let entry = cursor
            .entry(part.to_string())
            .or_insert_with(|| Value::Table(Table::new()));
        cursor = match entry {
            Value::Table(t) => t,
            _ => return Err(invalid(format!("'{part}' is not a table"))),
        };
    }
    cursor.insert(parts[parts.len() - 1].to_string(), value);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_preset_resolves_for_every_task() {
        for (preset, _) in PRESETS {
            let tasks = preset_tasks(preset).unwrap();
            assert!(tasks.len() >= 6, "{preset} covers {} tasks", tasks.len());
            for task in &tasks {
                let c = Config::resolve(preset, task, None, &[]).unwrap();
                assert_eq!(&c.task, task);
                assert_eq!(&c.preset, preset);
                let again = Config::from_toml(&c.to_toml(), "round trip").unwrap();
                assert_eq!(c, again);
            }
        }
    }

    #[test]
    fn states_preset_is_paper_with_its_options() {
        let common = [
            "random_pool.from_expert_states=50000",
            "admission.rule=\"top-fraction\"",
            "admission.fraction=0.2",
            "admission.capacity=200000",
        ];
        let own: &[(&str, &[&str])] = &[
            ("Hopper-v5", &["random_pool.from_expert_action_scale=1.5"]),
            ("Swimmer-v5", &["random_pool.from_expert_action_scale=3.0"]),
            (
                "HalfCheetah-v5",
                &["pi.repeat=40", "expert_replay.transitions=10000"],
            ),
            ("Ant-v5", &[]),
            ("InvertedPendulum-v5", &[]),
        ];
        assert_eq!(
            preset_tasks("states").unwrap(),
            preset_tasks("paper").unwrap()
        );
        for (task, extra) in own {
            let overrides: Vec<String> = common
                .iter()
                .chain(extra.iter())
                .map(|o| o.to_string())
                .collect();
            let mut expected = Config::resolve("paper", task, None, &overrides).unwrap();
            expected.preset = "states".into();
            assert_eq!(
                Config::resolve("states", task, None, &[]).unwrap(),
                expected,
                "{task}"
            );
        }
    }

    #[test]
    fn recovery_preset_is_states_with_recovery_labels() {
        let overrides = [
            "recovery.transitions=10000",
            "recovery.horizon=1",
            "recovery.noise=0.1",
        ]
        .map(String::from);
        assert_eq!(
            preset_tasks("recovery").unwrap(),
            preset_tasks("states").unwrap()
        );
        for task in preset_tasks("states").unwrap() {
            let mut expected = Config::resolve("states", &task, None, &overrides).unwrap();
            expected.preset = "recovery".into();
            assert_eq!(
                Config::resolve("recovery", &task, None, &[]).unwrap(),
                expected,
                "{task}"
            );
        }
    }

    #[test]
    fn self_imitation_is_off_by_default_and_its_share_is_checked() {
        let resolve = |o: &[&str]| {
            let o: Vec<String> = o.iter().map(|s| s.to_string()).collect();
            Config::resolve("refine", "Hopper-v5", None, &o)
        };
        let c = resolve(&[]).unwrap();
        assert_eq!(c.self_imitation, SelfImitationConfig::default());
        assert_eq!(c.self_imitation.episodes, 0);
        let c = resolve(&["self_imitation.episodes=50", "self_imitation.keep=0.1"]).unwrap();
        assert_eq!(c.self_imitation.kept(), 5);
        let c = resolve(&["self_imitation.episodes=3", "self_imitation.keep=0.01"]).unwrap();
        assert_eq!(c.self_imitation.kept(), 1, "at least one");
        assert!(!c.self_imitation.paired, "unpaired by default");
        let c = resolve(&["self_imitation.episodes=3", "self_imitation.paired=true"]).unwrap();
        assert!(c.self_imitation.paired);
        for bad in ["0", "1.5", "nan", "-0.2"] {
            let e = resolve(&[
                "self_imitation.episodes=4",
                &format!("self_imitation.keep={bad}"),
            ])
            .unwrap_err()
            .to_string();
            assert!(e.contains("self_imitation.keep"), "{e}");
        }
        let e = resolve(&["self_imitation.noise=-1"])
            .unwrap_err()
            .to_string();
        assert!(e.contains("self_imitation.noise"), "{e}");
        let e = resolve(&["self_imitation.episode=4"])
            .unwrap_err()
            .to_string();
        assert!(e.contains("episode"), "{e}");
    }

    #[test]
    fn refine_preset_is_recovery_plus_the_options_measured_to_help() {
        assert_eq!(
            preset_tasks("refine").unwrap(),
            preset_tasks("recovery").unwrap()
        );
        for task in preset_tasks("recovery").unwrap() {
            let mut overrides = vec!["selection_episodes=50".to_string()];
            let refined =
                ["Hopper-v5", "Swimmer-v5", "Ant-v5", "HalfCheetah-v5"].contains(&task.as_str());
            if refined {
                overrides.push("refine.iterations=3".into());
            }
            if task == "Ant-v5" {
                overrides.push("refine.effort=1e-3".into());
            }
            let falling_rate = ["InvertedPendulum-v5", "HalfCheetah-v5"].contains(&task.as_str());
            if falling_rate {
                overrides.push("pi.lr_final=1e-4".into());
            }
            let free_targets = task == "Hopper-v5";
            if free_targets {
                overrides.push("pi.target_bounds=\"free\"".into());
            }
            // pi as two networks at half the passes each, on the tasks measured to gain.
            let two_networks = ["Ant-v5", "HalfCheetah-v5"].contains(&task.as_str());
            if two_networks {
                let repeat = if task == "Ant-v5" { 5 } else { 20 };
                overrides.extend(["pi.members=2".into(), format!("pi.repeat={repeat}")]);
            }
            if task == "HalfCheetah-v5" {
                overrides.extend([
                    "recovery.launch_steps=50".into(),
                    "recovery.launch_share=0.3".into(),
                    "recovery.noise=0.05".into(),
                ]);
            }
            let mut expected = Config::resolve("recovery", &task, None, &overrides).unwrap();
            expected.preset = "refine".into();
            let got = Config::resolve("refine", &task, None, &[]).unwrap();
            assert_eq!(got, expected, "{task}");
            assert_eq!(
                got.refine.iterations > 0,
                refined,
                "{task}: refine only where measured to help"
            );
            assert_eq!(got.pi.lr_final > 0.0, falling_rate, "{task}");
            assert_eq!(
                got.pi.target_bounds == TargetBounds::Free,
                free_targets,
                "{task}: unclipped exploration targets only where measured to help"
            );
            assert_eq!(got.pi.members == 2, two_networks, "{task}");
            // The compute of pi is the one network's: half its passes for each of the two.
            if two_networks {
                let one = Config::resolve("recovery", &task, None, &[]).unwrap();
                assert_eq!(2 * got.pi.repeat, one.pi.repeat, "{task}");
            }
            // BC's own entry: on HalfCheetah one network at the recovery entry's passes; every
            // other task's BC runs have CILO's settings.
            let mut expected_bc = got.clone();
            expected_bc.method = Method::Bc;
            if task == "HalfCheetah-v5" {
                let one = Config::resolve("recovery", &task, None, &[]).unwrap();
                (expected_bc.pi.members, expected_bc.pi.repeat) = (1, one.pi.repeat);
            }
            assert_eq!(
                Config::resolve("refine", &task, None, &["method=bc".into()]).unwrap(),
                expected_bc,
                "{task}"
            );
            assert_eq!(
                Config::resolve("refine", &task, None, &["method=bco".into()])
                    .unwrap()
                    .pi,
                got.pi,
                "{task}: BCO has CILO's settings"
            );
        }
    }

    #[test]
    fn a_method_entry_applies_to_its_method_in_its_place_in_the_order() {
        let hc = "HalfCheetah-v5";
        let pi = |file: Option<&Path>, o: &[&str]| {
            let o: Vec<String> = o.iter().map(|s| s.to_string()).collect();
            let c = Config::resolve("refine", hc, file, &o).unwrap();
            (c.pi.members, c.pi.repeat)
        };
        // The preset's entry for BC, and not for the others.
        assert_eq!(pi(None, &["method=bc"]), (1, 40));
        assert_eq!(pi(None, &["method=cilo"]), (2, 20));
        assert_eq!(pi(None, &[]), (2, 20));
        // The last `method` named decides.
        assert_eq!(pi(None, &["method=bc", "method=cilo"]), (2, 20));
        // Overrides come after the method's entry.
        assert_eq!(pi(None, &["method=bc", "pi.repeat=30"]), (1, 30));
        // A file comes after the preset's entry, its own entry after the file.
        let dir = std::env::temp_dir().join(format!("cilo-config-methods-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("run.toml");
        std::fs::write(
            &file,
            "method = \"bc\"\n[pi]\nrepeat = 8\n[methods.bco.pi]\nrepeat = 6\n",
        )
        .unwrap();
        assert_eq!(pi(Some(&file), &[]), (1, 8));
        assert_eq!(pi(Some(&file), &["method=bco"]), (2, 6));
        assert_eq!(pi(Some(&file), &["method=bco", "pi.repeat=5"]), (2, 5));
        std::fs::write(&file, "[methods.bcx]\nseed = 1\n").unwrap();
        let e = Config::resolve("refine", hc, Some(&file), &[])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("run.toml: methods.bcx: unknown method; expected one of cilo, bc"),
            "{e}"
        );
        std::fs::remove_dir_all(&dir).unwrap();

        // Bad entries in a preset name the preset, the key and what was expected.
        let presets: &[(&str, &str)] = &[
            ("ok", "[defaults]\niterations = 5\n[defaults.methods.bc]\niterations = 7\n[tasks.a]\n[tasks.b.methods.bc]\niterations = 9\n"),
            ("scalar", "[defaults]\nmethods = 3\n[tasks.a]\n"),
            ("entry", "[defaults.methods]\nbc = 3\n[tasks.a]\n"),
            ("self", "[defaults.methods.bc]\nmethod = \"bco\"\n[tasks.a]\n"),
        ];
        let table = |p: &str, t: &str, method: &str| {
            let mut table = preset_table(presets, p, t, 0).unwrap();
            let mut methods = take_methods(&mut table, p)?;
            if let Some(Value::Table(e)) = methods.remove(method) {
                merge(&mut table, e);
            }
            Ok::<_, ConfigError>(table["iterations"].as_integer())
        };
        assert_eq!(table("ok", "a", "cilo").unwrap(), Some(5));
        assert_eq!(table("ok", "a", "bc").unwrap(), Some(7));
        assert_eq!(table("ok", "b", "bc").unwrap(), Some(9));
        let err = |p: &str| {
            let mut t = preset_table(presets, p, "a", 0).unwrap();
            take_methods(&mut t, p).unwrap_err().to_string()
        };
        assert!(err("scalar").contains("methods: expected a table of methods"));
        assert!(err("entry").contains("methods.bc: expected a table of settings, found integer"));
        assert!(err("self").contains("methods.bc: holds settings for bc runs"));
        // An override cannot make a method entry: it names the setting itself.
        let e = Config::resolve("refine", hc, None, &["methods.bc.pi.repeat=3".into()])
            .unwrap_err()
            .to_string();
        assert!(e.contains("override the setting itself"), "{e}");
        // The names a method entry is checked against are those `method` accepts.
        for m in Method::ALL {
            let back = Method::deserialize(Value::String(m.name().into())).unwrap();
            assert_eq!(back, m);
        }
    }

    #[test]
    fn extends_chains_are_checked() {
        let base = "[defaults]\niterations = 5\nrollout_episodes = 1\n[tasks.a]\n";
        let presets: &[(&str, &str)] = &[
            ("base", base),
            (
                "child",
                "extends = \"base\"\n[defaults]\niterations = 7\n[tasks.b]\n",
            ),
            ("loop1", "extends = \"loop2\""),
            ("loop2", "extends = \"loop1\""),
            ("typo", "extends = \"nope\""),
            ("number", "extends = 3"),
        ];
        let a = preset_table(presets, "child", "a", 0).unwrap();
        assert_eq!(a["iterations"].as_integer(), Some(7));
        assert_eq!(a["rollout_episodes"].as_integer(), Some(1));
        let b = preset_table(presets, "child", "b", 0).unwrap();
        assert_eq!(b["iterations"].as_integer(), Some(7));
        assert!(!b.contains_key("rollout_episodes"));
        assert_eq!(tasks_of(presets, "child", 0).unwrap(), ["a", "b"]);
        let err = |name: &str| preset_table(presets, name, "a", 0).unwrap_err().to_string();
        assert!(preset_table(presets, "child", "c", 0)
            .unwrap_err()
            .to_string()
            .contains("no settings for task 'c'; it covers: a, b"),);
        assert!(
            err("loop1").contains("a chain of more than 4 presets"),
            "{}",
            err("loop1")
        );
        assert!(
            err("typo").contains("unknown preset 'nope'"),
            "{}",
            err("typo")
        );
        assert!(err("number").contains("extends: expected the name of a preset"));
    }

    #[test]
    fn paper_preset_is_table_2() {
        let c = |t: &str| Config::resolve("paper", t, None, &[]).unwrap();
        let rows = [
            ("Ant-v5", 1e-3, 1e-3, 2, 1024),
            ("InvertedPendulum-v5", 1e-3, 1e-3, 4, 1024),
            ("Swimmer-v5", 3e-3, 7e-4, 4, 1024),
            ("Hopper-v5", 5e-3, 1e-3, 4, 512),
            ("HalfCheetah-v5", 1e-3, 7e-4, 4, 2048),
        ];
        for (task, lr_m, lr_pi, depth, batch) in rows {
            let cfg = c(task);
            assert_eq!(
                (cfg.m.lr, cfg.pi.lr, cfg.d.depth, cfg.m.batch),
                (lr_m, lr_pi, depth, batch),
                "{task}"
            );
        }
        assert_eq!(
            c("Ant-v5").env,
            "Ant-v5:include_cfrc_ext_in_observation=false"
        );
        let s = Config::resolve("scripts", "Hopper-v5", None, &[]).unwrap();
        assert_eq!((s.m.lr, s.d.depth, s.m.loss), (1e-3, 2, Loss::L1));
    }

    #[test]
    fn overrides_and_errors() {
        let c = Config::resolve(
            "paper",
            "Hopper-v5",
            None,
            &[
                "m.lr=2e-4".into(),
                "method=bco".into(),
                "admission.rule=\"top-fraction\"".into(),
            ],
        )
        .unwrap();
        assert_eq!(c.m.lr, 2e-4);
        assert_eq!(c.method, Method::Bco);
        assert_eq!(c.admission.rule, AdmissionRule::TopFraction);

        let e = Config::resolve("nope", "Hopper-v5", None, &[]).unwrap_err();
        assert!(e.to_string().contains("paper, scripts"), "{e}");
        let e = Config::resolve("paper", "Pong-v5", None, &[]).unwrap_err();
        assert!(e.to_string().contains("Hopper-v5"), "{e}");
        let e = Config::resolve("paper", "Hopper-v5", None, &["m.lrr=1".into()]).unwrap_err();
        assert!(e.to_string().contains("lrr"), "{e}");
        let e = Config::resolve("paper", "Hopper-v5", None, &["m.lr=-1".into()]).unwrap_err();
        assert!(e.to_string().contains("m.lr"), "{e}");
        let e =
            Config::resolve("paper", "Hopper-v5", None, &["pi.lr_final=-1e-4".into()]).unwrap_err();
        assert!(e.to_string().contains("pi.lr_final"), "{e}");
        let c = Config::resolve("paper", "Hopper-v5", None, &["pi.lr_final=1e-4".into()]).unwrap();
        assert_eq!(c.pi.lr_final, 1e-4);
        // A setting of the wrong kind is named with its dotted key and what it could be.
        let e = Config::resolve(
            "paper",
            "Hopper-v5",
            None,
            &["pi.target_bounds=\"wide\"".into()],
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("pi.target_bounds: unknown variant `wide`, expected `clip` or `free`"),
            "{e}"
        );
        let e = Config::resolve(
            "paper",
            "Hopper-v5",
            None,
            &["pi.sigma_from=\"pool\"".into()],
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("pi.sigma_from: unknown variant `pool`, expected `validation` or `agent`"),
            "{e}"
        );
        let c = Config::resolve(
            "paper",
            "Hopper-v5",
            None,
            &["pi.sigma_from=\"agent\"".into()],
        );
        assert_eq!(c.unwrap().pi.sigma_from, SigmaSource::Agent);
        let e = Config::resolve("paper", "Hopper-v5", None, &["m.batch=\"big\"".into()])
            .unwrap_err()
            .to_string();
        assert!(e.contains("m.batch: invalid type"), "{e}");
        // An error about the whole table has no key in front.
        let e = Config::from_toml("", "here").unwrap_err().to_string();
        assert!(e.starts_with("here: missing field"), "{e}");
        let c = Config::resolve(
            "paper",
            "Hopper-v5",
            None,
            &["pi.target_bounds=\"free\"".into()],
        )
        .unwrap();
        assert_eq!(c.pi.target_bounds, TargetBounds::Free);
        assert_eq!(
            Config::from_toml(&c.to_toml(), "here").unwrap(),
            c,
            "written and read back"
        );
        for bad in ["refine.effort=-0.1", "refine.effort=nan"] {
            let e = Config::resolve("paper", "Hopper-v5", None, &[bad.into()]).unwrap_err();
            assert!(e.to_string().contains("refine.effort"), "{bad}: {e}");
        }
        let c =
            Config::resolve("paper", "Hopper-v5", None, &["refine.effort=1e-3".into()]).unwrap();
        assert_eq!(c.refine.effort, 1e-3);
        let e = Config::resolve("paper", "Hopper-v5", None, &["nokey".into()]).unwrap_err();
        assert!(e.to_string().contains("KEY=VALUE"), "{e}");
        // A launch share needs its launch, and is a share.
        let launch = |v: &[&str]| {
            let v: Vec<String> = v.iter().map(|s| s.to_string()).collect();
            Config::resolve("recovery", "Hopper-v5", None, &v)
        };
        let e = launch(&["recovery.launch_share=0.5"]).unwrap_err();
        assert!(e.to_string().contains("recovery.launch_steps"), "{e}");
        let e = launch(&["recovery.launch_share=1.5", "recovery.launch_steps=50"]).unwrap_err();
        assert!(e.to_string().contains("recovery.launch_share"), "{e}");
        let c = launch(&["recovery.launch_share=0.5", "recovery.launch_steps=50"]).unwrap();
        assert_eq!(
            (c.recovery.launch_steps, c.recovery.launch_share),
            (50, 0.5)
        );
        // Policy networks: one by default, not written then (a run's config.toml is as it was
        // before the key); several are written and read back; too few, too many, or several
        // with an average of one's weights are refused, naming the key.
        let plain = Config::resolve("paper", "Hopper-v5", None, &[]).unwrap();
        assert_eq!(plain.pi.members, 1);
        assert!(!plain.to_toml().contains("members"));
        let c = Config::resolve("paper", "Hopper-v5", None, &["pi.members=3".into()]).unwrap();
        assert_eq!(c.pi.members, 3);
        assert_eq!(Config::from_toml(&c.to_toml(), "here").unwrap(), c);
        for bad in [
            &["pi.members=0"][..],
            &["pi.members=17"],
            &["pi.members=2", "pi.average=0.5"],
        ] {
            let v: Vec<String> = bad.iter().map(|s| s.to_string()).collect();
            let e = Config::resolve("paper", "Hopper-v5", None, &v).unwrap_err();
            assert!(e.to_string().contains("pi.members"), "{bad:?}: {e}");
        }
    }

    #[test]
    fn overrides_over_a_resolved_config_and_what_changed() {
        let c = Config::resolve("paper", "Swimmer-v5", None, &[]).unwrap();
        let d = c
            .with_overrides(&[
                "iterations=40".into(),
                "admission.rule=\"top-fraction\"".into(),
            ])
            .unwrap();
        assert_eq!(d.iterations, 40);
        assert_eq!(d.admission.rule, AdmissionRule::TopFraction);
        let changes = c.changes_to(&d);
        let keys: Vec<&str> = changes.iter().map(|(k, _, _)| k.as_str()).collect();
        assert_eq!(keys, ["admission.rule", "iterations"]);
        assert_eq!(changes[0].1, "\"fooled\"");
        assert_eq!(changes[0].2, "\"top-fraction\"");
        assert!(c.changes_to(&c).is_empty());
        let e = c.with_overrides(&["admission.rul=1".into()]).unwrap_err();
        assert!(e.to_string().contains("rul"), "{e}");
        let e = c.with_overrides(&["iterations=-3".into()]).unwrap_err();
        assert!(e.to_string().contains("iterations"), "{e}");
    }
}
