//! Low-latency eval-mode inference of one input row: the call a control loop makes every step.
//!
//! For one state the arithmetic is small and the cost is reading the weights. pi's folded f32
//! weights are 4.2 MB, more than a core's L2 (2 MB here), so [`Network::predict`] streams them
//! from L3 on every call. [`FastPredictor`] changes three things:
//!
//! - **Layout.** Each layer's weights are stored as panels of 128 outputs by all inputs, so a
//!   matrix-vector product is a run of broadcast multiply-adds with no horizontal sums.
//! - **Precision (optional).** [`Precision::F16`] stores the weights as IEEE half floats (rounded
//!   to nearest) and converts them back to f32 as they are read; inputs, sums, biases and
//!   activations stay f32. It halves the bytes per call; it is not exact (see below).
//! - **Two cores (optional).** With `threads = 2` every layer's output panels are split between
//!   the caller's thread and one helper thread that spins between calls (and parks after
//!   [`SPIN_BEFORE_PARK`] without work). With F16 each core's share, about 1 MB, stays in its own
//!   L2 from call to call.
//!
//! Agreement: with F32 the result equals [`Network::predict`]'s up to the order of the sums (f32
//! rounding). With F16 each weight carries a relative error of at most 2^-11; the outputs of
//! pi differ from f32 by about 1e-4 (measured by `tests/latency.rs` and printed by
//! `cilo bench nn`). Use F16 where that is acceptable, as on a robot's control loop; training
//! and the reported results never use it.

use super::activations::Activation;
use super::error::{NnError, Result};
use super::network::Network;
use std::cell::UnsafeCell;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Outputs per weight panel (8 AVX-512 registers of 16 lanes).
const PANEL: usize = 128;
/// Lanes of one register.
const LANES: usize = 16;
/// How long the helper thread spins waiting for the next call before it parks.
pub const SPIN_BEFORE_PARK: Duration = Duration::from_micros(500);

/// How the weights are stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Precision {
    /// f32, as trained.
    F32,
    /// IEEE 754 half precision, converted to f32 on the fly (arithmetic in f32).
    F16,
    /// bfloat16 (f32's exponent, 8 bits of mantissa), stored in pairs of inputs and unpacked by a
    /// shift and a mask, which is cheaper than the f16 conversion (arithmetic in f32).
    Bf16,
}

/// Weights of one layer in panel layout: panel `b` holds `inp x width_b` values, input-major.
enum Weights {
    F32(Vec<f32>),
    F16(Vec<u16>),
    /// Lane `c` of pair `q`: `bf16(w[c, 2q]) << 16 | bf16(w[c, 2q + 1])`; panel `b` starts at
    /// `offset / 2` (in pairs of inputs).
    Bf16(Vec<u32>),
}

/// One panel: the outputs `col0 .. col0 + lanes` (padded to whole registers) of a layer.
struct Panel {
    col0: usize,
    /// Real outputs in this panel (the rest of its registers are padding).
    width: usize,
    /// Registers (of 16 lanes) per input.
    regs: usize,
    /// Start of the panel in the layer's weights.
    offset: usize,
}

struct Layer {
    inp: usize,
    out: usize,
    act: Activation,
    bias: Vec<f32>,
    panels: Vec<Panel>,
    weights: Weights,
    /// Panels `0..split` run on the caller's thread, the rest on the helper.
    split: usize,
}

/// What the caller's thread and the helper share. Each layer's output buffer is written in
/// disjoint panel ranges by the two threads and read only after the barrier that ends the layer.
struct Shared {
    layers: Vec<Layer>,
    /// `bufs[0]` is the input, `bufs[l + 1]` the output of layer `l` (padded to whole registers).
    bufs: Vec<UnsafeCell<Vec<f32>>>,
    /// Calls started; the helper runs a call when this moves.
    epoch: AtomicU64,
    /// Layers each worker has finished, counted over all calls (call `c`, from 1, ends at
    /// `layers * c`), each on its own cache line.
    done: [Flag; 2],
    sleeping: AtomicBool,
    stop: AtomicBool,
    workers: usize,
}

/// A counter alone on its cache line (the two workers poll each other's).
#[repr(align(128))]
struct Flag(AtomicU64);

// SAFETY: the buffers in `bufs` are only written in disjoint ranges between two barriers and read
// after them (see `run_layers`); every other field is atomic or immutable after construction.
unsafe impl Sync for Shared {}

/// Eval-mode inference of one row at a time, laid out for latency (see the module docs).
pub struct FastPredictor {
    shared: Arc<Shared>,
    helper: Option<JoinHandle<()>>,
    calls: u64,
    input: usize,
    output: usize,
}

impl std::fmt::Debug for FastPredictor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FastPredictor")
            .field("input", &self.input)
            .field("output", &self.output)
            .field("workers", &self.shared.workers)
            .finish()
    }
}

impl FastPredictor {
    /// Builds the predictor from the network's current eval-mode weights (attention blocks
    /// folded, dropout off). Later changes to the network do not reach it. `threads` is 1 or 2.
    pub fn new(net: &mut Network<f32>, precision: Precision, threads: usize) -> Result<Self> {
        if !(1..=2).contains(&threads) {
            return Err(NnError::Config(format!(
                "fast predictor threads: expected 1 or 2, got {threads}"
            )));
        }
        let folded = net.eval_layers().ok_or_else(|| {
            NnError::Config("fast predictor: the network has no eval-mode linear stack".into())
        })?;
        let mut layers = Vec::with_capacity(folded.len());
        for (w, b, inp, out, act) in folded {
            layers.push(Layer::new(&w, b, inp, out, act, precision, threads)?);
        }
        let input = layers.first().map_or(0, |l| l.inp);
        let output = layers.last().map_or(0, |l| l.out);
        let mut bufs = vec![UnsafeCell::new(vec![0.0f32; input])];
        for l in &layers {
            bufs.push(UnsafeCell::new(vec![0.0f32; l.out.div_ceil(LANES) * LANES]));
        }
        let shared = Arc::new(Shared {
            layers,
            bufs,
            epoch: AtomicU64::new(0),
            done: [Flag(AtomicU64::new(0)), Flag(AtomicU64::new(0))],
            sleeping: AtomicBool::new(false),
            stop: AtomicBool::new(false),
            workers: threads,
        });
        let helper = if threads == 2 {
            let s = Arc::clone(&shared);
            Some(
                std::thread::Builder::new()
                    .name("cilo-fast-predict".into())
                    .spawn(move || helper_loop(&s))
                    .map_err(|e| {
                        NnError::Config(format!("fast predictor: no helper thread: {e}"))
                    })?,
            )
        } else {
            None
        };
        Ok(FastPredictor {
            shared,
            helper,
            calls: 0,
            input,
            output,
        })
    }

    /// Input width.
    pub fn input(&self) -> usize {
        self.input
    }

    /// Output width.
    pub fn output(&self) -> usize {
        self.output
    }

    /// The network's output for one input row.
    pub fn predict(&mut self, x: &[f32]) -> Result<&[f32]> {
        if x.len() != self.input {
            return Err(NnError::Shape {
                what: "fast predictor input",
                expected: self.input,
                got: x.len(),
            });
        }
        let s = &*self.shared;
        // SAFETY: the helper is idle (the previous call ended with a barrier both passed) and
        // reads the input only after the epoch store below.
        unsafe { (*s.bufs[0].get()).copy_from_slice(x) };
        self.calls += 1;
        let base = s.layers.len() as u64 * (self.calls - 1);
        if s.workers == 2 {
            s.epoch.store(self.calls, Ordering::SeqCst);
            if s.sleeping.load(Ordering::SeqCst) {
                if let Some(h) = &self.helper {
                    h.thread().unpark();
                }
            }
        }
        run_layers(s, 0, base);
        // SAFETY: after the last barrier nobody writes the output buffer until the next call.
        let out = unsafe { &*s.bufs[s.layers.len()].get() };
        Ok(&out[..self.output])
    }
}

impl Drop for FastPredictor {
    fn drop(&mut self) {
        if let Some(h) = self.helper.take() {
            self.shared.stop.store(true, Ordering::SeqCst);
            self.shared.epoch.fetch_add(1, Ordering::SeqCst);
            h.thread().unpark();
            let _ = h.join();
        }
    }
}

impl Layer {
    fn new(
        w: &[f32],
        bias: Vec<f32>,
        inp: usize,
        out: usize,
        act: Activation,
        precision: Precision,
        threads: usize,
    ) -> Result<Layer> {
        // `w` is `[out, inp]`, row-major. Panel b: element (p, c) at offset + p * regs * 16 + c.
        let mut panels = Vec::new();
        let mut packed = Vec::new();
        let mut col0 = 0;
        while col0 < out {
            let width = PANEL.min(out - col0);
            let regs = width.div_ceil(LANES);
            panels.push(Panel {
                col0,
                width,
                regs,
                offset: packed.len(),
            });
            for p in 0..inp {
                for c in 0..regs * LANES {
                    packed.push(if c < width {
                        w[(col0 + c) * inp + p]
                    } else {
                        0.0
                    });
                }
            }
            col0 += width;
        }
        let weights = match precision {
            Precision::F32 => Weights::F32(packed),
            Precision::Bf16 => {
                let bits = |v: f32| u32::from(half::bf16::from_f32(v).to_bits());
                let mut pairs = Vec::with_capacity(packed.len() / 2 + LANES * PANEL);
                for pan in &mut panels {
                    let stride = pan.regs * LANES;
                    let start = pairs.len();
                    for q in 0..inp.div_ceil(2) {
                        for c in 0..stride {
                            let a = packed[pan.offset + 2 * q * stride + c];
                            let b = if 2 * q + 1 < inp {
                                packed[pan.offset + (2 * q + 1) * stride + c]
                            } else {
                                0.0
                            };
                            pairs.push(bits(a) << 16 | bits(b));
                        }
                    }
                    pan.offset = start;
                }
                Weights::Bf16(pairs)
            }
            Precision::F16 => {
                if let Some(v) = packed.iter().find(|v| !v.is_finite() || v.abs() > 65504.0) {
                    return Err(NnError::Config(format!(
                        "fast predictor: weight {v} is outside the f16 range (|w| <= 65504)"
                    )));
                }
                Weights::F16(
                    packed
                        .iter()
                        .map(|&v| half::f16::from_f32(v).to_bits())
                        .collect(),
                )
            }
        };
        // Split the panels so both threads read about the same number of weights.
        let split = if threads == 2 {
            panels.len().div_ceil(2)
        } else {
            panels.len()
        };
        Ok(Layer {
            inp,
            out,
            act,
            bias,
            panels,
            weights,
            split,
        })
    }

    /// Computes panels `range` of this layer: `y[col] = act(sum_p x[p] w[col, p] + b[col])`.
    ///
    /// # Safety
    /// `y` must point to this layer's output buffer, and no other thread may touch the panels'
    /// columns while this runs.
    unsafe fn run(&self, x: &[f32], y: *mut f32, range: std::ops::Range<usize>) {
        for pan in &self.panels[range] {
            let dst = y.add(pan.col0);
            match &self.weights {
                Weights::F32(w) => panel_f32(&w[pan.offset..], x, pan.regs, dst),
                Weights::F16(w) => panel_f16(&w[pan.offset..], x, pan.regs, dst),
                Weights::Bf16(w) => panel_bf16(&w[pan.offset..], x, pan.regs, dst),
            }
            let ys = std::slice::from_raw_parts_mut(dst, pan.width);
            self.act
                .forward_with_bias(ys, &self.bias[pan.col0..pan.col0 + pan.width]);
        }
    }
}

/// Runs every layer of one call on worker `worker` (0 is the caller). After each layer a worker
/// waits for the other only when it needs the other's panels: for its own share of the next
/// layer, or (the caller) for the final output. `base` counts the layers of earlier calls.
fn run_layers(s: &Shared, worker: usize, base: u64) {
    let n = s.layers.len();
    let mine = |l: usize| {
        let layer = &s.layers[l];
        if worker == 0 {
            0..layer.split
        } else {
            layer.split..layer.panels.len()
        }
    };
    for (l, layer) in s.layers.iter().enumerate() {
        let range = mine(l);
        // SAFETY: layer l reads bufs[l], complete once both workers passed layer l - 1 (waited
        // for below), and writes its own panels of bufs[l + 1]; the other worker writes only the
        // other panels. Nobody writes bufs[l] again before the next call.
        unsafe {
            let x = &(&*s.bufs[l].get())[..layer.inp];
            let y = (*s.bufs[l + 1].get()).as_mut_ptr();
            layer.run(x, y, range);
        }
        if s.workers == 2 {
            let finished = base + l as u64 + 1;
            s.done[worker].0.store(finished, Ordering::Release);
            let other_worked = if worker == 0 {
                layer.split < layer.panels.len()
            } else {
                layer.split > 0
            };
            let needed = if l + 1 < n {
                !mine(l + 1).is_empty()
            } else {
                worker == 0
            };
            if other_worked && needed {
                let other = &s.done[1 - worker].0;
                let mut spins = 0u32;
                while other.load(Ordering::Acquire) < finished {
                    // On an oversubscribed machine the other worker may be descheduled.
                    spins += 1;
                    if spins > 4096 {
                        std::thread::yield_now();
                    } else {
                        std::hint::spin_loop();
                    }
                }
            }
        }
    }
}

/// The helper: waits for a call (spinning, then parked), runs its panels, repeats until stopped.
fn helper_loop(s: &Shared) {
    let mut seen = 0u64;
    loop {
        let mut since = Instant::now();
        let mut spins = 0u32;
        let epoch = loop {
            let e = s.epoch.load(Ordering::Acquire);
            if e != seen {
                break e;
            }
            spins += 1;
            if spins.is_multiple_of(1024) && since.elapsed() > SPIN_BEFORE_PARK {
                s.sleeping.store(true, Ordering::SeqCst);
                if s.epoch.load(Ordering::SeqCst) == seen {
                    std::thread::park();
                }
                s.sleeping.store(false, Ordering::SeqCst);
                since = Instant::now();
            }
            std::hint::spin_loop();
        };
        if s.stop.load(Ordering::SeqCst) {
            return;
        }
        seen = epoch;
        run_layers(s, 1, s.layers.len() as u64 * (epoch - 1));
    }
}

/// One panel of f32 weights: `dst[c] = sum_p x[p] w[p * regs * 16 + c]` for `c < regs * 16`.
///
/// # Safety
/// `w` holds `x.len() * regs * 16` values and `dst` has room for `regs * 16`.
unsafe fn panel_f32(w: &[f32], x: &[f32], regs: usize, dst: *mut f32) {
    #[cfg(target_arch = "x86_64")]
    if super::sgemm::available() {
        return simd::panel_f32(w, x, regs, dst);
    }
    panel_portable(w, x, regs, dst, |v| v);
}

/// [`panel_f32`] with f16 weights.
///
/// # Safety
/// As [`panel_f32`].
unsafe fn panel_f16(w: &[u16], x: &[f32], regs: usize, dst: *mut f32) {
    #[cfg(target_arch = "x86_64")]
    if super::sgemm::available() {
        return simd::panel_f16(w, x, regs, dst);
    }
    panel_portable(w, x, regs, dst, |v| half::f16::from_bits(v).to_f32());
}

/// The portable form of [`panel_f32`] and [`panel_f16`], with `widen` turning a stored weight
/// into f32.
///
/// # Safety
/// As [`panel_f32`].
unsafe fn panel_portable<W: Copy>(
    w: &[W],
    x: &[f32],
    regs: usize,
    dst: *mut f32,
    widen: impl Fn(W) -> f32,
) {
    let stride = regs * LANES;
    let out = std::slice::from_raw_parts_mut(dst, stride);
    out.fill(0.0);
    for (p, &xp) in x.iter().enumerate() {
        for (o, &wv) in out.iter_mut().zip(&w[p * stride..(p + 1) * stride]) {
            *o += xp * widen(wv);
        }
    }
}

/// [`panel_f32`] with bf16 weights in pairs of inputs (see [`Weights::Bf16`]).
///
/// # Safety
/// `w` holds `x.len().div_ceil(2) * regs * 16` values and `dst` has room for `regs * 16`.
unsafe fn panel_bf16(w: &[u32], x: &[f32], regs: usize, dst: *mut f32) {
    #[cfg(target_arch = "x86_64")]
    if super::sgemm::available() {
        return simd::panel_bf16(w, x, regs, dst);
    }
    let stride = regs * LANES;
    let out = std::slice::from_raw_parts_mut(dst, stride);
    out.fill(0.0);
    for (q, xs) in x.chunks(2).enumerate() {
        for (o, &wv) in out.iter_mut().zip(&w[q * stride..(q + 1) * stride]) {
            *o += xs[0] * f32::from_bits(wv & 0xFFFF_0000);
            if let Some(&x1) = xs.get(1) {
                *o += x1 * f32::from_bits(wv << 16);
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod simd {
    use std::arch::x86_64::*;

    /// Accumulates `R` registers over all inputs; `load(p, r)` gives register `r` of input `p`.
    #[inline(always)]
    unsafe fn panel<const R: usize>(
        x: &[f32],
        dst: *mut f32,
        load: impl Fn(usize, usize) -> __m512,
    ) {
        let mut acc = [_mm512_setzero_ps(); R];
        for (p, &xp) in x.iter().enumerate() {
            let xb = _mm512_set1_ps(xp);
            for (r, a) in acc.iter_mut().enumerate() {
                *a = _mm512_fmadd_ps(xb, load(p, r), *a);
            }
        }
        for (r, a) in acc.iter().enumerate() {
            _mm512_storeu_ps(dst.add(r * 16), *a);
        }
    }

    macro_rules! by_regs {
        ($regs:expr, $body:ident) => {
            match $regs {
                1 => $body!(1),
                2 => $body!(2),
                3 => $body!(3),
                4 => $body!(4),
                5 => $body!(5),
                6 => $body!(6),
                7 => $body!(7),
                _ => $body!(8),
            }
        };
    }

    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn panel_f32(w: &[f32], x: &[f32], regs: usize, dst: *mut f32) {
        debug_assert!(w.len() >= x.len() * regs * 16);
        let wp = w.as_ptr();
        let stride = regs * 16;
        macro_rules! go {
            ($r:literal) => {
                panel::<$r>(x, dst, |p, r| _mm512_loadu_ps(wp.add(p * stride + r * 16)))
            };
        }
        by_regs!(regs, go)
    }

    #[inline(always)]
    unsafe fn pairs<const R: usize>(w: *const u32, x: &[f32], stride: usize, dst: *mut f32) {
        let hi = _mm512_set1_epi32(0xFFFF_0000u32 as i32);
        let mut acc = [_mm512_setzero_ps(); R];
        let full = x.len() / 2;
        for q in 0..full {
            let xa = _mm512_set1_ps(*x.get_unchecked(2 * q));
            let xb = _mm512_set1_ps(*x.get_unchecked(2 * q + 1));
            for (r, a) in acc.iter_mut().enumerate() {
                let v = _mm512_loadu_si512(w.add(q * stride + r * 16) as *const _);
                let wa = _mm512_castsi512_ps(_mm512_and_si512(v, hi));
                let wb = _mm512_castsi512_ps(_mm512_slli_epi32::<16>(v));
                *a = _mm512_fmadd_ps(xb, wb, _mm512_fmadd_ps(xa, wa, *a));
            }
        }
        if !x.len().is_multiple_of(2) {
            let xa = _mm512_set1_ps(x[x.len() - 1]);
            for (r, a) in acc.iter_mut().enumerate() {
                let v = _mm512_loadu_si512(w.add(full * stride + r * 16) as *const _);
                *a = _mm512_fmadd_ps(xa, _mm512_castsi512_ps(_mm512_and_si512(v, hi)), *a);
            }
        }
        for (r, a) in acc.iter().enumerate() {
            _mm512_storeu_ps(dst.add(r * 16), *a);
        }
    }

    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn panel_bf16(w: &[u32], x: &[f32], regs: usize, dst: *mut f32) {
        debug_assert!(w.len() >= x.len().div_ceil(2) * regs * 16);
        let wp = w.as_ptr();
        let stride = regs * 16;
        macro_rules! go {
            ($r:literal) => {
                pairs::<$r>(wp, x, stride, dst)
            };
        }
        by_regs!(regs, go)
    }

    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn panel_f16(w: &[u16], x: &[f32], regs: usize, dst: *mut f32) {
        debug_assert!(w.len() >= x.len() * regs * 16);
        let wp = w.as_ptr();
        let stride = regs * 16;
        macro_rules! go {
            ($r:literal) => {
                panel::<$r>(x, dst, |p, r| {
                    _mm512_cvtph_ps(_mm256_loadu_si256(
                        wp.add(p * stride + r * 16) as *const __m256i
                    ))
                })
            };
        }
        by_regs!(regs, go)
    }
}
