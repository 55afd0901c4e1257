//! An AVX-512 `f32` matrix product (BLIS-style: packed panels, a 12x32 register tile).
//!
//! The `gemm` crate only enables its AVX-512 kernels behind a nightly-only feature, so on a
//! stable toolchain it runs AVX2 (8-wide) kernels. This kernel uses the 16-wide registers
//! through `std::arch` (stable since Rust 1.89) and is selected at run time when the CPU has
//! AVX-512F; [`super::matmul`] falls back to `gemm` otherwise. Arithmetic is plain f32 FMA.

#![cfg(target_arch = "x86_64")]

use rayon::prelude::*;
use std::arch::x86_64::*;

const MR: usize = 12;
const NR: usize = 32;
const KC: usize = 256;
const MC: usize = 96;

/// Largest B-panel buffer (in `f32`s, 4 MiB) a thread keeps for its next product.
const KEEP_PACK_ELEMS: usize = 1 << 20;

thread_local! {
    /// The B-panel buffer of this thread's last [`gemm`], reused by the next one. A training
    /// step makes thousands of products, and a buffer allocated anew each time is a fresh
    /// mapping under the `cilo` binary's allocator settings (every block of 128 KiB or more),
    /// whose pages fault in one by one: on a Hopper iteration of `cilo bench iteration` that
    /// was three quarters of its 900,000 page faults. Products that need a larger one (D's
    /// first layer) allocate their own and free it after use, so that none outlives its product.
    static B_PACK: std::cell::RefCell<Vec<f32>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// Whether this CPU can run the kernel (and `CILO_NN_NO_AVX512` is not set, which forces the
/// `gemm` crate path for comparisons).
pub fn available() -> bool {
    static OK: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *OK.get_or_init(|| {
        std::arch::is_x86_feature_detected!("avx512f")
            && std::env::var_os("CILO_NN_NO_AVX512").is_none()
    })
}

/// A strided read-only matrix view: element `(i, j)` at `ptr[i * rs + j * cs]`.
#[derive(Clone, Copy)]
pub struct View<'a> {
    /// Data.
    pub data: &'a [f32],
    /// Row stride.
    pub rs: usize,
    /// Column stride.
    pub cs: usize,
}

impl View<'_> {
    #[inline(always)]
    fn at(&self, i: usize, j: usize) -> f32 {
        self.data[i * self.rs + j * self.cs]
    }
}

fn pack_b(b: View, pc: usize, kc: usize, n: usize, out: &mut Vec<f32>) {
    let panels = n.div_ceil(NR);
    let len = panels * kc * NR;
    // Exactly the size needed, so a buffer [`gemm`] keeps stays within its limit.
    out.reserve_exact(len.saturating_sub(out.len()));
    out.resize(len, 0.0);
    out.par_chunks_mut(kc * NR)
        .enumerate()
        .for_each(|(jp, dst)| {
            let j0 = jp * NR;
            let nr = NR.min(n - j0);
            if nr < NR {
                for d in dst.chunks_exact_mut(NR) {
                    d[nr..].fill(0.0);
                }
            }
            if b.cs == 1 {
                for p in 0..kc {
                    let row = (pc + p) * b.rs + j0;
                    dst[p * NR..p * NR + nr].copy_from_slice(&b.data[row..row + nr]);
                }
            } else if b.rs == 1 {
                // B stored transposed (a weight matrix `n x k`): row j is contiguous along p.
                for j in 0..nr {
                    let start = (j0 + j) * b.cs + pc;
                    let src = &b.data[start..start + kc];
                    for (d, v) in dst.chunks_exact_mut(NR).zip(src) {
                        d[j] = *v;
                    }
                }
            } else {
                for j in 0..nr {
                    for p in 0..kc {
                        dst[p * NR + j] = b.at(pc + p, j0 + j);
                    }
                }
            }
        });
}

fn pack_a(a: View, i0: usize, mc: usize, pc: usize, kc: usize, out: &mut [f32]) {
    let panels = mc.div_ceil(MR);
    for ip in 0..panels {
        let r0 = i0 + ip * MR;
        let mr = MR.min(i0 + mc - r0);
        let dst = &mut out[ip * kc * MR..(ip + 1) * kc * MR];
        if a.cs == 1 && mr == MR {
            // Twelve contiguous row streams, written out k-major (sequential stores).
            let rows: [&[f32]; MR] =
                std::array::from_fn(|r| &a.data[(r0 + r) * a.rs + pc..(r0 + r) * a.rs + pc + kc]);
            for (p, d) in dst.chunks_exact_mut(MR).enumerate() {
                for (r, v) in d.iter_mut().enumerate() {
                    *v = rows[r][p];
                }
            }
        } else if a.cs == 1 {
            for r in 0..MR {
                if r < mr {
                    let row = &a.data[(r0 + r) * a.rs + pc..(r0 + r) * a.rs + pc + kc];
                    for (p, v) in row.iter().enumerate() {
                        dst[p * MR + r] = *v;
                    }
                } else {
                    for p in 0..kc {
                        dst[p * MR + r] = 0.0;
                    }
                }
            }
        } else if a.rs == 1 {
            // A stored transposed: the MR values of one p are contiguous.
            for (p, d) in dst.chunks_exact_mut(MR).enumerate() {
                let src = (pc + p) * a.cs + r0;
                d[..mr].copy_from_slice(&a.data[src..src + mr]);
                d[mr..].fill(0.0);
            }
        } else {
            for p in 0..kc {
                let src = (pc + p) * a.cs;
                for r in 0..MR {
                    dst[p * MR + r] = if r < mr {
                        a.data[(r0 + r) * a.rs + src]
                    } else {
                        0.0
                    };
                }
            }
        }
    }
}

/// `C[mr x nr] (=|+=) scale * Apanel * Bpanel`.
///
/// # Safety
/// AVX-512F must be available; `pa` holds `kc * MR`, `pb` `kc * NR` values; `c` points to an
/// `mr x nr` block with row stride `ldc` (`mr <= MR`, `nr <= NR`).
#[target_feature(enable = "avx512f")]
#[allow(clippy::too_many_arguments)]
unsafe fn kernel(
    kc: usize,
    pa: *const f32,
    pb: *const f32,
    c: *mut f32,
    ldc: usize,
    mr: usize,
    nr: usize,
    scale: f32,
    load_c: bool,
) {
    let mut acc = [[_mm512_setzero_ps(); 2]; MR];
    let mut pa = pa;
    let mut pb = pb;
    for _ in 0..kc {
        let b0 = _mm512_loadu_ps(pb);
        let b1 = _mm512_loadu_ps(pb.add(16));
        macro_rules! row {
            ($r:expr) => {
                let a = _mm512_set1_ps(*pa.add($r));
                acc[$r][0] = _mm512_fmadd_ps(a, b0, acc[$r][0]);
                acc[$r][1] = _mm512_fmadd_ps(a, b1, acc[$r][1]);
            };
        }
        row!(0);
        row!(1);
        row!(2);
        row!(3);
        row!(4);
        row!(5);
        row!(6);
        row!(7);
        row!(8);
        row!(9);
        row!(10);
        row!(11);
        pa = pa.add(MR);
        pb = pb.add(NR);
    }
    let s = _mm512_set1_ps(scale);
    let m0: __mmask16 = if nr >= 16 {
        0xffff
    } else {
        ((1u32 << nr) - 1) as __mmask16
    };
    let m1: __mmask16 = if nr >= 32 {
        0xffff
    } else if nr > 16 {
        ((1u32 << (nr - 16)) - 1) as __mmask16
    } else {
        0
    };
    for (r, accr) in acc.iter().enumerate().take(mr) {
        let cp = c.add(r * ldc);
        let mut v0 = _mm512_mul_ps(accr[0], s);
        let mut v1 = _mm512_mul_ps(accr[1], s);
        if load_c {
            v0 = _mm512_add_ps(v0, _mm512_maskz_loadu_ps(m0, cp));
            v1 = _mm512_add_ps(v1, _mm512_maskz_loadu_ps(m1, cp.add(16)));
        }
        _mm512_mask_storeu_ps(cp, m0, v0);
        _mm512_mask_storeu_ps(cp.add(16), m1, v1);
    }
}

/// Dot products for a few rows: `c[i, j] = scale * sum_p a[i, p] * b[j, p] (+ c)`, with `a`
/// (`m x k`) and `b` (`n x k`) both contiguous along `p`. Streams `b` once; parallel over `j`.
#[target_feature(enable = "avx512f")]
unsafe fn dot_rows(a: &[f32], b: &[f32], k: usize, m: usize, j: usize, out: &mut [f32]) {
    let brow = &b[j * k..(j + 1) * k];
    for i in 0..m {
        let arow = &a[i * k..(i + 1) * k];
        let mut s0 = _mm512_setzero_ps();
        let mut s1 = _mm512_setzero_ps();
        let mut s2 = _mm512_setzero_ps();
        let mut s3 = _mm512_setzero_ps();
        let mut p = 0;
        while p + 64 <= k {
            let ap = arow.as_ptr().add(p);
            let bp = brow.as_ptr().add(p);
            s0 = _mm512_fmadd_ps(_mm512_loadu_ps(ap), _mm512_loadu_ps(bp), s0);
            s1 = _mm512_fmadd_ps(_mm512_loadu_ps(ap.add(16)), _mm512_loadu_ps(bp.add(16)), s1);
            s2 = _mm512_fmadd_ps(_mm512_loadu_ps(ap.add(32)), _mm512_loadu_ps(bp.add(32)), s2);
            s3 = _mm512_fmadd_ps(_mm512_loadu_ps(ap.add(48)), _mm512_loadu_ps(bp.add(48)), s3);
            p += 64;
        }
        while p + 16 <= k {
            s0 = _mm512_fmadd_ps(
                _mm512_loadu_ps(arow.as_ptr().add(p)),
                _mm512_loadu_ps(brow.as_ptr().add(p)),
                s0,
            );
            p += 16;
        }
        if p < k {
            let mask = ((1u32 << (k - p)) - 1) as __mmask16;
            s1 = _mm512_fmadd_ps(
                _mm512_maskz_loadu_ps(mask, arow.as_ptr().add(p)),
                _mm512_maskz_loadu_ps(mask, brow.as_ptr().add(p)),
                s1,
            );
        }
        let s = _mm512_add_ps(_mm512_add_ps(s0, s1), _mm512_add_ps(s2, s3));
        out[i] = _mm512_reduce_add_ps(s);
    }
}

/// `c = scale * a * bt^T (+ c)` for small `m`: `a` is `m x k`, `bt` is `n x k`, both row-major.
#[allow(clippy::too_many_arguments)]
pub fn small_m_abt(
    c: &mut [f32],
    a: &[f32],
    bt: &[f32],
    m: usize,
    n: usize,
    k: usize,
    scale: f32,
    accumulate: bool,
) {
    assert!(available() && m <= 16 && a.len() >= m * k && bt.len() >= n * k && c.len() >= m * n);
    let body = |j: usize, tmp: &mut [f32; 16]| {
        // SAFETY: AVX-512F checked above; indices are within the asserted lengths.
        unsafe { dot_rows(a, bt, k, m, j, &mut tmp[..m]) };
    };
    let mut cols = vec![0.0f32; n * m];
    let threads = rayon::current_num_threads();
    let per = if n * k >= 1 << 16 && threads > 1 {
        n.div_ceil(threads)
    } else {
        n
    };
    let run = |(ci, chunk): (usize, &mut [f32])| {
        let mut tmp = [0.0f32; 16];
        for (jj, o) in chunk.chunks_mut(m).enumerate() {
            body(ci * per + jj, &mut tmp);
            o.copy_from_slice(&tmp[..m]);
        }
    };
    if per < n {
        cols.par_chunks_mut(per * m).enumerate().for_each(run);
    } else {
        run((0, &mut cols[..]));
    }
    for i in 0..m {
        for j in 0..n {
            let v = scale * cols[j * m + i];
            let d = &mut c[i * n + j];
            *d = if accumulate { *d + v } else { v };
        }
    }
}

/// `C (m x n, row-major, contiguous) = scale * A * B (+ C)` for strided `A` (`m x k`) and
/// `B` (`k x n`).
#[allow(clippy::too_many_arguments)]
pub fn gemm(
    c: &mut [f32],
    a: View,
    b: View,
    m: usize,
    n: usize,
    k: usize,
    scale: f32,
    accumulate: bool,
) {
    assert!(available() && c.len() >= m * n);
    if m == 0 || n == 0 {
        return;
    }
    // Its largest block (the first) decides whether the product may use the thread's kept
    // buffer: one over the limit allocates its own, so the kept one survives it. The kept
    // buffer is taken out of the slot for the call (a product nested in this one on the same
    // thread, through rayon's work stealing, finds the slot empty and allocates its own).
    let keep = n.div_ceil(NR) * KC.min(k) * NR <= KEEP_PACK_ELEMS;
    let mut bpack = if keep {
        B_PACK.with(|slot| std::mem::take(&mut *slot.borrow_mut()))
    } else {
        Vec::new()
    };
    let mut pc = 0;
    while pc < k {
        let kc = KC.min(k - pc);
        pack_b(b, pc, kc, n, &mut bpack);
        let load_c = accumulate || pc > 0;
        let bp = &bpack;
        let task = |(bi, cblk): (usize, &mut [f32]), apack: &mut Vec<f32>| {
            let i0 = bi * MC;
            let mc = cblk.len() / n;
            apack.resize(MC.div_ceil(MR) * MR * kc, 0.0);
            pack_a(a, i0, mc, pc, kc, apack);
            for ip in 0..mc.div_ceil(MR) {
                let mr = MR.min(mc - ip * MR);
                for jp in 0..n.div_ceil(NR) {
                    let nr = NR.min(n - jp * NR);
                    // SAFETY: AVX-512F checked; the packed panels have kc*MR / kc*NR values and
                    // the C block (mr x nr at row ip*MR, column jp*NR) lies inside `cblk`.
                    unsafe {
                        kernel(
                            kc,
                            apack.as_ptr().add(ip * kc * MR),
                            bp.as_ptr().add(jp * kc * NR),
                            cblk.as_mut_ptr().add(ip * MR * n + jp * NR),
                            n,
                            mr,
                            nr,
                            scale,
                            load_c,
                        );
                    }
                }
            }
        };
        let blocks = m.div_ceil(MC);
        if blocks > 1 && rayon::current_num_threads() > 1 && m * n * kc >= 1 << 18 {
            c[..m * n]
                .par_chunks_mut(MC * n)
                .enumerate()
                .for_each_init(Vec::new, |ap, x| task(x, ap));
        } else {
            let mut ap = Vec::new();
            for x in c[..m * n].chunks_mut(MC * n).enumerate() {
                task(x, &mut ap);
            }
        }
        pc += kc;
    }
    if k == 0 && !accumulate {
        c[..m * n].fill(0.0);
    }
    if keep {
        B_PACK.with(|slot| {
            let mut kept = slot.borrow_mut();
            if bpack.capacity() > kept.capacity() {
                *kept = bpack;
            }
        });
    }
}

/// A weight matrix packed once into the kernel's B-panel layout (for repeated inference).
#[derive(Clone, Debug)]
pub struct PackedB {
    k: usize,
    n: usize,
    data: Vec<f32>,
}

impl PackedB {
    /// Packs `B = bt^T` where `bt` is `n x k` row-major (a PyTorch weight `[out, in]`).
    pub fn from_transposed(bt: &[f32], n: usize, k: usize) -> Self {
        let panels = n.div_ceil(NR);
        let mut data = Vec::with_capacity(k * panels * NR);
        let view = View {
            data: bt,
            rs: 1,
            cs: k,
        };
        let mut pc = 0;
        let mut tmp = Vec::new();
        while pc < k {
            let kc = KC.min(k - pc);
            pack_b(view, pc, kc, n, &mut tmp);
            data.extend_from_slice(&tmp);
            pc += kc;
        }
        PackedB { k, n, data }
    }
}

struct SendPtr(*mut f32);
// SAFETY: used only to hand disjoint column ranges of one output matrix to rayon tasks.
unsafe impl Send for SendPtr {}
unsafe impl Sync for SendPtr {}

/// `C (m x n) = scale * A (m x k, row-major) * B (+ C)` with a pre-packed `B`.
/// Small `m` splits the columns across threads; large `m` splits the rows.
pub fn gemm_packed(c: &mut [f32], a: &[f32], b: &PackedB, m: usize, scale: f32, accumulate: bool) {
    let (n, k) = (b.n, b.k);
    assert!(available() && c.len() >= m * n && a.len() >= m * k);
    if m == 0 || n == 0 {
        return;
    }
    let panels = n.div_ceil(NR);
    let threads = rayon::current_num_threads();
    let av = View {
        data: a,
        rs: k,
        cs: 1,
    };
    // Runs rows i0..i0+mc and panels jp0..jp1 over every K block.
    let run =
        |i0: usize, mc: usize, jp0: usize, jp1: usize, cptr: *mut f32, apack: &mut Vec<f32>| {
            let mut pc = 0;
            while pc < k {
                let kc = KC.min(k - pc);
                let bblock = &b.data[pc * panels * NR..(pc + kc) * panels * NR];
                apack.resize(MC.div_ceil(MR) * MR * kc, 0.0);
                pack_a(av, i0, mc, pc, kc, apack);
                let load_c = accumulate || pc > 0;
                for ip in 0..mc.div_ceil(MR) {
                    let mr = MR.min(mc - ip * MR);
                    for jp in jp0..jp1 {
                        let nr = NR.min(n - jp * NR);
                        // SAFETY: AVX-512F checked; panels hold kc*MR / kc*NR values; the C block
                        // (rows i0+ip*MR.., columns jp*NR..) is inside `c` and owned by this task.
                        unsafe {
                            kernel(
                                kc,
                                apack.as_ptr().add(ip * kc * MR),
                                bblock.as_ptr().add(jp * kc * NR),
                                cptr.add((i0 + ip * MR) * n + jp * NR),
                                n,
                                mr,
                                nr,
                                scale,
                                load_c,
                            );
                        }
                    }
                }
                pc += kc;
            }
        };
    let cptr = SendPtr(c.as_mut_ptr());
    let big = m * n * k >= 1 << 18 && threads > 1;
    if m <= MC {
        let groups = if big { threads.min(panels) } else { 1 };
        let per = panels.div_ceil(groups);
        let cp = &cptr;
        let task = move |g: usize| {
            let mut ap = Vec::new();
            let (jp0, jp1) = (g * per, ((g + 1) * per).min(panels));
            if jp0 < jp1 {
                run(0, m, jp0, jp1, cp.0, &mut ap);
            }
        };
        if groups > 1 {
            (0..groups).into_par_iter().for_each(task);
        } else {
            task(0);
        }
    } else {
        let blocks = m.div_ceil(MC);
        let cp = &cptr;
        let task = move |bi: usize, ap: &mut Vec<f32>| {
            let i0 = bi * MC;
            run(i0, MC.min(m - i0), 0, panels, cp.0, ap);
        };
        if big {
            (0..blocks)
                .into_par_iter()
                .for_each_init(Vec::new, |ap, bi| task(bi, ap));
        } else {
            let mut ap = Vec::new();
            for bi in 0..blocks {
                task(bi, &mut ap);
            }
        }
    }
}
