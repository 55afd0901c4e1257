//! Sizes and offsets of the flat signature layout (levels 1..=depth, iisignature's order).

use crate::error::SigError;
use crate::scalar::Scalar;

/// Number of elements of a depth-`depth` signature of a `d`-dimensional path:
/// `d + d^2 + ... + d^depth`, with no level-0 term.
///
/// Errors on `d == 0`, `depth == 0`, or if the length (in elements or bytes of `f64`)
/// overflows `isize`.
pub fn sig_length(d: usize, depth: usize) -> Result<usize, SigError> {
    if d == 0 {
        return Err(SigError::ZeroDimension);
    }
    if depth == 0 {
        return Err(SigError::ZeroDepth);
    }
    let too_large = SigError::TooLarge { d, depth };
    let mut total: usize = 0;
    let mut pow: usize = 1;
    for _ in 0..depth {
        pow = pow.checked_mul(d).ok_or(too_large.clone())?;
        total = total.checked_add(pow).ok_or(too_large.clone())?;
    }
    // Every buffer must also be addressable in bytes.
    if total.checked_mul(8).is_none_or(|b| b > isize::MAX as usize) {
        return Err(too_large);
    }
    Ok(total)
}

/// Where each level of a flat signature lives.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Layout {
    /// Path dimension.
    pub d: usize,
    /// Truncation depth.
    pub depth: usize,
    /// `offsets[m]` is the start of level `m + 1`; `offsets[depth]` is the total length.
    pub offsets: Vec<usize>,
}

impl Layout {
    /// The layout of a depth-`depth` signature in dimension `d` (checked like [`sig_length`]).
    pub fn new(d: usize, depth: usize) -> Result<Self, SigError> {
        sig_length(d, depth)?;
        let mut offsets = Vec::with_capacity(depth + 1);
        let mut off = 0;
        let mut pow = 1;
        offsets.push(0);
        for _ in 0..depth {
            pow *= d;
            off += pow;
            offsets.push(off);
        }
        Ok(Self { d, depth, offsets })
    }

    /// Total number of elements.
    pub fn len(&self) -> usize {
        self.offsets[self.depth]
    }

    /// Always false: a signature has at least `d >= 1` elements.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Index range of level `m` (1-based).
    pub fn level(&self, m: usize) -> std::ops::Range<usize> {
        self.offsets[m - 1]..self.offsets[m]
    }
}

/// Allocates a zeroed buffer, reporting allocation failure as [`SigError::TooLarge`].
pub(crate) fn zeros<T: Scalar>(len: usize, d: usize, depth: usize) -> Result<Vec<T>, SigError> {
    // Probe with a fallible reservation (which touches no pages), then allocate with
    // `vec!`, which for zeros asks the allocator for zeroed memory instead of writing it.
    let mut probe: Vec<T> = Vec::new();
    probe
        .try_reserve_exact(len)
        .map_err(|_| SigError::TooLarge { d, depth })?;
    drop(probe);
    Ok(vec![T::ZERO; len])
}

/// Checks that every value is finite.
pub(crate) fn check_finite<T: Scalar>(what: &'static str, xs: &[T]) -> Result<(), SigError> {
    match xs.iter().position(|x| !x.is_finite()) {
        Some(index) => Err(SigError::NonFinite { what, index }),
        None => Ok(()),
    }
}

/// Checks a single path buffer and returns its number of points.
pub(crate) fn check_path<T: Scalar>(path: &[T], d: usize) -> Result<usize, SigError> {
    if d == 0 {
        return Err(SigError::ZeroDimension);
    }
    if !path.len().is_multiple_of(d) {
        return Err(SigError::RaggedPath { len: path.len(), d });
    }
    let n = path.len() / d;
    if n == 0 {
        return Err(SigError::EmptyPath);
    }
    check_finite("path", path)?;
    Ok(n)
}

/// Checks a batch buffer `(batch, n, d)` and returns `n`.
pub(crate) fn check_batch<T: Scalar>(
    paths: &[T],
    batch: usize,
    d: usize,
) -> Result<usize, SigError> {
    if d == 0 {
        return Err(SigError::ZeroDimension);
    }
    if batch == 0 {
        return Err(SigError::EmptyBatch);
    }
    let per = batch.checked_mul(d).ok_or(SigError::RaggedPath {
        len: paths.len(),
        d,
    })?;
    if !paths.len().is_multiple_of(per) {
        return Err(SigError::RaggedPath {
            len: paths.len(),
            d,
        });
    }
    let n = paths.len() / per;
    if n == 0 {
        return Err(SigError::EmptyPath);
    }
    check_finite("paths", paths)?;
    Ok(n)
}
