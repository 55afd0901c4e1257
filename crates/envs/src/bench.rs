//! Throughput measurements with random actions (used by `cilo bench envs`).

use std::time::Instant;

use crate::sim::{mujoco_time, profile_mujoco};
use crate::{make, Env, EnvError, VecEnv};

/// Env steps per second of one env on the calling thread, with uniformly random actions
/// (pre-drawn) and a reset whenever an episode ends; `steps` timed after `steps / 10` warm-up.
pub fn single_env_rate(spec: &str, steps: usize) -> Result<f64, EnvError> {
    single_env_loop(spec, steps, || {})
}

/// [`single_env_rate`], calling `before_timing` between the warm-up and the timed steps.
fn single_env_loop(
    spec: &str,
    steps: usize,
    before_timing: impl FnOnce(),
) -> Result<f64, EnvError> {
    let mut env = make(spec)?;
    let a = env.action_dim();
    let rows = 1000;
    let actions = env.action_space().sample_batch(rows, 0);
    let mut obs = vec![0.0; env.obs_dim()];
    env.reset_into(Some(0), &mut obs)?;
    let mut run = |env: &mut Box<dyn Env>, n: usize| -> Result<(), EnvError> {
        for t in 0..n {
            let k = t % rows;
            let o = env.step_into(&actions[k * a..(k + 1) * a], &mut obs)?;
            if o.terminated || o.truncated {
                env.reset_into(None, &mut obs)?;
            }
        }
        Ok(())
    };
    run(&mut env, steps / 10)?;
    before_timing();
    let t0 = Instant::now();
    run(&mut env, steps.max(1))?;
    Ok(steps.max(1) as f64 / t0.elapsed().as_secs_f64())
}

/// Env steps per second (summed over the copies) of a [`VecEnv`] of `copies` copies on
/// `threads` threads, with random actions and automatic reset; about `steps` env steps timed.
pub fn vec_env_rate(
    spec: &str,
    copies: usize,
    threads: usize,
    steps: usize,
) -> Result<f64, EnvError> {
    let mut venv = VecEnv::new(spec, copies, threads)?;
    let a = venv.action_dim();
    let batches = 64;
    let actions = venv.action_space().sample_batch(batches * copies, 0);
    venv.reset(Some(0));
    let run = |venv: &mut VecEnv, n: usize| -> Result<(), EnvError> {
        for t in 0..n {
            let k = t % batches;
            venv.step(&actions[k * copies * a..(k + 1) * copies * a])?;
        }
        Ok(())
    };
    let iters = steps.div_ceil(copies).max(1);
    run(&mut venv, iters / 10)?;
    let t0 = Instant::now();
    run(&mut venv, iters)?;
    Ok((iters * copies) as f64 / t0.elapsed().as_secs_f64())
}

/// The rate libmujoco alone allows one env: [`single_env_rate`]'s loop with the time inside
/// libmujoco's calls (stepping, `mj_rnePostConstraint`, reset) measured; returns `(steps/s,
/// steps/s counting only that time)`. No binding of the same library can step one env faster
/// than the second figure on this machine.
pub fn mujoco_only_rate(spec: &str, steps: usize) -> Result<(f64, f64), EnvError> {
    let result = single_env_loop(spec, steps, || profile_mujoco(true));
    let spent = mujoco_time().as_secs_f64();
    profile_mujoco(false);
    let rate = result?;
    Ok((rate, steps.max(1) as f64 / spent))
}

/// Summed env steps per second of `threads` independent single envs, one per thread, started
/// together: what the cores give with no coordination at all, the ceiling of a vectorised env.
pub fn independent_rate(spec: &str, threads: usize, steps: usize) -> Result<f64, EnvError> {
    let rates: Vec<Result<f64, EnvError>> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..threads.max(1))
            .map(|_| s.spawn(|| single_env_rate(spec, steps)))
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
            .collect()
    });
    rates.into_iter().sum()
}
