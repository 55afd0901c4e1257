//! `cilo reproduce`: finished runs are skipped, a run directory is never resumed under settings
//! it was not started with (its results would be reported under the wrong ones), runs trained
//! several at a time are the runs trained one by one, and a run another process holds is refused.

use cilo::algo::{evaluate, Episodes, EVAL_SEED_OFFSET};
use cilo::data::Layout;
use cilo::demo::{demo_expert, DEMO_ENV};
use cilo::reproduce::{reproduce, Plan, DISJOINT_EPISODE_STRIDE};

fn plan(expert: std::path::PathBuf, iterations: usize) -> Plan {
    Plan {
        tasks: vec![DEMO_ENV.to_string()],
        methods: vec!["bc".to_string()],
        seeds: 0..1,
        jobs: 1,
        iterations: Some(iterations),
        preset: "paper".to_string(),
        experts: vec![expert],
        eval_episodes: 2,
        disjoint_episodes: false,
        threads: 1,
        overrides: [
            "random_pool.steps=2000",
            "random_pool.train=1500",
            "rollout_episodes=2",
            "pi.hidden=16",
            "pi.repeat=1",
        ]
        .map(String::from)
        .to_vec(),
        table_only: false,
        extend: false,
        expert_agents: None,
    }
}

/// Writes the demo's expert to `dir/expert.npz` and returns that path.
fn write_demo_expert(dir: &std::path::Path) -> std::path::PathBuf {
    let expert = dir.join("expert.npz");
    demo_expert(0)
        .unwrap()
        .write(&expert, Layout::Experts)
        .unwrap();
    expert
}

#[test]
fn a_finished_run_is_skipped_and_a_changed_plan_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let expert = write_demo_expert(tmp.path());
    let out = tmp.path().join("out");
    let rows = reproduce(&plan(expert.clone(), 1), &out, |_| {}, |_, _| {}).unwrap();
    assert_eq!(rows.len(), 1);
    assert_eq!(rows[0].iterations, 1);
    // The table says which settings it was made with.
    let md = std::fs::read_to_string(out.join("results.md")).unwrap();
    assert!(
        md.contains("Preset `paper`") && md.contains("`pi.repeat=1`"),
        "{md}"
    );

    // The same plan again: nothing is trained (no new iteration is reported).
    let events = event_files(&out);
    assert_eq!(events.len(), 1);
    let mut trained = 0;
    reproduce(&plan(expert.clone(), 1), &out, |_| {}, |_, _| trained += 1).unwrap();
    assert_eq!(trained, 0);
    // ... and the run, reopened to find it finished, got no new TensorBoard file nor any frame
    // appended to its one file.
    assert_eq!(event_files(&out), events);
    // A row without snapshots ends with their five cells empty, as many cells as the header.
    let csv = std::fs::read_to_string(out.join("results.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines[0].split(',').count(), lines[1].split(',').count());
    assert!(lines[1].ends_with(",,,,,"), "{csv}");
    // A plan that asks for snapshots keeps the run, since they change nothing a run computes,
    // and tables it without them.
    let mut snapshots = plan(expert.clone(), 1);
    snapshots.overrides.push("snapshots=3".into());
    let rows = reproduce(&snapshots, &out, |_| {}, |_, _| trained += 1).unwrap();
    assert_eq!(trained, 0);
    assert!(rows[0].snapshots.is_none());

    // Another iteration count on the same directory: refused, naming both settings.
    let e = reproduce(&plan(expert, 2), &out, |_| {}, |_, _| {})
        .expect_err("a changed plan must be refused");
    let msg = e.to_string();
    assert!(
        msg.contains("iterations = 1") && msg.contains("iterations = 2") && msg.contains("seed0"),
        "{msg}"
    );
}

#[test]
fn a_run_with_the_same_settings_under_another_preset_is_the_same_run() {
    let tmp = tempfile::tempdir().unwrap();
    let expert = write_demo_expert(tmp.path());
    let out = tmp.path().join("out");
    // `states` with the three settings `recovery` adds is `recovery` (`config::tests`).
    let mut states = plan(expert.clone(), 1);
    states.preset = "states".into();
    states
        .overrides
        .push("random_pool.from_expert_states=0".into());
    let mut recovery = states.clone();
    recovery.preset = "recovery".into();
    states.overrides.extend(
        [
            "recovery.transitions=10000",
            "recovery.horizon=1",
            "recovery.noise=0.1",
        ]
        .map(String::from),
    );
    reproduce(&states, &out, |_| {}, |_, _| {}).unwrap();
    let run = out.join("runs").join(DEMO_ENV).join("bc/seed0");
    let config = std::fs::read(run.join("config.toml")).unwrap();
    let mut trained = 0;
    reproduce(&recovery, &out, |_| {}, |_, _| trained += 1).unwrap();
    assert_eq!(trained, 0, "the finished run is kept, not trained again");
    assert_eq!(std::fs::read(run.join("config.toml")).unwrap(), config);
    let md = std::fs::read_to_string(out.join("results.md")).unwrap();
    assert!(
        md.contains("Preset `recovery`")
            && md.contains(&format!("{DEMO_ENV} bc seed 0 (`states`)")),
        "{md}"
    );
    // The label search is not a setting of BC, which has no labels: a preset that turns it on
    // keeps the BC run (and tables it).
    let mut refined = recovery.clone();
    refined.overrides.push("refine.iterations=3".into());
    let rows = reproduce(&refined, &out, |_| {}, |_, _| trained += 1).unwrap();
    assert_eq!((trained, rows.len()), (0, 1), "the BC run is kept");
    assert_eq!(std::fs::read(run.join("config.toml")).unwrap(), config);
    // Nor where sigma is measured: BC has no M, so no sigma.
    let mut agent = refined.clone();
    agent.overrides.push("pi.sigma_from=\"agent\"".into());
    let rows = reproduce(&agent, &out, |_| {}, |_, _| trained += 1).unwrap();
    assert_eq!((trained, rows.len()), (0, 1), "the BC run is kept");
    assert_eq!(std::fs::read(run.join("config.toml")).unwrap(), config);
    // Nor, for BC, whether its targets are clipped to the action bounds, where its expert's
    // actions all lie inside them (the demo's do): it learns them as they are either way.
    let mut free = refined.clone();
    free.overrides.push("pi.target_bounds=\"free\"".into());
    let rows = reproduce(&free, &out, |_| {}, |_, _| trained += 1).unwrap();
    assert_eq!((trained, rows.len()), (0, 1), "the BC run is kept");
    // One expert action outside the bounds makes the clip a setting of BC again.
    let run_expert = run.join("expert.npz");
    let mut data = cilo::data::Dataset::read(&run_expert).unwrap();
    data.actions[0] = 1e3;
    data.write(&run_expert, Layout::Experts).unwrap();
    let e = reproduce(&free, &out, |_| {}, |_, _| {}).expect_err("clipping now matters");
    assert!(e.to_string().contains("pi.target_bounds"), "{e}");
    // Nor the recovery labels, which only a run with an inverse model makes.
    recovery.overrides.extend(
        [
            "recovery.noise=0.2",
            "recovery.launch_steps=20",
            "recovery.launch_share=0.5",
        ]
        .map(String::from),
    );
    let rows = reproduce(&recovery, &out, |_| {}, |_, _| trained += 1).unwrap();
    assert_eq!((trained, rows.len()), (0, 1), "the BC run is kept");
    // Settings BC reads are still refused.
    recovery.overrides.push("pi.repeat=7".into());
    let e = reproduce(&recovery, &out, |_| {}, |_, _| {}).expect_err("other settings");
    assert!(e.to_string().contains("pi.repeat = 7"), "{e}");
}

#[test]
fn table_only_tables_the_finished_runs_and_names_the_others() {
    let tmp = tempfile::tempdir().unwrap();
    let expert = write_demo_expert(tmp.path());
    let out = tmp.path().join("out");
    // Seeds 0 and 1 trained; seed 1's log then cut to its first iteration, as a run killed
    // before its second would hold.
    let mut p = plan(expert, 2);
    p.seeds = 0..2;
    reproduce(&p, &out, |_| {}, |_, _| {}).unwrap();
    let run = |seed: u64| {
        out.join("runs")
            .join(DEMO_ENV)
            .join(format!("bc/seed{seed}"))
    };
    let log = std::fs::read_to_string(run(1).join("metrics.csv")).unwrap();
    let lines: Vec<&str> = log.lines().collect();
    assert_eq!(lines.len(), 3, "a header and two iterations");
    std::fs::write(
        run(1).join("metrics.csv"),
        format!("{}\n{}\n", lines[0], lines[1]),
    )
    .unwrap();
    let before = std::fs::read(run(1).join("metrics.csv")).unwrap();

    p.seeds = 0..3;
    p.table_only = true;
    p.jobs = 2;
    let mut trained = 0;
    let rows = reproduce(&p, &out, |_| {}, |_, _| trained += 1).unwrap();
    assert_eq!(trained, 0);
    assert_eq!((rows.len(), rows[0].seeds), (1, 1));
    assert_eq!(std::fs::read(run(1).join("metrics.csv")).unwrap(), before);
    assert!(!run(2).exists());
    let md = std::fs::read_to_string(out.join("results.md")).unwrap();
    assert!(
        md.contains(&format!(
            "not in the table: {DEMO_ENV} bc seed 1, {DEMO_ENV} bc seed 2"
        )),
        "{md}"
    );
    assert!(!md.contains("at a time"), "nothing was trained here: {md}");
    // The machines named are the tabled runs' (seed 2 has no directory, so no machine).
    assert!(!md.contains("unknown"), "{md}");
    // Nothing finished at all: an error naming the runs, and no table.
    p.methods = vec!["cilo".into()];
    let e =
        reproduce(&p, &tmp.path().join("empty"), |_| {}, |_, _| {}).expect_err("nothing to table");
    assert!(
        e.to_string().contains("no finished run") && e.to_string().contains("cilo seed 0"),
        "{e}"
    );
    assert!(!tmp.path().join("empty/results.md").exists());
}

/// The TensorBoard event files under `dir`, at any depth, with their contents, by path.
fn event_files(dir: &std::path::Path) -> Vec<(std::path::PathBuf, Vec<u8>)> {
    let mut found = Vec::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let p = entry.unwrap().path();
        if p.is_dir() {
            found.extend(event_files(&p));
        } else if p
            .file_name()
            .is_some_and(|n| n.to_string_lossy().starts_with("events.out.tfevents."))
        {
            let bytes = std::fs::read(&p).unwrap();
            found.push((p, bytes));
        }
    }
    found.sort();
    found
}

/// Every file of every run's last checkpoint (BC and CILO, seeds 0 and 1, those trained), by
/// path under `out`.
fn checkpoints(out: &std::path::Path) -> Vec<(String, Vec<u8>)> {
    let mut files = Vec::new();
    for method in ["bc", "cilo"] {
        for seed in 0..2 {
            let dir = out
                .join("runs")
                .join(DEMO_ENV)
                .join(method)
                .join(format!("seed{seed}"))
                .join("checkpoints/last");
            if !dir.exists() {
                continue;
            }
            let dir = std::fs::canonicalize(&dir).unwrap();
            let mut names: Vec<_> = std::fs::read_dir(&dir)
                .unwrap()
                .map(|e| e.unwrap().file_name().into_string().unwrap())
                .collect();
            names.sort();
            for name in names {
                let bytes = std::fs::read(dir.join(&name)).unwrap();
                files.push((format!("{method}/seed{seed}/{name}"), bytes));
            }
        }
    }
    files
}

#[test]
fn runs_trained_two_at_a_time_are_the_runs_trained_one_by_one() {
    let tmp = tempfile::tempdir().unwrap();
    let expert = write_demo_expert(tmp.path());
    let both = |jobs: usize| {
        let mut p = plan(expert.clone(), 2);
        p.methods = vec!["bc".into(), "cilo".into()];
        p.seeds = 0..2;
        p.jobs = jobs;
        p.overrides.extend(
            [
                "m.hidden=16",
                "d.batch=2",
                "random_pool.from_expert_states=200",
            ]
            .map(String::from),
        );
        p
    };
    let one = tmp.path().join("one-by-one");
    let two = tmp.path().join("two-at-a-time");
    let rows_one = reproduce(&both(1), &one, |_| {}, |_, _| {}).unwrap();
    let mut reported = 0;
    let rows_two = reproduce(&both(2), &two, |_| {}, |_, _| reported += 1).unwrap();
    // 2 methods x 2 seeds x 2 iterations, each reported once.
    assert_eq!(reported, 8);
    let figures = |rows: &[cilo::reproduce::ResultRow]| {
        rows.iter()
            .map(|r| {
                (
                    r.task.clone(),
                    r.method.clone(),
                    r.p_mean,
                    r.p_std,
                    r.aer_mean,
                )
            })
            .collect::<Vec<_>>()
    };
    assert_eq!(figures(&rows_one), figures(&rows_two));
    let (a, b) = (checkpoints(&one), checkpoints(&two));
    assert!(a.len() >= 8, "{} checkpoint files", a.len());
    assert_eq!(a.len(), b.len());
    for ((name_a, bytes_a), (name_b, bytes_b)) in a.iter().zip(&b) {
        assert_eq!(name_a, name_b);
        assert!(
            bytes_a == bytes_b,
            "{name_a} differs between one and two jobs"
        );
    }
    // Every iteration recorded the memory of the process that trained it, and how many runs
    // it trained then (at least this one; how many more depends on timing, and on the other
    // tests of this binary).
    for dir in [&one, &two] {
        for method in ["bc", "cilo"] {
            for seed in 0..2 {
                let log = dir
                    .join("runs")
                    .join(DEMO_ENV)
                    .join(format!("{method}/seed{seed}"));
                let rows =
                    cilo::run::metrics_log::MetricsLog::read(&log.join("metrics.csv")).unwrap();
                assert_eq!(rows.len(), 2);
                for r in &rows {
                    assert!(r.peak_mb > 0.0 && r.runs_in_process >= 1, "{log:?}: {r:?}");
                }
            }
        }
    }
    assert!(rows_two
        .iter()
        .all(|r| r.peak_mb > 0.0 && r.peak_iterations == (4, 4)));
    let md = std::fs::read_to_string(two.join("results.md")).unwrap();
    assert!(md.contains(" MB") && !md.contains("not recorded"), "{md}");
    // No lock is left behind.
    assert!(!one
        .join("runs")
        .join(DEMO_ENV)
        .join("bc/seed0/train.lock")
        .exists());
}

#[test]
fn a_run_another_process_trains_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let expert = write_demo_expert(tmp.path());
    let out = tmp.path().join("out");
    reproduce(&plan(expert.clone(), 1), &out, |_| {}, |_, _| {}).unwrap();
    let run = out.join("runs").join(DEMO_ENV).join("bc/seed0");
    let metrics = std::fs::read(run.join("metrics.csv")).unwrap();
    // A live process (this one) holds the run's lock.
    std::fs::write(run.join("train.lock"), format!("{}\n", std::process::id())).unwrap();
    let e = cilo::algo::Trainer::resume(&run, 1)
        .err()
        .expect("a held run must be refused");
    let msg = e.to_string();
    assert!(
        msg.contains("train.lock") && msg.contains(&format!("process {}", std::process::id())),
        "{msg}"
    );
    assert_eq!(std::fs::read(run.join("metrics.csv")).unwrap(), metrics);
}

#[test]
fn an_override_scoped_to_a_task_applies_to_its_runs_only_and_after_iterations() {
    use cilo::config::Config;
    use cilo::reproduce::task_overrides;
    let mut p = plan(std::path::PathBuf::from("unused.npz"), 20);
    p.tasks = vec!["Hopper-v5".into(), "HalfCheetah-v5".into()];
    p.preset = "recovery".into();
    p.overrides = [
        "HalfCheetah-v5:iterations=30",
        "m.lr=1e-3",
        // A value may hold a colon; the override is still every task's.
        "env=\"Hopper-v5:terminate_when_unhealthy=true\"",
        "Hopper-v5: pi.lr = 5e-4",
    ]
    .map(String::from)
    .to_vec();
    let hopper = task_overrides(&p, "Hopper-v5").unwrap();
    assert_eq!(
        hopper,
        [
            "m.lr=1e-3",
            "env=\"Hopper-v5:terminate_when_unhealthy=true\"",
            "iterations=20",
            " pi.lr = 5e-4"
        ]
    );
    let cheetah = task_overrides(&p, "HalfCheetah-v5").unwrap();
    assert_eq!(cheetah.last().map(String::as_str), Some("iterations=30"));
    let resolve = |task: &str, overrides: &[String]| {
        let own_env: Vec<String> = overrides
            .iter()
            .filter(|o| !o.starts_with("env="))
            .cloned()
            .collect();
        Config::resolve("recovery", task, None, &own_env).unwrap()
    };
    let cfg = resolve("HalfCheetah-v5", &cheetah);
    assert_eq!((cfg.iterations, cfg.m.lr), (30, 1e-3));
    let cfg = resolve("Hopper-v5", &hopper);
    assert_eq!((cfg.iterations, cfg.m.lr, cfg.pi.lr), (20, 1e-3, 5e-4));

    // A scope naming a task that is not reproduced is refused, naming it and the tasks.
    p.overrides = vec!["Ant-v5:iterations=30".into()];
    let e = task_overrides(&p, "Hopper-v5").expect_err("an unknown scope must be refused");
    let msg = e.to_string();
    assert!(
        msg.contains("Ant-v5:iterations=30") && msg.contains("Hopper-v5, HalfCheetah-v5"),
        "{msg}"
    );
}

#[test]
fn a_scoped_iteration_count_is_the_runs_and_the_tables() {
    let tmp = tempfile::tempdir().unwrap();
    let expert = write_demo_expert(tmp.path());
    let out = tmp.path().join("out");
    let mut p = plan(expert, 1);
    p.overrides.push(format!("{DEMO_ENV}:iterations=2"));
    let rows = reproduce(&p, &out, |_| {}, |_, _| {}).unwrap();
    assert_eq!(rows[0].iterations, 2);
    let md = std::fs::read_to_string(out.join("results.md")).unwrap();
    assert!(md.contains(&format!("`{DEMO_ENV}:iterations=2`")), "{md}");
    // ... and names the machine that trained the runs.
    let machine = cilo::run::machine::Machine::this().describe();
    assert!(md.contains(&format!("Trained on: {machine}.")), "{md}");
    // ... and the build.
    let build = cilo::run::machine::BUILD;
    assert!(md.contains(&format!("Built from: {build}.\n")), "{md}");
    assert!(build.starts_with(env!("CARGO_PKG_VERSION")), "{build}");

    // Seeds of two builds: the table says which run came from which.
    p.seeds = 0..2;
    reproduce(&p, &out, |_| {}, |_, _| {}).unwrap();
    let seed1 = out.join(format!("runs/{DEMO_ENV}/bc/seed1/machine.json"));
    let mut older: cilo::run::machine::Machine =
        serde_json::from_str(&std::fs::read_to_string(&seed1).unwrap()).unwrap();
    older.build = None;
    std::fs::write(&seed1, serde_json::to_string(&older).unwrap()).unwrap();
    p.table_only = true;
    reproduce(&p, &out, |_| {}, |_, _| {}).unwrap();
    let md = std::fs::read_to_string(out.join("results.md")).unwrap();
    assert!(
        md.contains(&format!(
            "Built from several builds, which may round differently (a change in the code can change the arithmetic), so their rows are not what one build would give: {build} ({DEMO_ENV} bc seed 0); unknown build ({DEMO_ENV} bc seed 1)."
        )),
        "{md}"
    );
    p.seeds = 0..1;
    p.table_only = false;

    // Nothing is created for a plan with a scope that names no task of it.
    let other = tmp.path().join("other");
    p.overrides.push("Ant-v5:iterations=3".into());
    let e = reproduce(&p, &other, |_| {}, |_, _| {}).expect_err("unknown scope");
    assert!(e.to_string().contains("Ant-v5"), "{e}");
    assert!(!other.exists());
}

#[test]
fn extend_resumes_finished_runs_to_more_iterations_and_the_table_names_them() {
    let tmp = tempfile::tempdir().unwrap();
    let expert = write_demo_expert(tmp.path());
    let out = tmp.path().join("out");
    reproduce(&plan(expert.clone(), 1), &out, |_| {}, |_, _| {}).unwrap();
    let run = out.join("runs").join(DEMO_ENV).join("bc/seed0");
    let config = std::fs::read(run.join("config.toml")).unwrap();

    // Another setting besides the iterations: refused, and the directory left as it was.
    let mut other = plan(expert.clone(), 2);
    other.extend = true;
    other.overrides.push("pi.lr=0.002".into());
    let e = reproduce(&other, &out, |_| {}, |_, _| {}).expect_err("not only iterations");
    assert!(e.to_string().contains("pi.lr"), "{e}");
    assert_eq!(std::fs::read(run.join("config.toml")).unwrap(), config);
    assert!(!run.join("config-changes.log").exists());

    // Only more iterations: the run goes on from where it stopped (one new iteration).
    let mut longer = plan(expert.clone(), 2);
    longer.extend = true;
    let mut trained = Vec::new();
    let rows = reproduce(&longer, &out, |_| {}, |_, row| trained.push(row.iteration)).unwrap();
    assert_eq!(
        trained,
        vec![1],
        "iteration 0 was done; only iteration 1 is trained"
    );
    assert_eq!(rows[0].iterations, 2);
    let log = std::fs::read_to_string(run.join("config-changes.log")).unwrap();
    assert_eq!(log, "from iteration 1: iterations = 1 -> 2\n");
    let md = std::fs::read_to_string(out.join("results.md")).unwrap();
    assert!(
        md.contains(&format!(
            "{DEMO_ENV} bc seed 0 (from iteration 1: iterations = 1 -> 2)"
        )),
        "the table names the extended run: {md}"
    );

    // The extended run is now finished at 2: the same plan again trains nothing, with or
    // without `extend`, and fewer iterations are refused as before.
    let mut again = 0;
    reproduce(&longer, &out, |_| {}, |_, _| again += 1).unwrap();
    longer.extend = false;
    reproduce(&longer, &out, |_| {}, |_, _| again += 1).unwrap();
    assert_eq!(again, 0);
    let mut shorter = plan(expert, 1);
    shorter.extend = true;
    let e = reproduce(&shorter, &out, |_| {}, |_, _| {}).expect_err("fewer iterations");
    assert!(e.to_string().contains("iterations = 2"), "{e}");
}

#[test]
fn seeds_trained_in_parts_are_the_seeds_trained_together() {
    let tmp = tempfile::tempdir().unwrap();
    let expert = write_demo_expert(tmp.path());
    let with = |seeds: std::ops::Range<u64>| {
        let mut p = plan(expert.clone(), 2);
        p.seeds = seeds;
        p.overrides.push("snapshots=1".into());
        p
    };
    let together = tmp.path().join("together");
    let parts = tmp.path().join("parts");
    let rows_together = reproduce(&with(0..2), &together, |_| {}, |_, _| {}).unwrap();
    // Seed 1 alone first: seed 0 is not trained. One seed makes no ensemble.
    let alone = reproduce(&with(1..2), &parts, |_| {}, |_, _| {}).unwrap();
    assert!(alone[0].ensemble.is_none());
    let md = std::fs::read_to_string(parts.join("results.md")).unwrap();
    assert!(!md.contains("The seeds as one policy"), "{md}");
    let seed_dir = |out: &std::path::Path, seed: u64| {
        out.join("runs")
            .join(DEMO_ENV)
            .join(format!("bc/seed{seed}"))
    };
    assert!(!seed_dir(&parts, 0).exists());
    assert!(seed_dir(&parts, 1).join("metrics.csv").exists());
    // Then seed 0, and the whole range tabled: seed 1 is kept, not trained again.
    reproduce(&with(0..1), &parts, |_| {}, |_, _| {}).unwrap();
    let mut trained = 0;
    let rows_parts = reproduce(&with(0..2), &parts, |_| {}, |_, _| trained += 1).unwrap();
    assert_eq!(trained, 0);
    assert_eq!(rows_parts.len(), 1);
    assert_eq!(rows_parts[0].seeds, 2);
    assert_eq!(rows_parts[0].p_seeds, rows_together[0].p_seeds);
    // Two seeds also act as one ensemble, the same whichever way they were trained.
    let (a, b) = (
        rows_parts[0].ensemble.unwrap(),
        rows_together[0].ensemble.unwrap(),
    );
    assert_eq!(a.p_mean, b.p_mean);
    assert!(a.p_mean.is_finite() && a.spread.episodes == 2, "{a:?}");
    // The table names its seeds, and every row of results.csv has the header's columns.
    let md = std::fs::read_to_string(parts.join("results.md")).unwrap();
    assert!(md.contains("Seeds 0 to 1 of each task and method."), "{md}");
    assert!(md.contains("The seeds as one policy"), "{md}");
    let csv = std::fs::read_to_string(parts.join("results.csv")).unwrap();
    let columns = |line: &str| line.split(',').count();
    let mut lines = csv.lines();
    let header = columns(lines.next().unwrap());
    assert!(header >= 29 && csv.starts_with("task,"), "{csv}");
    assert!(
        csv.lines()
            .next()
            .unwrap()
            .ends_with(",p_ensemble,p_ensemble_episode_median,ensemble_episodes_failed,ensemble_episodes,p_first_seed,snapshots,p_snapshots,p_snapshots_std,p_snapshots_lo95,p_snapshots_hi95,cilo_minus_this_paired_lo95,cilo_minus_this_paired_hi95"),
        "{csv}"
    );
    for line in lines {
        assert_eq!(columns(line), header, "{csv}");
    }
    // The row's ensemble's figures, its first seed alone, and its seeds' snapshots.
    let names: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let cells: Vec<&str> = csv.lines().nth(1).unwrap().split(',').collect();
    let cell = |name: &str| cells[names.iter().position(|n| *n == name).unwrap()];
    let tail: Vec<f64> = [
        "p_ensemble",
        "p_ensemble_episode_median",
        "ensemble_episodes_failed",
        "ensemble_episodes",
        "p_first_seed",
    ]
    .iter()
    .map(|c| cell(c).parse().unwrap())
    .collect();
    let first_alone = rows_parts[0].p_seeds[0];
    assert!((tail[0] - a.p_mean).abs() < 1e-4, "{csv}");
    assert!((tail[1] - a.spread.p_median).abs() < 1e-4, "{csv}");
    assert_eq!(tail[2], a.spread.failed as f64);
    assert_eq!(tail[3], a.spread.episodes as f64);
    assert!(
        (tail[4] - first_alone).abs() < 1e-4 && a.p_first_seed == first_alone,
        "{csv}"
    );
    // Each seed's one snapshot, its best rollout's iteration, is its best checkpoint (no
    // selection episodes under `paper`), on its own episodes: the same P, whichever way the
    // seeds were trained.
    let (s, t) = (
        rows_parts[0].snapshots.clone().unwrap(),
        rows_together[0].snapshots.clone().unwrap(),
    );
    assert_eq!((s.k, &s.p_seeds), (1, &t.p_seeds));
    assert_eq!(s.p_seeds, rows_parts[0].p_seeds);
    assert_eq!(s.episode_p, rows_parts[0].episode_p);
    assert_eq!(cell("snapshots"), "1");
    // A BC-only table has no CILO row to set it against.
    assert_eq!(cell("cilo_minus_this_paired_lo95"), "");
    let p: f64 = cell("p_snapshots").parse().unwrap();
    assert!((p - s.p_mean).abs() < 1e-4, "{csv}");
    assert!(md.contains("Each run's snapshots as one policy"), "{md}");
    assert!(
        md.contains("from environment seed 2^40 + s (seed s's"),
        "{md}"
    );
    // The same runs tabled on each seed's own episodes: seed 0's are the default's, seed 1's
    // start 2^20 further on; the snapshots and the ensemble play the same ones.
    let mut disjoint = with(0..2);
    disjoint.disjoint_episodes = true;
    disjoint.table_only = true;
    let rows_disjoint = reproduce(&disjoint, &parts, |_| {}, |_, _| trained += 1).unwrap();
    assert_eq!(trained, 0);
    let row = &rows_disjoint[0];
    assert_eq!(row.episode_p[0], rows_parts[0].episode_p[0]);
    let own = evaluate(
        &seed_dir(&parts, 1),
        "best",
        Episodes::from_seed(2, EVAL_SEED_OFFSET + DISJOINT_EPISODE_STRIDE),
        1,
    )
    .unwrap();
    assert_eq!(row.p_seeds[1], own.p_mean);
    assert_eq!(row.snapshots.as_ref().unwrap().episode_p, row.episode_p);
    assert_eq!(row.ensemble.unwrap().p_mean, a.p_mean);
    let md = std::fs::read_to_string(parts.join("results.md")).unwrap();
    assert!(
        md.contains("episodes of its own (`--disjoint-episodes`)"),
        "{md}"
    );
    // No seed, or no evaluation episode, is an error, not an empty table.
    let mut none = with(0..2);
    none.seeds = 2..2;
    let e = reproduce(&none, &parts, |_| {}, |_, _| {}).unwrap_err();
    assert!(e.to_string().contains("seeds 2..2"), "{e}");
    let mut none = with(0..2);
    none.eval_episodes = 0;
    let e = reproduce(&none, &parts, |_| {}, |_, _| {}).unwrap_err();
    assert!(e.to_string().contains("0 evaluation episodes"), "{e}");
    let files = checkpoints(&together);
    assert!(files.len() >= 4, "{} checkpoint files", files.len());
    assert_eq!(checkpoints(&parts), files);
}

/// The returns, environment seeds and P that `out/episodes.csv` gives `method`'s seed `seed`,
/// in episode order.
fn episode_lines(out: &std::path::Path, method: &str, seed: u64) -> (Vec<f64>, Vec<u64>, Vec<f64>) {
    let csv = std::fs::read_to_string(out.join("episodes.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some("task,method,seed,episode,env_seed,return,p")
    );
    let (mut returns, mut env_seeds, mut ps) = (Vec::new(), Vec::new(), Vec::new());
    for line in lines {
        let c: Vec<&str> = line.split(',').collect();
        assert_eq!(c.len(), 7, "{line}");
        if c[1] == method && c[2] == seed.to_string() {
            assert_eq!(c[3], returns.len().to_string(), "in episode order: {line}");
            env_seeds.push(c[4].parse().unwrap());
            returns.push(c[5].parse().unwrap());
            ps.push(c[6].parse().unwrap());
        }
    }
    (returns, env_seeds, ps)
}

#[test]
fn the_expert_agent_plays_every_seed_s_episodes_and_a_plan_it_cannot_serve_is_refused_first() {
    use cilo::data::{collect, Budget};
    use cilo::io::{write_npy, NpyArray};
    let tmp = tempfile::tempdir().unwrap();
    // The demo's expert set, named after its agent, a linear controller ([obs, 1] @ W) kept in
    // the agents' directory: here a weak one (a tenth of the LQR gain), which lets the pendulum
    // fall sooner or later by its start state, so that each seed's episodes score their own P.
    let expert = tmp.path().join(format!("{DEMO_ENV}_linear.npz"));
    demo_expert(0)
        .unwrap()
        .write(&expert, Layout::Experts)
        .unwrap();
    let mut env = envs::make(DEMO_ENV).unwrap();
    let ctrl = cilo::lqr::lqr_controller(env.as_mut(), &[0.0, 0.0], &[1.0, 10.0, 0.1, 0.1], &[0.1])
        .unwrap();
    let d = ctrl.x_star.len();
    let mut w: Vec<f64> = ctrl.gain.iter().map(|k| -0.1 * k).collect();
    w.push((0..d).map(|j| 0.1 * ctrl.gain[j] * ctrl.x_star[j]).sum());
    let agents = tmp.path().join("agents");
    std::fs::create_dir_all(agents.join("linear")).unwrap();
    let w_file = agents.join(format!("linear/{DEMO_ENV}_W.npy"));
    write_npy(&w_file, &NpyArray::from_f64(vec![d + 1, 1], w)).unwrap();
    let mut p = plan(expert.clone(), 1);
    p.seeds = 0..2;
    p.expert_agents = Some(agents.clone());
    let out = tmp.path().join("out");

    // Refused before anything is made: a set no agent is known for.
    let unknown = tmp.path().join(format!("{DEMO_ENV}_mine.npz"));
    std::fs::copy(&expert, &unknown).unwrap();
    let mut other = p.clone();
    other.experts = vec![unknown];
    let e = reproduce(&other, &out, |_| {}, |_, _| {}).unwrap_err();
    assert!(e.to_string().contains(&format!("`{DEMO_ENV}_mine`")), "{e}");
    assert!(!out.exists(), "a refused plan makes no directory");

    reproduce(&p, &out, |_| {}, |_, _| {}).unwrap();
    let md = std::fs::read_to_string(out.join("results.md")).unwrap();
    assert!(
        md.contains("The expert agents on the same episodes")
            && md.contains(&format!("`linear/{DEMO_ENV}_W.npy` ({DEMO_ENV}_linear)")),
        "{md}"
    );
    let csv = std::fs::read_to_string(out.join("expert-agents.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 2, "{csv}");
    let header: Vec<&str> = lines[0].split(',').collect();
    let cells: Vec<&str> = lines[1].split(',').collect();
    assert_eq!(header.len(), cells.len(), "{csv}");
    let cell = |name: &str| cells[header.iter().position(|h| *h == name).unwrap()];
    assert_eq!((cell("seeds"), cell("episodes")), ("2", "4"));
    // Each seed's P is the agent's return on that seed's own episodes (what `cilo collect`
    // records from environment seed 2^40 + s on), against the runs' references.
    let e = envs::make(DEMO_ENV).unwrap();
    let space = e.action_space();
    let bounds = cilo::policy::BoxBounds {
        low: space.low.clone(),
        high: space.high.clone(),
    };
    let agent =
        cilo::policy::load_policy(w_file.to_str().unwrap(), e.obs_dim(), bounds, false).unwrap();
    let seeds: Vec<f64> = cell("p_seeds")
        .split(';')
        .map(|v| v.parse().unwrap())
        .collect();
    for (s, &p_seed) in seeds.iter().enumerate() {
        let run = out.join("runs").join(DEMO_ENV).join(format!("bc/seed{s}"));
        let refs = cilo::algo::trainer::open_run(&run).unwrap().3;
        let budget = Budget {
            episodes: Some(2),
            steps: None,
        };
        let data = collect(
            DEMO_ENV,
            agent.as_ref(),
            budget,
            EVAL_SEED_OFFSET + s as u64,
            &|_| {},
        )
        .unwrap();
        let returns = data.returns().unwrap();
        let p = returns
            .iter()
            .map(|r| (r - refs.random) / (refs.expert - refs.random))
            .sum::<f64>()
            / 2.0;
        assert!((p - p_seed).abs() < 1e-4, "seed {s}: {p} against {p_seed}");
        // episodes.csv holds each episode of the agent and of the method, with its start
        // state's environment seed: the agent's returns those above, the method's those its
        // best checkpoint scores on the seed's episodes.
        let best = evaluate(&run, "best", Episodes::from(2), 1).unwrap();
        for (method, expected) in [("expert-agent", returns), ("bc", &best.returns[..])] {
            let (got, env_seeds, ps) = episode_lines(&out, method, s as u64);
            assert_eq!(got, expected, "{method} seed {s}");
            for (r, p) in got.iter().zip(&ps) {
                let want = (r - refs.random) / (refs.expert - refs.random);
                assert!(
                    (p - want).abs() < 1e-12,
                    "{method} seed {s}: P {p} of return {r}"
                );
            }
            let first = EVAL_SEED_OFFSET + s as u64;
            assert_eq!(env_seeds, vec![first, first + 1], "{method} seed {s}");
        }
    }
    assert!(
        (seeds[0] - seeds[1]).abs() > 1e-3,
        "the seeds' episodes tell apart: {seeds:?}"
    );
    // `cilo compare` reads the directory back: each row's seeds score what the tables say,
    // and the references it infers from the returns are the runs'.
    let source = cilo::reproduce::compare::Source::parse(out.to_str().unwrap()).unwrap();
    let compared = cilo::reproduce::compare::read(&[source]).unwrap();
    let methods: Vec<&str> = compared.rows.iter().map(|r| r.method.as_str()).collect();
    assert_eq!(methods, ["bc", "expert-agent"]);
    let agent_row = &compared.rows[1];
    for (got, want) in agent_row.p_seeds().iter().zip(&seeds) {
        assert!((got - want).abs() < 1e-4, "{got} against {want}");
    }
    let results = std::fs::read_to_string(out.join("results.csv")).unwrap();
    let rows: Vec<Vec<&str>> = results.lines().map(|l| l.split(',').collect()).collect();
    let col = rows[0].iter().position(|h| *h == "p_seeds").unwrap();
    let bc_seeds: Vec<f64> = rows[1][col]
        .split(';')
        .map(|v| v.parse().unwrap())
        .collect();
    assert_eq!(compared.rows[0].seeds.len(), bc_seeds.len());
    for (got, want) in compared.rows[0].p_seeds().iter().zip(&bc_seeds) {
        assert!((got - want).abs() < 1e-4, "{got} against {want}");
    }
    let refs = cilo::algo::trainer::open_run(&out.join("runs").join(DEMO_ENV).join("bc/seed0"))
        .unwrap()
        .3;
    if let Some((_, r)) = compared.references.first() {
        assert!((r.expert - refs.expert).abs() < 1e-6 * refs.expert.abs().max(1.0));
        assert!((r.random - refs.random).abs() < 1e-6 * refs.expert.abs().max(1.0));
    }
    // Tabled again without the agents, the directory drops their table.
    let mut without = p.clone();
    without.expert_agents = None;
    without.table_only = true;
    reproduce(&without, &out, |_| {}, |_, _| {}).unwrap();
    assert!(!out.join("expert-agents.csv").exists());
    let md = std::fs::read_to_string(out.join("results.md")).unwrap();
    assert!(!md.contains("The expert agents"), "{md}");
}
