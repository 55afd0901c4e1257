//! SB3's `vecnormalize.pkl`: the running mean and variance of observations, read with the
//! restricted unpickler (VecNormalize, RunningMeanStd and gym spaces are plain attribute bags).

use super::error::PolicyError;
use super::pickle::{unpickle, Value};

/// Observation normalisation: `clip((obs - mean) / sqrt(var + epsilon), -clip, clip)`.
#[derive(Debug, Clone, PartialEq)]
pub struct ObsNormalizer {
    /// Running mean.
    pub mean: Vec<f64>,
    /// Running variance.
    pub var: Vec<f64>,
    /// Added to the variance.
    pub epsilon: f64,
    /// Clip bound.
    pub clip: f64,
}

impl ObsNormalizer {
    /// Normalises `obs` in place (it must have `mean.len()` entries; extra entries are left).
    pub fn apply(&self, obs: &mut [f64]) {
        for ((x, m), v) in obs.iter_mut().zip(&self.mean).zip(&self.var) {
            *x = ((*x - m) / (v + self.epsilon).sqrt()).clamp(-self.clip, self.clip);
        }
    }
}

fn vecnorm_allowed(module: &str, name: &str) -> bool {
    matches!(
        (module, name),
        (
            "stable_baselines3.common.vec_env.vec_normalize",
            "VecNormalize"
        ) | (
            "stable_baselines3.common.running_mean_std",
            "RunningMeanStd"
        ) | ("gym.spaces.box", "Box")
            | ("gymnasium.spaces.box", "Box")
            | ("numpy.core.multiarray", "_reconstruct")
            | ("numpy._core.multiarray", "_reconstruct")
            | ("numpy.core.multiarray", "scalar")
            | ("numpy._core.multiarray", "scalar")
            | ("numpy", "ndarray")
            | ("numpy", "dtype")
            | ("numpy.random._pickle", "__randomstate_ctor")
            | ("numpy.random._pickle", "__bit_generator_ctor")
            | ("numpy.random._pickle", "__generator_ctor")
            | ("collections", "OrderedDict")
    )
}

fn invalid(file: &str, reason: impl Into<String>) -> PolicyError {
    PolicyError::Invalid {
        file: file.to_string(),
        reason: reason.into(),
    }
}

fn state(v: &Value) -> Option<Value> {
    match v {
        Value::Object(o) => o.borrow().state.clone(),
        _ => None,
    }
}

fn class_name(v: &Value) -> Option<String> {
    match v {
        Value::Object(o) => Some(o.borrow().class.name.clone()),
        _ => None,
    }
}

/// Decodes a pickled numpy array (`_reconstruct` + BUILD state) to f64.
pub fn ndarray_f64(v: &Value, file: &str, what: &str) -> Result<Vec<f64>, PolicyError> {
    if class_name(v).as_deref() != Some("_reconstruct") {
        return Err(invalid(
            file,
            format!("{what} is a {}, not a numpy array", v.kind()),
        ));
    }
    let st = state(v)
        .and_then(|s| s.items())
        .ok_or_else(|| invalid(file, format!("{what}: numpy array without state")))?;
    let [_version, shape, dtype, fortran, raw] = st.as_slice() else {
        return Err(invalid(
            file,
            format!("{what}: unexpected numpy array state"),
        ));
    };
    let shape: Vec<usize> = shape
        .items()
        .and_then(|xs| {
            xs.iter()
                .map(|x| x.as_int().and_then(|i| usize::try_from(i).ok()))
                .collect()
        })
        .ok_or_else(|| invalid(file, format!("{what}: bad shape")))?;
    if matches!(fortran, Value::Bool(true)) && shape.iter().filter(|&&d| d > 1).count() > 1 {
        return Err(invalid(
            file,
            format!("{what}: Fortran-order arrays are not supported"),
        ));
    }
    let descr = match dtype {
        Value::Object(o) => o
            .borrow()
            .args
            .first()
            .and_then(|a| a.as_str().map(str::to_string)),
        _ => None,
    }
    .ok_or_else(|| invalid(file, format!("{what}: bad dtype")))?;
    let order = state(dtype)
        .and_then(|s| s.items())
        .and_then(|s| s.get(1).and_then(|o| o.as_str().map(str::to_string)))
        .unwrap_or_else(|| "<".to_string());
    let size = match descr.as_str() {
        "f8" | "i8" => 8,
        "f4" | "i4" => 4,
        other => {
            return Err(invalid(
                file,
                format!("{what}: unsupported dtype '{other}' (supported: f8, f4, i8, i4)"),
            ))
        }
    };
    if order == ">" {
        return Err(invalid(
            file,
            format!("{what}: big-endian arrays are not supported"),
        ));
    }
    let bytes = match raw {
        Value::Bytes(b) => b.clone(),
        other => return Err(invalid(file, format!("{what}: data is a {}", other.kind()))),
    };
    let count = shape
        .iter()
        .try_fold(1usize, |a, &d| a.checked_mul(d))
        .ok_or_else(|| invalid(file, format!("{what}: shape overflows")))?;
    if count.checked_mul(size) != Some(bytes.len()) {
        return Err(PolicyError::TooLarge {
            file: file.to_string(),
            what: format!("{what} of shape {shape:?}"),
            needed: (count as u64).saturating_mul(size as u64),
            available: bytes.len() as u64,
        });
    }
    Ok(bytes
        .chunks_exact(size)
        .map(|c| match descr.as_str() {
            "f8" => f64::from_le_bytes(c.try_into().unwrap_or([0; 8])),
            "i8" => i64::from_le_bytes(c.try_into().unwrap_or([0; 8])) as f64,
            "f4" => f32::from_le_bytes(c.try_into().unwrap_or([0; 4])) as f64,
            _ => i32::from_le_bytes(c.try_into().unwrap_or([0; 4])) as f64,
        })
        .collect())
}

/// Reads the observation normaliser from the bytes of a `vecnormalize.pkl`. Returns `None` when
/// the file says observations are not normalised (`norm_obs = False`).
pub fn load_vecnormalize(bytes: &[u8], file: &str) -> Result<Option<ObsNormalizer>, PolicyError> {
    let root = unpickle(bytes, file, &vecnorm_allowed, false)?;
    if class_name(&root).as_deref() != Some("VecNormalize") {
        return Err(invalid(
            file,
            format!("holds a {}, expected a VecNormalize", root.kind()),
        ));
    }
    let st = state(&root).ok_or_else(|| invalid(file, "VecNormalize without state"))?;
    if matches!(st.get("norm_obs"), Some(Value::Bool(false))) {
        return Ok(None);
    }
    let rms = st.get("obs_rms").ok_or_else(|| PolicyError::Missing {
        file: file.to_string(),
        what: "attribute 'obs_rms'".into(),
    })?;
    let rms_state = state(&rms).ok_or_else(|| invalid(file, "obs_rms has no state"))?;
    let field = |k: &str| {
        rms_state.get(k).ok_or_else(|| PolicyError::Missing {
            file: file.to_string(),
            what: format!("attribute 'obs_rms.{k}'"),
        })
    };
    let mean = ndarray_f64(&field("mean")?, file, "obs_rms.mean")?;
    let var = ndarray_f64(&field("var")?, file, "obs_rms.var")?;
    if mean.len() != var.len() {
        return Err(invalid(
            file,
            "obs_rms.mean and obs_rms.var differ in length",
        ));
    }
    let num = |k: &str, default: f64| st.get(k).and_then(|v| v.as_f64()).unwrap_or(default);
    Ok(Some(ObsNormalizer {
        mean,
        var,
        epsilon: num("epsilon", 1e-8),
        clip: num("clip_obs", 10.0),
    }))
}
