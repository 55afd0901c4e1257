//! The float types the networks run on: `f32` for training, `f64` for gradient checks.
//!
//! The hot elementwise kernels (bias + tanh, tanh backward, Adam) are written as plain loops
//! that the compiler vectorises; [`simd`] runs them under AVX-512 or AVX2+FMA when the CPU
//! has them (runtime detection), so the default x86-64 build still uses the wide registers.

use std::fmt::Debug;
use std::ops::{Add, AddAssign, Div, Mul, MulAssign, Neg, Sub, SubAssign};

/// A floating-point element type: `f32` or `f64`.
pub trait Float:
    Copy
    + Send
    + Sync
    + Default
    + Debug
    + PartialOrd
    + 'static
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign
{
    /// 0.
    const ZERO: Self;
    /// 1.
    const ONE: Self;
    /// The safetensors dtype name of this type ("F32" or "F64").
    const DTYPE: &'static str;
    /// Converts from `f64` (rounding).
    fn from_f64(x: f64) -> Self;
    /// Converts to `f64` (exact).
    fn to_f64(self) -> f64;
    /// Square root.
    fn sqrt(self) -> Self;
    /// Absolute value.
    fn abs(self) -> Self;
    /// Natural exponential.
    fn exp(self) -> Self;
    /// Natural logarithm.
    fn ln(self) -> Self;
    /// Hyperbolic tangent, applied in place to a slice (vectorised for `f32`).
    fn tanh_in_place(xs: &mut [Self]);
    /// Little-endian bytes of a slice (for checkpoints).
    fn to_le_bytes_vec(xs: &[Self]) -> Vec<u8>;
    /// Reads a slice from little-endian bytes; `None` if the length is not a multiple.
    fn from_le_bytes_vec(bytes: &[u8]) -> Option<Vec<Self>>;
    /// PyTorch's `sign`: -1, 0 or 1.
    #[inline]
    fn sign(self) -> Self {
        if self > Self::ZERO {
            Self::ONE
        } else if self < Self::ZERO {
            -Self::ONE
        } else {
            Self::ZERO
        }
    }
    /// `max(self, other)` (NaN-propagation not guaranteed).
    #[inline]
    fn max_of(self, other: Self) -> Self {
        if other > self {
            other
        } else {
            self
        }
    }
    /// Clamps to `[lo, hi]`.
    #[inline]
    fn clamp_to(self, lo: Self, hi: Self) -> Self {
        if self < lo {
            lo
        } else if self > hi {
            hi
        } else {
            self
        }
    }
}

impl Float for f32 {
    const ZERO: Self = 0.0;
    const ONE: Self = 1.0;
    const DTYPE: &'static str = "F32";
    #[inline]
    fn from_f64(x: f64) -> Self {
        x as f32
    }
    #[inline]
    fn to_f64(self) -> f64 {
        self as f64
    }
    #[inline]
    fn sqrt(self) -> Self {
        f32::sqrt(self)
    }
    #[inline]
    fn abs(self) -> Self {
        f32::abs(self)
    }
    #[inline]
    fn exp(self) -> Self {
        f32::exp(self)
    }
    #[inline]
    fn ln(self) -> Self {
        f32::ln(self)
    }
    fn tanh_in_place(xs: &mut [Self]) {
        simd::tanh_f32(xs);
    }
    fn to_le_bytes_vec(xs: &[Self]) -> Vec<u8> {
        xs.iter().flat_map(|x| x.to_le_bytes()).collect()
    }
    fn from_le_bytes_vec(bytes: &[u8]) -> Option<Vec<Self>> {
        if !bytes.len().is_multiple_of(4) {
            return None;
        }
        Some(
            bytes
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect(),
        )
    }
}

impl Float for f64 {
    const ZERO: Self = 0.0;
    const ONE: Self = 1.0;
    const DTYPE: &'static str = "F64";
    #[inline]
    fn from_f64(x: f64) -> Self {
        x
    }
    #[inline]
    fn to_f64(self) -> f64 {
        self
    }
    #[inline]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline]
    fn abs(self) -> Self {
        f64::abs(self)
    }
    #[inline]
    fn exp(self) -> Self {
        f64::exp(self)
    }
    #[inline]
    fn ln(self) -> Self {
        f64::ln(self)
    }
    fn tanh_in_place(xs: &mut [Self]) {
        for x in xs {
            *x = x.tanh();
        }
    }
    fn to_le_bytes_vec(xs: &[Self]) -> Vec<u8> {
        xs.iter().flat_map(|x| x.to_le_bytes()).collect()
    }
    fn from_le_bytes_vec(bytes: &[u8]) -> Option<Vec<Self>> {
        if !bytes.len().is_multiple_of(8) {
            return None;
        }
        Some(
            bytes
                .chunks_exact(8)
                .map(|c| {
                    let mut a = [0u8; 8];
                    a.copy_from_slice(c);
                    f64::from_le_bytes(a)
                })
                .collect(),
        )
    }
}

/// Vectorised `f32` kernels with runtime CPU-feature dispatch.
pub mod simd {
    /// `tanh` of one `f32`, branch-free so loops over it vectorise.
    ///
    /// For |x| < 0.3 an odd Taylor polynomial (error < 1e-9); otherwise
    /// `(1 - e) / (1 + e)` with `e = exp(-2|x|)` from a Cody-Waite reduced polynomial exp.
    /// Maximum absolute error against `f64::tanh` is below 2e-7 (checked in the tests).
    #[inline(always)]
    pub fn tanh_one(x: f32) -> f32 {
        let a = x.abs().min(9.0);
        // Small |x|: x - x^3/3 + 2x^5/15 - 17x^7/315 + 62x^9/2835 - 1382x^11/155925.
        let x2 = a * a;
        let p = -1382.0 / 155925.0;
        let p = p * x2 + 62.0 / 2835.0;
        let p = p * x2 - 17.0 / 315.0;
        let p = p * x2 + 2.0 / 15.0;
        let p = p * x2 - 1.0 / 3.0;
        let small = a + a * x2 * p;
        // Large |x|: exp(-2a) with y in [-18, 0].
        let y = -2.0 * a;
        let t = y * std::f32::consts::LOG2_E;
        // Round to nearest with the 1.5 * 2^23 trick (|t| < 26).
        let n = (t + 12_582_912.0) - 12_582_912.0;
        let r = y - n * 0.693_145_75 - n * 1.428_606_8e-6;
        // exp(r) for |r| <= 0.35: Taylor to r^7.
        let e = 1.0 / 5040.0;
        let e = e * r + 1.0 / 720.0;
        let e = e * r + 1.0 / 120.0;
        let e = e * r + 1.0 / 24.0;
        let e = e * r + 1.0 / 6.0;
        let e = e * r + 0.5;
        let e = e * r + 1.0;
        let e = e * r + 1.0;
        let scale = f32::from_bits(((n as i32 + 127) as u32) << 23);
        let e = e * scale;
        let large = (1.0 - e) / (1.0 + e);
        let v = if a < 0.3 { small } else { large };
        // NaN stays NaN (`min` above would have turned it into 9).
        if x.is_nan() {
            x
        } else {
            v.copysign(x)
        }
    }

    #[inline(always)]
    fn tanh_body(xs: &mut [f32]) {
        for x in xs {
            *x = tanh_one(*x);
        }
    }

    #[inline(always)]
    fn bias_tanh_body(ys: &mut [f32], bias: &[f32]) {
        for row in ys.chunks_exact_mut(bias.len()) {
            for (y, b) in row.iter_mut().zip(bias) {
                *y = tanh_one(*y + *b);
            }
        }
    }

    #[inline(always)]
    fn tanh_back_body(dy: &mut [f32], y: &[f32], db: &mut [f32]) {
        let w = db.len();
        for (drow, yrow) in dy.chunks_exact_mut(w).zip(y.chunks_exact(w)) {
            for ((d, y), s) in drow.iter_mut().zip(yrow).zip(db.iter_mut()) {
                let v = *d * (1.0 - *y * *y);
                *d = v;
                *s += v;
            }
        }
    }

    macro_rules! dispatch {
        ($name:ident, $body:ident, ($($arg:ident : $ty:ty),*)) => {
            /// Runtime-dispatched vectorised kernel (see the module documentation).
            pub fn $name($($arg: $ty),*) {
                #[cfg(target_arch = "x86_64")]
                {
                    #[target_feature(enable = "avx512f,avx512dq,avx512vl,avx2,fma")]
                    unsafe fn v4($($arg: $ty),*) { $body($($arg),*) }
                    #[target_feature(enable = "avx2,fma")]
                    unsafe fn v3($($arg: $ty),*) { $body($($arg),*) }
                    if std::arch::is_x86_feature_detected!("avx512f")
                        && std::arch::is_x86_feature_detected!("avx512dq")
                        && std::arch::is_x86_feature_detected!("avx512vl")
                    {
                        // SAFETY: the features were detected at run time.
                        return unsafe { v4($($arg),*) };
                    }
                    if std::arch::is_x86_feature_detected!("avx2")
                        && std::arch::is_x86_feature_detected!("fma")
                    {
                        // SAFETY: the features were detected at run time.
                        return unsafe { v3($($arg),*) };
                    }
                }
                $body($($arg),*)
            }
        };
    }

    dispatch!(tanh_f32, tanh_body, (xs: &mut [f32]));
    dispatch!(bias_tanh_f32, bias_tanh_body, (ys: &mut [f32], bias: &[f32]));
    dispatch!(tanh_back_f32, tanh_back_body, (dy: &mut [f32], y: &[f32], db: &mut [f32]));

    /// One Adam update over contiguous `f32` slices (PyTorch's single-tensor formula).
    ///
    /// `step_size = lr / (1 - beta1^t)`, `bc2_sqrt = sqrt(1 - beta2^t)`.
    #[inline(always)]
    fn adam_body(p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32], k: AdamScalars) {
        let n = p.len().min(g.len()).min(m.len()).min(v.len());
        let (p, g, m, v) = (&mut p[..n], &g[..n], &mut m[..n], &mut v[..n]);
        for i in 0..n {
            let gi = g[i].clamp(k.clamp_lo, k.clamp_hi);
            let mi = m[i] + k.one_minus_beta1 * (gi - m[i]);
            let vi = v[i] * k.beta2 + k.one_minus_beta2 * gi * gi;
            m[i] = mi;
            v[i] = vi;
            let denom = vi.sqrt() / k.bc2_sqrt + k.eps;
            p[i] -= k.step_size * (mi / denom);
        }
    }

    /// Per-step Adam scalars shared by all kernels.
    #[derive(Clone, Copy, Debug)]
    pub struct AdamScalars {
        /// 1 - beta1.
        pub one_minus_beta1: f32,
        /// beta2.
        pub beta2: f32,
        /// 1 - beta2.
        pub one_minus_beta2: f32,
        /// sqrt(1 - beta2^t).
        pub bc2_sqrt: f32,
        /// lr / (1 - beta1^t).
        pub step_size: f32,
        /// eps.
        pub eps: f32,
        /// Lower gradient clamp (-inf when off).
        pub clamp_lo: f32,
        /// Upper gradient clamp (+inf when off).
        pub clamp_hi: f32,
    }

    dispatch!(adam_f32, adam_body, (p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32], k: AdamScalars));
}
