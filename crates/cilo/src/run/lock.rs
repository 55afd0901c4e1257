//! One trainer per run directory: a lock file that holds the trainer's process id while it runs.
//!
//! Two processes writing one run's checkpoints and metrics would interleave them into a run that
//! neither trained. The lock is created with `create_new`, so only one can hold it; a lock left by
//! a process that no longer exists (killed, crashed) is taken over. Whether a process exists is
//! read from `/proc`; where there is none, a lock is always taken as held.

use std::io::Write;
use std::path::{Path, PathBuf};

/// The lock file's name inside a run directory.
pub const LOCK_FILE: &str = "train.lock";

/// Why a lock could not be taken.
#[derive(Debug, thiserror::Error)]
pub enum LockError {
    /// Another live process holds it.
    #[error("{path}: the run is being trained by process {pid}; wait for it to finish, or stop it (if no such process runs, delete this file)")]
    Held {
        /// The lock file.
        path: String,
        /// The holder's process id (as the file says).
        pid: String,
    },
    /// The file could not be created or read.
    #[error("{path}: {source}")]
    Io {
        /// The lock file.
        path: String,
        /// The underlying error.
        source: std::io::Error,
    },
}

/// A held lock; dropping it deletes the file.
#[derive(Debug)]
pub struct RunLock {
    path: PathBuf,
}

impl RunLock {
    /// Takes the lock of the run directory `dir` (which must exist).
    pub fn acquire(dir: &Path) -> Result<RunLock, LockError> {
        let path = dir.join(LOCK_FILE);
        let io = |source| LockError::Io {
            path: path.display().to_string(),
            source,
        };
        // Two attempts: the second after removing a stale lock.
        for _ in 0..2 {
            match std::fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(&path)
            {
                Ok(mut file) => {
                    writeln!(file, "{}", std::process::id()).map_err(io)?;
                    return Ok(RunLock { path });
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    let pid = std::fs::read_to_string(&path).map_err(io)?;
                    let pid = pid.trim().to_string();
                    if holder_alive(&pid) {
                        return Err(LockError::Held {
                            path: path.display().to_string(),
                            pid,
                        });
                    }
                    match std::fs::remove_file(&path) {
                        Ok(()) => {}
                        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                        Err(e) => return Err(io(e)),
                    }
                }
                Err(e) => return Err(io(e)),
            }
        }
        Err(LockError::Held {
            path: path.display().to_string(),
            pid: "another (it took the lock as this one removed a stale one)".into(),
        })
    }
}

impl Drop for RunLock {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

/// Whether the process `pid` (as written in a lock file) may still be running. A process that
/// has exited but was not yet reaped still counts.
fn holder_alive(pid: &str) -> bool {
    let proc = Path::new("/proc");
    if !proc.join("self").exists() {
        return true;
    }
    match pid.parse::<u32>() {
        Ok(pid) => proc.join(pid.to_string()).exists(),
        // Not a process id: not a lock this code wrote, so it is left alone.
        Err(_) => true,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_holder_and_stale_locks_are_taken_over() {
        let tmp = tempfile::tempdir().unwrap();
        let lock = RunLock::acquire(tmp.path()).unwrap();
        let held = RunLock::acquire(tmp.path()).unwrap_err().to_string();
        assert!(
            held.contains(&format!("process {}", std::process::id())) && held.contains(LOCK_FILE),
            "{held}"
        );
        drop(lock);
        assert!(!tmp.path().join(LOCK_FILE).exists());

        // A process that has exited and been reaped: its lock is stale.
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let dead = child.id();
        child.wait().unwrap();
        std::fs::write(tmp.path().join(LOCK_FILE), format!("{dead}\n")).unwrap();
        let taken = RunLock::acquire(tmp.path()).unwrap();
        let pid = std::fs::read_to_string(tmp.path().join(LOCK_FILE)).unwrap();
        assert_eq!(pid.trim(), std::process::id().to_string());
        drop(taken);

        // Something that is not a process id is left alone.
        std::fs::write(tmp.path().join(LOCK_FILE), "not a pid").unwrap();
        assert!(RunLock::acquire(tmp.path()).is_err());
    }
}
