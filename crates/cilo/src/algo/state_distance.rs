//! How far states are from the expert's: `cilo eval`'s measure of how far pi's rollouts drift
//! from the states it was taught at, next to how far the expert's own episodes are apart.

use rayon::prelude::*;

/// The squared distance from `x` to the nearest row `i` of `rows` with `keep(i)` (infinity
/// when none is kept).
fn nearest_squared(x: &[f32], rows: &[f32], d: usize, keep: impl Fn(usize) -> bool) -> f32 {
    let mut best = f32::INFINITY;
    for (i, row) in rows.chunks_exact(d).enumerate() {
        let dist: f32 = row.iter().zip(x).map(|(r, v)| (r - v) * (r - v)).sum();
        if dist < best && keep(i) {
            best = dist;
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
            let sq = match groups {
                Some((query_groups, row_groups)) => {
                    nearest_squared(x, rows, d, |i| row_groups[i] != query_groups[q])
                }
                None => nearest_squared(x, rows, d, |_| true),
            };
            (f64::from(sq) / d as f64).sqrt()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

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
}
