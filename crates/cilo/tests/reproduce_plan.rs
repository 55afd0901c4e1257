//! `cilo reproduce`: finished runs are skipped, and a run directory is never resumed under
//! settings it was not started with (its results would be reported under the wrong ones).

use cilo::data::Layout;
use cilo::demo::{demo_expert, DEMO_ENV};
use cilo::reproduce::{reproduce, Plan};

fn plan(expert: std::path::PathBuf, iterations: usize) -> Plan {
    Plan {
        tasks: vec![DEMO_ENV.to_string()],
        methods: vec!["bc".to_string()],
        seeds: 1,
        iterations: Some(iterations),
        preset: "paper".to_string(),
        experts: vec![expert],
        eval_episodes: 2,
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
    }
}

#[test]
fn a_finished_run_is_skipped_and_a_changed_plan_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let expert = tmp.path().join("expert.npz");
    demo_expert(0)
        .unwrap()
        .write(&expert, Layout::Experts)
        .unwrap();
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
    let mut trained = 0;
    reproduce(&plan(expert.clone(), 1), &out, |_| {}, |_, _| trained += 1).unwrap();
    assert_eq!(trained, 0);

    // Another iteration count on the same directory: refused, naming both settings.
    let e = reproduce(&plan(expert, 2), &out, |_| {}, |_, _| {})
        .expect_err("a changed plan must be refused");
    let msg = e.to_string();
    assert!(
        msg.contains("iterations = 1") && msg.contains("iterations = 2") && msg.contains("seed0"),
        "{msg}"
    );
}
