//! Places `libmujoco.so.3.17.0` where the binaries built from this workspace find it at run
//! time without `LD_LIBRARY_PATH`: next to them in `target/<profile>/` (the workspace's
//! `.cargo/config.toml` adds the rpath `$ORIGIN:$ORIGIN/..`), and in this build script's
//! `OUT_DIR`, which is added to the link search path so that `cargo run` / `cargo test` find it
//! even when `RUSTFLAGS` replaces the configured rpath.
//!
//! The library itself is fetched from the PyPI wheel `mujoco==3.17.0` by `scripts/setup --lib`,
//! which the pkg-config stand-in in `tools/` runs when mujoco-rs's build script asks for it and
//! this script runs when it gets here first.

use std::env;
use std::fs;
use std::path::{Path, PathBuf};

const LIB: &str = "libmujoco.so.3.17.0";

fn main() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    println!("cargo::rerun-if-changed=build.rs");
    let manifest = PathBuf::from(env::var("CARGO_MANIFEST_DIR").expect("CARGO_MANIFEST_DIR"));
    let out = PathBuf::from(env::var("OUT_DIR").expect("OUT_DIR"));
    if env::var("CARGO_CFG_TARGET_OS").as_deref() != Ok("linux") {
        return;
    }
    let src_dir = match env::var("MUJOCO_DYNAMIC_LINK_DIR") {
        Ok(dir) => PathBuf::from(dir),
        Err(_) => manifest.join("../../vendor/mujoco/lib"),
    };
    let src = src_dir.join(LIB);
    if !src.is_file() && env::var_os("MUJOCO_DYNAMIC_LINK_DIR").is_none() {
        // Cargo may run this script before or after mujoco-rs's (which fetches the library
        // through tools/pkg-config); the fetch is locked and idempotent, so just run it too.
        let setup = manifest.join("../../scripts/setup");
        let ok = std::process::Command::new("bash")
            .arg(&setup)
            .arg("--lib")
            .stdout(std::process::Stdio::null())
            .status()
            .map(|s| s.success())
            .unwrap_or(false);
        if !ok {
            println!(
                "cargo::warning={} --lib failed: run scripts/setup to fetch MuJoCo 3.17.0",
                setup.display()
            );
        }
    }
    if !src.is_file() {
        println!(
            "cargo::warning={} not found: run scripts/setup to fetch MuJoCo 3.17.0",
            src.display()
        );
        return;
    }
    println!("cargo::rerun-if-changed={}", src.display());
    let lib_dir = out.join("mujoco-lib");
    copy_if_changed(&src, &lib_dir.join(LIB));
    println!("cargo::rustc-link-search=native={}", lib_dir.display());
    // OUT_DIR is target/<profile>/build/envs-<hash>/out.
    if let Some(profile_dir) = out.ancestors().nth(3) {
        copy_if_changed(&src, &profile_dir.join(LIB));
    }
}

fn copy_if_changed(src: &Path, dst: &Path) {
    let same = match (fs::metadata(src), fs::metadata(dst)) {
        (Ok(a), Ok(b)) => a.len() == b.len() && a.modified().ok() <= b.modified().ok(),
        _ => false,
    };
    if same {
        return;
    }
    if let Some(parent) = dst.parent() {
        let _ = fs::create_dir_all(parent);
    }
    // Copy to a temporary name and rename, so that a running binary never sees half a file.
    let tmp = dst.with_extension("tmp");
    if fs::copy(src, &tmp).is_ok() && fs::rename(&tmp, dst).is_err() {
        let _ = fs::remove_file(&tmp);
    }
}
