//! The .npz format: a zip archive of .npy entries (`key.npy`), stored or deflated.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufReader, BufWriter, Write};
use std::path::Path;

use zip::result::ZipError;
use zip::write::SimpleFileOptions;
use zip::{CompressionMethod, ZipArchive, ZipWriter};

use super::array::{NpyArray, NpyView};
use super::atomic::write_atomic;
use super::error::{os, IoError};
use super::npy;

/// Deflate cannot expand data by more than about 1032:1; a header declaring more is refused.
const MAX_DEFLATE_RATIO: u64 = 1032;

/// Is an entry name safe (relative, no `..`, no drive or backslash tricks)?
fn safe_entry_name(name: &str) -> bool {
    !name.is_empty()
        && !name.starts_with('/')
        && !name.contains('\\')
        && !name.contains('\0')
        && !name.contains(':')
        && name.split('/').all(|c| c != "..")
}

fn zip_reason(e: &ZipError) -> String {
    match e {
        ZipError::InvalidArchive(_) => {
            format!("{e} (the file is not a zip archive, or it is truncated)")
        }
        _ => e.to_string(),
    }
}

/// Reads every array of an .npz file. Keys are the entry names without the `.npy` suffix.
pub fn read_npz(path: &Path) -> Result<BTreeMap<String, NpyArray>, IoError> {
    let file = path.display().to_string();
    let f = File::open(path).map_err(os(&file, "opening for reading"))?;
    let mut zip = ZipArchive::new(BufReader::new(f)).map_err(|e| IoError::NotZip {
        file: file.clone(),
        reason: zip_reason(&e),
    })?;
    let mut out = BTreeMap::new();
    for i in 0..zip.len() {
        let mut entry = zip.by_index(i).map_err(|e| IoError::NotZip {
            file: file.clone(),
            reason: zip_reason(&e),
        })?;
        let name = entry
            .name()
            .map_err(|e| IoError::NotZip {
                file: file.clone(),
                reason: format!("entry {i} has an unreadable name: {e}"),
            })?
            .to_string();
        if !safe_entry_name(&name) || entry.enclosed_name().is_none() {
            return Err(IoError::UnsafeEntry {
                file: file.clone(),
                entry: name,
            });
        }
        if entry.is_dir() {
            continue;
        }
        let location = format!("{file}[{name}]");
        let max_bytes = match entry.compression() {
            CompressionMethod::Stored => entry.compressed_size(),
            _ => entry
                .compressed_size()
                .saturating_mul(MAX_DEFLATE_RATIO)
                .saturating_add(1024),
        };
        let to_zip_error = |e: IoError| match e {
            IoError::Os { source, .. } => IoError::NotZip {
                file: location.clone(),
                reason: format!("corrupt entry: {source}"),
            },
            other => other,
        };
        let (header, used) = npy::read_header(&mut entry, &location).map_err(to_zip_error)?;
        let array = npy::read_data(
            &mut entry,
            &header,
            max_bytes.saturating_sub(used),
            &location,
        )
        .map_err(to_zip_error)?;
        let key = name.strip_suffix(".npy").unwrap_or(&name).to_string();
        if out.insert(key.clone(), array).is_some() {
            return Err(IoError::DuplicateKey { file, key });
        }
    }
    Ok(out)
}

/// Writes arrays to an .npz file (uncompressed entries `key.npy`, like `numpy.savez`), atomically.
pub fn write_npz(path: &Path, arrays: &[(&str, &NpyArray)]) -> Result<(), IoError> {
    let views: Vec<(&str, NpyView<'_>)> = arrays.iter().map(|(k, a)| (*k, a.view())).collect();
    write_npz_views(path, &views)
}

/// [`write_npz`] for borrowed arrays: the data go from the caller's buffers to the file through
/// a small buffer, so writing needs no second copy of them in memory.
pub fn write_npz_views(path: &Path, arrays: &[(&str, NpyView<'_>)]) -> Result<(), IoError> {
    let file = path.display().to_string();
    let mut seen = std::collections::BTreeSet::new();
    for (key, _) in arrays {
        if key.is_empty() || !safe_entry_name(key) || key.contains('/') {
            return Err(IoError::BadKey {
                file,
                key: key.to_string(),
                reason: "keys must be non-empty and contain no '/', '\\', ':' or '..'",
            });
        }
        if !seen.insert(*key) {
            return Err(IoError::DuplicateKey {
                file,
                key: key.to_string(),
            });
        }
    }
    // Headers first, so that shape errors surface before any file is created.
    let headers = arrays
        .iter()
        .map(|(key, a)| npy::header(a, &format!("{file}[{key}.npy]")))
        .collect::<Result<Vec<_>, IoError>>()?;
    write_atomic(path, |f, file| {
        let zip_err = |e: ZipError| IoError::Os {
            file: file.to_string(),
            action: "writing the zip archive",
            source: std::io::Error::other(e),
        };
        let mut zip = ZipWriter::new(BufWriter::new(f));
        for ((key, a), header) in arrays.iter().zip(&headers) {
            let size = header.len() as u64 + (a.data.len() * a.data.dtype().size()) as u64;
            let options = SimpleFileOptions::default()
                .compression_method(CompressionMethod::Stored)
                .large_file(size >= u32::MAX as u64);
            zip.start_file(format!("{key}.npy"), options)
                .map_err(zip_err)?;
            zip.write_all(header).map_err(os(file, "writing"))?;
            npy::write_data(a.data, &mut zip).map_err(os(file, "writing"))?;
        }
        let mut w = zip.finish().map_err(zip_err)?;
        w.flush().map_err(os(file, "writing"))
    })
}
