//! `cilo signature` end to end: the binary on real files, good and bad.

use std::path::Path;
use std::process::Command;

use cilo::io::{read_npy, write_npy, NpyArray};

fn cilo(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_cilo"))
        .args(args)
        .output()
        .expect("the cilo binary runs")
}

fn parabola() -> NpyArray {
    // The seed's example: points (5 + t, (5 + t)^2), t = 1..10.
    let mut v = Vec::new();
    for t in 1..=10 {
        let x = 5.0 + f64::from(t);
        v.extend([x, x * x]);
    }
    NpyArray::from_f64(vec![10, 2], v)
}

#[test]
fn signature_of_the_seed_example_and_a_batch() {
    let dir = tempfile::tempdir().unwrap();
    let (input, output) = (dir.path().join("p.npy"), dir.path().join("s.npy"));
    write_npy(&input, &parabola()).unwrap();
    let out = cilo(&[
        "signature",
        "--depth",
        "2",
        input.to_str().unwrap(),
        "-o",
        output.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s = read_npy(&output).unwrap();
    assert_eq!(s.shape, vec![1, 6]);
    assert_eq!(
        s.to_f64().unwrap(),
        vec![9.0, 189.0, 40.5, 970.5, 730.5, 17860.5]
    );

    // A batch of f32 paths, two threads, and the log-signature.
    let batch = NpyArray::from_f32(
        vec![3, 5, 4],
        (0..60).map(|i| (i as f32 * 0.37).sin()).collect(),
    );
    write_npy(&input, &batch).unwrap();
    let out = cilo(&[
        "signature",
        "--depth",
        "3",
        "--threads",
        "2",
        input.to_str().unwrap(),
        "-o",
        output.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s = read_npy(&output).unwrap();
    assert_eq!(
        (s.shape.clone(), s.dtype_name()),
        (vec![3, 4 + 16 + 64], "float32")
    );
    let out = cilo(&[
        "signature",
        "--log",
        "--depth",
        "3",
        input.to_str().unwrap(),
        "-o",
        output.to_str().unwrap(),
    ]);
    assert!(out.status.success());
    // Lyndon words on 4 letters up to length 3: 4 + 6 + 20.
    assert_eq!(read_npy(&output).unwrap().shape, vec![3, 30]);
}

fn expect_error(input: &Path, bytes: &[u8], needle: &str) {
    std::fs::write(input, bytes).unwrap();
    let output = input.with_file_name("out.npy");
    let out = cilo(&[
        "signature",
        "--depth",
        "2",
        input.to_str().unwrap(),
        "-o",
        output.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "accepted {needle}");
    assert!(err.contains(input.to_str().unwrap()), "{err}");
    assert!(err.contains(needle), "expected '{needle}' in: {err}");
    assert!(!output.exists(), "an output was written for a bad input");
}

fn npy_bytes(header: &str, data: &[u8]) -> Vec<u8> {
    let mut h = header.to_string();
    while !(10 + h.len() + 1).is_multiple_of(64) {
        h.push(' ');
    }
    h.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(h.len() as u16).to_le_bytes());
    out.extend_from_slice(h.as_bytes());
    out.extend_from_slice(data);
    out
}

#[test]
fn bad_files_are_named_and_write_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.npy");
    let zeros = vec![0u8; 8 * 6];
    expect_error(&input, b"hello, not numpy", "not a .npy");
    expect_error(
        &input,
        &npy_bytes(
            "{'descr': '<f8', 'fortran_order': True, 'shape': (3, 2), }",
            &zeros,
        ),
        "Fortran",
    );
    expect_error(
        &input,
        &npy_bytes(
            "{'descr': '<i8', 'fortran_order': False, 'shape': (3, 2), }",
            &zeros,
        ),
        "int64",
    );
    expect_error(
        &input,
        &npy_bytes(
            "{'descr': '<f8', 'fortran_order': False, 'shape': (6,), }",
            &zeros,
        ),
        "shape",
    );
    expect_error(
        &input,
        &npy_bytes(
            "{'descr': '<f8', 'fortran_order': False, 'shape': (30, 2), }",
            &zeros,
        ),
        "hold",
    );
    let mut nan = zeros.clone();
    nan[..8].copy_from_slice(&f64::NAN.to_le_bytes());
    expect_error(
        &input,
        &npy_bytes(
            "{'descr': '<f8', 'fortran_order': False, 'shape': (3, 2), }",
            &nan,
        ),
        "finite",
    );
}

#[test]
fn bench_sig_runs_under_every_simd_cap_and_refuses_an_unknown_one() {
    for cap in ["portable", "avx2", "avx512"] {
        let out = cilo(&[
            "bench",
            "sig",
            "--cases",
            "W5",
            "--dtype",
            "f32",
            "--reps",
            "1",
            "--threads",
            "1",
            "--json",
            "--max-simd",
            cap,
        ]);
        assert!(
            out.status.success(),
            "{cap}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let text = String::from_utf8_lossy(&out.stdout);
        let lines: Vec<serde_json::Value> = text
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(lines.len(), 1, "{text}");
        assert_eq!(lines[0]["case"], "W5");
        assert_eq!(lines[0]["max_simd"], cap, "the cap the timing ran under");
        assert!(lines[0]["median_ms"].as_f64().unwrap() > 0.0);
    }
    let out = cilo(&["bench", "sig", "--max-simd", "sse"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("sse") && err.contains("avx2") && err.contains("portable"),
        "{err}"
    );
}
