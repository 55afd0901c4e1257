//! The MuJoCo glue: one model (shared between copies) and one `mjData`, with the operations the
//! Gymnasium `MujocoEnv` base class performs.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Duration, Instant};

use mujoco_rs::prelude::{MjData, MjLogMessage, MjModel, MjtLogLevel};

use crate::EnvError;

/// A loaded MuJoCo model and its simulation state.
pub(crate) struct Sim {
    data: MjData<Arc<MjModel>>,
    /// Number of position coordinates.
    pub nq: usize,
    /// Number of degrees of freedom.
    pub nv: usize,
    /// Number of bodies, world included.
    pub nbody: usize,
    /// The model's integration time step.
    pub timestep: f64,
}

/// Whether [`Sim`] times its calls into libmujoco (see [`mujoco_time`]).
static PROFILE: AtomicBool = AtomicBool::new(false);
/// Nanoseconds spent inside libmujoco's `mj_step`, `mj_rnePostConstraint`, `mj_resetData` and
/// `mj_forward` while [`PROFILE`] was on, over every thread.
static MUJOCO_NANOS: AtomicU64 = AtomicU64::new(0);

/// Switches the timing of libmujoco's calls on (and zeroes the total) or off. Used by
/// `cilo bench envs` for the rate libmujoco alone allows; it costs two clock reads per call.
pub fn profile_mujoco(on: bool) {
    MUJOCO_NANOS.store(0, Ordering::SeqCst);
    PROFILE.store(on, Ordering::SeqCst);
}

/// Time spent inside libmujoco since [`profile_mujoco`]`(true)`.
pub fn mujoco_time() -> Duration {
    Duration::from_nanos(MUJOCO_NANOS.load(Ordering::SeqCst))
}

/// Runs `f` (a call into libmujoco), timed when profiling is on.
#[inline]
fn timed<R>(f: impl FnOnce() -> R) -> R {
    if !PROFILE.load(Ordering::Relaxed) {
        return f();
    }
    let t0 = Instant::now();
    let r = f();
    MUJOCO_NANOS.fetch_add(t0.elapsed().as_nanos() as u64, Ordering::Relaxed);
    r
}

/// Loads (once per process) the model of an embedded XML file.
fn model(name: &'static str, xml: &'static str, env: &str) -> Result<Arc<MjModel>, EnvError> {
    static MODELS: OnceLock<Mutex<HashMap<&'static str, Arc<MjModel>>>> = OnceLock::new();
    let models = MODELS.get_or_init(|| {
        quiet_mujoco_log();
        Mutex::new(HashMap::new())
    });
    let mut models = models.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(m) = models.get(name) {
        return Ok(m.clone());
    }
    let m = MjModel::from_xml_string(xml).map_err(|e| EnvError::Mujoco {
        env: env.to_string(),
        message: format!("loading {name}: {e}"),
    })?;
    let m = Arc::new(m);
    models.insert(name, m.clone());
    Ok(m)
}

/// MuJoCo's default log handler prints to stdout (which `--json` output must own) and writes
/// `MUJOCO_LOG.TXT` into the working directory. Route its messages to stderr instead, leaving out
/// the compiler's deprecation notice for `settotalmass`, which Gymnasium's models use.
fn quiet_mujoco_log() {
    fn handler(message: &MjLogMessage) {
        let subject = message.subject();
        let level = message.level();
        let serious = matches!(level, MjtLogLevel::mjLOG_ERROR | MjtLogLevel::mjLOG_WARNING);
        if !serious || subject.contains("settotalmass") {
            return;
        }
        // Unstable simulations warn at every step; show the first few only.
        static SHOWN: AtomicUsize = AtomicUsize::new(0);
        let n = SHOWN.fetch_add(1, Ordering::Relaxed);
        if n == 10 {
            eprintln!("MuJoCo: further warnings are not shown");
        }
        if n >= 10 {
            return;
        }
        match message.body() {
            Some(body) if !body.is_empty() => eprintln!("MuJoCo {level:?}: {subject}\n{body}"),
            _ => eprintln!("MuJoCo {level:?}: {subject}"),
        }
    }
    // The handler enables every info topic; switch them off again (informational messages
    // such as compile timings cost time and are dropped anyway).
    unsafe {
        mujoco_rs::logging::set_log_handler(handler);
        let config = mujoco_rs::wrappers::mj_logging::log_config().with_topics(0);
        mujoco_rs::wrappers::mj_logging::set_log_config(config);
    }
}

impl Sim {
    /// Loads the embedded model `name` (an XML string) for environment `env`.
    pub fn load(name: &'static str, xml: &'static str, env: &str) -> Result<Self, EnvError> {
        let model = model(name, xml, env)?;
        let (nq, nv, nbody, timestep) = {
            let f = model.ffi();
            (
                f.nq as usize,
                f.nv as usize,
                f.nbody as usize,
                f.opt.timestep,
            )
        };
        let data = MjData::try_new(model).map_err(|e| EnvError::Mujoco {
            env: env.to_string(),
            message: format!("allocating mjData: {e}"),
        })?;
        Ok(Self {
            data,
            nq,
            nv,
            nbody,
            timestep,
        })
    }

    /// The model's default configuration (`qpos0`).
    pub fn qpos0(&self) -> Vec<f64> {
        self.data.model().qpos0().to_vec()
    }

    /// Actuator control ranges `(low, high)`: `actuator_ctrlrange`, which is what Gymnasium's
    /// action space is made of.
    pub fn ctrl_range(&self) -> (Vec<f64>, Vec<f64>) {
        self.data
            .model()
            .actuator_ctrlrange()
            .iter()
            .map(|r| (r[0], r[1]))
            .unzip()
    }

    /// Generalised positions.
    pub fn qpos(&self) -> &[f64] {
        self.data.qpos()
    }

    /// Generalised velocities.
    pub fn qvel(&self) -> &[f64] {
        self.data.qvel()
    }

    /// Cartesian position of body `b`'s frame.
    pub fn xpos(&self, b: usize) -> [f64; 3] {
        self.data.xpos()[b]
    }

    /// Com-based external forces on every body (`nbody` rows of 6), valid after
    /// [`Sim::step`] with `rne_post_constraint`.
    pub fn cfrc_ext(&self) -> &[[f64; 6]] {
        self.data.cfrc_ext()
    }

    /// `mj_resetData`.
    pub fn reset_data(&mut self) {
        timed(|| self.data.reset());
    }

    /// Gymnasium's `MujocoEnv.set_state`: writes qpos and qvel, then `mj_forward`.
    /// Lengths must already be checked.
    pub fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) {
        self.data.qpos_mut().copy_from_slice(qpos);
        self.data.qvel_mut().copy_from_slice(qvel);
        timed(|| self.data.forward());
    }

    /// Gymnasium's `do_simulation`: writes `ctrl` (MuJoCo clamps it to the control range),
    /// steps `n` times and, where the task reads contact forces, runs `mj_rnePostConstraint`
    /// (it only computes `cacc`/`cfrc_int`/`cfrc_ext`, which no later step reads).
    pub fn step(&mut self, ctrl: &[f64], n: usize, rne_post_constraint: bool) {
        self.data.ctrl_mut().copy_from_slice(ctrl);
        timed(|| {
            for _ in 0..n {
                self.data.step();
            }
            if rne_post_constraint {
                self.data.rne_post_constraint();
            }
        });
    }
}
