//! Reading and writing .npy and .npz files (numpy's formats), with errors that name the file
//! and the problem, and without ever loading pickled objects.
//!
//! Supported: little-endian float32, float64, bool, int64, int32 and uint8 arrays in C order,
//! any number of dimensions including scalars (shape `()`), .npy versions 1.0 to 3.0, and .npz
//! archives with stored or deflated entries. Writes are atomic (temporary file, then rename).

mod array;
mod atomic;
mod error;
mod npy;
mod npz;

use std::fs::File;
use std::io::{BufReader, Write};
use std::path::Path;

pub use array::{ArrayData, ArrayRef, Dtype, NpyArray, NpyView};
pub(crate) use atomic::write_atomic;
pub use error::{ConvertError, IoError, SUPPORTED_DTYPES};
pub use npz::{read_npz, write_npz, write_npz_views};

use error::os;

/// Reads a .npy file.
pub fn read_npy(path: &Path) -> Result<NpyArray, IoError> {
    let file = path.display().to_string();
    let f = File::open(path).map_err(os(&file, "opening for reading"))?;
    let len = f
        .metadata()
        .map_err(os(&file, "reading the file size"))?
        .len();
    let mut r = BufReader::new(f);
    let (header, used) = npy::read_header(&mut r, &file)?;
    npy::read_data(&mut r, &header, len.saturating_sub(used), &file)
}

/// Writes a .npy file (format version 1.0), atomically.
pub fn write_npy(path: &Path, a: &NpyArray) -> Result<(), IoError> {
    let file = path.display().to_string();
    let bytes = npy::encode(a, &file)?;
    write_atomic(path, |f, file| {
        f.write_all(&bytes).map_err(os(file, "writing"))
    })
}

/// Parses .npy bytes held in memory; `name` is used in error messages.
pub fn parse_npy(bytes: &[u8], name: &str) -> Result<NpyArray, IoError> {
    let mut r = bytes;
    let (header, used) = npy::read_header(&mut r, name)?;
    npy::read_data(
        &mut r,
        &header,
        (bytes.len() as u64).saturating_sub(used),
        name,
    )
}

/// Serialises an array to .npy bytes in memory.
pub fn encode_npy(a: &NpyArray) -> Result<Vec<u8>, IoError> {
    npy::encode(a, "<memory>")
}
