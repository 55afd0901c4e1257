//! The networks M, pi and D: layers, losses, Adam, checkpoints.
//!
//! ```no_run
//! use cilo::nn::{Loss, Model, NetConfig, TrainConfig};
//! // M for Hopper (11-dim states, 3-dim actions), the authors' training settings.
//! let mut m: Model<f32> = Model::new(
//!     NetConfig::inverse_dynamics(11, 3).with_seed(1),
//!     TrainConfig::new(Loss::L1, 1e-3).authors(),
//! ).unwrap();
//! let x = vec![0.0f32; 4 * 22];
//! let y = vec![0.0f32; 4 * 3];
//! let loss = m.train_step(&x, &y).unwrap();
//! let a: Vec<f32> = m.predict(&x).unwrap().to_vec(); // 4 x 3 actions
//! let one = m.predict_one(&x[..22]).unwrap(); // fast path, one row
//! # let _ = (loss, a, one);
//! cilo::nn::checkpoint::save(m.network(), std::path::Path::new("m.safetensors")).unwrap();
//! cilo::nn::checkpoint::save_optimizer(m.optimizer(), std::path::Path::new("m.adam.safetensors")).unwrap();
//! ```
//!
//! See `README.md` in this directory for the design and the measurements.

#![warn(missing_docs)]

pub mod activations;
pub mod adam;
pub mod attention;
pub mod checkpoint;
pub mod config;
pub mod error;
pub mod float;
pub mod latency;
pub mod layers;
pub mod losses;
pub mod matmul;
pub mod model;
pub mod network;
#[cfg(target_arch = "x86_64")]
pub mod sgemm;

pub use activations::Activation;
pub use adam::{Adam, AdamConfig, StateStorage};
pub use config::{Arch, NetConfig};
pub use error::{NnError, Result};
pub use float::Float;
pub use latency::{FastPredictor, Precision};
pub use layers::{Grad, Param};
pub use losses::{Loss, Targets};
pub use model::{shuffled_batches, BatchSource, Model, TrainConfig};
pub use network::Network;
