//! The tasks, one module each, mirroring Gymnasium 1.4's `*_v5.py` classes.

pub(crate) mod ant;
pub(crate) mod half_cheetah;
pub(crate) mod hopper;
pub(crate) mod inverted_pendulum;
pub(crate) mod planar;
pub(crate) mod swimmer;
pub(crate) mod walker2d;
