//! A linear-quadratic regulator made from the environment itself: an expert that the project can
//! build with nothing but MuJoCo, used by `cilo demo`.
//!
//! The dynamics are linearised around an equilibrium `(qpos*, qvel* = 0, u = 0)` by central finite
//! differences of one environment step (`Env::reset_to_state` then `Env::step_into`), giving
//! `x' ~ A x + B u` on the observation `x` (which must be `[qpos, qvel]`, as for
//! InvertedPendulum-v5). The discrete Riccati equation is iterated to convergence and the gain
//! `K = (R + B'PB)^-1 B'PA` gives the policy `u = clip(-K (x - x*), bounds)`.

use envs::{Env, EnvError};
use thiserror::Error;

/// Errors while building an LQR controller.
#[derive(Debug, Error)]
pub enum LqrError {
    /// The environment failed.
    #[error(transparent)]
    Env(#[from] EnvError),
    /// The observation is not `[qpos, qvel]`.
    #[error("{env}: LQR needs the observation to be [qpos, qvel] ({} values), it has {obs}", .nq + .nv)]
    Observation {
        /// The environment.
        env: String,
        /// Its observation size.
        obs: usize,
        /// Its position coordinates.
        nq: usize,
        /// Its velocity coordinates.
        nv: usize,
    },
    /// The Riccati iteration did not converge.
    #[error(
        "the Riccati iteration did not converge (the linearised system may not be stabilisable)"
    )]
    NoConvergence,
}

/// A linear state-feedback controller `u = clip(-K (x - x*), low, high)`.
#[derive(Debug, Clone, PartialEq)]
pub struct LinearController {
    /// The gain, row-major (|a|, d).
    pub gain: Vec<f64>,
    /// The equilibrium observation x*.
    pub x_star: Vec<f64>,
    /// Lower action bounds.
    pub low: Vec<f64>,
    /// Upper action bounds.
    pub high: Vec<f64>,
}

impl LinearController {
    /// The action for observation `x`.
    pub fn act(&self, x: &[f64]) -> Vec<f64> {
        let d = self.x_star.len();
        (0..self.low.len())
            .map(|i| {
                let u: f64 = (0..d)
                    .map(|j| -self.gain[i * d + j] * (x[j] - self.x_star[j]))
                    .sum();
                u.clamp(self.low[i], self.high[i])
            })
            .collect()
    }
}

/// Builds the LQR controller of `env` around `qpos_star` (velocities zero, action zero), with
/// state cost `q` (diagonal, one entry per observation value) and action cost `r` (diagonal).
pub fn lqr_controller(
    env: &mut dyn Env,
    qpos_star: &[f64],
    q: &[f64],
    r: &[f64],
) -> Result<LinearController, LqrError> {
    let (nq, nv) = (env.nq(), env.nv());
    let d = env.obs_dim();
    let m = env.action_dim();
    if d != nq + nv || q.len() != d || r.len() != m || qpos_star.len() != nq {
        return Err(LqrError::Observation {
            env: env.id().to_string(),
            obs: d,
            nq,
            nv,
        });
    }
    let x_star: Vec<f64> = qpos_star
        .iter()
        .copied()
        .chain((0..nv).map(|_| 0.0))
        .collect();
    let u_star = vec![0.0; m];
    let mut next = |x: &[f64], u: &[f64]| -> Result<Vec<f64>, EnvError> {
        env.reset_to_state(&x[..nq], &x[nq..])?;
        let mut obs = vec![0.0; d];
        env.step_into(u, &mut obs)?;
        Ok(obs)
    };
    let eps = 1e-6;
    // A (d x d) and B (d x m), column by column.
    let mut a = vec![0.0; d * d];
    for j in 0..d {
        let (mut xp, mut xm) = (x_star.clone(), x_star.clone());
        xp[j] += eps;
        xm[j] -= eps;
        let (fp, fm) = (next(&xp, &u_star)?, next(&xm, &u_star)?);
        for i in 0..d {
            a[i * d + j] = (fp[i] - fm[i]) / (2.0 * eps);
        }
    }
    let mut b = vec![0.0; d * m];
    for j in 0..m {
        let (mut up, mut um) = (u_star.clone(), u_star.clone());
        up[j] += eps;
        um[j] -= eps;
        let (fp, fm) = (next(&x_star, &up)?, next(&x_star, &um)?);
        for i in 0..d {
            b[i * m + j] = (fp[i] - fm[i]) / (2.0 * eps);
        }
    }
    let gain = riccati_gain(&a, &b, q, r, d, m)?;
    let space = env.action_space();
    Ok(LinearController {
        gain,
        x_star,
        low: space.low.clone(),
        high: space.high.clone(),
    })
}

/// Iterates `P <- Q + A'PA - A'PB (R + B'PB)^-1 B'PA` and returns `K = (R + B'PB)^-1 B'PA`.
fn riccati_gain(
    a: &[f64],
    b: &[f64],
    q: &[f64],
    r: &[f64],
    d: usize,
    m: usize,
) -> Result<Vec<f64>, LqrError> {
    let mut p: Vec<f64> = (0..d * d)
        .map(|k| if k / d == k % d { q[k / d] } else { 0.0 })
        .collect();
    for _ in 0..100_000 {
        let pa = mat_mul(&p, a, d, d, d);
        let pb = mat_mul(&p, b, d, d, m);
        let at = transpose(a, d, d);
        let bt = transpose(b, d, m);
        let mut s = mat_mul(&bt, &pb, m, d, m);
        for i in 0..m {
            s[i * m + i] += r[i];
        }
        let k = solve(&s, &mat_mul(&bt, &pa, m, d, d), m, d).ok_or(LqrError::NoConvergence)?;
        let atpa = mat_mul(&at, &pa, d, d, d);
        let atpb = mat_mul(&at, &pb, d, d, m);
        let correction = mat_mul(&atpb, &k, d, m, d);
        let mut next = vec![0.0; d * d];
        let mut change = 0.0f64;
        let mut scale = 0.0f64;
        for i in 0..d {
            for j in 0..d {
                let v = if i == j { q[i] } else { 0.0 } + atpa[i * d + j] - correction[i * d + j];
                next[i * d + j] = v;
                change = change.max((v - p[i * d + j]).abs());
                scale = scale.max(v.abs());
            }
        }
        p = next;
        if !scale.is_finite() {
            return Err(LqrError::NoConvergence);
        }
        if change <= 1e-10 * scale.max(1.0) {
            return Ok(k);
        }
    }
    Err(LqrError::NoConvergence)
}

fn mat_mul(x: &[f64], y: &[f64], n: usize, k: usize, m: usize) -> Vec<f64> {
    let mut out = vec![0.0; n * m];
    for i in 0..n {
        for l in 0..k {
            let v = x[i * k + l];
            for j in 0..m {
                out[i * m + j] += v * y[l * m + j];
            }
        }
    }
    out
}

fn transpose(x: &[f64], n: usize, m: usize) -> Vec<f64> {
    let mut out = vec![0.0; n * m];
    for i in 0..n {
        for j in 0..m {
            out[j * n + i] = x[i * m + j];
        }
    }
    out
}

/// Solves `s X = rhs` for X (m x d) by Gaussian elimination with partial pivoting.
fn solve(s: &[f64], rhs: &[f64], m: usize, d: usize) -> Option<Vec<f64>> {
    let mut a = s.to_vec();
    let mut x = rhs.to_vec();
    for col in 0..m {
        let pivot =
            (col..m).max_by(|&i, &j| a[i * m + col].abs().total_cmp(&a[j * m + col].abs()))?;
        if a[pivot * m + col].abs() < 1e-300 {
            return None;
        }
        for j in 0..m {
            a.swap(col * m + j, pivot * m + j);
        }
        for j in 0..d {
            x.swap(col * d + j, pivot * d + j);
        }
        for row in 0..m {
            if row != col {
                let f = a[row * m + col] / a[col * m + col];
                for j in 0..m {
                    a[row * m + j] -= f * a[col * m + j];
                }
                for j in 0..d {
                    x[row * d + j] -= f * x[col * d + j];
                }
            }
        }
    }
    for row in 0..m {
        let f = a[row * m + row];
        for j in 0..d {
            x[row * d + j] /= f;
        }
    }
    Some(x)
}

impl crate::policy::Policy for LinearController {
    fn obs_dim(&self) -> usize {
        self.x_star.len()
    }

    fn act_dim(&self) -> usize {
        self.low.len()
    }

    fn act(&self, obs: &[f64], _step: usize, _rng: &mut dyn rand::RngCore) -> Vec<f64> {
        LinearController::act(self, obs)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn riccati_of_a_double_integrator() {
        // x = (position, velocity), dt = 0.1: the gain must stabilise A - BK.
        let dt = 0.1;
        let a = [1.0, dt, 0.0, 1.0];
        let b = [0.5 * dt * dt, dt];
        let k = riccati_gain(&a, &b, &[1.0, 1.0], &[0.1], 2, 1).unwrap();
        let closed = [
            a[0] - b[0] * k[0],
            a[1] - b[0] * k[1],
            a[2] - b[1] * k[0],
            a[3] - b[1] * k[1],
        ];
        // Eigenvalues of a 2x2 inside the unit circle: |det| < 1 and |trace| < 1 + det.
        let det = closed[0] * closed[3] - closed[1] * closed[2];
        let trace = closed[0] + closed[3];
        assert!(det.abs() < 1.0 && trace.abs() < 1.0 + det, "{k:?}");
    }
}
