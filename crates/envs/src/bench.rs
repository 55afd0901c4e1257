//! Throughput measurements with random actions (used by `cilo bench envs`).

use std::time::Instant;

use crate::{make, Env, EnvError, VecEnv};

/// Env steps per second of one env on the calling thread, with uniformly random actions
/// (pre-drawn) and a reset whenever an episode ends; `steps` timed after `steps / 10` warm-up.
pub fn single_env_rate(spec: &str, steps: usize) -> Result<f64, EnvError> {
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
