//! A network: an ordered list of operations over named parameters, with reusable buffers.

use super::activations::Activation;
use super::attention::{attention_backward, attention_forward, AttentionParams};
use super::config::{Arch, NetConfig};
use super::error::{NnError, Result};
use super::float::Float;
use super::layers::{
    dropout_forward, linear_backward, linear_forward, linear_forward_from_file, Param,
};
use super::matmul::matmul;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::path::Path;

/// One operation of the stack.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Op {
    Linear {
        w: usize,
        b: usize,
        inp: usize,
        out: usize,
        act: Activation,
    },
    Attention {
        ix: AttentionParams,
        dim: usize,
    },
    Dropout {
        p: f64,
    },
}

impl Op {
    fn out_width(&self, inp: usize) -> usize {
        match *self {
            Op::Linear { out, .. } => out,
            _ => inp,
        }
    }
}

/// A feed-forward network (M, pi or D) with its forward and backward passes.
///
/// Buffers for activations and gradients are kept between calls and only grow, so repeated
/// steps at one batch size allocate nothing.
#[derive(Debug)]
pub struct Network<T> {
    config: NetConfig,
    params: Vec<Param<T>>,
    ops: Vec<Op>,
    /// `acts[0]` is the input, `acts[i + 1]` the output of `ops[i]`.
    acts: Vec<Vec<T>>,
    /// Attention: the value projection; dropout: the mask.
    aux: Vec<Vec<T>>,
    grad_a: Vec<T>,
    grad_b: Vec<T>,
    batch: usize,
    trained_forward: bool,
    rng: ChaCha8Rng,
    /// Eval-mode weights with each attention block folded into the following linear layer;
    /// dropped whenever the parameters may change.
    folded: Option<Folded<T>>,
}

impl<T: Float> Clone for Network<T> {
    /// A copy with its own buffers; a weight kept in a file is held in memory by the copy.
    fn clone(&self) -> Self {
        Network {
            config: self.config.clone(),
            params: self.params.clone(),
            ops: self.ops.clone(),
            acts: self.acts.clone(),
            aux: self.aux.clone(),
            grad_a: self.grad_a.clone(),
            grad_b: self.grad_b.clone(),
            batch: self.batch,
            trained_forward: self.trained_forward,
            rng: self.rng.clone(),
            folded: self.folded.clone(),
        }
    }
}

/// One eval-mode (folded) layer: weight `[out, inp]` row-major, bias, `inp`, `out`, activation.
pub type FoldedLayer<T> = (Vec<T>, Vec<T>, usize, usize, Activation);

/// The eval-mode network as a plain stack of linear layers.
///
/// `W' x + b'` with `W' = W + gamma W W_v`, `b' = b + gamma W b_v` equals `W (x + gamma (W_v x +
/// b_v)) + b`: the attention block and the next layer collapse into one layer (two fewer
/// 512x512 products per forward; equal up to rounding).
#[derive(Clone, Debug)]
struct Folded<T> {
    layers: Vec<FoldedLayer<T>>,
    /// The same weights pre-packed for the AVX-512 kernel (f32 only), used for batches > 16.
    #[cfg(target_arch = "x86_64")]
    packed: Vec<super::sgemm::PackedB>,
    buf_a: Vec<T>,
    buf_b: Vec<T>,
}

impl<T: Float> Network<T> {
    /// Builds and initialises a network (PyTorch's default init, seeded by `config.seed`).
    pub fn new(config: NetConfig) -> Result<Self> {
        Self::build(config, None)
    }

    /// [`Network::new`] with the first layer's weight drawn straight into an unlinked temporary
    /// file in `dir` when it has at least `min_len` elements, so that it is never in memory
    /// whole (see [`Network::move_input_weight_to_file`]). The values are those of
    /// [`Network::new`], bit for bit.
    pub fn with_input_weight_in_file(
        config: NetConfig,
        dir: &Path,
        min_len: usize,
    ) -> Result<Self> {
        Self::build(config, Some((dir, min_len)))
    }

    fn build(config: NetConfig, weight_file: Option<(&Path, usize)>) -> Result<Self> {
        config.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
        let mut params: Vec<Param<T>> = Vec::new();
        let mut ops = Vec::new();
        let (inp, h) = (config.input, config.hidden);
        let act = config.hidden_activation();
        let linear = |params: &mut Vec<Param<T>>,
                      rng: &mut ChaCha8Rng,
                      name: &str,
                      inp: usize,
                      out: usize,
                      act: Activation| {
            let bound = 1.0 / (inp as f64).sqrt();
            let name_w = format!("{name}.weight");
            let shape = vec![out, inp];
            params.push(match weight_file {
                Some((dir, min_len)) if params.is_empty() && out * inp >= min_len => {
                    Param::uniform_in_file(name_w, shape, bound, rng, dir)
                        .map_err(|e| super::error::io_err(dir, e))?
                }
                _ => Param::uniform(name_w, shape, bound, rng),
            });
            params.push(Param::uniform(
                format!("{name}.bias"),
                vec![out],
                bound,
                rng,
            ));
            let n = params.len();
            Ok::<_, NnError>(Op::Linear {
                w: n - 2,
                b: n - 1,
                inp,
                out,
                act,
            })
        };
        match config.arch {
            Arch::AttentionMlp => {
                let r = h / config.attention_reduction;
                let attention = |params: &mut Vec<Param<T>>, rng: &mut ChaCha8Rng, name: &str| {
                    let bound = 1.0 / (h as f64).sqrt();
                    params.push(Param::constant(format!("{name}.gamma"), vec![1], T::ZERO));
                    let gamma = params.len() - 1;
                    for (conv, out) in [("query_conv", r), ("key_conv", r), ("value_conv", h)] {
                        let mut w = Param::uniform(
                            format!("{name}.{conv}.weight"),
                            vec![out, h, 1],
                            bound,
                            rng,
                        );
                        let mut b =
                            Param::uniform(format!("{name}.{conv}.bias"), vec![out], bound, rng);
                        if conv != "value_conv" {
                            w.trainable = false;
                            b.trainable = false;
                        }
                        params.push(w);
                        params.push(b);
                    }
                    let n = params.len();
                    Op::Attention {
                        ix: AttentionParams {
                            gamma,
                            value_w: n - 2,
                            value_b: n - 1,
                        },
                        dim: h,
                    }
                };
                ops.push(linear(&mut params, &mut rng, "input", inp, h, act)?);
                ops.push(linear(&mut params, &mut rng, "fc", h, h, act)?);
                ops.push(attention(&mut params, &mut rng, "attention"));
                ops.push(linear(&mut params, &mut rng, "fc2", h, h, act)?);
                ops.push(attention(&mut params, &mut rng, "attention2"));
                ops.push(linear(&mut params, &mut rng, "fc3", h, h, act)?);
                ops.push(linear(&mut params, &mut rng, "fc4", h, h, act)?);
                ops.push(linear(
                    &mut params,
                    &mut rng,
                    "output",
                    h,
                    config.output,
                    Activation::Identity,
                )?);
            }
            Arch::Discriminator | Arch::NarrowDiscriminator => {
                let p = config.dropout;
                ops.push(linear(&mut params, &mut rng, "input", inp, h, act)?);
                ops.push(linear(&mut params, &mut rng, "fc", h, h, act)?);
                ops.push(Op::Dropout { p });
                ops.push(linear(&mut params, &mut rng, "fc2", h, h, act)?);
                ops.push(Op::Dropout { p });
                ops.push(linear(
                    &mut params,
                    &mut rng,
                    "output",
                    h,
                    config.output,
                    Activation::Identity,
                )?);
            }
        }
        let n_ops = ops.len();
        // The dropout stream is separate from the init stream.
        let drop_rng = ChaCha8Rng::seed_from_u64(config.seed ^ 0x9e37_79b9_7f4a_7c15);
        Ok(Network {
            config,
            params,
            ops,
            acts: vec![Vec::new(); n_ops + 1],
            aux: vec![Vec::new(); n_ops],
            grad_a: Vec::new(),
            grad_b: Vec::new(),
            batch: 0,
            trained_forward: false,
            rng: drop_rng,
            folded: None,
        })
    }

    /// The architecture.
    pub fn config(&self) -> &NetConfig {
        &self.config
    }

    /// Input width.
    pub fn input_width(&self) -> usize {
        self.config.input
    }

    /// Output width.
    pub fn output_width(&self) -> usize {
        self.config.output
    }

    /// The parameters, in PyTorch's registration order.
    pub fn params(&self) -> &[Param<T>] {
        &self.params
    }

    /// Mutable parameters (for optimisers, checkpoints and tests).
    pub fn params_mut(&mut self) -> &mut [Param<T>] {
        self.folded = None;
        &mut self.params
    }

    /// Moves every parameter towards `other`'s: `self = keep * self + (1 - keep) * other`, element
    /// by element (a running, Polyak-style average of weights). `other` must have the same
    /// parameters (names and shapes); `keep` must be in `[0, 1]`.
    pub fn blend_towards(&mut self, other: &Network<T>, keep: f64) -> Result<()> {
        if !(0.0..=1.0).contains(&keep) {
            return Err(NnError::Config(format!(
                "the weight kept by an average must be in [0, 1], got {keep}"
            )));
        }
        if self.params.len() != other.params.len() {
            return Err(NnError::Config(format!(
                "cannot average networks of {} and {} parameters",
                self.params.len(),
                other.params.len()
            )));
        }
        for (a, b) in self.params.iter().zip(&other.params) {
            if a.is_in_file() || b.is_in_file() {
                return Err(NnError::Config(format!(
                    "cannot average {}: its values are kept in a file",
                    a.name
                )));
            }
            if a.name != b.name || a.shape != b.shape {
                return Err(NnError::Config(format!(
                    "cannot average parameter {} {:?} with {} {:?}",
                    a.name, a.shape, b.name, b.shape
                )));
            }
        }
        let (k, r) = (T::from_f64(keep), T::from_f64(1.0 - keep));
        for (a, b) in self.params_mut().iter_mut().zip(&other.params) {
            for (x, &y) in a.value.iter_mut().zip(&b.value) {
                *x = k * *x + r * y;
            }
        }
        Ok(())
    }

    /// Total number of parameter elements.
    pub fn num_params(&self) -> usize {
        self.params.iter().map(|p| p.len()).sum()
    }

    /// Frees the activation, gradient and inference buffers (they are rebuilt on the next
    /// pass); parameters stay. A backward pass now needs a fresh forward pass first.
    pub fn release_buffers(&mut self) {
        for v in self.acts.iter_mut().chain(self.aux.iter_mut()) {
            *v = Vec::new();
        }
        self.grad_a = Vec::new();
        self.grad_b = Vec::new();
        for p in &mut self.params {
            p.grad = super::layers::Grad::Dense(Vec::new());
        }
        self.batch = 0;
        self.trained_forward = false;
        self.folded = None;
    }

    /// Moves the weight of the first layer into an unlinked temporary file in `dir` when it has
    /// at least `min_len` elements (D's first layer: 45M weights, 182 MB, on HalfCheetah at
    /// depth 4). Forward passes then read it in blocks of rows, Adam updates it block by block
    /// (its moments must be in a file too, [`super::adam::StateStorage::File`]), checkpoints
    /// stream it. The values, Adam's update and the checkpoints are the same bit for bit; the
    /// forward pass is equal up to f32 rounding (blocks of 16 rows). Only the first layer:
    /// no backward pass needs its weight (nothing flows back into the input). Returns whether
    /// it moved.
    pub fn move_input_weight_to_file(&mut self, dir: &Path, min_len: usize) -> Result<bool> {
        let Some(Op::Linear { w, .. }) = self.ops.first().copied() else {
            return Ok(false);
        };
        let p = &mut self.params[w];
        if p.is_in_file() || p.len() < min_len {
            return Ok(p.is_in_file());
        }
        p.move_to_file(dir)
            .map_err(|e| super::error::io_err(dir, e))?;
        self.folded = None;
        Ok(true)
    }

    /// Reseeds the dropout mask generator.
    pub fn reseed_dropout(&mut self, seed: u64) {
        self.rng = ChaCha8Rng::seed_from_u64(seed);
    }

    fn check_input(&self, x: &[T]) -> Result<usize> {
        let w = self.config.input;
        if x.is_empty() || !x.len().is_multiple_of(w) {
            return Err(NnError::Shape {
                what: "inputs (rows x input width)",
                expected: w * (x.len() / w).max(1),
                got: x.len(),
            });
        }
        Ok(x.len() / w)
    }

    fn build_folded(&self) -> Option<Folded<T>> {
        if self.params.iter().any(Param::is_in_file) {
            return None;
        }
        let mut layers = Vec::new();
        let mut pending: Option<AttentionParams> = None;
        for op in &self.ops {
            match *op {
                Op::Linear {
                    w,
                    b,
                    inp,
                    out,
                    act,
                } => {
                    let mut wv = self.params[w].value.clone();
                    let mut bv = self.params[b].value.clone();
                    if let Some(ix) = pending.take() {
                        let g = self.params[ix.gamma].value[0];
                        let w0 = &self.params[w].value;
                        matmul(
                            &mut wv,
                            w0,
                            &self.params[ix.value_w].value,
                            out,
                            inp,
                            inp,
                            false,
                            false,
                            g,
                            true,
                        );
                        matmul(
                            &mut bv,
                            w0,
                            &self.params[ix.value_b].value,
                            out,
                            1,
                            inp,
                            false,
                            false,
                            g,
                            true,
                        );
                    }
                    layers.push((wv, bv, inp, out, act));
                }
                Op::Attention { ix, .. } => {
                    if pending.is_some() {
                        return None;
                    }
                    pending = Some(ix);
                }
                Op::Dropout { .. } => {}
            }
        }
        if pending.is_some() {
            return None;
        }
        #[cfg(target_arch = "x86_64")]
        let packed = if std::any::TypeId::of::<T>() == std::any::TypeId::of::<f32>()
            && super::sgemm::available()
        {
            layers
                .iter()
                .map(|(w, _, inp, out, _)| {
                    // SAFETY: T is f32.
                    let w32 =
                        unsafe { std::slice::from_raw_parts(w.as_ptr() as *const f32, w.len()) };
                    super::sgemm::PackedB::from_transposed(w32, *out, *inp)
                })
                .collect()
        } else {
            Vec::new()
        };
        Some(Folded {
            layers,
            #[cfg(target_arch = "x86_64")]
            packed,
            buf_a: Vec::new(),
            buf_b: Vec::new(),
        })
    }

    /// The eval-mode network as a plain stack of linear layers: each attention block folded into
    /// the following layer, dropout left out. Each entry is weight `[out, inp]` (row-major), bias,
    /// `inp`, `out` and the activation. `None` when the body cannot be folded (an attention block
    /// with no linear layer after it).
    pub fn eval_layers(&self) -> Option<Vec<FoldedLayer<T>>> {
        self.build_folded().map(|f| f.layers)
    }

    /// Eval-mode forward through the folded stack (see [`Folded`]); built on demand.
    fn forward_folded(&mut self, x: &[T], batch: usize) -> Result<&[T]> {
        let n_out = batch * self.config.output;
        let f = self
            .folded
            .as_mut()
            .ok_or_else(|| NnError::Config("no folded inference weights".into()))?;
        let mut cur = std::mem::take(&mut f.buf_a);
        let mut next = std::mem::take(&mut f.buf_b);
        cur.clear();
        cur.extend_from_slice(x);
        for (li, (w, b, inp, out, act)) in f.layers.iter().enumerate() {
            if next.len() < batch * out {
                next.resize(batch * out, T::ZERO);
            }
            #[cfg(target_arch = "x86_64")]
            if batch > 16 && li < f.packed.len() {
                // SAFETY: `packed` is only filled when T is f32.
                let (c32, a32) = unsafe {
                    (
                        std::slice::from_raw_parts_mut(next.as_mut_ptr() as *mut f32, next.len()),
                        std::slice::from_raw_parts(cur.as_ptr() as *const f32, cur.len()),
                    )
                };
                super::sgemm::gemm_packed(c32, a32, &f.packed[li], batch, 1.0, false);
                act.forward_with_bias(&mut next[..batch * out], b);
                std::mem::swap(&mut cur, &mut next);
                continue;
            }
            let _ = li;
            linear_forward(&cur, w, b, &mut next, batch, *inp, *out, *act);
            std::mem::swap(&mut cur, &mut next);
        }
        f.buf_a = cur;
        f.buf_b = next;
        Ok(&f.buf_a[..n_out])
    }

    /// Eval-mode inference (no dropout). Bodies with attention blocks run the folded stack
    /// (rebuilt after any parameter change); the result equals [`Network::forward`] with
    /// `train = false` up to rounding. Keeps no activations for a backward pass.
    pub fn predict(&mut self, x: &[T]) -> Result<&[T]> {
        let batch = self.check_input(x)?;
        if self.config.arch == Arch::AttentionMlp {
            if self.folded.is_none() {
                self.folded = self.build_folded();
            }
            if self.folded.is_some() {
                return self.forward_folded(x, batch);
            }
        }
        self.forward(x, false)
    }

    /// Forward pass over a batch (`x` is `rows x input`, row-major). `train` turns dropout on.
    /// Returns the outputs, `rows x output`.
    pub fn forward(&mut self, x: &[T], train: bool) -> Result<&[T]> {
        let batch = self.check_input(x)?;
        self.batch = batch;
        self.trained_forward = train;
        let acts0 = &mut self.acts[0];
        acts0.clear();
        acts0.extend_from_slice(x);
        let mut width = self.config.input;
        for i in 0..self.ops.len() {
            let op = self.ops[i];
            let out_w = op.out_width(width);
            let (before, after) = self.acts.split_at_mut(i + 1);
            let xin = &before[i];
            let y = &mut after[0];
            if y.len() < batch * out_w {
                y.resize(batch * out_w, T::ZERO);
            }
            match op {
                Op::Linear {
                    w,
                    b,
                    inp,
                    out,
                    act,
                } if self.params[w].is_in_file() => linear_forward_from_file(
                    xin,
                    &self.params[w],
                    &self.params[b].value,
                    y,
                    batch,
                    inp,
                    out,
                    act,
                )
                .map_err(|e| NnError::Io {
                    path: format!("<temporary file of {}>", self.params[w].name),
                    source: e,
                })?,
                Op::Linear {
                    w,
                    b,
                    inp,
                    out,
                    act,
                } => linear_forward(
                    xin,
                    &self.params[w].value,
                    &self.params[b].value,
                    y,
                    batch,
                    inp,
                    out,
                    act,
                ),
                Op::Attention { ix, dim } => {
                    attention_forward(xin, y, &mut self.aux[i], &self.params, ix, batch, dim)
                }
                Op::Dropout { p } => {
                    let n = batch * width;
                    if train && p > 0.0 {
                        dropout_forward(&xin[..n], &mut y[..n], &mut self.aux[i], p, &mut self.rng);
                    } else {
                        y[..n].copy_from_slice(&xin[..n]);
                    }
                }
            }
            width = out_w;
        }
        let n = batch * self.config.output;
        Ok(&self.acts[self.ops.len()][..n])
    }

    /// The outputs of the last forward pass.
    pub fn outputs(&self) -> &[T] {
        let n = self.batch * self.config.output;
        let last = &self.acts[self.ops.len()];
        &last[..n.min(last.len())]
    }

    /// Backward pass after [`Network::forward`]: `dout` is the gradient of the loss w.r.t. the
    /// outputs (`rows x output`). Fills every parameter's gradient (overwriting).
    pub fn backward(&mut self, dout: &[T]) -> Result<()> {
        let batch = self.batch;
        let n_out = batch * self.config.output;
        if batch == 0 || dout.len() != n_out {
            return Err(NnError::Shape {
                what: "output gradient",
                expected: n_out,
                got: dout.len(),
            });
        }
        let max_w = self
            .config
            .input
            .max(self.config.hidden)
            .max(self.config.output);
        if self.grad_a.len() < batch * max_w {
            self.grad_a.resize(batch * max_w, T::ZERO);
            self.grad_b.resize(batch * max_w, T::ZERO);
        }
        self.grad_a[..n_out].copy_from_slice(dout);
        let mut cur = std::mem::take(&mut self.grad_a);
        let mut next = std::mem::take(&mut self.grad_b);
        // Widths of every activation.
        let mut widths = Vec::with_capacity(self.ops.len() + 1);
        widths.push(self.config.input);
        for op in &self.ops {
            let w = *widths.last().unwrap_or(&0);
            widths.push(op.out_width(w));
        }
        for i in (0..self.ops.len()).rev() {
            let need_dx = i > 0;
            let x = &self.acts[i];
            let y = &self.acts[i + 1];
            match self.ops[i] {
                Op::Linear {
                    w,
                    b,
                    inp,
                    out,
                    act,
                } => {
                    let (pw, pb) = two_mut(&mut self.params, w, b);
                    let dx = if need_dx {
                        Some(&mut next[..batch * inp])
                    } else {
                        None
                    };
                    linear_backward(x, y, &mut cur, pw, pb, dx, batch, inp, out, act);
                }
                Op::Attention { ix, dim } => {
                    let dx = if need_dx {
                        Some(&mut next[..batch * dim])
                    } else {
                        None
                    };
                    attention_backward(x, &self.aux[i], &cur, dx, &mut self.params, ix, batch, dim);
                }
                Op::Dropout { p } => {
                    let n = batch * widths[i];
                    if self.trained_forward && p > 0.0 {
                        for ((d, g), m) in next[..n].iter_mut().zip(&cur[..n]).zip(&self.aux[i]) {
                            *d = *g * *m;
                        }
                    } else {
                        next[..n].copy_from_slice(&cur[..n]);
                    }
                }
            }
            std::mem::swap(&mut cur, &mut next);
        }
        self.grad_a = cur;
        self.grad_b = next;
        Ok(())
    }
}

fn two_mut<T>(v: &mut [T], a: usize, b: usize) -> (&mut T, &mut T) {
    debug_assert!(a < b);
    let (l, r) = v.split_at_mut(b);
    (&mut l[a], &mut r[0])
}
