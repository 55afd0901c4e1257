//! Transition sets `(s, a, s')` in f32, the form the networks train on, and the fixed input
//! normalisation.

/// Transitions `(s, a, s')`, row-major.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Transitions {
    /// State size d.
    pub obs_dim: usize,
    /// Action size.
    pub act_dim: usize,
    /// `(n, d)` states.
    pub states: Vec<f32>,
    /// `(n, |a|)` actions.
    pub actions: Vec<f32>,
    /// `(n, d)` next states.
    pub next_states: Vec<f32>,
}

impl Transitions {
    /// An empty set.
    pub fn new(obs_dim: usize, act_dim: usize) -> Self {
        Transitions {
            obs_dim,
            act_dim,
            ..Default::default()
        }
    }

    /// Number of transitions.
    pub fn len(&self) -> usize {
        self.actions.len() / self.act_dim.max(1)
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }

    /// Whether transition `i` continues into transition `i + 1` (its next state is that one's
    /// state): the two are consecutive steps of one episode.
    pub fn continues(&self, i: usize) -> bool {
        let d = self.obs_dim;
        i + 1 < self.len()
            && self.next_states[i * d..(i + 1) * d] == self.states[(i + 1) * d..(i + 2) * d]
    }

    /// Appends one transition.
    pub fn push(&mut self, s: &[f64], a: &[f64], next: &[f64]) {
        self.states.extend(s.iter().map(|&x| x as f32));
        self.actions.extend(a.iter().map(|&x| x as f32));
        self.next_states.extend(next.iter().map(|&x| x as f32));
    }

    /// Appends every transition of `other`.
    pub fn extend(&mut self, other: &Transitions) {
        self.states.extend_from_slice(&other.states);
        self.actions.extend_from_slice(&other.actions);
        self.next_states.extend_from_slice(&other.next_states);
    }

    /// Removes the `n` oldest transitions (all of them when `n >= len`).
    pub fn drop_oldest(&mut self, n: usize) {
        let n = n.min(self.len());
        self.states.drain(..n * self.obs_dim);
        self.actions.drain(..n * self.act_dim);
        self.next_states.drain(..n * self.obs_dim);
    }

    /// The transitions `range` of a state sequence `states` ((T+1, d)) and its actions ((T, |a|)).
    pub fn push_path(&mut self, states: &[f64], actions: &[f64], range: std::ops::Range<usize>) {
        let (d, a) = (self.obs_dim, self.act_dim);
        for t in range {
            self.push(
                &states[t * d..(t + 1) * d],
                &actions[t * a..(t + 1) * a],
                &states[(t + 1) * d..(t + 2) * d],
            );
        }
    }
}

/// Rows `[norm(s), norm(s')]` of two aligned state matrices.
pub fn pair_inputs(states: &[f32], next: &[f32], d: usize, norm: &Normaliser) -> Vec<f32> {
    let mut out = Vec::with_capacity(states.len() * 2);
    for (s, n) in states.chunks_exact(d).zip(next.chunks_exact(d)) {
        out.extend(norm.apply_row(s));
        out.extend(norm.apply_row(n));
    }
    out
}

/// Fixed per-dimension z-scoring of states: `(s - mean) / std` (identity when disabled).
#[derive(Debug, Clone, PartialEq)]
pub struct Normaliser {
    /// Per-dimension means.
    pub mean: Vec<f32>,
    /// Per-dimension standard deviations (floored at 1e-6).
    pub std: Vec<f32>,
}

impl Normaliser {
    /// The identity on `d` dimensions.
    pub fn identity(d: usize) -> Self {
        Normaliser {
            mean: vec![0.0; d],
            std: vec![1.0; d],
        }
    }

    /// Statistics of the rows of every matrix in `parts` (each `(n_i, d)`), in f64.
    pub fn fit(parts: &[&[f32]], d: usize) -> Self {
        let mut sum = vec![0.0f64; d];
        let mut sq = vec![0.0f64; d];
        let mut n = 0usize;
        for part in parts {
            for row in part.chunks_exact(d) {
                for (j, &x) in row.iter().enumerate() {
                    sum[j] += f64::from(x);
                    sq[j] += f64::from(x) * f64::from(x);
                }
                n += 1;
            }
        }
        let n = n.max(1) as f64;
        let mean: Vec<f64> = sum.iter().map(|s| s / n).collect();
        let std = sq
            .iter()
            .zip(&mean)
            .map(|(q, m)| ((q / n - m * m).max(0.0).sqrt().max(1e-6)) as f32)
            .collect();
        Normaliser {
            mean: mean.iter().map(|&m| m as f32).collect(),
            std,
        }
    }

    /// One normalised row.
    pub fn apply_row<'a>(&'a self, row: &'a [f32]) -> impl Iterator<Item = f32> + 'a {
        row.iter()
            .zip(self.mean.iter().zip(&self.std))
            .map(|(&x, (&m, &s))| (x - m) / s)
    }

    /// Normalised rows of `(n, d)` states.
    pub fn apply(&self, states: &[f32]) -> Vec<f32> {
        let d = self.mean.len();
        let mut out = Vec::with_capacity(states.len());
        for row in states.chunks_exact(d) {
            out.extend(self.apply_row(row));
        }
        out
    }

    /// Normalised rows of f64 states, as f32 network inputs.
    pub fn apply_f64(&self, states: &[f64]) -> Vec<f32> {
        let d = self.mean.len();
        let mut out = Vec::with_capacity(states.len());
        for row in states.chunks_exact(d) {
            for (j, &x) in row.iter().enumerate() {
                out.push((x as f32 - self.mean[j]) / self.std[j]);
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fit_gives_zero_mean_unit_std() {
        let a = [1.0f32, 10.0, 3.0, 10.0];
        let b = [5.0f32, 10.0];
        let n = Normaliser::fit(&[&a, &b], 2);
        assert_eq!(n.mean, vec![3.0, 10.0]);
        assert!((n.std[0] - (8.0f32 / 3.0).sqrt()).abs() < 1e-6);
        assert_eq!(n.std[1], 1e-6);
        let z = n.apply(&a);
        let zb = n.apply(&b);
        assert!((z[0] + zb[0]).abs() < 1e-6 && z[1] == 0.0 && z[2] == 0.0);
    }

    #[test]
    fn a_transition_continues_where_its_next_state_starts_the_next_one() {
        let mut t = Transitions::new(1, 1);
        t.push(&[0.0], &[0.0], &[1.0]);
        t.push(&[1.0], &[0.0], &[2.0]);
        t.push(&[0.0], &[0.0], &[1.0]);
        assert_eq!(
            (0..3).map(|i| t.continues(i)).collect::<Vec<_>>(),
            vec![true, false, false]
        );
    }

    #[test]
    fn m_inputs_interleave_s_and_next() {
        let mut t = Transitions::new(2, 1);
        t.push(&[1.0, 2.0], &[0.5], &[3.0, 4.0]);
        t.push(&[5.0, 6.0], &[0.1], &[7.0, 8.0]);
        assert_eq!(t.len(), 2);
        let x = pair_inputs(&t.states, &t.next_states, 2, &Normaliser::identity(2));
        assert_eq!(x, vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0]);
    }
}
