//! One layer of the predictor: its weights packed in panels, in the chosen precision, and the
//! call that computes a range of its panels.

use super::kernels;
use super::{Precision, LANES, PANEL};
use crate::nn::activations::Activation;
use crate::nn::error::{NnError, Result};

/// Layers with fewer inputs or outputs than this stay f32 under [`Precision::Int8`]: the first
/// (the state) and the last (the action) are a small share of the weights and the most sensitive
/// to rounding.
const INT8_MIN_WIDTH: usize = 64;

/// Weights of one layer in panel layout (see [`Panel`]).
pub(super) enum Weights {
    /// Panel element `(p, c)` at `offset + p * regs * 16 + c`.
    F32(Vec<f32>),
    /// As `F32`, IEEE half floats.
    F16(Vec<u16>),
    /// Lane `c` of pair `q`: `bf16(w[c, 2q]) << 16 | bf16(w[c, 2q + 1])`; a panel's pairs start
    /// at its `offset`.
    Bf16(Vec<u32>),
    /// Lane `c` of group `g`: the four int8 weights `w[c, 4g .. 4g + 4]`, input `4g` in the low
    /// byte. Row `c` is `scale[c] * q[c, ..]`.
    Int8 {
        groups: Vec<u32>,
        /// Per output (padded to whole registers): the row's scale, `max |w[c, ..]| / 127`.
        scale: Vec<f32>,
        /// Per output: `128 * sum_p q[c, p]`, what the inputs' offset of 128 adds to the sums.
        offset_sum: Vec<i32>,
    },
}

/// One panel: the outputs `col0 .. col0 + width` (padded to whole registers) of a layer.
pub(super) struct Panel {
    pub(super) col0: usize,
    /// Real outputs in this panel (the rest of its registers are padding).
    pub(super) width: usize,
    /// Registers (of 16 lanes) per input.
    pub(super) regs: usize,
    /// Start of the panel in the layer's weights.
    pub(super) offset: usize,
}

/// One eval-mode linear layer with its activation.
pub(super) struct Layer {
    pub(super) inp: usize,
    pub(super) out: usize,
    act: Activation,
    bias: Vec<f32>,
    pub(super) panels: Vec<Panel>,
    weights: Weights,
    /// Panels `0..split` run on the caller's thread, the rest on the helper.
    pub(super) split: usize,
}

/// One worker's own buffer for a layer's quantised input ([`Precision::Int8`]).
#[derive(Default)]
pub(super) struct Scratch {
    /// The input as unsigned bytes, `round(x / s) + 128`, four to a group, padded with 128.
    pub(super) quantised: Vec<u32>,
}

impl Layer {
    /// Packs `w` (`[out, inp]`, row-major) and `bias` for `threads` workers.
    pub(super) fn new(
        w: &[f32],
        bias: Vec<f32>,
        inp: usize,
        out: usize,
        act: Activation,
        precision: Precision,
        threads: usize,
    ) -> Result<Layer> {
        let mut panels = Vec::new();
        let mut col0 = 0;
        while col0 < out {
            let width = PANEL.min(out - col0);
            panels.push(Panel {
                col0,
                width,
                regs: width.div_ceil(LANES),
                offset: 0,
            });
            col0 += width;
        }
        // Element (c, p) of panel `pan`, zero in the padding lanes and past the last input.
        let at = |pan: &Panel, p: usize, c: usize| -> f32 {
            if c < pan.width && p < inp {
                w[(pan.col0 + c) * inp + p]
            } else {
                0.0
            }
        };
        // Lays out every panel as `chunks` runs of `regs * 16` lanes, `value(pan, k, c)` for run
        // `k`, lane `c`.
        fn pack<T>(
            panels: &mut [Panel],
            chunks: usize,
            mut value: impl FnMut(&Panel, usize, usize) -> T,
        ) -> Vec<T> {
            let mut v = Vec::new();
            for pan in panels {
                pan.offset = v.len();
                for k in 0..chunks {
                    for c in 0..pan.regs * LANES {
                        v.push(value(pan, k, c));
                    }
                }
            }
            v
        }
        let int8 = precision == Precision::Int8 && inp >= INT8_MIN_WIDTH && out >= INT8_MIN_WIDTH;
        let weights = match precision {
            _ if int8 => {
                let padded = out.div_ceil(LANES) * LANES;
                let mut scale = vec![0.0f32; padded];
                let mut offset_sum = vec![0i32; padded];
                let mut q = vec![0i8; out * inp];
                for c in 0..out {
                    let row = &w[c * inp..(c + 1) * inp];
                    if let Some(v) = row.iter().find(|v| !v.is_finite()) {
                        return Err(NnError::Config(format!(
                            "fast predictor: weight {v} cannot be quantised to int8"
                        )));
                    }
                    let max = row.iter().fold(0.0f32, |m, v| m.max(v.abs()));
                    let s = max / 127.0;
                    scale[c] = s;
                    let inv = if max > 0.0 { 127.0 / max } else { 0.0 };
                    for (qv, &v) in q[c * inp..(c + 1) * inp].iter_mut().zip(row) {
                        *qv = (v * inv).round_ties_even().clamp(-127.0, 127.0) as i8;
                    }
                    let sum: i32 = q[c * inp..(c + 1) * inp]
                        .iter()
                        .map(|&v| i32::from(v))
                        .sum();
                    offset_sum[c] = 128 * sum;
                }
                let byte = |pan: &Panel, p: usize, c: usize| -> u32 {
                    if c < pan.width && p < inp {
                        u32::from(q[(pan.col0 + c) * inp + p] as u8)
                    } else {
                        0
                    }
                };
                let groups = pack(&mut panels, inp.div_ceil(4), |pan, g, c| {
                    (0..4).fold(0u32, |acc, k| acc | byte(pan, 4 * g + k, c) << (8 * k))
                });
                Weights::Int8 {
                    groups,
                    scale,
                    offset_sum,
                }
            }
            Precision::F32 | Precision::Int8 => Weights::F32(pack(&mut panels, inp, at)),
            Precision::Bf16 => {
                let bits = |v: f32| u32::from(half::bf16::from_f32(v).to_bits());
                Weights::Bf16(pack(&mut panels, inp.div_ceil(2), |pan, q, c| {
                    bits(at(pan, 2 * q, c)) << 16 | bits(at(pan, 2 * q + 1, c))
                }))
            }
            Precision::F16 => {
                if let Some(v) = w.iter().find(|v| !v.is_finite() || v.abs() > 65504.0) {
                    return Err(NnError::Config(format!(
                        "fast predictor: weight {v} is outside the f16 range (|w| <= 65504)"
                    )));
                }
                Weights::F16(pack(&mut panels, inp, |pan, p, c| {
                    half::f16::from_f32(at(pan, p, c)).to_bits()
                }))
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

    /// Room a worker's [`Scratch`] needs for this layer's input.
    pub(super) fn scratch_len(&self) -> usize {
        self.inp.div_ceil(4)
    }

    /// Computes panels `range` of this layer: `y[col] = act(sum_p x[p] w[col, p] + b[col])`.
    ///
    /// # Safety
    /// `y` must point to this layer's output buffer, no other thread may touch the panels'
    /// columns while this runs, and `scratch` must hold [`Layer::scratch_len`] values.
    pub(super) unsafe fn run(
        &self,
        x: &[f32],
        y: *mut f32,
        range: std::ops::Range<usize>,
        scratch: &mut Scratch,
    ) {
        if range.is_empty() {
            return;
        }
        // Int8: the input's own scale, the same on both workers (they quantise it alike).
        let sx = match &self.weights {
            Weights::Int8 { .. } => kernels::quantise(x, &mut scratch.quantised),
            _ => 0.0,
        };
        for pan in &self.panels[range] {
            let dst = y.add(pan.col0);
            match &self.weights {
                Weights::F32(w) => kernels::panel_f32(&w[pan.offset..], x, pan.regs, dst),
                Weights::F16(w) => kernels::panel_f16(&w[pan.offset..], x, pan.regs, dst),
                Weights::Bf16(w) => kernels::panel_bf16(&w[pan.offset..], x, pan.regs, dst),
                Weights::Int8 {
                    groups,
                    scale,
                    offset_sum,
                } => kernels::panel_int8(
                    &groups[pan.offset..],
                    &scratch.quantised[..self.scratch_len()],
                    kernels::Rescale {
                        scale: &scale[pan.col0..],
                        offset_sum: &offset_sum[pan.col0..],
                        input_scale: sx,
                    },
                    pan.regs,
                    dst,
                ),
            }
            let ys = std::slice::from_raw_parts_mut(dst, pan.width);
            self.act
                .forward_with_bias(ys, &self.bias[pan.col0..pan.col0 + pan.width]);
        }
    }
}
