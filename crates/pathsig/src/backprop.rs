//! Gradient of a scalar function of the signature with respect to the path
//! (iisignature's `sigbackprop`).

use crate::error::SigError;
use crate::kernel::{self, Workspace};
use crate::layout::{check_batch, check_finite, check_path, Layout};
use crate::scalar::Scalar;
use crate::tensor::{
    chen_product_unchecked as chen_product, segment_signature_unchecked as segment_signature,
};
use rayon::prelude::*;

/// Above this many elements (`n * sig_length`) the prefix signatures are not stored but
/// recovered backwards as `S_{t-1} = S_t (x) exp(-h_t)`.
const STORE_PREFIX_LIMIT: usize = 1 << 22;

/// Given `deriv = dF/dS` (length `sig_length(d, depth)`) for the signature `S` of `path`
/// (`(n, d)` row-major), returns `dF/dpath`, `(n, d)` row-major.
pub fn sig_backprop<T: Scalar>(
    deriv: &[T],
    path: &[T],
    d: usize,
    depth: usize,
) -> Result<Vec<T>, SigError> {
    let lay = Layout::new(d, depth)?;
    let n = check_path(path, d)?;
    if deriv.len() != lay.len() {
        return Err(SigError::BadLength {
            what: "deriv",
            expected: lay.len(),
            got: deriv.len(),
        });
    }
    check_finite("deriv", deriv)?;
    Ok(backprop_one(&lay, deriv, path, n))
}

/// [`sig_backprop`] for a batch: `derivs` is `(batch, sig_length)`, `paths` is
/// `(batch, n, d)`; returns `(batch, n, d)`. Spread over the current rayon pool.
pub fn sig_backprop_batch<T: Scalar>(
    derivs: &[T],
    paths: &[T],
    batch: usize,
    d: usize,
    depth: usize,
) -> Result<Vec<T>, SigError> {
    let lay = Layout::new(d, depth)?;
    let n = check_batch(paths, batch, d)?;
    let l = lay.len();
    if Some(derivs.len()) != l.checked_mul(batch) {
        return Err(SigError::BadLength {
            what: "derivs",
            expected: l.saturating_mul(batch),
            got: derivs.len(),
        });
    }
    check_finite("derivs", derivs)?;
    let mut out = vec![T::ZERO; paths.len()];
    out.par_chunks_mut(n * d)
        .zip(paths.par_chunks(n * d))
        .zip(derivs.par_chunks(l))
        .for_each(|((o, p), g)| o.copy_from_slice(&backprop_one(&lay, g, p, n)));
    Ok(out)
}

fn backprop_one<T: Scalar>(lay: &Layout, deriv: &[T], path: &[T], n: usize) -> Vec<T> {
    let d = lay.d;
    let l = lay.len();
    let mut grad = vec![T::ZERO; n * d];
    if n < 2 {
        return grad;
    }
    // Prefix signatures S_0..S_{n-1} (S_t: path up to point t), or only the final one.
    let store = n.saturating_mul(l) <= STORE_PREFIX_LIMIT;
    let mut ws = Workspace::new(lay);
    let mut prefixes: Vec<T> = Vec::new();
    let mut s = vec![T::ZERO; l];
    if store {
        prefixes.reserve(n * l);
        prefixes.extend_from_slice(&s);
    }
    for t in 1..n {
        kernel::extend(
            lay,
            &mut ws,
            &mut s,
            &path[(t - 1) * d..t * d],
            &path[t * d..(t + 1) * d],
        );
        if store {
            prefixes.extend_from_slice(&s);
        }
    }
    let mut g = deriv.to_vec();
    let mut h = vec![T::ZERO; d];
    for t in (1..n).rev() {
        for j in 0..d {
            h[j] = path[t * d + j] - path[(t - 1) * d + j];
        }
        let e = segment_signature(lay, &h);
        let prev: Vec<T> = if store {
            prefixes[(t - 1) * l..t * l].to_vec()
        } else {
            let neg: Vec<T> = h.iter().map(|&x| -x).collect();
            let back = chen_product(lay, &s, &segment_signature(lay, &neg));
            s.copy_from_slice(&back);
            back
        };
        let (ga, gb) = product_backprop(lay, &g, &prev, &e);
        let gh = exp_backprop(lay, &gb, &e, &h);
        for j in 0..d {
            grad[t * d + j] += gh[j];
            grad[(t - 1) * d + j] -= gh[j];
        }
        g = ga;
    }
    grad
}

/// For `c = a (x) b` (group-like, implicit level-0 ones) and `g = dF/dc`, returns
/// `(dF/da, dF/db)`.
fn product_backprop<T: Scalar>(lay: &Layout, g: &[T], a: &[T], b: &[T]) -> (Vec<T>, Vec<T>) {
    let mut ga = g.to_vec();
    let mut gb = g.to_vec();
    for m in 2..=lay.depth {
        let gm = &g[lay.level(m)];
        for i in 1..m {
            let ri = lay.level(i);
            let rj = lay.level(m - i);
            let w = rj.len();
            let ai = &a[ri.clone()];
            let bj = &b[rj.clone()];
            for (u, row) in gm.chunks_exact(w).enumerate() {
                // ga^i[u] += sum_v G[u v] b^j[v]; gb^j[v] += G[u v] a^i[u].
                let mut acc = T::ZERO;
                let au = ai[u];
                for ((&gv, &bv), gbv) in row.iter().zip(bj).zip(&mut gb[rj.clone()]) {
                    acc += gv * bv;
                    *gbv += gv * au;
                }
                ga[ri.start + u] += acc;
            }
        }
    }
    (ga, gb)
}

/// For `e = exp(h)` (`e^1 = h`, `e^m = e^{m-1} (x) h / m`) and `ge = dF/de`, returns `dF/dh`.
fn exp_backprop<T: Scalar>(lay: &Layout, ge: &[T], e: &[T], h: &[T]) -> Vec<T> {
    let d = lay.d;
    let mut ge = ge.to_vec();
    let mut gh = vec![T::ZERO; d];
    for m in (2..=lay.depth).rev() {
        let c = T::from_f64(1.0 / m as f64);
        let (lo, hi) = ge.split_at_mut(lay.offsets[m - 1]);
        let gm = &hi[..lay.level(m).len()];
        let prev_r = lay.level(m - 1);
        let eprev = &e[prev_r.clone()];
        let gprev = &mut lo[prev_r];
        for ((row, &eu), gu) in gm.chunks_exact(d).zip(eprev).zip(gprev.iter_mut()) {
            let mut acc = T::ZERO;
            for ((&g, &ha), gha) in row.iter().zip(h).zip(gh.iter_mut()) {
                acc += g * ha;
                *gha += g * eu * c;
            }
            *gu += acc * c;
        }
    }
    for (gha, &g) in gh.iter_mut().zip(&ge[..d]) {
        *gha += g;
    }
    gh
}
