//! Parameters and the layer operations: linear (fused with its activation) and dropout.

use super::activations::Activation;
use super::float::Float;
use super::matmul::matmul;
use rand::Rng;

/// The gradient of one parameter after a backward pass.
#[derive(Clone, Debug)]
pub enum Grad<T> {
    /// Stored elementwise, same layout as the value.
    Dense(Vec<T>),
    /// Never materialised: `grad[o, i] = sum_b coef[b, o] * x[b, i]` (rank <= batch).
    /// Used for the first layer of D, whose dense gradient would be 180 MB; Adam builds the
    /// rows on the fly.
    Factored {
        /// `batch x rows`.
        coef: Vec<T>,
        /// `batch x cols`.
        x: Vec<T>,
        /// Batch size.
        batch: usize,
    },
}

/// One named parameter tensor, with PyTorch's name and shape.
#[derive(Clone, Debug)]
pub struct Param<T> {
    /// PyTorch `state_dict` name, e.g. `attention.value_conv.weight`.
    pub name: String,
    /// PyTorch shape, e.g. `[512, 512, 1]` for a 1x1 Conv1d weight.
    pub shape: Vec<usize>,
    /// Values, row-major.
    pub value: Vec<T>,
    /// Gradient of the last backward pass.
    pub grad: Grad<T>,
    /// `false` for parameters whose gradient is identically zero (attention query/key):
    /// Adam leaves such a parameter unchanged, so it is skipped.
    pub trainable: bool,
}

impl<T: Float> Param<T> {
    /// A parameter drawn uniformly from `[-bound, bound]` (PyTorch's default init).
    pub(crate) fn uniform(name: String, shape: Vec<usize>, bound: f64, rng: &mut impl Rng) -> Self {
        let n = shape.iter().product();
        let value = (0..n)
            .map(|_| T::from_f64(rng.random_range(-bound..=bound)))
            .collect();
        Param {
            name,
            shape,
            value,
            grad: Grad::Dense(Vec::new()),
            trainable: true,
        }
    }

    /// A parameter filled with one value.
    pub(crate) fn constant(name: String, shape: Vec<usize>, v: T) -> Self {
        let n = shape.iter().product();
        Param {
            name,
            shape,
            value: vec![v; n],
            grad: Grad::Dense(Vec::new()),
            trainable: true,
        }
    }

    /// Number of elements.
    pub fn len(&self) -> usize {
        self.value.len()
    }

    /// `true` when the tensor has no element.
    pub fn is_empty(&self) -> bool {
        self.value.is_empty()
    }

    /// The dense gradient buffer, (re)allocated to the value's length.
    pub(crate) fn dense_grad(&mut self) -> &mut Vec<T> {
        let n = self.value.len();
        if !matches!(self.grad, Grad::Dense(_)) {
            self.grad = Grad::Dense(Vec::new());
        }
        match &mut self.grad {
            Grad::Dense(g) => {
                if g.len() != n {
                    g.clear();
                    g.resize(n, T::ZERO);
                }
                g
            }
            Grad::Factored { .. } => unreachable!("replaced above"),
        }
    }

    /// The gradient as a dense vector (materialising a factored one); for tests.
    pub fn grad_dense(&self) -> Vec<T> {
        match &self.grad {
            Grad::Dense(g) if g.len() == self.value.len() => g.clone(),
            Grad::Dense(_) => vec![T::ZERO; self.value.len()],
            Grad::Factored { coef, x, batch } => {
                let rows = coef.len() / batch.max(&1);
                let cols = x.len() / batch.max(&1);
                let mut g = vec![T::ZERO; rows * cols];
                matmul(
                    &mut g,
                    coef,
                    x,
                    rows,
                    cols,
                    *batch,
                    true,
                    false,
                    T::ONE,
                    false,
                );
                g
            }
        }
    }
}

/// `y = act(x W^T + b)`; `x` is `batch x inp`, `w` is `out x inp`, `y` is `batch x out`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn linear_forward<T: Float>(
    x: &[T],
    w: &[T],
    b: &[T],
    y: &mut [T],
    batch: usize,
    inp: usize,
    out: usize,
    act: Activation,
) {
    matmul(y, x, w, batch, out, inp, false, true, T::ONE, false);
    act.forward_with_bias(&mut y[..batch * out], b);
}

/// Whether the weight gradient of a `out x inp` layer at this batch is kept factored.
pub(crate) fn keep_factored(batch: usize, inp: usize, out: usize) -> bool {
    inp >= 8192 && batch * (inp + out) * 8 <= inp * out
}

/// Backward of [`linear_forward`]. `dy` (gradient w.r.t. `y`) is overwritten with the gradient
/// w.r.t. the pre-activation; `dx`, when given, receives the gradient w.r.t. `x`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn linear_backward<T: Float>(
    x: &[T],
    y: &[T],
    dy: &mut [T],
    w: &mut Param<T>,
    b: &mut Param<T>,
    dx: Option<&mut [T]>,
    batch: usize,
    inp: usize,
    out: usize,
    act: Activation,
) {
    let dz = &mut dy[..batch * out];
    act.backward_with_bias(dz, &y[..batch * out], b.dense_grad());
    if keep_factored(batch, inp, out) {
        let (mut coef, mut xs) = match std::mem::replace(&mut w.grad, Grad::Dense(Vec::new())) {
            Grad::Factored { coef, x, .. } => (coef, x),
            Grad::Dense(_) => (Vec::new(), Vec::new()),
        };
        coef.clear();
        coef.extend_from_slice(dz);
        xs.clear();
        xs.extend_from_slice(&x[..batch * inp]);
        w.grad = Grad::Factored { coef, x: xs, batch };
    } else {
        let gw = w.dense_grad();
        matmul(gw, dz, x, out, inp, batch, true, false, T::ONE, false);
    }
    if let Some(dx) = dx {
        matmul(
            dx,
            dz,
            &w.value,
            batch,
            inp,
            out,
            false,
            false,
            T::ONE,
            false,
        );
    }
}

/// Dropout in train mode: draws the mask (`0` or `1 / (1 - p)`) into `mask` and applies it.
pub(crate) fn dropout_forward<T: Float>(
    x: &[T],
    y: &mut [T],
    mask: &mut Vec<T>,
    p: f64,
    rng: &mut impl Rng,
) {
    let keep = 1.0 - p;
    let scale = T::from_f64(1.0 / keep);
    mask.clear();
    mask.extend((0..x.len()).map(|_| {
        if rng.random::<f64>() < keep {
            scale
        } else {
            T::ZERO
        }
    }));
    for ((y, x), m) in y.iter_mut().zip(x).zip(mask.iter()) {
        *y = *x * *m;
    }
}
