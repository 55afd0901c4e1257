//! A network with its optimiser and loss: what the CILO loop trains and queries.

use super::adam::{Adam, AdamConfig};
use super::config::NetConfig;
use super::error::{NnError, Result};
use super::float::Float;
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
}

impl TrainConfig {
    /// `loss` with Adam at learning rate `lr` (PyTorch defaults otherwise), no scaling, no clamp.
    pub fn new(loss: Loss, lr: f64) -> Self {
        TrainConfig {
            loss,
            loss_scale: 1.0,
            adam: AdamConfig::new(lr),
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
        let width = self.net.output_width();
        let out = self.net.forward(x, true)?;
        let loss = self.train.loss.evaluate(
            out,
            width,
            targets,
            self.train.loss_scale,
            &mut self.dloss,
        )?;
        self.net.backward(&self.dloss)?;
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
        if batch_size == 0 {
            return Err(NnError::Config("batch_size must be positive".into()));
        }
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
        let mut total = 0.0;
        let mut n = 0usize;
        for batch in shuffled_batches(rows, batch_size, rng) {
            let mut bx = std::mem::take(&mut self.bx);
            bx.clear();
            for &r in &batch {
                bx.extend_from_slice(&x[r * wi..(r + 1) * wi]);
            }
            let loss = match targets {
                Targets::Values(t) => {
                    let mut by = std::mem::take(&mut self.by);
                    by.clear();
                    for &r in &batch {
                        by.extend_from_slice(&t[r * wo..(r + 1) * wo]);
                    }
                    let l = self.train_step(&bx, Targets::Values(&by));
                    self.by = by;
                    l
                }
                Targets::Classes(c) => {
                    let mut bc = std::mem::take(&mut self.bc);
                    bc.clear();
                    bc.extend(batch.iter().map(|&r| c[r]));
                    let l = self.train_step(&bx, Targets::Classes(&bc));
                    self.bc = bc;
                    l
                }
            };
            self.bx = bx;
            total += loss?;
            n += 1;
        }
        Ok(if n == 0 { 0.0 } else { total / n as f64 })
    }
}

/// A random permutation of `0..n` cut into batches of `batch_size` (the last may be smaller).
pub fn shuffled_batches(n: usize, batch_size: usize, rng: &mut impl Rng) -> Vec<Vec<usize>> {
    let mut idx: Vec<usize> = (0..n).collect();
    idx.shuffle(rng);
    idx.chunks(batch_size.max(1)).map(|c| c.to_vec()).collect()
}
