//! `tracking`: labels at the states pi's own rollouts reach, from plans searched through the
//! simulator along the expert's path.

use cilo::algo::rng_for;
use cilo::algo::rollout::Episode;
use cilo::algo::tracking::tracking_labels;
use cilo::algo::trainer::dataset_transitions;
use cilo::algo::transitions::{Normaliser, Transitions};
use cilo::config::TrackingConfig;
use cilo::demo::{demo_expert, DEMO_ENV};

/// One episode through `rows` of `pairs`' states, each moved by `offset` in every dimension.
fn episode_through(pairs: &Transitions, rows: usize, offset: f64) -> Episode {
    let d = pairs.obs_dim;
    Episode {
        states: pairs.states[..(rows + 1) * d]
            .iter()
            .map(|&x| f64::from(x) + offset)
            .collect(),
        actions: vec![0.0; rows * pairs.act_dim],
        ret: 0.0,
        terms: Vec::new(),
        len: rows,
        terminated: false,
        signature: Vec::new(),
    }
}

fn config(transitions: usize, iterations: usize) -> TrackingConfig {
    TrackingConfig {
        transitions,
        horizon: 3,
        iterations,
        effort: 0.0,
        max_distance: 0.0,
    }
}

/// Labels off by up to 0.5 (in a box of +-3), as a poor M's would be: deterministic.
fn off_by_up_to_half(actions: &[f32]) -> Vec<f32> {
    actions
        .iter()
        .enumerate()
        .map(|(i, &x)| x + 0.5 * ((i * 7919 % 13) as f32 / 6.0 - 1.0))
        .collect()
}

#[test]
fn plans_from_the_expert_s_own_states_find_its_actions_in_any_thread_count() {
    let expert = demo_expert(0).unwrap();
    let pairs = dataset_transitions(&expert, 0..600);
    let (d, a) = (pairs.obs_dim, pairs.act_dim);
    let norm = Normaliser::identity(d);
    // pi "visited" the expert's own states, so each drawn state's nearest expert state is
    // itself; the labels are off, as a poor M's.
    let own = [episode_through(&pairs, 590, 0.0)];
    let noisy = off_by_up_to_half(&pairs.actions);
    let track = |iterations: usize, threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            tracking_labels(
                DEMO_ENV,
                &own,
                &pairs,
                &noisy,
                &norm,
                &config(300, iterations),
                &mut rng_for(3, 0, 8),
            )
        })
        .unwrap()
    };
    // The expert's action at each returned state (which the search never reads).
    let expert_action = |s: &[f32]| -> &[f32] {
        let i = (0..pairs.len())
            .find(|&i| &pairs.states[i * d..(i + 1) * d] == s)
            .expect("every label is at a drawn state");
        &pairs.actions[i * a..(i + 1) * a]
    };
    let error = |t: &cilo::algo::tracking::TrackingLabels| {
        let n = t.states.len() / d;
        (0..n)
            .map(|k| {
                let want = expert_action(&t.states[k * d..(k + 1) * d]);
                want.iter()
                    .zip(&t.labels[k * a..(k + 1) * a])
                    .map(|(x, y)| f64::from((x - y).abs()))
                    .sum::<f64>()
            })
            .sum::<f64>()
            / (n * a) as f64
    };
    // No search: the first label of each plan is M's label where pi is.
    let start = track(0, 1);
    assert_eq!(start.states.len(), 300 * d);
    assert_eq!(start.labels.len(), 300 * a);
    assert_eq!(start.steps, 300 * 3, "one rollout of the plan per state");
    let before = error(&start);
    assert!(before > 0.2, "{before}");
    // Two Gauss-Newton steps over the three-step plan bring it onto the expert's actions.
    let searched = track(2, 1);
    let after = error(&searched);
    assert!(after < 0.05 * before, "label error {before} -> {after}");
    let per_plan = 3 * (3 * a as u64 + 1);
    assert!(searched.steps >= 300 * (3 + per_plan), "{}", searched.steps);
    assert!(
        searched.steps <= 300 * (3 + 2 * (per_plan + 9)),
        "{}",
        searched.steps
    );
    // Every plan starts from a state it sets: two threads give the same bits.
    assert_eq!(track(2, 2), searched);
}

#[test]
fn far_states_get_no_label_and_bad_input_is_refused() {
    let expert = demo_expert(0).unwrap();
    let pairs = dataset_transitions(&expert, 0..200);
    let d = pairs.obs_dim;
    let norm = Normaliser::identity(d);
    let run = |own: &[Episode], cfg: &TrackingConfig, labels: &[f32]| {
        tracking_labels(
            DEMO_ENV,
            own,
            &pairs,
            labels,
            &norm,
            cfg,
            &mut rng_for(1, 0, 8),
        )
    };
    let near = [episode_through(&pairs, 150, 0.0)];
    let off = [episode_through(&pairs, 150, 0.5)];
    let mut cfg = config(50, 1);
    cfg.max_distance = 0.1;
    assert_eq!(
        run(&near, &cfg, &pairs.actions).unwrap().states.len(),
        50 * d
    );
    // 0.5 off in every dimension is 0.5 from every expert state at least as near as its source.
    let far = run(&off, &cfg, &pairs.actions).unwrap();
    assert!(far.states.is_empty() && far.labels.is_empty() && far.steps == 0);
    cfg.max_distance = 0.0;
    let any = run(&off, &cfg, &pairs.actions).unwrap();
    assert_eq!(any.labels.len(), 50 * pairs.act_dim);
    assert!(any.labels.iter().all(|x| (-3.0..=3.0).contains(x)));
    // No rollout states, or none asked for: nothing.
    assert_eq!(run(&[], &cfg, &pairs.actions).unwrap().labels.len(), 0);
    // Labels that do not match the expert's transitions, and an observation that is not the
    // state, are refused, naming the option.
    let e = run(&near, &cfg, &pairs.actions[1..]).err().unwrap();
    assert!(e.to_string().contains("tracking"), "{e}");
    let e = tracking_labels(
        "Ant-v5",
        &near,
        &pairs,
        &pairs.actions,
        &norm,
        &cfg,
        &mut rng_for(1, 0, 8),
    )
    .err()
    .unwrap();
    assert!(e.to_string().contains("tracking"), "{e}");
}
