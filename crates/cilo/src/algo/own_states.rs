//! An option beyond the paper: recovery labels at the states pi itself reaches
//! (`recovery.own_states`).
//!
//! pi learns its actions at the expert's states, and a deterministic policy that is a little off
//! drifts to states the expert never visited, where nothing taught it. `recovery` walks a few
//! noisy steps off the expert's path to guess those states; this takes them from pi's own
//! rollouts instead. Each state `s` drawn from them is paired with the expert's next state after
//! the expert state nearest to `s` (in normalised coordinates), and M labels the pair: the action
//! that, by M, heads from where pi went back to where the expert went next. M is the only
//! teacher, as everywhere in CILO; no expert action is read.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::rollout::Episode;
use super::transitions::{Normaliser, Transitions};

/// How own states are paired with the expert's (`recovery.own_*`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pairing {
    /// Pairs to draw.
    pub count: usize,
    /// Draw only states at most this far from their nearest expert state (root mean square per
    /// normalised dimension); 0: no limit.
    pub max_distance: f64,
    /// How much of the offset from the nearest expert state `s_j` the target removes: the target
    /// is `s_{j+1} + (1 - pull) (s - s_j)` (1: the expert's next state itself; 0: the expert's
    /// step from `s_j`, taken from `s`).
    pub pull: f64,
}

/// `pairing.count` pairs drawn uniformly (with replacement) from the states of `episodes` that
/// have a successor in their episode and are within `pairing.max_distance` of the expert's: each
/// is the drawn state `s` with a target built from the `expert` transition `(s_j, s_{j+1})`
/// whose state is nearest to it (squared distance after `norm`; the first such transition on a
/// tie) as [`Pairing::pull`] says. The `actions` of the pairs are zeros: M labels them. Empty
/// when no state qualifies or the expert has no transition.
pub fn own_state_pairs(
    episodes: &[Episode],
    expert: &Transitions,
    norm: &Normaliser,
    pairing: Pairing,
    rng: &mut ChaCha8Rng,
) -> Transitions {
    let (d, a) = (expert.obs_dim, expert.act_dim);
    let mut out = Transitions::new(d, a);
    if expert.is_empty() {
        return out;
    }
    let experts = norm.apply(&expert.states);
    // Every state that has a successor in its episode, normalised, with its nearest expert
    // transition, if it is near enough.
    let candidates: Vec<(usize, usize)> = episodes
        .iter()
        .enumerate()
        .flat_map(|(e, ep)| (0..ep.len).map(move |t| (e, t)))
        .collect();
    let near: Vec<Option<usize>> = candidates
        .par_iter()
        .map(|&(e, t)| {
            let x = norm.apply_f64(&episodes[e].states[t * d..(t + 1) * d]);
            let (sq, j) = nearest_where(&x, &experts, d, |_| true);
            let dist = (f64::from(sq) / d as f64).sqrt();
            (pairing.max_distance <= 0.0 || dist <= pairing.max_distance).then_some(j)
        })
        .collect();
    let kept: Vec<((usize, usize), usize)> = candidates
        .into_iter()
        .zip(near)
        .filter_map(|(c, j)| j.map(|j| (c, j)))
        .collect();
    if kept.is_empty() {
        return out;
    }
    let zeros = vec![0.0; a];
    let keep = 1.0 - pairing.pull;
    for _ in 0..pairing.count {
        let ((e, t), j) = kept[rng.random_range(0..kept.len())];
        let s = &episodes[e].states[t * d..(t + 1) * d];
        let target: Vec<f64> = (0..d)
            .map(|k| {
                let next = f64::from(expert.next_states[j * d + k]);
                let off = s[k] - f64::from(expert.states[j * d + k]);
                next + keep * off
            })
            .collect();
        out.push(s, &zeros, &target);
    }
    out
}

/// The squared distance from `x` to the nearest row `i` of `rows` with `keep(i)`, and `i`
/// (infinity and 0 when none is kept).
fn nearest_where(x: &[f32], rows: &[f32], d: usize, keep: impl Fn(usize) -> bool) -> (f32, usize) {
    let mut best = (f32::INFINITY, 0);
    for (i, row) in rows.chunks_exact(d).enumerate() {
        let dist: f32 = row.iter().zip(x).map(|(r, v)| (r - v) * (r - v)).sum();
        if dist < best.0 && keep(i) {
            best = (dist, i);
        }
    }
    best
}

/// How far states are from the expert's: for each row of `queries` (`(m, d)`, normalised), the
/// distance to the nearest row of `rows` (`(n, d)`, normalised) as a root mean square per
/// dimension (so in units of the states' standard deviations), skipping the rows `i` of the
/// same group as the query (`groups[i] == query_groups[q]`; `None`: skip none). Used to tell
/// how far pi's rollouts drift from the expert's states against how far one expert episode is
/// from the others.
pub fn nearest_distances(
    queries: &[f32],
    rows: &[f32],
    d: usize,
    groups: Option<(&[usize], &[usize])>,
) -> Vec<f64> {
    queries
        .par_chunks_exact(d)
        .enumerate()
        .map(|(q, x)| {
            let (sq, _) = match groups {
                Some((query_groups, row_groups)) => {
                    nearest_where(x, rows, d, |i| row_groups[i] != query_groups[q])
                }
                None => nearest_where(x, rows, d, |_| true),
            };
            (f64::from(sq) / d as f64).sqrt()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn episode(states: Vec<f64>, len: usize) -> Episode {
        Episode {
            states,
            actions: vec![0.0; len],
            ret: 0.0,
            terms: Vec::new(),
            len,
            terminated: false,
            signature: Vec::new(),
        }
    }

    fn pairs_of(count: usize) -> Pairing {
        Pairing {
            count,
            max_distance: 0.0,
            pull: 1.0,
        }
    }

    #[test]
    fn each_own_state_heads_for_the_successor_of_its_nearest_expert_state() {
        // Expert along the line 0, 10, 20, 30 in one dimension (the second stays 0).
        let mut expert = Transitions::new(2, 1);
        for k in 0..3 {
            let x = 10.0 * k as f64;
            expert.push(&[x, 0.0], &[1.0], &[x + 10.0, 0.0]);
        }
        let norm = Normaliser::identity(2);
        // pi's states 1, 19, 29 and a last state without a successor (100).
        let eps = vec![episode(vec![1.0, 0.0, 19.0, 0.0, 29.0, 0.0, 100.0, 0.0], 3)];
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let pairs = own_state_pairs(&eps, &expert, &norm, pairs_of(200), &mut rng);
        assert_eq!(pairs.len(), 200);
        let mut seen = [false; 3];
        for i in 0..pairs.len() {
            let (s, next) = (pairs.states[2 * i], pairs.next_states[2 * i]);
            let want = match s as i64 {
                1 => 10.0,  // nearest expert state 0
                19 => 30.0, // nearest 20
                29 => 30.0, // nearest 20 (30 is no expert state: only a next state)
                other => panic!("state {other} has no successor and must not be drawn"),
            };
            assert_eq!(next, want, "state {s}");
            seen[[1, 19, 29].iter().position(|&v| v == s as i64).unwrap()] = true;
            assert_eq!(pairs.actions[i], 0.0);
        }
        assert!(
            seen.iter().all(|&b| b),
            "every state with a successor is drawn"
        );
        // The same stream draws the same pairs.
        let again = own_state_pairs(
            &eps,
            &expert,
            &norm,
            pairs_of(200),
            &mut ChaCha8Rng::seed_from_u64(7),
        );
        assert_eq!(again.states, pairs.states);
    }

    #[test]
    fn the_distance_is_taken_after_normalising() {
        // (0, 50) is nearer to (3, 5) than to (0, 0) in raw units, and nearer to (0, 0) once the
        // second dimension is divided by 1000.
        let mut expert = Transitions::new(2, 1);
        expert.push(&[0.0, 0.0], &[0.0], &[-1.0, -1.0]);
        expert.push(&[3.0, 5.0], &[0.0], &[7.0, 7.0]);
        let eps = vec![episode(vec![0.0, 50.0, 0.0, 0.0], 1)];
        let draw = |norm: &Normaliser| {
            own_state_pairs(
                &eps,
                &expert,
                norm,
                pairs_of(1),
                &mut ChaCha8Rng::seed_from_u64(0),
            )
            .next_states
        };
        assert_eq!(draw(&Normaliser::identity(2)), vec![7.0, 7.0]);
        let scaled = Normaliser {
            mean: vec![0.0, 0.0],
            std: vec![1.0, 1000.0],
        };
        assert_eq!(draw(&scaled), vec![-1.0, -1.0]);
        let none = own_state_pairs(
            &[],
            &expert,
            &scaled,
            pairs_of(5),
            &mut ChaCha8Rng::seed_from_u64(0),
        );
        assert!(none.is_empty());
    }

    #[test]
    fn distances_are_per_dimension_and_skip_the_query_s_own_group() {
        let rows = [0.0, 0.0, 3.0, 4.0];
        // (3, 0) is 3 from (0, 0) and 4 from (3, 4): per dimension sqrt(9 / 2).
        let q = [3.0, 0.0];
        let all = nearest_distances(&q, &rows, 2, None);
        assert!((all[0] - (4.5f64).sqrt()).abs() < 1e-9);
        // In the group of (0, 0), the nearest other row is (3, 4): sqrt(16 / 2).
        let other = nearest_distances(&q, &rows, 2, Some((&[0], &[0, 1])));
        assert!((other[0] - 8f64.sqrt()).abs() < 1e-9);
    }

    #[test]
    fn far_states_are_left_out_and_the_pull_keeps_part_of_the_offset() {
        let mut expert = Transitions::new(1, 1);
        expert.push(&[0.0], &[0.0], &[10.0]);
        // pi's states 1 (1 from the expert's 0) and 5 (5 from it), each with a successor.
        let eps = vec![episode(vec![1.0, 5.0, 9.0], 2)];
        let norm = Normaliser::identity(1);
        let draw = |max_distance: f64, pull: f64| {
            let pairing = Pairing {
                count: 50,
                max_distance,
                pull,
            };
            let p = own_state_pairs(
                &eps,
                &expert,
                &norm,
                pairing,
                &mut ChaCha8Rng::seed_from_u64(3),
            );
            let mut seen: Vec<(f32, f32)> = p
                .states
                .iter()
                .zip(&p.next_states)
                .map(|(&s, &n)| (s, n))
                .collect();
            seen.sort_by(|x, y| x.partial_cmp(y).unwrap());
            seen.dedup();
            seen
        };
        assert_eq!(draw(0.0, 1.0), vec![(1.0, 10.0), (5.0, 10.0)]);
        assert_eq!(draw(2.0, 1.0), vec![(1.0, 10.0)]);
        // Half the offset kept: 10 + 0.5 x 1 and 10 + 0.5 x 5.
        assert_eq!(draw(0.0, 0.5), vec![(1.0, 10.5), (5.0, 12.5)]);
        assert!(draw(0.5, 1.0).is_empty());
    }
}
