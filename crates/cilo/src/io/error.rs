//! The error type of `cilo::io`: every variant names the file (and, inside an .npz, the entry).

use thiserror::Error;

/// The dtypes that `cilo::io` reads and writes, as a sentence for error messages.
pub const SUPPORTED_DTYPES: &str = "float32 '<f4', float64 '<f8', bool '|b1', int64 '<i8', int32 '<i4', uint8 '|u1' (little-endian, C order)";

/// Why reading or writing a .npy / .npz file failed.
///
/// `file` is the path as given; for an entry of an .npz it reads `archive.npz[entry.npy]`.
#[derive(Debug, Error)]
pub enum IoError {
    /// The operating system refused to open, read, write or rename the file.
    #[error("{file}: {action}: {source}")]
    Os {
        /// The file.
        file: String,
        /// What was being done, e.g. "opening for reading".
        action: &'static str,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The file does not start with the .npy magic bytes `\x93NUMPY`.
    #[error("{file}: not a .npy file (it does not start with the magic bytes \\x93NUMPY)")]
    BadMagic {
        /// The file.
        file: String,
    },
    /// A .npy format version other than 1.0, 2.0 or 3.0.
    #[error("{file}: unsupported .npy format version {major}.{minor} (supported: 1.0, 2.0, 3.0)")]
    UnsupportedVersion {
        /// The file.
        file: String,
        /// Major version byte.
        major: u8,
        /// Minor version byte.
        minor: u8,
    },
    /// The header dictionary could not be parsed.
    #[error("{file}: malformed .npy header: {reason}")]
    BadHeader {
        /// The file.
        file: String,
        /// What was wrong.
        reason: String,
    },
    /// The array is stored in Fortran (column-major) order.
    #[error("{file}: the array is stored in Fortran order; only C order is supported (save it with np.ascontiguousarray)")]
    FortranOrder {
        /// The file.
        file: String,
    },
    /// The dtype is not one `cilo::io` handles.
    #[error("{file}: unsupported dtype '{descr}'; supported: {SUPPORTED_DTYPES}")]
    UnsupportedDtype {
        /// The file.
        file: String,
        /// The dtype descriptor found in the header.
        descr: String,
    },
    /// A multi-byte dtype stored big-endian.
    #[error("{file}: big-endian dtype '{descr}' is not supported; convert it with a.astype(a.dtype.newbyteorder('<'))")]
    BigEndian {
        /// The file.
        file: String,
        /// The dtype descriptor found in the header.
        descr: String,
    },
    /// An object array, i.e. pickled Python objects, which are never loaded.
    #[error("{file}: object arrays (dtype '{descr}', pickled Python objects) are refused")]
    ObjectArray {
        /// The file.
        file: String,
        /// The dtype descriptor found in the header.
        descr: String,
    },
    /// The product of the shape (times the item size) overflows.
    #[error("{file}: shape {shape:?} is too large (its byte size overflows)")]
    ShapeOverflow {
        /// The file.
        file: String,
        /// The declared shape.
        shape: Vec<usize>,
    },
    /// The header declares more data than the file (or zip entry) can hold; refused before allocating.
    #[error("{file}: the header declares shape {shape:?} ({needed} bytes of data) but the file can hold at most {available} bytes")]
    TooLarge {
        /// The file.
        file: String,
        /// The declared shape.
        shape: Vec<usize>,
        /// Bytes the shape needs.
        needed: u64,
        /// Bytes available at most.
        available: u64,
    },
    /// The data ended early.
    #[error("{file}: data truncated: expected {expected} bytes, got {got}")]
    Truncated {
        /// The file.
        file: String,
        /// Bytes the shape needs.
        expected: u64,
        /// Bytes found.
        got: u64,
    },
    /// Bytes follow the array data.
    #[error("{file}: {extra} unexpected bytes after the array data")]
    TrailingData {
        /// The file.
        file: String,
        /// How many bytes follow.
        extra: u64,
    },
    /// A bool array holds a byte other than 0 or 1.
    #[error("{file}: bool element {index} is the byte {value}, expected 0 or 1")]
    BadBool {
        /// The file.
        file: String,
        /// Element index.
        index: usize,
        /// The byte found.
        value: u8,
    },
    /// The file is not a (complete) zip archive.
    #[error("{file}: not a valid .npz (zip) archive: {reason}")]
    NotZip {
        /// The file.
        file: String,
        /// What the zip reader said.
        reason: String,
    },
    /// A zip entry whose name could escape the archive (absolute, or with `..`).
    #[error("{file}: refusing zip entry with unsafe path '{entry}'")]
    UnsafeEntry {
        /// The archive.
        file: String,
        /// The entry name.
        entry: String,
    },
    /// Two entries map to the same key.
    #[error("{file}: duplicate key '{key}'")]
    DuplicateKey {
        /// The archive.
        file: String,
        /// The key.
        key: String,
    },
    /// A key that cannot be written as an .npz entry name.
    #[error("{file}: invalid key '{key}': {reason}")]
    BadKey {
        /// The archive.
        file: String,
        /// The key.
        key: String,
        /// Why it is refused.
        reason: &'static str,
    },
    /// An array whose data length does not match its shape (on writing).
    #[error("{file}: array of shape {shape:?} needs {expected} elements but holds {got}")]
    ShapeMismatch {
        /// The file.
        file: String,
        /// The shape.
        shape: Vec<usize>,
        /// Product of the shape.
        expected: usize,
        /// Length of the data.
        got: usize,
    },
}

/// An array's dtype does not convert to the type asked for.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ConvertError {
    /// The dtype cannot be converted at all.
    #[error("dtype {found} cannot be read as {wanted}")]
    Dtype {
        /// The array's dtype name.
        found: &'static str,
        /// The type asked for.
        wanted: &'static str,
    },
    /// A value does not convert exactly.
    #[error("element {index} ({value}) cannot be read as {wanted}")]
    Value {
        /// Element index.
        index: usize,
        /// The value, printed.
        value: String,
        /// The type asked for.
        wanted: &'static str,
    },
    /// A scalar was asked for but the array has another size.
    #[error("expected a single value, got an array of shape {shape:?}")]
    NotScalar {
        /// The shape.
        shape: Vec<usize>,
    },
}

pub(crate) fn os<'a>(
    file: &'a str,
    action: &'static str,
) -> impl FnOnce(std::io::Error) -> IoError + 'a {
    move |source| IoError::Os {
        file: file.to_string(),
        action,
        source,
    }
}
