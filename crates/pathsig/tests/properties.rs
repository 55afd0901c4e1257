//! Algebraic properties of signatures on seeded random paths, plus the seed's worked example.

mod common;

use common::{assert_sig_close, random_path, random_vec, reference_signature};
use pathsig::{chen_product, group_inverse, sig_combine, sig_length, signature, Layout};

/// (d, depth, n) combinations; some long enough to span several kernel chunks.
const SHAPES: &[(usize, usize, usize)] = &[
    (1, 3, 7),
    (2, 2, 5),
    (2, 5, 40),
    (3, 4, 600),
    (4, 4, 300),
    (5, 3, 50),
    (7, 2, 400),
    (11, 4, 30),
    (17, 3, 20),
    (20, 1, 10),
    (23, 2, 9),
];

#[test]
fn seed_example_depth_2_and_3() {
    let path: Vec<f64> = (1..=10)
        .flat_map(|t| {
            let x = 5.0 + t as f64;
            [x, x * x]
        })
        .collect();
    let s2 = signature(&path, 2, 2).unwrap();
    assert_eq!(s2, vec![9.0, 189.0, 40.5, 970.5, 730.5, 17860.5]);
    let s3 = signature(&path, 2, 3).unwrap();
    assert_eq!(&s3[..6], &s2[..]);
    assert!((s3[6] - 121.5).abs() < 1e-12, "S^111 = {}", s3[6]);
}

#[test]
fn lengths() {
    assert_eq!(sig_length(2, 2).unwrap(), 6);
    assert_eq!(sig_length(111, 2).unwrap(), 111 + 111 * 111);
    assert_eq!(sig_length(11, 4).unwrap(), 11 + 121 + 1331 + 14641);
    assert_eq!(sig_length(1, 5).unwrap(), 5);
    assert!(sig_length(1000, 10).is_err());
    assert!(sig_length(usize::MAX, 1).is_err());
}

#[test]
fn kernel_matches_definition() {
    for (i, &(d, k, n)) in SHAPES.iter().enumerate() {
        let path = random_path(100 + i as u64, n, d, 0.3);
        let got = signature(&path, d, k).unwrap();
        let want = reference_signature(&path, d, k);
        assert_sig_close(&got, &want, d, k, 1e-11, &format!("d={d} k={k} n={n}"));
    }
}

#[test]
fn single_point_is_zero() {
    for &(d, k) in &[(1, 1), (3, 4), (20, 2)] {
        let p = random_vec(7, d);
        assert!(signature(&p, d, k).unwrap().iter().all(|&x| x == 0.0));
    }
}

#[test]
fn chen_identity_split_anywhere() {
    for (i, &(d, k, n)) in SHAPES.iter().enumerate() {
        let path = random_path(200 + i as u64, n, d, 0.3);
        let whole = signature(&path, d, k).unwrap();
        for split in [0, 1, n / 3, n / 2, n - 1] {
            // Both halves share the point at `split`.
            let a = signature(&path[..(split + 1) * d], d, k).unwrap();
            let b = signature(&path[split * d..], d, k).unwrap();
            let ab = sig_combine(&a, &b, d, k).unwrap();
            assert_sig_close(
                &ab,
                &whole,
                d,
                k,
                1e-10,
                &format!("chen d={d} k={k} split={split}"),
            );
        }
    }
}

#[test]
fn shuffle_identities() {
    for (seed, &(d, n)) in [(2usize, 10usize), (3, 20), (5, 7)].iter().enumerate() {
        let path = random_path(300 + seed as u64, n, d, 0.5);
        let s = signature(&path, d, 3).unwrap();
        let lay = Layout::new(d, 3).unwrap();
        let l1 = |i: usize| s[i];
        let l2 = |i: usize, j: usize| s[lay.offsets[1] + i * d + j];
        let l3 = |i: usize, j: usize, k: usize| s[lay.offsets[2] + (i * d + j) * d + k];
        for i in 0..d {
            for j in 0..d {
                let lhs = l1(i) * l1(j);
                let rhs = l2(i, j) + l2(j, i);
                assert!((lhs - rhs).abs() <= 1e-12 * (1.0 + lhs.abs()), "S^i S^j");
                for k in 0..d {
                    let lhs = l2(i, j) * l1(k);
                    let rhs = l3(i, j, k) + l3(i, k, j) + l3(k, i, j);
                    assert!((lhs - rhs).abs() <= 1e-12 * (1.0 + lhs.abs()), "S^ij S^k");
                }
            }
        }
    }
}

#[test]
fn reversed_path_is_inverse() {
    for (i, &(d, k, n)) in SHAPES.iter().enumerate() {
        let path = random_path(400 + i as u64, n, d, 0.3);
        let rev: Vec<f64> = path.chunks_exact(d).rev().flatten().copied().collect();
        let s = signature(&path, d, k).unwrap();
        let r = signature(&rev, d, k).unwrap();
        let lay = Layout::new(d, k).unwrap();
        let scale = s.iter().fold(1.0f64, |m, x| m.max(x.abs()));
        for prod in [
            chen_product(&lay, &s, &r).unwrap(),
            chen_product(&lay, &r, &s).unwrap(),
        ] {
            let m = prod.iter().fold(0.0f64, |m, x| m.max(x.abs()));
            assert!(m <= 1e-11 * scale, "S(x) S(rev x) != 1: {m:e}, d={d} k={k}");
        }
        assert_sig_close(
            &group_inverse(&lay, &s).unwrap(),
            &r,
            d,
            k,
            1e-9,
            "group_inverse",
        );
    }
}

#[test]
fn repeated_points_change_nothing() {
    for (i, &(d, k, n)) in SHAPES.iter().enumerate() {
        let path = random_path(500 + i as u64, n, d, 0.3);
        let mut doubled = Vec::new();
        for (t, p) in path.chunks_exact(d).enumerate() {
            doubled.extend_from_slice(p);
            if t % 3 == 0 {
                doubled.extend_from_slice(p);
                doubled.extend_from_slice(p);
            }
        }
        let a = signature(&path, d, k).unwrap();
        let b = signature(&doubled, d, k).unwrap();
        assert_sig_close(&b, &a, d, k, 1e-12, "repeated points");
    }
}

#[test]
fn streaming_equals_one_shot() {
    for (i, &(d, k, n)) in SHAPES.iter().enumerate() {
        let path = random_path(600 + i as u64, n, d, 0.3);
        let whole = signature(&path, d, k).unwrap();
        // One point at a time.
        let mut s = pathsig::Signature::<f64>::new(d, k).unwrap();
        for p in path.chunks_exact(d) {
            s.push(p).unwrap();
        }
        assert_eq!(s.num_points(), n);
        assert_sig_close(&s.values(), &whole, d, k, 1e-11, "push");
        // Uneven chunks.
        let mut s = pathsig::Signature::<f64>::new(d, k).unwrap();
        let mut t = 0;
        let mut c = 1;
        while t < n {
            let e = (t + c).min(n);
            s.push_chunk(&path[t * d..e * d]).unwrap();
            t = e;
            c = c * 2 + 1;
        }
        assert_sig_close(&s.values(), &whole, d, k, 1e-11, "push_chunk");
        // Two running signatures combined (the second one's path is translated).
        let split = n / 2;
        let mut a = pathsig::Signature::<f64>::new(d, k).unwrap();
        a.push_chunk(&path[..(split + 1) * d]).unwrap();
        let shifted: Vec<f64> = path[split * d..].iter().map(|x| x + 10.0).collect();
        let mut b = pathsig::Signature::<f64>::new(d, k).unwrap();
        b.push_chunk(&shifted).unwrap();
        a.combine(&b).unwrap();
        assert_sig_close(&a.values(), &whole, d, k, 1e-10, "combine");
        // Continuing after combine continues from the right point.
        let extra = random_vec(9, d);
        a.push(&extra).unwrap();
        let mut longer = path.clone();
        longer.extend_from_slice(&extra);
        assert_sig_close(
            &a.values(),
            &signature(&longer, d, k).unwrap(),
            d,
            k,
            1e-10,
            "after combine",
        );
    }
}

#[test]
fn batch_equals_one_shot() {
    // Batch sizes around the lane counts (8 for f64, 16 for f32) exercise the lane kernel
    // for small signatures, including a padded last group.
    for (i, &(d, k, n)) in SHAPES.iter().enumerate() {
        for b in [1usize, 5, 8, 13, 17] {
            let paths = random_path(700 + i as u64, b * n, d, 0.3);
            let l = sig_length(d, k).unwrap();
            let out = pathsig::signature_batch(&paths, b, d, k).unwrap();
            assert_eq!(out.len(), b * l);
            let p32: Vec<f32> = paths.iter().map(|&x| x as f32).collect();
            let out32 = pathsig::signature_batch(&p32, b, d, k).unwrap();
            for j in 0..b {
                let one = signature(&paths[j * n * d..(j + 1) * n * d], d, k).unwrap();
                let row = &out[j * l..(j + 1) * l];
                assert_sig_close(row, &one, d, k, 1e-9, &format!("batch {b} row {j}"));
                let one32 = signature(&p32[j * n * d..(j + 1) * n * d], d, k).unwrap();
                let up = |v: &[f32]| v.iter().map(|&x| x as f64).collect::<Vec<_>>();
                let row32 = up(&out32[j * l..(j + 1) * l]);
                let scale = one.iter().fold(1e-3f64, |m, x| m.max(x.abs()));
                for (a, c) in row32.iter().zip(up(&one32)) {
                    assert!((a - c).abs() <= 1e-4 * scale, "f32 batch {b} row {j}");
                }
            }
        }
    }
}

#[test]
fn f32_agrees_with_f64() {
    for (i, &(d, k, n)) in SHAPES.iter().enumerate() {
        let path = random_path(800 + i as u64, n.min(100), d, 0.1);
        let p32: Vec<f32> = path.iter().map(|&x| x as f32).collect();
        let s32 = signature(&p32, d, k).unwrap();
        let s64 = signature(&path, d, k).unwrap();
        let up: Vec<f64> = s32.iter().map(|&x| x as f64).collect();
        let scale = s64.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        let err = up
            .iter()
            .zip(&s64)
            .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        assert!(
            err <= 1e-4 * scale.max(1e-3),
            "f32 vs f64 d={d} k={k}: {err:e}"
        );
    }
}

#[test]
fn backprop_matches_finite_differences() {
    for (i, &(d, k, n)) in [
        (1usize, 3usize, 4usize),
        (2, 4, 6),
        (3, 3, 9),
        (5, 2, 5),
        (4, 4, 70),
    ]
    .iter()
    .enumerate()
    {
        let path = random_path(900 + i as u64, n, d, 0.5);
        let l = sig_length(d, k).unwrap();
        let deriv = random_vec(950 + i as u64, l);
        let f = |p: &[f64]| -> f64 {
            let s = signature(p, d, k).unwrap();
            s.iter().zip(&deriv).map(|(a, b)| a * b).sum()
        };
        let grad = pathsig::sig_backprop(&deriv, &path, d, k).unwrap();
        let eps = 1e-5;
        let scale = grad.iter().fold(1e-3f64, |m, x| m.max(x.abs()));
        for j in 0..n * d {
            let mut p = path.clone();
            p[j] += eps;
            let fp = f(&p);
            p[j] -= 2.0 * eps;
            let fm = f(&p);
            let fd = (fp - fm) / (2.0 * eps);
            assert!(
                (fd - grad[j]).abs() <= 1e-6 * scale,
                "d={d} k={k} j={j}: fd {fd} vs {}",
                grad[j]
            );
        }
        // The batched form agrees.
        let two: Vec<f64> = path.iter().chain(&path).copied().collect();
        let derivs: Vec<f64> = deriv.iter().chain(&deriv).copied().collect();
        let gb = pathsig::sig_backprop_batch(&derivs, &two, 2, d, k).unwrap();
        assert_eq!(&gb[..n * d], &grad[..]);
        assert_eq!(&gb[n * d..], &grad[..]);
        // f32 too.
        let p32: Vec<f32> = path.iter().map(|&x| x as f32).collect();
        let d32: Vec<f32> = deriv.iter().map(|&x| x as f32).collect();
        let g32 = pathsig::sig_backprop(&d32, &p32, d, k).unwrap();
        for (a, b) in g32.iter().zip(&grad) {
            assert!((*a as f64 - b).abs() <= 1e-3 * scale);
        }
    }
}

/// Benchmark-sized shapes (several kernel chunks, the lane kernel) against the definition.
#[test]
fn large_shapes_match_definition() {
    for (i, &(d, k, n)) in [
        (11usize, 4usize, 400usize),
        (17, 4, 100),
        (111, 2, 600),
        (4, 4, 1000),
    ]
    .iter()
    .enumerate()
    {
        let b = 3;
        let paths = random_path(1000 + i as u64, b * n, d, 0.05);
        let out = pathsig::signature_batch(&paths, b, d, k).unwrap();
        let l = sig_length(d, k).unwrap();
        for j in 0..b {
            let want = reference_signature(&paths[j * n * d..(j + 1) * n * d], d, k);
            assert_sig_close(
                &out[j * l..(j + 1) * l],
                &want,
                d,
                k,
                1e-9,
                &format!("d={d} k={k}"),
            );
        }
    }
}
