//! The low-latency predictor's portable kernels (no AVX-512, no AVX2), in a process of their
//! own: the switches `CILO_NN_NO_AVX512` and `CILO_NN_PORTABLE` are read once per process.

use cilo::nn::{FastPredictor, Loss, Model, NetConfig, Precision, TrainConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

#[test]
fn portable_kernels_agree_with_predict() {
    // SAFETY: the only test in this binary, run before any thread reads the environment.
    unsafe {
        std::env::set_var("CILO_NN_NO_AVX512", "1");
        std::env::set_var("CILO_NN_PORTABLE", "1");
    }
    assert!(
        !cilo::nn::sgemm::available(),
        "the AVX-512 kernels are still on"
    );
    let mut pi: Model<f32> = Model::new(
        NetConfig::policy(11, 3).with_hidden(64).with_seed(4),
        TrainConfig::new(Loss::L1, 1e-3).authors(),
    )
    .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let x: Vec<f32> = (0..40 * 11).map(|_| rng.random_range(-2.0..2.0)).collect();
    let y: Vec<f32> = (0..40 * 3).map(|_| rng.random_range(-1.0..1.0)).collect();
    for _ in 0..5 {
        pi.train_step(&x, &y[..]).unwrap();
    }
    for (precision, tolerance) in [
        (Precision::F32, 2e-6),
        (Precision::F16, 2e-3),
        (Precision::Bf16, 1e-2),
        (Precision::Int8, 5e-2),
    ] {
        for threads in [1, 2] {
            let mut fast = FastPredictor::new(pi.network_mut(), precision, threads).unwrap();
            let mut worst = 0.0f32;
            for row in x.chunks_exact(11) {
                let want = pi.predict(row).unwrap().to_vec();
                for (a, b) in want.iter().zip(fast.predict(row).unwrap()) {
                    worst = worst.max((a - b).abs());
                }
            }
            assert!(
                worst <= tolerance,
                "{precision:?} on {threads} threads: max deviation {worst}"
            );
        }
    }
}
