//! Trajectory datasets: the [`Dataset`] type, its .npz layouts, validation, and collection of
//! new trajectories by running a policy in an environment.

pub(crate) mod collect;
mod dataset;
mod error;
mod layout;
mod validate;

pub use collect::{collect, collect_random, Budget, CollectError};
pub use dataset::{mean_std, Dataset, DatasetBuilder, Precision, ReturnSummary, SummaryKind};
pub use error::DataError;
pub use layout::Layout;
