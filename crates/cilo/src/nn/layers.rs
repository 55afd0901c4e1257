//! Parameters and the layer operations: linear (fused with its activation) and dropout.

use super::activations::Activation;
use super::float::Float;
use super::matmul::matmul;
use rand::Rng;
use rayon::prelude::*;
use std::fs::File;
use std::os::unix::fs::FileExt;
use std::path::Path;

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

/// The values of a parameter kept in an unlinked temporary file rather than in the process
/// (see [`Param::move_to_file`]): native-endian elements, row-major.
#[derive(Debug)]
pub(crate) struct ValueFile {
    file: File,
    len: usize,
}

/// One named parameter tensor, with PyTorch's name and shape.
#[derive(Debug)]
pub struct Param<T> {
    /// PyTorch `state_dict` name, e.g. `attention.value_conv.weight`.
    pub name: String,
    /// PyTorch shape, e.g. `[512, 512, 1]` for a 1x1 Conv1d weight.
    pub shape: Vec<usize>,
    /// Values, row-major. Empty while the values are kept in a file
    /// ([`Param::is_in_file`]); [`Param::read_values`] reads them either way.
    pub value: Vec<T>,
    /// Gradient of the last backward pass.
    pub grad: Grad<T>,
    /// `false` for parameters whose gradient is identically zero (attention query/key):
    /// Adam leaves such a parameter unchanged, so it is skipped.
    pub trainable: bool,
    /// Where the values are when they are not in `value`.
    pub(crate) file: Option<ValueFile>,
}

impl<T: Float> Clone for Param<T> {
    /// A clone holds its values in memory, also when the original keeps them in a file.
    fn clone(&self) -> Self {
        let value = match &self.file {
            None => self.value.clone(),
            Some(_) => {
                let mut v = vec![T::ZERO; self.len()];
                // An unlinked file this process wrote and still holds open: a failure here is
                // the disk's, not the input's.
                self.read_values(0, &mut v)
                    .expect("reading a parameter back from its temporary file");
                v
            }
        };
        Param {
            name: self.name.clone(),
            shape: self.shape.clone(),
            value,
            grad: self.grad.clone(),
            trainable: self.trainable,
            file: None,
        }
    }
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
            file: None,
        }
    }

    /// [`Param::uniform`] drawn straight into an unlinked temporary file in `dir`, 64K values at
    /// a time (the same values, from the same draws).
    pub(crate) fn uniform_in_file(
        name: String,
        shape: Vec<usize>,
        bound: f64,
        rng: &mut impl Rng,
        dir: &Path,
    ) -> std::io::Result<Self> {
        let n: usize = shape.iter().product();
        let file = unlinked_temp_file(dir, "param")?;
        file.set_len(n as u64 * elem_bytes::<T>())?;
        let mut chunk = Vec::with_capacity(1 << 16);
        for start in (0..n).step_by(1 << 16) {
            chunk.clear();
            chunk.extend(
                (start..n.min(start + (1 << 16)))
                    .map(|_| T::from_f64(rng.random_range(-bound..=bound))),
            );
            file.write_all_at(as_bytes(&chunk), start as u64 * elem_bytes::<T>())?;
        }
        Ok(Param {
            name,
            shape,
            value: Vec::new(),
            grad: Grad::Dense(Vec::new()),
            trainable: true,
            file: Some(ValueFile { file, len: n }),
        })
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
            file: None,
        }
    }

    /// Number of elements.
    pub fn len(&self) -> usize {
        match &self.file {
            Some(f) => f.len,
            None => self.value.len(),
        }
    }

    /// `true` when the tensor has no element.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// `true` when the values are kept in a temporary file ([`Param::move_to_file`]).
    pub fn is_in_file(&self) -> bool {
        self.file.is_some()
    }

    /// Moves the values into a new unlinked temporary file in `dir` and frees them from memory.
    /// Reads and writes then go to the file (the kernel's page cache holds it, not the
    /// process); the values are the same bit for bit. Does nothing if they are already there.
    pub fn move_to_file(&mut self, dir: &Path) -> std::io::Result<()> {
        if self.file.is_some() {
            return Ok(());
        }
        let file = unlinked_temp_file(dir, "param")?;
        file.set_len(std::mem::size_of_val(self.value.as_slice()) as u64)?;
        for (i, chunk) in self.value.chunks(1 << 16).enumerate() {
            file.write_all_at(as_bytes(chunk), (i << 16) as u64 * elem_bytes::<T>())?;
        }
        self.file = Some(ValueFile {
            file,
            len: self.value.len(),
        });
        self.value = Vec::new();
        Ok(())
    }

    /// Copies elements `offset..offset + out.len()` into `out`, from memory or the file.
    pub fn read_values(&self, offset: usize, out: &mut [T]) -> std::io::Result<()> {
        self.check_range(offset, out.len())?;
        match &self.file {
            None => out.copy_from_slice(&self.value[offset..offset + out.len()]),
            Some(f) => f
                .file
                .read_exact_at(as_bytes_mut(out), offset as u64 * elem_bytes::<T>())?,
        }
        Ok(())
    }

    /// Overwrites elements `offset..offset + vals.len()`, in memory or in the file.
    pub fn write_values(&mut self, offset: usize, vals: &[T]) -> std::io::Result<()> {
        self.check_range(offset, vals.len())?;
        match &self.file {
            None => self.value[offset..offset + vals.len()].copy_from_slice(vals),
            Some(f) => f
                .file
                .write_all_at(as_bytes(vals), offset as u64 * elem_bytes::<T>())?,
        }
        Ok(())
    }

    /// The file holding the values, if they are kept in one.
    pub(crate) fn value_file(&self) -> Option<&File> {
        self.file.as_ref().map(|f| &f.file)
    }

    fn check_range(&self, offset: usize, n: usize) -> std::io::Result<()> {
        if offset + n > self.len() {
            return Err(std::io::Error::other(format!(
                "{}: elements {offset}..{} of {}",
                self.name,
                offset + n,
                self.len()
            )));
        }
        Ok(())
    }

    /// The dense gradient buffer, (re)allocated to the value's length.
    pub(crate) fn dense_grad(&mut self) -> &mut Vec<T> {
        let n = self.len();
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
            Grad::Dense(g) if g.len() == self.len() => g.clone(),
            Grad::Dense(_) => vec![T::ZERO; self.len()],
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

/// Rows of a weight kept in a file that [`linear_forward_from_file`] reads at a time:
/// 5.7 MB per worker for D's first layer on HalfCheetah at depth 4.
const FILE_FORWARD_ROWS: usize = 16;

/// [`linear_forward`] with the weight read from its file in blocks of rows, so that the whole
/// weight is never in memory. Equal to [`linear_forward`] up to f32 rounding, not bit for bit:
/// the `gemm` crate's sums over a few rows depend on how many columns one call is given.
#[allow(clippy::too_many_arguments)]
pub(crate) fn linear_forward_from_file<T: Float>(
    x: &[T],
    w: &Param<T>,
    b: &[T],
    y: &mut [T],
    batch: usize,
    inp: usize,
    out: usize,
    act: Activation,
) -> std::io::Result<()> {
    let file = w
        .value_file()
        .ok_or_else(|| std::io::Error::other(format!("{} is not kept in a file", w.name)))?;
    let blocks: Vec<usize> = (0..out).step_by(FILE_FORWARD_ROWS).collect();
    let x = &x[..batch * inp];
    // Each block's outputs (`batch x rows`), computed in parallel, then put in place.
    let parts: Vec<Vec<T>> = blocks
        .par_iter()
        .map_init(
            || vec![T::ZERO; FILE_FORWARD_ROWS * inp],
            |buf, &r0| -> std::io::Result<Vec<T>> {
                let nr = FILE_FORWARD_ROWS.min(out - r0);
                let wb = &mut buf[..nr * inp];
                file.read_exact_at(as_bytes_mut(wb), (r0 * inp) as u64 * elem_bytes::<T>())?;
                let mut part = vec![T::ZERO; batch * nr];
                matmul(&mut part, x, wb, batch, nr, inp, false, true, T::ONE, false);
                Ok(part)
            },
        )
        .collect::<std::io::Result<_>>()?;
    for (&r0, part) in blocks.iter().zip(&parts) {
        let nr = part.len() / batch;
        for (row, prow) in y[..batch * out]
            .chunks_exact_mut(out)
            .zip(part.chunks_exact(nr))
        {
            row[r0..r0 + nr].copy_from_slice(prow);
        }
    }
    act.forward_with_bias(&mut y[..batch * out], b);
    Ok(())
}

/// A new file in `dir`, removed from the directory at once: its space is freed when it is
/// closed, also if the process dies.
pub(crate) fn unlinked_temp_file(dir: &Path, what: &str) -> std::io::Result<File> {
    static COUNTER: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let id = COUNTER.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let path = dir.join(format!(".cilo-{what}-{}-{id}.tmp", std::process::id()));
    let with_path =
        |e: std::io::Error| std::io::Error::new(e.kind(), format!("{}: {e}", path.display()));
    let file = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create_new(true)
        .open(&path)
        .map_err(with_path)?;
    std::fs::remove_file(&path).map_err(with_path)?;
    Ok(file)
}

fn elem_bytes<T>() -> u64 {
    std::mem::size_of::<T>() as u64
}

/// The bytes of a slice of `f32` or `f64`.
pub(crate) fn as_bytes<T: Float>(xs: &[T]) -> &[u8] {
    // SAFETY: T is f32 or f64 (plain old data, no padding).
    unsafe { std::slice::from_raw_parts(xs.as_ptr() as *const u8, std::mem::size_of_val(xs)) }
}

/// The bytes of a mutable slice of `f32` or `f64`.
pub(crate) fn as_bytes_mut<T: Float>(xs: &mut [T]) -> &mut [u8] {
    // SAFETY: T is f32 or f64; every bit pattern is a valid value.
    unsafe { std::slice::from_raw_parts_mut(xs.as_mut_ptr() as *mut u8, std::mem::size_of_val(xs)) }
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
