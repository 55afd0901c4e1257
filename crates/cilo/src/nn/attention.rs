//! The SAGAN-style self-attention block of the authors' code (`Self_Attn1D`), on one vector.
//!
//! PyTorch's block views a `(B, C)` input as `(B, C, 1)`: a sequence of length 1. Query and
//! key are `C -> C/8` 1x1 convolutions, value a `C -> C` one, `energy = q^T k` is `1 x 1`, and
//! `softmax` of a single number is exactly 1. So `out = x + gamma * (W_v x + b_v)`, and the
//! gradients of the query/key parameters are exactly zero (softmax's Jacobian on one element
//! is `s (1 - s) = 0`). This module computes that exact form; the query/key parameters exist
//! (with PyTorch's names and shapes) but are never touched by training.

use super::float::Float;
use super::layers::Param;
use super::matmul::matmul;

/// Indices of the block's parameters in the network's parameter list.
#[derive(Clone, Copy, Debug)]
pub(crate) struct AttentionParams {
    pub gamma: usize,
    pub value_w: usize,
    pub value_b: usize,
}

/// `y = x + gamma * v` with `v = x W_v^T + b_v` (kept for the backward pass).
pub(crate) fn attention_forward<T: Float>(
    x: &[T],
    y: &mut [T],
    v: &mut Vec<T>,
    params: &[Param<T>],
    ix: AttentionParams,
    batch: usize,
    dim: usize,
) {
    let n = batch * dim;
    v.resize(n, T::ZERO);
    let w = &params[ix.value_w].value;
    let b = &params[ix.value_b].value;
    let gamma = params[ix.gamma].value[0];
    matmul(v, x, w, batch, dim, dim, false, true, T::ONE, false);
    for row in v[..n].chunks_exact_mut(dim) {
        for (a, bb) in row.iter_mut().zip(b) {
            *a += *bb;
        }
    }
    for ((y, x), v) in y[..n].iter_mut().zip(&x[..n]).zip(&v[..n]) {
        *y = *x + gamma * *v;
    }
}

/// Backward: fills the gradients of gamma, W_v, b_v and writes `dx = dy + gamma * dy W_v`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn attention_backward<T: Float>(
    x: &[T],
    v: &[T],
    dy: &[T],
    dx: Option<&mut [T]>,
    params: &mut [Param<T>],
    ix: AttentionParams,
    batch: usize,
    dim: usize,
) {
    let n = batch * dim;
    let (dy, x, v) = (&dy[..n], &x[..n], &v[..n]);
    let gamma = params[ix.gamma].value[0];
    let mut dgamma = 0.0f64;
    for (d, vv) in dy.chunks_exact(dim).zip(v.chunks_exact(dim)) {
        let mut s = T::ZERO;
        for (a, b) in d.iter().zip(vv) {
            s += *a * *b;
        }
        dgamma += s.to_f64();
    }
    params[ix.gamma].dense_grad()[0] = T::from_f64(dgamma);
    {
        let gb = params[ix.value_b].dense_grad();
        gb.fill(T::ZERO);
        for d in dy.chunks_exact(dim) {
            for (g, a) in gb.iter_mut().zip(d) {
                *g += *a;
            }
        }
        for g in gb.iter_mut() {
            *g *= gamma;
        }
    }
    let gw = params[ix.value_w].dense_grad();
    if gamma == T::ZERO {
        gw.fill(T::ZERO);
    } else {
        matmul(gw, dy, x, dim, dim, batch, true, false, gamma, false);
    }
    if let Some(dx) = dx {
        dx[..n].copy_from_slice(dy);
        if gamma != T::ZERO {
            let w = &params[ix.value_w].value;
            matmul(dx, dy, w, batch, dim, dim, false, false, gamma, true);
        }
    }
}
