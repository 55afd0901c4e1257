//! Adam, exactly as PyTorch's single-tensor `torch.optim.Adam` (no weight decay, no amsgrad):
//!
//! ```text
//! g  = clamp(g, -c, c)                       (optional: the authors' elementwise clamp)
//! m  = m + (1 - beta1) * (g - m)             (torch's lerp)
//! v  = v * beta2 + (1 - beta2) * g * g
//! p -= lr / (1 - beta1^t) * m / (sqrt(v) / sqrt(1 - beta2^t) + eps)
//! ```
//!
//! The moments of a parameter live in memory, or (option [`StateStorage::File`]) in an unlinked
//! temporary file streamed block by block. The file form is the same arithmetic bit for bit; it
//! keeps D's 45M-weight first layer from holding 360 MB of moments in resident memory.

use super::error::{io_err, NnError, Result};
use super::float::{simd, Float};
use super::layers::{as_bytes, as_bytes_mut, unlinked_temp_file, Grad, Param};
use rayon::prelude::*;
use std::any::TypeId;
use std::fs::File;
use std::os::unix::fs::FileExt;
use std::path::PathBuf;

/// Where Adam keeps the two moments.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum StateStorage {
    /// In memory (default).
    Memory,
    /// Parameters with at least `min_len` elements keep their moments in an unlinked
    /// temporary file in `dir` (the page cache holds it, not the process); smaller ones in memory.
    File {
        /// Directory of the temporary file.
        dir: PathBuf,
        /// Size threshold in elements.
        min_len: usize,
    },
}

/// Adam's hyper-parameters (PyTorch defaults from [`AdamConfig::new`]).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AdamConfig {
    /// Learning rate.
    pub lr: f64,
    /// beta1 (0.9).
    pub beta1: f64,
    /// beta2 (0.999).
    pub beta2: f64,
    /// eps (1e-8), added after the bias-corrected square root.
    pub eps: f64,
    /// Elementwise gradient clamp to `[-c, c]` before the update (the authors use 1).
    pub grad_clamp: Option<f64>,
    /// Where the moments live.
    pub state: StateStorage,
}

impl AdamConfig {
    /// PyTorch's defaults with learning rate `lr`.
    pub fn new(lr: f64) -> Self {
        AdamConfig {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            grad_clamp: None,
            state: StateStorage::Memory,
        }
    }

    /// Sets the elementwise gradient clamp.
    pub fn with_grad_clamp(mut self, c: f64) -> Self {
        self.grad_clamp = Some(c);
        self
    }

    /// Sets where the moments are stored.
    pub fn with_state(mut self, state: StateStorage) -> Self {
        self.state = state;
        self
    }
}

#[derive(Debug)]
enum State<T> {
    Empty,
    Memory { m: Vec<T>, v: Vec<T> },
    File { file: File, len: usize },
}

/// The Adam optimiser and its per-parameter state.
#[derive(Debug)]
pub struct Adam<T> {
    config: AdamConfig,
    step: u64,
    states: Vec<State<T>>,
}

#[derive(Clone, Copy)]
struct Scalars<T> {
    one_minus_beta1: T,
    beta2: T,
    one_minus_beta2: T,
    bc2_sqrt: T,
    step_size: T,
    eps: T,
    lo: T,
    hi: T,
}

/// Rows of a factored gradient processed together.
const BLOCK_ROWS: usize = 16;
/// Rows per block when the moments live in a file: each worker holds three blocks (moments
/// and gradient), 3 x 1.4 MB for D's first layer on HalfCheetah at depth 4.
const FILE_BLOCK_ROWS: usize = 4;
/// Elements per parallel chunk of a dense update.
const CHUNK: usize = 1 << 15;

impl<T: Float> Adam<T> {
    /// A fresh optimiser (step 0, zero moments).
    pub fn new(config: AdamConfig) -> Result<Self> {
        if !(config.lr >= 0.0
            && config.eps >= 0.0
            && (0.0..1.0).contains(&config.beta1)
            && (0.0..1.0).contains(&config.beta2))
        {
            return Err(NnError::Config(format!(
                "bad Adam hyper-parameters {config:?}"
            )));
        }
        if let Some(c) = config.grad_clamp {
            if c.is_nan() || c <= 0.0 {
                return Err(NnError::Config("grad_clamp must be > 0".into()));
            }
        }
        Ok(Adam {
            config,
            step: 0,
            states: Vec::new(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &AdamConfig {
        &self.config
    }

    /// Changes the learning rate (takes effect at the next step).
    pub fn set_lr(&mut self, lr: f64) {
        self.config.lr = lr;
    }

    /// Number of steps taken.
    pub fn steps(&self) -> u64 {
        self.step
    }

    /// Bytes of moment state held in process memory.
    pub fn resident_state_bytes(&self) -> usize {
        self.states
            .iter()
            .map(|s| match s {
                State::Memory { m, v } => (m.len() + v.len()) * std::mem::size_of::<T>(),
                _ => 0,
            })
            .sum()
    }

    /// The moments (m, v) of parameter `i`, if kept in memory and initialised (for tests).
    pub fn moments(&self, i: usize) -> Option<(&[T], &[T])> {
        match self.states.get(i)? {
            State::Memory { m, v } => Some((m, v)),
            _ => None,
        }
    }

    /// Sets the step counter (used when restoring a checkpoint).
    pub fn set_steps(&mut self, step: u64) {
        self.step = step;
    }

    /// `(index, length)` of every parameter that has moments.
    pub(crate) fn state_lens(&self) -> Vec<(usize, usize)> {
        self.states
            .iter()
            .enumerate()
            .filter_map(|(i, s)| match s {
                State::Empty => None,
                State::Memory { m, .. } => Some((i, m.len())),
                State::File { len, .. } => Some((i, *len)),
            })
            .collect()
    }

    /// Creates zero moments of length `n` for parameter `i` (replacing any).
    pub(crate) fn reset_state(&mut self, i: usize, n: usize) -> Result<()> {
        if self.states.len() <= i {
            self.states.resize_with(i + 1, || State::Empty);
        }
        self.states[i] = match &self.config.state {
            StateStorage::File { dir, min_len } if n >= *min_len => new_state_file::<T>(dir, n)?,
            _ => State::Memory {
                m: vec![T::ZERO; n],
                v: vec![T::ZERO; n],
            },
        };
        Ok(())
    }

    /// Reads `out.len()` values of moment `which` (0: m, 1: v) of parameter `i` from `offset`.
    pub(crate) fn read_moment(
        &self,
        i: usize,
        which: usize,
        offset: usize,
        out: &mut [T],
    ) -> std::io::Result<()> {
        match self.states.get(i) {
            Some(State::Memory { m, v }) => {
                let src = if which == 0 { m } else { v };
                out.copy_from_slice(&src[offset..offset + out.len()]);
                Ok(())
            }
            Some(State::File { file, len }) => {
                let sz = std::mem::size_of::<T>();
                file.read_exact_at(as_bytes_mut(out), ((which * len + offset) * sz) as u64)
            }
            _ => Err(std::io::Error::other("no optimiser state")),
        }
    }

    /// Writes moment values (see [`Adam::read_moment`]).
    pub(crate) fn write_moment(
        &mut self,
        i: usize,
        which: usize,
        offset: usize,
        data: &[T],
    ) -> std::io::Result<()> {
        match self.states.get_mut(i) {
            Some(State::Memory { m, v }) => {
                let dst = if which == 0 { m } else { v };
                dst[offset..offset + data.len()].copy_from_slice(data);
                Ok(())
            }
            Some(State::File { file, len }) => {
                let sz = std::mem::size_of::<T>();
                file.write_all_at(as_bytes(data), ((which * *len + offset) * sz) as u64)
            }
            _ => Err(std::io::Error::other("no optimiser state")),
        }
    }

    /// One update of every trainable parameter from its gradient.
    pub fn step(&mut self, params: &mut [Param<T>]) -> Result<()> {
        self.step += 1;
        let t = self.step as f64;
        let c = &self.config;
        let clamp = c.grad_clamp.unwrap_or(f64::INFINITY);
        let k = Scalars {
            one_minus_beta1: T::from_f64(1.0 - c.beta1),
            beta2: T::from_f64(c.beta2),
            one_minus_beta2: T::from_f64(1.0 - c.beta2),
            bc2_sqrt: T::from_f64((1.0 - c.beta2.powf(t)).sqrt()),
            step_size: T::from_f64(c.lr / (1.0 - c.beta1.powf(t))),
            eps: T::from_f64(c.eps),
            lo: T::from_f64(-clamp),
            hi: T::from_f64(clamp),
        };
        if self.states.len() < params.len() {
            self.states.resize_with(params.len(), || State::Empty);
        }
        for (p, state) in params.iter_mut().zip(self.states.iter_mut()) {
            if !p.trainable {
                continue;
            }
            let n = p.len();
            if let State::Empty = state {
                *state = match &self.config.state {
                    // A weight kept in a file gets its moments in one too, whatever its size.
                    StateStorage::File { dir, min_len } if n >= *min_len || p.is_in_file() => {
                        new_state_file::<T>(dir, n)?
                    }
                    StateStorage::Memory if p.is_in_file() => return Err(in_memory_moments(p)),
                    _ => State::Memory {
                        m: vec![T::ZERO; n],
                        v: vec![T::ZERO; n],
                    },
                };
            }
            let rows = p.shape.first().copied().unwrap_or(1).max(1);
            let cols = n / rows;
            match state {
                State::Memory { .. } if p.is_in_file() => return Err(in_memory_moments(p)),
                State::Memory { m, v } => match &p.grad {
                    Grad::Dense(g) => {
                        if g.len() != n {
                            return Err(NnError::Shape {
                                what: "gradient (was backward run?)",
                                expected: n,
                                got: g.len(),
                            });
                        }
                        dense_update(&mut p.value, g, m, v, k);
                    }
                    grad @ Grad::Factored { .. } => {
                        let bl = BLOCK_ROWS * cols;
                        p.value
                            .par_chunks_mut(bl)
                            .zip(m.par_chunks_mut(bl))
                            .zip(v.par_chunks_mut(bl))
                            .enumerate()
                            .for_each_init(
                                || vec![T::ZERO; bl],
                                |buf, (bi, ((pw, mw), vw))| {
                                    let r0 = bi * BLOCK_ROWS;
                                    let nr = pw.len() / cols;
                                    let g = &mut buf[..nr * cols];
                                    grad_rows(grad, rows, cols, r0, nr, g);
                                    update(pw, g, mw, vw, k);
                                },
                            );
                    }
                },
                State::File { file, len } => {
                    let len = *len;
                    let file = &*file;
                    let sz = std::mem::size_of::<T>();
                    let bl = FILE_BLOCK_ROWS * cols;
                    let grad = &p.grad;
                    // One block of rows: its moments from the file, its gradient rebuilt, the
                    // update, the moments back. Blocks run in parallel, each worker with its
                    // own buffers.
                    let block = |(mbuf, vbuf, gbuf): &mut Buffers<T>,
                                 bi: usize,
                                 pw: &mut [T]|
                     -> std::io::Result<()> {
                        let r0 = bi * FILE_BLOCK_ROWS;
                        let ne = pw.len();
                        let nr = ne / cols;
                        let e0 = r0 * cols;
                        let (mb, vb, gb) = (&mut mbuf[..ne], &mut vbuf[..ne], &mut gbuf[..ne]);
                        file.read_exact_at(as_bytes_mut(mb), (e0 * sz) as u64)?;
                        file.read_exact_at(as_bytes_mut(vb), ((len + e0) * sz) as u64)?;
                        grad_rows(grad, rows, cols, r0, nr, gb);
                        update(pw, gb, mb, vb, k);
                        file.write_all_at(as_bytes(mb), (e0 * sz) as u64)?;
                        file.write_all_at(as_bytes(vb), ((len + e0) * sz) as u64)
                    };
                    let buffers = || -> Buffers<T> {
                        (vec![T::ZERO; bl], vec![T::ZERO; bl], vec![T::ZERO; bl])
                    };
                    let done = match &p.file {
                        None => p
                            .value
                            .par_chunks_mut(bl)
                            .enumerate()
                            .try_for_each_init(buffers, |bufs, (bi, pw)| block(bufs, bi, pw)),
                        // The values are in their own file too: each block is read, updated
                        // and written back.
                        Some(_) => {
                            let pf = p.value_file().expect("matched above");
                            (0..n.div_ceil(bl)).into_par_iter().try_for_each_init(
                                || (buffers(), vec![T::ZERO; bl]),
                                |(bufs, pbuf), bi| {
                                    let e0 = bi * bl;
                                    let pw = &mut pbuf[..bl.min(n - e0)];
                                    pf.read_exact_at(as_bytes_mut(pw), (e0 * sz) as u64)?;
                                    block(bufs, bi, pw)?;
                                    pf.write_all_at(as_bytes(pw), (e0 * sz) as u64)
                                },
                            )
                        }
                    };
                    done.map_err(|e| NnError::Io {
                        path: "<adam state file>".into(),
                        source: e,
                    })?;
                }
                State::Empty => unreachable!("initialised above"),
            }
        }
        Ok(())
    }
}

/// The error for a parameter kept in a file whose moments would be in memory.
fn in_memory_moments<T>(p: &Param<T>) -> NnError {
    NnError::Config(format!(
        "{} keeps its values in a file, so its Adam moments must be in one too \
         (StateStorage::File)",
        p.name
    ))
}

/// Three blocks of a worker: the two moments and the gradient.
type Buffers<T> = (Vec<T>, Vec<T>, Vec<T>);

fn new_state_file<T: Float>(dir: &std::path::Path, n: usize) -> Result<State<T>> {
    // Unlinked at once: the space is freed when the optimiser is dropped.
    let file = unlinked_temp_file(dir, "adam").map_err(|e| io_err(dir, e))?;
    file.set_len((2 * n * std::mem::size_of::<T>()) as u64)
        .map_err(|e| io_err(dir, e))?;
    Ok(State::File { file, len: n })
}

/// Fills `out` (`nr x cols`) with rows `r0..r0+nr` of the gradient.
fn grad_rows<T: Float>(
    grad: &Grad<T>,
    rows: usize,
    cols: usize,
    r0: usize,
    nr: usize,
    out: &mut [T],
) {
    match grad {
        Grad::Dense(g) => out.copy_from_slice(&g[r0 * cols..(r0 + nr) * cols]),
        Grad::Factored { coef, x, batch } => {
            out.fill(T::ZERO);
            for (r, orow) in out.chunks_exact_mut(cols).enumerate() {
                for b in 0..*batch {
                    let a = coef[b * rows + r0 + r];
                    if a == T::ZERO {
                        continue;
                    }
                    for (o, xv) in orow.iter_mut().zip(&x[b * cols..(b + 1) * cols]) {
                        *o += a * *xv;
                    }
                }
            }
        }
    }
}

fn dense_update<T: Float>(p: &mut [T], g: &[T], m: &mut [T], v: &mut [T], k: Scalars<T>) {
    if p.len() < 4 * CHUNK {
        update(p, g, m, v, k);
        return;
    }
    p.par_chunks_mut(CHUNK)
        .zip(g.par_chunks(CHUNK))
        .zip(m.par_chunks_mut(CHUNK))
        .zip(v.par_chunks_mut(CHUNK))
        .for_each(|(((p, g), m), v)| update(p, g, m, v, k));
}

/// The elementwise update (vectorised kernel for `f32`).
fn update<T: Float>(p: &mut [T], g: &[T], m: &mut [T], v: &mut [T], k: Scalars<T>) {
    if TypeId::of::<T>() == TypeId::of::<f32>() {
        let c = |x: T| x.to_f64() as f32;
        let ks = simd::AdamScalars {
            one_minus_beta1: c(k.one_minus_beta1),
            beta2: c(k.beta2),
            one_minus_beta2: c(k.one_minus_beta2),
            bc2_sqrt: c(k.bc2_sqrt),
            step_size: c(k.step_size),
            eps: c(k.eps),
            clamp_lo: c(k.lo),
            clamp_hi: c(k.hi),
        };
        // SAFETY: T is f32 (checked above).
        unsafe {
            simd::adam_f32(
                std::slice::from_raw_parts_mut(p.as_mut_ptr() as *mut f32, p.len()),
                std::slice::from_raw_parts(g.as_ptr() as *const f32, g.len()),
                std::slice::from_raw_parts_mut(m.as_mut_ptr() as *mut f32, m.len()),
                std::slice::from_raw_parts_mut(v.as_mut_ptr() as *mut f32, v.len()),
                ks,
            );
        }
        return;
    }
    for (((p, g), m), v) in p.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
        let gi = g.clamp_to(k.lo, k.hi);
        let mi = *m + k.one_minus_beta1 * (gi - *m);
        let vi = *v * k.beta2 + k.one_minus_beta2 * gi * gi;
        *m = mi;
        *v = vi;
        let denom = vi.sqrt() / k.bc2_sqrt + k.eps;
        *p -= k.step_size * (mi / denom);
    }
}
