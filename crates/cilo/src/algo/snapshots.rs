//! Snapshots of pi (`snapshots = K`): the policies of the K iterations with the highest rollout
//! P, kept in `checkpoints/top/` so that `cilo eval --snapshots` can let them act as one
//! ensemble. Which iterations they are is recorded in the counters (`Progress::top`), which the
//! `last` checkpoint saves; a directory under `top/` that the counters do not name is left over
//! from an interrupted save and is removed at the next change.

use std::path::Path;

/// The folder under `checkpoints/` that holds the snapshots.
pub const TOP: &str = "top";

/// The folder (under `checkpoints/top/`) of the snapshot of `iteration` (0-based, as
/// `metrics.csv` and `best_p` count).
fn folder(iteration: usize) -> String {
    format!("iter-{iteration:04}")
}

/// The checkpoint name (under `checkpoints/`) of the snapshot of `iteration` (0-based, as
/// `metrics.csv` and `best_p` count).
pub fn name(iteration: usize) -> String {
    format!("{TOP}/{}", folder(iteration))
}

/// Enters the iteration `iteration` with rollout P `p` into `top`, the at most `k` best so far
/// (highest first; of equal P the earlier stays first). Returns whether it entered; the entry
/// it pushed out, if any, is gone from `top`. A P that is not finite never enters.
pub fn admit(top: &mut Vec<(f64, usize)>, k: usize, p: f64, iteration: usize) -> bool {
    if k == 0 || !p.is_finite() {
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

/// Removes what under `top_dir` the counters' `top` does not name: snapshots pushed out, or
/// saved by an iteration that a kill made the run compute again, and the temporary folders of
/// interrupted saves. Called by the trainer only, after a save has completed, so no save is
/// under way: a kept snapshot's `.tmp` folder is an unfinished write, and its `.old` folder is
/// removed once the snapshot itself is complete (else the `.old` is what it reads).
pub fn prune(top_dir: &Path, top: &[(f64, usize)]) -> std::io::Result<()> {
    let keep: Vec<String> = top.iter().map(|&(_, i)| folder(i)).collect();
    let entries = match std::fs::read_dir(top_dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(e),
    };
    for entry in entries {
        let path = entry?.path();
        let file = path
            .file_name()
            .map(|f| f.to_string_lossy().into_owned())
            .unwrap_or_default();
        let (stem, old) = match file.strip_prefix('.') {
            Some(hidden) => match (hidden.strip_suffix(".tmp"), hidden.strip_suffix(".old")) {
                (Some(stem), _) => (stem, false),
                (None, Some(stem)) => (stem, true),
                (None, None) => continue,
            },
            None => (file.as_str(), false),
        };
        if !stem.starts_with("iter-") || !path.is_dir() {
            continue;
        }
        let kept = keep.iter().any(|k| k == stem);
        let complete = top_dir.join(stem).join("state.json").exists();
        let remove = if file.starts_with('.') {
            !kept || !old || complete
        } else {
            !kept
        };
        if remove {
            std::fs::remove_dir_all(&path)
                .map_err(|e| std::io::Error::new(e.kind(), format!("{}: {e}", path.display())))?;
        }
    }
    Ok(())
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
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path();
        let subs = [
            "iter-0001",
            "iter-0002",
            ".iter-0003.tmp",
            ".iter-0001.old",
            ".iter-0002.old",
            ".iter-0002.tmp",
            ".iter-0004.old",
        ];
        for sub in subs {
            std::fs::create_dir_all(dir.join(sub)).unwrap();
        }
        std::fs::write(dir.join("iter-0002/state.json"), "{}").unwrap();
        std::fs::write(dir.join("notes.txt"), "kept").unwrap();
        // 2 is complete, so its temporary folders go; 4 was interrupted between its renames,
        // so its `.old` is what it reads and stays.
        prune(dir, &[(0.9, 2), (0.8, 4)]).unwrap();
        let mut left: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        left.sort();
        assert_eq!(left, vec![".iter-0004.old", "iter-0002", "notes.txt"]);
        prune(&dir.join("absent"), &[]).unwrap();
        assert_eq!(name(17), "top/iter-0017");
    }
}
