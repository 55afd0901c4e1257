//! `cilo::policy`: zoo agents reproduce SB3's own predictions (fixtures made by
//! scripts/fixtures/make_sb3_fixtures.py), plus the linear and random policies.

use std::path::{Path, PathBuf};

use cilo::io::read_npz;
use cilo::policy::{
    load_policy, load_vecnormalize, Algo, BoxBounds, LinearPolicy, Policy, RandomPolicy,
    ZooOptions, ZooPolicy,
};
use rand::SeedableRng;

fn manifest() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn shared() -> PathBuf {
    manifest().join("../../../shared")
}

fn agent_path(algo: &str, env: &str) -> PathBuf {
    shared().join(format!("experts/zoo/{algo}/{env}-v3_1/{env}-v3.zip"))
}

/// Max |rust - sb3| over a fixture.
fn fixture_error(algo: &str, env: &str) -> Option<(f64, usize)> {
    let path = agent_path(algo, env);
    if !path.exists() {
        eprintln!("{} not found; skipping", path.display());
        return None;
    }
    let fx = read_npz(&manifest().join(format!("tests/fixtures/sb3/{algo}_{env}.npz"))).unwrap();
    let (obs, steps, actions) = (&fx["obs"], &fx["steps"], &fx["actions"]);
    let (n, d) = (obs.shape[0], obs.shape[1]);
    let a = actions.shape[1];
    let obs = obs.to_f64().unwrap();
    let steps = steps.to_f64().unwrap();
    let want = actions.to_f64().unwrap();
    let p = ZooPolicy::load(
        &path,
        &ZooOptions {
            env_obs_dim: Some(d),
            zero_pad: true,
            ..ZooOptions::default()
        },
    )
    .unwrap();
    assert_eq!((p.obs_dim(), p.act_dim()), (d, a));
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let step_idx: Vec<usize> = steps.iter().map(|&s| s as usize).collect();
    let got = p.act_batch(&obs, &step_idx, &mut rng);
    assert_eq!(got.len(), n * a);
    let err = got
        .iter()
        .zip(&want)
        .map(|(g, w)| (g - w).abs())
        .fold(0.0, f64::max);
    eprintln!("{algo} {env}: {n} observations, max |rust - sb3| = {err:.3e}");
    Some((err, n))
}

macro_rules! fixture_test {
    ($name:ident, $algo:literal, $env:literal) => {
        #[test]
        fn $name() {
            if let Some((err, n)) = fixture_error($algo, $env) {
                assert!(n >= 100);
                assert!(err < 1e-5, "{} {}: max error {err}", $algo, $env);
            }
        }
    };
}

fixture_test!(trpo_hopper_matches_sb3, "trpo", "Hopper");
fixture_test!(tqc_hopper_matches_sb3, "tqc", "Hopper");
fixture_test!(ars_hopper_matches_sb3, "ars", "Hopper");
fixture_test!(sac_halfcheetah_matches_sb3, "sac", "HalfCheetah");
fixture_test!(tqc_halfcheetah_matches_sb3, "tqc", "HalfCheetah");
fixture_test!(trpo_swimmer_matches_sb3, "trpo", "Swimmer");
fixture_test!(trpo_ant_padded_matches_sb3, "trpo", "Ant");
fixture_test!(ppo_ant_time_feature_matches_sb3, "ppo", "Ant");

#[test]
fn detects_algorithms_and_observation_processing() {
    let path = agent_path("ppo", "Ant");
    if !path.exists() {
        return;
    }
    let opts = ZooOptions {
        env_obs_dim: Some(27),
        zero_pad: true,
        ..ZooOptions::default()
    };
    let p = ZooPolicy::load(&path, &opts).unwrap();
    assert_eq!(p.algo(), Algo::Ppo);
    assert_eq!(p.agent_obs_dim(), 112);
    assert_eq!(p.time_feature(), Some(1000));
    assert!(p.normalizes());
    // Without padding, a 27-dim env cannot feed a 111-dim agent: a clear error.
    let e = ZooPolicy::load(
        &agent_path("trpo", "Ant"),
        &ZooOptions {
            env_obs_dim: Some(27),
            ..ZooOptions::default()
        },
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("111") && e.contains("27") && e.contains("padding"),
        "{e}"
    );
    let s = ZooPolicy::load(&agent_path("sac", "HalfCheetah"), &ZooOptions::default()).unwrap();
    assert_eq!(s.algo(), Algo::Sac);
    assert!(!s.normalizes());
    let a = ZooPolicy::load(&agent_path("ars", "Hopper"), &ZooOptions::default()).unwrap();
    assert_eq!(a.algo(), Algo::Ars);
    assert_eq!(
        ZooPolicy::load(&agent_path("trpo", "Swimmer"), &ZooOptions::default())
            .unwrap()
            .algo(),
        Algo::Trpo
    );
}

#[test]
fn reads_vecnormalize_statistics() {
    let p = shared().join("experts/zoo/trpo/Hopper-v3_1/Hopper-v3/vecnormalize.pkl");
    if !p.exists() {
        return;
    }
    let n = load_vecnormalize(&std::fs::read(&p).unwrap(), "vn")
        .unwrap()
        .unwrap();
    assert_eq!(n.mean.len(), 11);
    assert_eq!(n.var.len(), 11);
    assert_eq!((n.epsilon, n.clip), (1e-8, 10.0));
    assert!(n.var.iter().all(|v| *v > 0.0));
}

#[test]
fn linear_policy_from_npy() {
    let path = shared().join("experts/linear/InvertedPendulum-v5_W.npy");
    if !path.exists() {
        return;
    }
    let bounds = BoxBounds {
        low: vec![-3.0],
        high: vec![3.0],
    };
    let p = LinearPolicy::load(&path, bounds.clone(), Some(4)).unwrap();
    let w = cilo::io::read_npy(&path).unwrap().to_f64().unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let obs = [0.01, -0.02, 0.03, 0.04];
    let want: f64 = obs.iter().zip(&w).map(|(o, w)| o * w).sum::<f64>() + w[4];
    assert!((p.act(&obs, 0, &mut rng)[0] - want.clamp(-3.0, 3.0)).abs() < 1e-12);
    assert_eq!(p.act(&[100.0; 4], 0, &mut rng)[0].abs(), 3.0);
    let e = LinearPolicy::load(&path, bounds.clone(), Some(5)).unwrap_err();
    assert!(e.to_string().contains("rows"), "{e}");
    assert!(load_policy(path.to_str().unwrap(), 4, bounds, false).is_ok());
}

#[test]
fn random_policy_is_seeded_and_within_bounds() {
    let bounds = BoxBounds {
        low: vec![-1.0, 0.0],
        high: vec![1.0, 5.0],
    };
    let p = RandomPolicy::new(3, bounds);
    let mut a = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let mut b = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    for _ in 0..100 {
        let x = p.act(&[0.0; 3], 0, &mut a);
        assert_eq!(x, p.act(&[0.0; 3], 0, &mut b));
        assert!((-1.0..=1.0).contains(&x[0]) && (0.0..=5.0).contains(&x[1]));
    }
    assert!(load_policy("random", 3, p_bounds(), false).is_ok());
    let e = load_policy("model.pt", 3, p_bounds(), false)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("expected 'random'"), "{e}");
    let _ = Path::new("unused");
}

fn p_bounds() -> BoxBounds {
    BoxBounds {
        low: vec![-1.0],
        high: vec![1.0],
    }
}
