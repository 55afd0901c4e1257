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
    let out = vec![T::ZERO; len];
    advise_huge_pages(&out);
    Ok(out)
}

/// Buffers of at least this many bytes are backed by transparent huge pages where the kernel
/// allows it (NumPy, which the Python peers allocate with, applies the same advice from 4 MiB).
const HUGE_PAGE_MIN_BYTES: usize = 4 << 20;

/// Asks Linux to back the whole 4 KiB pages of a large, still untouched buffer with 2 MiB
/// pages. The first write to a fresh allocation then faults once per 2 MiB instead of once per
/// 4 KiB: on a batch of 1,000 depth-4 signatures in `d = 11` (129 MB) the 4 KiB faults were a
/// third of the time. Only advice: the values are the same either way, and nothing happens
/// where transparent huge pages are off or on other systems.
fn advise_huge_pages<T>(buf: &[T]) {
    #[cfg(target_os = "linux")]
    {
        let bytes = std::mem::size_of_val(buf);
        if bytes < HUGE_PAGE_MIN_BYTES {
            return;
        }
        const PAGE: usize = 4096;
        let start = (buf.as_ptr() as usize).div_ceil(PAGE) * PAGE;
        let end = (buf.as_ptr() as usize + bytes) / PAGE * PAGE;
        if end > start {
            // SAFETY: `[start, end)` lies inside `buf`'s allocation, which outlives the call;
            // MADV_HUGEPAGE changes how pages are backed, never their contents, and its result
            // is ignored because it is only advice.
            unsafe {
                libc::madvise(start as *mut libc::c_void, end - start, libc::MADV_HUGEPAGE);
            }
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = buf;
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

#[cfg(all(test, target_os = "linux"))]
mod tests {
    use super::*;

    /// The `THPeligible` field of the mapping in `/proc/self/smaps` that holds `addr`.
    fn thp_eligible(addr: usize) -> Option<bool> {
        let smaps = std::fs::read_to_string("/proc/self/smaps").ok()?;
        let mut inside = false;
        for line in smaps.lines() {
            let head = line.split_whitespace().next().unwrap_or("");
            if let Some((lo, hi)) = head.split_once('-') {
                if let (Ok(lo), Ok(hi)) =
                    (usize::from_str_radix(lo, 16), usize::from_str_radix(hi, 16))
                {
                    inside = (lo..hi).contains(&addr);
                    continue;
                }
            }
            if inside {
                if let Some(v) = line.strip_prefix("THPeligible:") {
                    return Some(v.trim() == "1");
                }
            }
        }
        None
    }

    #[test]
    fn large_outputs_are_advised_to_huge_pages_and_small_ones_are_not() {
        let mode = std::fs::read_to_string("/sys/kernel/mm/transparent_hugepage/enabled")
            .unwrap_or_default();
        if !mode.contains("[madvise]") {
            // Under `always` every mapping is eligible and under `never` none is, so the
            // advice cannot be seen; the values do not depend on it either way.
            eprintln!("transparent huge pages not in madvise mode ({mode:?}); skipped");
            return;
        }
        let big: Vec<f64> = zeros((8 << 20) / 8, 11, 4).unwrap();
        let mid = big.as_ptr() as usize + (4 << 20);
        assert_eq!(thp_eligible(mid), Some(true), "an 8 MiB output is advised");
        assert!(big.iter().all(|&x| x == 0.0));
        let small: Vec<f64> = zeros(1 << 16, 11, 4).unwrap();
        assert_ne!(thp_eligible(small.as_ptr() as usize + 4096), Some(true));
    }
}
