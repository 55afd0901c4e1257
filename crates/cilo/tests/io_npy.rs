//! `cilo::io`: numpy-written files, round trips, and hand-made bad files.

use std::path::{Path, PathBuf};

use cilo::io::{
    encode_npy, parse_npy, read_npy, read_npz, write_npy, write_npz, write_npz_views, ArrayData,
    IoError, NpyArray, NpyView,
};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/io")
        .join(name)
}

fn write_bytes(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

/// A .npy v1.0 file with the given header dict and data bytes.
fn npy_bytes(dict: &str, data: &[u8]) -> Vec<u8> {
    let mut h = dict.to_string();
    let pad = (64 - (10 + h.len() + 1) % 64) % 64;
    h.extend(std::iter::repeat_n(' ', pad));
    h.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(h.len() as u16).to_le_bytes());
    out.extend_from_slice(h.as_bytes());
    out.extend_from_slice(data);
    out
}

#[test]
fn reads_numpy_written_arrays() {
    let a = read_npy(&fixture("f64_2d.npy")).unwrap();
    assert_eq!(a.shape, vec![3, 4]);
    let v = a.to_f64().unwrap();
    assert_eq!(v[5], 5.0 / 7.0);
    let a = read_npy(&fixture("f32_3d.npy")).unwrap();
    assert_eq!(a.shape, vec![2, 3, 4]);
    match &a.data {
        ArrayData::F32(v) => assert_eq!(v[23], (23.0f32 - 5.5) / 3.0),
        other => panic!("expected f32, got {}", other.dtype_name()),
    }
    let s = read_npy(&fixture("scalar_f64.npy")).unwrap();
    assert!(s.shape.is_empty());
    assert_eq!(s.scalar().unwrap(), 3.25);
    let b = read_npy(&fixture("bool_1d.npy")).unwrap();
    assert_eq!(b.to_bool().unwrap(), vec![true, false, true]);
    assert_eq!(
        read_npy(&fixture("i64_1d.npy")).unwrap().data,
        ArrayData::I64(vec![-1, 0, 7])
    );
    assert_eq!(
        read_npy(&fixture("i32_1d.npy")).unwrap().data,
        ArrayData::I32(vec![-2, 5])
    );
    assert_eq!(
        read_npy(&fixture("u8_1d.npy")).unwrap().data,
        ArrayData::U8(vec![0, 255])
    );
    let e = read_npy(&fixture("empty_0x3.npy")).unwrap();
    assert_eq!(e.shape, vec![0, 3]);
    assert!(e.is_empty());
}

#[test]
fn reads_numpy_written_npz_stored_and_deflated() {
    let m = read_npz(&fixture("plain.npz")).unwrap();
    assert_eq!(
        m.keys().cloned().collect::<Vec<_>>(),
        vec!["a", "flag", "m"]
    );
    assert_eq!(m["a"].to_f64().unwrap(), vec![0.0, 1.0, 2.0, 3.0]);
    assert_eq!(m["flag"].shape, Vec::<usize>::new());
    assert_eq!(m["flag"].to_bool().unwrap(), vec![true]);
    assert_eq!(m["m"].data, ArrayData::F32(vec![1.0; 4]));
    let c = read_npz(&fixture("compressed.npz")).unwrap();
    assert_eq!(c["a"].to_f64().unwrap()[999], 999.0);
    assert_eq!(c["b"].data, ArrayData::I64(vec![0; 3]));
}

#[test]
fn npy_and_npz_round_trip_every_dtype() {
    let dir = tempfile::tempdir().unwrap();
    let arrays = [
        NpyArray::from_f64(
            vec![2, 3],
            vec![1.5, -2.0, f64::MAX, f64::MIN_POSITIVE, 0.0, -0.0],
        ),
        NpyArray::from_f32(vec![], vec![7.25]),
        NpyArray::from_bool(vec![3], vec![true, false, true]),
        NpyArray::from_i64(vec![1, 2], vec![i64::MIN, i64::MAX]),
        NpyArray {
            shape: vec![2],
            data: ArrayData::I32(vec![-3, 4]),
        },
        NpyArray {
            shape: vec![0, 5],
            data: ArrayData::U8(vec![]),
        },
    ];
    for (i, a) in arrays.iter().enumerate() {
        let p = dir.path().join(format!("{i}.npy"));
        write_npy(&p, a).unwrap();
        assert_eq!(&read_npy(&p).unwrap(), a);
        assert_eq!(&parse_npy(&encode_npy(a).unwrap(), "mem").unwrap(), a);
        // Header is padded so that the data starts on a 64-byte boundary.
        let bytes = std::fs::read(&p).unwrap();
        let hlen = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
        assert_eq!((10 + hlen) % 64, 0);
    }
    let named: Vec<(String, &NpyArray)> = arrays
        .iter()
        .enumerate()
        .map(|(i, a)| (format!("k{i}"), a))
        .collect();
    let refs: Vec<(&str, &NpyArray)> = named.iter().map(|(k, a)| (k.as_str(), *a)).collect();
    let p = dir.path().join("all.npz");
    write_npz(&p, &refs).unwrap();
    let back = read_npz(&p).unwrap();
    assert_eq!(back.len(), arrays.len());
    for (k, a) in &refs {
        assert_eq!(&&back[*k], a);
    }
    // No temporary files are left behind.
    let left: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".tmp"))
        .collect();
    assert!(left.is_empty(), "{left:?}");
}

fn err_text(e: IoError) -> String {
    e.to_string()
}

#[test]
fn refuses_numpy_files_it_does_not_support() {
    let e = read_npy(&fixture("big_endian.npy")).unwrap_err();
    assert!(matches!(e, IoError::BigEndian { .. }), "{e}");
    assert!(err_text(e).contains("big_endian.npy"));
    let e = read_npy(&fixture("fortran.npy")).unwrap_err();
    assert!(matches!(e, IoError::FortranOrder { .. }), "{e}");
    let e = read_npy(&fixture("object.npy")).unwrap_err();
    assert!(matches!(e, IoError::ObjectArray { .. }), "{e}");
    let e = read_npy(&fixture("complex.npy")).unwrap_err();
    let msg = e.to_string();
    assert!(matches!(e, IoError::UnsupportedDtype { .. }), "{msg}");
    assert!(msg.contains("'<c16'") && msg.contains("float32"), "{msg}");
}

#[test]
fn refuses_hand_made_bad_npy_files() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let good = "{'descr': '<f8', 'fortran_order': False, 'shape': (2,), }";

    let p = write_bytes(d, "magic.npy", b"PK\x03\x04 not numpy at all");
    let e = read_npy(&p).unwrap_err();
    assert!(matches!(e, IoError::BadMagic { .. }), "{e}");
    assert!(e.to_string().contains("magic.npy"));

    let mut v = npy_bytes(good, &[0u8; 16]);
    v[6] = 4;
    let p = write_bytes(d, "version.npy", &v);
    let e = read_npy(&p).unwrap_err();
    assert!(e.to_string().contains("version 4.0"), "{e}");

    let p = write_bytes(d, "trunc.npy", &npy_bytes(good, &[0u8; 12]));
    let e = read_npy(&p).unwrap_err();
    // 12 bytes cannot hold 16: refused before reading, naming both sizes.
    assert!(
        matches!(
            e,
            IoError::TooLarge {
                needed: 16,
                available: 12,
                ..
            }
        ),
        "{e}"
    );

    let p = write_bytes(d, "extra.npy", &npy_bytes(good, &[0u8; 20]));
    assert!(matches!(
        read_npy(&p).unwrap_err(),
        IoError::TrailingData { extra: 4, .. }
    ));

    let huge = "{'descr': '<f8', 'fortran_order': False, 'shape': (100000000000, 100000), }";
    let p = write_bytes(d, "huge.npy", &npy_bytes(huge, &[0u8; 8]));
    let e = read_npy(&p).unwrap_err();
    assert!(matches!(e, IoError::TooLarge { .. }), "{e}");

    let over = "{'descr': '<f8', 'fortran_order': False, 'shape': (18446744073709551615, 3), }";
    let p = write_bytes(d, "overflow.npy", &npy_bytes(over, &[]));
    let e = read_npy(&p).unwrap_err();
    assert!(matches!(e, IoError::ShapeOverflow { .. }), "{e}");

    let p = write_bytes(
        d,
        "nodescr.npy",
        &npy_bytes("{'fortran_order': False, 'shape': (2,), }", &[0u8; 16]),
    );
    assert!(read_npy(&p)
        .unwrap_err()
        .to_string()
        .contains("missing key 'descr'"));

    let p = write_bytes(
        d,
        "garbage.npy",
        &npy_bytes("{'descr': '<f8', 'shape': __import__('os')}", &[]),
    );
    assert!(matches!(
        read_npy(&p).unwrap_err(),
        IoError::BadHeader { .. }
    ));

    let p = write_bytes(
        d,
        "structured.npy",
        &npy_bytes(
            "{'descr': [('a', '<f8')], 'fortran_order': False, 'shape': (1,), }",
            &[0u8; 8],
        ),
    );
    assert!(matches!(
        read_npy(&p).unwrap_err(),
        IoError::UnsupportedDtype { .. }
    ));

    let p = write_bytes(
        d,
        "badbool.npy",
        &npy_bytes(
            "{'descr': '|b1', 'fortran_order': False, 'shape': (2,), }",
            &[1, 7],
        ),
    );
    assert!(matches!(
        read_npy(&p).unwrap_err(),
        IoError::BadBool {
            index: 1,
            value: 7,
            ..
        }
    ));

    let e = read_npy(&d.join("missing.npy")).unwrap_err();
    assert!(e.to_string().contains("missing.npy"), "{e}");
}

#[test]
fn refuses_bad_npz_files() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let p = write_bytes(d, "notzip.npz", b"hello, this is not a zip archive at all");
    let e = read_npz(&p).unwrap_err();
    assert!(matches!(e, IoError::NotZip { .. }), "{e}");
    assert!(e.to_string().contains("notzip.npz"));

    let whole = std::fs::read(fixture("plain.npz")).unwrap();
    let p = write_bytes(d, "cut.npz", &whole[..whole.len() / 2]);
    assert!(matches!(read_npz(&p).unwrap_err(), IoError::NotZip { .. }));

    // A stored zip entry whose name climbs out of the archive.
    let p = d.join("evil.npz");
    {
        use std::io::Write;
        let mut z = zip::ZipWriter::new(std::fs::File::create(&p).unwrap());
        z.start_file("../../x.npy", zip::write::SimpleFileOptions::default())
            .unwrap();
        z.write_all(&encode_npy(&NpyArray::scalar_f64(1.0)).unwrap())
            .unwrap();
        z.finish().unwrap();
    }
    let e = read_npz(&p).unwrap_err();
    assert!(matches!(e, IoError::UnsafeEntry { .. }), "{e}");
    assert!(e.to_string().contains("../../x.npy"));

    // A tiny entry whose header declares 8 TB: refused before allocating.
    let p = d.join("bomb.npz");
    {
        use std::io::Write;
        let mut z = zip::ZipWriter::new(std::fs::File::create(&p).unwrap());
        z.start_file("a.npy", zip::write::SimpleFileOptions::default())
            .unwrap();
        z.write_all(&npy_bytes(
            "{'descr': '<f8', 'fortran_order': False, 'shape': (1000000, 1000000), }",
            &[0u8; 64],
        ))
        .unwrap();
        z.finish().unwrap();
    }
    let e = read_npz(&p).unwrap_err();
    assert!(matches!(e, IoError::TooLarge { .. }), "{e}");
    assert!(e.to_string().contains("bomb.npz[a.npy]"), "{e}");
}

#[test]
fn writing_checks_shapes_and_keys() {
    let dir = tempfile::tempdir().unwrap();
    let bad = NpyArray::from_f64(vec![2, 2], vec![1.0; 3]);
    let p = dir.path().join("bad.npy");
    assert!(matches!(
        write_npy(&p, &bad).unwrap_err(),
        IoError::ShapeMismatch {
            expected: 4,
            got: 3,
            ..
        }
    ));
    assert!(!p.exists());
    let a = NpyArray::scalar_f64(1.0);
    let p = dir.path().join("k.npz");
    assert!(matches!(
        write_npz(&p, &[("../x", &a)]).unwrap_err(),
        IoError::BadKey { .. }
    ));
    assert!(matches!(
        write_npz(&p, &[("a", &a), ("a", &a)]).unwrap_err(),
        IoError::DuplicateKey { .. }
    ));
    let e = write_npy(&dir.path().join("no/such/dir/x.npy"), &a).unwrap_err();
    assert!(e.to_string().contains("x.npy"), "{e}");
}

#[test]
fn borrowed_views_write_the_same_file_as_owned_arrays() {
    let dir = tempfile::tempdir().unwrap();
    // More elements than one write buffer (16,384), and every dtype's path through `view`.
    let big: Vec<f32> = (0..40_000).map(|i| i as f32 * 0.25 - 7.0).collect();
    let owned = [
        ("s", NpyArray::from_f32(vec![10_000, 4], big.clone())),
        ("b", NpyArray::from_bool(vec![3], vec![true, false, true])),
        ("i", NpyArray::from_i64(vec![2], vec![-5, 1 << 40])),
        ("x", NpyArray::scalar_f64(0.1)),
    ];
    let (a, b) = (dir.path().join("owned.npz"), dir.path().join("views.npz"));
    let refs: Vec<(&str, &NpyArray)> = owned.iter().map(|(k, v)| (*k, v)).collect();
    write_npz(&a, &refs).unwrap();
    let mut views: Vec<(&str, NpyView<'_>)> = owned.iter().map(|(k, v)| (*k, v.view())).collect();
    views[0].1 = NpyView::f32(vec![10_000, 4], &big);
    write_npz_views(&b, &views).unwrap();
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    let back = read_npz(&b).unwrap();
    assert_eq!(back["s"], owned[0].1);
    // A view whose shape does not match its data is refused before any file exists.
    let c = dir.path().join("bad.npz");
    let e = write_npz_views(&c, &[("s", NpyView::f32(vec![3, 3], &big[..8]))]).unwrap_err();
    assert!(
        matches!(
            e,
            IoError::ShapeMismatch {
                expected: 9,
                got: 8,
                ..
            }
        ),
        "{e}"
    );
    assert!(!c.exists());
}
