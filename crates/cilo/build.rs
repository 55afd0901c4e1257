//! Records which build of cilo this is, for each run's `machine.json`: the package version and
//! the last git commit that changed the sources (with `+dirty` when they have changes not
//! committed), or `unknown commit` where there is no git checkout. A change in the code can
//! change a run's rounding, so a table that mixes runs of different builds says so; a commit
//! that changes only docs or scripts leaves the label as it was.
//!
//! Hand-written rather than with `vergen`: it is a few `git` calls, where that crate would bring
//! a dozen dependencies into the build.

use std::env;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The files, relative to this crate, that make what a run computes: the label names the last
/// commit that changed one of them, and a change not committed makes the build `+dirty`. Edits
/// elsewhere (docs, scripts) change nothing a run computes, nor make cargo run this script
/// again.
const SOURCES: [&str; 16] = [
    "src",
    "presets",
    "build.rs",
    "Cargo.toml",
    "../pathsig/src",
    "../pathsig/Cargo.toml",
    "../envs/src",
    "../envs/assets",
    "../envs/build.rs",
    "../envs/tools",
    "../envs/Cargo.toml",
    "../cli/src",
    "../cli/Cargo.toml",
    "../../Cargo.toml",
    "../../Cargo.lock",
    "../../.cargo",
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

/// The last commit up to the one checked out at `dir` that changed a file of [`SOURCES`] (12 hex
/// digits), or the checked-out one in a shallow clone, whose history is cut short; with
/// `+dirty` if tracked files of [`SOURCES`] differ from it. Watches the files a new commit
/// changes.
fn commit(dir: &Path) -> Option<String> {
    // Through `--git-path`, so that in a linked worktree the branch and `packed-refs` are found
    // in the common directory.
    let path = |name: &str| git(dir, &["rev-parse", "--git-path", name]).map(|p| dir.join(p));
    let mut watched = vec![path("HEAD")?, path("packed-refs")?];
    if let Some(head_ref) = git(dir, &["symbolic-ref", "-q", "HEAD"]) {
        let branch = path(&head_ref)?;
        // Its directory too: cargo scans a directory's files, so a branch file that `git
        // pack-refs` removed and a new commit wrote again is seen.
        watched.extend(branch.parent().map(Path::to_path_buf));
        watched.push(branch);
    }
    // Cargo runs the script again on every build while a watched path is missing.
    for path in watched.iter().filter(|p| p.exists()) {
        println!("cargo::rerun-if-changed={}", path.display());
    }
    let head = git(dir, &["rev-parse", "--short=12", "HEAD"])?;
    // A shallow clone's first commit seems to add every file, so the last change is not known.
    let shallow = git(dir, &["rev-parse", "--is-shallow-repository"]).as_deref() != Some("false");
    let commit = if shallow {
        head
    } else {
        let mut log = vec![
            "log",
            "-1",
            "--no-show-signature",
            "--format=%h",
            "--abbrev=12",
            "HEAD",
            "--",
        ];
        log.extend(SOURCES);
        git(dir, &log).filter(|c| !c.is_empty()).unwrap_or(head)
    };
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
