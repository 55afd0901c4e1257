//! `cilo bench nn`: training and inference times of M, pi and D (medians of repeated runs).

use cilo::nn::{FastPredictor, Loss, Model, NetConfig, Precision, StateStorage, TrainConfig};
use std::time::Instant;

/// Arguments of `cilo bench nn`.
#[derive(clap::Args)]
pub struct Args {
    /// Print one JSON object per case.
    #[arg(long)]
    pub json: bool,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Timed repetitions of each training case (inference repeats 50x more).
    #[arg(long, default_value_t = 15)]
    pub reps: usize,
    /// Where D's Adam moments live: `memory` (360 MB resident), `file` (an unlinked temporary
    /// file in the system temp directory; same arithmetic) or `weights` (the moments and the
    /// first layer's weight in files, as training runs keep them; the forward pass equal up to
    /// rounding).
    #[arg(long, default_value = "file")]
    pub d_state: String,
    /// Skip the D case (its first layer has 45M weights).
    #[arg(long)]
    pub skip_d: bool,
}

/// HalfCheetah: 17-dim states, depth-4 signature.
const D_INPUT: usize = 17 + 17 * 17 + 17 * 17 * 17 + 17 * 17 * 17 * 17;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n == 0 {
        return f64::NAN;
    }
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Deterministic pseudo-random data in [-1, 1].
fn data(n: usize, seed: u64) -> Vec<f32> {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    (0..n)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            ((s >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        })
        .collect()
}

fn vmhwm_mb() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

struct Report {
    json: bool,
}

impl Report {
    fn case(&self, name: &str, ms: f64, extra: &[(&str, serde_json::Value)]) {
        if self.json {
            let mut o = serde_json::Map::new();
            o.insert("case".into(), name.into());
            o.insert("median_ms".into(), ms.into());
            for (k, v) in extra {
                o.insert((*k).into(), v.clone());
            }
            println!("{}", serde_json::Value::Object(o));
        } else {
            let mut s = format!("{name:<28} {ms:>10.4} ms");
            for (k, v) in extra {
                s.push_str(&format!("  {k}={v}"));
            }
            println!("{s}");
        }
    }
}

fn time_train(model: &mut Model<f32>, x: &[f32], y: &[f32], reps: usize) -> anyhow::Result<f64> {
    for _ in 0..3 {
        model.train_step(x, y)?;
    }
    let mut t = Vec::with_capacity(reps);
    for _ in 0..reps {
        let t0 = Instant::now();
        model.train_step(x, y)?;
        t.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    Ok(median(t))
}

fn bench(args: &Args) -> anyhow::Result<()> {
    let rep = Report { json: args.json };
    let reps = args.reps.max(1);
    let (sd, ad, b) = (11, 3, 1024);
    // (a) M for Hopper: input concat(s, s') = 22, output 3.
    let train = TrainConfig::new(Loss::L1, 1e-3).authors();
    let mut m: Model<f32> = Model::new(
        NetConfig::inverse_dynamics(sd, ad).with_seed(1),
        train.clone(),
    )?;
    let xm = data(b * 2 * sd, 1);
    let y = data(b * ad, 2);
    rep.case("m_train_b1024", time_train(&mut m, &xm, &y, reps)?, &[]);
    drop(m);
    // (b) pi for Hopper: input 11.
    let mut pi: Model<f32> = Model::new(NetConfig::policy(sd, ad).with_seed(2), train)?;
    let xp = data(b * sd, 3);
    rep.case("pi_train_b1024", time_train(&mut pi, &xp, &y, reps)?, &[]);
    // (c) pi inference, one state and 50 states.
    for (name, rows) in [("pi_infer_b1", 1usize), ("pi_infer_b50", 50)] {
        let x = &xp[..rows * sd];
        let inner = if rows == 1 { 100 } else { 10 };
        for _ in 0..50 {
            pi.predict(x)?;
        }
        let mut t = Vec::new();
        for _ in 0..reps * 10 {
            let t0 = Instant::now();
            for _ in 0..inner {
                std::hint::black_box(pi.predict(std::hint::black_box(x))?);
            }
            t.push(t0.elapsed().as_secs_f64() * 1e3 / inner as f64);
        }
        rep.case(name, median(t), &[]);
    }
    // (c') The low-latency single-state predictor (nn::latency), in every precision, on one
    // and on two threads. `max_abs_diff` is its largest deviation from `predict` over 1024 states.
    let reference = pi.predict(&xp)?.to_vec();
    for precision in Precision::ALL {
        let tag = precision.name().replace('-', "");
        for threads in [1usize, 2] {
            if threads > rayon::current_num_threads() {
                continue;
            }
            let mut fast = FastPredictor::new(pi.network_mut(), precision, threads)?;
            let mut dev = 0.0f32;
            for (row, want) in xp.chunks_exact(sd).zip(reference.chunks_exact(ad)) {
                for (a, b) in fast.predict(row)?.iter().zip(want) {
                    dev = dev.max((a - b).abs());
                }
            }
            let x = &xp[..sd];
            let mut t = Vec::new();
            for _ in 0..reps * 10 {
                let t0 = Instant::now();
                for _ in 0..100 {
                    std::hint::black_box(fast.predict(std::hint::black_box(x))?);
                }
                t.push(t0.elapsed().as_secs_f64() * 1e3 / 100.0);
            }
            rep.case(
                &format!("pi_infer_b1_fast_{tag}_t{threads}"),
                median(t),
                &[("max_abs_diff", f64::from(dev).into())],
            );
        }
    }
    drop(pi);
    // (d) D on HalfCheetah's depth-4 signature, batch 4.
    if !args.skip_d {
        let mut adam = cilo::nn::AdamConfig::new(1e-3);
        adam.state = match args.d_state.as_str() {
            "memory" => StateStorage::Memory,
            "file" | "weights" => StateStorage::File {
                dir: std::env::temp_dir(),
                min_len: 1 << 20,
            },
            other => anyhow::bail!("--d-state must be memory, file or weights, not {other}"),
        };
        let train = TrainConfig {
            loss: Loss::CrossEntropy,
            loss_scale: 1.0,
            adam,
            micro_batch: None,
        };
        let net = NetConfig::discriminator(D_INPUT).with_seed(3);
        let net = if args.d_state == "weights" {
            cilo::nn::Network::with_input_weight_in_file(net, &std::env::temp_dir(), 1 << 20)?
        } else {
            cilo::nn::Network::new(net)?
        };
        let mut d: Model<f32> = Model::from_network(net, train)?;
        let x = data(4 * D_INPUT, 4);
        let labels = [0usize, 1, 0, 1];
        for _ in 0..2 {
            d.train_step(&x, &labels[..])?;
        }
        let mut t = Vec::new();
        for _ in 0..reps.min(10) {
            let t0 = Instant::now();
            d.train_step(&x, &labels[..])?;
            t.push(t0.elapsed().as_secs_f64() * 1e3);
        }
        let hwm = vmhwm_mb().unwrap_or(f64::NAN);
        rep.case(
            "d_train_b4_halfcheetah_k4",
            median(t),
            &[
                ("vmhwm_mb", hwm.into()),
                ("d_state", args.d_state.clone().into()),
            ],
        );
    }
    if !args.json {
        println!(
            "peak resident memory (VmHWM): {:.1} MB",
            vmhwm_mb().unwrap_or(f64::NAN)
        );
    }
    Ok(())
}

/// Runs `cilo bench nn`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let threads = args.threads.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    });
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads.max(1))
        .build()?;
    pool.install(|| bench(&args))
}
