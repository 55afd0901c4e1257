//! The top-level update of [`crate::kernel`] with AVX-512 or AVX2:
//! `top[j][w] += sum_t h[t][j] q[t][w]`.
//!
//! A small GEMM with a tall, thin shape (`d` is 4..111, `d^{k-1}` is up to ~10^4, the chunk has
//! up to 256 rows). For each block of up to [`JB512`] values of `j` and up to [`WB512`]
//! registers of `w` values (AVX2: [`JB256`] and [`WB256`]), the block of `top` stays in
//! registers while all rows `t` of the chunk are added. A row costs `W` loads of `q` and `J`
//! broadcasts of `h` for `J * W` fused multiply-adds, so the loop is bound by the multiply-adds,
//! not the loads (a block one register wide would cost a load per multiply-add). Both
//! widths and every block shape add each output's rows in the same order (a fused
//! multiply-add chain from the stored value), so they give the same bits.

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

/// Most columns `j` (AVX-512) whose accumulators are kept in registers at once.
pub(crate) const JB512: usize = 6;
/// Most vectors of `w` values (AVX-512) whose accumulators are kept in registers at once:
/// `JB512 * WB512 = 24` accumulators, 4 loads of `q` and 6 broadcasts of `h` per row.
pub(crate) const WB512: usize = 4;
/// The same for AVX2 (16 registers): 12 accumulators, 2 loads and 6 broadcasts per row.
pub(crate) const JB256: usize = 6;
/// See [`JB256`].
pub(crate) const WB256: usize = 2;

// The dispatch below has arms for blocks of up to 6 columns by 4 registers.
const _: () = assert!(JB512 <= 6 && JB256 <= 6 && WB512 <= 4 && WB256 <= 4);

macro_rules! top_update {
    ($feature:literal, $name:ident, $block:ident, $t:ty, $lanes:literal, $jb:expr, $wb:expr,
     $vec:ty, $mask:ty, $mask_of:ident, $zero:ident, $load:ident, $store:ident, $fma:ident,
     $set1:ident) => {
        /// One block: columns `j0..j0 + J` and `W` vectors of `w` values from `w0`, all lanes
        /// read and written except in the last vector, whose lanes are those in `last`
        /// (masked-off lanes touch no memory). Each output adds its rows `t` in order, one
        /// fused multiply-add each from the stored value, whatever `J` and `W` are.
        ///
        /// # Safety
        /// The CPU has `$feature`; all unmasked indices in bounds (checked by the caller).
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = $feature)]
        #[inline]
        #[allow(clippy::too_many_arguments)]
        unsafe fn $block<const J: usize, const W: usize>(
            top: *mut $t,
            m: usize,
            q: *const $t,
            qs: usize,
            h: *const $t,
            d: usize,
            rows: usize,
            j0: usize,
            w0: usize,
            last: $mask,
        ) {
            const L: usize = $lanes;
            let full: $mask = $mask_of(L);
            let mut masks = [full; W];
            masks[W - 1] = last;
            // SAFETY: the caller checked every index of an unmasked lane: `(j0 + J - 1) * m +
            // w0 + W * L <= top len` but for the masked-off lanes of the last vector, the
            // same for `(rows - 1) * qs + w0` in q, and `(rows - 1) * d + j0 + J <= h len`;
            // masked loads and stores do not access masked-off lanes.
            unsafe {
                let mut acc: [[$vec; W]; J] = [[$zero(); W]; J];
                for (jj, row) in acc.iter_mut().enumerate() {
                    for (ww, a) in row.iter_mut().enumerate() {
                        *a = $load(masks[ww], top.add((j0 + jj) * m + w0 + ww * L));
                    }
                }
                for t in 0..rows {
                    let mut qv: [$vec; W] = [$zero(); W];
                    for (ww, v) in qv.iter_mut().enumerate() {
                        *v = $load(masks[ww], q.add(t * qs + w0 + ww * L));
                    }
                    let hr = h.add(t * d + j0);
                    for (jj, row) in acc.iter_mut().enumerate() {
                        let b = $set1(*hr.add(jj));
                        for (a, &v) in row.iter_mut().zip(qv.iter()) {
                            *a = $fma(b, v, *a);
                        }
                    }
                }
                for (jj, row) in acc.iter().enumerate() {
                    for (ww, a) in row.iter().enumerate() {
                        $store(top.add((j0 + jj) * m + w0 + ww * L), masks[ww], *a);
                    }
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
            let vectors = m.div_ceil(L);
            let mut j0 = 0;
            while j0 < d {
                let jb = (d - j0).min($jb);
                let mut v0 = 0;
                while v0 < vectors {
                    let wb = (vectors - v0).min($wb);
                    let w0 = v0 * L;
                    let last: $mask = $mask_of(m - (w0 + (wb - 1) * L));
                    // SAFETY: the unmasked lanes have `w < m` (all vectors but the last are
                    // whole, the last holds `m - w` lanes), `j0 + jb <= d` and `t < rows`:
                    // in bounds by the asserts above.
                    unsafe {
                        top_update!(@dispatch $block, jb, wb,
                            (tp, m, qp, qs, hp, d, rows, j0, w0, last));
                    }
                    v0 += wb;
                }
                j0 += jb;
            }
        }
    };
    (@dispatch $block:ident, $jb:expr, $wb:expr, $args:tt) => {
        match ($jb, $wb) {
            (6, 4) => top_update!(@call $block, 6, 4, $args),
            (6, 3) => top_update!(@call $block, 6, 3, $args),
            (6, 2) => top_update!(@call $block, 6, 2, $args),
            (6, 1) => top_update!(@call $block, 6, 1, $args),
            (5, 4) => top_update!(@call $block, 5, 4, $args),
            (5, 3) => top_update!(@call $block, 5, 3, $args),
            (5, 2) => top_update!(@call $block, 5, 2, $args),
            (5, 1) => top_update!(@call $block, 5, 1, $args),
            (4, 4) => top_update!(@call $block, 4, 4, $args),
            (4, 3) => top_update!(@call $block, 4, 3, $args),
            (4, 2) => top_update!(@call $block, 4, 2, $args),
            (4, 1) => top_update!(@call $block, 4, 1, $args),
            (3, 4) => top_update!(@call $block, 3, 4, $args),
            (3, 3) => top_update!(@call $block, 3, 3, $args),
            (3, 2) => top_update!(@call $block, 3, 2, $args),
            (3, 1) => top_update!(@call $block, 3, 1, $args),
            (2, 4) => top_update!(@call $block, 2, 4, $args),
            (2, 3) => top_update!(@call $block, 2, 3, $args),
            (2, 2) => top_update!(@call $block, 2, 2, $args),
            (2, 1) => top_update!(@call $block, 2, 1, $args),
            (1, 4) => top_update!(@call $block, 1, 4, $args),
            (1, 3) => top_update!(@call $block, 1, 3, $args),
            (1, 2) => top_update!(@call $block, 1, 2, $args),
            (1, 1) => top_update!(@call $block, 1, 1, $args),
            _ => unreachable!("block shapes are at most 6 x 4 (checked at compile time)"),
        }
    };
    (@call $block:ident, $j:literal, $w:literal,
     ($tp:expr, $m:expr, $qp:expr, $qs:expr, $hp:expr, $d:expr, $rows:expr, $j0:expr,
      $w0:expr, $last:expr)) => {
        $block::<$j, $w>($tp, $m, $qp, $qs, $hp, $d, $rows, $j0, $w0, $last)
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
    JB512,
    WB512,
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
    JB512,
    WB512,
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
    JB256,
    WB256,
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
    JB256,
    WB256,
    __m256,
    __m256i,
    ymm_mask_ps,
    _mm256_setzero_ps,
    maskload_ps,
    _mm256_maskstore_ps,
    _mm256_fmadd_ps,
    _mm256_set1_ps
);

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use super::*;

    /// A kernel's signature: `(top, m, q, qs, h, d, rows)`.
    type Kernel<T> = unsafe fn(&mut [T], usize, &[T], usize, &[T], usize, usize);

    /// What the test needs of f32 and f64: the fused multiply-add and the bits.
    trait Float: Copy {
        fn fma(self, b: Self, c: Self) -> Self;
        fn bits(self) -> u64;
        fn from(x: f64) -> Self;
    }

    impl Float for f64 {
        fn fma(self, b: f64, c: f64) -> f64 {
            self.mul_add(b, c)
        }
        fn bits(self) -> u64 {
            self.to_bits()
        }
        fn from(x: f64) -> f64 {
            x
        }
    }

    impl Float for f32 {
        fn fma(self, b: f32, c: f32) -> f32 {
            self.mul_add(b, c)
        }
        fn bits(self) -> u64 {
            u64::from(self.to_bits())
        }
        fn from(x: f64) -> f32 {
            x as f32
        }
    }

    /// Runs each kernel on `top0` and checks it bit for bit against the chain every kernel must
    /// reproduce: for each output, its rows in order, one fused multiply-add each from the
    /// stored value.
    fn check<T: Float>(kernels: &[(&str, Kernel<T>)], shape: (usize, usize, usize), seed: u64) {
        let (d, m, rows) = shape;
        let qs = m.div_ceil(16) * 16;
        let cast = |v: Vec<f64>| v.into_iter().map(T::from).collect::<Vec<T>>();
        let q = cast(values(rows * qs, seed));
        let h = cast(values(rows * d, seed + 1));
        let top0 = cast(values(d * m + 5, seed + 2));
        let mut want = top0.clone();
        for j in 0..d {
            for w in 0..m {
                let mut acc = want[j * m + w];
                for t in 0..rows {
                    acc = h[t * d + j].fma(q[t * qs + w], acc);
                }
                want[j * m + w] = acc;
            }
        }
        for &(name, kernel) in kernels {
            let mut got = top0.clone();
            // SAFETY: the caller detected the kernel's features.
            unsafe { kernel(&mut got, m, &q, qs, &h, d, rows) };
            assert!(
                got.iter().zip(&want).all(|(a, b)| a.bits() == b.bits()),
                "{name} {} bytes d={d} m={m} rows={rows}",
                std::mem::size_of::<T>()
            );
        }
    }

    /// Shapes `(d, m, rows)` that cover whole and partial blocks in both directions.
    const SHAPES: [(usize, usize, usize); 11] = [
        (1, 1, 1),
        (4, 64, 256),
        (4, 16, 3),
        (11, 1331, 40),
        (17, 289, 17),
        (7, 49, 9),
        (111, 111, 37),
        (13, 100, 5),
        (6, 200, 64),
        (8, 96, 11),
        (2, 32, 7),
    ];

    fn values(n: usize, seed: u64) -> Vec<f64> {
        let mut x = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (0..n)
            .map(|_| {
                x = x
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((x >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
            })
            .collect()
    }

    #[test]
    fn blocked_kernels_equal_the_fused_chain_bit_for_bit() {
        let mut kernels64: Vec<(&str, Kernel<f64>)> = Vec::new();
        let mut kernels32: Vec<(&str, Kernel<f32>)> = Vec::new();
        if is_x86_feature_detected!("avx512f") {
            kernels64.push(("avx512", top_update_avx512_f64));
            kernels32.push(("avx512", top_update_avx512_f32));
        }
        if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
            kernels64.push(("avx2", top_update_avx2_f64));
            kernels32.push(("avx2", top_update_avx2_f32));
        }
        for (i, &shape) in SHAPES.iter().enumerate() {
            check(&kernels64, shape, 3 * i as u64 + 1);
            check(&kernels32, shape, 3 * i as u64 + 1);
        }
    }
}
