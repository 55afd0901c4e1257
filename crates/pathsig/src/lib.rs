//! Truncated path signatures of piecewise-linear paths, their log-signatures and gradients.
//!
//! Layout follows iisignature: levels `1..=depth` one after another, words of each level in
//! lexicographic order with the last index varying fastest, no level-0 term, so a depth-`k`
//! signature in dimension `d` has [`sig_length`]`(d, k) = d + d^2 + ... + d^k` elements.
//!
//! * [`signature`] / [`signature_batch`]: whole paths (`(n, d)` or `(B, n, d)` row-major),
//!   the batch spread over the current rayon pool;
//! * [`Signature`]: a running signature that points are pushed into; [`sig_combine`] joins two;
//! * [`LogSigBasis`]: log-signatures in the Lyndon basis (iisignature's `logsig`, method `'S'`)
//!   and expanded in the tensor algebra;
//! * [`sig_backprop`]: the gradient of a scalar function of the signature w.r.t. the path.
//!
//! # How it is computed
//! Chen's identity, one segment at a time, in place (highest level first, Horner's rule).
//! Nearly all the arithmetic is the top level; it is accumulated over chunks of segments as
//! one small matrix product per chunk (see the `kernel` module), with a register-blocked
//! AVX-512 or AVX2 kernel (the same order of operations in both), or `matrixmultiply`'s GEMM
//! without either. For batches of small
//! signatures (at most 512 numbers, e.g. `d = 4`, depth 4) a lane kernel computes 8 (`f64`)
//! or 16 (`f32`) paths at once, one per SIMD lane, again with AVX-512 and AVX2 forms of the
//! same order of operations. SIMD code is chosen at run time
//! (AVX-512, AVX2, or portable), so binaries stay portable; [`set_max_simd_level`] caps it.
//! The only `unsafe` code is the `std::arch` intrinsics, the `#[target_feature]` entry
//! points, the call into `matrixmultiply` and, on Linux, the huge-page advice for large
//! outputs (`madvise`), each with its safety argument.
//!
//! ```
//! // Seed example: the points (5 + t, (5 + t)^2), t = 1..10, to depth 2.
//! let path: Vec<f64> = (1..=10).flat_map(|t| { let x = 5.0 + t as f64; [x, x * x] }).collect();
//! let s = pathsig::signature(&path, 2, 2).unwrap();
//! assert_eq!(s, vec![9.0, 189.0, 40.5, 970.5, 730.5, 17860.5]);
//! ```

#![warn(missing_docs)]

mod aligned;
mod backprop;
mod error;
mod kernel;
mod lanes;
mod layout;
mod logsig;
mod lyndon;
mod scalar;
mod simd_level;
mod stream;
mod tensor;
mod topgemm;

pub use backprop::{sig_backprop, sig_backprop_batch};
pub use error::SigError;
pub use layout::{sig_length, Layout};
pub use logsig::LogSigBasis;
pub use lyndon::{logsig_length, lyndon_words};
pub use scalar::Scalar;
pub use simd_level::{set_max_simd_level, SimdLevel};
pub use stream::{sig_combine, Signature};
pub use tensor::{chen_product, group_inverse, segment_signature, tensor_log};

use layout::{check_batch, check_path, zeros};
use rayon::prelude::*;

/// The depth-`depth` signature of one path of `path.len() / d` points in `R^d`, row-major.
///
/// A path of one point has the zero signature. Errors (never panics) on `d == 0`,
/// `depth == 0`, an empty or ragged buffer, a NaN or infinite value, or a result too large.
pub fn signature<T: Scalar>(path: &[T], d: usize, depth: usize) -> Result<Vec<T>, SigError> {
    let lay = Layout::new(d, depth)?;
    check_path(path, d)?;
    let mut int = zeros(lay.len(), d, depth)?;
    let mut out = zeros(lay.len(), d, depth)?;
    let mut ws = kernel::Workspace::new(&lay);
    kernel::extend_internal(&lay, &mut ws, &mut int, &path[..d], &path[d..]);
    ws.to_public(&int, &mut out);
    Ok(out)
}

/// Signatures of a batch of `batch` paths of equal length, `(batch, n, d)` row-major, with
/// `n = paths.len() / (batch * d)`. Returns `(batch, sig_length(d, depth))` row-major. The
/// paths are spread over the threads of the current rayon pool.
pub fn signature_batch<T: Scalar>(
    paths: &[T],
    batch: usize,
    d: usize,
    depth: usize,
) -> Result<Vec<T>, SigError> {
    let lay = Layout::new(d, depth)?;
    let n = check_batch(paths, batch, d)?;
    let len = lay.len();
    let total = len
        .checked_mul(batch)
        .ok_or(SigError::TooLarge { d, depth })?;
    let mut out = zeros(total, d, depth)?;
    if lanes::use_lanes::<T>(&lay, batch) {
        match lanes::lanes::<T>() {
            8 => batch_lanes::<T, 8>(&lay, paths, n, &mut out),
            16 => batch_lanes::<T, 16>(&lay, paths, n, &mut out),
            _ => unreachable!("Scalar is f32 or f64"),
        }
        return Ok(out);
    }
    // One contiguous share of the paths per thread, so that each thread builds its workspace
    // once: rayon's `for_each_init` builds one per split of the work, and on W2 of `cilo bench
    // sig` (10 paths) that was about 6 workspaces of 0.8 MB each per call, each a fresh
    // mapping to fault in under the `cilo` binary's allocator settings.
    let per = batch.div_ceil(rayon::current_num_threads().max(1));
    out.par_chunks_mut(len * per)
        .zip(paths.par_chunks(n * d * per))
        .for_each(|(outs, ps)| {
            let mut ws = kernel::Workspace::new(&lay);
            let mut int = vec![T::ZERO; len];
            for (o, p) in outs.chunks_exact_mut(len).zip(ps.chunks_exact(n * d)) {
                int.iter_mut().for_each(|x| *x = T::ZERO);
                kernel::extend_internal(&lay, &mut ws, &mut int, &p[..d], &p[d..]);
                ws.to_public(&int, o);
            }
        });
    Ok(out)
}

/// [`signature_batch`] with the lane kernel: groups of `N` paths, the last group padded by
/// repeating its first path.
fn batch_lanes<T: Scalar, const N: usize>(lay: &Layout, paths: &[T], n: usize, out: &mut [T]) {
    let d = lay.d;
    let len = lay.len();
    out.par_chunks_mut(N * len)
        .zip(paths.par_chunks(N * n * d))
        .for_each_init(
            || lanes::LaneWorkspace::<T, N>::new(lay),
            |ws, (o, p)| {
                let group: Vec<&[T]> = p.chunks(n * d).collect();
                let lane_paths: [&[T]; N] =
                    std::array::from_fn(|l| *group.get(l).unwrap_or(&group[0]));
                let mut outs: Vec<&mut [T]> = o.chunks_mut(len).collect();
                lanes::run_group(lay, ws, &lane_paths, n, &mut outs);
            },
        );
}
