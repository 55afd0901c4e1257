//! Atomic file writes: write a temporary file in the target's directory, sync, then rename.

use std::fs::{self, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use super::error::IoError;

static COUNTER: AtomicU64 = AtomicU64::new(0);

fn temp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".to_string());
    let unique = format!(
        ".{name}.{}.{}.tmp",
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::Relaxed)
    );
    match path.parent() {
        Some(dir) if !dir.as_os_str().is_empty() => dir.join(unique),
        _ => PathBuf::from(unique),
    }
}

/// Writes a file by calling `fill` on a temporary file next to `path`, then renaming it over
/// `path`. Readers never see a half-written file; on failure the temporary file is removed.
pub(crate) fn write_atomic<F>(path: &Path, fill: F) -> Result<(), IoError>
where
    F: FnOnce(&mut fs::File, &str) -> Result<(), IoError>,
{
    let file = path.display().to_string();
    let tmp = temp_path(path);
    let mut f = OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&tmp)
        .map_err(|source| IoError::Os {
            file: file.clone(),
            action: "creating a temporary file beside it",
            source,
        })?;
    let result = fill(&mut f, &file)
        .and_then(|()| {
            f.flush()
                .and_then(|()| f.sync_all())
                .map_err(|source| IoError::Os {
                    file: file.clone(),
                    action: "writing",
                    source,
                })
        })
        .and_then(|()| {
            drop(f);
            fs::rename(&tmp, path).map_err(|source| IoError::Os {
                file: file.clone(),
                action: "renaming the temporary file into place",
                source,
            })
        });
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result
}
