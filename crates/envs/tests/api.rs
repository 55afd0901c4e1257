//! The API around the tasks: making envs from specs, errors, spaces, resets, the vectorised env.

use envs::{make, replay, EnvError, VecEnv};

#[test]
fn registry_sizes_match_gymnasium() {
    let expected = [
        ("Hopper-v5", 11, 3),
        ("HalfCheetah-v5", 17, 6),
        ("Ant-v5", 105, 8),
        ("Swimmer-v5", 8, 2),
        ("InvertedPendulum-v5", 4, 1),
        ("Walker2d-v5", 17, 6),
    ];
    let reg = envs::registry().unwrap();
    assert_eq!(reg.len(), expected.len());
    for (info, (id, d, a)) in reg.iter().zip(expected) {
        assert_eq!(info.id, id);
        assert_eq!(info.observation_space.dim(), d, "{id}");
        assert_eq!(info.action_space.dim(), a, "{id}");
        assert_eq!(info.max_episode_steps, 1000);
    }
    let ant = make("Ant-v5:include_cfrc_ext_in_observation=false").unwrap();
    assert_eq!(ant.obs_dim(), 27);
    let ip = make("InvertedPendulum-v5").unwrap();
    assert_eq!(ip.action_space().low, vec![-3.0]);
    assert_eq!(ip.action_space().high, vec![3.0]);
}

#[test]
fn bad_specs_are_clear_errors() {
    let e = make("Hopper-v4").err().unwrap();
    assert!(matches!(e, EnvError::UnknownId { .. }));
    assert!(e.to_string().contains("Hopper-v5"), "{e}");
    let e = make("Hopper-v5:bogus=1").err().unwrap();
    assert!(e.to_string().contains("ctrl_cost_weight"), "{e}");
    let e = make("Ant-v5:include_cfrc_ext_in_observation=maybe")
        .err()
        .unwrap();
    assert!(matches!(e, EnvError::BadOption { .. }), "{e}");
    let e = make("Hopper-v5:healthy_z_range=1").err().unwrap();
    assert!(e.to_string().contains("low..high"), "{e}");
    let env = make("Hopper-v5:healthy_z_range=0.5..inf:max_episode_steps=7").unwrap();
    assert_eq!(env.max_episode_steps(), 7);
}

#[test]
fn bad_actions_are_errors_naming_the_env() {
    let mut env = make("Hopper-v5").unwrap();
    env.reset(Some(0));
    let e = env.step(&[0.0, 0.0]).err().unwrap();
    assert!(
        e.to_string().contains("Hopper-v5") && e.to_string().contains("3"),
        "{e}"
    );
    let e = env.step(&[0.0, f64::NAN, 0.0]).err().unwrap();
    assert!(
        matches!(e, EnvError::ActionNotFinite { index: 1, .. }),
        "{e}"
    );
    assert!(env.step(&[0.0, f64::INFINITY, 0.0]).is_err());
    // Out of range is fine: MuJoCo clamps, the control cost uses the raw action.
    let s = env.step(&[5.0, -5.0, 5.0]).unwrap();
    let ctrl = s.terms.get("reward_ctrl").unwrap();
    assert!((ctrl + 1e-3 * 75.0).abs() < 1e-12, "{ctrl}");
    assert!(env.set_state(&[0.0; 5], &[0.0; 6]).is_err());
}

#[test]
fn reset_is_seeded_and_noisy() {
    let mut a = make("HalfCheetah-v5").unwrap();
    let mut b = make("HalfCheetah-v5").unwrap();
    assert_eq!(a.reset(Some(3)), b.reset(Some(3)));
    assert_ne!(a.reset(Some(3)), a.reset(Some(4)));
    assert_ne!(a.reset(None), b.reset(Some(3)));
    // Noise scale 0.1 on qpos (uniform) around the model's qpos0 (zeros).
    a.reset(Some(5));
    assert!(a.qpos().iter().all(|x| x.abs() <= 0.1));
}

#[test]
fn truncates_at_the_time_limit_and_steps_on() {
    let mut env = make("Swimmer-v5").unwrap();
    env.reset(Some(0));
    let a = vec![0.0; env.action_dim()];
    for t in 1..=1002 {
        let s = env.step(&a).unwrap();
        assert_eq!(s.truncated, t >= 1000, "step {t}");
        assert!(!s.terminated);
    }
}

#[test]
fn vec_env_matches_single_envs_and_autoresets() {
    let n = 5;
    let mut venv = VecEnv::new("Hopper-v5", n, 2).unwrap();
    let obs0 = venv.reset(Some(10)).to_vec();
    let mut singles: Vec<_> = (0..n).map(|_| make("Hopper-v5").unwrap()).collect();
    let d = venv.obs_dim();
    for (i, e) in singles.iter_mut().enumerate() {
        assert_eq!(e.reset(Some(10 + i as u64)), obs0[i * d..(i + 1) * d]);
    }
    let a = vec![0.8; n * 3];
    let mut ended = 0;
    for _ in 0..200 {
        let s = venv.step(&a).unwrap().clone();
        for (i, e) in singles.iter_mut().enumerate() {
            let one = e.step(&a[i * 3..(i + 1) * 3]).unwrap();
            assert_eq!(one.reward, s.rewards[i]);
            assert_eq!(one.terms, s.terms[i]);
            assert_eq!(one.terminated, s.terminated[i]);
            if one.terminated || one.truncated {
                assert_eq!(one.obs, s.final_obs[i * d..(i + 1) * d]);
                let next = e.reset(None);
                assert_eq!(next, s.obs[i * d..(i + 1) * d]);
                ended += 1;
            } else {
                assert_eq!(one.obs, s.obs[i * d..(i + 1) * d]);
            }
        }
    }
    assert!(
        ended > n,
        "constant actions should make hoppers fall: {ended}"
    );
    assert!(venv.step(&a[1..]).is_err());
}

#[test]
fn replay_checks_shapes_and_starts_with_the_initial_observation() {
    let mut env = make("InvertedPendulum-v5").unwrap();
    let r = replay(env.as_mut(), &[0.0, 0.01], &[0.0, 0.0], &[0.0; 3]).unwrap();
    assert_eq!(r.obs.len(), 4 * 4);
    assert_eq!(&r.obs[..4], &[0.0, 0.01, 0.0, 0.0]);
    assert_eq!(r.rewards.len(), 3);
    assert!(replay(env.as_mut(), &[0.0], &[0.0, 0.0], &[0.0]).is_err());
    assert!(replay(env.as_mut(), &[0.0, f64::NAN], &[0.0, 0.0], &[0.0]).is_err());
}

#[test]
fn a_masked_step_moves_only_the_active_copies() {
    let n = 6;
    let mut masked = VecEnv::new("Hopper-v5", n, 2).unwrap();
    let mut full = VecEnv::new("Hopper-v5", n, 2).unwrap();
    masked.reset(Some(4));
    full.reset(Some(4));
    let d = masked.obs_dim();
    let mut a = vec![0.3; n * 3];
    // Copy 1 is inactive: its action row is not even checked.
    a[3] = f64::NAN;
    let mask = [true, false, true, true, false, true];
    let before = masked.obs().to_vec();
    for _ in 0..50 {
        let s = masked.step_masked(&a, Some(&mask)).unwrap().clone();
        let mut a_full = a.clone();
        a_full[3] = 0.3;
        let f = full.step(&a_full).unwrap().clone();
        for (i, &on) in mask.iter().enumerate() {
            let row = i * d..(i + 1) * d;
            if on {
                assert_eq!(s.obs[row.clone()], f.obs[row]);
                assert_eq!(s.rewards[i], f.rewards[i]);
            } else {
                assert_eq!(s.obs[row.clone()], before[row]);
                assert_eq!((s.rewards[i], s.terminated[i]), (0.0, false));
            }
        }
    }
    assert!(masked.step_masked(&a, Some(&mask[1..])).is_err());
    let mut bad = a.clone();
    bad[0] = f64::NAN;
    assert!(masked.step_masked(&bad, Some(&mask)).is_err());
}
