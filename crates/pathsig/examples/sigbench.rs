//! Times the signature workloads W1-W5 (the same as `cilo bench sig`) without the CLI.
//!
//! `cargo run --release -p pathsig --example sigbench -- [threads] [reps] [cases]`,
//! e.g. `... -- 1 9 W1,W2`. Prints one JSON object per line.

use std::time::Instant;

const WORKLOADS: &[(&str, usize, usize, usize, usize)] = &[
    ("W1", 10, 1000, 111, 2),
    ("W2", 10, 1000, 11, 4),
    ("W3", 10, 1000, 17, 4),
    ("W4", 1000, 100, 11, 4),
    ("W5", 100, 1000, 4, 4),
];

fn random_paths(len: usize, d: usize) -> Vec<f64> {
    let mut state: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut out: Vec<f64> = Vec::with_capacity(len);
    for i in 0..len {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        let u = (state >> 11) as f64 / (1u64 << 53) as f64;
        let prev = if i >= d { out[i - d] } else { 0.0 };
        out.push(prev + 0.1 * (u - 0.5));
    }
    out
}

/// CPU time of the calling thread in ms (Linux), or 0 if unavailable.
fn thread_cpu_ms() -> f64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse::<f64>().ok())
        .map_or(0.0, |ns| ns * 1e-6)
}

/// Median wall-clock ms and median CPU ms of the calling thread.
fn time<T: pathsig::Scalar>(p: &[T], b: usize, d: usize, k: usize, reps: usize) -> (f64, f64) {
    let mut sink = pathsig::signature_batch(p, b, d, k).unwrap();
    let mut ts = Vec::new();
    let mut cs = Vec::new();
    for _ in 0..reps {
        let c0 = thread_cpu_ms();
        let t0 = Instant::now();
        sink = pathsig::signature_batch(p, b, d, k).unwrap();
        ts.push(t0.elapsed().as_secs_f64() * 1e3);
        cs.push(thread_cpu_ms() - c0);
    }
    std::hint::black_box(&sink);
    ts.sort_by(f64::total_cmp);
    cs.sort_by(f64::total_cmp);
    (ts[ts.len() / 2], cs[cs.len() / 2])
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let threads: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(1);
    let reps: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(9);
    let cases: Vec<String> = args
        .get(3)
        .map(|s| s.split(',').map(str::to_string).collect())
        .unwrap_or_default();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| {
        for &(name, b, n, d, k) in WORKLOADS {
            if !cases.is_empty() && !cases.iter().any(|c| c == name) {
                continue;
            }
            let p = random_paths(b * n * d, d);
            let floor = (b * (n - 1) * pathsig::sig_length(d, k).unwrap()) as f64;
            let p32: Vec<f32> = p.iter().map(|&x| x as f32).collect();
            for (dt, (ms, cpu)) in [("f64", time(&p, b, d, k, reps)), ("f32", time(&p32, b, d, k, reps))] {
                println!(
                    "{{\"case\":\"{name}\",\"dtype\":\"{dt}\",\"threads\":{threads},\"median_ms\":{ms:.3},\"cpu_ms_main\":{cpu:.3},\"gfma_per_s\":{:.2}}}",
                    floor / (ms * 1e-3) / 1e9
                );
            }
        }
    });
}
