//! How sure a row of the table is: bootstrap intervals over seeds and episodes.
//!
//! A row's P is the mean over seeds of each seed's mean over its evaluation episodes. Two
//! things move it: which seeds were trained, and which episodes each checkpoint happened to
//! play. Both are resampled here, as a two-level bootstrap: draw the seeds with replacement,
//! then, within each drawn seed, its episodes with replacement, and take the mean of the seed
//! means. The 2.5% and 97.5% quantiles of that statistic over many draws are the 95% interval
//! (the percentile bootstrap). For a difference between two methods of one task the two rows
//! are resampled independently and the statistic is the difference of their means.
//!
//! With three seeds the seed level has only ten distinct draws, so an interval is a rough
//! measure, not a test; it still tells a gap the seeds' spread covers from one it does not. The
//! draws come from a fixed-seed generator, so the same runs give the same interval.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Resamples per interval.
pub const RESAMPLES: usize = 10_000;

/// The generator's seed: the same runs give the same intervals.
const DRAW_SEED: u64 = 0x5eed_ca11;

/// A 95% percentile-bootstrap interval.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Interval {
    /// The 2.5% quantile.
    pub lo: f64,
    /// The 97.5% quantile.
    pub hi: f64,
}

/// What an interval of a difference says: it lies above zero, below it, or holds it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// The whole interval is above zero.
    Ahead,
    /// The whole interval is below zero.
    Behind,
    /// The interval holds zero: the runs do not separate the two.
    NotSeparated,
}

impl Verdict {
    /// The verdict of an interval of `a - b`, read as where `a` stands against `b`.
    pub fn of(interval: Interval) -> Verdict {
        if interval.lo > 0.0 {
            Verdict::Ahead
        } else if interval.hi < 0.0 {
            Verdict::Behind
        } else {
            Verdict::NotSeparated
        }
    }

    /// A word for the table.
    pub fn word(self) -> &'static str {
        match self {
            Verdict::Ahead => "ahead",
            Verdict::Behind => "behind",
            Verdict::NotSeparated => "not separated",
        }
    }
}

/// One two-level draw of a row: seeds with replacement, then each drawn seed's episodes.
fn draw(seeds: &[&Vec<f64>], rng: &mut ChaCha8Rng) -> f64 {
    let mut total = 0.0;
    for _ in 0..seeds.len() {
        let s = seeds[rng.random_range(0..seeds.len())];
        let mut sum = 0.0;
        for _ in 0..s.len() {
            sum += s[rng.random_range(0..s.len())];
        }
        total += sum / s.len() as f64;
    }
    total / seeds.len() as f64
}

/// The 2.5% and 97.5% quantiles of `values` (sorted in place).
fn percentile_interval(values: &mut [f64]) -> Interval {
    values.sort_by(f64::total_cmp);
    let at = |q: f64| {
        let i = (q * (values.len() - 1) as f64).round() as usize;
        values[i.min(values.len() - 1)]
    };
    Interval {
        lo: at(0.025),
        hi: at(0.975),
    }
}

/// The non-empty seeds of a row; `None` when there is none.
fn nonempty(seeds: &[Vec<f64>]) -> Option<Vec<&Vec<f64>>> {
    let s: Vec<&Vec<f64>> = seeds.iter().filter(|s| !s.is_empty()).collect();
    (!s.is_empty()).then_some(s)
}

/// The 95% interval of a row's mean of seed means (`seeds[i]`: seed i's episode scores);
/// `None` when no seed has an episode.
pub fn interval(seeds: &[Vec<f64>]) -> Option<Interval> {
    let s = nonempty(seeds)?;
    let mut rng = ChaCha8Rng::seed_from_u64(DRAW_SEED);
    let mut values: Vec<f64> = (0..RESAMPLES).map(|_| draw(&s, &mut rng)).collect();
    Some(percentile_interval(&mut values))
}

/// The 95% interval of the difference `mean(a) - mean(b)` of two rows resampled independently;
/// `None` when either has no episode.
pub fn difference_interval(a: &[Vec<f64>], b: &[Vec<f64>]) -> Option<Interval> {
    let (a, b) = (nonempty(a)?, nonempty(b)?);
    let mut rng = ChaCha8Rng::seed_from_u64(DRAW_SEED);
    let mut values: Vec<f64> = (0..RESAMPLES)
        .map(|_| draw(&a, &mut rng) - draw(&b, &mut rng))
        .collect();
    Some(percentile_interval(&mut values))
}

/// The 95% interval of the paired difference of two rows scored on the same start states:
/// `pairs[i]` is seed i's episode scores under the two rows, episode k of both from the same
/// start state. The seeds are drawn with replacement, then, within each, episode indices, each
/// drawn index taking both rows' episode, so that how hard a start state is cancels out. `None`
/// when there is no pair, or a pair's two lists differ in length or are empty.
pub fn paired_difference_interval(pairs: &[(&[f64], &[f64])]) -> Option<Interval> {
    if pairs.is_empty()
        || pairs
            .iter()
            .any(|(a, b)| a.len() != b.len() || a.is_empty())
    {
        return None;
    }
    let diffs: Vec<Vec<f64>> = pairs
        .iter()
        .map(|(a, b)| a.iter().zip(b.iter()).map(|(x, y)| x - y).collect())
        .collect();
    let seeds: Vec<&Vec<f64>> = diffs.iter().collect();
    let mut rng = ChaCha8Rng::seed_from_u64(DRAW_SEED);
    let mut values: Vec<f64> = (0..RESAMPLES).map(|_| draw(&seeds, &mut rng)).collect();
    Some(percentile_interval(&mut values))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `n` episode scores around `centre`, spread evenly over `centre +- half`.
    fn episodes(centre: f64, half: f64, n: usize) -> Vec<f64> {
        (0..n)
            .map(|i| centre - half + 2.0 * half * i as f64 / (n - 1) as f64)
            .collect()
    }

    #[test]
    fn an_interval_holds_its_row_and_narrows_with_more_episodes_and_seeds() {
        let few = vec![episodes(0.9, 0.2, 10), episodes(0.8, 0.2, 10)];
        let many: Vec<Vec<f64>> = (0..8)
            .map(|i| episodes(0.85 + 0.01 * (i % 2) as f64, 0.2, 200))
            .collect();
        let a = interval(&few).unwrap();
        let b = interval(&many).unwrap();
        let m = (0.9 + 0.8) / 2.0;
        assert!(a.lo < m && m < a.hi, "{a:?} {m}");
        assert!(b.hi - b.lo < (a.hi - a.lo) / 2.0, "{a:?} {b:?}");
        // Identical draws every time.
        assert_eq!(interval(&few), Some(a));
        // A row whose every episode scores the same has no spread.
        let flat = interval(&[vec![1.0; 5], vec![1.0; 5]]).unwrap();
        assert_eq!((flat.lo, flat.hi), (1.0, 1.0));
        assert_eq!(interval(&[vec![]]), None);
    }

    #[test]
    fn a_gap_wider_than_both_spreads_is_ahead_and_one_inside_them_is_not_separated() {
        let low: Vec<Vec<f64>> = (0..3).map(|_| episodes(0.80, 0.05, 50)).collect();
        let high: Vec<Vec<f64>> = (0..3).map(|_| episodes(0.90, 0.05, 50)).collect();
        let near: Vec<Vec<f64>> = vec![
            episodes(0.78, 0.3, 50),
            episodes(0.95, 0.3, 50),
            episodes(0.85, 0.3, 50),
        ];
        let d = difference_interval(&high, &low).unwrap();
        assert!(d.lo > 0.08 && d.hi < 0.12, "{d:?}");
        assert_eq!(Verdict::of(d), Verdict::Ahead);
        let back = difference_interval(&low, &high).unwrap();
        assert_eq!(Verdict::of(back), Verdict::Behind);
        let n = difference_interval(&near, &low).unwrap();
        assert_eq!(Verdict::of(n), Verdict::NotSeparated, "{n:?}");
        assert_eq!(difference_interval(&low, &[]), None);
    }

    #[test]
    fn a_small_gap_on_the_same_start_states_is_told_apart_when_paired() {
        // Start states of very different difficulty, and one row 0.01 above the other on each.
        let hard: Vec<Vec<f64>> = (0..3).map(|_| episodes(0.8, 0.3, 50)).collect();
        let better: Vec<Vec<f64>> = hard
            .iter()
            .map(|s| s.iter().map(|p| p + 0.01).collect())
            .collect();
        let unpaired = difference_interval(&better, &hard).unwrap();
        assert_eq!(Verdict::of(unpaired), Verdict::NotSeparated, "{unpaired:?}");
        let pairs: Vec<(&[f64], &[f64])> = better
            .iter()
            .zip(&hard)
            .map(|(a, b)| (&a[..], &b[..]))
            .collect();
        let paired = paired_difference_interval(&pairs).unwrap();
        assert!(
            (paired.lo - 0.01).abs() < 1e-12 && (paired.hi - 0.01).abs() < 1e-12,
            "{paired:?}"
        );
        assert_eq!(Verdict::of(paired), Verdict::Ahead);
        assert_eq!(
            paired_difference_interval(&[(&[0.1][..], &[0.1, 0.2][..])]),
            None
        );
        assert_eq!(paired_difference_interval(&[]), None);
    }
}
