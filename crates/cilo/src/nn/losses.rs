//! Losses with PyTorch's `reduction="mean"`, each returning the loss and its gradient.

use super::error::{NnError, Result};
use super::float::Float;

/// Training targets of one mini-batch.
#[derive(Clone, Copy, Debug)]
pub enum Targets<'a, T> {
    /// Regression targets, `rows x output`, row-major.
    Values(&'a [T]),
    /// Class indices, one per row (cross-entropy).
    Classes(&'a [usize]),
}

impl<'a, T> From<&'a [T]> for Targets<'a, T> {
    fn from(v: &'a [T]) -> Self {
        Targets::Values(v)
    }
}

impl<'a, T> From<&'a Vec<T>> for Targets<'a, T> {
    fn from(v: &'a Vec<T>) -> Self {
        Targets::Values(v)
    }
}

impl<'a, T> From<&'a [usize]> for Targets<'a, T>
where
    T: Float,
{
    fn from(v: &'a [usize]) -> Self {
        Targets::Classes(v)
    }
}

/// Which loss.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Loss {
    /// `mean |pred - target|` (`nn.L1Loss`); gradient `sign(pred - target) / N`, 0 at 0.
    L1,
    /// `mean (pred - target)^2` (`nn.MSELoss`).
    Mse,
    /// `nn.CrossEntropyLoss` on logits with class-index targets, mean over rows.
    CrossEntropy,
}

impl Loss {
    /// Name for messages.
    pub fn name(self) -> &'static str {
        match self {
            Loss::L1 => "L1",
            Loss::Mse => "MSE",
            Loss::CrossEntropy => "cross-entropy",
        }
    }

    /// Loss value (unscaled) and `grad = scale * dloss/dpred` written to `grad`.
    /// `pred` is `rows x width`.
    pub fn evaluate<T: Float>(
        self,
        pred: &[T],
        width: usize,
        targets: Targets<'_, T>,
        scale: f64,
        grad: &mut Vec<T>,
    ) -> Result<f64> {
        grad.clear();
        grad.resize(pred.len(), T::ZERO);
        match (self, targets) {
            (Loss::L1 | Loss::Mse, Targets::Values(t)) => {
                if t.len() != pred.len() {
                    return Err(NnError::Shape {
                        what: "targets",
                        expected: pred.len(),
                        got: t.len(),
                    });
                }
                let n = pred.len().max(1) as f64;
                let mut sum = 0.0f64;
                if self == Loss::L1 {
                    let k = T::from_f64(scale / n);
                    for ((g, p), t) in grad.iter_mut().zip(pred).zip(t) {
                        let d = *p - *t;
                        sum += d.to_f64().abs();
                        *g = d.sign() * k;
                    }
                } else {
                    let k = T::from_f64(2.0 * scale / n);
                    for ((g, p), t) in grad.iter_mut().zip(pred).zip(t) {
                        let d = *p - *t;
                        sum += d.to_f64() * d.to_f64();
                        *g = d * k;
                    }
                }
                Ok(sum / n)
            }
            (Loss::CrossEntropy, Targets::Classes(labels)) => {
                let rows = pred.len() / width.max(1);
                if labels.len() != rows {
                    return Err(NnError::Shape {
                        what: "class labels",
                        expected: rows,
                        got: labels.len(),
                    });
                }
                if let Some(&label) = labels.iter().find(|&&l| l >= width) {
                    return Err(NnError::Label {
                        label,
                        classes: width,
                    });
                }
                let k = scale / rows.max(1) as f64;
                let mut sum = 0.0f64;
                for ((row, g), &label) in pred
                    .chunks_exact(width)
                    .zip(grad.chunks_exact_mut(width))
                    .zip(labels)
                {
                    let mx = row.iter().fold(f64::NEG_INFINITY, |a, v| a.max(v.to_f64()));
                    let z: f64 = row.iter().map(|v| (v.to_f64() - mx).exp()).sum();
                    let lse = mx + z.ln();
                    sum += lse - row[label].to_f64();
                    for (j, (gj, v)) in g.iter_mut().zip(row).enumerate() {
                        let p = (v.to_f64() - lse).exp();
                        let onehot = if j == label { 1.0 } else { 0.0 };
                        *gj = T::from_f64((p - onehot) * k);
                    }
                }
                Ok(sum / rows.max(1) as f64)
            }
            (loss, Targets::Values(_)) => Err(NnError::LossTargets {
                loss: loss.name(),
                targets: "value",
            }),
            (loss, Targets::Classes(_)) => Err(NnError::LossTargets {
                loss: loss.name(),
                targets: "class",
            }),
        }
    }
}
