//! Bad input gives a clear error, never a panic.

use pathsig::{sig_backprop, signature, signature_batch, LogSigBasis, SigError, Signature};

#[test]
fn bad_shapes_and_values() {
    let p = [0.0f64, 1.0, 2.0, 3.0];
    assert_eq!(signature::<f64>(&[], 2, 2), Err(SigError::EmptyPath));
    assert_eq!(signature(&p, 2, 0), Err(SigError::ZeroDepth));
    assert_eq!(signature(&p, 0, 2), Err(SigError::ZeroDimension));
    assert!(matches!(
        signature(&p, 3, 2),
        Err(SigError::RaggedPath { .. })
    ));
    assert!(matches!(
        signature(&[0.0, f64::NAN], 2, 2),
        Err(SigError::NonFinite { index: 1, .. })
    ));
    assert!(matches!(
        signature(&[f32::INFINITY, 0.0], 2, 2),
        Err(SigError::NonFinite { index: 0, .. })
    ));
    assert!(matches!(
        signature(&p, 2, 200),
        Err(SigError::TooLarge { .. })
    ));
    assert!(matches!(
        signature(&p, 2, 62),
        Err(SigError::TooLarge { .. })
    ));
    assert_eq!(signature_batch(&p, 0, 2, 2), Err(SigError::EmptyBatch));
    assert!(matches!(
        signature_batch(&p, 3, 2, 2),
        Err(SigError::RaggedPath { .. })
    ));
    assert!(matches!(
        sig_backprop(&[1.0; 5], &p, 2, 2),
        Err(SigError::BadLength {
            expected: 6,
            got: 5,
            ..
        })
    ));
    let mut s = Signature::<f64>::new(2, 3).unwrap();
    assert!(matches!(s.push(&[1.0]), Err(SigError::BadLength { .. })));
    assert!(matches!(
        s.push(&[1.0, f64::NAN]),
        Err(SigError::NonFinite { .. })
    ));
    let other = Signature::<f64>::new(3, 3).unwrap();
    assert!(matches!(
        s.combine(&other),
        Err(SigError::ShapeMismatch { .. })
    ));
    let b = LogSigBasis::new(2, 3).unwrap();
    assert!(matches!(
        b.logsig(&p, 3),
        Err(SigError::ShapeMismatch { .. })
    ));
    assert!(b.logsig::<f64>(&[], 2).is_err());
    assert!(LogSigBasis::new(0, 3).is_err());
    // Messages say what is wrong.
    let msg = signature(&p, 2, 0).unwrap_err().to_string();
    assert!(msg.contains("depth"), "{msg}");
}

#[test]
fn huge_but_representable_size_is_an_error_not_an_abort() {
    // 2^40 elements fit in usize but cannot be allocated here.
    let r = signature(&[0.0f64, 0.0, 1.0, 1.0], 2, 40);
    assert!(matches!(r, Err(SigError::TooLarge { .. })), "{r:?}");
}

#[test]
fn tensor_helpers_check_lengths() {
    let lay = pathsig::Layout::new(2, 3).unwrap();
    let a = vec![0.0f64; lay.len()];
    assert!(matches!(
        pathsig::chen_product(&lay, &a, &a[1..]),
        Err(SigError::BadLength { .. })
    ));
    assert!(matches!(
        pathsig::segment_signature(&lay, &[1.0f64]),
        Err(SigError::BadLength { .. })
    ));
    assert!(pathsig::group_inverse(&lay, &a[..3]).is_err());
    assert!(pathsig::tensor_log(&lay, &[f64::NAN; 14]).is_err());
    assert!(pathsig::sig_combine(&a, &a, 2, 3).is_ok());
}
