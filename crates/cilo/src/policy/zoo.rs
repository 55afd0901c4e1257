//! Pretrained agents of the SB3 RL-Zoo: the agent zip (`data` JSON + `policy.pth`), and
//! `vecnormalize.pkl` / `config.yml` beside it. Deterministic actions in f64:
//!
//! * SAC / TQC: `actor.latent_pi.*` (ReLU), `actor.mu`; action = tanh(mu) scaled to the bounds.
//! * TD3: `actor.mu.*` (ReLU between, tanh after the last); scaled to the bounds.
//! * TRPO / PPO / A2C: `mlp_extractor.policy_net.*` (Tanh unless `policy_kwargs` says otherwise),
//!   `action_net`; action = mean clipped to the bounds.
//! * ARS: `action_net` (linear, usually bias-free, or a ReLU MLP); clipped to the bounds.
//!
//! Observations go through, in order: optional zero padding (Ant agents were trained on 111-dim
//! observations whose last 84 entries were zero), the time feature `1 - t / max_steps` when the
//! zoo config used `TimeFeatureWrapper`, and VecNormalize's `clip((obs - mean) / sqrt(var + eps))`.

use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};

use rand::RngCore;

use super::error::PolicyError;
use super::mlp::{sequential, Activation, Dense};
use super::torch::load_state_dict;
use super::vecnorm::{load_vecnormalize, ObsNormalizer};
use super::zipread;
use super::{BoxBounds, Policy};

/// The training algorithm, which fixes the network layout and the action post-processing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Algo {
    /// Soft Actor-Critic.
    Sac,
    /// Truncated Quantile Critics (sb3-contrib).
    Tqc,
    /// TD3.
    Td3,
    /// TRPO (sb3-contrib).
    Trpo,
    /// PPO.
    Ppo,
    /// A2C.
    A2c,
    /// Augmented Random Search (sb3-contrib).
    Ars,
}

/// How to treat the observation before the network.
#[derive(Debug, Clone, Default)]
pub struct ZooOptions {
    /// The environment's observation size, checked against the agent's.
    pub env_obs_dim: Option<usize>,
    /// Zero-pad observations shorter than the agent's input (needed for the Ant agents).
    pub zero_pad: bool,
    /// Override time-feature detection: `Some(Some(max_steps))` forces it on, `Some(None)` off.
    pub time_feature: Option<Option<usize>>,
    /// Override the VecNormalize file: `Some(Some(path))` uses that file, `Some(None)` none.
    pub vecnormalize: Option<Option<PathBuf>>,
}

enum Squash {
    /// tanh, then scaled from [-1, 1] to the bounds.
    TanhScale,
    /// Clip to the bounds.
    Clip,
}

/// A loaded zoo agent.
pub struct ZooPolicy {
    algo: Algo,
    hidden: Vec<Dense>,
    activation: Activation,
    head: Vec<Dense>,
    head_activation: Activation,
    squash: Squash,
    bounds: BoxBounds,
    normalizer: Option<ObsNormalizer>,
    time_feature: Option<usize>,
    agent_obs_dim: usize,
    env_obs_dim: usize,
}

impl std::fmt::Debug for ZooPolicy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ZooPolicy")
            .field("algo", &self.algo)
            .field("activation", &self.activation)
            .field("agent_obs_dim", &self.agent_obs_dim)
            .field("env_obs_dim", &self.env_obs_dim)
            .field("normalized", &self.normalizer.is_some())
            .field("time_feature", &self.time_feature)
            .finish()
    }
}

fn invalid(file: &str, reason: impl Into<String>) -> PolicyError {
    PolicyError::Invalid {
        file: file.to_string(),
        reason: reason.into(),
    }
}

/// Parses numpy's printed vector `[-1. -1.  1.]` (as in the zoo's `data` JSON).
fn parse_printed_vector(s: &str, file: &str, what: &str) -> Result<Vec<f64>, PolicyError> {
    if s.contains("...") {
        return Err(invalid(file, format!("{what} is abbreviated ('...')")));
    }
    s.trim()
        .trim_start_matches('[')
        .trim_end_matches(']')
        .split(|c: char| c.is_whitespace() || c == ',')
        .filter(|t| !t.is_empty())
        .map(|t| {
            t.parse::<f64>()
                .map_err(|_| invalid(file, format!("{what}: cannot parse '{t}'")))
        })
        .collect()
}

fn space_bounds(
    data: &serde_json::Value,
    key: &str,
    file: &str,
) -> Result<(Vec<f64>, Vec<f64>), PolicyError> {
    let space = data.get(key).ok_or_else(|| PolicyError::Missing {
        file: file.to_string(),
        what: format!("'{key}' in the data JSON"),
    })?;
    let get = |k: &str| -> Result<Vec<f64>, PolicyError> {
        let s = space
            .get(k)
            .and_then(|v| v.as_str())
            .ok_or_else(|| PolicyError::Missing {
                file: file.to_string(),
                what: format!("'{key}.{k}' in the data JSON"),
            })?;
        parse_printed_vector(s, file, &format!("{key}.{k}"))
    };
    let (low, high) = (get("low")?, get("high")?);
    if low.len() != high.len() {
        return Err(invalid(
            file,
            format!("{key}: low and high differ in length"),
        ));
    }
    Ok((low, high))
}

fn detect_algo(data: &serde_json::Value, path: &Path, file: &str) -> Result<Algo, PolicyError> {
    let module = data
        .pointer("/policy_class/__module__")
        .and_then(|v| v.as_str())
        .unwrap_or("");
    let from_module = match module {
        m if m.starts_with("stable_baselines3.sac") => Some(Algo::Sac),
        m if m.starts_with("sb3_contrib.tqc") => Some(Algo::Tqc),
        m if m.starts_with("stable_baselines3.td3") => Some(Algo::Td3),
        m if m.starts_with("sb3_contrib.ars") => Some(Algo::Ars),
        _ => None,
    };
    if let Some(a) = from_module {
        return Ok(a);
    }
    if module == "stable_baselines3.common.policies" || data.get("n_steps").is_some() {
        if data.get("cg_max_steps").is_some() {
            return Ok(Algo::Trpo);
        }
        if data.get("clip_range").is_some() {
            return Ok(Algo::Ppo);
        }
        return Ok(Algo::A2c);
    }
    // Fall back to the zoo's directory layout: .../ALGO/ENV_1/ENV.zip.
    let dir = path
        .parent()
        .and_then(Path::parent)
        .and_then(Path::file_name)
        .map(|s| s.to_string_lossy().to_lowercase());
    match dir.as_deref() {
        Some("sac") => Ok(Algo::Sac),
        Some("tqc") => Ok(Algo::Tqc),
        Some("td3") => Ok(Algo::Td3),
        Some("trpo") => Ok(Algo::Trpo),
        Some("ppo") => Ok(Algo::Ppo),
        Some("a2c") => Ok(Algo::A2c),
        Some("ars") => Ok(Algo::Ars),
        _ => Err(PolicyError::Unsupported {
            file: file.to_string(),
            reason: format!("cannot tell the algorithm (policy class module '{module}')"),
        }),
    }
}

fn activation_of(
    data: &serde_json::Value,
    default: Activation,
    file: &str,
) -> Result<Activation, PolicyError> {
    match data.pointer("/policy_kwargs/activation_fn") {
        None => Ok(default),
        Some(v) => {
            let s = v
                .as_str()
                .map(str::to_string)
                .or_else(|| v.get(":type:").map(|t| t.to_string()))
                .unwrap_or_default();
            Activation::from_torch_name(&s).ok_or_else(|| PolicyError::Unsupported {
                file: file.to_string(),
                reason: format!("activation_fn {s}"),
            })
        }
    }
}

/// Where the zoo keeps an agent's side files: `ENV-v3_1/ENV-v3.zip` -> `ENV-v3_1/ENV-v3/`.
fn side_dir(path: &Path) -> PathBuf {
    path.with_extension("")
}

fn time_feature_from_config(path: &Path) -> Option<usize> {
    let cfg = std::fs::read_to_string(side_dir(path).join("config.yml")).ok()?;
    if !cfg.contains("TimeFeatureWrapper") {
        return None;
    }
    let max_steps = cfg
        .split("max_steps")
        .nth(1)
        .and_then(|rest| {
            rest.trim_start_matches([':', ' ', '\n', '-'])
                .split(|c: char| !c.is_ascii_digit())
                .next()
                .and_then(|n| n.parse().ok())
        })
        .unwrap_or(1000);
    Some(max_steps)
}

impl ZooPolicy {
    /// Loads an agent zip. `vecnormalize.pkl` and `config.yml` are looked for in the zoo's
    /// side directory (the zip path without `.zip`) unless `options` overrides them.
    pub fn load(path: &Path, options: &ZooOptions) -> Result<Self, PolicyError> {
        let file = path.display().to_string();
        let f = File::open(path).map_err(|source| PolicyError::Os {
            file: file.clone(),
            action: "opening for reading",
            source,
        })?;
        let mut zip = zipread::open(BufReader::new(f), &file)?;
        let json = zipread::read_entry(&mut zip, "data", &file, 64 << 20)?;
        let data: serde_json::Value = serde_json::from_slice(&json)
            .map_err(|e| invalid(&file, format!("the 'data' entry is not JSON: {e}")))?;
        let pth = zipread::read_entry(&mut zip, "policy.pth", &file, zipread::MAX_ENTRY_BYTES)?;
        let sd = load_state_dict(&pth, &format!("{file}[policy.pth]"))?;
        let algo = detect_algo(&data, path, &file)?;
        let (low, high) = space_bounds(&data, "action_space", &file)?;
        let bounds = BoxBounds { low, high };
        let sd_file = format!("{file}[policy.pth]");
        let (hidden, activation, head, head_activation, squash) = match algo {
            Algo::Sac | Algo::Tqc => (
                sequential(&sd, "actor.latent_pi", &sd_file)?,
                activation_of(&data, Activation::Relu, &file)?,
                vec![Dense::from_state(&sd, "actor.mu", &sd_file)?],
                Activation::Identity,
                Squash::TanhScale,
            ),
            Algo::Td3 => (
                Vec::new(),
                Activation::Identity,
                sequential(&sd, "actor.mu", &sd_file)?,
                activation_of(&data, Activation::Relu, &file)?,
                // TD3's actor ends in tanh, like SAC's squashing.
                Squash::TanhScale,
            ),
            Algo::Trpo | Algo::Ppo | Algo::A2c => (
                sequential(&sd, "mlp_extractor.policy_net", &sd_file)?,
                activation_of(&data, Activation::Tanh, &file)?,
                vec![Dense::from_state(&sd, "action_net", &sd_file)?],
                Activation::Identity,
                Squash::Clip,
            ),
            Algo::Ars => {
                let head = if sd.contains_key("action_net.weight") {
                    vec![Dense::from_state(&sd, "action_net", &sd_file)?]
                } else {
                    sequential(&sd, "action_net", &sd_file)?
                };
                (
                    Vec::new(),
                    Activation::Identity,
                    head,
                    activation_of(&data, Activation::Relu, &file)?,
                    Squash::Clip,
                )
            }
        };
        let first = hidden
            .first()
            .or(head.first())
            .ok_or_else(|| PolicyError::Unsupported {
                file: file.clone(),
                reason: format!("no actor layers found for {algo:?}"),
            })?;
        let agent_obs_dim = first.inputs;
        for w in hidden
            .iter()
            .chain(head.iter())
            .collect::<Vec<_>>()
            .windows(2)
        {
            if w[0].outputs != w[1].inputs {
                return Err(invalid(&sd_file, "actor layers do not chain"));
            }
        }
        let act_out = head.last().map_or(0, |l| l.outputs);
        if act_out != bounds.low.len() {
            return Err(invalid(
                &file,
                format!(
                    "the actor outputs {act_out} actions but the action space has {}",
                    bounds.low.len()
                ),
            ));
        }
        let vn_path = match &options.vecnormalize {
            Some(p) => p.clone(),
            None => Some(side_dir(path).join("vecnormalize.pkl")).filter(|p| p.exists()),
        };
        let normalizer = match vn_path {
            Some(p) => {
                let vfile = p.display().to_string();
                let bytes = std::fs::read(&p).map_err(|source| PolicyError::Os {
                    file: vfile.clone(),
                    action: "reading",
                    source,
                })?;
                let n = load_vecnormalize(&bytes, &vfile)?;
                if let Some(n) = &n {
                    if n.mean.len() != agent_obs_dim {
                        return Err(PolicyError::Dims {
                            file: vfile,
                            reason: format!(
                                "normalises {} dimensions but the agent takes {agent_obs_dim}",
                                n.mean.len()
                            ),
                        });
                    }
                }
                n
            }
            None => None,
        };
        let time_feature = match options.time_feature {
            Some(t) => t,
            None => time_feature_from_config(path),
        };
        let base_dim = agent_obs_dim - usize::from(time_feature.is_some());
        let env_obs_dim = options.env_obs_dim.unwrap_or(base_dim);
        if env_obs_dim > base_dim || (env_obs_dim < base_dim && !options.zero_pad) {
            return Err(PolicyError::Dims {
                file,
                reason: format!(
                    "the agent expects {base_dim}-dim observations{} but the environment gives {env_obs_dim}{}",
                    if time_feature.is_some() { " (plus a time feature)" } else { "" },
                    if env_obs_dim < base_dim { "; enable zero padding to feed it anyway" } else { "" }
                ),
            });
        }
        Ok(ZooPolicy {
            algo,
            hidden,
            activation,
            head,
            head_activation,
            squash,
            bounds,
            normalizer,
            time_feature,
            agent_obs_dim,
            env_obs_dim,
        })
    }

    /// The algorithm.
    pub fn algo(&self) -> Algo {
        self.algo
    }

    /// The network's input size (after padding and time feature).
    pub fn agent_obs_dim(&self) -> usize {
        self.agent_obs_dim
    }

    /// Whether observations are normalised with VecNormalize statistics.
    pub fn normalizes(&self) -> bool {
        self.normalizer.is_some()
    }

    /// The time feature's `max_steps`, when the agent uses one.
    pub fn time_feature(&self) -> Option<usize> {
        self.time_feature
    }

    /// The action bounds from the agent's action space.
    pub fn bounds(&self) -> &BoxBounds {
        &self.bounds
    }

    /// The network input for an environment observation at episode step `step`.
    pub fn preprocess(&self, obs: &[f64], step: usize) -> Vec<f64> {
        let base = self.agent_obs_dim - usize::from(self.time_feature.is_some());
        let mut x: Vec<f64> = obs.iter().copied().take(base).collect();
        x.resize(base, 0.0);
        if let Some(max_steps) = self.time_feature {
            x.push(1.0 - step as f64 / max_steps.max(1) as f64);
        }
        if let Some(n) = &self.normalizer {
            n.apply(&mut x);
        }
        x
    }

    fn forward(&self, mut x: Vec<f64>) -> Vec<f64> {
        for l in &self.hidden {
            x = l.forward(&x);
            self.activation.apply(&mut x);
        }
        let n = self.head.len();
        for (i, l) in self.head.iter().enumerate() {
            x = l.forward(&x);
            if i + 1 < n {
                self.head_activation.apply(&mut x);
            }
        }
        let (lo, hi) = (&self.bounds.low, &self.bounds.high);
        match self.squash {
            Squash::TanhScale => {
                for (i, v) in x.iter_mut().enumerate() {
                    *v = lo[i] + 0.5 * (v.tanh() + 1.0) * (hi[i] - lo[i]);
                }
            }
            Squash::Clip => {
                for (i, v) in x.iter_mut().enumerate() {
                    *v = v.clamp(lo[i], hi[i]);
                }
            }
        }
        x
    }
}

impl Policy for ZooPolicy {
    fn obs_dim(&self) -> usize {
        self.env_obs_dim
    }

    fn act_dim(&self) -> usize {
        self.bounds.low.len()
    }

    fn act(&self, obs: &[f64], step: usize, _rng: &mut dyn RngCore) -> Vec<f64> {
        self.forward(self.preprocess(obs, step))
    }
}
