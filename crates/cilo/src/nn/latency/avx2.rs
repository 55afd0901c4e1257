//! The predictor's panel kernels for CPUs with AVX2 + FMA (+ F16C) but no AVX-512.
//!
//! A panel's 16-lane "register" is two ymm registers here, and at most four of them (eight
//! accumulators) are summed per pass over the inputs, so wide panels take two passes. Each
//! output is still one fused multiply-add chain over the inputs in order, so the f32 and f16
//! forms give the AVX-512 forms' bits; the int8 form's sums are exact integers, so it gives the
//! same bits as the VNNI and portable forms.

use std::arch::x86_64::*;

/// Registers (of 16 lanes) summed in one pass.
const GROUP: usize = 4;

/// Whether the CPU runs these kernels (AVX2, FMA and F16C).
pub(super) fn runs_here() -> bool {
    static OK: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *OK.get_or_init(|| {
        std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("fma")
            && std::arch::is_x86_feature_detected!("f16c")
    })
}

/// Runs `$body!(R, r0)` over groups of at most [`GROUP`] registers of a `$regs`-register panel,
/// `r0` being the group's first register.
macro_rules! by_groups {
    ($regs:expr, $body:ident) => {{
        let mut r0 = 0;
        while r0 < $regs {
            match ($regs - r0).min(GROUP) {
                1 => $body!(1, r0),
                2 => $body!(2, r0),
                3 => $body!(3, r0),
                _ => $body!(4, r0),
            }
            r0 += GROUP;
        }
    }};
}

/// Sums `2 R` ymm accumulators over all inputs; `load(p, h)` gives half-register `h` (8 lanes,
/// `h < 2 R`) of input `p` within the group.
#[inline(always)]
unsafe fn group<const R: usize>(x: &[f32], dst: *mut f32, load: impl Fn(usize, usize) -> __m256) {
    let mut acc = [[_mm256_setzero_ps(); 2]; R];
    for (p, &xp) in x.iter().enumerate() {
        let xb = _mm256_set1_ps(xp);
        for (r, a) in acc.iter_mut().enumerate() {
            a[0] = _mm256_fmadd_ps(xb, load(p, 2 * r), a[0]);
            a[1] = _mm256_fmadd_ps(xb, load(p, 2 * r + 1), a[1]);
        }
    }
    for (r, a) in acc.iter().enumerate() {
        _mm256_storeu_ps(dst.add(r * 16), a[0]);
        _mm256_storeu_ps(dst.add(r * 16 + 8), a[1]);
    }
}

/// Runs [`group`] over a panel's register groups, `widen(ptr)` reading 8 weights as f32.
#[inline(always)]
unsafe fn panel<W>(
    w: &[W],
    x: &[f32],
    regs: usize,
    dst: *mut f32,
    widen: impl Fn(*const W) -> __m256 + Copy,
) {
    debug_assert!(w.len() >= x.len() * regs * 16);
    let stride = regs * 16;
    macro_rules! go {
        ($r:literal, $r0:expr) => {{
            let wp = w.as_ptr().add($r0 * 16);
            group::<$r>(x, dst.add($r0 * 16), |p, h| {
                widen(wp.add(p * stride + h * 8))
            })
        }};
    }
    by_groups!(regs, go)
}

/// [`super::kernels::panel_f32`].
///
/// # Safety
/// [`runs_here`]; sizes as [`super::kernels::panel_f32`].
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn panel_f32(w: &[f32], x: &[f32], regs: usize, dst: *mut f32) {
    panel(w, x, regs, dst, |p| _mm256_loadu_ps(p))
}

/// [`super::kernels::panel_f16`].
///
/// # Safety
/// [`runs_here`]; sizes as [`super::kernels::panel_f16`].
#[target_feature(enable = "avx2,fma,f16c")]
pub(super) unsafe fn panel_f16(w: &[u16], x: &[f32], regs: usize, dst: *mut f32) {
    panel(w, x, regs, dst, |p| {
        _mm256_cvtph_ps(_mm_loadu_si128(p as *const __m128i))
    })
}

/// [`super::kernels::panel_bf16`]: each weight word holds input `2q` in its high half and `2q + 1` in
/// its low half.
///
/// # Safety
/// [`runs_here`]; sizes as [`super::kernels::panel_bf16`].
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn panel_bf16(w: &[u32], x: &[f32], regs: usize, dst: *mut f32) {
    debug_assert!(w.len() >= x.len().div_ceil(2) * regs * 16);
    let stride = regs * 16;
    macro_rules! go {
        ($r:literal, $r0:expr) => {
            pairs::<$r>(w.as_ptr().add($r0 * 16), x, stride, dst.add($r0 * 16))
        };
    }
    by_groups!(regs, go)
}

#[inline(always)]
unsafe fn pairs<const R: usize>(w: *const u32, x: &[f32], stride: usize, dst: *mut f32) {
    let hi = _mm256_set1_epi32(0xFFFF_0000u32 as i32);
    let mut acc = [[_mm256_setzero_ps(); 2]; R];
    let full = x.len() / 2;
    macro_rules! word {
        ($q:expr, $h:expr) => {
            _mm256_loadu_si256(w.add($q * stride + $h * 8) as *const __m256i)
        };
    }
    for q in 0..full {
        let xa = _mm256_set1_ps(*x.get_unchecked(2 * q));
        let xb = _mm256_set1_ps(*x.get_unchecked(2 * q + 1));
        for (r, a) in acc.iter_mut().enumerate() {
            for (h, ah) in a.iter_mut().enumerate() {
                let v = word!(q, 2 * r + h);
                let wa = _mm256_castsi256_ps(_mm256_and_si256(v, hi));
                let wb = _mm256_castsi256_ps(_mm256_slli_epi32::<16>(v));
                *ah = _mm256_fmadd_ps(xb, wb, _mm256_fmadd_ps(xa, wa, *ah));
            }
        }
    }
    if !x.len().is_multiple_of(2) {
        let xa = _mm256_set1_ps(x[x.len() - 1]);
        for (r, a) in acc.iter_mut().enumerate() {
            for (h, ah) in a.iter_mut().enumerate() {
                let wa = _mm256_castsi256_ps(_mm256_and_si256(word!(full, 2 * r + h), hi));
                *ah = _mm256_fmadd_ps(xa, wa, *ah);
            }
        }
    }
    for (r, a) in acc.iter().enumerate() {
        _mm256_storeu_ps(dst.add(r * 16), a[0]);
        _mm256_storeu_ps(dst.add(r * 16 + 8), a[1]);
    }
}

/// [`super::kernels::panel_int8`]: the weight bytes widened to i16 and multiplied by the input bytes in
/// pairs (`vpmaddwd`, exact in i32), the two pair sums of each output added at the end.
///
/// # Safety
/// [`runs_here`]; sizes as [`super::kernels::panel_int8`].
#[target_feature(enable = "avx2")]
pub(super) unsafe fn panel_int8(
    w: &[u32],
    xq: &[u32],
    rescale: &super::kernels::Rescale<'_>,
    regs: usize,
    dst: *mut f32,
) {
    let stride = regs * 16;
    macro_rules! go {
        ($r:literal, $r0:expr) => {
            int8::<$r>(w.as_ptr(), xq, rescale, stride, $r0, dst)
        };
    }
    by_groups!(regs, go)
}

#[inline(always)]
unsafe fn int8<const R: usize>(
    w: *const u32,
    xq: &[u32],
    rescale: &super::kernels::Rescale<'_>,
    stride: usize,
    r0: usize,
    dst: *mut f32,
) {
    // acc[r][q]: outputs 4q..4q+4 of register r, two partial sums each (lanes 2o, 2o + 1).
    let mut acc = [[_mm256_setzero_si256(); 4]; R];
    for (g, &xg) in xq.iter().enumerate() {
        // The four input bytes as i16, repeated for four outputs.
        let xb = _mm256_cvtepu8_epi16(_mm_set1_epi32(xg as i32));
        for (r, a) in acc.iter_mut().enumerate() {
            let base = w.add(g * stride + (r0 + r) * 16);
            for (q, aq) in a.iter_mut().enumerate() {
                let v = _mm_loadu_si128(base.add(4 * q) as *const __m128i);
                let wv = _mm256_cvtepi8_epi16(v);
                *aq = _mm256_add_epi32(*aq, _mm256_madd_epi16(xb, wv));
            }
        }
    }
    let sx = _mm256_set1_ps(rescale.input_scale);
    for (r, a) in acc.iter().enumerate() {
        let c0 = (r0 + r) * 16;
        for half in 0..2 {
            // hadd of (outputs 0..4) and (4..8) gives [0 1 4 5 | 2 3 6 7]; the permute orders it.
            let s = _mm256_hadd_epi32(a[2 * half], a[2 * half + 1]);
            let s = _mm256_permute4x64_epi64::<0b11_01_10_00>(s);
            let c = c0 + 8 * half;
            let off = _mm256_loadu_si256(rescale.offset_sum.as_ptr().add(c) as *const __m256i);
            let d = _mm256_cvtepi32_ps(_mm256_sub_epi32(s, off));
            let sc = _mm256_mul_ps(_mm256_loadu_ps(rescale.scale.as_ptr().add(c)), sx);
            _mm256_storeu_ps(dst.add(c), _mm256_mul_ps(d, sc));
        }
    }
}
