//! The portable and AVX2 code paths agree with the default (widest) one. A separate test
//! binary, since the SIMD cap is process-wide.

mod common;

use common::{assert_sig_close, random_path};
use pathsig::{set_max_simd_level, sig_length, signature, signature_batch, SimdLevel};

#[test]
fn every_simd_level_gives_the_same_signatures() {
    let shapes = [
        (2usize, 5usize, 40usize),
        (3, 4, 600),
        (4, 4, 50),
        (11, 4, 30),
        (17, 3, 20),
        (111, 2, 12),
        // Lane-kernel shapes without a constant dimension of their own.
        (7, 2, 30),
        (2, 3, 25),
    ];
    for (i, &(d, k, n)) in shapes.iter().enumerate() {
        let b = 9;
        let paths = random_path(40 + i as u64, b * n, d, 0.3);
        let p32: Vec<f32> = paths.iter().map(|&x| x as f32).collect();
        set_max_simd_level(SimdLevel::Avx512);
        let want = signature_batch(&paths, b, d, k).unwrap();
        let want32 = signature_batch(&p32, b, d, k).unwrap();
        let want1 = signature(&paths[..n * d], d, k).unwrap();
        for level in [SimdLevel::Avx2, SimdLevel::Portable] {
            set_max_simd_level(level);
            let got = signature_batch(&paths, b, d, k).unwrap();
            let l = sig_length(d, k).unwrap();
            for j in 0..b {
                let r = j * l..(j + 1) * l;
                assert_sig_close(
                    &got[r.clone()],
                    &want[r],
                    d,
                    k,
                    1e-9,
                    &format!("{level:?} d={d}"),
                );
            }
            let got1 = signature(&paths[..n * d], d, k).unwrap();
            assert_sig_close(
                &got1,
                &want1,
                d,
                k,
                1e-9,
                &format!("{level:?} single d={d}"),
            );
            let got32 = signature_batch(&p32, b, d, k).unwrap();
            let scale = want32.iter().fold(1e-3f32, |m, x| m.max(x.abs()));
            for (a, c) in got32.iter().zip(&want32) {
                assert!((a - c).abs() <= 1e-4 * scale, "{level:?} f32 d={d}");
            }
        }
    }
    set_max_simd_level(SimdLevel::Avx512);
}
