//! A batch kernel for small signatures: `N` paths at once, one path per SIMD lane.
//!
//! When the whole signature is small (a few hundred numbers, e.g. `d = 4`, depth 4), the
//! per-segment loops of [`crate::kernel`] are too short to vectorise. Here every signature
//! element is a `[T; N]` holding that element for `N` different paths (`N = 64 / size_of::<T>()`,
//! one 512-bit register), so each Horner step is a loop over full-width vector operations
//! and the state of `N` paths stays in the L1 cache. Every level is updated per segment with
//! Horner's rule (highest level first, in place), in the kernel's internal word order.

use crate::layout::Layout;
use crate::scalar::Scalar;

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

/// Scratch and state for one group of `N` paths.
pub(crate) struct LaneWorkspace<T, const N: usize> {
    perm: Vec<usize>,
    recip: Vec<T>,
    sig: Vec<[T; N]>,
    a: Vec<[T; N]>,
    b: Vec<[T; N]>,
    tmp: Vec<[T; N]>,
    h: Vec<[T; N]>,
    hc: Vec<[T; N]>,
}

impl<T: Scalar, const N: usize> LaneWorkspace<T, N> {
    /// Scratch for the given layout.
    pub(crate) fn new(lay: &Layout) -> Self {
        let m = lay.d.pow((lay.depth - 1) as u32);
        let z = [T::ZERO; N];
        Self {
            perm: crate::kernel::internal_permutation(lay),
            recip: (0..=lay.depth)
                .map(|i| T::from_f64(if i == 0 { 0.0 } else { 1.0 / i as f64 }))
                .collect(),
            sig: vec![z; lay.len()],
            a: vec![z; m],
            b: vec![z; m],
            tmp: vec![z; m],
            h: vec![z; lay.d],
            hc: vec![z; lay.d],
        }
    }
}

#[inline(always)]
fn add<T: Scalar, const N: usize>(x: &[T; N], y: &[T; N]) -> [T; N] {
    let mut o = [T::ZERO; N];
    for l in 0..N {
        o[l] = x[l] + y[l];
    }
    o
}

/// `tmp[w] = s[w] + a[w]`, then `b[j*len + w] = tmp[w] * hc[j]`.
#[inline(always)]
fn outer_into<T: Scalar, const N: usize>(
    b: &mut [[T; N]],
    s: &[[T; N]],
    a: &[[T; N]],
    tmp: &mut [[T; N]],
    hc: &[[T; N]],
) {
    let len = s.len();
    let tmp = &mut tmp[..len];
    for ((t, x), y) in tmp.iter_mut().zip(s).zip(&a[..len]) {
        *t = add(x, y);
    }
    for (row, f) in b.chunks_exact_mut(len).zip(hc) {
        for (o, t) in row.iter_mut().zip(tmp.iter()) {
            for l in 0..N {
                o[l] = t[l] * f[l];
            }
        }
    }
}

/// `tmp[w] = s[w] + a[w]`, then `out[j*len + w] += tmp[w] * h[j]`.
#[inline(always)]
fn outer_acc<T: Scalar, const N: usize>(
    out: &mut [[T; N]],
    s: &[[T; N]],
    a: &[[T; N]],
    tmp: &mut [[T; N]],
    h: &[[T; N]],
) {
    let len = s.len();
    let tmp = &mut tmp[..len];
    for ((t, x), y) in tmp.iter_mut().zip(s).zip(&a[..len]) {
        *t = add(x, y);
    }
    for (row, f) in out.chunks_exact_mut(len).zip(h) {
        for (o, t) in row.iter_mut().zip(tmp.iter()) {
            for l in 0..N {
                o[l] += t[l] * f[l];
            }
        }
    }
}

/// One segment (increments in `ws.h`) for all lanes.
#[inline(always)]
fn step<T: Scalar, const N: usize>(lay: &Layout, ws: &mut LaneWorkspace<T, N>) {
    let d = lay.d;
    let k = lay.depth;
    for m in (2..=k).rev() {
        let c0 = ws.recip[m];
        for (a, h) in ws.a.iter_mut().zip(&ws.h) {
            for l in 0..N {
                a[l] = h[l] * c0;
            }
        }
        for i in 1..=m - 2 {
            let c = ws.recip[m - i];
            for (hc, h) in ws.hc.iter_mut().zip(&ws.h) {
                for l in 0..N {
                    hc[l] = h[l] * c;
                }
            }
            let si = &ws.sig[lay.offsets[i - 1]..lay.offsets[i]];
            let out_len = si.len() * d;
            outer_into(&mut ws.b[..out_len], si, &ws.a, &mut ws.tmp, &ws.hc);
            std::mem::swap(&mut ws.a, &mut ws.b);
        }
        let (lo, hi) = ws.sig.split_at_mut(lay.offsets[m - 1]);
        let prev = &lo[lay.offsets[m - 2]..];
        let cur = &mut hi[..prev.len() * d];
        outer_acc(cur, prev, &ws.a, &mut ws.tmp, &ws.h);
    }
    for (s, h) in ws.sig[..d].iter_mut().zip(&ws.h) {
        for l in 0..N {
            s[l] += h[l];
        }
    }
}

#[inline(always)]
fn run_group_impl<T: Scalar, const N: usize>(
    lay: &Layout,
    ws: &mut LaneWorkspace<T, N>,
    paths: &[&[T]; N],
    n: usize,
) {
    let d = lay.d;
    ws.sig.iter_mut().for_each(|x| *x = [T::ZERO; N]);
    for t in 1..n {
        for j in 0..d {
            let h = &mut ws.h[j];
            for l in 0..N {
                h[l] = paths[l][t * d + j] - paths[l][(t - 1) * d + j];
            }
        }
        step(lay, ws);
    }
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
        if crate::kernel::simd::has_avx512() {
            // SAFETY: the CPU supports every feature `run_group_avx512` is compiled for.
            unsafe { run_group_avx512(lay, ws, paths, n) };
        } else if crate::kernel::simd::has_avx2() {
            // SAFETY: the CPU supports every feature `run_group_avx2` is compiled for.
            unsafe { run_group_avx2(lay, ws, paths, n) };
        } else {
            run_group_impl(lay, ws, paths, n);
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    run_group_impl(lay, ws, paths, n);
    for (l, o) in out.iter_mut().enumerate() {
        for (x, &p) in o.iter_mut().zip(&ws.perm) {
            *x = ws.sig[p][l];
        }
    }
}

/// The lane kernel compiled with AVX-512 (see [`crate::kernel`]'s `simd` module).
///
/// # Safety
/// The CPU must support avx512f, avx512vl, avx2 and fma.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vl,avx2,fma")]
unsafe fn run_group_avx512<T: Scalar, const N: usize>(
    lay: &Layout,
    ws: &mut LaneWorkspace<T, N>,
    paths: &[&[T]; N],
    n: usize,
) {
    run_group_impl(lay, ws, paths, n)
}

/// The lane kernel compiled with AVX2.
///
/// # Safety
/// The CPU must support avx2 and fma.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn run_group_avx2<T: Scalar, const N: usize>(
    lay: &Layout,
    ws: &mut LaneWorkspace<T, N>,
    paths: &[&[T]; N],
    n: usize,
) {
    run_group_impl(lay, ws, paths, n)
}
