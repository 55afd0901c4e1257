//! The predictor's arithmetic on one panel: AVX-512 kernels, AVX2 ones (`avx2.rs`) and their
//! portable forms.
//!
//! Every kernel computes `dst[c] = sum_p x[p] w[c, p]` for the `regs * 16` outputs of one panel
//! (see [`super::pack`] for the layouts). The AVX2 forms run where AVX-512 is missing or
//! switched off (`CILO_NN_NO_AVX512`), and give the AVX-512 forms' bits; the portable forms run
//! without AVX2 (or with `CILO_NN_PORTABLE` set). For int8 all three give the same bits.

#[cfg(target_arch = "x86_64")]
use super::avx2;
use super::LANES;
use crate::nn::sgemm;

/// Whether the AVX2 forms run: AVX-512 is not used, the CPU has AVX2, FMA and F16C, and
/// `CILO_NN_PORTABLE` is not set.
fn use_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        static OK: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
        *OK.get_or_init(|| {
            !sgemm::available()
                && avx2::runs_here()
                && std::env::var_os("CILO_NN_PORTABLE").is_none()
        })
    }
    #[cfg(not(target_arch = "x86_64"))]
    false
}

/// One panel of f32 weights: `dst[c] = sum_p x[p] w[p * regs * 16 + c]` for `c < regs * 16`.
///
/// # Safety
/// `w` holds `x.len() * regs * 16` values and `dst` has room for `regs * 16`.
pub(super) unsafe fn panel_f32(w: &[f32], x: &[f32], regs: usize, dst: *mut f32) {
    #[cfg(target_arch = "x86_64")]
    if sgemm::available() {
        return simd::panel_f32(w, x, regs, dst);
    }
    #[cfg(target_arch = "x86_64")]
    if use_avx2() {
        return avx2::panel_f32(w, x, regs, dst);
    }
    panel_portable(w, x, regs, dst, |v| v);
}

/// [`panel_f32`] with f16 weights.
///
/// # Safety
/// As [`panel_f32`].
pub(super) unsafe fn panel_f16(w: &[u16], x: &[f32], regs: usize, dst: *mut f32) {
    #[cfg(target_arch = "x86_64")]
    if sgemm::available() {
        return simd::panel_f16(w, x, regs, dst);
    }
    #[cfg(target_arch = "x86_64")]
    if use_avx2() {
        return avx2::panel_f16(w, x, regs, dst);
    }
    panel_portable(w, x, regs, dst, |v| half::f16::from_bits(v).to_f32());
}

/// The portable form of [`panel_f32`] and [`panel_f16`], with `widen` turning a stored weight
/// into f32.
///
/// # Safety
/// As [`panel_f32`].
unsafe fn panel_portable<W: Copy>(
    w: &[W],
    x: &[f32],
    regs: usize,
    dst: *mut f32,
    widen: impl Fn(W) -> f32,
) {
    let stride = regs * LANES;
    let out = std::slice::from_raw_parts_mut(dst, stride);
    out.fill(0.0);
    for (p, &xp) in x.iter().enumerate() {
        for (o, &wv) in out.iter_mut().zip(&w[p * stride..(p + 1) * stride]) {
            *o += xp * widen(wv);
        }
    }
}

/// [`panel_f32`] with bf16 weights in pairs of inputs (see [`Weights::Bf16`]).
///
/// # Safety
/// `w` holds `x.len().div_ceil(2) * regs * 16` values and `dst` has room for `regs * 16`.
pub(super) unsafe fn panel_bf16(w: &[u32], x: &[f32], regs: usize, dst: *mut f32) {
    #[cfg(target_arch = "x86_64")]
    if sgemm::available() {
        return simd::panel_bf16(w, x, regs, dst);
    }
    #[cfg(target_arch = "x86_64")]
    if use_avx2() {
        return avx2::panel_bf16(w, x, regs, dst);
    }
    panel_bf16_portable(w, x, regs, dst);
}

/// [`panel_bf16`] without SIMD.
///
/// # Safety
/// As [`panel_bf16`].
unsafe fn panel_bf16_portable(w: &[u32], x: &[f32], regs: usize, dst: *mut f32) {
    let stride = regs * LANES;
    let out = std::slice::from_raw_parts_mut(dst, stride);
    out.fill(0.0);
    for (q, xs) in x.chunks(2).enumerate() {
        for (o, &wv) in out.iter_mut().zip(&w[q * stride..(q + 1) * stride]) {
            *o += xs[0] * f32::from_bits(wv & 0xFFFF_0000);
            if let Some(&x1) = xs.get(1) {
                *o += x1 * f32::from_bits(wv << 16);
            }
        }
    }
}

/// What turns an int8 panel's integer sums into outputs: `dst[c] = (acc[c] - offset_sum[c]) *
/// (scale[c] * input_scale)`.
pub(super) struct Rescale<'a> {
    /// Per output, from the panel's first: the weight row's scale.
    pub(super) scale: &'a [f32],
    /// Per output: `128 * sum_p q[c, p]`.
    pub(super) offset_sum: &'a [i32],
    /// The input's scale, from [`quantise`].
    pub(super) input_scale: f32,
}

/// Whether the int8 kernel can use AVX512_VNNI.
fn vnni() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        static OK: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
        *OK.get_or_init(|| sgemm::available() && std::arch::is_x86_feature_detected!("avx512vnni"))
    }
    #[cfg(not(target_arch = "x86_64"))]
    false
}

/// Quantises `x` to unsigned bytes with one scale for the whole input (dynamic quantisation):
/// `s = max |x| / 127`, byte `round(x / s) + 128` (in 1..=255, ties to even), four to a `u32`
/// (input `4g` in the low byte), padded with 128 (zero). Returns `s`. `x` must be finite and
/// `out` hold `x.len().div_ceil(4)` values.
pub(super) fn quantise(x: &[f32], out: &mut [u32]) -> f32 {
    let groups = &mut out[..x.len().div_ceil(4)];
    #[cfg(target_arch = "x86_64")]
    if sgemm::available() {
        // SAFETY: AVX-512F is present; the sizes are as documented.
        return unsafe { simd::quantise(x, groups) };
    }
    quantise_portable(x, groups)
}

/// [`quantise`] without SIMD.
fn quantise_portable(x: &[f32], groups: &mut [u32]) -> f32 {
    let max = x.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    let inv = if max > 0.0 { 127.0 / max } else { 0.0 };
    for (g, chunk) in groups.iter_mut().zip(x.chunks(4)) {
        let mut v = 0x8080_8080u32;
        for (k, &xi) in chunk.iter().enumerate() {
            let b = ((xi * inv).round_ties_even() as i32 + 128) as u32;
            v = (v & !(0xFF << (8 * k))) | b << (8 * k);
        }
        *g = v;
    }
    max / 127.0
}

/// One panel of int8 weights on quantised inputs: integer sums, then [`Rescale`].
///
/// # Safety
/// `w` holds `xq.len() * regs * 16` values, `rescale`'s slices `regs * 16`, and `dst` has room
/// for `regs * 16`.
pub(super) unsafe fn panel_int8(
    w: &[u32],
    xq: &[u32],
    rescale: Rescale<'_>,
    regs: usize,
    dst: *mut f32,
) {
    let stride = regs * LANES;
    debug_assert!(w.len() >= xq.len() * stride);
    debug_assert!(rescale.scale.len() >= stride && rescale.offset_sum.len() >= stride);
    #[cfg(target_arch = "x86_64")]
    if vnni() {
        return simd::panel_int8(w, xq, &rescale, regs, dst);
    }
    #[cfg(target_arch = "x86_64")]
    if use_avx2() {
        return avx2::panel_int8(w, xq, &rescale, regs, dst);
    }
    panel_int8_portable(w, xq, &rescale, regs, dst);
}

/// [`panel_int8`] without SIMD.
///
/// # Safety
/// As [`panel_int8`].
unsafe fn panel_int8_portable(
    w: &[u32],
    xq: &[u32],
    rescale: &Rescale<'_>,
    regs: usize,
    dst: *mut f32,
) {
    let stride = regs * LANES;
    let out = std::slice::from_raw_parts_mut(dst, stride);
    for (c, o) in out.iter_mut().enumerate() {
        let mut acc = 0i32;
        for (g, &xg) in xq.iter().enumerate() {
            let wg = w[g * stride + c];
            for k in 0..4 {
                let xb = (xg >> (8 * k)) & 0xFF;
                let wb = ((wg >> (8 * k)) & 0xFF) as u8 as i8;
                acc += xb as i32 * i32::from(wb);
            }
        }
        let d = acc - rescale.offset_sum[c];
        *o = d as f32 * (rescale.scale[c] * rescale.input_scale);
    }
}

#[cfg(target_arch = "x86_64")]
mod simd {
    use std::arch::x86_64::*;

    /// Accumulates `R` registers over all inputs; `load(p, r)` gives register `r` of input `p`.
    #[inline(always)]
    unsafe fn panel<const R: usize>(
        x: &[f32],
        dst: *mut f32,
        load: impl Fn(usize, usize) -> __m512,
    ) {
        let mut acc = [_mm512_setzero_ps(); R];
        for (p, &xp) in x.iter().enumerate() {
            let xb = _mm512_set1_ps(xp);
            for (r, a) in acc.iter_mut().enumerate() {
                *a = _mm512_fmadd_ps(xb, load(p, r), *a);
            }
        }
        for (r, a) in acc.iter().enumerate() {
            _mm512_storeu_ps(dst.add(r * 16), *a);
        }
    }

    macro_rules! by_regs {
        ($regs:expr, $body:ident) => {
            match $regs {
                1 => $body!(1),
                2 => $body!(2),
                3 => $body!(3),
                4 => $body!(4),
                5 => $body!(5),
                6 => $body!(6),
                7 => $body!(7),
                _ => $body!(8),
            }
        };
    }

    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn panel_f32(w: &[f32], x: &[f32], regs: usize, dst: *mut f32) {
        debug_assert!(w.len() >= x.len() * regs * 16);
        let wp = w.as_ptr();
        let stride = regs * 16;
        macro_rules! go {
            ($r:literal) => {
                panel::<$r>(x, dst, |p, r| _mm512_loadu_ps(wp.add(p * stride + r * 16)))
            };
        }
        by_regs!(regs, go)
    }

    #[inline(always)]
    unsafe fn pairs<const R: usize>(w: *const u32, x: &[f32], stride: usize, dst: *mut f32) {
        let hi = _mm512_set1_epi32(0xFFFF_0000u32 as i32);
        let mut acc = [_mm512_setzero_ps(); R];
        let full = x.len() / 2;
        for q in 0..full {
            let xa = _mm512_set1_ps(*x.get_unchecked(2 * q));
            let xb = _mm512_set1_ps(*x.get_unchecked(2 * q + 1));
            for (r, a) in acc.iter_mut().enumerate() {
                let v = _mm512_loadu_si512(w.add(q * stride + r * 16) as *const _);
                let wa = _mm512_castsi512_ps(_mm512_and_si512(v, hi));
                let wb = _mm512_castsi512_ps(_mm512_slli_epi32::<16>(v));
                *a = _mm512_fmadd_ps(xb, wb, _mm512_fmadd_ps(xa, wa, *a));
            }
        }
        if !x.len().is_multiple_of(2) {
            let xa = _mm512_set1_ps(x[x.len() - 1]);
            for (r, a) in acc.iter_mut().enumerate() {
                let v = _mm512_loadu_si512(w.add(full * stride + r * 16) as *const _);
                *a = _mm512_fmadd_ps(xa, _mm512_castsi512_ps(_mm512_and_si512(v, hi)), *a);
            }
        }
        for (r, a) in acc.iter().enumerate() {
            _mm512_storeu_ps(dst.add(r * 16), *a);
        }
    }

    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn panel_bf16(w: &[u32], x: &[f32], regs: usize, dst: *mut f32) {
        debug_assert!(w.len() >= x.len().div_ceil(2) * regs * 16);
        let wp = w.as_ptr();
        let stride = regs * 16;
        macro_rules! go {
            ($r:literal) => {
                pairs::<$r>(wp, x, stride, dst)
            };
        }
        by_regs!(regs, go)
    }

    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn panel_f16(w: &[u16], x: &[f32], regs: usize, dst: *mut f32) {
        debug_assert!(w.len() >= x.len() * regs * 16);
        let wp = w.as_ptr();
        let stride = regs * 16;
        macro_rules! go {
            ($r:literal) => {
                panel::<$r>(x, dst, |p, r| {
                    _mm512_cvtph_ps(_mm256_loadu_si256(
                        wp.add(p * stride + r * 16) as *const __m256i
                    ))
                })
            };
        }
        by_regs!(regs, go)
    }
    /// [`super::quantise`], 16 inputs at a time (the same bits: a maximum does not depend on
    /// the order, and the rounding is the same).
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn quantise(x: &[f32], groups: &mut [u32]) -> f32 {
        let mut m = _mm512_setzero_ps();
        let mut chunks = x.chunks_exact(16);
        for c in &mut chunks {
            m = _mm512_max_ps(m, _mm512_abs_ps(_mm512_loadu_ps(c.as_ptr())));
        }
        let max = chunks
            .remainder()
            .iter()
            .fold(_mm512_reduce_max_ps(m), |m, v| m.max(v.abs()));
        let inv = if max > 0.0 { 127.0 / max } else { 0.0 };
        let scale = _mm512_set1_ps(inv);
        let offset = _mm512_set1_epi32(128);
        let bytes = groups.as_mut_ptr() as *mut u8;
        let mut tail = [0.0f32; 16];
        for (i, chunk) in x.chunks(16).enumerate() {
            let src = if chunk.len() == 16 {
                chunk.as_ptr()
            } else {
                tail[..chunk.len()].copy_from_slice(chunk);
                tail.as_ptr()
            };
            // Round to nearest even (the default MXCSR mode), as the portable form.
            let q = _mm512_cvtps_epi32(_mm512_mul_ps(_mm512_loadu_ps(src), scale));
            let b = _mm512_cvtepi32_epi8(_mm512_add_epi32(q, offset));
            let n = chunk.len();
            if n == 16 {
                _mm_storeu_si128(bytes.add(16 * i) as *mut __m128i, b);
            } else {
                let mut last = [0u8; 16];
                _mm_storeu_si128(last.as_mut_ptr() as *mut __m128i, b);
                std::ptr::copy_nonoverlapping(last.as_ptr(), bytes.add(16 * i), n);
            }
        }
        // Pad the last group with zeros (byte 128).
        for k in x.len()..groups.len() * 4 {
            *bytes.add(k) = 128;
        }
        max / 127.0
    }

    /// [`super::panel_int8`] with `vpdpbusd` (64 byte products per instruction).
    #[target_feature(enable = "avx512f,avx512vnni")]
    pub(super) unsafe fn panel_int8(
        w: &[u32],
        xq: &[u32],
        rescale: &super::Rescale<'_>,
        regs: usize,
        dst: *mut f32,
    ) {
        let wp = w.as_ptr();
        let stride = regs * 16;
        macro_rules! go {
            ($r:literal) => {
                int8::<$r>(wp, xq, rescale, stride, dst)
            };
        }
        by_regs!(regs, go)
    }

    #[inline(always)]
    unsafe fn int8<const R: usize>(
        w: *const u32,
        xq: &[u32],
        rescale: &super::Rescale<'_>,
        stride: usize,
        dst: *mut f32,
    ) {
        let mut acc = [_mm512_setzero_si512(); R];
        for (g, &xg) in xq.iter().enumerate() {
            let x = _mm512_set1_epi32(xg as i32);
            for (r, a) in acc.iter_mut().enumerate() {
                let v = _mm512_loadu_si512(w.add(g * stride + r * 16) as *const _);
                *a = _mm512_dpbusd_epi32(*a, x, v);
            }
        }
        let sx = _mm512_set1_ps(rescale.input_scale);
        for (r, a) in acc.iter().enumerate() {
            let off = _mm512_loadu_si512(rescale.offset_sum.as_ptr().add(r * 16) as *const _);
            let d = _mm512_cvtepi32_ps(_mm512_sub_epi32(*a, off));
            let s = _mm512_mul_ps(_mm512_loadu_ps(rescale.scale.as_ptr().add(r * 16)), sx);
            _mm512_storeu_ps(dst.add(r * 16), _mm512_mul_ps(d, s));
        }
    }
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    //! The AVX-512 int8 kernels against their portable forms, bit for bit.
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A [`Rescale`]'s per-output scales and offset sums, at random, for `stride` outputs.
    fn random_rescale(rng: &mut ChaCha8Rng, stride: usize) -> (Vec<f32>, Vec<i32>) {
        let scale = (0..stride).map(|_| rng.random_range(0.0..0.01)).collect();
        let offset_sum = (0..stride).map(|_| rng.random_range(-9999..9999)).collect();
        (scale, offset_sum)
    }

    #[test]
    fn int8_kernels_equal_the_portable_forms() {
        if !vnni() {
            eprintln!("no AVX512_VNNI here (or CILO_NN_NO_AVX512 is set): nothing to compare");
            return;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for (inp, regs) in [(512usize, 8usize), (77, 3), (5, 1), (130, 8)] {
            let x: Vec<f32> = (0..inp).map(|_| rng.random_range(-1.5..1.5)).collect();
            let groups = inp.div_ceil(4);
            let (mut a, mut b) = (vec![0u32; groups], vec![0u32; groups]);
            let sa = quantise(&x, &mut a);
            let sb = quantise_portable(&x, &mut b);
            assert_eq!(
                (sa.to_bits(), &a),
                (sb.to_bits(), &b),
                "quantise, {inp} inputs"
            );
            let stride = regs * LANES;
            let w: Vec<u32> = (0..groups * stride).map(|_| rng.random()).collect();
            let (scale, offset_sum) = random_rescale(&mut rng, stride);
            let rescale = Rescale {
                scale: &scale,
                offset_sum: &offset_sum,
                input_scale: sa,
            };
            let mut fast = vec![0.0f32; stride];
            let mut slow = vec![0.0f32; stride];
            // SAFETY: the sizes are as the kernels require; VNNI is present.
            unsafe {
                simd::panel_int8(&w, &a, &rescale, regs, fast.as_mut_ptr());
                panel_int8_portable(&w, &a, &rescale, regs, slow.as_mut_ptr());
            }
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(
                bits(&fast),
                bits(&slow),
                "panel, {inp} inputs, {regs} registers"
            );
        }
    }

    /// Random panel inputs: `inp` inputs, `regs` registers.
    fn panel_case(rng: &mut ChaCha8Rng, inp: usize, regs: usize) -> (Vec<f32>, Vec<f32>) {
        let x = (0..inp).map(|_| rng.random_range(-1.5..1.5)).collect();
        let w = (0..inp * regs * LANES)
            .map(|_| rng.random_range(-0.1..0.1))
            .collect();
        (x, w)
    }

    fn bits(v: &[f32]) -> Vec<u32> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    #[test]
    fn avx2_kernels_equal_the_other_forms() {
        if !avx2::runs_here() {
            eprintln!("no AVX2 + FMA + F16C here: nothing to compare");
            return;
        }
        let avx512 = sgemm::available();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for (inp, regs) in [(512usize, 8usize), (77, 3), (5, 1), (130, 7), (11, 5)] {
            let (x, w) = panel_case(&mut rng, inp, regs);
            let stride = regs * LANES;
            let run = |f: &dyn Fn(*mut f32)| {
                let mut out = vec![f32::NAN; stride];
                f(out.as_mut_ptr());
                out
            };
            let close = |got: &[f32], want: &[f32], what: &str| {
                for (c, (g, w)) in got.iter().zip(want).enumerate() {
                    assert!(
                        (g - w).abs() <= 1e-5,
                        "{what} {inp}x{regs}: output {c}: {g} vs {w}"
                    );
                }
            };
            // f32 (SAFETY for every call below: the sizes are as the kernels require and the
            // CPU has the features checked above.)
            let fast = run(&|d| unsafe { avx2::panel_f32(&w, &x, regs, d) });
            close(
                &fast,
                &run(&|d| unsafe { panel_portable(&w, &x, regs, d, |v| v) }),
                "f32",
            );
            if avx512 {
                assert_eq!(
                    bits(&fast),
                    bits(&run(&|d| unsafe { simd::panel_f32(&w, &x, regs, d) }))
                );
            }
            // f16
            let h: Vec<u16> = w
                .iter()
                .map(|&v| half::f16::from_f32(v).to_bits())
                .collect();
            let fast = run(&|d| unsafe { avx2::panel_f16(&h, &x, regs, d) });
            let widen = |v: u16| half::f16::from_bits(v).to_f32();
            close(
                &fast,
                &run(&|d| unsafe { panel_portable(&h, &x, regs, d, widen) }),
                "f16",
            );
            if avx512 {
                assert_eq!(
                    bits(&fast),
                    bits(&run(&|d| unsafe { simd::panel_f16(&h, &x, regs, d) }))
                );
            }
            // bf16: any words (two bf16 values each).
            let b: Vec<u32> = (0..inp.div_ceil(2) * stride)
                .map(|_| {
                    let hi = half::bf16::from_f32(rng.random_range(-0.1..0.1)).to_bits() as u32;
                    let lo = half::bf16::from_f32(rng.random_range(-0.1..0.1)).to_bits() as u32;
                    hi << 16 | lo
                })
                .collect();
            let fast = run(&|d| unsafe { avx2::panel_bf16(&b, &x, regs, d) });
            let slow = run(&|d| unsafe { panel_bf16_portable(&b, &x, regs, d) });
            close(&fast, &slow, "bf16");
            if avx512 {
                assert_eq!(
                    bits(&fast),
                    bits(&run(&|d| unsafe { simd::panel_bf16(&b, &x, regs, d) }))
                );
            }
            // int8: the same bits as the portable form.
            let groups = inp.div_ceil(4);
            let mut xq = vec![0u32; groups];
            let sx = quantise_portable(&x, &mut xq);
            let q: Vec<u32> = (0..groups * stride).map(|_| rng.random()).collect();
            let (scale, offset_sum) = random_rescale(&mut rng, stride);
            let rescale = Rescale {
                scale: &scale,
                offset_sum: &offset_sum,
                input_scale: sx,
            };
            let fast = run(&|d| unsafe { avx2::panel_int8(&q, &xq, &rescale, regs, d) });
            let slow = run(&|d| unsafe { panel_int8_portable(&q, &xq, &rescale, regs, d) });
            assert_eq!(bits(&fast), bits(&slow), "int8 {inp}x{regs}");
        }
    }
}
