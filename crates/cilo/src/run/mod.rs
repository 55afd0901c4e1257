//! What a run leaves on disk: its metrics log, TensorBoard events, plots, atomic writes, the
//! machine it trained on, the memory it took, and the lock that keeps one trainer per run
//! directory.

pub mod atomic;
pub mod lock;
pub mod machine;
pub mod memory;
pub mod metrics_log;
pub mod plot;
pub mod tensorboard;
