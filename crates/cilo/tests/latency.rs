//! The low-latency single-row predictor: equal to `predict` in f32 on one and two threads,
//! within the stated error in f16, bf16 and int8, across many calls and across the helper
//! thread's parking; bad configurations and inputs are errors.

use cilo::nn::{FastPredictor, Loss, Model, NetConfig, NnError, Precision, TrainConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Duration;

fn data(rows: usize, width: usize, seed: u64) -> Vec<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..rows * width)
        .map(|_| rng.random_range(-2.0..2.0))
        .collect()
}

/// pi for Hopper (11 -> 3, full width, both attention blocks), trained a few steps so that the
/// attention blocks' gammas are no longer 0 and the folding matters.
fn trained_policy() -> Model<f32> {
    let mut pi: Model<f32> = Model::new(
        NetConfig::policy(11, 3).with_seed(3),
        TrainConfig::new(Loss::L1, 1e-3).authors(),
    )
    .unwrap();
    let x = data(64, 11, 1);
    let y = data(64, 3, 2);
    for _ in 0..5 {
        pi.train_step(&x, &y[..]).unwrap();
    }
    pi
}

/// Largest |fast - predict| over `rows` rows, and the largest |predict|.
fn deviation(pi: &mut Model<f32>, fast: &mut FastPredictor, x: &[f32], width: usize) -> (f32, f32) {
    let mut worst = 0.0f32;
    let mut scale = 0.0f32;
    for row in x.chunks_exact(width) {
        let want = pi.predict(row).unwrap().to_vec();
        let got = fast.predict(row).unwrap();
        for (a, b) in want.iter().zip(got) {
            worst = worst.max((a - b).abs());
            scale = scale.max(a.abs());
        }
    }
    (worst, scale)
}

#[test]
fn f32_equals_predict_on_one_and_two_threads() {
    let mut pi = trained_policy();
    let gammas: Vec<f32> = pi
        .network()
        .params()
        .iter()
        .filter(|p| p.value.len() == 1)
        .map(|p| p.value[0])
        .collect();
    assert!(
        gammas.iter().any(|g| *g != 0.0),
        "gamma still 0: {gammas:?}"
    );
    let x = data(300, 11, 5);
    for threads in [1, 2] {
        let mut fast = FastPredictor::new(pi.network_mut(), Precision::F32, threads).unwrap();
        assert_eq!((fast.input(), fast.output()), (11, 3));
        let (worst, scale) = deviation(&mut pi, &mut fast, &x, 11);
        assert!(scale > 0.05, "outputs too small to compare: {scale}");
        assert!(
            worst <= 2e-6,
            "threads {threads}: max |fast - predict| = {worst}"
        );
    }
}

#[test]
fn f16_stays_within_half_precision_error() {
    let mut pi = trained_policy();
    let x = data(300, 11, 6);
    for threads in [1, 2] {
        let mut fast = FastPredictor::new(pi.network_mut(), Precision::F16, threads).unwrap();
        let (worst, scale) = deviation(&mut pi, &mut fast, &x, 11);
        // Each weight is off by at most 2^-11 relative; through six layers of Tanh the
        // outputs move by a few 1e-4. Zero would mean the weights were not rounded at all.
        assert!(worst > 0.0, "f16 gave exactly the f32 result");
        assert!(
            worst <= 2e-3 * scale.max(1.0),
            "threads {threads}: max deviation {worst}"
        );
    }
}

#[test]
fn bf16_and_int8_stay_within_their_error() {
    let mut pi = trained_policy();
    let x = data(300, 11, 6);
    // Measured on this policy: bf16 about 5e-4, int8 about 2e-3 (`cilo bench nn` prints the
    // same figure for the untrained Hopper pi). The bounds leave a factor of about 10.
    for (precision, bound) in [(Precision::Bf16, 5e-3), (Precision::Int8, 2e-2)] {
        for threads in [1, 2] {
            let mut fast = FastPredictor::new(pi.network_mut(), precision, threads).unwrap();
            let (worst, scale) = deviation(&mut pi, &mut fast, &x, 11);
            assert!(worst > 0.0, "{precision} gave exactly the f32 result");
            assert!(
                worst <= bound * scale.max(1.0),
                "{precision} on {threads} threads: max deviation {worst}"
            );
        }
    }
}

#[test]
fn int8_keeps_narrow_layers_in_f32() {
    // Hidden width 32: every layer is narrower than 64, so nothing is quantised.
    let mut pi: Model<f32> = Model::new(
        NetConfig::policy(11, 3).with_hidden(32).with_seed(5),
        TrainConfig::new(Loss::L1, 1e-3).authors(),
    )
    .unwrap();
    let x = data(50, 11, 9);
    let mut fast = FastPredictor::new(pi.network_mut(), Precision::Int8, 2).unwrap();
    let (worst, _) = deviation(&mut pi, &mut fast, &x, 11);
    assert!(worst <= 2e-6, "max deviation {worst}");
}

#[test]
fn precision_names_round_trip() {
    for p in Precision::ALL {
        assert_eq!(p.name().parse::<Precision>().unwrap(), p);
        assert_eq!(p.to_string(), p.name());
    }
    let err = "fp8".parse::<Precision>().unwrap_err().to_string();
    assert!(err.contains("int8") && err.contains("fp8"), "{err}");
}

#[test]
fn the_helper_survives_parking_and_many_calls() {
    let mut pi = trained_policy();
    let x = data(3, 11, 7);
    let mut fast = FastPredictor::new(pi.network_mut(), Precision::F32, 2).unwrap();
    let first = fast.predict(&x[..11]).unwrap().to_vec();
    // Long enough for the helper to park; the next call must wake it.
    std::thread::sleep(Duration::from_millis(5));
    for _ in 0..2000 {
        fast.predict(&x[11..22]).unwrap();
    }
    std::thread::sleep(Duration::from_millis(5));
    assert_eq!(fast.predict(&x[..11]).unwrap(), &first[..]);
    drop(fast);
}

#[test]
fn networks_without_attention_and_with_dropout_work() {
    // The narrow discriminator: LeakyReLU, dropout (off in eval), two outputs.
    let mut d: Model<f32> = Model::new(
        NetConfig::discriminator_narrow(40).with_seed(2),
        TrainConfig::new(Loss::CrossEntropy, 1e-3),
    )
    .unwrap();
    let x = data(20, 40, 8);
    let mut fast = FastPredictor::new(d.network_mut(), Precision::F32, 2).unwrap();
    let (worst, _) = deviation(&mut d, &mut fast, &x, 40);
    assert!(worst <= 2e-6, "max deviation {worst}");
}

#[test]
fn bad_threads_and_inputs_are_errors() {
    let mut pi = trained_policy();
    let err = FastPredictor::new(pi.network_mut(), Precision::F32, 3).unwrap_err();
    assert!(err.to_string().contains("expected 1 or 2"), "{err}");
    let mut fast = FastPredictor::new(pi.network_mut(), Precision::F16, 1).unwrap();
    match fast.predict(&[0.0; 10]) {
        Err(NnError::Shape { expected, got, .. }) => assert_eq!((expected, got), (11, 10)),
        other => panic!("expected a shape error, got {other:?}"),
    }
    let mut x = vec![0.5f32; 11];
    x[4] = f32::NAN;
    let err = fast.predict(&x).unwrap_err().to_string();
    assert!(err.contains("entry 4") && err.contains("finite"), "{err}");
}
