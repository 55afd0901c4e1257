//! `cilo reproduce --keep-as PREFIX`: a reproduction's table files copied out of its directory
//! under one name, so that a table and everything needed to compare against it later
//! (`cilo compare PREFIX-episodes.csv`) can be kept (in `docs/results/`, say) in one step and
//! outlive the run directories.
//!
//! ```text
//! DIR/results.md          ->  PREFIX.md
//! DIR/results.csv         ->  PREFIX.csv
//! DIR/episodes.csv        ->  PREFIX-episodes.csv
//! DIR/expert-agents.csv   ->  PREFIX-expert-agents.csv   (when the reproduction has one)
//! DIR/curves.png          ->  PREFIX-curves.png
//! ```

use std::path::{Path, PathBuf};

use thiserror::Error;

use super::{episodes_file, expert_agents};

/// Each kept file: its name in the reproduction directory, the suffix it takes after the
/// prefix, and whether a reproduction always writes it.
const FILES: [(&str, &str, bool); 5] = [
    ("results.md", ".md", true),
    ("results.csv", ".csv", true),
    (episodes_file::FILE, "-episodes.csv", true),
    (expert_agents::CSV_FILE, "-expert-agents.csv", false),
    ("curves.png", "-curves.png", true),
];

/// Why the table files could not be kept.
#[derive(Debug, Error)]
pub enum KeepError {
    /// The prefix cannot name files.
    #[error("--keep-as {prefix}: {expected}")]
    Prefix {
        /// The prefix as given.
        prefix: String,
        /// What was expected instead.
        expected: String,
    },
    /// A table file is missing from the reproduction directory.
    #[error("{path}: not found; expected the reproduction's table there (is the reproduction finished, or tabled with --table-only?)")]
    Missing {
        /// The missing file.
        path: String,
    },
    /// A file could not be read, written or removed.
    #[error("{path}: {action}: {message}")]
    Io {
        /// The file.
        path: String,
        /// What was being done.
        action: &'static str,
        /// The system's message.
        message: String,
    },
}

/// Checks that `prefix` can name the kept files before anything is trained: it has a file name
/// with no table extension of its own, and its directory exists.
pub fn check_prefix(prefix: &Path) -> Result<(), KeepError> {
    let fail = |expected: &str| KeepError::Prefix {
        prefix: prefix.display().to_string(),
        expected: expected.to_string(),
    };
    let name = prefix.file_name().and_then(|n| n.to_str()).ok_or_else(|| {
        fail("expected a path ending in a file name, e.g. docs/results/hopper-2026-12-24")
    })?;
    if [".md", ".csv", ".png"]
        .iter()
        .any(|ext| name.ends_with(ext))
    {
        return Err(fail(
            "expected the name without an extension: .md, .csv, -episodes.csv, -expert-agents.csv and -curves.png are added to it",
        ));
    }
    let dir = match prefix.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    if !dir.is_dir() {
        return Err(fail(&format!(
            "expected the directory {} to exist",
            dir.display()
        )));
    }
    Ok(())
}

/// The file `prefix` + `suffix`.
fn with_suffix(prefix: &Path, suffix: &str) -> PathBuf {
    let mut name = prefix.as_os_str().to_owned();
    name.push(suffix);
    PathBuf::from(name)
}

/// Copies the table files of the reproduction in `dir` to `prefix` + each file's suffix
/// ([`FILES`]), each whole by rename, and returns the files written. Every file a reproduction
/// always writes must be there, or nothing is copied. Where the reproduction has no
/// `expert-agents.csv`, one left at the prefix by an earlier keep is removed, since it would
/// not match the new table.
pub fn keep(dir: &Path, prefix: &Path) -> Result<Vec<PathBuf>, KeepError> {
    check_prefix(prefix)?;
    for (name, _, always) in FILES {
        let from = dir.join(name);
        if always && !from.is_file() {
            return Err(KeepError::Missing {
                path: from.display().to_string(),
            });
        }
    }
    let mut written = Vec::new();
    for (name, suffix, _) in FILES {
        let from = dir.join(name);
        let to = with_suffix(prefix, suffix);
        let io = |action: &'static str, path: &Path| {
            let path = path.display().to_string();
            move |e: std::io::Error| KeepError::Io {
                path,
                action,
                message: e.to_string(),
            }
        };
        if !from.is_file() {
            if to.exists() {
                std::fs::remove_file(&to).map_err(io("removing a stale copy", &to))?;
            }
            continue;
        }
        let bytes = std::fs::read(&from).map_err(io("reading", &from))?;
        crate::run::atomic::write_atomic(&to, &bytes).map_err(io("writing", &to))?;
        written.push(to);
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tree() -> (tempfile::TempDir, PathBuf, PathBuf) {
        let root = tempfile::tempdir().unwrap();
        let dir = root.path().join("repro");
        let kept = root.path().join("kept");
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::create_dir_all(&kept).unwrap();
        for (name, _, always) in FILES {
            if always {
                std::fs::write(dir.join(name), format!("contents of {name}")).unwrap();
            }
        }
        (root, dir, kept)
    }

    #[test]
    fn the_table_files_are_copied_under_the_prefix_and_a_stale_agents_table_goes() {
        let (_root, dir, kept) = tree();
        let prefix = kept.join("hc-2026-12-24");
        std::fs::write(with_suffix(&prefix, "-expert-agents.csv"), "old agents").unwrap();
        let written = keep(&dir, &prefix).unwrap();
        let names: Vec<String> = written
            .iter()
            .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        assert_eq!(
            names,
            [
                "hc-2026-12-24.md",
                "hc-2026-12-24.csv",
                "hc-2026-12-24-episodes.csv",
                "hc-2026-12-24-curves.png"
            ]
        );
        assert_eq!(
            std::fs::read_to_string(kept.join("hc-2026-12-24-episodes.csv")).unwrap(),
            "contents of episodes.csv"
        );
        assert!(!with_suffix(&prefix, "-expert-agents.csv").exists());
        // With an agents table it is kept too.
        std::fs::write(dir.join(expert_agents::CSV_FILE), "agents").unwrap();
        let written = keep(&dir, &prefix).unwrap();
        assert_eq!(written.len(), 5);
        assert_eq!(
            std::fs::read_to_string(kept.join("hc-2026-12-24-expert-agents.csv")).unwrap(),
            "agents"
        );
    }

    #[test]
    fn a_missing_table_file_or_a_bad_prefix_is_refused_and_nothing_is_written() {
        let (_root, dir, kept) = tree();
        std::fs::remove_file(dir.join("curves.png")).unwrap();
        let e = keep(&dir, &kept.join("x")).unwrap_err().to_string();
        assert!(e.contains("curves.png") && e.contains("not found"), "{e}");
        assert_eq!(std::fs::read_dir(&kept).unwrap().count(), 0);
        for (bad, says) in [
            (kept.join("x.md"), "without an extension"),
            (kept.join("no-such-dir").join("x"), "to exist"),
            (PathBuf::from("/"), "file name"),
        ] {
            let e = check_prefix(&bad).unwrap_err().to_string();
            assert!(e.contains("--keep-as") && e.contains(says), "{bad:?}: {e}");
        }
        check_prefix(Path::new("bare-name")).unwrap();
    }
}
