//! `random_pool.from_expert_states`: random bursts that start from the expert's own states;
//! `expert_replay`: M's labels replayed from them; `recovery`: M's noisy labels walked off the
//! expert's path; `refine`: labels refined through the simulator.

use cilo::algo::expert_starts::{
    explore_from_expert_states, recovery_pairs, refine_labels, replay_labels,
};
use cilo::algo::rng_for;
use cilo::algo::trainer::dataset_transitions;
use cilo::config::RecoveryConfig;
use cilo::demo::{demo_expert, DEMO_ENV};

#[test]
fn bursts_start_at_expert_states_and_follow_the_dynamics() {
    let expert = demo_expert(0).unwrap();
    let mut rng = rng_for(1, 0, 7);
    let t = explore_from_expert_states(DEMO_ENV, &expert, 500, 5, 1.0, &mut rng).unwrap();
    assert_eq!(t.len(), 500);
    let d = t.obs_dim;
    let expert_rows: Vec<Vec<f32>> = (0..expert.len())
        .map(|i| expert.state(i).iter().map(|&x| x as f32).collect())
        .collect();
    // Every transition either starts a burst at an expert state or continues the previous one.
    let mut starts = 0;
    for i in 0..t.len() {
        let s = &t.states[i * d..(i + 1) * d];
        let continues = i > 0 && s == &t.next_states[(i - 1) * d..i * d];
        if !continues {
            assert!(
                expert_rows.iter().any(|e| e.as_slice() == s),
                "transition {i} starts nowhere near the expert"
            );
            starts += 1;
        }
    }
    assert!(starts >= 100, "bursts of at most 5 steps: {starts} starts");
    let lo = -3.0f32;
    assert!(t.actions.iter().all(|a| (lo..=3.0).contains(a)));
    // The same seed gives the same data.
    let again =
        explore_from_expert_states(DEMO_ENV, &expert, 500, 5, 1.0, &mut rng_for(1, 0, 7)).unwrap();
    assert_eq!(t, again);
}

#[test]
fn a_stretched_action_box_puts_the_expected_share_at_the_bounds() {
    let expert = demo_expert(0).unwrap();
    let share_at_bounds = |scale: f64| {
        let t =
            explore_from_expert_states(DEMO_ENV, &expert, 4000, 5, scale, &mut rng_for(2, 0, 7))
                .unwrap();
        assert!(t.actions.iter().all(|a| (-3.0..=3.0).contains(a)));
        t.actions.iter().filter(|a| a.abs() == 3.0).count() as f64 / t.actions.len() as f64
    };
    // Uniform in the box: (almost) never exactly at a bound. Stretched by 1.5: (1.5 - 1) / 1.5
    // = 1/3 at one bound or the other (binomial, 4000 draws: std 0.0075).
    assert!(share_at_bounds(1.0) < 0.001);
    let s = share_at_bounds(1.5);
    assert!((s - 1.0 / 3.0).abs() < 0.03, "share at the bounds: {s}");
}

#[test]
fn an_observation_that_is_not_the_state_is_refused() {
    let expert = demo_expert(0).unwrap();
    let e = explore_from_expert_states("Ant-v5", &expert, 10, 5, 1.0, &mut rng_for(0, 0, 0))
        .err()
        .unwrap();
    assert!(e.to_string().contains("from_expert_states"), "{e}");
}

#[test]
fn replaying_the_expert_s_own_actions_lands_on_its_next_states() {
    let expert = demo_expert(0).unwrap();
    let pairs = dataset_transitions(&expert, 0..expert.len());
    let (d, a) = (pairs.obs_dim, pairs.act_dim);
    let replay = |noise: f64| {
        replay_labels(
            DEMO_ENV,
            &pairs,
            &pairs.actions,
            300,
            noise,
            &mut rng_for(3, 0, 5),
        )
        .unwrap()
    };
    // The true actions as labels, without noise: each replay is the expert's own transition
    // (up to the f32 rounding of the stored states).
    let t = replay(0.0);
    assert_eq!(t.len(), 300);
    for k in 0..t.len() {
        let s = &t.states[k * d..(k + 1) * d];
        let i = (0..pairs.len())
            .find(|&i| &pairs.states[i * d..(i + 1) * d] == s)
            .expect("every replay starts at an expert state");
        assert_eq!(
            &t.actions[k * a..(k + 1) * a],
            &pairs.actions[i * a..(i + 1) * a]
        );
        for (x, y) in t.next_states[k * d..(k + 1) * d]
            .iter()
            .zip(&pairs.next_states[i * d..(i + 1) * d])
        {
            assert!(
                (x - y).abs() < 1e-4,
                "replay {k}: next state {x} against the expert's {y}"
            );
        }
    }
    // With noise the actions move off the labels but stay in the box; the same seed repeats.
    let noisy = replay(0.5);
    assert_ne!(noisy.actions, t.actions);
    assert!(noisy.actions.iter().all(|x| (-3.0..=3.0).contains(x)));
    assert_eq!(noisy, replay(0.5));
    // Ant's observation with contact forces is not its state: refused, naming the option.
    let e = replay_labels(
        "Ant-v5",
        &pairs,
        &pairs.actions,
        1,
        0.0,
        &mut rng_for(0, 0, 0),
    )
    .err()
    .unwrap();
    assert!(e.to_string().contains("expert_replay"), "{e}");
}

#[test]
fn recovery_walks_follow_the_labels_and_head_for_the_expert_s_later_state() {
    let expert = demo_expert(0).unwrap();
    let pairs = dataset_transitions(&expert, 0..expert.len());
    let d = pairs.obs_dim;
    let walk = |noise: f64| {
        recovery_pairs(
            DEMO_ENV,
            &pairs,
            &pairs.actions,
            &recovery(300, 3, noise),
            &mut rng_for(4, 0, 7),
        )
        .unwrap()
    };
    // The expert's own actions as labels, without noise: three steps from s_t land on s_{t+3}
    // (up to the f32 rounding of the stored start), and each pair heads for s_{t+4}.
    let (t, steps) = walk(0.0);
    assert_eq!(t.len(), 300);
    assert_eq!(steps, 900);
    for k in 0..t.len() {
        let target = &t.next_states[k * d..(k + 1) * d];
        let i = (0..pairs.len())
            .find(|&i| &pairs.next_states[i * d..(i + 1) * d] == target)
            .expect("every pair heads for an expert state");
        assert!(
            i >= 3,
            "pair {k} heads for s_{} of a walk of 3 steps",
            i + 1
        );
        for (x, y) in t.states[k * d..(k + 1) * d]
            .iter()
            .zip(&pairs.states[i * d..(i + 1) * d])
        {
            assert!(
                (x - y).abs() < 1e-3,
                "pair {k}: state {x} against the expert's {y}"
            );
        }
    }
    // With noise the walk leaves the path; the same seed repeats; Ant with contact forces is
    // refused, naming the option.
    let (noisy, _) = walk(0.5);
    assert_ne!(noisy.states, t.states);
    assert_eq!(noisy, walk(0.5).0);
    let e = recovery_pairs(
        "Ant-v5",
        &pairs,
        &pairs.actions,
        &recovery(1, 3, 0.0),
        &mut rng_for(0, 0, 0),
    )
    .err()
    .unwrap();
    assert!(e.to_string().contains("recovery"), "{e}");
}

/// The recovery settings with `transitions` walks of `horizon` steps and `noise`.
fn recovery(transitions: usize, horizon: usize, noise: f64) -> RecoveryConfig {
    RecoveryConfig {
        transitions,
        horizon,
        noise,
        ..RecoveryConfig::default()
    }
}

#[test]
fn a_launch_share_starts_that_share_of_the_walks_in_the_episodes_first_steps() {
    let expert = demo_expert(0).unwrap();
    let pairs = dataset_transitions(&expert, 0..expert.len());
    let d = pairs.obs_dim;
    // The step within its episode of each expert transition.
    let mut since = vec![0usize; pairs.len()];
    for i in 1..pairs.len() {
        if pairs.continues(i - 1) {
            since[i] = since[i - 1] + 1;
        }
    }
    let launch_steps = 20;
    assert!(
        since.iter().filter(|&&t| t < launch_steps).count() * 10 < pairs.len(),
        "the demo expert's launches are a small part of its states"
    );
    let walk = |share: f64, seed: u64| {
        let cfg = RecoveryConfig {
            launch_steps,
            launch_share: share,
            ..recovery(400, 1, 0.1)
        };
        recovery_pairs(
            DEMO_ENV,
            &pairs,
            &pairs.actions,
            &cfg,
            &mut rng_for(seed, 0, 7),
        )
        .unwrap()
        .0
    };
    // Where each walk started: its target is s_{t+2}, the next state of transition t + 1.
    let started_in_launch = |next_states: &[f32]| -> usize {
        next_states
            .chunks_exact(d)
            .filter(|&target| {
                let i = (0..pairs.len())
                    .find(|&i| &pairs.next_states[i * d..(i + 1) * d] == target)
                    .expect("every walk heads for an expert state");
                since[i - 1] < launch_steps
            })
            .count()
    };
    let all = walk(1.0, 3);
    assert_eq!(started_in_launch(&all.next_states), all.len());
    let half = walk(0.5, 3);
    let n = started_in_launch(&half.next_states);
    assert!(
        (150..=250).contains(&n),
        "{n} of 400 walks in the launch at share 0.5"
    );
    // Share 0 draws as the option's absence does: the same walks, whatever launch_steps says.
    let off = walk(0.0, 3);
    let absent = recovery_pairs(
        DEMO_ENV,
        &pairs,
        &pairs.actions,
        &recovery(400, 1, 0.1),
        &mut rng_for(3, 0, 7),
    )
    .unwrap()
    .0;
    assert_eq!(off, absent);
    assert!(started_in_launch(&off.next_states) < 100);
}

#[test]
fn refined_labels_lead_where_the_expert_went_in_any_thread_count() {
    let expert = demo_expert(0).unwrap();
    let pairs = dataset_transitions(&expert, 0..600);
    let a = pairs.act_dim;
    // Labels off by up to 0.5 (in a box of +-3), as a poor M's would be.
    let noisy = off_by_up_to_half(&pairs.actions);
    let scale = vec![1.0f32; pairs.obs_dim];
    let refine = |iterations: usize, threads: usize| {
        let mut labels = noisy.clone();
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let steps = pool
            .install(|| refine_labels(DEMO_ENV, &pairs, &mut labels, iterations, 0.0, &scale))
            .unwrap();
        (labels, steps)
    };
    let error = |labels: &[f32]| {
        labels
            .iter()
            .zip(&pairs.actions)
            .map(|(x, y)| f64::from((x - y).abs()))
            .sum::<f64>()
            / labels.len() as f64
    };
    // Off: nothing changes and the simulator is not touched.
    assert_eq!(refine(0, 1), (noisy.clone(), 0));
    // On: the labels end near the expert's own actions (which they never read), each having
    // cost one step to start, then per Gauss-Newton step one per action dimension and one to
    // three to check it.
    let (refined, steps) = refine(3, 1);
    let (before, after) = (error(&noisy), error(&refined));
    assert!(before > 0.2, "{before}");
    assert!(after < 0.01 * before, "label error {before} -> {after}");
    let n = pairs.len() as u64;
    assert!(steps >= n * (2 + a as u64), "{steps}");
    assert!(steps <= n * (1 + 3 * (a as u64 + 3)), "{steps}");
    // Every pair starts from a reset simulator: two threads give the same bits.
    assert_eq!(refine(3, 2), (refined, steps));
    // Ant with contact forces in its observation is refused, naming the option.
    let e = refine_labels("Ant-v5", &pairs, &mut noisy.clone(), 1, 0.0, &scale)
        .err()
        .unwrap();
    assert!(e.to_string().contains("refine"), "{e}");
}

#[test]
fn an_effort_term_keeps_the_smaller_of_the_actions_that_lead_as_close() {
    let expert = demo_expert(0).unwrap();
    let pairs = dataset_transitions(&expert, 0..400);
    let noisy = off_by_up_to_half(&pairs.actions);
    let scale = vec![1.0f32; pairs.obs_dim];
    let refine = |effort: f64| {
        let mut labels = noisy.clone();
        refine_labels(DEMO_ENV, &pairs, &mut labels, 3, effort, &scale).unwrap();
        labels
    };
    let norm = |l: &[f32]| l.iter().map(|&x| f64::from(x * x)).sum::<f64>();
    let error = |l: &[f32]| {
        l.iter()
            .zip(&pairs.actions)
            .map(|(x, y)| f64::from((x - y).abs()))
            .sum::<f64>()
            / l.len() as f64
    };
    let (plain, small, large) = (refine(0.0), refine(1e-3), refine(1.0));
    // The weight trades closeness for size, in order.
    assert!(
        norm(&small) < norm(&plain),
        "{} {}",
        norm(&small),
        norm(&plain)
    );
    assert!(
        norm(&large) < norm(&small),
        "{} {}",
        norm(&large),
        norm(&small)
    );
    assert!(error(&plain) <= error(&small) && error(&small) < error(&large));
    // A small weight still brings the labels most of the way back.
    assert!(
        error(&small) < 0.2 * error(&noisy),
        "{} -> {}",
        error(&noisy),
        error(&small)
    );
    // 0 is the search without the term, bit for bit.
    let mut again = noisy.clone();
    refine_labels(DEMO_ENV, &pairs, &mut again, 3, 0.0, &scale).unwrap();
    assert_eq!(again, plain);
}

/// Labels off by up to 0.5 (in a box of +-3), as a poor M's would be: deterministic.
fn off_by_up_to_half(actions: &[f32]) -> Vec<f32> {
    actions
        .iter()
        .enumerate()
        .map(|(i, &x)| x + 0.5 * ((i * 7919 % 13) as f32 / 6.0 - 1.0))
        .collect()
}
