//! The error type of every fallible function in this crate.

/// What went wrong when computing a signature, a log-signature or a gradient.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SigError {
    /// The dimension of the path is zero.
    #[error("path dimension must be at least 1, got 0")]
    ZeroDimension,
    /// The truncation depth is zero.
    #[error("signature depth must be at least 1, got 0")]
    ZeroDepth,
    /// The path has no points.
    #[error("a path needs at least one point, got 0")]
    EmptyPath,
    /// A batch with no paths was given where at least one is needed.
    #[error("batch size must be at least 1, got 0")]
    EmptyBatch,
    /// A buffer does not have the length its shape implies.
    #[error("buffer `{what}` has length {got}, expected {expected}")]
    BadLength {
        /// Which argument is wrong.
        what: &'static str,
        /// The length that the shape implies.
        expected: usize,
        /// The length that was given.
        got: usize,
    },
    /// The length of a path buffer is not a multiple of its dimension.
    #[error("path buffer of length {len} is not a whole number of points of dimension {d}")]
    RaggedPath {
        /// The buffer length.
        len: usize,
        /// The point dimension.
        d: usize,
    },
    /// An input value is NaN or infinite.
    #[error("input `{what}` has a non-finite value at index {index}")]
    NonFinite {
        /// Which argument holds the value.
        what: &'static str,
        /// Its index in the flat buffer.
        index: usize,
    },
    /// The result would have more elements than can be addressed or allocated.
    #[error("result too large: dimension {d} at depth {depth} overflows or cannot be allocated")]
    TooLarge {
        /// The path dimension.
        d: usize,
        /// The truncation depth.
        depth: usize,
    },
    /// Two signatures that were to be combined have different shapes.
    #[error("signatures do not match: (d, depth) = ({d1}, {k1}) vs ({d2}, {k2})")]
    ShapeMismatch {
        /// Dimension of the first.
        d1: usize,
        /// Depth of the first.
        k1: usize,
        /// Dimension of the second.
        d2: usize,
        /// Depth of the second.
        k2: usize,
    },
}
