//! Reading entries of zip archives (SB3 agents, PyTorch files) with sizes bounded before
//! allocation and unsafe entry names refused.

use std::io::{Read, Seek};

use zip::ZipArchive;

use super::error::PolicyError;

/// Largest entry read into memory (the biggest zoo file is a few MB).
pub const MAX_ENTRY_BYTES: u64 = 1 << 30;

/// Opens a zip archive from a reader; `file` names it in errors. Every entry name is checked.
pub fn open<R: Read + Seek>(r: R, file: &str) -> Result<ZipArchive<R>, PolicyError> {
    let mut z = ZipArchive::new(r).map_err(|e| PolicyError::Zip {
        file: file.to_string(),
        reason: e.to_string(),
    })?;
    for i in 0..z.len() {
        let e = z.by_index_raw(i).map_err(|e| PolicyError::Zip {
            file: file.to_string(),
            reason: e.to_string(),
        })?;
        let name = e
            .name()
            .map_err(|e| PolicyError::Zip {
                file: file.to_string(),
                reason: e.to_string(),
            })?
            .to_string();
        let bad = name.starts_with('/')
            || name.contains('\\')
            || name.contains('\0')
            || name.split('/').any(|c| c == "..")
            || e.enclosed_name().is_none();
        if bad {
            return Err(PolicyError::UnsafeEntry {
                file: file.to_string(),
                entry: name,
            });
        }
    }
    Ok(z)
}

/// Names of all entries.
pub fn names<R: Read + Seek>(z: &ZipArchive<R>) -> Vec<String> {
    z.file_names()
        .filter_map(|n| n.ok().map(|c| c.into_owned()))
        .collect()
}

/// Reads one entry fully, refusing sizes above `limit` before allocating.
pub fn read_entry<R: Read + Seek>(
    z: &mut ZipArchive<R>,
    name: &str,
    file: &str,
    limit: u64,
) -> Result<Vec<u8>, PolicyError> {
    let entry = z.by_name(name).map_err(|e| match e {
        zip::result::ZipError::FileNotFound => PolicyError::Missing {
            file: file.to_string(),
            what: format!("zip entry '{name}'"),
        },
        e => PolicyError::Zip {
            file: file.to_string(),
            reason: e.to_string(),
        },
    })?;
    let declared = entry.size();
    if declared > limit {
        return Err(PolicyError::TooLarge {
            file: file.to_string(),
            what: format!("zip entry '{name}'"),
            needed: declared,
            available: limit,
        });
    }
    let mut out = Vec::with_capacity(declared as usize);
    entry
        .take(declared.saturating_add(1))
        .read_to_end(&mut out)
        .map_err(|e| PolicyError::Zip {
            file: file.to_string(),
            reason: format!("entry '{name}': {e}"),
        })?;
    if out.len() as u64 != declared {
        return Err(PolicyError::Zip {
            file: file.to_string(),
            reason: format!(
                "entry '{name}' declares {declared} bytes but holds {}",
                out.len()
            ),
        });
    }
    Ok(out)
}
