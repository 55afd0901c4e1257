//! `cilo::data::collect`: a quick seeded check, and (ignored, slow) the expert returns.
//!
//! Run the slow one with `cargo test --release -p cilo --test data_collect -- --ignored --nocapture`.

use std::path::PathBuf;

use cilo::data::{collect, Budget};
use cilo::policy::{load_policy, BoxBounds, Policy};

fn shared() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared")
}

fn policy_for(spec: &str, policy: &str, zero_pad: bool) -> Box<dyn Policy> {
    let env = envs::make(spec).unwrap();
    let bounds = BoxBounds {
        low: env.action_space().low.clone(),
        high: env.action_space().high.clone(),
    };
    load_policy(policy, env.obs_dim(), bounds, zero_pad).unwrap()
}

#[test]
fn random_pool_is_seeded_and_cut_at_the_step_budget() {
    let spec = "InvertedPendulum-v5";
    let p = policy_for(spec, "random", false);
    let budget = Budget {
        episodes: None,
        steps: Some(500),
    };
    let a = collect(spec, p.as_ref(), budget, 3, &|_| {}).unwrap();
    let b = collect(spec, p.as_ref(), budget, 3, &|_| {}).unwrap();
    assert_eq!(a, b);
    assert_eq!(a.len(), 500);
    a.validate().unwrap();
    let returns = a.returns().unwrap();
    assert!(returns.len() + 1 >= a.n_episodes() && returns.len() <= a.n_episodes());
    let c = collect(spec, p.as_ref(), budget, 4, &|_| {}).unwrap();
    assert_ne!(a.states, c.states);
    let e = collect(
        "Hopper-v5",
        p.as_ref(),
        Budget {
            episodes: Some(1),
            steps: None,
        },
        0,
        &|_| {},
    )
    .unwrap_err();
    assert!(e.to_string().contains("observations"), "{e}");
}

#[test]
#[ignore = "slow: 10 episodes per expert; run with --release -- --ignored"]
fn experts_reach_their_returns() {
    let zoo = shared().join("experts/zoo");
    let cases: [(&str, PathBuf, bool, f64); 5] = [
        (
            "Hopper-v5",
            zoo.join("trpo/Hopper-v3_1/Hopper-v3.zip"),
            false,
            3500.0,
        ),
        (
            "HalfCheetah-v5",
            zoo.join("sac/HalfCheetah-v3_1/HalfCheetah-v3.zip"),
            false,
            9000.0,
        ),
        (
            "Swimmer-v5",
            zoo.join("trpo/Swimmer-v3_1/Swimmer-v3.zip"),
            false,
            350.0,
        ),
        (
            "Ant-v5:include_cfrc_ext_in_observation=false",
            zoo.join("trpo/Ant-v3_1/Ant-v3.zip"),
            true,
            4800.0,
        ),
        (
            "InvertedPendulum-v5",
            shared().join("experts/linear/InvertedPendulum-v5_W.npy"),
            false,
            1000.0,
        ),
    ];
    for (spec, path, pad, min) in cases {
        let p = policy_for(spec, path.to_str().unwrap(), pad);
        let d = collect(
            spec,
            p.as_ref(),
            Budget {
                episodes: Some(10),
                steps: None,
            },
            0,
            &|_| {},
        )
        .unwrap();
        let (mean, std) = d.return_stats().unwrap();
        eprintln!("{spec} {}: {mean:.1} +- {std:.1}", path.display());
        assert_eq!(d.returns().unwrap().len(), 10);
        assert!(mean >= min, "{spec}: mean return {mean} < {min}");
    }
}

#[test]
fn random_pool_helper_records_r_random() {
    let d = cilo::data::collect_random("InvertedPendulum-v5", 2000, 1).unwrap();
    assert_eq!(d.len(), 2000);
    let s = d.summary.unwrap();
    assert_eq!(s.kind, cilo::data::SummaryKind::Random);
    // Uniform random actions keep the pendulum up for a handful of steps.
    assert!(s.mean > 1.0 && s.mean < 20.0, "{}", s.mean);
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("pool.npz");
    d.write(&p, cilo::data::Layout::Experts).unwrap();
    let mut back = cilo::data::Dataset::read(&p).unwrap();
    back.source = d.source.clone();
    assert_eq!(back, d);
    assert!(cilo::data::collect_random("NoSuchEnv-v0", 10, 0)
        .unwrap_err()
        .to_string()
        .contains("NoSuchEnv-v0"));
}
