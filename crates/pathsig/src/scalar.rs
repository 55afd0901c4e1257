//! The floating-point types a signature can be computed in: `f32` and `f64`.

use std::fmt::Debug;
use std::iter::Sum;
use std::ops::{Add, AddAssign, Div, Mul, MulAssign, Neg, Sub, SubAssign};

mod sealed {
    pub trait Sealed {}
    impl Sealed for f32 {}
    impl Sealed for f64 {}
}

/// A floating-point element type: implemented for `f32` and `f64` only.
pub trait Scalar:
    sealed::Sealed
    + Copy
    + Debug
    + Default
    + PartialOrd
    + Send
    + Sync
    + 'static
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign
    + Sum
{
    /// Zero.
    const ZERO: Self;
    /// One.
    const ONE: Self;
    /// Converts from `f64` (rounding for `f32`).
    fn from_f64(x: f64) -> Self;
    /// Converts to `f64`.
    fn to_f64(self) -> f64;
    /// True unless NaN or infinite.
    fn is_finite(self) -> bool;
    /// `c (m x n) += a (m x k) * b (k x n)` with arbitrary element strides (row stride, column
    /// stride) for each matrix; a thin wrapper over `matrixmultiply`'s blocked, SIMD-dispatched
    /// GEMM. Panics if a stride/length combination would index outside a slice.
    #[allow(clippy::too_many_arguments)]
    fn gemm_acc(
        m: usize,
        k: usize,
        n: usize,
        a: &[Self],
        a_strides: (usize, usize),
        b: &[Self],
        b_strides: (usize, usize),
        c: &mut [Self],
        c_strides: (usize, usize),
    );
    /// Outer product of the lane kernel with AVX-512 (`AVX512`) or AVX2 and FMA (not
    /// `AVX512`), the same bits either way: `out[j][w] = (s[w] + a[w]) * f_j`, combined with
    /// the destination as `mode` says, where each element holds 64 bytes of lanes; `D` is the
    /// number of vectors in `f` when non-zero.
    ///
    /// # Safety
    /// The CPU must support avx512f, or avx2 and fma (slice shapes are asserted).
    #[doc(hidden)]
    unsafe fn lane_outer_simd<const AVX512: bool, const D: usize>(
        out: &mut [Self],
        s: &[Self],
        a: &[Self],
        f: &[Self],
        mode: crate::lanes::OuterMode<'_, Self>,
    );
    /// Top-level update of the scalar kernel with AVX-512 (`AVX512`) or AVX2 and FMA (not
    /// `AVX512`), the same bits either way:
    /// `top[j*m + w] += sum_{t < rows} h[t*d + j] * q[t*qs + w]`.
    ///
    /// # Safety
    /// The CPU must support avx512f, or avx2 and fma (slice shapes are asserted).
    #[doc(hidden)]
    #[allow(clippy::too_many_arguments)]
    unsafe fn top_update_simd<const AVX512: bool>(
        top: &mut [Self],
        m: usize,
        q: &[Self],
        qs: usize,
        h: &[Self],
        d: usize,
        rows: usize,
    );
    /// Top-level update of the lane kernel with AVX-512 (`AVX512`) or AVX2 and FMA (not
    /// `AVX512`), the same bits either way: `top[j][w] += sum_t q[t][w] h[t][j]`; `D`, when
    /// non-zero, is `d` as a constant.
    ///
    /// # Safety
    /// The CPU must support avx512f, or avx2 and fma (slice shapes are asserted).
    #[doc(hidden)]
    unsafe fn lane_flush_simd<const AVX512: bool, const D: usize>(
        top: &mut [Self],
        q: &[Self],
        h: &[Self],
        rows: usize,
        d: usize,
    );
}

/// Index one past the last element a strided `rows x cols` matrix touches.
fn extent(rows: usize, cols: usize, rs: usize, cs: usize) -> usize {
    if rows == 0 || cols == 0 {
        0
    } else {
        (rows - 1) * rs + (cols - 1) * cs + 1
    }
}

macro_rules! impl_scalar {
    ($t:ty, $gemm:ident, $rows:ident, $rows2:ident, $flush:ident, $flush2:ident, $top:ident, $top2:ident) => {
        impl Scalar for $t {
            #[inline(always)]
            unsafe fn top_update_simd<const AVX512: bool>(
                top: &mut [Self],
                m: usize,
                q: &[Self],
                qs: usize,
                h: &[Self],
                d: usize,
                rows: usize,
            ) {
                #[cfg(target_arch = "x86_64")]
                // SAFETY: the caller guarantees the features of the kernel chosen; slice
                // shapes are asserted inside.
                unsafe {
                    if AVX512 {
                        crate::topgemm::$top(top, m, q, qs, h, d, rows)
                    } else {
                        crate::topgemm::$top2(top, m, q, qs, h, d, rows)
                    }
                }
                #[cfg(not(target_arch = "x86_64"))]
                {
                    let _ = (top, m, q, qs, h, d, rows);
                    unreachable!("AVX-512 and AVX2 only exist on x86_64")
                }
            }
            #[inline(always)]
            unsafe fn lane_flush_simd<const AVX512: bool, const D: usize>(
                top: &mut [Self],
                q: &[Self],
                h: &[Self],
                rows: usize,
                d: usize,
            ) {
                #[cfg(target_arch = "x86_64")]
                // SAFETY: the caller guarantees the features of the kernel chosen; slice
                // shapes are asserted inside.
                unsafe {
                    if AVX512 {
                        crate::lanes::$flush::<D>(top, q, h, rows, d)
                    } else {
                        crate::lanes::$flush2::<D>(top, q, h, rows, d)
                    }
                }
                #[cfg(not(target_arch = "x86_64"))]
                {
                    let _ = (top, q, h, rows, d);
                    unreachable!("AVX-512 and AVX2 only exist on x86_64")
                }
            }
            #[inline(always)]
            unsafe fn lane_outer_simd<const AVX512: bool, const D: usize>(
                out: &mut [Self],
                s: &[Self],
                a: &[Self],
                f: &[Self],
                mode: crate::lanes::OuterMode<'_, Self>,
            ) {
                #[cfg(target_arch = "x86_64")]
                // SAFETY: the caller guarantees the features of the kernel chosen; slice
                // shapes are asserted inside.
                unsafe {
                    if AVX512 {
                        crate::lanes::$rows::<D>(out, s, a, f, mode)
                    } else {
                        crate::lanes::$rows2::<D>(out, s, a, f, mode)
                    }
                }
                #[cfg(not(target_arch = "x86_64"))]
                {
                    let _ = (out, s, a, f, mode);
                    unreachable!("AVX-512 and AVX2 only exist on x86_64")
                }
            }
            const ZERO: Self = 0.0;
            const ONE: Self = 1.0;
            #[inline]
            fn from_f64(x: f64) -> Self {
                x as $t
            }
            #[inline]
            fn to_f64(self) -> f64 {
                self as f64
            }
            #[inline]
            fn is_finite(self) -> bool {
                <$t>::is_finite(self)
            }
            fn gemm_acc(
                m: usize,
                k: usize,
                n: usize,
                a: &[Self],
                (rsa, csa): (usize, usize),
                b: &[Self],
                (rsb, csb): (usize, usize),
                c: &mut [Self],
                (rsc, csc): (usize, usize),
            ) {
                if m == 0 || n == 0 || k == 0 {
                    return;
                }
                assert!(extent(m, k, rsa, csa) <= a.len(), "gemm: a too short");
                assert!(extent(k, n, rsb, csb) <= b.len(), "gemm: b too short");
                assert!(extent(m, n, rsc, csc) <= c.len(), "gemm: c too short");
                // SAFETY: the asserts above check that every element the strided matrices
                // address lies inside its slice; `c` is borrowed mutably, so it cannot alias
                // `a` or `b`. Strides fit in isize because they index existing slices.
                unsafe {
                    matrixmultiply::$gemm(
                        m,
                        k,
                        n,
                        1.0,
                        a.as_ptr(),
                        rsa as isize,
                        csa as isize,
                        b.as_ptr(),
                        rsb as isize,
                        csb as isize,
                        1.0,
                        c.as_mut_ptr(),
                        rsc as isize,
                        csc as isize,
                    );
                }
            }
        }
    };
}

impl_scalar!(
    f32,
    sgemm,
    lane_outer_avx512_f32,
    lane_outer_avx2_f32,
    lane_flush_avx512_f32,
    lane_flush_avx2_f32,
    top_update_avx512_f32,
    top_update_avx2_f32
);
impl_scalar!(
    f64,
    dgemm,
    lane_outer_avx512_f64,
    lane_outer_avx2_f64,
    lane_flush_avx512_f64,
    lane_flush_avx2_f64,
    top_update_avx512_f64,
    top_update_avx2_f64
);
