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

use std::fs;
use std::io::Write;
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
    /// The prefix cannot name the kept files.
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
    /// A file could not be read, written, renamed or removed.
    #[error("{path}: {action}: {source}{replaced}")]
    Io {
        /// The file.
        path: String,
        /// What was being done.
        action: &'static str,
        /// The system's error.
        #[source]
        source: std::io::Error,
        /// The kept files already replaced when it failed (empty, or a sentence naming them).
        replaced: String,
    },
}

/// Where the kept files go: the directory and the name the suffixes are added to.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Target {
    /// The directory that receives the files.
    pub dir: PathBuf,
    /// The common name, e.g. `hopper-2026-12-24`.
    pub name: String,
}

impl Target {
    /// The kept file with `suffix`.
    fn file(&self, suffix: &str) -> PathBuf {
        self.dir.join(format!("{}{suffix}", self.name))
    }
}

/// Checks, before anything is trained, that `prefix` can name the kept files of the
/// reproduction in `out`: it ends in a UTF-8 file name that is not a directory and has no table
/// extension of its own, its directory exists, can be written to, and is not `out` itself
/// (where a kept file could overwrite a table file before it is copied).
pub fn check_prefix(prefix: &Path, out: &Path) -> Result<Target, KeepError> {
    let fail = |expected: String| KeepError::Prefix {
        prefix: prefix.display().to_string(),
        expected,
    };
    let raw = prefix.as_os_str().to_string_lossy();
    let example = "e.g. docs/results/hopper-2026-12-24";
    if raw.ends_with(std::path::is_separator) || raw.ends_with("/.") || raw == "." {
        return Err(fail(format!(
            "expected a path ending in a file name, not a directory, {example}"
        )));
    }
    let name = match prefix.file_name() {
        None => {
            return Err(fail(format!(
                "expected a path ending in a file name, {example}"
            )))
        }
        Some(n) => n
            .to_str()
            .ok_or_else(|| fail("expected a file name in UTF-8".to_string()))?
            .to_string(),
    };
    let lower = name.to_ascii_lowercase();
    if [".md", ".csv", ".png"]
        .iter()
        .any(|ext| lower.ends_with(ext))
    {
        return Err(fail(
            "expected the name without an extension: .md, .csv, -episodes.csv, -expert-agents.csv and -curves.png are added to it".to_string(),
        ));
    }
    if prefix.is_dir() {
        return Err(fail(format!(
            "this is a directory; expected a file name inside it, {example}"
        )));
    }
    let dir = match prefix.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    if !dir.is_dir() {
        return Err(fail(format!(
            "expected the directory {} to exist",
            dir.display()
        )));
    }
    if let (Ok(a), Ok(b)) = (dir.canonicalize(), out.canonicalize()) {
        if a == b {
            return Err(fail(format!(
                "expected a directory other than the reproduction's own ({})",
                out.display()
            )));
        }
    }
    let target = Target { dir, name };
    for (_, suffix, _) in FILES {
        let file = target.file(suffix);
        if file.is_dir() {
            return Err(fail(format!(
                "{} is a directory; expected a file or nothing there",
                file.display()
            )));
        }
    }
    // Written to and removed now, so that a directory that cannot be written to is refused
    // before the training rather than after it.
    let probe = target.dir.join(format!(
        ".{}.keep-probe.{}",
        target.name,
        std::process::id()
    ));
    fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&probe)
        .map_err(|e| {
            fail(format!(
                "expected a directory that can be written to: {}: {e}",
                target.dir.display()
            ))
        })?;
    let _ = fs::remove_file(&probe);
    Ok(target)
}

/// Copies the table files of the reproduction in `dir` to `prefix` + each file's suffix (see
/// the module's table) and returns the files written. Every file a reproduction always writes
/// must be there, or nothing is copied. All of them are written to temporary files first and
/// renamed into place only once every one is written, so a failure while writing leaves the
/// kept files as they were. Where the reproduction has no `expert-agents.csv`, one left at the
/// prefix by an earlier keep is removed, since it would not match the new table.
pub fn keep(dir: &Path, prefix: &Path) -> Result<Vec<PathBuf>, KeepError> {
    let target = check_prefix(prefix, dir)?;
    for (name, _, always) in FILES {
        let from = dir.join(name);
        if always && !from.is_file() {
            return Err(KeepError::Missing {
                path: from.display().to_string(),
            });
        }
    }
    let io = |action: &'static str, path: &Path, replaced: &[PathBuf]| {
        let path = path.display().to_string();
        let replaced = if replaced.is_empty() {
            String::new()
        } else {
            let names: Vec<String> = replaced.iter().map(|p| p.display().to_string()).collect();
            format!(" (already replaced: {})", names.join(", "))
        };
        move |source: std::io::Error| KeepError::Io {
            path,
            action,
            source,
            replaced,
        }
    };
    // (temporary file, kept file) of every file the reproduction has; `None`: remove the kept one.
    let mut staged: Vec<(Option<PathBuf>, PathBuf)> = Vec::new();
    let stage = |from: &Path, to: &Path| -> Result<PathBuf, KeepError> {
        let bytes = fs::read(from).map_err(io("reading", from, &[]))?;
        let tmp = target.dir.join(format!(
            ".{}.keep.{}.tmp",
            to.file_name()
                .map_or_else(String::new, |n| n.to_string_lossy().into_owned()),
            std::process::id()
        ));
        let mut f =
            fs::File::create(&tmp).map_err(io("creating a temporary file beside it", to, &[]))?;
        f.write_all(&bytes).and_then(|()| f.sync_all()).map_err(io(
            "writing a temporary file beside it",
            to,
            &[],
        ))?;
        Ok(tmp)
    };
    let mut result = Ok(());
    for (name, suffix, _) in FILES {
        let (from, to) = (dir.join(name), target.file(suffix));
        if !from.is_file() {
            staged.push((None, to));
            continue;
        }
        match stage(&from, &to) {
            Ok(tmp) => staged.push((Some(tmp), to)),
            Err(e) => {
                result = Err(e);
                break;
            }
        }
    }
    if let Err(e) = result {
        for tmp in staged.into_iter().filter_map(|(tmp, _)| tmp) {
            let _ = fs::remove_file(tmp);
        }
        return Err(e);
    }
    let mut written = Vec::new();
    let mut pending = staged.into_iter();
    while let Some((tmp, to)) = pending.next() {
        let done = match &tmp {
            Some(tmp) => fs::rename(tmp, &to).map_err(io(
                "renaming the temporary file into place",
                &to,
                &written,
            )),
            None if to.exists() => {
                fs::remove_file(&to).map_err(io("removing a stale copy", &to, &written))
            }
            None => Ok(()),
        };
        if let Err(e) = done {
            let left = tmp.into_iter().chain(pending.filter_map(|(t, _)| t));
            for t in left {
                let _ = fs::remove_file(t);
            }
            return Err(e);
        }
        if tmp.is_some() {
            written.push(to);
        }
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

    fn names_in(dir: &Path) -> Vec<String> {
        let mut names: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        names
    }

    #[test]
    fn the_table_files_are_copied_under_the_prefix_and_a_stale_agents_table_goes() {
        let (_root, dir, kept) = tree();
        let prefix = kept.join("hc-2026-12-24");
        let agents = kept.join("hc-2026-12-24-expert-agents.csv");
        std::fs::write(&agents, "old agents").unwrap();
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
        assert!(!agents.exists());
        // No temporary file or probe is left behind.
        assert_eq!(names_in(&kept).len(), 4, "{:?}", names_in(&kept));
        // With an agents table it is kept too.
        std::fs::write(dir.join(expert_agents::CSV_FILE), "agents").unwrap();
        let written = keep(&dir, &prefix).unwrap();
        assert_eq!(written.len(), 5);
        assert_eq!(std::fs::read_to_string(&agents).unwrap(), "agents");
        // A relative prefix without a directory names files in the working directory's terms.
        let t = check_prefix(Path::new("bare-name"), &dir).unwrap();
        assert_eq!(t.file(".md"), Path::new("./bare-name.md"));
    }

    #[test]
    fn a_missing_table_file_or_a_bad_prefix_is_refused_and_nothing_is_written() {
        let (_root, dir, kept) = tree();
        std::fs::remove_file(dir.join("curves.png")).unwrap();
        let e = keep(&dir, &kept.join("x")).unwrap_err().to_string();
        assert!(e.contains("curves.png") && e.contains("not found"), "{e}");
        assert!(names_in(&kept).is_empty(), "{:?}", names_in(&kept));
        std::fs::write(dir.join("curves.png"), "png").unwrap();
        std::fs::create_dir(kept.join("taken-curves.png")).unwrap();
        let kept_s = kept.display().to_string();
        for (bad, says) in [
            (kept.join("x.md"), "without an extension"),
            (kept.join("x.CSV"), "without an extension"),
            (kept.join("no-such-dir").join("x"), "to exist"),
            (PathBuf::from(format!("{kept_s}/")), "not a directory"),
            (PathBuf::from(format!("{kept_s}/.")), "not a directory"),
            (kept.clone(), "this is a directory"),
            (PathBuf::from("/"), "file name"),
            (dir.join("episodes"), "the reproduction's own"),
            (kept.join("taken"), "is a directory"),
        ] {
            let e = check_prefix(&bad, &dir).unwrap_err().to_string();
            assert!(e.contains("--keep-as") && e.contains(says), "{bad:?}: {e}");
        }
        // The reproduction's own table is untouched by the refusals.
        assert_eq!(
            std::fs::read_to_string(dir.join("episodes.csv")).unwrap(),
            "contents of episodes.csv"
        );
    }
}
