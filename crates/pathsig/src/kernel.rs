//! The signature kernel: folds segments of a piecewise-linear path into a running signature.
//!
//! For a segment with increment `h`, Chen's identity gives
//! `S^m <- sum_{j=0}^{m} S^{m-j} (x) h^{(x)j} / j!` for every level `m`. Levels below the top
//! are updated per segment with Horner's rule, highest level first, so the update is in place.
//! The top level `k` is never read by that update, and its increment over segments
//! `t = 1..T` is `sum_t Q_t (x) h_t` with `Q_t = sum_{j=1}^{k} S^{k-j}_{t-1} (x) h_t^{(x)(j-1)} / j!`,
//! a matrix product of a `(T, d^{k-1})` and a `(T, d)` matrix. The kernel stores the rows
//! `Q_t` of a chunk of segments and adds the top level with one GEMM per chunk, which is
//! where nearly all of the arithmetic is.
//!
//! Internally each level is stored with its words in *reversed* order (first letter varying
//! fastest), so that an outer product `x (x) h` is `d` contiguous scaled copies of `x`, which
//! vectorises well for any `d`. [`Workspace`] holds the permutation to and from the public
//! (iisignature) order.

use crate::aligned::AlignedBuf;
use crate::layout::Layout;
use crate::scalar::Scalar;

/// Target size (in elements) of the per-chunk `Q` buffer.
const Q_TARGET_ELEMS: usize = 1 << 16;
/// Smallest and largest number of segments per chunk.
const CHUNK_MIN: usize = 8;
const CHUNK_MAX: usize = 256;

/// Scratch buffers reused across segments and chunks, and the layout permutation.
#[derive(Debug, Clone)]
pub(crate) struct Workspace<T> {
    /// `perm[i]` is the internal index of public index `i`.
    perm: Vec<usize>,
    /// Reciprocals `1 / m` for `m = 0..=depth` (entry 0 unused).
    recip: Vec<T>,
    /// Segments per chunk.
    chunk: usize,
    /// Increments of the current chunk, `(chunk, d)`.
    h: Vec<T>,
    /// Rows `Q_t` of the current chunk, `(chunk, qs)`: row stride `qs >= d^{k-1}` is a whole
    /// number of cache lines.
    q: AlignedBuf<T>,
    qs: usize,
    /// Horner scratch, three buffers of `d^{k-1}` elements.
    a: AlignedBuf<T>,
    b: AlignedBuf<T>,
    tmp: AlignedBuf<T>,
    /// A signature in internal order (for the public-order entry points).
    internal: Vec<T>,
    /// Number of rows filled in the current chunk.
    rows: usize,
}

/// The permutation from public to internal word order, levels concatenated.
pub(crate) fn internal_permutation(lay: &Layout) -> Vec<usize> {
    let d = lay.d;
    let mut perm = Vec::with_capacity(lay.len());
    // Level-local permutation, built level by level: p_m[u*d + j] = j*d^{m-1} + p_{m-1}[u].
    let mut prev: Vec<usize> = (0..d).collect();
    perm.extend_from_slice(&prev);
    let mut pow = d;
    for m in 2..=lay.depth {
        let mut cur = Vec::with_capacity(prev.len() * d);
        for &pu in &prev {
            for j in 0..d {
                cur.push(j * pow + pu);
            }
        }
        let off = lay.offsets[m - 1];
        perm.extend(cur.iter().map(|&i| i + off));
        prev = cur;
        pow *= d;
    }
    perm
}

impl<T: Scalar> Workspace<T> {
    /// Scratch for the given layout.
    pub(crate) fn new(lay: &Layout) -> Self {
        let d = lay.d;
        let k = lay.depth;
        let m = if k >= 2 { d.pow((k - 1) as u32) } else { 1 };
        let chunk = (Q_TARGET_ELEMS / m).clamp(CHUNK_MIN, CHUNK_MAX);
        let line = 64 / std::mem::size_of::<T>();
        let qs = m.div_ceil(line) * line;
        Self {
            perm: internal_permutation(lay),
            recip: (0..=k)
                .map(|i| T::from_f64(if i == 0 { 0.0 } else { 1.0 / i as f64 }))
                .collect(),
            chunk,
            h: vec![T::ZERO; chunk * d],
            q: AlignedBuf::zeros(if k >= 2 { chunk * qs } else { 0 }),
            qs,
            a: AlignedBuf::zeros(m),
            b: AlignedBuf::zeros(m),
            tmp: AlignedBuf::zeros(m),
            internal: vec![T::ZERO; lay.len()],
            rows: 0,
        }
    }

    /// Writes the public-order signature `out` from the internal-order `int`.
    pub(crate) fn to_public(&self, int: &[T], out: &mut [T]) {
        for (o, &p) in out.iter_mut().zip(&self.perm) {
            *o = int[p];
        }
    }

    /// Writes the internal-order signature `int` from the public-order `sig`.
    pub(crate) fn to_internal(&self, sig: &[T], int: &mut [T]) {
        for (&s, &p) in sig.iter().zip(&self.perm) {
            int[p] = s;
        }
    }
}

/// `b[j*len + w] = (s[w] + a[w]) * h[j] * c` for `w < len = s.len()`, via `tmp`.
#[inline(always)]
fn outer_into<T: Scalar>(b: &mut [T], s: &[T], a: &[T], tmp: &mut [T], h: &[T], c: T) {
    let len = s.len();
    let tmp = &mut tmp[..len];
    for ((t, &x), &y) in tmp.iter_mut().zip(s).zip(&a[..len]) {
        *t = x + y;
    }
    for (row, &hj) in b.chunks_exact_mut(len).zip(h) {
        let f = hj * c;
        for (o, &t) in row.iter_mut().zip(tmp.iter()) {
            *o = t * f;
        }
    }
}

/// `out[j*len + w] += (s[w] + a[w]) * h[j]` for `w < len = s.len()`, via `tmp`.
#[inline(always)]
fn outer_acc<T: Scalar>(out: &mut [T], s: &[T], a: &[T], tmp: &mut [T], h: &[T]) {
    let len = s.len();
    let tmp = &mut tmp[..len];
    for ((t, &x), &y) in tmp.iter_mut().zip(s).zip(&a[..len]) {
        *t = x + y;
    }
    for (row, &hj) in out.chunks_exact_mut(len).zip(h) {
        for (o, &t) in row.iter_mut().zip(tmp.iter()) {
            *o += t * hj;
        }
    }
}

/// Horner's rule for the part of a level-`m` update below its last factor: starts from
/// `a = h / m` (level 1) and for `i = 1..=top` sets `a = (S^i + a) (x) h / (m - i)`, leaving a
/// level `top + 1` tensor in `ws.a`.
#[inline(always)]
fn horner<T: Scalar>(
    lay: &Layout,
    ws: &mut Workspace<T>,
    sig: &[T],
    h: &[T],
    m: usize,
    top: usize,
) {
    let c0 = ws.recip[m];
    for (a, &x) in ws.a.iter_mut().zip(h) {
        *a = x * c0;
    }
    for i in 1..=top {
        let si = &sig[lay.offsets[i - 1]..lay.offsets[i]];
        let out_len = si.len() * lay.d;
        outer_into(
            &mut ws.b[..out_len],
            si,
            &ws.a,
            &mut ws.tmp,
            h,
            ws.recip[m - i],
        );
        std::mem::swap(&mut ws.a, &mut ws.b);
    }
}

/// Processes the segment in row `row` of `ws.h`: stores `Q_t` in row `row` of `ws.q` and
/// updates levels `1..k` of `sig` (internal order) in place.
#[inline(always)]
fn step<T: Scalar>(lay: &Layout, ws: &mut Workspace<T>, sig: &mut [T], row: usize) {
    let d = lay.d;
    let k = lay.depth;
    let mut hbuf = [T::ZERO; 32];
    let mut hvec = Vec::new();
    let h: &[T] = if d <= hbuf.len() {
        hbuf[..d].copy_from_slice(&ws.h[row * d..(row + 1) * d]);
        &hbuf[..d]
    } else {
        hvec.extend_from_slice(&ws.h[row * d..(row + 1) * d]);
        &hvec
    };
    // Q_t = S^{k-1} + (S^{k-2} + a) (x) h / 2 with `a` from Horner's rule; the last product
    // is fused with the sum.
    let sk1 = &sig[lay.offsets[k - 2]..lay.offsets[k - 1]];
    let m = sk1.len();
    let qs = ws.qs;
    if k == 2 {
        let c = ws.recip[2];
        for ((qv, &s), &x) in ws.q[row * qs..row * qs + m].iter_mut().zip(sk1).zip(h) {
            *qv = s + x * c;
        }
    } else {
        horner(lay, ws, sig, h, k, k - 3);
        let sk2 = &sig[lay.offsets[k - 3]..lay.offsets[k - 2]];
        let len = sk2.len();
        let c = ws.recip[2];
        let tmp = &mut ws.tmp[..len];
        for ((t, &x), &y) in tmp.iter_mut().zip(sk2).zip(&ws.a[..len]) {
            *t = x + y;
        }
        let q = &mut ws.q[row * qs..row * qs + m];
        for ((qrow, srow), &hj) in q.chunks_exact_mut(len).zip(sk1.chunks_exact(len)).zip(h) {
            let f = hj * c;
            for ((qv, &s), &t) in qrow.iter_mut().zip(srow).zip(tmp.iter()) {
                *qv = s + t * f;
            }
        }
    }
    // Levels k-1 down to 2, in place.
    for lev in (2..k).rev() {
        horner(lay, ws, sig, h, lev, lev - 2);
        let (lo, hi) = sig.split_at_mut(lay.offsets[lev - 1]);
        let prev = &lo[lay.offsets[lev - 2]..];
        let cur = &mut hi[..prev.len() * d];
        outer_acc(cur, prev, &ws.a, &mut ws.tmp, h);
    }
    for (s, &x) in sig[..d].iter_mut().zip(h) {
        *s += x;
    }
}

/// Adds the top level of the filled rows of the chunk and empties it.
#[inline(always)]
fn flush<T: Scalar, const WIDTH: u8>(lay: &Layout, ws: &mut Workspace<T>, sig: &mut [T]) {
    let rows = ws.rows;
    if rows == 0 {
        return;
    }
    let d = lay.d;
    let k = lay.depth;
    let m = lay.offsets[k - 1] - lay.offsets[k - 2];
    let top = &mut sig[lay.offsets[k - 1]..];
    // Internal order: top[j*m + w] += sum_t h[t, j] q[t, w]. With AVX-512 or AVX2, a
    // register-blocked kernel (`topgemm`), faster than a general GEMM for these thin shapes
    // (on AVX2, W2 of `cilo bench sig` took 126 ms through `matrixmultiply`, whose packing and
    // per-call buffers cost more than the arithmetic, and 39 ms through the kernel); else
    // `matrixmultiply`.
    if WIDTH == AVX512 {
        // SAFETY: `WIDTH` is `AVX512` only inside `simd::run_avx512`, which runs only on CPUs
        // with avx512f; slice shapes are asserted inside.
        unsafe { T::top_update_simd::<true>(top, m, &ws.q, ws.qs, &ws.h, d, rows) };
    } else if WIDTH == AVX2 {
        // SAFETY: `WIDTH` is `AVX2` only inside `simd::run_avx2`, which runs only on CPUs with
        // avx2 and fma; slice shapes are asserted inside.
        unsafe { T::top_update_simd::<false>(top, m, &ws.q, ws.qs, &ws.h, d, rows) };
    } else {
        T::gemm_acc(d, rows, m, &ws.h, (1, d), &ws.q, (ws.qs, 1), top, (m, 1));
    }
    ws.rows = 0;
}

/// The kernels' widths (of [`run_chunks`] and the lane kernel): no SIMD kernel of its own,
/// AVX2, AVX-512.
pub(crate) const PORTABLE: u8 = 0;
pub(crate) const AVX2: u8 = 1;
pub(crate) const AVX512: u8 = 2;

#[inline(always)]
fn run_chunks<T: Scalar, const WIDTH: u8>(
    lay: &Layout,
    ws: &mut Workspace<T>,
    sig: &mut [T],
    start: &[T],
    points: &[T],
) {
    let d = lay.d;
    let mut prev = start;
    ws.rows = 0;
    for p in points.chunks_exact(d) {
        let r = ws.rows;
        for ((h, &x), &y) in ws.h[r * d..(r + 1) * d].iter_mut().zip(p).zip(prev) {
            *h = x - y;
        }
        step(lay, ws, sig, r);
        ws.rows += 1;
        if ws.rows == ws.chunk {
            flush::<T, WIDTH>(lay, ws, sig);
        }
        prev = p;
    }
    flush::<T, WIDTH>(lay, ws, sig);
}

/// Folds the segments `start -> points[0] -> points[1] -> ...` into `sig`, which is in
/// internal order (all points have dimension `lay.d`; `points` may be empty). Inputs are
/// assumed already validated.
pub(crate) fn extend_internal<T: Scalar>(
    lay: &Layout,
    ws: &mut Workspace<T>,
    sig: &mut [T],
    start: &[T],
    points: &[T],
) {
    let d = lay.d;
    if points.is_empty() {
        return;
    }
    if lay.depth == 1 {
        let last = &points[points.len() - d..];
        for ((s, &x), &y) in sig.iter_mut().zip(last).zip(start) {
            *s += x - y;
        }
        return;
    }
    #[cfg(target_arch = "x86_64")]
    {
        if simd::has_avx512() {
            // SAFETY: the CPU supports every feature `run_avx512` is compiled for.
            unsafe { simd::run_avx512(lay, ws, sig, start, points) };
            return;
        }
        if simd::has_avx2() {
            // SAFETY: the CPU supports every feature `run_avx2` is compiled for.
            unsafe { simd::run_avx2(lay, ws, sig, start, points) };
            return;
        }
    }
    run_chunks::<T, PORTABLE>(lay, ws, sig, start, points);
}

/// [`extend_internal`] on a signature in public order.
pub(crate) fn extend<T: Scalar>(
    lay: &Layout,
    ws: &mut Workspace<T>,
    sig: &mut [T],
    start: &[T],
    points: &[T],
) {
    let mut int = std::mem::take(&mut ws.internal);
    ws.to_internal(sig, &mut int);
    extend_internal(lay, ws, &mut int, start, points);
    ws.to_public(&int, sig);
    ws.internal = int;
}

/// Copies of the kernel compiled for wider SIMD, chosen at run time.
///
/// The code is the same portable Rust as the fallback; compiling it inside a function with
/// `#[target_feature]` lets the compiler vectorise the loops with AVX2 or AVX-512. These
/// functions are `unsafe` only because calling them on a CPU without the features is
/// undefined behaviour; callers check with `is_x86_feature_detected!` first.
#[cfg(target_arch = "x86_64")]
pub(crate) mod simd {
    use super::{run_chunks, Layout, Scalar, Workspace};

    /// True if the CPU has the AVX-512 features used by [`run_avx512`].
    pub(crate) fn has_avx512() -> bool {
        crate::simd_level::allowed() >= 2
            && std::arch::is_x86_feature_detected!("avx512f")
            && std::arch::is_x86_feature_detected!("avx512vl")
            && std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("fma")
    }

    /// True if the CPU has the AVX2 features used by [`run_avx2`].
    pub(crate) fn has_avx2() -> bool {
        crate::simd_level::allowed() >= 1
            && std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("fma")
    }

    /// The kernel compiled with AVX-512.
    ///
    /// # Safety
    /// The CPU must support avx512f, avx512vl, avx2 and fma.
    #[target_feature(enable = "avx512f,avx512vl,avx2,fma")]
    pub(super) unsafe fn run_avx512<T: Scalar>(
        lay: &Layout,
        ws: &mut Workspace<T>,
        sig: &mut [T],
        start: &[T],
        points: &[T],
    ) {
        run_chunks::<T, { super::AVX512 }>(lay, ws, sig, start, points)
    }

    /// The kernel compiled with AVX2.
    ///
    /// # Safety
    /// The CPU must support avx2 and fma.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn run_avx2<T: Scalar>(
        lay: &Layout,
        ws: &mut Workspace<T>,
        sig: &mut [T],
        start: &[T],
        points: &[T],
    ) {
        run_chunks::<T, { super::AVX2 }>(lay, ws, sig, start, points)
    }
}
