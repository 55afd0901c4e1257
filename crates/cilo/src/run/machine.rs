//! The machine a run's arithmetic depends on.
//!
//! The kernels (matrix products, activations, Adam, signatures) choose their SIMD width at run
//! time from the CPU's features: AVX-512, AVX2 with FMA, or portable code. Kernels of different
//! widths add in different orders, so the same seed gives the same run bit for bit only on CPUs
//! with the same features; on others the runs agree to rounding at first and then drift apart,
//! as any chaotic training does. A change in the code can change the rounding too (a layer whose
//! weights move into a file, a product taken in another order), so the record names the build
//! as well. A run records both in `machine.json`, and a run resumed on a machine whose kernels
//! differ, or by another build, says so in `config-changes.log`.

use serde::{Deserialize, Serialize};

/// The file in a run directory.
pub const FILE: &str = "machine.json";

/// What the kernels' choice depends on.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Machine {
    /// The CPU's model name (Linux's `/proc/cpuinfo`), or `unknown`.
    pub cpu: String,
    /// The architecture, e.g. `x86_64`.
    pub arch: String,
    /// The CPU features the kernels dispatch on that this CPU has, e.g. `["avx2", "fma"]`.
    pub simd: Vec<String>,
    /// Whether `CILO_NN_NO_AVX512` made the networks' matrix products skip AVX-512.
    #[serde(default)]
    pub nn_avx512_disabled: bool,
    /// The build that trained the run: the package version and the last git commit that changed
    /// its sources (`0.1.0 5720ebd1c0de`, `+dirty` with changes to them not committed, `unknown
    /// commit` outside a checkout; in a shallow clone the commit checked out). Absent in runs
    /// from before it was recorded (2026-12-24).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub build: Option<String>,
}

/// This build, as [`Machine::build`] records it.
pub const BUILD: &str = env!("CILO_BUILD");

impl Machine {
    /// This machine.
    pub fn this() -> Machine {
        Machine {
            cpu: cpu_model().unwrap_or_else(|| "unknown".to_string()),
            arch: std::env::consts::ARCH.to_string(),
            simd: simd_features(),
            nn_avx512_disabled: std::env::var_os("CILO_NN_NO_AVX512").is_some(),
            build: Some(BUILD.to_string()),
        }
    }

    /// The build, or `unknown build` for a run from before builds were recorded.
    pub fn build_label(&self) -> &str {
        self.build.as_deref().unwrap_or("unknown build")
    }

    /// Whether the kernels choose the same code on `other`, so that a run computes the same
    /// there (the CPU's name alone does not matter).
    pub fn same_kernels(&self, other: &Machine) -> bool {
        self.arch == other.arch
            && self.simd == other.simd
            && self.nn_avx512_disabled == other.nn_avx512_disabled
    }

    /// One line: `AMD EPYC (x86_64: avx2, fma)`.
    pub fn describe(&self) -> String {
        let simd = if self.simd.is_empty() {
            "no SIMD extension used".to_string()
        } else {
            self.simd.join(", ")
        };
        let off = if self.nn_avx512_disabled {
            "; CILO_NN_NO_AVX512"
        } else {
            ""
        };
        format!("{} ({}: {simd}{off})", self.cpu, self.arch)
    }
}

/// The features of the kernels' run-time dispatch that this CPU has.
fn simd_features() -> Vec<String> {
    #[allow(unused_mut)]
    let mut found: Vec<String> = Vec::new();
    #[cfg(target_arch = "x86_64")]
    {
        macro_rules! check {
            ($($feature:tt),*) => {
                $(if std::arch::is_x86_feature_detected!($feature) {
                    found.push($feature.to_string());
                })*
            };
        }
        check!(
            "avx2",
            "fma",
            "avx512f",
            "avx512dq",
            "avx512vl",
            "avx512vnni"
        );
    }
    found
}

/// The first `model name` of `/proc/cpuinfo`.
fn cpu_model() -> Option<String> {
    let text = std::fs::read_to_string("/proc/cpuinfo").ok()?;
    text.lines()
        .find(|l| l.starts_with("model name"))
        .and_then(|l| l.split_once(':'))
        .map(|(_, name)| name.trim().to_string())
        .filter(|name| !name.is_empty())
}
