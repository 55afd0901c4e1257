//! Log-signatures: expanded in the tensor algebra, or in the Lyndon basis (iisignature's
//! `logsig` with method `'S'`).

use crate::error::SigError;
use crate::layout::{check_batch, check_finite, check_path, Layout};
use crate::lyndon::{bracket_expansions, lyndon_words, word_index, Sparse};
use crate::scalar::Scalar;
use crate::tensor::tensor_log_unchecked as tensor_log;
use rayon::prelude::*;

/// The Lyndon basis of the free Lie algebra truncated at `depth` over `d` letters, prepared
/// once and reused for many paths.
///
/// Coordinates are ordered by level, then lexicographically by Lyndon word. The basis element
/// of a Lyndon word `w` is its standard bracketing `P_w` (`w = u v` with `v` the longest proper
/// Lyndon suffix, `P_w = [P_u, P_v]`), and the coefficients are the unique `c` with
/// `log S = sum_w c_w P_w`, which is what iisignature 0.24 returns for method `'S'`. Since
/// `P_w = w + (words lexicographically after w)`, they are found by a triangular solve on the
/// Lyndon-word coordinates of the tensor logarithm.
#[derive(Debug, Clone)]
pub struct LogSigBasis {
    lay: Layout,
    words: Vec<Vec<usize>>,
    /// For each basis element, its level.
    levels: Vec<usize>,
    /// For each basis element, the expansion of `P_w` in its level (word index, coefficient).
    expansions: Vec<Sparse>,
}

impl LogSigBasis {
    /// Prepares the Lyndon basis for dimension `d` and depth `depth`.
    pub fn new(d: usize, depth: usize) -> Result<Self, SigError> {
        let lay = Layout::new(d, depth)?;
        let words = lyndon_words(d, depth)?;
        let levels = words.iter().map(Vec::len).collect();
        let expansions = bracket_expansions(&words, d);
        for (w, e) in words.iter().zip(&expansions) {
            let i = word_index(w, d);
            debug_assert!(e.first() == Some(&(i, 1.0)), "P_w must lead with w");
        }
        Ok(Self {
            lay,
            words,
            levels,
            expansions,
        })
    }

    /// Path dimension.
    pub fn dim(&self) -> usize {
        self.lay.d
    }

    /// Truncation depth.
    pub fn depth(&self) -> usize {
        self.lay.depth
    }

    /// Number of log-signature coordinates (Lyndon words of length `1..=depth`).
    pub fn len(&self) -> usize {
        self.words.len()
    }

    /// Always false: there is at least one letter.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// The Lyndon words of the basis, 0-based letters, in coordinate order.
    pub fn words(&self) -> &[Vec<usize>] {
        &self.words
    }

    /// The layout of the expanded (tensor) log-signature, same as the signature's.
    pub fn layout(&self) -> &Layout {
        &self.lay
    }

    fn check_dim(&self, d: usize) -> Result<(), SigError> {
        if d != self.lay.d {
            return Err(SigError::ShapeMismatch {
                d1: self.lay.d,
                k1: self.lay.depth,
                d2: d,
                k2: self.lay.depth,
            });
        }
        Ok(())
    }

    /// Coordinates in the Lyndon basis of an expanded log-signature (an element of the free
    /// Lie algebra, in the signature layout). Only the Lyndon-word coordinates are read.
    pub fn project<T: Scalar>(&self, expanded: &[T]) -> Result<Vec<T>, SigError> {
        if expanded.len() != self.lay.len() {
            return Err(SigError::BadLength {
                what: "expanded",
                expected: self.lay.len(),
                got: expanded.len(),
            });
        }
        check_finite("expanded", expanded)?;
        let mut work = expanded.to_vec();
        Ok(self.project_in_place(&mut work))
    }

    fn project_in_place<T: Scalar>(&self, work: &mut [T]) -> Vec<T> {
        let d = self.lay.d;
        let mut out = Vec::with_capacity(self.words.len());
        for ((w, &m), e) in self.words.iter().zip(&self.levels).zip(&self.expansions) {
            let off = self.lay.offsets[m - 1];
            let c = work[off + word_index(w, d)];
            out.push(c);
            for &(v, coef) in &e[1..] {
                work[off + v] -= c * T::from_f64(coef);
            }
        }
        out
    }

    /// The element `sum_w c_w P_w` of the tensor algebra for Lyndon coordinates `c`.
    pub fn expand<T: Scalar>(&self, coeffs: &[T]) -> Result<Vec<T>, SigError> {
        if coeffs.len() != self.len() {
            return Err(SigError::BadLength {
                what: "coeffs",
                expected: self.len(),
                got: coeffs.len(),
            });
        }
        let mut out = vec![T::ZERO; self.lay.len()];
        for ((&c, &m), e) in coeffs.iter().zip(&self.levels).zip(&self.expansions) {
            let off = self.lay.offsets[m - 1];
            for &(v, coef) in e {
                out[off + v] += c * T::from_f64(coef);
            }
        }
        Ok(out)
    }

    /// The expanded log-signature `log S(path)` in the tensor algebra (iisignature's
    /// `logsig` with method `'X'`), signature layout.
    pub fn logsig_expanded<T: Scalar>(&self, path: &[T], d: usize) -> Result<Vec<T>, SigError> {
        self.check_dim(d)?;
        let s = crate::signature(path, d, self.lay.depth)?;
        Ok(tensor_log(&self.lay, &s))
    }

    /// The log-signature of one path `(n, d)` in the Lyndon basis (iisignature's `'S'`).
    pub fn logsig<T: Scalar>(&self, path: &[T], d: usize) -> Result<Vec<T>, SigError> {
        self.check_dim(d)?;
        check_path(path, d)?;
        let s = crate::signature(path, d, self.lay.depth)?;
        let mut l = tensor_log(&self.lay, &s);
        Ok(self.project_in_place(&mut l))
    }

    /// Log-signatures of a batch `(batch, n, d)` in the Lyndon basis, `(batch, len())`
    /// row-major, spread over the current rayon pool.
    pub fn logsig_batch<T: Scalar>(
        &self,
        paths: &[T],
        batch: usize,
        d: usize,
    ) -> Result<Vec<T>, SigError> {
        self.check_dim(d)?;
        let n = check_batch(paths, batch, d)?;
        let rows: Result<Vec<Vec<T>>, SigError> =
            paths.par_chunks(n * d).map(|p| self.logsig(p, d)).collect();
        Ok(rows?.concat())
    }
}
