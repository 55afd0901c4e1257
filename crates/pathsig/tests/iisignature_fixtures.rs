//! Agreement with iisignature 0.24 on the committed fixtures
//! (made by scripts/fixtures/make_pathsig_fixtures.py).

mod common;

use common::max_rel_err;
use serde_json::Value;

/// Elementwise relative error allowed in f64; each element's error is divided by
/// `max(|expected|, 1e-6 * max |expected|)` so that entries that are zero up to rounding
/// (e.g. cancelling log-signature terms) are compared on the scale of the vector.
const TOL: f64 = 1e-10;

fn fixtures() -> Value {
    let text = include_str!("fixtures/iisignature.json");
    serde_json::from_str(text).expect("fixture JSON")
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect()
}

fn each_case(field: &str, mut f: impl FnMut(&Value, usize, usize, Vec<f64>, Vec<f64>)) -> usize {
    let doc = fixtures();
    assert_eq!(
        doc["generator"],
        "scripts/fixtures/make_pathsig_fixtures.py"
    );
    let mut count = 0;
    for case in doc["cases"].as_array().unwrap() {
        if case.get(field).is_none() {
            continue;
        }
        let d = case["d"].as_u64().unwrap() as usize;
        let k = case["depth"].as_u64().unwrap() as usize;
        f(case, d, k, floats(&case["path"]), floats(&case[field]));
        count += 1;
    }
    count
}

#[test]
fn signatures_match_iisignature() {
    let n = each_case("sig", |case, d, k, path, want| {
        let got = pathsig::signature(&path, d, k).unwrap();
        let e = max_rel_err(&got, &want, 1e-6);
        assert!(e <= TOL, "{}: sig error {e:e}", case["name"]);
        // The streaming form agrees too.
        let mut s = pathsig::Signature::<f64>::new(d, k).unwrap();
        for p in path.chunks_exact(d) {
            s.push(p).unwrap();
        }
        let e = max_rel_err(&s.values(), &want, 1e-6);
        assert!(e <= TOL, "{}: streamed sig error {e:e}", case["name"]);
    });
    assert!(n >= 8);
}

#[test]
fn logsigs_match_iisignature_s_method() {
    let n = each_case("logsig", |case, d, k, path, want| {
        let basis = pathsig::LogSigBasis::new(d, k).unwrap();
        assert_eq!(basis.len(), want.len(), "{}: logsig length", case["name"]);
        let got = basis.logsig(&path, d).unwrap();
        // iisignature's own value of a coefficient that cancels to zero is rounding noise of
        // order 1e-16 of the level's scale, hence the larger floor here.
        let e = max_rel_err(&got, &want, 1e-3);
        assert!(e <= TOL, "{}: logsig error {e:e}", case["name"]);
    });
    assert!(n >= 8);
}

#[test]
fn sigbackprop_matches_iisignature() {
    let n = each_case("backprop", |case, d, k, path, want| {
        let deriv = floats(&case["deriv"]);
        let got = pathsig::sig_backprop(&deriv, &path, d, k).unwrap();
        // iisignature 0.24 returns sigbackprop in float32 even for float64 input.
        let e = max_rel_err(&got, &want, 1.0);
        assert!(
            e <= 1e-6,
            "{}: backprop vs float32 iisignature {e:e}",
            case["name"]
        );
        if case.get("backprop_f64").is_none() {
            return;
        }
        // The float64 reference is a difference stencil: entries that are exactly zero carry
        // its rounding noise, about 1e-15 of the gradient's scale, hence the larger floor.
        let want = floats(&case["backprop_f64"]);
        let e = max_rel_err(&got, &want, 1e-3);
        assert!(e <= TOL, "{}: backprop error {e:e}", case["name"]);
    });
    assert!(n >= 8);
}
