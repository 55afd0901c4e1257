//! The one place the matrix products are computed: row-major wrappers over the `gemm` crate.

use super::float::Float;

/// Problems smaller than this many multiply-adds run on one thread.
const PARALLEL_MIN_FLOPS: usize = 1 << 18;

/// `c = op(a) * op(b) * scale (+ c if accumulate)`, all row-major.
///
/// `c` is `m x n`; `op(a)` is `m x k` (stored `k x m` when `ta`); `op(b)` is `k x n`
/// (stored `n x k` when `tb`). The caller guarantees the slice lengths (checked in debug builds).
#[allow(clippy::too_many_arguments)]
pub fn matmul<T: Float>(
    c: &mut [T],
    a: &[T],
    b: &[T],
    m: usize,
    n: usize,
    k: usize,
    ta: bool,
    tb: bool,
    scale: T,
    accumulate: bool,
) {
    assert!(
        c.len() >= m * n && a.len() >= m * k && b.len() >= k * n,
        "matmul: bad sizes"
    );
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            c[..m * n].fill(T::ZERO);
        }
        return;
    }
    #[cfg(target_arch = "x86_64")]
    if std::any::TypeId::of::<T>() == std::any::TypeId::of::<f32>() && super::sgemm::available() {
        // SAFETY: T is f32.
        let (c, a, b, s) = unsafe {
            (
                std::slice::from_raw_parts_mut(c.as_mut_ptr() as *mut f32, c.len()),
                std::slice::from_raw_parts(a.as_ptr() as *const f32, a.len()),
                std::slice::from_raw_parts(b.as_ptr() as *const f32, b.len()),
                scale.to_f64() as f32,
            )
        };
        if m <= 16 && !ta && tb {
            super::sgemm::small_m_abt(c, a, b, m, n, k, s, accumulate);
            return;
        }
        let av = if ta {
            super::sgemm::View {
                data: a,
                rs: 1,
                cs: m,
            }
        } else {
            super::sgemm::View {
                data: a,
                rs: k,
                cs: 1,
            }
        };
        let bv = if tb {
            super::sgemm::View {
                data: b,
                rs: 1,
                cs: k,
            }
        } else {
            super::sgemm::View {
                data: b,
                rs: n,
                cs: 1,
            }
        };
        super::sgemm::gemm(c, av, bv, m, n, k, s, accumulate);
        return;
    }
    let (a_rs, a_cs) = if ta {
        (1isize, m as isize)
    } else {
        (k as isize, 1isize)
    };
    let (b_rs, b_cs) = if tb {
        (1isize, k as isize)
    } else {
        (n as isize, 1isize)
    };
    let par = if m * n * k >= PARALLEL_MIN_FLOPS && rayon::current_num_threads() > 1 {
        gemm::Parallelism::Rayon(rayon::current_num_threads())
    } else {
        gemm::Parallelism::None
    };
    // SAFETY: the asserts above guarantee every index the strides reach is in bounds;
    // `T` is f32 or f64, both supported by `gemm`.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            c.as_mut_ptr(),
            1,
            n as isize,
            accumulate,
            a.as_ptr(),
            a_cs,
            a_rs,
            b.as_ptr(),
            b_cs,
            b_rs,
            T::ONE,
            scale,
            false,
            false,
            false,
            par,
        );
    }
}
