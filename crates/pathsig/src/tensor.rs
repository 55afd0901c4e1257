//! Operations in the truncated tensor algebra on the flat layout (levels 1..=depth).
//!
//! Group-like elements (signatures) have an implicit level-0 term 1; Lie-type elements
//! (log-signatures) have level-0 term 0. These routines are exact but straightforward; the
//! fast path for whole paths is in [`crate::kernel`].

use crate::error::SigError;
use crate::layout::{check_finite, Layout};
use crate::scalar::Scalar;

/// Checks that `x` has length `expected` and finite values.
fn check_len<T: Scalar>(what: &'static str, x: &[T], expected: usize) -> Result<(), SigError> {
    if x.len() != expected {
        return Err(SigError::BadLength {
            what,
            expected,
            got: x.len(),
        });
    }
    check_finite(what, x)
}

/// The product `(1 + a) (x) (1 + b) - 1` of two group-like elements (Chen's identity:
/// the signature of the path of `a` followed by that of `b`). Errors on a wrong length or a
/// non-finite value.
pub fn chen_product<T: Scalar>(lay: &Layout, a: &[T], b: &[T]) -> Result<Vec<T>, SigError> {
    check_len("a", a, lay.len())?;
    check_len("b", b, lay.len())?;
    Ok(chen_product_unchecked(lay, a, b))
}

/// The signature `exp(h)` of one straight segment with increment `h` (length `d`).
pub fn segment_signature<T: Scalar>(lay: &Layout, h: &[T]) -> Result<Vec<T>, SigError> {
    check_len("h", h, lay.d)?;
    Ok(segment_signature_unchecked(lay, h))
}

/// The inverse `(1 + a)^{-1} - 1` of a group-like element (the signature of the reversed
/// path).
pub fn group_inverse<T: Scalar>(lay: &Layout, a: &[T]) -> Result<Vec<T>, SigError> {
    check_len("a", a, lay.len())?;
    Ok(group_inverse_unchecked(lay, a))
}

/// The tensor logarithm `log(1 + a) = sum_n (-1)^{n+1} a^n / n`, truncated (the expanded
/// log-signature when `a` is a signature).
pub fn tensor_log<T: Scalar>(lay: &Layout, a: &[T]) -> Result<Vec<T>, SigError> {
    check_len("a", a, lay.len())?;
    Ok(tensor_log_unchecked(lay, a))
}

/// `c += a (x) b` restricted to the products of levels `i` of `a` and `m - i` of `b`,
/// `1 <= i < m <= depth`; level-0 terms are not included.
pub(crate) fn mul_acc_nounit<T: Scalar>(lay: &Layout, a: &[T], b: &[T], c: &mut [T]) {
    for m in 2..=lay.depth {
        let cm = &mut c[lay.level(m)];
        for i in 1..m {
            let ai = &a[lay.level(i)];
            let bj = &b[lay.level(m - i)];
            let w = bj.len();
            for (row, &x) in cm.chunks_exact_mut(w).zip(ai) {
                for (r, &y) in row.iter_mut().zip(bj) {
                    *r += x * y;
                }
            }
        }
    }
}

/// [`chen_product`] without checks (lengths must be `lay.len()`).
pub(crate) fn chen_product_unchecked<T: Scalar>(lay: &Layout, a: &[T], b: &[T]) -> Vec<T> {
    let mut c: Vec<T> = a.iter().zip(b).map(|(&x, &y)| x + y).collect();
    mul_acc_nounit(lay, a, b, &mut c);
    c
}

/// [`segment_signature`] without checks (`h.len() == lay.d`).
pub(crate) fn segment_signature_unchecked<T: Scalar>(lay: &Layout, h: &[T]) -> Vec<T> {
    let d = lay.d;
    let mut out = vec![T::ZERO; lay.len()];
    out[..d].copy_from_slice(h);
    for m in 2..=lay.depth {
        let c = T::from_f64(1.0 / m as f64);
        let (lo, hi) = out.split_at_mut(lay.offsets[m - 1]);
        let prev = &lo[lay.level(m - 1)];
        for (row, &x) in hi[..prev.len() * d].chunks_exact_mut(d).zip(prev) {
            for (r, &y) in row.iter_mut().zip(h) {
                *r = x * y * c;
            }
        }
    }
    out
}

/// [`group_inverse`] without checks.
pub(crate) fn group_inverse_unchecked<T: Scalar>(lay: &Layout, a: &[T]) -> Vec<T> {
    // (1 + a)^{-1} = sum_n (-a)^n, truncated.
    let neg: Vec<T> = a.iter().map(|&x| -x).collect();
    let mut acc = neg.clone();
    let mut pow = neg.clone();
    for _ in 2..=lay.depth {
        let mut next = vec![T::ZERO; lay.len()];
        mul_acc_nounit(lay, &pow, &neg, &mut next);
        for (s, &x) in acc.iter_mut().zip(&next) {
            *s += x;
        }
        pow = next;
    }
    acc
}

/// [`tensor_log`] without checks.
pub(crate) fn tensor_log_unchecked<T: Scalar>(lay: &Layout, a: &[T]) -> Vec<T> {
    let mut acc = a.to_vec();
    let mut pow = a.to_vec();
    for n in 2..=lay.depth {
        let mut next = vec![T::ZERO; lay.len()];
        mul_acc_nounit(lay, &pow, a, &mut next);
        let c = T::from_f64(if n % 2 == 0 { -1.0 } else { 1.0 } / n as f64);
        for (s, &x) in acc.iter_mut().zip(&next) {
            *s += c * x;
        }
        pow = next;
    }
    acc
}
