//! The registry: env ids, their models and defaults, and [`make`].

use crate::gym_env::{Common, GymEnv, Task};
use crate::params::{def, describe, ParamDef, Params, Value};
use crate::sim::Sim;
use crate::tasks::{ant, half_cheetah, hopper, inverted_pendulum, swimmer, walker2d};
use crate::{BoxSpace, Env, EnvError};

/// One registered environment.
struct Entry {
    id: &'static str,
    /// File name in Gymnasium's `assets/` (copied into this crate's `assets/`).
    model: &'static str,
    xml: &'static str,
    frame_skip: usize,
    defs: &'static [ParamDef],
    build: fn(&Params, Common, Sim) -> Box<dyn Env>,
}

fn boxed<T: Task>(task: T, common: Common, sim: Sim) -> Box<dyn Env> {
    Box::new(GymEnv::new(common, task, sim))
}

const ENTRIES: &[Entry] = &[
    Entry {
        id: "Hopper-v5",
        model: "hopper.xml",
        xml: include_str!("../assets/hopper.xml"),
        frame_skip: 4,
        defs: hopper::DEFS,
        build: |p, c, s| boxed(hopper::Hopper::new(p), c, s),
    },
    Entry {
        id: "HalfCheetah-v5",
        model: "half_cheetah.xml",
        xml: include_str!("../assets/half_cheetah.xml"),
        frame_skip: 5,
        defs: half_cheetah::DEFS,
        build: |p, c, s| boxed(half_cheetah::HalfCheetah::new(p), c, s),
    },
    Entry {
        id: "Ant-v5",
        model: "ant.xml",
        xml: include_str!("../assets/ant.xml"),
        frame_skip: 5,
        defs: ant::DEFS,
        build: |p, c, s| boxed(ant::Ant::new(p), c, s),
    },
    Entry {
        id: "Swimmer-v5",
        model: "swimmer.xml",
        xml: include_str!("../assets/swimmer.xml"),
        frame_skip: 4,
        defs: swimmer::DEFS,
        build: |p, c, s| boxed(swimmer::Swimmer::new(p), c, s),
    },
    Entry {
        id: "InvertedPendulum-v5",
        model: "inverted_pendulum.xml",
        xml: include_str!("../assets/inverted_pendulum.xml"),
        frame_skip: 2,
        defs: inverted_pendulum::DEFS,
        build: |p, c, s| boxed(inverted_pendulum::InvertedPendulum::new(p), c, s),
    },
    Entry {
        id: "Walker2d-v5",
        model: "walker2d_v5.xml",
        xml: include_str!("../assets/walker2d_v5.xml"),
        frame_skip: 4,
        defs: walker2d::DEFS,
        build: |p, c, s| boxed(walker2d::Walker2d::new(p), c, s),
    },
];

/// The registered ids, in registry order.
pub fn ids() -> Vec<&'static str> {
    ENTRIES.iter().map(|e| e.id).collect()
}

/// The options every env has, besides the task's own: the `TimeLimit` and the frame skip.
fn all_defs(e: &Entry) -> Vec<ParamDef> {
    let mut defs = e.defs.to_vec();
    defs.push(def("frame_skip", Value::Count(e.frame_skip)));
    defs.push(def("max_episode_steps", Value::Count(1000)));
    defs
}

/// Makes an environment from a spec: a registered id, optionally followed by keyword options
/// with Gymnasium's names, each introduced by `:` (or `,`), e.g. `Hopper-v5`,
/// `Ant-v5:include_cfrc_ext_in_observation=false`,
/// `Hopper-v5:ctrl_cost_weight=0.01:healthy_z_range=0.5..inf`. Besides each task's own
/// options, every env takes `frame_skip` and `max_episode_steps` (default 1000).
pub fn make(spec: &str) -> Result<Box<dyn Env>, EnvError> {
    let mut parts = spec.split([':', ',']).filter(|s| !s.trim().is_empty());
    let id = parts.next().unwrap_or("").trim();
    let Some(entry) = ENTRIES.iter().find(|e| e.id == id) else {
        return Err(EnvError::UnknownId {
            id: id.to_string(),
            valid: ids().join(", "),
        });
    };
    let options: Vec<&str> = parts.collect();
    let params = Params::parse(entry.id, &all_defs(entry), &options)?;
    let common = Common {
        id: entry.id,
        frame_skip: params.count("frame_skip"),
        max_episode_steps: params.count("max_episode_steps"),
    };
    let sim = Sim::load(entry.model, entry.xml, entry.id)?;
    Ok((entry.build)(&params, common, sim))
}

/// What `cilo envs` lists about one environment (with default options).
#[derive(Debug, Clone)]
pub struct EnvInfo {
    /// The id.
    pub id: &'static str,
    /// The MJCF file (from Gymnasium 1.4's `assets/`).
    pub model: &'static str,
    /// Observation space.
    pub observation_space: BoxSpace,
    /// Action space.
    pub action_space: BoxSpace,
    /// `model.nq`.
    pub nq: usize,
    /// `model.nv`.
    pub nv: usize,
    /// Time per step.
    pub dt: f64,
    /// Time limit in steps.
    pub max_episode_steps: usize,
    /// The keyword options with their defaults, `name=default, ...`.
    pub options: String,
}

/// Every registered environment with its sizes and bounds (this loads each model once).
pub fn registry() -> Result<Vec<EnvInfo>, EnvError> {
    ENTRIES
        .iter()
        .map(|e| {
            let env = make(e.id)?;
            Ok(EnvInfo {
                id: e.id,
                model: e.model,
                observation_space: env.observation_space().clone(),
                action_space: env.action_space().clone(),
                nq: env.nq(),
                nv: env.nv(),
                dt: env.dt(),
                max_episode_steps: env.max_episode_steps(),
                options: describe(&all_defs(e)),
            })
        })
        .collect()
}
