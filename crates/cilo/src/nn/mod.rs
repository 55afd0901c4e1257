//! The networks M, pi and D: layers, losses, Adam, checkpoints.
