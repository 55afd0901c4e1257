//! Truncated path signatures of piecewise-linear paths.
