//! Low-latency eval-mode inference of one input row: the call a control loop makes every step.
//!
//! For one state the arithmetic is small and the cost is reading the weights. pi's folded f32
//! weights are 4.2 MB, more than a core's L2 (2 MB here), so [`Network::predict`] streams them
//! from L3 on every call. [`FastPredictor`] changes three things:
//!
//! - **Layout.** Each layer's weights are stored as panels of 128 outputs by all inputs, so a
//!   matrix-vector product is a run of broadcast multiply-adds with no horizontal sums
//!   (`pack.rs` lays them out, `kernels.rs` multiplies).
//! - **Precision (optional).** [`Precision::F16`] and [`Precision::Bf16`] store the weights at
//!   half size (rounded to nearest) and widen them to f32 as they are read; inputs, sums, biases
//!   and activations stay f32. [`Precision::Int8`] stores them at a quarter of the size and
//!   quantises each layer's input on every call (dynamic quantisation); sums are exact int32.
//! - **Two cores (optional).** With `threads = 2` every layer's output panels are split between
//!   the caller's thread and one helper thread that spins between calls (and parks after
//!   [`SPIN_BEFORE_PARK`] without work). At half size each core's share, about 1 MB, stays in
//!   its own L2 from call to call.
//!
//! Agreement with [`Network::predict`] on pi for Hopper (1024 random states, printed by `cilo
//! bench nn` as `max_abs_diff`, bounded by `tests/latency.rs`): F32 up to the order of the sums
//! (3e-7), F16 5e-5, Bf16 4e-4, Int8 2e-3. On returns (`cilo eval --precision`) none of them
//! moved P by more than the episodes' noise on the policies measured (README, Performance).
//! Training and the reported results never use them.

#[cfg(target_arch = "x86_64")]
mod avx2;
mod kernels;
mod pack;

use super::error::{NnError, Result};
use super::network::Network;
use pack::{Layer, Scratch};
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
    /// Dynamic int8 quantisation, the scheme CPU inference runtimes use (PyTorch's
    /// `quantize_dynamic` for `Linear` is the same idea, with one scale per matrix): each weight
    /// row is stored as int8 with its own scale (`max |w| / 127`); on every call each layer's
    /// input is quantised to bytes with one scale for the whole input (`max |x| / 127`); the
    /// products are summed exactly in int32 (AVX512_VNNI's `vpdpbusd`, 64 per instruction) and
    /// scaled back to f32, where biases and activations stay. Layers narrower than 64 inputs or
    /// outputs (pi's first and last) stay f32. A quarter of f32's bytes; the least exact option.
    Int8,
}

impl Precision {
    /// Every precision, in the order of [`Precision::name`]'s list.
    pub const ALL: [Precision; 4] = [
        Precision::F32,
        Precision::F16,
        Precision::Bf16,
        Precision::Int8,
    ];

    /// The name used on the command line and in reports: `f32`, `f16`, `bf16`, `int8`.
    pub fn name(self) -> &'static str {
        match self {
            Precision::F32 => "f32",
            Precision::F16 => "f16",
            Precision::Bf16 => "bf16",
            Precision::Int8 => "int8",
        }
    }
}

impl std::fmt::Display for Precision {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Precision {
    type Err = NnError;

    fn from_str(s: &str) -> Result<Self> {
        Precision::ALL
            .into_iter()
            .find(|p| p.name() == s)
            .ok_or_else(|| {
                NnError::Config(format!(
                    "precision: expected one of f32, f16, bf16, int8, got {s:?}"
                ))
            })
    }
}

/// What the caller's thread and the helper share. Each layer's output buffer is written in
/// disjoint panel ranges by the two threads and read only after the barrier that ends the layer.
struct Shared {
    layers: Vec<Layer>,
    /// `bufs[0]` is the input, `bufs[l + 1]` the output of layer `l` (padded to whole registers).
    bufs: Vec<UnsafeCell<Vec<f32>>>,
    /// Per worker, touched only by that worker.
    scratch: [UnsafeCell<Scratch>; 2],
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
// after them (see `run_layers`); `scratch[w]` is only touched by worker `w`; every other field is
// atomic or immutable after construction.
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
        let room = layers.iter().map(Layer::scratch_len).max().unwrap_or(0);
        let scratch = || {
            UnsafeCell::new(Scratch {
                quantised: vec![0; room],
            })
        };
        let shared = Arc::new(Shared {
            layers,
            bufs,
            scratch: [scratch(), scratch()],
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
        if let Some(i) = x.iter().position(|v| !v.is_finite()) {
            return Err(NnError::Config(format!(
                "fast predictor input: entry {i} is {}, expected a finite number",
                x[i]
            )));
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
            layer.run(x, y, range, &mut *s.scratch[worker].get());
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
