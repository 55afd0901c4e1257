//! Replay parity with Gymnasium 1.4.0 on MuJoCo 3.17.0 (the Python in `.venv`, made by
//! `scripts/setup`): for every task, several initial states and 1000-step action sequences
//! (random, beyond the control range, and ones that make the body fall) give the same
//! observations, rewards and flags to 1e-9.

use std::fmt::Write as _;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const TOL: f64 = 1e-9;
const STEPS: usize = 1000;

/// The venv's Python; the test fails (never skips) when it is missing.
fn python() -> PathBuf {
    if let Some(p) = std::env::var_os("CILO_PYTHON") {
        return PathBuf::from(p);
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let py = root.join(".venv/bin/python");
    assert!(
        py.exists(),
        "{} is missing: run scripts/setup (it creates the venv with gymnasium==1.4.0 and \
         mujoco==3.17.0 that this parity test needs)",
        py.display()
    );
    py
}

fn write_f64(path: &Path, v: &[f64]) {
    let bytes: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
    fs::write(path, bytes).unwrap();
}

fn read_f64(path: &Path) -> Vec<f64> {
    fs::read(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
        .collect()
}

fn read_flags(path: &Path) -> Vec<bool> {
    fs::read(path).unwrap().iter().map(|&b| b != 0).collect()
}

struct Case {
    name: String,
    spec: &'static str,
    gym_id: &'static str,
    kwargs: &'static str,
    qpos0: Vec<f64>,
    qvel0: Vec<f64>,
    actions: Vec<f64>,
}

/// Action sequences: uniform in the control range, uniform in twice the range (MuJoCo clamps,
/// the control cost does not), and a constant extreme action (makes walkers fall).
fn actions(kind: usize, low: &[f64], high: &[f64], rng: &mut ChaCha8Rng) -> Vec<f64> {
    let mut out = Vec::with_capacity(STEPS * low.len());
    for t in 0..STEPS {
        for (j, (lo, hi)) in low.iter().zip(high).enumerate() {
            let (mid, half) = ((lo + hi) / 2.0, (hi - lo) / 2.0);
            out.push(match kind {
                0 => lo + (hi - lo) * rng.random::<f64>(),
                1 => mid + 2.0 * half * (2.0 * rng.random::<f64>() - 1.0),
                _ => {
                    let sign = if (j + t / 200) % 2 == 0 { 1.0 } else { -1.0 };
                    mid + sign * half
                }
            });
        }
    }
    out
}

fn cases() -> Vec<Case> {
    let tasks: &[(&str, &str, &str)] = &[
        ("Hopper-v5", "Hopper-v5", "{}"),
        ("HalfCheetah-v5", "HalfCheetah-v5", "{}"),
        ("Ant-v5", "Ant-v5", "{}"),
        (
            "Ant-v5:include_cfrc_ext_in_observation=false",
            "Ant-v5",
            r#"{"include_cfrc_ext_in_observation": false}"#,
        ),
        ("Swimmer-v5", "Swimmer-v5", "{}"),
        ("InvertedPendulum-v5", "InvertedPendulum-v5", "{}"),
        ("Walker2d-v5", "Walker2d-v5", "{}"),
    ];
    let mut out = Vec::new();
    for (ti, &(spec, gym_id, kwargs)) in tasks.iter().enumerate() {
        let mut env = envs::make(spec).unwrap();
        let (low, high) = (
            env.action_space().low.clone(),
            env.action_space().high.clone(),
        );
        let mut rng = ChaCha8Rng::seed_from_u64(1000 + ti as u64);
        // Three reset states (Gymnasium's noise), one per action kind, plus a fourth: a reset
        // state with a larger velocity kick under random actions.
        for k in 0..4 {
            env.reset(Some(k as u64));
            let qpos0 = env.qpos().to_vec();
            let mut qvel0 = env.qvel().to_vec();
            if k == 3 {
                qvel0
                    .iter_mut()
                    .for_each(|v| *v += rng.random::<f64>() - 0.5);
            }
            out.push(Case {
                name: format!("{spec} #{k}"),
                spec,
                gym_id,
                kwargs,
                qpos0,
                qvel0,
                actions: actions(k % 3, &low, &high, &mut rng),
            });
        }
    }
    out
}

#[test]
fn replay_matches_gymnasium() {
    let python = python();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scripts/python/gym_replay.py");
    let dir = std::env::temp_dir().join(format!("envs-parity-{}", std::process::id()));
    let _ = fs::remove_dir_all(&dir);
    fs::create_dir_all(&dir).unwrap();
    let cases = cases();
    let mut meta = String::from("{\"cases\": [");
    for (k, c) in cases.iter().enumerate() {
        write_f64(&dir.join(format!("{k}.qpos0")), &c.qpos0);
        write_f64(&dir.join(format!("{k}.qvel0")), &c.qvel0);
        write_f64(&dir.join(format!("{k}.actions")), &c.actions);
        let sep = if k == 0 { "" } else { ", " };
        write!(
            meta,
            "{sep}{{\"name\": \"{}\", \"env\": \"{}\", \"kwargs\": {}, \"steps\": {STEPS}}}",
            c.name, c.gym_id, c.kwargs
        )
        .unwrap();
    }
    meta.push_str("]}");
    fs::write(dir.join("meta.json"), meta).unwrap();

    let status = Command::new(&python)
        .arg(&script)
        .arg(&dir)
        .status()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}; run scripts/setup", python.display()));
    assert!(
        status.success(),
        "{} {} failed",
        python.display(),
        script.display()
    );

    let mut failures = Vec::new();
    for (k, c) in cases.iter().enumerate() {
        let mut env = envs::make(c.spec).unwrap();
        let r = envs::replay(env.as_mut(), &c.qpos0, &c.qvel0, &c.actions).unwrap();
        let obs = read_f64(&dir.join(format!("{k}.obs")));
        let rewards = read_f64(&dir.join(format!("{k}.rewards")));
        let terminated = read_flags(&dir.join(format!("{k}.terminated")));
        let truncated = read_flags(&dir.join(format!("{k}.truncated")));
        assert_eq!(
            obs.len(),
            r.obs.len(),
            "{}: observation sizes differ",
            c.name
        );
        let max_err = |a: &[f64], b: &[f64]| {
            a.iter()
                .zip(b)
                .map(|(x, y)| if x == y { 0.0 } else { (x - y).abs() })
                .fold(0.0, f64::max)
        };
        let (eo, er) = (max_err(&obs, &r.obs), max_err(&rewards, &r.rewards));
        let first_term = r.terminated.iter().position(|&t| t);
        println!(
            "{:<50} max|obs err| {eo:.1e}  max|reward err| {er:.1e}  first terminated: {first_term:?}",
            c.name
        );
        if !(eo <= TOL && er <= TOL) {
            failures.push(format!("{}: obs err {eo:e}, reward err {er:e}", c.name));
        }
        if terminated != r.terminated || truncated != r.truncated {
            failures.push(format!("{}: flags differ", c.name));
        }
    }
    let _ = fs::remove_dir_all(&dir);
    assert!(
        failures.is_empty(),
        "parity failures:\n{}",
        failures.join("\n")
    );
}
