//! Snapshots of pi (`snapshots = K`): the policies of the K iterations with the highest rollout
//! P, kept in `checkpoints/top/` so that `cilo eval --snapshots` can let them act as one
//! ensemble. Which iterations they are is recorded in the counters (`Progress::top`), which the
//! `last` checkpoint saves; a directory under `top/` that the counters do not name is left over
//! from an interrupted save and is removed at the next change.

use std::path::{Path, PathBuf};

/// The folder under `checkpoints/` that holds the snapshots.
pub const TOP: &str = "top";

/// The checkpoint name (under `checkpoints/`) of the snapshot of `iteration` (0-based, as
/// `metrics.csv` and `best_p` count).
pub fn name(iteration: usize) -> String {
    format!("{TOP}/iter-{iteration:04}")
}

/// Enters the iteration `iteration` with rollout P `p` into `top`, the at most `k` best so far
/// (highest first; of equal P the earlier stays first). Returns whether it entered; the entry
/// it pushed out, if any, is gone from `top`. A P that is not a number never enters.
pub fn admit(top: &mut Vec<(f64, usize)>, k: usize, p: f64, iteration: usize) -> bool {
    if k == 0 || p.is_nan() {
        return false;
    }
    let at = top.iter().position(|&(q, _)| p > q).unwrap_or(top.len());
    if at >= k {
        return false;
    }
    top.insert(at, (p, iteration));
    top.truncate(k);
    true
}

/// Removes the snapshot directories under `top_dir` that `top` does not name (pushed out, or
/// left by an interrupted save), with their temporary folders.
pub fn prune(top_dir: &Path, top: &[(f64, usize)]) -> std::io::Result<()> {
    let keep: Vec<String> = top
        .iter()
        .map(|&(_, i)| name(i)[TOP.len() + 1..].to_string())
        .collect();
    let entries = match std::fs::read_dir(top_dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(e),
    };
    for entry in entries {
        let entry = entry?;
        let file = entry.file_name().to_string_lossy().into_owned();
        let stem = file.trim_start_matches('.');
        let stem = stem
            .strip_suffix(".tmp")
            .or_else(|| stem.strip_suffix(".old"))
            .unwrap_or(stem);
        // A kept snapshot's own temporary folders stay: a save of it may be under way.
        let kept = keep.iter().any(|k| k == stem);
        if !kept && stem.starts_with("iter-") && entry.path().is_dir() {
            std::fs::remove_dir_all(entry.path())?;
        }
    }
    Ok(())
}

/// The checkpoint directories of the first `k` snapshots in `top` (highest rollout P first),
/// under the run's `checkpoints` folder `ckpts`.
pub fn dirs(ckpts: &Path, top: &[(f64, usize)], k: usize) -> Vec<PathBuf> {
    top.iter()
        .take(k)
        .map(|&(_, i)| ckpts.join(name(i)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_top_holds_the_k_highest_rollouts_earliest_first_on_ties() {
        let mut top = Vec::new();
        assert!(!admit(&mut top, 0, 0.5, 0), "K = 0 keeps nothing");
        for (i, p) in [0.3, 0.7, 0.5, 0.7, 0.2, f64::NAN, 0.9]
            .into_iter()
            .enumerate()
        {
            admit(&mut top, 3, p, i);
        }
        assert_eq!(top, vec![(0.9, 6), (0.7, 1), (0.7, 3)]);
        assert!(
            !admit(&mut top, 3, 0.7, 7),
            "a tie with the last does not push it out"
        );
        assert!(admit(&mut top, 3, 0.8, 8));
        assert_eq!(top, vec![(0.9, 6), (0.8, 8), (0.7, 1)]);
    }

    #[test]
    fn pruning_keeps_what_the_top_names_and_removes_the_rest() {
        let dir = std::env::temp_dir().join(format!("cilo-snapshots-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        for sub in [
            "iter-0001",
            "iter-0002",
            ".iter-0003.tmp",
            ".iter-0001.old",
            ".iter-0002.old",
        ] {
            std::fs::create_dir_all(dir.join(sub)).unwrap();
        }
        std::fs::write(dir.join("notes.txt"), "kept").unwrap();
        prune(&dir, &[(0.9, 2)]).unwrap();
        let mut left: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        left.sort();
        assert_eq!(left, vec![".iter-0002.old", "iter-0002", "notes.txt"]);
        prune(&dir.join("absent"), &[]).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(name(17), "top/iter-0017");
        assert_eq!(
            dirs(Path::new("c"), &[(0.9, 2), (0.8, 5)], 1),
            vec![PathBuf::from("c/top/iter-0002")]
        );
    }
}
