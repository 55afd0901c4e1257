//! What a run leaves on disk: its metrics log, TensorBoard events, plots, atomic writes.

pub mod atomic;
pub mod metrics_log;
pub mod plot;
pub mod tensorboard;
