//! Log-signatures: the Lyndon basis and its relation to the tensor logarithm.

mod common;

use common::{max_rel_err, random_path};
use pathsig::{logsig_length, lyndon_words, signature, tensor_log, Layout, LogSigBasis};

#[test]
fn lyndon_counts_follow_witt() {
    assert_eq!(logsig_length(2, 4).unwrap(), 2 + 1 + 2 + 3);
    assert_eq!(logsig_length(3, 3).unwrap(), 3 + 3 + 8);
    assert_eq!(logsig_length(20, 4).unwrap(), 20 + 190 + 2660 + 39900);
    let w = lyndon_words(2, 3).unwrap();
    assert_eq!(
        w,
        vec![vec![0], vec![1], vec![0, 1], vec![0, 0, 1], vec![0, 1, 1]]
    );
    for &(d, k) in &[(2, 6), (3, 4), (5, 3), (20, 4)] {
        assert_eq!(
            lyndon_words(d, k).unwrap().len(),
            logsig_length(d, k).unwrap()
        );
    }
}

#[test]
fn expand_of_project_recovers_the_tensor_log() {
    for (i, &(d, k, n)) in [(2usize, 5usize, 9usize), (3, 4, 12), (6, 3, 8), (20, 4, 3)]
        .iter()
        .enumerate()
    {
        let path = random_path(10 + i as u64, n, d, 0.4);
        let b = LogSigBasis::new(d, k).unwrap();
        let expanded = b.logsig_expanded(&path, d).unwrap();
        let coeffs = b.logsig(&path, d).unwrap();
        assert_eq!(coeffs.len(), b.len());
        let back = b.expand(&coeffs).unwrap();
        // The tensor log lies in the free Lie algebra, so the whole of it is recovered.
        // Entries that cancel to zero are compared on the scale of the vector.
        let e = max_rel_err(&back, &expanded, 1e-3);
        assert!(e <= 1e-10, "d={d} k={k}: {e:e}");
        assert_eq!(b.project(&expanded).unwrap(), coeffs);
    }
}

#[test]
fn straight_line_logsig_is_its_increment() {
    let b = LogSigBasis::new(3, 4).unwrap();
    let path: [f64; 9] = [1.0, 2.0, 3.0, 1.5, 1.0, 4.0, 2.0, 0.0, 5.0];
    let l: Vec<f64> = b.logsig(&path, 3).unwrap();
    assert!((l[0] - 1.0).abs() < 1e-14 && (l[1] + 2.0).abs() < 1e-14 && (l[2] - 2.0).abs() < 1e-14);
    assert!(l[3..].iter().all(|x| x.abs() < 1e-13), "{l:?}");
}

#[test]
fn level_two_is_the_levy_area() {
    let path = random_path(77, 15, 3, 0.5);
    let s = signature(&path, 3, 2).unwrap();
    let l = LogSigBasis::new(3, 2).unwrap().logsig(&path, 3).unwrap();
    let s2 = |i: usize, j: usize| s[3 + i * 3 + j];
    let want = [
        0.5 * (s2(0, 1) - s2(1, 0)),
        0.5 * (s2(0, 2) - s2(2, 0)),
        0.5 * (s2(1, 2) - s2(2, 1)),
    ];
    for (a, b) in l[3..].iter().zip(want) {
        assert!((a - b).abs() < 1e-13);
    }
}

#[test]
fn batch_equals_single_and_f32_works() {
    let (d, k, n, bsz) = (4, 4, 20, 3);
    let paths = random_path(5, bsz * n, d, 0.3);
    let b = LogSigBasis::new(d, k).unwrap();
    let out = b.logsig_batch(&paths, bsz, d).unwrap();
    for j in 0..bsz {
        let one = b.logsig(&paths[j * n * d..(j + 1) * n * d], d).unwrap();
        assert_eq!(&out[j * b.len()..(j + 1) * b.len()], &one[..]);
    }
    let p32: Vec<f32> = paths[..n * d].iter().map(|&x| x as f32).collect();
    let l32 = b.logsig(&p32, d).unwrap();
    let l64 = b.logsig(&paths[..n * d], d).unwrap();
    for (a, b) in l32.iter().zip(&l64) {
        assert!((*a as f64 - b).abs() < 1e-4);
    }
    // tensor_log of a signature equals the expanded log-signature.
    let lay = Layout::new(d, k).unwrap();
    let s = signature(&paths[..n * d], d, k).unwrap();
    assert_eq!(
        tensor_log(&lay, &s).unwrap(),
        b.logsig_expanded(&paths[..n * d], d).unwrap()
    );
}
