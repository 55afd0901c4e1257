//! The top-level update of [`crate::kernel`] with AVX-512: `top[j][w] += sum_t h[t][j] q[t][w]`.
//!
//! A small GEMM with a tall, thin shape (`d` is 4..111, `d^{k-1}` is up to ~10^4, the chunk has
//! up to 256 rows). For each block of one register of `w` values and up to [`JB`] values of
//! `j`, the block of `top` stays in registers while all rows `t` of the chunk are added, each
//! row costing one load of `q` and one broadcast load of `h` per fused multiply-add.

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::{__mmask16, __mmask8};

/// Most columns `j` whose accumulators are kept in registers at once.
pub(crate) const JB: usize = 12;

macro_rules! top_update_avx512 {
    ($name:ident, $block:ident, $t:ty, $lanes:literal, $vec:ty, $mask:ty, $zero:ident,
     $load:ident, $store:ident, $fma:ident, $set1:ident) => {
        /// One block: columns `j0..j0 + J`, `w` values `w0..w0 + lanes` of which the lanes in
        /// `mask` are read and written (masked-off lanes touch no memory).
        ///
        /// # Safety
        /// avx512f; all unmasked indices in bounds (checked by the caller).
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx512f")]
        #[inline]
        #[allow(clippy::too_many_arguments)]
        unsafe fn $block<const J: usize>(
            top: *mut $t,
            m: usize,
            q: *const $t,
            qs: usize,
            h: *const $t,
            d: usize,
            rows: usize,
            j0: usize,
            w0: usize,
            mask: $mask,
        ) {
            use std::arch::x86_64::*;
            // SAFETY: the caller checked every index of an unmasked lane: `(j0 + J - 1) * m +
            // w0 + lane < top len`, `(rows - 1) * qs + w0 + lane < q len`, `(rows - 1) * d +
            // j0 + J <= h len`; masked loads and stores do not access masked-off lanes.
            unsafe {
                let mut acc: [$vec; J] = [$zero(); J];
                for (jj, a) in acc.iter_mut().enumerate() {
                    *a = $load(mask, top.add((j0 + jj) * m + w0));
                }
                for t in 0..rows {
                    let qv = $load(mask, q.add(t * qs + w0));
                    let hr = h.add(t * d + j0);
                    for (jj, a) in acc.iter_mut().enumerate() {
                        *a = $fma($set1(*hr.add(jj)), qv, *a);
                    }
                }
                for (jj, a) in acc.iter().enumerate() {
                    $store(top.add((j0 + jj) * m + w0), mask, *a);
                }
            }
        }

        /// `top[j*m + w] += sum_{t < rows} h[t*d + j] * q[t*qs + w]` for `j < d`, `w < m`.
        ///
        /// # Safety
        /// The CPU must support avx512f (slice lengths are asserted).
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx512f")]
        #[inline]
        pub(crate) unsafe fn $name(
            top: &mut [$t],
            m: usize,
            q: &[$t],
            qs: usize,
            h: &[$t],
            d: usize,
            rows: usize,
        ) {
            const L: usize = $lanes;
            if rows == 0 || m == 0 || d == 0 {
                return;
            }
            assert!(top.len() >= d * m && qs >= m);
            assert!(q.len() >= (rows - 1) * qs + m && h.len() >= rows * d);
            let (tp, qp, hp) = (top.as_mut_ptr(), q.as_ptr(), h.as_ptr());
            let mut j0 = 0;
            while j0 < d {
                let jb = (d - j0).min(JB);
                let mut w0 = 0;
                while w0 < m {
                    let lanes = (m - w0).min(L);
                    let mask: $mask = if lanes == L {
                        !0
                    } else {
                        ((1u32 << lanes) - 1) as $mask
                    };
                    // SAFETY: the unmasked lanes have `w0 + lane < m`, and `j0 + jb <= d`,
                    // `t < rows`: in bounds by the asserts above.
                    unsafe {
                        match jb {
                            12 => $block::<12>(tp, m, qp, qs, hp, d, rows, j0, w0, mask),
                            11 => $block::<11>(tp, m, qp, qs, hp, d, rows, j0, w0, mask),
                            10 => $block::<10>(tp, m, qp, qs, hp, d, rows, j0, w0, mask),
                            9 => $block::<9>(tp, m, qp, qs, hp, d, rows, j0, w0, mask),
                            8 => $block::<8>(tp, m, qp, qs, hp, d, rows, j0, w0, mask),
                            7 => $block::<7>(tp, m, qp, qs, hp, d, rows, j0, w0, mask),
                            6 => $block::<6>(tp, m, qp, qs, hp, d, rows, j0, w0, mask),
                            5 => $block::<5>(tp, m, qp, qs, hp, d, rows, j0, w0, mask),
                            4 => $block::<4>(tp, m, qp, qs, hp, d, rows, j0, w0, mask),
                            3 => $block::<3>(tp, m, qp, qs, hp, d, rows, j0, w0, mask),
                            2 => $block::<2>(tp, m, qp, qs, hp, d, rows, j0, w0, mask),
                            _ => $block::<1>(tp, m, qp, qs, hp, d, rows, j0, w0, mask),
                        }
                    }
                    w0 += L;
                }
                j0 += jb;
            }
        }
    };
}

top_update_avx512!(
    top_update_avx512_f64,
    block_f64,
    f64,
    8,
    __m512d,
    __mmask8,
    _mm512_setzero_pd,
    _mm512_maskz_loadu_pd,
    _mm512_mask_storeu_pd,
    _mm512_fmadd_pd,
    _mm512_set1_pd
);
top_update_avx512!(
    top_update_avx512_f32,
    block_f32,
    f32,
    16,
    __m512,
    __mmask16,
    _mm512_setzero_ps,
    _mm512_maskz_loadu_ps,
    _mm512_mask_storeu_ps,
    _mm512_fmadd_ps,
    _mm512_set1_ps
);
