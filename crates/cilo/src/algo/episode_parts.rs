//! Where in the episode the return is earned: the time limit cut into parts, and the return
//! each part brings to pi's episodes that went wrong, to its others and to the expert's. A
//! failed episode that earns nothing from the start never got going; one that earns the
//! expert's return early and nothing later lost its way after.

use serde::Serialize;

use super::eval::FAILED_BELOW;
use crate::data::Dataset;

/// Where the parts begin, as shares of the time limit: its first tenth (the launch), the next
/// fifth, and the rest.
const PART_STARTS: [f64; 3] = [0.0, 0.1, 0.3];

/// The return earned in one part of the time limit, mean over episodes.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EpisodePart {
    /// The first step of the part.
    pub from: usize,
    /// The step after its last.
    pub to: usize,
    /// pi's episodes with P under [`FAILED_BELOW`] (None: there are none).
    pub failed: Option<f64>,
    /// pi's other episodes (None: there are none).
    pub others: Option<f64>,
    /// The expert's episodes (None: its file holds no rewards, or no episode).
    pub expert: Option<f64>,
}

/// The parts of a time limit of `limit` steps, as step ranges (fewer parts for short limits,
/// never an empty one).
pub fn part_ranges(limit: usize) -> Vec<(usize, usize)> {
    let mut starts: Vec<usize> = PART_STARTS
        .iter()
        .map(|f| (f * limit as f64).round() as usize)
        .collect();
    starts.dedup();
    starts.retain(|&s| s < limit);
    let ends = starts.iter().skip(1).copied().chain([limit]);
    starts.iter().copied().zip(ends).collect()
}

/// The return each part of a `limit`-step time limit brings to pi's episodes (`rewards`, per
/// step, with each episode's P in `p`), split into those under [`FAILED_BELOW`] and the others,
/// and to the expert's episodes. An episode that ended before a part earns nothing there.
pub fn episode_parts(
    rewards: &[&[f64]],
    p: &[f64],
    expert: &Dataset,
    limit: usize,
) -> Vec<EpisodePart> {
    let earned = |r: &[f64], (from, to): (usize, usize)| -> f64 {
        r.get(from.min(r.len())..to.min(r.len()))
            .map_or(0.0, |s| s.iter().sum())
    };
    let mean = |v: Vec<f64>| (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
    let expert_rewards: Option<Vec<&[f64]>> = expert
        .rewards
        .as_ref()
        .map(|r| expert.episodes().map(|e| &r[e]).collect());
    part_ranges(limit)
        .into_iter()
        .map(|part| {
            let (mut failed, mut others) = (Vec::new(), Vec::new());
            for (r, &pi) in rewards.iter().zip(p) {
                if pi < FAILED_BELOW {
                    failed.push(earned(r, part));
                } else {
                    others.push(earned(r, part));
                }
            }
            EpisodePart {
                from: part.0,
                to: part.1,
                failed: mean(failed),
                others: mean(others),
                expert: expert_rewards
                    .as_ref()
                    .and_then(|eps| mean(eps.iter().map(|r| earned(r, part)).collect())),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_time_limit_is_cut_at_a_tenth_and_three_tenths() {
        assert_eq!(part_ranges(1000), vec![(0, 100), (100, 300), (300, 1000)]);
        assert_eq!(part_ranges(5), vec![(0, 1), (1, 2), (2, 5)]);
        assert_eq!(part_ranges(2), vec![(0, 1), (1, 2)]);
        assert_eq!(part_ranges(1), vec![(0, 1)]);
    }

    #[test]
    fn each_part_holds_the_return_earned_in_its_steps() {
        let mut expert = Dataset::empty(1, 1);
        expert.rewards = None;
        // A stalled episode (P 0.1), one that ran then fell at step 4 (P 0.4, counted as failed),
        // and one that ran the whole limit (P 1.0), over a limit of 10: parts 0, 1-2, 3-9.
        let stalled = [0.0; 10];
        let fell = [1.0; 4];
        let ran = [1.0; 10];
        let parts = episode_parts(&[&stalled, &fell, &ran], &[0.1, 0.4, 1.0], &expert, 10);
        let got: Vec<_> = parts
            .iter()
            .map(|q| (q.from, q.to, q.failed, q.others, q.expert))
            .collect();
        assert_eq!(
            got,
            vec![
                (0, 1, Some(0.5), Some(1.0), None),
                (1, 3, Some(1.0), Some(2.0), None),
                (3, 10, Some(0.5), Some(7.0), None),
            ]
        );
        // No failed episode: that side is empty.
        let parts = episode_parts(&[&ran], &[1.0], &expert, 10);
        assert!(parts.iter().all(|q| q.failed.is_none()));
    }

    #[test]
    fn the_expert_side_is_the_mean_over_its_episodes() {
        // Two expert episodes of 10 steps, rewarded 2 and 4 a step.
        let mut b = crate::data::DatasetBuilder::new(1, 1);
        for reward in [2.0, 4.0] {
            for t in 0..10 {
                b.push(t == 0, &[0.0], &[0.0], reward, &[0.0], false);
            }
            b.end_episode();
        }
        let expert = b.finish();
        let parts = episode_parts(&[], &[], &expert, 10);
        let got: Vec<_> = parts.iter().map(|q| (q.expert, q.others)).collect();
        assert_eq!(
            got,
            vec![(Some(3.0), None), (Some(6.0), None), (Some(21.0), None)]
        );
    }
}
