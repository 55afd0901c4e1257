//! Helpers shared by the integration tests.

#![allow(dead_code)]

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A seeded random path of `n` points in `R^d` with increments of size about `scale`.
pub fn random_path(seed: u64, n: usize, d: usize, scale: f64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut x = vec![0.0; d];
    let mut out = Vec::with_capacity(n * d);
    for _ in 0..n {
        for xi in x.iter_mut() {
            *xi += scale * rng.random_range(-1.0..1.0);
        }
        out.extend_from_slice(&x);
    }
    out
}

/// Seeded uniform values in (-1, 1).
pub fn random_vec(seed: u64, len: usize) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..len).map(|_| rng.random_range(-1.0..1.0)).collect()
}

/// The signature by the definition: product of the segments' exponentials.
pub fn reference_signature(path: &[f64], d: usize, depth: usize) -> Vec<f64> {
    let lay = pathsig::Layout::new(d, depth).unwrap();
    let mut s = vec![0.0; lay.len()];
    for w in path.chunks_exact(d).collect::<Vec<_>>().windows(2) {
        let h: Vec<f64> = w[1].iter().zip(w[0]).map(|(a, b)| a - b).collect();
        s = pathsig::chen_product(&lay, &s, &pathsig::segment_signature(&lay, &h).unwrap())
            .unwrap();
    }
    s
}

/// Largest `|a_i - b_i| / max(|b_i|, floor)` where `floor = floor_rel * max_j |b_j|`.
pub fn max_rel_err(a: &[f64], b: &[f64], floor_rel: f64) -> f64 {
    assert_eq!(a.len(), b.len(), "lengths differ");
    let scale = b.iter().fold(0.0f64, |m, x| m.max(x.abs())) * floor_rel;
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs() / y.abs().max(scale).max(f64::MIN_POSITIVE))
        .fold(0.0, f64::max)
}

/// Asserts `max_rel_err(a, b, 1e-6) <= tol`.
pub fn assert_close(a: &[f64], b: &[f64], tol: f64, what: &str) {
    let e = max_rel_err(a, b, 1e-6);
    assert!(e <= tol, "{what}: max relative error {e:e} > {tol:e}");
}

/// Like [`assert_close`] for signature-layout vectors, with the floor taken per level:
/// each element's error is divided by `max(|b_i|, 1e-3 * max |b| over its level)`.
pub fn assert_sig_close(a: &[f64], b: &[f64], d: usize, depth: usize, tol: f64, what: &str) {
    let lay = pathsig::Layout::new(d, depth).unwrap();
    assert_eq!(a.len(), lay.len(), "{what}: length");
    for m in 1..=depth {
        let r = lay.level(m);
        let e = max_rel_err(&a[r.clone()], &b[r], 1e-3);
        assert!(
            e <= tol,
            "{what}: level {m} max relative error {e:e} > {tol:e}"
        );
    }
}
