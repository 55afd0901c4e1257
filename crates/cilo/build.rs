//! Records which build of cilo this is, for each run's `machine.json`: the package version and
//! the last git commit that changed the sources (with `+dirty` when they have changes not
//! committed), or `unknown commit` where there is no git checkout. A change in the code can
//! change a run's rounding, so a table that mixes runs of different builds says so; a commit
//! that changes only docs or scripts leaves the label as it was.
//!
//! Hand-written rather than with `vergen`: it is one `git` call and one `git status`, where that
//! crate would bring a dozen dependencies into the build.

use std::env;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The sources, relative to this crate, whose changes make a build `+dirty`: edits elsewhere
/// (docs, scripts) change nothing a run computes, nor make cargo run this script again.
const SOURCES: [&str; 6] = [
    "src",
    "presets",
    "../pathsig/src",
    "../envs/src",
    "../cli/src",
    "../../Cargo.lock",
];

fn main() {
    let manifest = PathBuf::from(env::var("CARGO_MANIFEST_DIR").expect("CARGO_MANIFEST_DIR"));
    println!("cargo::rerun-if-changed=build.rs");
    // Whatever the binaries compile from, so that an edit there updates `+dirty`.
    for dir in SOURCES {
        println!("cargo::rerun-if-changed={}", manifest.join(dir).display());
    }
    let version = env::var("CARGO_PKG_VERSION").unwrap_or_default();
    let build = match commit(&manifest) {
        Some(commit) => format!("{version} {commit}"),
        None => format!("{version} unknown commit"),
    };
    println!("cargo::rustc-env=CILO_BUILD={build}");
}

/// The last commit before the one checked out at `dir` (itself included) that changed a file of
/// [`SOURCES`] (12 hex digits; the checked-out one where the history holds none, as in a
/// shallow clone), with `+dirty` if tracked files of [`SOURCES`] differ from it; watches the
/// files a new commit changes.
fn commit(dir: &Path) -> Option<String> {
    let git_dir = git(dir, &["rev-parse", "--absolute-git-dir"])?;
    let git_dir = PathBuf::from(git_dir);
    let mut watched = vec![git_dir.join("HEAD"), git_dir.join("packed-refs")];
    if let Some(head_ref) = git(dir, &["symbolic-ref", "-q", "HEAD"]) {
        watched.push(git_dir.join(head_ref));
    }
    // Cargo runs the script again on every build while a watched path is missing.
    for path in watched.iter().filter(|p| p.exists()) {
        println!("cargo::rerun-if-changed={}", path.display());
    }
    let mut log = vec!["log", "-1", "--format=%h", "--abbrev=12", "HEAD", "--"];
    log.extend(SOURCES);
    let commit = git(dir, &log)
        .filter(|c| !c.is_empty())
        .or_else(|| git(dir, &["rev-parse", "--short=12", "HEAD"]))?;
    let mut status = vec!["status", "--porcelain", "--untracked-files=no", "--"];
    status.extend(SOURCES);
    let clean = git(dir, &status)?.is_empty();
    Some(if clean {
        commit
    } else {
        format!("{commit}+dirty")
    })
}

/// `git ARGS` in `dir`, its trimmed output if it succeeds. `GIT_OPTIONAL_LOCKS=0` keeps `git
/// status` from rewriting the index, which would make cargo run this script again.
fn git(dir: &Path, args: &[&str]) -> Option<String> {
    let out = Command::new("git")
        .args(args)
        .current_dir(dir)
        .env("GIT_OPTIONAL_LOCKS", "0")
        .output()
        .ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}
