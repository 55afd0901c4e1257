//! The top-level update of [`crate::kernel`] with AVX-512 or AVX2:
//! `top[j][w] += sum_t h[t][j] q[t][w]`.
//!
//! A small GEMM with a tall, thin shape (`d` is 4..111, `d^{k-1}` is up to ~10^4, the chunk has
//! up to 256 rows). For each block of one register of `w` values and up to [`JB`] values of
//! `j`, the block of `top` stays in registers while all rows `t` of the chunk are added, each
//! row costing one load of `q` and one broadcast load of `h` per fused multiply-add. Both widths
//! add each output's rows in the same order (a fused multiply-add chain from the stored value),
//! so they give the same bits.

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

/// Most columns `j` whose accumulators are kept in registers at once.
pub(crate) const JB: usize = 12;

macro_rules! top_update {
    ($feature:literal, $name:ident, $block:ident, $t:ty, $lanes:literal, $vec:ty, $mask:ty,
     $mask_of:ident, $zero:ident, $load:ident, $store:ident, $fma:ident, $set1:ident) => {
        /// One block: columns `j0..j0 + J`, `w` values `w0..w0 + lanes` of which the lanes in
        /// `mask` are read and written (masked-off lanes touch no memory).
        ///
        /// # Safety
        /// The CPU has `$feature`; all unmasked indices in bounds (checked by the caller).
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = $feature)]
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
        /// The CPU must support `$feature` (slice lengths are asserted).
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = $feature)]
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
                    let mask: $mask = $mask_of(lanes);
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

/// The first `lanes` of 8 (AVX-512, f64).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn mask8(lanes: usize) -> __mmask8 {
    if lanes >= 8 {
        !0
    } else {
        ((1u32 << lanes) - 1) as __mmask8
    }
}

/// The first `lanes` of 16 (AVX-512, f32).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn mask16(lanes: usize) -> __mmask16 {
    if lanes >= 16 {
        !0
    } else {
        ((1u32 << lanes) - 1) as __mmask16
    }
}

/// The first `lanes` of 4 64-bit lanes set (AVX2, f64).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
fn ymm_mask_pd(lanes: usize) -> __m256i {
    _mm256_cmpgt_epi64(
        _mm256_set1_epi64x(lanes.min(4) as i64),
        _mm256_setr_epi64x(0, 1, 2, 3),
    )
}

/// The first `lanes` of 8 32-bit lanes set (AVX2, f32).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
fn ymm_mask_ps(lanes: usize) -> __m256i {
    _mm256_cmpgt_epi32(
        _mm256_set1_epi32(lanes.min(8) as i32),
        _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7),
    )
}

/// `_mm256_maskload_pd` with the mask first, as AVX-512's masked loads take it.
///
/// # Safety
/// avx2; the unmasked lanes in bounds.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn maskload_pd(mask: __m256i, p: *const f64) -> __m256d {
    // SAFETY: as the caller guarantees; masked-off lanes touch no memory.
    unsafe { _mm256_maskload_pd(p, mask) }
}

/// `_mm256_maskload_ps` with the mask first.
///
/// # Safety
/// avx2; the unmasked lanes in bounds.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn maskload_ps(mask: __m256i, p: *const f32) -> __m256 {
    // SAFETY: as the caller guarantees; masked-off lanes touch no memory.
    unsafe { _mm256_maskload_ps(p, mask) }
}

top_update!(
    "avx512f",
    top_update_avx512_f64,
    block_f64,
    f64,
    8,
    __m512d,
    __mmask8,
    mask8,
    _mm512_setzero_pd,
    _mm512_maskz_loadu_pd,
    _mm512_mask_storeu_pd,
    _mm512_fmadd_pd,
    _mm512_set1_pd
);
top_update!(
    "avx512f",
    top_update_avx512_f32,
    block_f32,
    f32,
    16,
    __m512,
    __mmask16,
    mask16,
    _mm512_setzero_ps,
    _mm512_maskz_loadu_ps,
    _mm512_mask_storeu_ps,
    _mm512_fmadd_ps,
    _mm512_set1_ps
);
top_update!(
    "avx2,fma",
    top_update_avx2_f64,
    block_avx2_f64,
    f64,
    4,
    __m256d,
    __m256i,
    ymm_mask_pd,
    _mm256_setzero_pd,
    maskload_pd,
    _mm256_maskstore_pd,
    _mm256_fmadd_pd,
    _mm256_set1_pd
);
top_update!(
    "avx2,fma",
    top_update_avx2_f32,
    block_avx2_f32,
    f32,
    8,
    __m256,
    __m256i,
    ymm_mask_ps,
    _mm256_setzero_ps,
    maskload_ps,
    _mm256_maskstore_ps,
    _mm256_fmadd_ps,
    _mm256_set1_ps
);
