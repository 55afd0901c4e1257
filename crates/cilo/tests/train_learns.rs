//! Short runs that show learning, not just running, and that a resumed run is the same run.

use std::path::Path;

use cilo::algo::{
    evaluate, evaluate_at, evaluate_ensemble, evaluate_play, evaluate_snapshots, label_report,
    Episodes, Play, Trainer, EVAL_SEED_OFFSET,
};
use cilo::config::{Config, SigmaSource};
use cilo::data::{collect_random, Dataset};
use cilo::demo::{demo_expert, run_demo, DEMO_ENV};
use cilo::nn::Precision;

fn run(dir: &Path, overrides: &[&str]) -> f64 {
    let overrides: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    run_demo(dir, &overrides, 2, |_| {}, |_| {}).unwrap();
    evaluate(dir, "best", 20, 2).unwrap().p_mean
}

#[test]
fn cilo_reaches_expert_level_on_the_demo_and_a_broken_variant_does_not() {
    let tmp = tempfile::tempdir().unwrap();
    let p = run(&tmp.path().join("cilo"), &["iterations=2"]);
    assert!(p >= 0.9, "CILO's P after the demo's budget: {p}");
    // The same policy deployed through the low-latency predictor with half-size (f16, bf16)
    // and quarter-size (int8) weights.
    for precision in [Precision::F16, Precision::Bf16, Precision::Int8] {
        let e = evaluate_at(&tmp.path().join("cilo"), "best", 20, 2, Some(precision)).unwrap();
        assert!(
            (e.p_mean - p).abs() < 0.05,
            "{}: P {} against {p} in f32",
            e.precision,
            e.p_mean
        );
    }
    // Where the return comes from: one return per episode, whose mean is the AER, and the
    // reward's terms, which add up to it; the size of pi's actions next to the expert's.
    let e = evaluate(&tmp.path().join("cilo"), "best", 20, 2).unwrap();
    assert_eq!(e.returns.len(), 20);
    // pi's actions scaled before the clip (`cilo eval --action-scale`): 1.0 is the policy as
    // trained, to the last bit; another scale plays other actions (the demo's returns are 1000
    // either way, so the actions tell); no scale at or under zero.
    let dir = tmp.path().join("cilo");
    let scaled = |g: f64| Play {
        action_scale: g,
        ..Play::default()
    };
    let same = evaluate_play(&dir, "best", 20, 2, scaled(1.0)).unwrap();
    assert_eq!(
        (&same.returns, &same.action_rms, same.action_scale),
        (&e.returns, &e.action_rms, 1.0)
    );
    let half = evaluate_play(&dir, "best", 20, 2, scaled(0.5)).unwrap();
    assert_eq!(half.action_scale, 0.5);
    assert_ne!(half.action_rms, e.action_rms);
    for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        let err = evaluate_play(&dir, "best", 20, 2, scaled(bad)).unwrap_err();
        assert!(err.to_string().contains("action scale"), "{err}");
    }
    let mean = e.returns.iter().sum::<f64>() / 20.0;
    assert!(
        (mean - e.aer_mean).abs() < 1e-9,
        "{mean} against {}",
        e.aer_mean
    );
    let terms: f64 = e.reward_terms.iter().map(|t| t.mean).sum();
    assert!(!e.reward_terms.is_empty());
    assert!(
        (terms - e.aer_mean).abs() < 1e-6,
        "{terms} against {}",
        e.aer_mean
    );
    assert!(e.len_mean > 0.0 && e.terminated <= 20);
    // The typical episode and the failed ones; where in the episode the return is earned,
    // parts that add up to each side's mean return (the demo's expert: its own file's rewards).
    let refs = e.references;
    let failed = e
        .returns
        .iter()
        .filter(|&&r| {
            cilo::algo::steps::performance(r, refs.expert, refs.random)
                < cilo::algo::eval::FAILED_BELOW
        })
        .count();
    assert_eq!((e.spread.episodes, e.spread.failed), (20, failed));
    assert!(e.spread.p_median.is_finite());
    assert_eq!(e.parts.len(), 3);
    assert_eq!((e.parts[0].from, e.parts[2].to), (0, 1000));
    let by_part: f64 = e
        .parts
        .iter()
        .map(|q| {
            let (f, o) = (e.spread.failed as f64, (20 - e.spread.failed) as f64);
            (q.failed.unwrap_or(0.0) * f + q.others.unwrap_or(0.0) * o) / 20.0
        })
        .sum();
    assert!(
        (by_part - e.aer_mean).abs() < 1e-6,
        "{by_part} against {}",
        e.aer_mean
    );
    assert!(e.parts.iter().all(|q| q.expert.is_some()));
    assert_eq!((e.action_rms.len(), e.expert_action_rms.len()), (1, 1));
    assert!(e.action_rms[0] > 0.0 && e.expert_action_rms[0] > 0.0);
    // How far pi's states are from the expert's, next to how far the expert's own episodes are
    // from each other.
    let spread = e
        .expert_state_distance
        .clone()
        .expect("the demo's expert has several episodes");
    assert!(spread.mean > 0.0 && spread.median <= spread.p90);
    assert!(e.state_distance.median <= e.state_distance.p90);
    // `cilo eval --labels` reads the checkpoint's M and labels as the run did: its error on the
    // expert is the last metrics row's.
    let dir = tmp.path().join("cilo");
    let r = label_report(&dir, "last").unwrap();
    let metrics = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
    let logged: f64 = metrics
        .lines()
        .last()
        .unwrap()
        .split(',')
        .nth(3)
        .unwrap()
        .parse()
        .unwrap();
    assert!((r.mae - logged).abs() < 1e-9, "{} against {logged}", r.mae);
    assert_eq!(r.iteration, 2);
    assert_eq!(r.label_rms_per_dim.len(), 1);
    assert_eq!(r.pi_mae_per_dim.len(), 1);
    assert!(r.pi_rms_per_dim[0] > 0.0 && r.expert_rms_per_dim[0] > 0.0);
    assert!((0.0..=1.0).contains(&r.at_bound_share));
    let weighted = r.at_bound_share * r.mae_at_bound.max(0.0)
        + (1.0 - r.at_bound_share) * r.mae_inside.max(0.0);
    assert!(
        (weighted - r.mae).abs() < 1e-6,
        "{weighted} against {}",
        r.mae
    );
    // Replayed from the expert's states, the expert's own actions land on its next states, and
    // M's labels (which reach expert level here) land near them.
    let floor = r.replay_state_error_expert.unwrap();
    let replayed = r.replay_state_error.unwrap();
    assert!(floor < 1e-4, "the expert's own actions replayed: {floor}");
    assert!(
        replayed > floor && replayed < 0.5,
        "M's labels replayed: {replayed}"
    );
    // Trained towards uniform-random actions instead of M's labels: same loop, no learning.
    let broken = run(
        &tmp.path().join("broken"),
        &["iterations=2", "pi.targets=\"uniform-random\""],
    );
    assert!(broken < 0.5, "the broken variant's P: {broken}");
    // ... and its states are farther from the expert's than those of the policy that learned.
    let b = evaluate(&tmp.path().join("broken"), "best", 20, 2).unwrap();
    assert!(
        b.state_distance.mean > e.state_distance.mean,
        "distance from the expert's states: broken {:?}, learned {:?}",
        b.state_distance,
        e.state_distance
    );
    // The evaluation episodes: by default from the run's seed + 2^40, episode k from that + k,
    // so starting one seed later plays the same episodes shifted by one (the broken policy's
    // returns differ from episode to episode); another first seed plays other episodes.
    let seed: u64 = std::fs::read_to_string(tmp.path().join("broken/config.toml"))
        .unwrap()
        .lines()
        .find_map(|l| l.strip_prefix("seed = "))
        .unwrap()
        .parse()
        .unwrap();
    assert_eq!(b.first_seed, seed + EVAL_SEED_OFFSET);
    let later = evaluate(
        &tmp.path().join("broken"),
        "best",
        Episodes::from_seed(19, b.first_seed + 1),
        2,
    )
    .unwrap();
    assert_eq!(later.first_seed, b.first_seed + 1);
    assert_eq!(later.returns[..], b.returns[1..]);
    assert!(
        b.returns.windows(2).any(|w| w[0] != w[1]),
        "{:?}",
        b.returns
    );
    let elsewhere = evaluate(
        &tmp.path().join("broken"),
        "best",
        Episodes::from_seed(20, 7_000),
        2,
    )
    .unwrap();
    assert_eq!(elsewhere.first_seed, 7_000);
    assert_ne!(elsewhere.returns, b.returns);
    // An ensemble acts with the mean of its policies' actions: a policy with itself is that
    // policy (the mean of two equal actions is the action, exactly); with the broken one it is
    // neither (its actions and states differ from both; the pendulum may stay up either way).
    // The episodes are the first run's in both.
    let (good, bad) = (tmp.path().join("cilo"), tmp.path().join("broken"));
    let twice = evaluate_ensemble(&good, &[good.as_path()], "best", 20, 2).unwrap();
    assert_eq!(twice.returns, e.returns);
    assert_eq!(twice.action_rms, e.action_rms);
    assert_eq!(twice.members.len(), 1);
    assert_eq!(twice.members[0].dir, good.display().to_string());
    assert_eq!(twice.members[0].iteration, e.iteration);
    assert!(e.members.is_empty());
    let mixed = evaluate_ensemble(&good, &[bad.as_path()], "best", 20, 2).unwrap();
    assert_ne!(mixed.action_rms, e.action_rms);
    assert_ne!(mixed.action_rms, b.action_rms);
    assert_ne!(mixed.state_distance, e.state_distance);
    // A member of another task is refused, naming its configuration and the field.
    let other = tmp.path().join("other");
    std::fs::create_dir_all(other.join("checkpoints")).unwrap();
    let cfg = std::fs::read_to_string(bad.join("config.toml")).unwrap();
    let env_line = cfg.lines().find(|l| l.starts_with("env = ")).unwrap();
    let cfg = cfg.replace(env_line, "env = \"Hopper-v5\"");
    std::fs::write(other.join("config.toml"), cfg).unwrap();
    let err = evaluate_ensemble(&good, &[other.as_path()], "best", 20, 2)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("other/config.toml") && err.contains("`env` is \"Hopper-v5\""),
        "{err}"
    );
}

/// A small, fast configuration of the full loop (D included).
fn small_config(iterations: usize) -> Config {
    let o: Vec<String> = [
        format!("iterations={iterations}"),
        "random_pool.steps=3000".into(),
        "random_pool.train=2000".into(),
        "rollout_episodes=6".into(),
        "m.hidden=32".into(),
        "pi.hidden=32".into(),
        "pi.repeat=1".into(),
        "m.batch=256".into(),
        "pi.batch=256".into(),
        "d.depth=3".into(),
        "admission.rule=\"all-then-fooled\"".into(),
        "admission.until=2".into(),
    ]
    .into();
    Config::resolve("paper", DEMO_ENV, None, &o).unwrap()
}

/// Trains a fresh run of `cfg` in `dir` to its end; the trainer and every iteration's row.
fn train_rows(
    cfg: Config,
    dir: &Path,
    expert: &Dataset,
    random: &Dataset,
) -> (Trainer, Vec<cilo::run::metrics_log::IterationMetrics>) {
    let mut t = Trainer::create(cfg, dir, expert, random, 1).unwrap();
    let mut rows = Vec::new();
    t.run(|row| rows.push(row.clone())).unwrap();
    (t, rows)
}

/// Two runs computed the same: the same figures every iteration and the same `last`
/// checkpoint, byte for byte; `what` names the setting they differ in.
fn assert_same_training(
    (a, a_rows): (&Path, &[cilo::run::metrics_log::IterationMetrics]),
    (b, b_rows): (&Path, &[cilo::run::metrics_log::IterationMetrics]),
    what: &str,
) {
    let figures = |rows: &[cilo::run::metrics_log::IterationMetrics]| -> Vec<[f64; 4]> {
        rows.iter()
            .map(|r| [r.p_mean, r.m_val_error, r.pi_loss, r.env_steps as f64])
            .collect()
    };
    assert_eq!(figures(a_rows), figures(b_rows));
    // A method without D has no d.safetensors: then neither run may have one.
    for file in ["pi.safetensors", "m.safetensors", "d.safetensors", "is.npz"] {
        let x = std::fs::read(a.join("checkpoints/last").join(file)).ok();
        let y = std::fs::read(b.join("checkpoints/last").join(file)).ok();
        assert!(x == y, "{file} differs with {what}");
        assert!(x.is_some() || file == "d.safetensors", "{file} is missing");
    }
}

/// The names in `dir`, sorted.
fn folder_names(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

fn data() -> (Dataset, Dataset) {
    (
        demo_expert(0).unwrap(),
        collect_random(DEMO_ENV, 3000, 0).unwrap(),
    )
}

#[test]
fn a_resumed_run_ends_with_the_weights_of_an_uninterrupted_one() {
    let tmp = tempfile::tempdir().unwrap();
    resumes_exactly(tmp.path(), small_config(4), &[]);
}

#[test]
fn a_run_averaging_pi_resumes_exactly_and_acts_with_the_average() {
    let tmp = tempfile::tempdir().unwrap();
    let mut cfg = small_config(4);
    cfg.pi.average = 0.5;
    let dir = resumes_exactly(tmp.path(), cfg, &["pi.train.safetensors"]);
    // The acting policy (pi.safetensors) is the average, not the trained weights.
    let ckpt = dir.join("checkpoints/last");
    let acting = std::fs::read(ckpt.join("pi.safetensors")).unwrap();
    let trained = std::fs::read(ckpt.join("pi.train.safetensors")).unwrap();
    assert_ne!(acting, trained);
    // And evaluation reads it.
    let e = evaluate(&dir, "last", 2, 1).unwrap();
    assert!(e.p_mean.is_finite());
}

#[test]
fn the_best_checkpoint_holds_the_acting_policy_and_m_and_nothing_to_resume_from() {
    let tmp = tempfile::tempdir().unwrap();
    let mut cfg = small_config(1);
    cfg.pi.average = 0.5;
    let (expert, random) = data();
    let dir = tmp.path().join("run");
    let mut t = Trainer::create(cfg, &dir, &expert, &random, 1).unwrap();
    t.run(|_| {}).unwrap();
    drop(t);
    let ckpts = dir.join("checkpoints");
    let mut names: Vec<String> = std::fs::read_dir(ckpts.join("best"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    let want = [
        "m.json",
        "m.safetensors",
        "normaliser.npz",
        "pi.json",
        "pi.safetensors",
        "state.json",
    ];
    assert_eq!(names, want);
    // After one iteration `best` and `last` are the same iteration: the same acting policy, the
    // same M, the same normaliser and counters. With `pi.average`, `best` holds the acting
    // weights alone (`last` also has `pi.train.safetensors` to train on from).
    for file in want {
        let a = std::fs::read(ckpts.join("best").join(file)).unwrap();
        let b = std::fs::read(ckpts.join("last").join(file)).unwrap();
        assert!(a == b, "{file} differs between best and last");
    }
    assert!(evaluate(&dir, "best", 2, 1).unwrap().p_mean.is_finite());
    assert!(label_report(&dir, "best").unwrap().mae.is_finite());
}

#[test]
fn fresh_selection_episodes_pick_the_best_checkpoint_without_changing_training() {
    let tmp = tempfile::tempdir().unwrap();
    let (expert, random) = data();
    let train = |name: &str, selection: usize| {
        let mut cfg = small_config(3);
        cfg.selection_episodes = selection;
        let dir = tmp.path().join(name);
        let (t, rows) = train_rows(cfg, &dir, &expert, &random);
        (dir, rows, t.progress.best_p.unwrap())
    };
    let (plain, plain_rows, plain_best) = train("plain", 0);
    let (checked, checked_rows, checked_best) = train("checked", 4);
    // Training reads none of the fresh episodes: the same figures and the same last checkpoint.
    assert_same_training(
        (&plain, &plain_rows),
        (&checked, &checked_rows),
        "selection episodes",
    );
    // Without them the best is the best rollout; with them its score pools the rollout's 6
    // episodes with 4 fresh ones, so it is not a rollout's P, and only an iteration whose
    // rollout beat the best so far can hold it.
    let best_rollout = plain_rows
        .iter()
        .max_by(|a, b| a.p_mean.total_cmp(&b.p_mean))
        .unwrap();
    assert_eq!(plain_best, (best_rollout.p_mean, best_rollout.iteration));
    let (score, at) = checked_best;
    let earlier_best = plain_rows[..at]
        .iter()
        .map(|r| r.p_mean)
        .fold(f64::NEG_INFINITY, f64::max);
    assert!(plain_rows[at].p_mean > earlier_best);
    assert!(plain_rows.iter().all(|r| r.p_mean != score));
    // The checkpoint saved is that iteration's, and its policy is what a fresh evaluation reads.
    let e = evaluate(&checked, "best", 2, 1).unwrap();
    assert_eq!(e.iteration, at + 1);
    // Still deterministic: the same seed picks the same best.
    assert_eq!(train("again", 4).2, checked_best);
}

#[test]
fn snapshots_keep_the_best_rollouts_policies_and_change_no_training() {
    let tmp = tempfile::tempdir().unwrap();
    let (expert, random) = data();
    let train = |name: &str, snapshots: usize| {
        let mut cfg = small_config(5);
        cfg.snapshots = snapshots;
        let dir = tmp.path().join(name);
        let (t, rows) = train_rows(cfg, &dir, &expert, &random);
        (dir, rows, t.progress.top.clone())
    };
    let (plain, plain_rows, plain_top) = train("plain", 0);
    let (kept, kept_rows, top) = train("kept", 2);
    assert!(plain_top.is_empty());
    assert_same_training((&plain, &plain_rows), (&kept, &kept_rows), "snapshots");
    // The two highest rollouts, the earlier first of equal ones, and only their folders.
    let mut ranked: Vec<(f64, usize)> =
        plain_rows.iter().map(|r| (r.p_mean, r.iteration)).collect();
    ranked.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
    assert_eq!(top, ranked[..2].to_vec());
    let folders = folder_names(&kept.join("checkpoints/top"));
    let mut named: Vec<String> = top.iter().map(|&(_, i)| format!("iter-{i:04}")).collect();
    named.sort();
    assert_eq!(folders, named);
    // One snapshot is the best checkpoint (without selection episodes, the best rollout);
    // two act as an ensemble of the two iterations, on the same episodes.
    let best = evaluate(&kept, "best", 3, 1).unwrap();
    let one = evaluate_snapshots(&kept, 1, 3, 1).unwrap();
    assert_eq!(
        (one.returns.clone(), one.iteration),
        (best.returns, best.iteration)
    );
    assert!(one.members.is_empty());
    let two = evaluate_snapshots(&kept, 2, 3, 1).unwrap();
    assert_eq!(two.members.len(), 1);
    assert_eq!(
        two.members[0].checkpoint,
        format!("top/iter-{:04}", top[1].1)
    );
    assert_eq!(two.members[0].iteration, top[1].1 + 1);
    // A snapshot is a checkpoint of its own: the first is `best` here; one the run did not
    // keep is refused, naming those it did.
    let first = evaluate(&kept, &format!("top/iter-{:04}", top[0].1), 3, 1).unwrap();
    assert_eq!(first.returns, one.returns);
    let err = evaluate(&kept, "top/iter-0099", 3, 1)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("no such snapshot")
            && err.contains(&format!("top/{}, top/{}", named[0], named[1])),
        "{err}"
    );
    // What a run does not hold is refused, naming where it looked.
    let err = evaluate_snapshots(&kept, 3, 3, 1).unwrap_err().to_string();
    assert!(
        err.contains("config.toml") && err.contains("`snapshots` is 2"),
        "{err}"
    );
    let err = evaluate_snapshots(&plain, 1, 3, 1).unwrap_err().to_string();
    assert!(err.contains("`snapshots` is 0"), "{err}");
    assert!(evaluate_snapshots(&kept, 0, 3, 1).is_err());
    // What a kill leaves under top/ (a snapshot of an iteration the run computes again, a
    // save cut short) is gone after the next iteration.
    let mut cfg = small_config(5);
    cfg.snapshots = 2;
    let crashed = tmp.path().join("crashed");
    let mut t = Trainer::create(cfg, &crashed, &expert, &random, 1).unwrap();
    t.run_for(3, |_| {}).unwrap();
    drop(t);
    for stray in ["iter-0003", ".iter-0004.tmp", "iter-0099"] {
        std::fs::create_dir_all(crashed.join("checkpoints/top").join(stray)).unwrap();
    }
    let mut t = Trainer::resume(&crashed, 1).unwrap();
    t.run(|_| {}).unwrap();
    assert_eq!(t.progress.top, top);
    assert_eq!(folder_names(&crashed.join("checkpoints/top")), named);
    // A run interrupted and resumed keeps the same snapshots.
    let mut cfg = small_config(4);
    cfg.snapshots = 2;
    let resumed = resumes_exactly(&tmp.path().join("resume"), cfg, &["state.json"]);
    let straight = resumed.parent().unwrap().join("straight");
    let names = |d: &Path| cilo::algo::eval::snapshot_names(d, 2).unwrap();
    assert_eq!(names(&resumed), names(&straight));
    for n in names(&resumed) {
        let a = std::fs::read(resumed.join("checkpoints").join(&n).join("pi.safetensors")).unwrap();
        let b =
            std::fs::read(straight.join("checkpoints").join(&n).join("pi.safetensors")).unwrap();
        assert!(
            a == b,
            "{n} differs between the straight and the resumed run"
        );
    }
}

#[test]
fn several_policy_networks_act_as_one_ensemble_and_resume_exactly() {
    let tmp = tempfile::tempdir().unwrap();
    let (expert, random) = data();
    let with_members = |members: usize| {
        let mut cfg = small_config(4);
        cfg.pi.members = members;
        cfg
    };
    // The first network is the one pi of a plain run, until the rollouts of the two differ:
    // after one iteration it holds the same weights, and the second network others.
    let one_iteration = |name: &str, members: usize| {
        let dir = tmp.path().join(name);
        let mut t = Trainer::create(with_members(members), &dir, &expert, &random, 1).unwrap();
        t.run_for(1, |_| {}).unwrap();
        dir.join("checkpoints/last")
    };
    let plain = one_iteration("plain", 1);
    let pair = one_iteration("pair", 2);
    let read = |d: &Path, f: &str| std::fs::read(d.join(f)).unwrap();
    assert!(read(&plain, "pi.safetensors") == read(&pair, "pi.safetensors"));
    assert!(read(&pair, "pi.safetensors") != read(&pair, "pi.1.safetensors"));
    assert!(!plain.join("pi.1.safetensors").exists());
    // Both networks, with their optimizers, resume bit for bit; `best` holds both.
    let dir = resumes_exactly(
        &tmp.path().join("resume"),
        with_members(2),
        &["pi.1.safetensors", "pi.1.adam.safetensors"],
    );
    let best = folder_names(&dir.join("checkpoints/best"));
    assert!(best.contains(&"pi.1.safetensors".to_string()), "{best:?}");
    // `cilo eval` of the run is `cilo eval --ensemble` of two one-network runs, each holding
    // one of its networks: the same actions, so the same returns on the same episodes.
    let single = |name: &str, member: &str| {
        let copy = tmp.path().join(name);
        copy_dir(&dir, &copy);
        let config = copy.join("config.toml");
        let text = std::fs::read_to_string(&config).unwrap();
        assert_eq!(text.matches("members = 2\n").count(), 1);
        std::fs::write(&config, text.replace("members = 2\n", "")).unwrap();
        let ckpt = copy.join("checkpoints/best");
        for ext in ["safetensors", "json"] {
            std::fs::rename(
                ckpt.join(format!("{member}.{ext}")),
                ckpt.join(format!("pi.{ext}")),
            )
            .unwrap();
            // The other network goes: a checkpoint holds no more networks than its settings.
            let _ = std::fs::remove_file(ckpt.join(format!("pi.1.{ext}")));
        }
        copy
    };
    let first = single("first", "pi");
    let second = single("second", "pi.1");
    let together = evaluate(&dir, "best", 3, 1).unwrap();
    let ensemble = evaluate_ensemble(&first, &[&second], "best", 3, 1).unwrap();
    assert_eq!(together.returns, ensemble.returns);
    let alone = evaluate(&first, "best", 3, 1).unwrap();
    assert_ne!(together.returns, alone.returns);
    // One network of the two acting alone (`cilo eval --network K`) is the one-network run that
    // holds it; the default play is the pair; a network the run does not have is refused,
    // naming the setting, as is the low-latency predictor of the pair (below).
    let network = |k: usize| Play {
        network: Some(k),
        ..Play::default()
    };
    let zero = evaluate_play(&dir, "best", 3, 1, network(0)).unwrap();
    assert_eq!(
        (&zero.returns, zero.network_alone),
        (&alone.returns, Some(0))
    );
    assert_eq!((zero.networks, &zero.action_rms), (1, &alone.action_rms));
    let one = evaluate_play(&dir, "best", 3, 1, network(1)).unwrap();
    let second_alone = evaluate(&second, "best", 3, 1).unwrap();
    assert_ne!(alone.returns, second_alone.returns);
    assert_eq!(one.returns, second_alone.returns);
    let default = evaluate_play(&dir, "best", 3, 1, Play::default()).unwrap();
    assert_eq!(
        (&default.returns, default.network_alone),
        (&together.returns, None)
    );
    let refusal = |run: &Path, k: usize| {
        evaluate_play(run, "best", 3, 1, network(k))
            .unwrap_err()
            .to_string()
    };
    let err = refusal(&dir, 2);
    assert!(
        err.contains("network 2") && err.contains("config.toml") && err.contains("pi.members"),
        "{err}"
    );
    // A one-network run has no network to pick.
    let err = refusal(&first, 0);
    assert!(
        err.contains("is 1") && err.contains("one network") && err.contains("config.toml"),
        "{err}"
    );
    // One network alone runs in the low-latency predictor too, as a one-network run does.
    let fast = Play {
        precision: Some(Precision::F32),
        ..network(1)
    };
    let fast_one = evaluate_play(&dir, "best", 3, 1, fast).unwrap();
    let fast_second = evaluate_at(&second, "best", 3, 1, Some(Precision::F32)).unwrap();
    assert_eq!(fast_one.returns, fast_second.returns);
    // The low-latency predictor runs one network, so it is refused, naming the setting; a
    // member's missing file is named.
    let err = evaluate_at(&dir, "best", 2, 1, Some(Precision::F16))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("config.toml") && err.contains("pi.members") && err.contains("--network"),
        "{err}"
    );
    std::fs::remove_file(dir.join("checkpoints/best/pi.1.safetensors")).unwrap();
    let err = evaluate(&dir, "best", 2, 1).unwrap_err().to_string();
    assert!(
        err.contains("pi.1.safetensors") && err.contains("pi.members"),
        "{err}"
    );
    // A checkpoint holding more networks than its settings say is refused, not read in part.
    std::fs::copy(
        second.join("checkpoints/best/pi.safetensors"),
        first.join("checkpoints/best/pi.1.safetensors"),
    )
    .unwrap();
    let err = evaluate(&first, "best", 2, 1).unwrap_err().to_string();
    assert!(
        err.contains("pi.1.safetensors") && err.contains("pi.members"),
        "{err}"
    );
}

/// Copies the directory `from` (files and folders) to `to`.
fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), &target).unwrap();
        }
    }
}

#[test]
fn replayed_labels_join_i_s_count_as_env_steps_and_resume_exactly() {
    let tmp = tempfile::tempdir().unwrap();
    let mut cfg = small_config(4);
    cfg.expert_replay.transitions = 50;
    resumes_exactly(tmp.path(), cfg.clone(), &[]);
    // Iteration 0 with and without replays is the same up to its last step, which adds the 50
    // replayed transitions to I_s (and their 50 steps to the count).
    let first_row = |name: &str, cfg: Config| first_row(&tmp.path().join(name), cfg);
    let with = first_row("with", cfg.clone());
    cfg.expert_replay.transitions = 0;
    let without = first_row("without", cfg);
    assert_eq!(with.p_mean, without.p_mean);
    assert_eq!(with.admitted, without.admitted);
    assert_eq!(with.is_size, without.is_size + 50);
    assert_eq!(with.env_steps, without.env_steps + 50);
}

#[test]
fn recovery_labels_train_pi_and_resume_exactly() {
    let tmp = tempfile::tempdir().unwrap();
    let mut cfg = small_config(4);
    cfg.recovery.transitions = 40;
    cfg.recovery.horizon = 2;
    resumes_exactly(tmp.path(), cfg.clone(), &[]);
    // Iteration 0 with and without: M and its labels are the same, pi is not. (The walks' steps
    // count in env_steps: `tests/expert_starts.rs` checks the count they return.)
    let first_row = |name: &str, cfg: Config| first_row(&tmp.path().join(name), cfg);
    let with = first_row("with", cfg.clone());
    cfg.recovery.transitions = 0;
    let without = first_row("without", cfg);
    assert_eq!(with.m_val_error, without.m_val_error);
    assert_eq!(with.m_expert_error, without.m_expert_error);
    assert_ne!(with.pi_loss, without.pi_loss);
}

#[test]
fn refined_labels_are_closer_to_the_expert_s_actions_and_resume_exactly() {
    let tmp = tempfile::tempdir().unwrap();
    let mut cfg = small_config(4);
    cfg.refine.iterations = 2;
    cfg.recovery.transitions = 40;
    resumes_exactly(tmp.path(), cfg.clone(), &[]);
    // Iteration 0 with and without: M is the same; the labels pi learns are nearer the
    // expert's actions, and the refinement's simulator steps count in env_steps.
    let first_row = |name: &str, cfg: Config| first_row(&tmp.path().join(name), cfg);
    let with = first_row("with", cfg.clone());
    cfg.refine.iterations = 0;
    let without = first_row("without", cfg);
    assert_eq!(with.m_val_error, without.m_val_error);
    assert!(
        with.m_expert_error < 0.5 * without.m_expert_error,
        "label error {} with, {} without",
        with.m_expert_error,
        without.m_expert_error
    );
    // They also lead closer to the expert's next states, which is measured without its actions.
    assert!(
        without.label_replay_error > 0.0
            && with.label_replay_error < 0.5 * without.label_replay_error,
        "replay error {} with, {} without",
        with.label_replay_error,
        without.label_replay_error
    );
    // At least a first step and one probe per label (one action dimension): the expert's
    // labels and the 40 recovery labels.
    let labels = data().0.len() as u64 + 40;
    assert!(with.env_steps >= without.env_steps + 2 * labels);
}

#[test]
fn sigma_from_the_agent_s_transitions_waits_for_them_and_resumes_exactly() {
    let tmp = tempfile::tempdir().unwrap();
    let mut cfg = small_config(4);
    cfg.pi.sigma_from = SigmaSource::Agent;
    let dir = resumes_exactly(tmp.path(), cfg.clone(), &[]);
    let toml = std::fs::read_to_string(dir.join("config.toml")).unwrap();
    assert_eq!(
        toml.matches("sigma_from = \"agent\"\n").count(),
        1,
        "{toml}"
    );
    // Two iterations each way. Iteration 0 has no I_s yet, so sigma is the validation data's
    // error either way and the runs agree; from iteration 1 (I_s holds iteration 0's admitted
    // episodes) the same M is measured on fewer transitions: M's validation error is the
    // same, sigma and so pi's noisy targets are not.
    let two = |name: &str, cfg: Config| first_rows(&tmp.path().join(name), cfg, 2);
    let agent = two("agent", cfg.clone());
    cfg.pi.sigma_from = SigmaSource::Validation;
    let validation = two("validation", cfg.clone());
    let figures = |r: &cilo::run::metrics_log::IterationMetrics| {
        [r.m_val_error, r.sigma, r.pi_loss, r.p_mean]
    };
    assert_eq!(figures(&agent[0]), figures(&validation[0]));
    assert!(agent[0].admitted > 0, "iteration 0 admits its episodes");
    assert_eq!(agent[1].m_val_error, validation[1].m_val_error);
    assert_ne!(agent[1].sigma, validation[1].sigma);
    assert_ne!(agent[1].pi_loss, validation[1].pi_loss);
    // The paper's source is left out of config.toml, which reads as before the option.
    let dir = tmp.path().join("validation");
    let toml = std::fs::read_to_string(dir.join("config.toml")).unwrap();
    assert!(!toml.contains("sigma_from"), "{toml}");
}

#[test]
fn own_noisy_episodes_that_d_judges_best_train_pi_and_resume_exactly() {
    let tmp = tempfile::tempdir().unwrap();
    let mut cfg = small_config(4);
    cfg.self_imitation.episodes = 4;
    cfg.self_imitation.keep = 0.5;
    cfg.self_imitation.noise = 0.3;
    let dir = resumes_exactly(tmp.path(), cfg.clone(), &[]);
    let toml = std::fs::read_to_string(dir.join("config.toml")).unwrap();
    assert!(toml.contains("[self_imitation]"), "{toml}");
    assert!(
        !toml.contains("paired"),
        "unpaired, the default, is left out: {toml}"
    );
    // Two iterations each way. Iteration 0 judges nothing (D is untrained until its end), so
    // the runs agree there; at iteration 1 pi also learns 2 of 4 noisy episodes, while M
    // (trained before them) is the same.
    let (expert, random) = data();
    let two = |name: &str, cfg: Config| first_rows(&tmp.path().join(name), cfg, 2);
    let with = two("with", cfg.clone());
    let mut off = cfg.clone();
    off.self_imitation = Default::default();
    let without = two("without", off.clone());
    let figures = |r: &cilo::run::metrics_log::IterationMetrics| {
        [
            r.m_val_error,
            r.sigma,
            r.pi_loss,
            r.p_mean,
            r.env_steps as f64,
        ]
    };
    assert_eq!(figures(&with[0]), figures(&without[0]));
    assert!(with[0].self_p_all.is_nan() && without[1].self_p_all.is_nan());
    assert_eq!(with[1].m_val_error, without[1].m_val_error);
    assert_ne!(with[1].pi_loss, without[1].pi_loss);
    let (all, kept) = (with[1].self_p_all, with[1].self_p_kept);
    assert!(all.is_finite() && kept.is_finite(), "{all} {kept}");
    assert_eq!((with[0].self_kept, with[1].self_kept), (0, 2));
    // Paired, pi plays the same noisy episodes (same pi, same streams) and keeps at most as
    // many: only those D scores above pi's noise-free episode from the same start.
    let mut paired = cfg.clone();
    paired.self_imitation.paired = true;
    let paired = two("paired", paired);
    assert_eq!(figures(&paired[0]), figures(&with[0]));
    assert_eq!(paired[1].self_p_all, all);
    assert!(paired[1].self_kept <= 2, "{}", paired[1].self_kept);
    // Without noise each noisy episode is its start's noise-free one, so D scores it level with
    // its bar and none is kept (a misaligned pair would keep some): pi trains as without the
    // option, and only the steps differ, both episodes' of each start.
    let mut level = cfg.clone();
    level.self_imitation.paired = true;
    level.self_imitation.noise = 0.0;
    let level = two("paired-noise-free", level);
    assert_eq!(level[1].self_kept, 0);
    assert!(level[1].self_p_kept.is_nan() && level[1].self_p_all.is_finite());
    assert_eq!(level[1].pi_loss, without[1].pi_loss);
    assert_eq!(level[1].p_mean, without[1].p_mean);
    assert!(level[1].env_steps > without[1].env_steps);
    // (`algo::self_imitation`'s own tests check which episodes are kept and what pi learns.)
    // A method without D reads none of it: BCO trains the same with and without.
    let (mut bco_with, mut bco_without) = (cfg, off);
    bco_with.method = cilo::config::Method::Bco;
    bco_without.method = cilo::config::Method::Bco;
    let a = tmp.path().join("bco-with");
    let b = tmp.path().join("bco-without");
    let a_rows = train_rows(bco_with, &a, &expert, &random).1;
    let b_rows = train_rows(bco_without, &b, &expert, &random).1;
    assert_eq!(
        a_rows.iter().map(figures).collect::<Vec<_>>(),
        b_rows.iter().map(figures).collect::<Vec<_>>()
    );
    assert_same_training((&a, &a_rows), (&b, &b_rows), "self_imitation under bco");
    // Off, it is left out of config.toml, which reads as before the option.
    let toml = std::fs::read_to_string(tmp.path().join("without/config.toml")).unwrap();
    assert!(!toml.contains("self_imitation"), "{toml}");
}

/// The metrics of iteration 0 of `cfg` trained in `dir` on the demo's data.
fn first_row(dir: &Path, cfg: Config) -> cilo::run::metrics_log::IterationMetrics {
    first_rows(dir, cfg, 1).remove(0)
}

/// The metrics of the first `n` iterations of `cfg` trained in `dir` on the demo's data.
fn first_rows(dir: &Path, cfg: Config, n: usize) -> Vec<cilo::run::metrics_log::IterationMetrics> {
    let (expert, random) = data();
    let mut t = Trainer::create(cfg, dir, &expert, &random, 1).unwrap();
    let mut rows = Vec::new();
    t.run_for(n, |row| rows.push(row.clone())).unwrap();
    rows
}

/// Runs `cfg` in `tmp` straight through and interrupted after two iterations, then checks that
/// both end with the same files; returns the interrupted run's directory.
fn resumes_exactly(tmp: &Path, cfg: Config, extra_files: &[&str]) -> std::path::PathBuf {
    let (expert, random) = data();
    let straight = tmp.join("straight");
    let mut t = Trainer::create(cfg.clone(), &straight, &expert, &random, 1).unwrap();
    t.run(|_| {}).unwrap();
    drop(t);

    let interrupted = tmp.join("interrupted");
    let mut t = Trainer::create(cfg, &interrupted, &expert, &random, 1).unwrap();
    t.run_for(2, |_| {}).unwrap();
    drop(t); // as if killed after the second checkpoint
    let mut t = Trainer::resume(&interrupted, 1).unwrap();
    assert_eq!(t.progress.iteration, 2);
    t.run(|_| {}).unwrap();
    drop(t);

    let files = [
        "m.safetensors",
        "pi.safetensors",
        "d.safetensors",
        "is.npz",
        "pi.adam.safetensors",
    ];
    for file in files.iter().chain(extra_files) {
        let a = std::fs::read(straight.join("checkpoints/last").join(file)).unwrap();
        let b = std::fs::read(interrupted.join("checkpoints/last").join(file)).unwrap();
        assert!(
            a == b,
            "{file} differs between the straight and the resumed run"
        );
    }
    let rows = |d: &Path| {
        std::fs::read_to_string(d.join("metrics.csv"))
            .unwrap()
            .lines()
            .count()
    };
    assert_eq!(rows(&straight), 5);
    assert_eq!(rows(&interrupted), 5);
    interrupted
}

#[test]
fn a_run_directory_is_never_reused_and_bad_inputs_are_named() {
    let tmp = tempfile::tempdir().unwrap();
    let (expert, random) = data();
    let dir = tmp.path().join("run");
    let t = Trainer::create(small_config(1), &dir, &expert, &random, 1).unwrap();
    drop(t);
    let e = Trainer::create(small_config(1), &dir, &expert, &random, 1)
        .err()
        .unwrap();
    assert!(e.to_string().contains("--resume"), "{e}");

    // An expert of another environment.
    let hopper = collect_random("Hopper-v5", 200, 0).unwrap();
    let e = Trainer::create(small_config(1), &tmp.path().join("x"), &hopper, &random, 1)
        .err()
        .unwrap();
    assert!(e.to_string().contains("11"), "{e}");

    // A BC run has no M to report on.
    let mut bc = small_config(1);
    bc.method = cilo::config::Method::Bc;
    let bc_dir = tmp.path().join("bc");
    drop(Trainer::create(bc, &bc_dir, &expert, &random, 1).unwrap());
    let e = label_report(&bc_dir, "last").err().unwrap();
    assert!(e.to_string().contains("BC run has no inverse model"), "{e}");

    // A corrupt checkpoint.
    let mut t = Trainer::resume(&dir, 1).unwrap();
    t.run(|_| {}).unwrap();
    drop(t);
    std::fs::write(
        dir.join("checkpoints/last/pi.safetensors"),
        b"not a checkpoint",
    )
    .unwrap();
    let e = Trainer::resume(&dir, 1).err().unwrap();
    assert!(e.to_string().contains("checkpoint"), "{e}");
}

#[test]
fn a_run_records_its_machine_and_a_resume_on_other_kernels_is_logged() {
    use cilo::run::machine::Machine;
    let tmp = tempfile::tempdir().unwrap();
    let (expert, random) = data();
    let dir = tmp.path().join("run");
    let mut t = Trainer::create(small_config(2), &dir, &expert, &random, 1).unwrap();
    t.run_for(1, |_| {}).unwrap();
    drop(t);
    let file = dir.join("machine.json");
    let read =
        || serde_json::from_str::<Machine>(&std::fs::read_to_string(&file).unwrap()).unwrap();
    let write = |m: &Machine| std::fs::write(&file, serde_json::to_string(m).unwrap()).unwrap();
    let log = dir.join("config-changes.log");
    assert_eq!(read(), Machine::this());

    // Resumed on another machine or build: the change it reports.
    let reported = |what: &str| {
        let t = Trainer::resume(&dir, 1).unwrap();
        t.machine_change.clone().expect(what)
    };
    let resumes_silently = || {
        let t = Trainer::resume(&dir, 1).unwrap();
        assert_eq!(t.machine_change, None);
        drop(t);
        assert!(!log.exists());
    };

    // Resumed where it was trained: nothing to say.
    resumes_silently();

    // Only the CPU's name differs: the kernels are the same, so nothing is logged either.
    let mut renamed = Machine::this();
    renamed.cpu = "the same chip by another name".into();
    write(&renamed);
    resumes_silently();

    // As if it had been trained on a CPU with other features: reported, logged from the
    // iteration it resumes at, and the file now names the machine that goes on.
    let mut other = Machine::this();
    other.cpu = "Elsewhere CPU".into();
    other.simd.push("avx10.2".into());
    write(&other);
    let change = reported("other kernels must be reported");
    assert!(
        change.contains("Elsewhere CPU") && change.contains("avx10.2"),
        "{change}"
    );
    let text = std::fs::read_to_string(&log).unwrap();
    assert!(
        text.starts_with("from iteration 1: machine = Elsewhere CPU") && text.lines().count() == 1,
        "{text}"
    );
    assert_eq!(read(), Machine::this());

    // Trained by another build (or by one from before builds were recorded): logged too.
    std::fs::remove_file(&log).unwrap();
    let mut older = Machine::this();
    older.build = None;
    write(&older);
    let change = reported("another build must be reported");
    assert!(
        change.starts_with("build = unknown build -> ")
            && change.contains(cilo::run::machine::BUILD),
        "{change}"
    );
    assert_eq!(std::fs::read_to_string(&log).unwrap().lines().count(), 1);
    std::fs::write(&log, &text).unwrap();
    assert_eq!(read(), Machine::this());

    // A machine.json that is not one is refused, naming the file.
    std::fs::write(&file, "{\"cpu\": 3}").unwrap();
    let e = Trainer::resume(&dir, 1).err().expect("refused").to_string();
    assert!(e.contains("machine.json") && e.contains("expected"), "{e}");

    // A finished run reopened elsewhere trains nothing more: nothing is logged, and the file
    // still names the machine that trained it.
    write(&Machine::this());
    let mut t = Trainer::resume(&dir, 1).unwrap();
    t.run_for(1, |_| {}).unwrap();
    drop(t);
    write(&other);
    let t = Trainer::resume(&dir, 1).unwrap();
    assert_eq!(t.machine_change, None);
    drop(t);
    assert_eq!(std::fs::read_to_string(&log).unwrap(), text);
    assert_eq!(read(), other);
}

#[test]
fn an_outside_policy_plays_the_run_s_own_episodes_against_its_references() {
    use cilo::algo::evaluate_outside_policy;
    use cilo::data::{collect, Budget};
    let tmp = tempfile::tempdir().unwrap();
    let cfg = small_config(1);
    let (run_seed, env) = (cfg.seed, cfg.env.clone());
    let (expert, random) = data();
    let dir = tmp.path().join("run");
    drop(Trainer::create(cfg, &dir, &expert, &random, 1).unwrap());
    let refs = cilo::algo::trainer::open_run(&dir).unwrap().3;
    // What `cilo collect --seed S` gets for the same policy: episode k from seed S + k.
    let collected = |seed: u64, n: usize| -> Vec<f64> {
        let e = envs::make(&env).unwrap();
        let s = e.action_space();
        let bounds = cilo::policy::BoxBounds {
            low: s.low.clone(),
            high: s.high.clone(),
        };
        let policy = cilo::policy::load_policy("random", e.obs_dim(), bounds, false).unwrap();
        let budget = Budget {
            episodes: Some(n),
            steps: None,
        };
        collect(&env, policy.as_ref(), budget, seed, &|_| {})
            .unwrap()
            .returns()
            .unwrap()
            .to_vec()
    };
    let s = evaluate_outside_policy(&dir, "random", false, Episodes::from(10)).unwrap();
    assert_eq!(
        s.first_seed,
        run_seed + EVAL_SEED_OFFSET,
        "the run's own episodes"
    );
    assert_eq!(s.returns, collected(run_seed + EVAL_SEED_OFFSET, 10));
    assert_eq!(
        (s.episodes, s.spread.episodes, s.references),
        (10, 10, refs)
    );
    let p: Vec<f64> = s
        .returns
        .iter()
        .map(|r| (r - refs.random) / (refs.expert - refs.random))
        .collect();
    assert!((s.p_mean - p.iter().sum::<f64>() / 10.0).abs() < 1e-12);
    assert!(
        s.p_mean < 0.2,
        "the random policy is far from the expert: {}",
        s.p_mean
    );
    assert!(s.terminated > 0, "random actions topple the pendulum");
    // Another first seed, as `--episode-seed` gives it.
    let other = Episodes {
        count: 4,
        first_seed: Some(77),
    };
    let s = evaluate_outside_policy(&dir, "random", false, other).unwrap();
    assert_eq!((s.first_seed, s.returns.clone()), (77, collected(77, 4)));
    // Past 50 episodes the later ones continue in the evaluation's 50 copies; the first 50
    // are still those of seeds 77 + k.
    let many = Episodes {
        count: 53,
        first_seed: Some(77),
    };
    let s = evaluate_outside_policy(&dir, "random", false, many).unwrap();
    assert_eq!((s.episodes, s.returns.len()), (53, 53));
    assert_eq!(s.returns[..50], collected(77, 50)[..]);
    // Clear errors: no episode, a policy file that is not there.
    let e = evaluate_outside_policy(&dir, "random", false, Episodes::from(0))
        .unwrap_err()
        .to_string();
    assert!(e.contains("at least one"), "{e}");
    let missing = tmp.path().join("missing.npy");
    let e = evaluate_outside_policy(&dir, missing.to_str().unwrap(), false, Episodes::from(5))
        .unwrap_err()
        .to_string();
    assert!(e.contains("missing.npy"), "{e}");
}
