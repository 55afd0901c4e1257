//! A network with its optimiser and loss: what the CILO loop trains and queries.

use super::adam::{Adam, AdamConfig};
use super::config::NetConfig;
use super::error::{NnError, Result};
use super::float::Float;
use super::layers::Grad;
use super::losses::{Loss, Targets};
use super::network::Network;
use rand::seq::SliceRandom;
use rand::Rng;

/// How a model is trained.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrainConfig {
    /// The loss.
    pub loss: Loss,
    /// The loss is multiplied by this before the backward pass (the authors use 100 for M and
    /// pi); the reported loss is the unscaled one.
    pub loss_scale: f64,
    /// The optimiser.
    pub adam: AdamConfig,
    /// Rows per forward/backward pass: a larger mini-batch is run in slices of this many rows
    /// whose gradients are summed before the one Adam step. Without dropout (M, pi) the step
    /// is the whole batch's: same mean loss and gradient, only the order of the sums differs,
    /// so results agree to rounding. With dropout the masks are drawn slice by slice. It bounds
    /// the activation memory whatever the batch size. `None`: the whole batch at once.
    #[serde(default)]
    pub micro_batch: Option<usize>,
}

impl TrainConfig {
    /// `loss` with Adam at learning rate `lr` (PyTorch defaults otherwise), no scaling, no clamp.
    pub fn new(loss: Loss, lr: f64) -> Self {
        TrainConfig {
            loss,
            loss_scale: 1.0,
            adam: AdamConfig::new(lr),
            micro_batch: None,
        }
    }

    /// The authors' settings for M and pi: loss x100 and gradients clamped to [-1, 1].
    pub fn authors(mut self) -> Self {
        self.loss_scale = 100.0;
        self.adam.grad_clamp = Some(1.0);
        self
    }
}

/// A trainable network: [`Network`] + [`Adam`] + [`Loss`].
#[derive(Debug)]
pub struct Model<T> {
    net: Network<T>,
    opt: Adam<T>,
    train: TrainConfig,
    dloss: Vec<T>,
    bx: Vec<T>,
    by: Vec<T>,
    bc: Vec<usize>,
    /// Gradient sums over the slices of a micro-batched step, one per parameter.
    acc: Vec<Vec<T>>,
}

impl<T: Float> Model<T> {
    /// Builds a freshly initialised model.
    pub fn new(net: NetConfig, train: TrainConfig) -> Result<Self> {
        Self::from_network(Network::new(net)?, train)
    }

    /// Wraps an existing network (e.g. loaded from a checkpoint) with a fresh optimiser.
    pub fn from_network(net: Network<T>, train: TrainConfig) -> Result<Self> {
        if train.loss == Loss::CrossEntropy && net.output_width() < 2 {
            return Err(NnError::Config(
                "cross-entropy needs at least two outputs".into(),
            ));
        }
        if !train.loss_scale.is_finite() {
            return Err(NnError::Config("loss_scale must be finite".into()));
        }
        Ok(Model {
            opt: Adam::new(train.adam.clone())?,
            net,
            train,
            dloss: Vec::new(),
            bx: Vec::new(),
            by: Vec::new(),
            bc: Vec::new(),
            acc: Vec::new(),
        })
    }

    /// The network.
    pub fn network(&self) -> &Network<T> {
        &self.net
    }

    /// The network, mutably.
    pub fn network_mut(&mut self) -> &mut Network<T> {
        &mut self.net
    }

    /// The optimiser.
    pub fn optimizer(&self) -> &Adam<T> {
        &self.opt
    }

    /// The optimiser, mutably (e.g. to change the learning rate).
    pub fn optimizer_mut(&mut self) -> &mut Adam<T> {
        &mut self.opt
    }

    /// The training configuration.
    pub fn train_config(&self) -> &TrainConfig {
        &self.train
    }

    /// One optimisation step on a mini-batch (dropout active): forward, loss, backward, Adam.
    /// `x` is `rows x input`; returns the unscaled mean loss.
    pub fn train_step<'a>(&mut self, x: &[T], targets: impl Into<Targets<'a, T>>) -> Result<f64>
    where
        T: 'a,
    {
        let targets = targets.into();
        let rows = x.len() / self.net.input_width().max(1);
        match self.train.micro_batch {
            Some(slice) if slice > 0 && slice < rows => self.sliced_step(x, targets, rows, slice),
            _ => {
                let loss = self.forward_backward(x, targets, 1.0)?;
                self.opt.step(self.net.params_mut())?;
                Ok(loss)
            }
        }
    }

    /// Forward, loss (scaled by `weight` on top of the configured scale) and backward.
    fn forward_backward(&mut self, x: &[T], targets: Targets<'_, T>, weight: f64) -> Result<f64> {
        let width = self.net.output_width();
        let out = self.net.forward(x, true)?;
        let loss = self.train.loss.evaluate(
            out,
            width,
            targets,
            self.train.loss_scale * weight,
            &mut self.dloss,
        )?;
        self.net.backward(&self.dloss)?;
        Ok(loss)
    }

    /// A step over `rows` rows in slices of `slice`: each slice's gradient is weighted by its
    /// share of the rows and summed; Adam then steps once on the sum.
    fn sliced_step(
        &mut self,
        x: &[T],
        targets: Targets<'_, T>,
        rows: usize,
        slice: usize,
    ) -> Result<f64> {
        let (wi, wo) = (self.net.input_width(), self.net.output_width());
        if x.len() != rows * wi {
            return Err(NnError::Shape {
                what: "inputs (rows x input width)",
                expected: rows * wi,
                got: x.len(),
            });
        }
        let mut acc = std::mem::take(&mut self.acc);
        let mut loss = 0.0;
        for (k, start) in (0..rows).step_by(slice).enumerate() {
            let end = (start + slice).min(rows);
            let share = (end - start) as f64 / rows as f64;
            let part = match targets {
                Targets::Values(t) => {
                    Targets::Values(t.get(start * wo..end * wo).ok_or(NnError::Shape {
                        what: "targets",
                        expected: rows * wo,
                        got: t.len(),
                    })?)
                }
                Targets::Classes(c) => {
                    Targets::Classes(c.get(start..end).ok_or(NnError::Shape {
                        what: "class labels",
                        expected: rows,
                        got: c.len(),
                    })?)
                }
            };
            loss += share * self.forward_backward(&x[start * wi..end * wi], part, share)?;
            let params = self.net.params();
            acc.resize_with(params.len(), Vec::new);
            for (sum, p) in acc.iter_mut().zip(params) {
                let Grad::Dense(g) = &p.grad else {
                    return Err(NnError::Config(format!(
                        "micro_batch needs dense gradients; {} keeps its gradient factored",
                        p.name
                    )));
                };
                if k == 0 || sum.len() != g.len() {
                    sum.clear();
                    sum.extend_from_slice(g);
                } else {
                    sum.iter_mut().zip(g).for_each(|(s, v)| *s += *v);
                }
            }
        }
        for (sum, p) in acc.iter_mut().zip(self.net.params_mut()) {
            if let Grad::Dense(g) = &mut p.grad {
                std::mem::swap(g, sum);
            }
        }
        self.acc = acc;
        self.opt.step(self.net.params_mut())?;
        Ok(loss)
    }

    /// The outputs of the last forward pass (e.g. D's logits during its training step).
    pub fn last_outputs(&self) -> &[T] {
        self.net.outputs()
    }

    /// Batched inference (eval mode: no dropout). `x` is `rows x input`; returns `rows x output`.
    pub fn predict(&mut self, x: &[T]) -> Result<&[T]> {
        self.net.predict(x)
    }

    /// Inference for one row (`x.len() == input`).
    pub fn predict_one(&mut self, x: &[T]) -> Result<&[T]> {
        if x.len() != self.net.input_width() {
            return Err(NnError::Shape {
                what: "single input row",
                expected: self.net.input_width(),
                got: x.len(),
            });
        }
        self.net.predict(x)
    }

    /// One pass over a data set in shuffled mini-batches (PyTorch `DataLoader(shuffle=True)`:
    /// a fresh permutation from `rng`, the last batch may be smaller). Returns the mean of the
    /// batch losses.
    pub fn train_epoch<'a>(
        &mut self,
        x: &[T],
        targets: impl Into<Targets<'a, T>>,
        batch_size: usize,
        rng: &mut impl Rng,
    ) -> Result<f64>
    where
        T: 'a,
    {
        let targets = targets.into();
        let wi = self.net.input_width();
        let wo = self.net.output_width();
        if !x.len().is_multiple_of(wi) {
            return Err(NnError::Shape {
                what: "inputs (rows x input width)",
                expected: wi * (x.len() / wi),
                got: x.len(),
            });
        }
        let rows = x.len() / wi;
        match targets {
            Targets::Values(t) if t.len() != rows * wo => {
                return Err(NnError::Shape {
                    what: "targets",
                    expected: rows * wo,
                    got: t.len(),
                })
            }
            Targets::Classes(c) if c.len() != rows => {
                return Err(NnError::Shape {
                    what: "class labels",
                    expected: rows,
                    got: c.len(),
                })
            }
            _ => {}
        }
        let source = DenseRows { x, targets, wi, wo };
        self.train_epoch_from(&source, batch_size, rng)
    }

    /// [`Model::train_epoch`] over rows that `source` assembles batch by batch, so a pass over
    /// a large or composite data set never materialises it as one matrix. The same permutation
    /// and the same rows give the same result as `train_epoch` on the materialised matrix.
    pub fn train_epoch_from(
        &mut self,
        source: &impl BatchSource<T>,
        batch_size: usize,
        rng: &mut impl Rng,
    ) -> Result<f64> {
        self.train_steps_from(source, batch_size, None, rng)
    }

    /// [`Model::train_epoch_from`] stopped after the first `max_steps` mini-batches of the
    /// shuffled pass (all of them when `None`): a uniform sample of the rows without replacement.
    /// Returns the mean loss over the steps taken.
    pub fn train_steps_from(
        &mut self,
        source: &impl BatchSource<T>,
        batch_size: usize,
        max_steps: Option<usize>,
        rng: &mut impl Rng,
    ) -> Result<f64> {
        if batch_size == 0 {
            return Err(NnError::Config("batch_size must be positive".into()));
        }
        let classes = source.classes();
        let mut total = 0.0;
        let mut n = 0usize;
        let batches = shuffled_batches(source.rows(), batch_size, rng);
        let steps = max_steps.unwrap_or(usize::MAX);
        for batch in batches.into_iter().take(steps) {
            let (mut bx, mut by, mut bc) = (
                std::mem::take(&mut self.bx),
                std::mem::take(&mut self.by),
                std::mem::take(&mut self.bc),
            );
            bx.clear();
            by.clear();
            bc.clear();
            source.gather(&batch, &mut bx, &mut by, &mut bc);
            let loss = if classes {
                self.train_step(&bx, Targets::Classes(&bc))
            } else {
                self.train_step(&bx, Targets::Values(&by))
            };
            (self.bx, self.by, self.bc) = (bx, by, bc);
            total += loss?;
            n += 1;
        }
        Ok(if n == 0 { 0.0 } else { total / n as f64 })
    }

    /// Frees every buffer that only lives for a pass: activations, gradients, mini-batches and
    /// the folded inference weights. Parameters and the optimiser state stay. The next call
    /// reallocates what it needs, so a model that idles between phases costs only its weights.
    pub fn release_buffers(&mut self) {
        self.net.release_buffers();
        for v in [&mut self.dloss, &mut self.bx, &mut self.by] {
            *v = Vec::new();
        }
        self.bc = Vec::new();
        self.acc = Vec::new();
    }
}

/// Where a training pass draws its mini-batches from.
pub trait BatchSource<T> {
    /// Number of rows.
    fn rows(&self) -> usize;
    /// Whether targets are class indices (cross-entropy) rather than values.
    fn classes(&self) -> bool;
    /// Appends, for each row index in `rows` in order, its input row to `x` and its target to
    /// `values` (a row of outputs) or `classes` (one index).
    fn gather(&self, rows: &[usize], x: &mut Vec<T>, values: &mut Vec<T>, classes: &mut Vec<usize>);
}

/// A materialised data set: `rows x wi` inputs and their targets.
struct DenseRows<'a, T> {
    x: &'a [T],
    targets: Targets<'a, T>,
    wi: usize,
    wo: usize,
}

impl<T: Float> BatchSource<T> for DenseRows<'_, T> {
    fn rows(&self) -> usize {
        self.x.len() / self.wi
    }

    fn classes(&self) -> bool {
        matches!(self.targets, Targets::Classes(_))
    }

    fn gather(
        &self,
        rows: &[usize],
        x: &mut Vec<T>,
        values: &mut Vec<T>,
        classes: &mut Vec<usize>,
    ) {
        let (wi, wo) = (self.wi, self.wo);
        for &r in rows {
            x.extend_from_slice(&self.x[r * wi..(r + 1) * wi]);
            match self.targets {
                Targets::Values(t) => values.extend_from_slice(&t[r * wo..(r + 1) * wo]),
                Targets::Classes(c) => classes.push(c[r]),
            }
        }
    }
}

/// A random permutation of `0..n` cut into batches of `batch_size` (the last may be smaller).
pub fn shuffled_batches(n: usize, batch_size: usize, rng: &mut impl Rng) -> Vec<Vec<usize>> {
    let mut idx: Vec<usize> = (0..n).collect();
    idx.shuffle(rng);
    idx.chunks(batch_size.max(1)).map(|c| c.to_vec()).collect()
}
