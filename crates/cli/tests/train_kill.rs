//! `cilo train` killed with SIGKILL mid-run, then `--resume`d, ends where an uninterrupted run
//! ends: the same checkpoint files, byte for byte, and the same metrics rows. And a resumed run
//! can be extended (`--iterations`) and change how it continues (`--set`), not what it is.

use std::path::{Path, PathBuf};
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

/// The demo expert written to `dir/expert.npz`.
fn demo_expert_file(dir: &Path) -> PathBuf {
    let path = dir.join("expert.npz");
    demo_expert(0)
        .unwrap()
        .write(&path, Layout::Experts)
        .unwrap();
    path
}

fn train(expert: &Path, out: &Path) -> Command {
    train_for(expert, out, ITERATIONS)
}

fn train_for(expert: &Path, out: &Path, iterations: usize) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_cilo"));
    c.args(["train", "--env", "InvertedPendulum-v5", "--expert"])
        .arg(expert)
        .args(["--iterations", &iterations.to_string()])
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
    let expert = demo_expert_file(tmp.path());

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
        same_run(&straight, &killed, ITERATIONS);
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

fn same_run(straight: &Path, killed: &Path, iterations: usize) {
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
    assert_eq!(metrics_rows(killed), iterations);
}

/// `cilo train --resume DIR` with more arguments; its stderr if it succeeded, or the error.
fn resume_with(dir: &Path, more: &[&str]) -> Result<String, String> {
    let out = Command::new(env!("CARGO_BIN_EXE_cilo"))
        .args(["train", "--threads", "1", "--json", "--resume"])
        .arg(dir)
        .args(more)
        .stdout(Stdio::null())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    if out.status.success() {
        Ok(stderr)
    } else {
        Err(stderr)
    }
}

#[test]
fn a_resumed_run_can_be_extended_and_change_how_it_continues_but_not_what_it_is() {
    let tmp = tempfile::tempdir().unwrap();
    let expert = demo_expert_file(tmp.path());
    let ok = |mut c: Command| {
        let out = c.output().unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    };

    // Two iterations extended to three are the three-iteration run (neither has a greedy tail).
    let straight = tmp.path().join("three");
    ok(train_for(&expert, &straight, 3));
    let extended = tmp.path().join("two");
    ok(train_for(&expert, &extended, 2));
    let said = resume_with(&extended, &["--iterations", "3"]).unwrap();
    assert!(said.contains("iterations = 2 -> 3"), "{said}");
    same_run(&straight, &extended, 3);

    // Refused, and the run left as it was: what fixes the run, fewer iterations than done,
    // and the arguments of a new run.
    let config = || std::fs::read_to_string(extended.join("config.toml")).unwrap();
    let changes = || std::fs::read_to_string(extended.join("config-changes.log")).unwrap();
    let before = (config(), changes());
    assert_eq!(before.1, "from iteration 2: iterations = 2 -> 3\n");
    let e = resume_with(&extended, &["--set", "seed=5"]).unwrap_err();
    assert!(e.contains("`seed` cannot change"), "{e}");
    let e = resume_with(&extended, &["--set", "m.hidden=64"]).unwrap_err();
    assert!(e.contains("`m.hidden`"), "{e}");
    let e = resume_with(&extended, &["--iterations", "2"]).unwrap_err();
    assert!(e.contains("has done 3 iterations"), "{e}");
    let e = resume_with(&extended, &["--set", "admission.rul=1"]).unwrap_err();
    assert!(e.contains("rul"), "{e}");
    let e = resume_with(&extended, &["--env", "Hopper-v5"]).unwrap_err();
    assert!(e.contains("--env"), "{e}");
    assert_eq!((config(), changes()), before);

    // Another admission rule from iteration 3 on: logged, stored, and in effect (top-fraction
    // admits round(6 x 0.2) = 1 of the 6 episodes, where all-then-fooled admitted all 6).
    resume_with(
        &extended,
        &[
            "--iterations",
            "4",
            "--set",
            "admission.rule=\"top-fraction\"",
        ],
    )
    .unwrap();
    assert_eq!(
        changes(),
        "from iteration 2: iterations = 2 -> 3\n\
         from iteration 3: admission.rule = \"all-then-fooled\" -> \"top-fraction\"\n\
         from iteration 3: iterations = 3 -> 4\n"
    );
    assert!(config().contains("rule = \"top-fraction\""));
    let admitted: Vec<String> = std::fs::read_to_string(extended.join("metrics.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(12).unwrap().to_string())
        .collect();
    assert_eq!(admitted, ["6", "6", "6", "1"]);
}

/// `cilo eval --episode-seed N` plays the episodes from environment seed N on and says so; by
/// default they start from the run's seed + 2^40; `--labels` rolls nothing out and refuses it.
/// Without `--episodes` it plays the run's own `eval_episodes`.
#[test]
fn eval_names_the_seed_of_its_episodes_and_takes_another() {
    let tmp = tempfile::tempdir().unwrap();
    let expert = demo_expert_file(tmp.path());
    let dir = tmp.path().join("run");
    let out = train_for(&expert, &dir, 1)
        .args(["--set", "eval_episodes=2"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let eval = |more: &[&str]| {
        let out = Command::new(env!("CARGO_BIN_EXE_cilo"))
            .arg("eval")
            .arg(&dir)
            .args(["--episodes", "3", "--threads", "1"])
            .args(more)
            .output()
            .unwrap();
        let text = |b: &[u8]| String::from_utf8_lossy(b).into_owned();
        if out.status.success() {
            Ok(text(&out.stdout))
        } else {
            Err(text(&out.stderr))
        }
    };
    let json = |more: &[&str]| -> serde_json::Value {
        let mut args = vec!["--json"];
        args.extend_from_slice(more);
        serde_json::from_str(&eval(&args).unwrap()).unwrap()
    };
    // The run's seed is 3 (`train_for`).
    let default = json(&[]);
    assert_eq!(default["first_seed"], (3u64 + (1u64 << 40)));
    assert_eq!(default["episodes"], 3);
    let own = json(&["--episode-seed", "11"]);
    assert_eq!(own["first_seed"], 11);
    let text = eval(&["--episode-seed", "11"]).unwrap();
    assert!(
        text.contains("3 episodes from environment seed 11"),
        "{text}"
    );
    let e = eval(&["--labels", "--episode-seed", "11"]).unwrap_err();
    assert!(e.contains("--episode-seed"), "{e}");
    let e = eval(&["--episode-seed", "seven"]).unwrap_err();
    assert!(e.contains("--episode-seed") && e.contains("seven"), "{e}");
    let out = Command::new(env!("CARGO_BIN_EXE_cilo"))
        .arg("eval")
        .arg(&dir)
        .args(["--threads", "1", "--json"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let own: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(own["episodes"], 2, "the run's eval_episodes");
}
