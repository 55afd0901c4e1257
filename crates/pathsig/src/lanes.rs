//! A batch kernel for small signatures: `N` paths at once, one path per SIMD lane.
//!
//! When the whole signature is small (a few hundred numbers, e.g. `d = 4`, depth 4), the
//! per-segment loops of [`crate::kernel`] are too short to vectorise. Here every signature
//! element is a `[T; N]` holding that element for `N` different paths (`N = 64 / size_of::<T>()`,
//! one 512-bit register or two 256-bit ones), so each Horner step is a loop over full-width
//! vector operations and the state of `N` paths stays in the L1 cache. Every level is updated
//! per segment with Horner's rule (highest level first, in place), in the kernel's internal
//! word order. The outer products and the top-level update have explicit AVX-512 and AVX2
//! forms, which give the same bits (each lane's multiply-adds in the same order); without
//! either, portable loops. For the common small shapes the dimension is a constant, so the
//! loops over it unroll (on AVX2, W5 of `cilo bench sig` went from 34 ms, the portable loops
//! compiled for AVX2, to 10 ms).

use crate::aligned::AlignedBuf;
use crate::kernel::{AVX2, AVX512, PORTABLE};
use crate::layout::Layout;
use crate::scalar::Scalar;

/// Segments whose top-level contributions are added together in one pass.
pub(crate) const LANE_CHUNK: usize = 4;

/// Largest signature length (elements per path) for which the lane kernel is used.
pub(crate) const MAX_LANE_SIG_LEN: usize = 512;

/// Number of lanes for element type `T`: one 64-byte vector.
pub(crate) const fn lanes<T>() -> usize {
    64 / std::mem::size_of::<T>()
}

/// True if a batch of `batch` paths with this layout should use the lane kernel.
pub(crate) fn use_lanes<T>(lay: &Layout, batch: usize) -> bool {
    lay.depth >= 2 && lay.len() <= MAX_LANE_SIG_LEN && batch >= lanes::<T>() / 2
}

/// What the lane kernel's outer product does with its destination.
#[derive(Clone, Copy)]
pub enum OuterMode<'a, T> {
    /// `out = t * f`.
    Set,
    /// `out += t * f`.
    Acc,
    /// `out = base + t * f`.
    Base(&'a [T]),
}

macro_rules! lane_outer {
    ($feature:literal, $name:ident, $t:ty, $lanes:literal, $w:literal, $load:ident, $store:ident, $add:ident, $mul:ident, $fma:ident) => {
        /// The lane kernel's outer product for `$t` with explicit SIMD (`$feature`, `$w` lanes
        /// a register): for every element `w` of `s` and `a` (`N` lanes each) and every lane
        /// vector `f_j` of `f`, `out[j][w] = (s[w] + a[w]) * f_j`, combined with the
        /// destination as `mode` says. Each lane's arithmetic is the same in every form. `D`
        /// is the number of vectors in `f` when non-zero (so the loop over them unrolls), else
        /// read from `f`.
        ///
        /// # Safety
        /// The CPU must support the features `$feature` (the slice shapes are asserted).
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = $feature)]
        #[inline]
        pub(crate) unsafe fn $name<const D: usize>(
            out: &mut [$t],
            s: &[$t],
            a: &[$t],
            f: &[$t],
            mode: OuterMode<'_, $t>,
        ) {
            use std::arch::x86_64::*;
            const N: usize = $lanes;
            const W: usize = $w;
            let len = s.len() / N;
            let d = if D > 0 { D } else { f.len() / N };
            assert!(s.len() == len * N && a.len() >= len * N && f.len() == d * N);
            assert!(out.len() == len * d * N);
            if let OuterMode::Base(b) = mode {
                assert!(b.len() == out.len());
            }
            let (o, sp, ap, fp) = (out.as_mut_ptr(), s.as_ptr(), a.as_ptr(), f.as_ptr());
            // SAFETY: `w < len`, `j < d`, `r < N / W`, so every access is inside the slices
            // checked above; the unaligned load/store forms are used.
            unsafe {
                for w in 0..len {
                    for r in 0..N / W {
                        let t = $add($load(sp.add(w * N + r * W)), $load(ap.add(w * N + r * W)));
                        for j in 0..d {
                            let fj = $load(fp.add(j * N + r * W));
                            let at = (j * len + w) * N + r * W;
                            let dst = o.add(at);
                            let v = match mode {
                                OuterMode::Set => $mul(t, fj),
                                OuterMode::Acc => $fma(t, fj, $load(dst)),
                                OuterMode::Base(b) => $fma(t, fj, $load(b.as_ptr().add(at))),
                            };
                            $store(dst, v);
                        }
                    }
                }
            }
        }
    };
}

macro_rules! lane_flush {
    ($feature:literal, $name:ident, $t:ty, $lanes:literal, $w:literal, $vec:ty, $zero:ident, $load:ident, $store:ident, $fma:ident) => {
        /// The lane kernel's top-level update for `$t` with explicit SIMD (`$feature`, `$w`
        /// lanes a register): `top[j][w] += sum_{t < rows} q[t][w] * h[t][j]`, each element
        /// `N` lanes; `top` has `d` rows of `m` elements, `q` is `(rows, m)` and `h` is
        /// `(rows, d)`. The sum runs over `t` in order in every form. `D`, when non-zero, is
        /// `d` as a constant.
        ///
        /// # Safety
        /// The CPU must support the features `$feature` (the slice shapes are asserted).
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = $feature)]
        #[inline]
        pub(crate) unsafe fn $name<const D: usize>(
            top: &mut [$t],
            q: &[$t],
            h: &[$t],
            rows: usize,
            d: usize,
        ) {
            use std::arch::x86_64::*;
            const N: usize = $lanes;
            const W: usize = $w;
            const R: usize = N / W;
            assert!(D == 0 || D == d);
            let d = if D > 0 { D } else { d };
            assert!(rows <= LANE_CHUNK && d > 0 && top.len() % (d * N) == 0);
            let m = top.len() / (d * N);
            assert!(q.len() >= rows * m * N && h.len() >= rows * d * N);
            let (o, qp, hp) = (top.as_mut_ptr(), q.as_ptr(), h.as_ptr());
            // SAFETY: `w < m`, `j < d`, `t < rows`, `r < R`: every access is inside the
            // slices checked above; the unaligned load/store forms are used.
            unsafe {
                let mut qv: [[$vec; R]; LANE_CHUNK] = [[$zero(); R]; LANE_CHUNK];
                for w in 0..m {
                    for t in 0..rows {
                        for r in 0..R {
                            qv[t][r] = $load(qp.add((t * m + w) * N + r * W));
                        }
                    }
                    for j in 0..d {
                        for r in 0..R {
                            let dst = o.add((j * m + w) * N + r * W);
                            let mut acc = $load(dst);
                            if rows == LANE_CHUNK {
                                for t in 0..LANE_CHUNK {
                                    acc =
                                        $fma(qv[t][r], $load(hp.add((t * d + j) * N + r * W)), acc);
                                }
                            } else {
                                for t in 0..rows {
                                    acc =
                                        $fma(qv[t][r], $load(hp.add((t * d + j) * N + r * W)), acc);
                                }
                            }
                            $store(dst, acc);
                        }
                    }
                }
            }
        }
    };
}

lane_flush!(
    "avx512f",
    lane_flush_avx512_f64,
    f64,
    8,
    8,
    __m512d,
    _mm512_setzero_pd,
    _mm512_loadu_pd,
    _mm512_storeu_pd,
    _mm512_fmadd_pd
);
lane_flush!(
    "avx512f",
    lane_flush_avx512_f32,
    f32,
    16,
    16,
    __m512,
    _mm512_setzero_ps,
    _mm512_loadu_ps,
    _mm512_storeu_ps,
    _mm512_fmadd_ps
);
lane_flush!(
    "avx2,fma",
    lane_flush_avx2_f64,
    f64,
    8,
    4,
    __m256d,
    _mm256_setzero_pd,
    _mm256_loadu_pd,
    _mm256_storeu_pd,
    _mm256_fmadd_pd
);
lane_flush!(
    "avx2,fma",
    lane_flush_avx2_f32,
    f32,
    16,
    8,
    __m256,
    _mm256_setzero_ps,
    _mm256_loadu_ps,
    _mm256_storeu_ps,
    _mm256_fmadd_ps
);

lane_outer!(
    "avx512f",
    lane_outer_avx512_f64,
    f64,
    8,
    8,
    _mm512_loadu_pd,
    _mm512_storeu_pd,
    _mm512_add_pd,
    _mm512_mul_pd,
    _mm512_fmadd_pd
);
lane_outer!(
    "avx512f",
    lane_outer_avx512_f32,
    f32,
    16,
    16,
    _mm512_loadu_ps,
    _mm512_storeu_ps,
    _mm512_add_ps,
    _mm512_mul_ps,
    _mm512_fmadd_ps
);
lane_outer!(
    "avx2,fma",
    lane_outer_avx2_f64,
    f64,
    8,
    4,
    _mm256_loadu_pd,
    _mm256_storeu_pd,
    _mm256_add_pd,
    _mm256_mul_pd,
    _mm256_fmadd_pd
);
lane_outer!(
    "avx2,fma",
    lane_outer_avx2_f32,
    f32,
    16,
    8,
    _mm256_loadu_ps,
    _mm256_storeu_ps,
    _mm256_add_ps,
    _mm256_mul_ps,
    _mm256_fmadd_ps
);

/// Scratch and state for one group of `N` paths. Every buffer is flat: element `e` of a
/// tensor occupies `[e * N, (e + 1) * N)`, one value per lane.
pub(crate) struct LaneWorkspace<T, const N: usize> {
    perm: Vec<usize>,
    recip: Vec<T>,
    sig: AlignedBuf<T>,
    a: AlignedBuf<T>,
    b: AlignedBuf<T>,
    tmp: AlignedBuf<T>,
    hc: AlignedBuf<T>,
    /// Increments of the current chunk of segments, `(LANE_CHUNK, d)` lane vectors.
    hs: AlignedBuf<T>,
    /// Rows `Q_t` (see [`crate::kernel`]) of the current chunk, `(LANE_CHUNK, d^{k-1})`.
    qs: AlignedBuf<T>,
}

impl<T: Scalar, const N: usize> LaneWorkspace<T, N> {
    /// Scratch for the given layout.
    pub(crate) fn new(lay: &Layout) -> Self {
        let m = lay.d.pow((lay.depth - 1) as u32);
        Self {
            perm: crate::kernel::internal_permutation(lay),
            recip: (0..=lay.depth)
                .map(|i| T::from_f64(if i == 0 { 0.0 } else { 1.0 / i as f64 }))
                .collect(),
            sig: AlignedBuf::zeros(lay.len() * N),
            a: AlignedBuf::zeros(m * N),
            b: AlignedBuf::zeros(m * N),
            tmp: AlignedBuf::zeros(m * N),
            hc: AlignedBuf::zeros(lay.d * N),
            hs: AlignedBuf::zeros(LANE_CHUNK * lay.d * N),
            qs: AlignedBuf::zeros(LANE_CHUNK * m * N),
        }
    }
}

/// `out[j][w] = (s[w] + a[w]) * f_j`, combined with the destination as `mode` says, for every
/// element `w` of `s` and lane vector `f_j` of `f`; rows of `out` have `s.len()` values.
/// With the explicit AVX-512 or AVX2 forms when `WIDTH` says so.
#[inline(always)]
fn outer<T: Scalar, const N: usize, const WIDTH: u8, const D: usize>(
    out: &mut [T],
    s: &[T],
    a: &[T],
    tmp: &mut [T],
    f: &[T],
    mode: OuterMode<'_, T>,
) {
    let len = s.len();
    if WIDTH == AVX512 {
        // SAFETY: `WIDTH` is `AVX512` only inside `run_group_avx512`, which runs only on CPUs
        // with avx512f and with `N` lanes filling a 512-bit register; shapes are asserted.
        unsafe { T::lane_outer_simd::<true, D>(out, s, &a[..len], f, mode) };
        return;
    }
    if WIDTH == AVX2 {
        // SAFETY: `WIDTH` is `AVX2` only inside `run_group_avx2`, which runs only on CPUs
        // with avx2 and fma and with `N` lanes filling two 256-bit registers.
        unsafe { T::lane_outer_simd::<false, D>(out, s, &a[..len], f, mode) };
        return;
    }
    let tmp = &mut tmp[..len];
    for ((t, &x), &y) in tmp.iter_mut().zip(s).zip(&a[..len]) {
        *t = x + y;
    }
    for (j, (row, fj)) in out.chunks_exact_mut(len).zip(f.chunks_exact(N)).enumerate() {
        for (w, (o, t)) in row.chunks_exact_mut(N).zip(tmp.chunks_exact(N)).enumerate() {
            for l in 0..N {
                let v = t[l] * fj[l];
                o[l] = match mode {
                    OuterMode::Set => v,
                    OuterMode::Acc => o[l] + v,
                    OuterMode::Base(b) => b[(j * len) + w * N + l] + v,
                };
            }
        }
    }
}

/// The dimension and depth, as compile-time constants when `D` and `K` are non-zero (so that
/// every loop bound and level offset is known to the compiler), else read from the layout.
#[derive(Clone, Copy)]
pub(crate) struct Dims<'a, const D: usize, const K: usize> {
    lay: &'a Layout,
}

impl<const D: usize, const K: usize> Dims<'_, D, K> {
    #[inline(always)]
    fn d(&self) -> usize {
        if D > 0 {
            D
        } else {
            self.lay.d
        }
    }

    #[inline(always)]
    fn k(&self) -> usize {
        if K > 0 {
            K
        } else {
            self.lay.depth
        }
    }

    /// Start of level `i + 1` (end of level `i`).
    #[inline(always)]
    fn off(&self, i: usize) -> usize {
        if D > 0 {
            let (mut o, mut p) = (0, 1);
            for _ in 0..i {
                p *= D;
                o += p;
            }
            o
        } else {
            self.lay.offsets[i]
        }
    }
}

/// Horner's rule for level `m` up to its last factor (see [`crate::kernel`]): leaves a level
/// `top + 1` tensor in `ws.a`, for the segment in row `row` of `ws.hs`.
#[inline(always)]
fn horner<T: Scalar, const N: usize, const WIDTH: u8, const D: usize, const K: usize>(
    lay: Dims<'_, D, K>,
    ws: &mut LaneWorkspace<T, N>,
    row: usize,
    m: usize,
    top: usize,
) {
    let d = lay.d();
    let h = &ws.hs[row * d * N..(row + 1) * d * N];
    let c0 = ws.recip[m];
    for (a, &x) in ws.a[..d * N].iter_mut().zip(h) {
        *a = x * c0;
    }
    for i in 1..=top {
        let c = ws.recip[m - i];
        for (hc, &x) in ws.hc.iter_mut().zip(h) {
            *hc = x * c;
        }
        let si = &ws.sig[lay.off(i - 1) * N..lay.off(i) * N];
        let out_len = si.len() * d;
        outer::<T, N, WIDTH, D>(
            &mut ws.b[..out_len],
            si,
            &ws.a,
            &mut ws.tmp,
            &ws.hc,
            OuterMode::Set,
        );
        std::mem::swap(&mut ws.a, &mut ws.b);
    }
}

/// One segment (increments in row `row` of `ws.hs`) for all lanes: stores `Q_t` in row `row`
/// of `ws.qs` and updates levels `1..k` in place.
#[inline(always)]
fn step<T: Scalar, const N: usize, const WIDTH: u8, const D: usize, const K: usize>(
    lay: Dims<'_, D, K>,
    ws: &mut LaneWorkspace<T, N>,
    row: usize,
) {
    let d = lay.d();
    let k = lay.k();
    // Q_t = S^{k-1} + (S^{k-2} + a) (x) h / 2, the last Horner step fused with the sum.
    let ml = lay.off(k - 1) - lay.off(k - 2);
    let q = &mut ws.qs[row * ml * N..(row + 1) * ml * N];
    let sk1 = &ws.sig[lay.off(k - 2) * N..lay.off(k - 1) * N];
    if k == 2 {
        let h = &ws.hs[row * d * N..(row + 1) * d * N];
        let c = ws.recip[2];
        for ((q, &x), &y) in q.iter_mut().zip(sk1).zip(h) {
            *q = x + y * c;
        }
    } else {
        horner::<T, N, WIDTH, D, K>(lay, ws, row, k, k - 3);
        let h = &ws.hs[row * d * N..(row + 1) * d * N];
        let c = ws.recip[2];
        for (hc, &x) in ws.hc.iter_mut().zip(h) {
            *hc = x * c;
        }
        let q = &mut ws.qs[row * ml * N..(row + 1) * ml * N];
        let sk1 = &ws.sig[lay.off(k - 2) * N..lay.off(k - 1) * N];
        let sk2 = &ws.sig[lay.off(k - 3) * N..lay.off(k - 2) * N];
        outer::<T, N, WIDTH, D>(q, sk2, &ws.a, &mut ws.tmp, &ws.hc, OuterMode::Base(sk1));
    }
    for m in (2..k).rev() {
        horner::<T, N, WIDTH, D, K>(lay, ws, row, m, m - 2);
        let h = &ws.hs[row * d * N..(row + 1) * d * N];
        let (lo, hi) = ws.sig.split_at_mut(lay.off(m - 1) * N);
        let prev = &lo[lay.off(m - 2) * N..];
        let cur = &mut hi[..prev.len() * d];
        outer::<T, N, WIDTH, D>(cur, prev, &ws.a, &mut ws.tmp, h, OuterMode::Acc);
    }
    let h = &ws.hs[row * d * N..(row + 1) * d * N];
    for (s, &x) in ws.sig[..d * N].iter_mut().zip(h) {
        *s += x;
    }
}

/// Adds `sum_t Q_t (x) h_t` over the first `rows` rows of the chunk to the top level.
#[inline(always)]
fn flush<T: Scalar, const N: usize, const WIDTH: u8, const D: usize, const K: usize>(
    lay: Dims<'_, D, K>,
    ws: &mut LaneWorkspace<T, N>,
    rows: usize,
) {
    let d = lay.d();
    let k = lay.k();
    let top = &mut ws.sig[lay.off(k - 1) * N..];
    if WIDTH == AVX512 {
        // SAFETY: as in `outer`; shapes are asserted inside.
        unsafe { T::lane_flush_simd::<true, D>(top, &ws.qs, &ws.hs, rows, d) };
        return;
    }
    if WIDTH == AVX2 {
        // SAFETY: as in `outer`; shapes are asserted inside.
        unsafe { T::lane_flush_simd::<false, D>(top, &ws.qs, &ws.hs, rows, d) };
        return;
    }
    let ml = top.len() / d;
    for t in 0..rows {
        let q = &ws.qs[t * ml..(t + 1) * ml];
        let h = &ws.hs[t * d * N..(t + 1) * d * N];
        for (row, hj) in top.chunks_exact_mut(ml).zip(h.chunks_exact(N)) {
            for (o, qw) in row.chunks_exact_mut(N).zip(q.chunks_exact(N)) {
                for l in 0..N {
                    o[l] += qw[l] * hj[l];
                }
            }
        }
    }
}

#[inline(always)]
fn run_group_impl<T: Scalar, const N: usize, const WIDTH: u8, const D: usize, const K: usize>(
    lay: Dims<'_, D, K>,
    ws: &mut LaneWorkspace<T, N>,
    paths: &[&[T]; N],
    n: usize,
) {
    let d = lay.d();
    ws.sig.iter_mut().for_each(|x| *x = T::ZERO);
    let mut rows = 0;
    for t in 1..n {
        let dst = &mut ws.hs[rows * d * N..(rows + 1) * d * N];
        for (l, p) in paths.iter().enumerate() {
            let prev = &p[(t - 1) * d..t * d];
            let cur = &p[t * d..(t + 1) * d];
            for ((x, &c), &q) in dst[l..].iter_mut().step_by(N).zip(cur).zip(prev) {
                *x = c - q;
            }
        }
        step::<T, N, WIDTH, D, K>(lay, ws, rows);
        rows += 1;
        if rows == LANE_CHUNK {
            flush::<T, N, WIDTH, D, K>(lay, ws, rows);
            rows = 0;
        }
    }
    flush::<T, N, WIDTH, D, K>(lay, ws, rows);
}

/// [`run_group_impl`] with the dimension and depth as constants for common small shapes.
#[inline(always)]
fn run_group_dims<T: Scalar, const N: usize, const WIDTH: u8>(
    lay: &Layout,
    ws: &mut LaneWorkspace<T, N>,
    paths: &[&[T]; N],
    n: usize,
) {
    macro_rules! shapes {
        ($(($d:literal, $k:literal)),*) => {
            match (lay.d, lay.depth) {
                $(($d, $k) => run_group_impl::<T, N, WIDTH, $d, $k>(Dims { lay }, ws, paths, n),)*
                _ => run_group_impl::<T, N, WIDTH, 0, 0>(Dims { lay }, ws, paths, n),
            }
        };
    }
    shapes!(
        (2, 4),
        (2, 5),
        (3, 3),
        (3, 4),
        (4, 3),
        (4, 4),
        (5, 3),
        (6, 3)
    );
}

/// Signatures of `N` paths of `n` points each; writes path `l`'s signature (public order)
/// into `out[l]` for each `l < out.len()`.
pub(crate) fn run_group<T: Scalar, const N: usize>(
    lay: &Layout,
    ws: &mut LaneWorkspace<T, N>,
    paths: &[&[T]; N],
    n: usize,
    out: &mut [&mut [T]],
) {
    #[cfg(target_arch = "x86_64")]
    {
        if crate::kernel::simd::has_avx512() && N * std::mem::size_of::<T>() == 64 {
            // SAFETY: the CPU supports every feature `run_group_avx512` is compiled for, and
            // `N` lanes of `T` fill exactly one 512-bit register as the intrinsics assume.
            unsafe { run_group_avx512(lay, ws, paths, n) };
        } else if crate::kernel::simd::has_avx2() && N * std::mem::size_of::<T>() == 64 {
            // SAFETY: the CPU supports every feature `run_group_avx2` is compiled for, and
            // `N` lanes of `T` fill exactly two 256-bit registers as the intrinsics assume.
            unsafe { run_group_avx2(lay, ws, paths, n) };
        } else {
            run_group_dims::<T, N, PORTABLE>(lay, ws, paths, n);
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    run_group_dims::<T, N, PORTABLE>(lay, ws, paths, n);
    for (l, o) in out.iter_mut().enumerate() {
        for (x, &p) in o.iter_mut().zip(&ws.perm) {
            *x = ws.sig[p * N + l];
        }
    }
}

/// The lane kernel compiled with AVX-512 (see [`crate::kernel`]'s `simd` module).
///
/// # Safety
/// The CPU must support avx512f, avx512vl, avx2 and fma, and `N * size_of::<T>() == 64`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vl,avx2,fma")]
unsafe fn run_group_avx512<T: Scalar, const N: usize>(
    lay: &Layout,
    ws: &mut LaneWorkspace<T, N>,
    paths: &[&[T]; N],
    n: usize,
) {
    run_group_dims::<T, N, AVX512>(lay, ws, paths, n)
}

/// The lane kernel compiled with AVX2, with the explicit AVX2 forms of its outer product and
/// top-level update (two 256-bit registers a lane vector).
///
/// # Safety
/// The CPU must support avx2 and fma, and `N * size_of::<T>() == 64`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn run_group_avx2<T: Scalar, const N: usize>(
    lay: &Layout,
    ws: &mut LaneWorkspace<T, N>,
    paths: &[&[T]; N],
    n: usize,
) {
    run_group_dims::<T, N, AVX2>(lay, ws, paths, n)
}
