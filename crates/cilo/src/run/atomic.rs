//! Writing a whole file so that readers see either the old or the new contents, never a partial
//! one: a thin `std::io` front of [`crate::io`]'s atomic writer.

use std::io::{self, Write};
use std::path::Path;

use crate::io::IoError;

/// Writes `bytes` to a temporary file beside `path`, syncs it, then renames it over `path`.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> io::Result<()> {
    crate::io::write_atomic(path, |f, file| {
        f.write_all(bytes).map_err(|source| IoError::Os {
            file: file.to_string(),
            action: "writing",
            source,
        })
    })
    .map_err(|e| io::Error::other(e.to_string()))
}
