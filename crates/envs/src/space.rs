//! Observation and action spaces.

/// A box in R^n: `low[i] <= x[i] <= high[i]` (bounds may be infinite), like Gymnasium's `Box`.
#[derive(Debug, Clone, PartialEq)]
pub struct BoxSpace {
    /// Lower bounds, one per dimension.
    pub low: Vec<f64>,
    /// Upper bounds, one per dimension.
    pub high: Vec<f64>,
}

impl BoxSpace {
    /// A box with the given bounds (`low` and `high` of equal length).
    pub fn new(low: Vec<f64>, high: Vec<f64>) -> Self {
        debug_assert_eq!(low.len(), high.len());
        Self { low, high }
    }

    /// The unbounded box of dimension `n`.
    pub fn unbounded(n: usize) -> Self {
        Self::new(vec![f64::NEG_INFINITY; n], vec![f64::INFINITY; n])
    }

    /// The number of dimensions.
    pub fn dim(&self) -> usize {
        self.low.len()
    }

    /// Whether `x` has the right length and lies inside the box.
    pub fn contains(&self, x: &[f64]) -> bool {
        x.len() == self.dim()
            && x.iter()
                .zip(self.low.iter().zip(&self.high))
                .all(|(v, (lo, hi))| *lo <= *v && *v <= *hi)
    }

    /// Draws a point uniformly from the box; unbounded dimensions draw from a standard normal
    /// (what Gymnasium's `Box.sample` does for fully unbounded dimensions).
    pub fn sample<R: rand::Rng + ?Sized>(&self, rng: &mut R) -> Vec<f64> {
        let mut out = vec![0.0; self.dim()];
        self.sample_into(rng, &mut out);
        out
    }

    /// Like [`BoxSpace::sample`], writing into `out` (of length [`BoxSpace::dim`]).
    pub fn sample_into<R: rand::Rng + ?Sized>(&self, rng: &mut R, out: &mut [f64]) {
        for ((o, lo), hi) in out.iter_mut().zip(&self.low).zip(&self.high) {
            *o = if lo.is_finite() && hi.is_finite() {
                lo + (hi - lo) * rng.random::<f64>()
            } else {
                rng.sample::<f64, _>(rand_distr::StandardNormal)
            };
        }
    }

    /// `rows` independent samples, `(rows, dim)` row-major, from a ChaCha8 generator seeded with
    /// `seed` (e.g. the actions of a random policy).
    pub fn sample_batch(&self, rows: usize, seed: u64) -> Vec<f64> {
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut out = vec![0.0; rows * self.dim()];
        if self.dim() > 0 {
            for row in out.chunks_exact_mut(self.dim()) {
                self.sample_into(&mut rng, row);
            }
        }
        out
    }
}
