//! CILO: datasets, expert policies, networks and the training loop.

pub mod io;
pub mod nn;
