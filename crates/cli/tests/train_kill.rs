//! `cilo train` killed with SIGKILL mid-run, then `--resume`d, ends where an uninterrupted run
//! ends: the same checkpoint files, byte for byte, and the same metrics rows.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use cilo::data::Layout;
use cilo::demo::demo_expert;

const ITERATIONS: usize = 8;

/// A small, fast configuration of the full loop (D included, all-then-fooled so I_s grows).
const SMALL: &[&str] = &[
    "random_pool.steps=3000",
    "random_pool.train=2000",
    "rollout_episodes=6",
    "m.hidden=32",
    "pi.hidden=32",
    "pi.repeat=1",
    "m.batch=256",
    "pi.batch=256",
    "d.depth=3",
    "admission.rule=\"all-then-fooled\"",
    "admission.until=3",
];

fn train(expert: &Path, out: &Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_cilo"));
    c.args(["train", "--env", "InvertedPendulum-v5", "--expert"])
        .arg(expert)
        .args(["--iterations", &ITERATIONS.to_string()])
        .args(["--seed", "3", "--threads", "1", "--json", "--out"])
        .arg(out);
    for s in SMALL {
        c.args(["--set", s]);
    }
    c.stdout(Stdio::null()).stderr(Stdio::piped());
    c
}

fn metrics_rows(dir: &Path) -> usize {
    std::fs::read_to_string(dir.join("metrics.csv"))
        .map(|t| t.lines().count().saturating_sub(1))
        .unwrap_or(0)
}

#[test]
fn a_run_killed_mid_way_and_resumed_is_the_uninterrupted_run() {
    let tmp = tempfile::tempdir().unwrap();
    let expert = tmp.path().join("expert.npz");
    demo_expert(0)
        .unwrap()
        .write(&expert, Layout::Experts)
        .unwrap();

    let straight = tmp.path().join("straight");
    let out = train(&expert, &straight).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    // Killed (SIGKILL: no chance to clean up) once 1, 4 or 6 iterations are logged; wherever
    // the kill lands (mid-iteration, mid-checkpoint) the resumed run must end the same way.
    for at in [1, 4, 6] {
        let killed = tmp.path().join(format!("killed-at-{at}"));
        kill_after(&expert, &killed, at);
        resume(&killed);
        same_run(&straight, &killed);
    }
}

fn kill_after(expert: &Path, dir: &Path, rows: usize) {
    let mut child = train(expert, dir).spawn().unwrap();
    let started = Instant::now();
    while metrics_rows(dir) < rows && started.elapsed() < Duration::from_secs(300) {
        if child.try_wait().unwrap().is_some() {
            break;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let _ = child.kill();
    let status = child.wait().unwrap();
    assert!(
        !status.success() || metrics_rows(dir) == ITERATIONS,
        "the run should have been killed"
    );
}

fn resume(dir: &Path) {
    let resumed = Command::new(env!("CARGO_BIN_EXE_cilo"))
        .args(["train", "--threads", "1", "--json", "--resume"])
        .arg(dir)
        .stdout(Stdio::null())
        .output()
        .unwrap();
    assert!(
        resumed.status.success(),
        "resuming {} failed: {}",
        dir.display(),
        String::from_utf8_lossy(&resumed.stderr)
    );
}

fn same_run(straight: &Path, killed: &Path) {
    for file in [
        "m.safetensors",
        "m.adam.safetensors",
        "pi.safetensors",
        "pi.adam.safetensors",
        "d.safetensors",
        "d.adam.safetensors",
        "is.npz",
    ] {
        let a = std::fs::read(straight.join("checkpoints/last").join(file)).unwrap();
        let b = std::fs::read(killed.join("checkpoints/last").join(file)).unwrap();
        assert!(
            a == b,
            "{file} differs between the straight and the killed run"
        );
    }
    // The same figures row by row, apart from the wall-clock columns.
    let figures = |d: &Path| -> Vec<String> {
        std::fs::read_to_string(d.join("metrics.csv"))
            .unwrap()
            .lines()
            .map(|l| l.split(',').take(15).collect::<Vec<_>>().join(","))
            .collect()
    };
    assert_eq!(figures(straight), figures(killed));
    assert_eq!(metrics_rows(killed), ITERATIONS);
}
