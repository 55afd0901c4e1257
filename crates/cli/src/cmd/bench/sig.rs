//! `cilo bench sig`: times the path-signature workloads W1-W5 in f64 and f32.

use std::time::Instant;

use anyhow::Context;

/// Arguments of `cilo bench sig`.
#[derive(clap::Args)]
pub struct Args {
    /// Print one JSON object per line instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Worker threads (rayon's global pool); all cores when not given.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Timed repetitions per workload and dtype (the median is reported).
    #[arg(long, default_value_t = 9)]
    pub reps: usize,
    /// Only these workloads, comma-separated (e.g. `W1,W5`).
    #[arg(long, value_delimiter = ',')]
    pub cases: Vec<String>,
    /// Only this dtype: `f64` or `f32`.
    #[arg(long)]
    pub dtype: Option<String>,
    /// The widest kernels the signatures may use (they still check the CPU): to see whether
    /// this CPU's AVX-512 is faster than its AVX2 (on a core with one 512-bit FMA unit it may
    /// not be).
    #[arg(long, value_enum, default_value_t = MaxSimd::Avx512)]
    pub max_simd: MaxSimd,
}

/// A cap on the signature kernels' SIMD code paths (`pathsig::SimdLevel`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum MaxSimd {
    /// Portable Rust only.
    Portable,
    /// AVX2 and FMA at most.
    Avx2,
    /// AVX-512 where the CPU has it (no cap).
    Avx512,
}

impl From<MaxSimd> for pathsig::SimdLevel {
    fn from(m: MaxSimd) -> Self {
        match m {
            MaxSimd::Portable => pathsig::SimdLevel::Portable,
            MaxSimd::Avx2 => pathsig::SimdLevel::Avx2,
            MaxSimd::Avx512 => pathsig::SimdLevel::Avx512,
        }
    }
}

/// One benchmark shape: `batch` paths of `n` points in `R^d`, signature to `depth`.
struct Workload {
    name: &'static str,
    batch: usize,
    n: usize,
    d: usize,
    depth: usize,
}

const WORKLOADS: &[Workload] = &[
    Workload {
        name: "W1",
        batch: 10,
        n: 1000,
        d: 111,
        depth: 2,
    },
    Workload {
        name: "W2",
        batch: 10,
        n: 1000,
        d: 11,
        depth: 4,
    },
    Workload {
        name: "W3",
        batch: 10,
        n: 1000,
        d: 17,
        depth: 4,
    },
    Workload {
        name: "W4",
        batch: 1000,
        n: 100,
        d: 11,
        depth: 4,
    },
    Workload {
        name: "W5",
        batch: 100,
        n: 1000,
        d: 4,
        depth: 4,
    },
];

/// A random walk with uniform steps in (-0.05, 0.05), from a fixed xorshift seed.
fn random_paths(len: usize, d: usize) -> Vec<f64> {
    let mut state: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut out = Vec::with_capacity(len);
    for i in 0..len {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        let u = (state >> 11) as f64 / (1u64 << 53) as f64;
        let step = 0.1 * (u - 0.5);
        let prev = if i >= d { out[i - d] } else { 0.0 };
        out.push(prev + step);
    }
    out
}

fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(|a, b| a.total_cmp(b));
    xs[xs.len() / 2]
}

fn time_case<T: pathsig::Scalar>(w: &Workload, paths: &[T], reps: usize) -> anyhow::Result<f64> {
    // One warm-up run, then the timed ones.
    let mut sink = pathsig::signature_batch(paths, w.batch, w.d, w.depth)?;
    let mut times = Vec::with_capacity(reps);
    for _ in 0..reps {
        let t0 = Instant::now();
        sink = pathsig::signature_batch(paths, w.batch, w.d, w.depth)?;
        times.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    std::hint::black_box(&sink);
    Ok(median(times))
}

/// Runs `cilo bench sig`.
pub fn run(args: Args) -> anyhow::Result<()> {
    crate::cmd::init_threads(args.threads)?;
    anyhow::ensure!(args.reps >= 1, "--reps must be at least 1");
    pathsig::set_max_simd_level(args.max_simd.into());
    // The name `--max-simd` takes, as clap spells it.
    let max_simd = clap::ValueEnum::to_possible_value(&args.max_simd)
        .map(|v| v.get_name().to_string())
        .unwrap_or_default();
    let threads = rayon::current_num_threads();
    let dtypes: Vec<&str> = match args.dtype.as_deref() {
        None => vec!["f64", "f32"],
        Some(t @ ("f64" | "f32")) => vec![t],
        Some(other) => anyhow::bail!("--dtype must be f64 or f32, got {other}"),
    };
    if !args.json {
        println!(
            "{:<4} {:>5} {:>5} {:>4} {:>3} {:>5} {:>7} {:>11} {:>9}",
            "case", "B", "n", "d", "k", "dtype", "threads", "median_ms", "GFMA/s"
        );
    }
    for w in WORKLOADS {
        if !args.cases.is_empty() && !args.cases.iter().any(|c| c.eq_ignore_ascii_case(w.name)) {
            continue;
        }
        let len = pathsig::sig_length(w.d, w.depth)?;
        let paths = random_paths(w.batch * w.n * w.d, w.d);
        // Arithmetic floor: about (n - 1) * sig_length multiply-adds per path.
        let floor = (w.batch * (w.n - 1) * len) as f64;
        for &dt in &dtypes {
            let ms = if dt == "f64" {
                time_case(w, &paths, args.reps)
            } else {
                let p32: Vec<f32> = paths.iter().map(|&x| x as f32).collect();
                time_case(w, &p32, args.reps)
            }
            .with_context(|| format!("workload {}", w.name))?;
            let gfma = floor / (ms * 1e-3) / 1e9;
            if args.json {
                let line = serde_json::json!({
                    "case": w.name, "dtype": dt, "threads": threads, "median_ms": ms,
                    "batch": w.batch, "n": w.n, "d": w.d, "depth": w.depth,
                    "floor_fma": floor, "gfma_per_s": gfma, "max_simd": max_simd,
                });
                println!("{line}");
            } else {
                println!(
                    "{:<4} {:>5} {:>5} {:>4} {:>3} {:>5} {:>7} {:>11.3} {:>9.2}",
                    w.name, w.batch, w.n, w.d, w.depth, dt, threads, ms, gfma
                );
            }
        }
    }
    Ok(())
}
