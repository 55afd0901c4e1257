//! Activations fused with the bias add (forward) and with the bias gradient (backward).

use super::float::{simd, Float};
use std::any::TypeId;

/// The nonlinearity that follows a linear layer.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Activation {
    /// No nonlinearity (the output layer).
    Identity,
    /// `tanh`.
    Tanh,
    /// `LeakyReLU` with the given negative slope (PyTorch's default is 0.01).
    LeakyRelu(f64),
}

fn as_f32_mut<T: Float>(xs: &mut [T]) -> Option<&mut [f32]> {
    if TypeId::of::<T>() == TypeId::of::<f32>() {
        // SAFETY: T is f32.
        Some(unsafe { std::slice::from_raw_parts_mut(xs.as_mut_ptr() as *mut f32, xs.len()) })
    } else {
        None
    }
}

fn as_f32<T: Float>(xs: &[T]) -> Option<&[f32]> {
    if TypeId::of::<T>() == TypeId::of::<f32>() {
        // SAFETY: T is f32.
        Some(unsafe { std::slice::from_raw_parts(xs.as_ptr() as *const f32, xs.len()) })
    } else {
        None
    }
}

impl Activation {
    /// `y[r, j] = act(y[r, j] + bias[j])` for every row of `y` (row length `bias.len()`).
    pub fn forward_with_bias<T: Float>(self, y: &mut [T], bias: &[T]) {
        match self {
            Activation::Tanh => {
                if let (Some(y32), Some(b32)) = (as_f32_mut(y), as_f32(bias)) {
                    simd::bias_tanh_f32(y32, b32);
                    return;
                }
                for row in y.chunks_exact_mut(bias.len()) {
                    for (v, b) in row.iter_mut().zip(bias) {
                        *v += *b;
                    }
                    T::tanh_in_place(row);
                }
            }
            Activation::Identity => {
                for row in y.chunks_exact_mut(bias.len()) {
                    for (v, b) in row.iter_mut().zip(bias) {
                        *v += *b;
                    }
                }
            }
            Activation::LeakyRelu(slope) => {
                let s = T::from_f64(slope);
                for row in y.chunks_exact_mut(bias.len()) {
                    for (v, b) in row.iter_mut().zip(bias) {
                        let z = *v + *b;
                        *v = if z > T::ZERO { z } else { z * s };
                    }
                }
            }
        }
    }

    /// Turns `dy` (gradient w.r.t. the activation output `y`) into the gradient w.r.t. the
    /// pre-activation in place, and writes its column sums (the bias gradient) to `db`.
    pub fn backward_with_bias<T: Float>(self, dy: &mut [T], y: &[T], db: &mut [T]) {
        db.fill(T::ZERO);
        let w = db.len();
        match self {
            Activation::Tanh => {
                if let (Some(d32), Some(y32), Some(b32)) =
                    (as_f32_mut(dy), as_f32(y), as_f32_mut(db))
                {
                    simd::tanh_back_f32(d32, y32, b32);
                    return;
                }
                for (drow, yrow) in dy.chunks_exact_mut(w).zip(y.chunks_exact(w)) {
                    for ((d, y), s) in drow.iter_mut().zip(yrow).zip(db.iter_mut()) {
                        let v = *d * (T::ONE - *y * *y);
                        *d = v;
                        *s += v;
                    }
                }
            }
            Activation::Identity => {
                for drow in dy.chunks_exact(w) {
                    for (d, s) in drow.iter().zip(db.iter_mut()) {
                        *s += *d;
                    }
                }
            }
            Activation::LeakyRelu(slope) => {
                let sl = T::from_f64(slope);
                for (drow, yrow) in dy.chunks_exact_mut(w).zip(y.chunks_exact(w)) {
                    for ((d, y), s) in drow.iter_mut().zip(yrow).zip(db.iter_mut()) {
                        // y > 0 exactly when the pre-activation is > 0 (slope > 0).
                        let v = if *y > T::ZERO { *d } else { *d * sl };
                        *d = v;
                        *s += v;
                    }
                }
            }
        }
    }
}
