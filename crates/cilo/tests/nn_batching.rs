//! How a pass is fed and what it keeps: micro-batched steps equal whole-batch ones, a batch
//! source equals the materialised matrix, and releasing the buffers changes nothing.

use cilo::nn::{BatchSource, Loss, Model, NetConfig, TrainConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn data(rows: usize, width: usize, seed: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..rows * width)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect()
}

fn model(loss: Loss, micro_batch: Option<usize>) -> Model<f64> {
    let mut train = TrainConfig::new(loss, 1e-3).authors();
    train.micro_batch = micro_batch;
    Model::new(
        NetConfig::inverse_dynamics(4, 2)
            .with_hidden(32)
            .with_seed(7),
        train,
    )
    .unwrap()
}

fn params(m: &Model<f64>) -> Vec<f64> {
    m.network()
        .params()
        .iter()
        .flat_map(|p| p.value.iter().copied())
        .collect()
}

fn max_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

#[test]
fn a_micro_batched_step_is_the_whole_batch_step() {
    // 100 rows in slices of 32, 32, 32 and 4: the slices' gradients, weighted by their share,
    // sum to the whole batch's; the gamma of the attention blocks moves too (not stuck at 0).
    let x = data(100, 8, 1);
    let y = data(100, 2, 2);
    for loss in [Loss::L1, Loss::Mse] {
        let mut whole = model(loss, None);
        let mut sliced = model(loss, Some(32));
        for _ in 0..5 {
            let lw = whole.train_step(&x, &y).unwrap();
            let ls = sliced.train_step(&x, &y).unwrap();
            assert!((lw - ls).abs() < 1e-12, "{loss:?}: loss {lw} vs {ls}");
        }
        let d = max_diff(&params(&whole), &params(&sliced));
        assert!(d < 1e-12, "{loss:?}: parameters differ by {d}");
        assert!(
            params(&whole) != params(&model(loss, None)),
            "nothing trained"
        );
    }
}

#[test]
fn a_micro_batch_at_least_the_batch_changes_nothing() {
    let x = data(20, 8, 3);
    let y = data(20, 2, 4);
    let mut a = model(Loss::Mse, None);
    let mut b = model(Loss::Mse, Some(20));
    a.train_step(&x, &y).unwrap();
    b.train_step(&x, &y).unwrap();
    assert_eq!(params(&a), params(&b));
}

/// The rows of `x` in reverse order, served one by one.
struct Reversed<'a> {
    x: &'a [f64],
    y: &'a [f64],
}

impl BatchSource<f64> for Reversed<'_> {
    fn rows(&self) -> usize {
        self.y.len() / 2
    }
    fn classes(&self) -> bool {
        false
    }
    fn gather(&self, rows: &[usize], x: &mut Vec<f64>, y: &mut Vec<f64>, _: &mut Vec<usize>) {
        let n = self.rows();
        for &r in rows {
            let i = n - 1 - r;
            x.extend_from_slice(&self.x[i * 8..(i + 1) * 8]);
            y.extend_from_slice(&self.y[i * 2..(i + 1) * 2]);
        }
    }
}

#[test]
fn a_batch_source_gives_the_pass_over_the_matrix_it_describes() {
    let x = data(50, 8, 5);
    let y = data(50, 2, 6);
    // The matrix the source describes: rows reversed.
    let xr: Vec<f64> = x.chunks(8).rev().flatten().copied().collect();
    let yr: Vec<f64> = y.chunks(2).rev().flatten().copied().collect();
    let mut a = model(Loss::L1, None);
    let mut b = model(Loss::L1, None);
    let la = a
        .train_epoch(&xr, &yr, 16, &mut ChaCha8Rng::seed_from_u64(9))
        .unwrap();
    let lb = b
        .train_epoch_from(
            &Reversed { x: &x, y: &y },
            16,
            &mut ChaCha8Rng::seed_from_u64(9),
        )
        .unwrap();
    assert_eq!(la, lb);
    assert_eq!(params(&a), params(&b));
}

#[test]
fn a_bounded_pass_takes_the_first_steps_of_the_shuffled_pass() {
    let x = data(50, 8, 5);
    let y = data(50, 2, 6);
    let source = Reversed { x: &x, y: &y };
    // The whole pass: 4 mini-batches of 16, 16, 16 and 2 rows.
    let mut whole = model(Loss::Mse, None);
    whole
        .train_steps_from(&source, 16, None, &mut ChaCha8Rng::seed_from_u64(9))
        .unwrap();
    assert_eq!(whole.optimizer().steps(), 4);
    // Bounded to 2: the same first two mini-batches as the pass, stepped one at a time.
    let mut bounded = model(Loss::Mse, None);
    bounded
        .train_steps_from(&source, 16, Some(2), &mut ChaCha8Rng::seed_from_u64(9))
        .unwrap();
    assert_eq!(bounded.optimizer().steps(), 2);
    let mut by_hand = model(Loss::Mse, None);
    let order = cilo::nn::shuffled_batches(50, 16, &mut ChaCha8Rng::seed_from_u64(9));
    for batch in &order[..2] {
        let (mut bx, mut by, mut bc) = (Vec::new(), Vec::new(), Vec::new());
        source.gather(batch, &mut bx, &mut by, &mut bc);
        by_hand.train_step(&bx, &by[..]).unwrap();
    }
    assert_eq!(params(&bounded), params(&by_hand));
    assert_ne!(params(&bounded), params(&whole));
    // A bound beyond the pass is the pass.
    let mut loose = model(Loss::Mse, None);
    loose
        .train_steps_from(&source, 16, Some(100), &mut ChaCha8Rng::seed_from_u64(9))
        .unwrap();
    assert_eq!(params(&loose), params(&whole));
}

#[test]
fn released_buffers_are_rebuilt_and_change_no_result() {
    let x = data(64, 8, 7);
    let y = data(64, 2, 8);
    let mut kept = model(Loss::Mse, None);
    let mut released = model(Loss::Mse, None);
    for _ in 0..3 {
        kept.train_step(&x, &y).unwrap();
        released.train_step(&x, &y).unwrap();
        let pk = kept.predict(&x[..16]).unwrap().to_vec();
        released.release_buffers();
        let pr = released.predict(&x[..16]).unwrap().to_vec();
        assert_eq!(pk, pr);
        released.release_buffers();
    }
    assert_eq!(params(&kept), params(&released));
    // A backward pass without a forward one is an error, not a panic.
    released.release_buffers();
    assert!(released.network_mut().backward(&[0.0; 4]).is_err());
}
