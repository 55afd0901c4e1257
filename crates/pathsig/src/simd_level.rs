//! A process-wide cap on the SIMD code paths, so tests and benchmarks can exercise the
//! portable and AVX2 kernels on a machine that has AVX-512.

use std::sync::atomic::{AtomicU8, Ordering};

static ALLOWED: AtomicU8 = AtomicU8::new(u8::MAX);

/// The widest SIMD code path the kernels may choose (they still check the CPU at run time).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum SimdLevel {
    /// Portable Rust only (whatever the compile-time target allows).
    Portable = 0,
    /// AVX2 and FMA at most.
    Avx2 = 1,
    /// AVX-512 at most (the default: no cap).
    Avx512 = 2,
}

/// Caps the SIMD code paths for the whole process (results agree across levels up to
/// floating-point rounding). Mainly for tests and benchmarks.
pub fn set_max_simd_level(level: SimdLevel) {
    ALLOWED.store(level as u8, Ordering::Relaxed);
}

/// The current cap as a number (0 portable, 1 AVX2, 2 or more AVX-512).
pub(crate) fn allowed() -> u8 {
    ALLOWED.load(Ordering::Relaxed)
}
