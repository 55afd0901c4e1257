//! Small dense layers in f64 for expert inference.

use std::collections::BTreeMap;

use super::error::PolicyError;
use super::torch::Tensor;

/// Element-wise activation between layers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Activation {
    /// tanh
    Tanh,
    /// max(x, 0)
    Relu,
    /// x for x > 0, exp(x) - 1 otherwise
    Elu,
    /// x for x > 0, 0.01 x otherwise
    LeakyRelu,
    /// x
    Identity,
}

impl Activation {
    /// Applies the activation in place.
    pub fn apply(self, x: &mut [f64]) {
        match self {
            Activation::Tanh => x.iter_mut().for_each(|v| *v = v.tanh()),
            Activation::Relu => x.iter_mut().for_each(|v| *v = v.max(0.0)),
            Activation::Elu => x
                .iter_mut()
                .for_each(|v| *v = if *v > 0.0 { *v } else { v.exp_m1() }),
            Activation::LeakyRelu => x
                .iter_mut()
                .for_each(|v| *v = if *v > 0.0 { *v } else { 0.01 * *v }),
            Activation::Identity => {}
        }
    }

    /// Parses a PyTorch class name such as `torch.nn.modules.activation.ReLU`.
    pub fn from_torch_name(name: &str) -> Option<Self> {
        let last = name
            .trim_matches(|c: char| c == '<' || c == '>' || c == '\'' || c.is_whitespace())
            .trim_start_matches("class ")
            .trim_matches('\'')
            .rsplit('.')
            .next()?;
        match last {
            "Tanh" => Some(Activation::Tanh),
            "ReLU" => Some(Activation::Relu),
            "ELU" => Some(Activation::Elu),
            "LeakyReLU" => Some(Activation::LeakyRelu),
            "Identity" => Some(Activation::Identity),
            _ => None,
        }
    }
}

/// A linear layer `y = W x + b`, W stored (out, in) row-major like PyTorch.
#[derive(Debug, Clone, PartialEq)]
pub struct Dense {
    /// Input width.
    pub inputs: usize,
    /// Output width.
    pub outputs: usize,
    /// (outputs, inputs) weights.
    pub weight: Vec<f64>,
    /// Biases, or none for a bias-free layer.
    pub bias: Option<Vec<f64>>,
}

impl Dense {
    /// Builds a layer from `prefix.weight` and (if present) `prefix.bias`.
    pub fn from_state(
        sd: &BTreeMap<String, Tensor>,
        prefix: &str,
        file: &str,
    ) -> Result<Self, PolicyError> {
        let w = sd
            .get(&format!("{prefix}.weight"))
            .ok_or_else(|| PolicyError::Missing {
                file: file.to_string(),
                what: format!("tensor '{prefix}.weight'"),
            })?;
        let [outputs, inputs] = w.shape.as_slice() else {
            return Err(PolicyError::Invalid {
                file: file.to_string(),
                reason: format!("'{prefix}.weight' has shape {:?}, expected 2-D", w.shape),
            });
        };
        let bias = match sd.get(&format!("{prefix}.bias")) {
            Some(b) if b.shape.as_slice() == [*outputs] => Some(b.data.clone()),
            Some(b) => {
                return Err(PolicyError::Invalid {
                    file: file.to_string(),
                    reason: format!(
                        "'{prefix}.bias' has shape {:?}, expected ({outputs},)",
                        b.shape
                    ),
                })
            }
            None => None,
        };
        Ok(Dense {
            inputs: *inputs,
            outputs: *outputs,
            weight: w.data.clone(),
            bias,
        })
    }

    /// `W x + b`; `x` must have `inputs` entries.
    pub fn forward(&self, x: &[f64]) -> Vec<f64> {
        (0..self.outputs)
            .map(|o| {
                let row = &self.weight[o * self.inputs..(o + 1) * self.inputs];
                let dot: f64 = row.iter().zip(x).map(|(w, v)| w * v).sum();
                dot + self.bias.as_ref().map_or(0.0, |b| b[o])
            })
            .collect()
    }
}

/// Layers `prefix.0`, `prefix.2`, ... (PyTorch Sequential indices with activations between),
/// in index order. Empty when none exist.
pub fn sequential(
    sd: &BTreeMap<String, Tensor>,
    prefix: &str,
    file: &str,
) -> Result<Vec<Dense>, PolicyError> {
    let mut idx: Vec<usize> = sd
        .keys()
        .filter_map(|k| {
            k.strip_prefix(prefix)?
                .strip_prefix('.')?
                .strip_suffix(".weight")?
                .parse()
                .ok()
        })
        .collect();
    idx.sort_unstable();
    let layers = idx
        .iter()
        .map(|i| Dense::from_state(sd, &format!("{prefix}.{i}"), file))
        .collect::<Result<Vec<_>, _>>()?;
    for w in layers.windows(2) {
        if w[0].outputs != w[1].inputs {
            return Err(PolicyError::Invalid {
                file: file.to_string(),
                reason: format!(
                    "layers of '{prefix}' do not chain: {} outputs feed {} inputs",
                    w[0].outputs, w[1].inputs
                ),
            });
        }
    }
    Ok(layers)
}
