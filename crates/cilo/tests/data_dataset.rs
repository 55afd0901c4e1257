//! `cilo::data`: the shipped datasets in both layouts, round trips, and validation errors.

use std::path::{Path, PathBuf};

use cilo::data::{DataError, Dataset, DatasetBuilder, Layout, Precision, SummaryKind};
use cilo::io::{read_npz, write_npz, NpyArray};

fn shared() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data")
}

fn shared_files() -> Vec<PathBuf> {
    let mut files = Vec::new();
    for sub in ["cilo", "experts"] {
        let dir = shared().join(sub);
        let Ok(rd) = std::fs::read_dir(&dir) else {
            continue;
        };
        for e in rd {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "npz") {
                files.push(p);
            }
        }
    }
    files.sort();
    files
}

#[test]
fn shipped_files_read_with_expected_contents() {
    let files = shared_files();
    if files.is_empty() {
        eprintln!("../shared/data not found; skipping");
        return;
    }
    assert_eq!(files.len(), 10, "{files:?}");
    let hopper = Dataset::read(&shared().join("experts/Hopper-v5_trpo.npz")).unwrap();
    assert_eq!(
        (hopper.len(), hopper.obs_dim, hopper.act_dim),
        (10000, 11, 3)
    );
    assert_eq!(hopper.n_episodes(), 10);
    assert_eq!(hopper.precision, Precision::F32);
    let (mean, _) = hopper.return_stats().unwrap();
    assert!((mean - 3625.6).abs() < 0.1, "{mean}");
    hopper.validate_dims(11, 3).unwrap();
    let e = hopper.validate_dims(17, 3).unwrap_err();
    assert!(matches!(e, DataError::Dims { .. }));
    assert!(e.to_string().contains("Hopper-v5_trpo.npz"), "{e}");

    let (paper, layout) = Dataset::read_with_layout(&shared().join("cilo/Hopper-v3.npz")).unwrap();
    assert_eq!(layout, Layout::Paper);
    assert_eq!(paper.summary.unwrap().kind, SummaryKind::Expert);
    assert!((paper.return_stats().unwrap().0 - 3760.69).abs() < 0.01);
    assert_eq!(paper.n_episodes(), 10);

    let pool = Dataset::read(&shared().join("cilo/random_pendulum.npz")).unwrap();
    assert_eq!(pool.summary.unwrap().kind, SummaryKind::Random);
    assert_eq!(pool.len(), 50000);
    // No `starts` key: inferred from continuity, about 50000 / 5.7 episodes.
    assert_eq!(pool.n_episodes(), 8767);
}

#[test]
fn every_shipped_file_round_trips_through_the_other_layout() {
    let dir = tempfile::tempdir().unwrap();
    for f in shared_files() {
        let (a, layout) = Dataset::read_with_layout(&f).unwrap();
        let other = match layout {
            Layout::Experts => Layout::Paper,
            Layout::Paper => Layout::Experts,
        };
        let out = dir.path().join(f.file_name().unwrap());
        a.write(&out, other).unwrap();
        let (mut b, layout_b) = Dataset::read_with_layout(&out).unwrap();
        assert_eq!(layout_b, other, "{}", f.display());
        b.source = a.source.clone();
        assert_eq!(a, b, "{} changed in the round trip", f.display());
        // And back to the original layout.
        a.write(&out, layout).unwrap();
        let mut c = Dataset::read(&out).unwrap();
        c.source = a.source.clone();
        assert_eq!(a, c, "{}", f.display());
    }
}

#[test]
fn episodes_concat_and_builder() {
    let mut b = DatasetBuilder::new(1, 1);
    b.push(true, &[0.0], &[0.5], 1.0, &[1.0], false);
    b.push(false, &[1.0], &[0.5], 2.0, &[2.0], true);
    assert_eq!(b.end_episode(), 3.0);
    b.push(true, &[0.0], &[0.1], 4.0, &[5.0], false);
    let d = b.finish();
    d.validate().unwrap();
    assert_eq!(d.episodes().collect::<Vec<_>>(), vec![0..2, 2..3]);
    assert_eq!(d.returns().unwrap(), &[3.0]);
    let c = Dataset::concat(&[d.clone(), d.clone()]).unwrap();
    assert_eq!(c.len(), 6);
    assert_eq!(c.n_episodes(), 4);
    // The first part ends mid-episode: returns would no longer line up, so they are dropped.
    assert!(c.episode_returns.is_none());
    c.validate().unwrap();
    let e = Dataset::concat(&[d.clone(), Dataset::empty(2, 1)]).unwrap_err();
    assert!(e.to_string().contains("dimensions"), "{e}");
}

fn good_arrays() -> Vec<(&'static str, NpyArray)> {
    vec![
        (
            "states",
            NpyArray::from_f64(vec![3, 2], vec![0., 0., 1., 1., 9., 9.]),
        ),
        (
            "next_states",
            NpyArray::from_f64(vec![3, 2], vec![1., 1., 2., 2., 8., 8.]),
        ),
        (
            "actions",
            NpyArray::from_f32(vec![3, 1], vec![0.1, 0.2, 0.3]),
        ),
        ("rewards", NpyArray::from_f32(vec![3], vec![1., 1., 1.])),
        (
            "episode_starts",
            NpyArray::from_bool(vec![3], vec![true, false, true]),
        ),
        (
            "terminals",
            NpyArray::from_bool(vec![3], vec![false, true, false]),
        ),
        ("episode_returns", NpyArray::from_f64(vec![1], vec![2.0])),
    ]
}

fn write_variant(
    dir: &Path,
    name: &str,
    edit: impl FnOnce(&mut Vec<(&'static str, NpyArray)>),
) -> PathBuf {
    let mut arrays = good_arrays();
    edit(&mut arrays);
    let p = dir.join(name);
    let refs: Vec<(&str, &NpyArray)> = arrays.iter().map(|(k, a)| (*k, a)).collect();
    write_npz(&p, &refs).unwrap();
    p
}

fn set(arrays: &mut [(&'static str, NpyArray)], key: &str, a: NpyArray) {
    arrays.iter_mut().find(|(k, _)| *k == key).unwrap().1 = a;
}

#[test]
fn validation_errors_name_file_key_and_expectation() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let ok = write_variant(d, "ok.npz", |_| {});
    let ds = Dataset::read(&ok).unwrap();
    assert_eq!(ds.n_episodes(), 2);

    let p = write_variant(d, "missing.npz", |a| a.retain(|(k, _)| *k != "actions"));
    let e = Dataset::read(&p).unwrap_err().to_string();
    assert!(
        e.contains("missing.npz") && e.contains("'actions'") && e.contains("experts layout"),
        "{e}"
    );

    let p = write_variant(d, "len.npz", |a| {
        set(a, "actions", NpyArray::from_f32(vec![2, 1], vec![0.1, 0.2]))
    });
    let e = Dataset::read(&p).unwrap_err();
    assert!(
        matches!(&e, DataError::LengthMismatch { key, len: 2, expected: 3, .. } if key == "actions"),
        "{e}"
    );

    let p = write_variant(d, "dims.npz", |a| {
        set(a, "states", NpyArray::from_f64(vec![6], vec![0.0; 6]))
    });
    let e = Dataset::read(&p).unwrap_err();
    assert!(matches!(e, DataError::WrongShape { .. }), "{e}");

    let p = write_variant(d, "nan.npz", |a| {
        set(
            a,
            "next_states",
            NpyArray::from_f64(vec![3, 2], vec![1., 1., 2., f64::NAN, 8., 8.]),
        )
    });
    let e = Dataset::read(&p).unwrap_err();
    assert!(
        matches!(
            e,
            DataError::NonFinite {
                key: "next_states",
                row: 1,
                col: 1,
                ..
            }
        ),
        "{e}"
    );

    let p = write_variant(d, "boundary.npz", |a| {
        set(
            a,
            "episode_starts",
            NpyArray::from_bool(vec![3], vec![true, false, false]),
        )
    });
    let e = Dataset::read(&p).unwrap_err();
    assert!(matches!(e, DataError::Boundary { row: 2, .. }), "{e}");

    let p = write_variant(d, "first.npz", |a| {
        set(
            a,
            "episode_starts",
            NpyArray::from_bool(vec![3], vec![false, false, true]),
        )
    });
    assert!(matches!(
        Dataset::read(&p).unwrap_err(),
        DataError::Boundary { row: 0, .. }
    ));

    let p = write_variant(d, "returns.npz", |a| {
        set(a, "episode_returns", NpyArray::from_f64(vec![1], vec![5.0]))
    });
    let e = Dataset::read(&p).unwrap_err();
    assert!(matches!(e, DataError::Returns { .. }), "{e}");

    let p = write_variant(d, "dtype.npz", |a| {
        set(a, "actions", NpyArray::from_bool(vec![3, 1], vec![true; 3]))
    });
    let e = Dataset::read(&p).unwrap_err().to_string();
    assert!(
        e.contains("'actions'") && e.contains("float32 or float64"),
        "{e}"
    );

    let p = write_variant(d, "unknown.npz", |a| a.retain(|(k, _)| *k == "states"));
    assert!(matches!(
        Dataset::read(&p).unwrap_err(),
        DataError::UnknownLayout { .. }
    ));

    let whole = std::fs::read(&ok).unwrap();
    let p = d.join("cut.npz");
    std::fs::write(&p, &whole[..whole.len() - 30]).unwrap();
    let e = Dataset::read(&p).unwrap_err().to_string();
    assert!(e.contains("cut.npz") && e.contains("zip"), "{e}");
    let p = d.join("text.npz");
    std::fs::write(&p, b"states,actions\n1,2\n").unwrap();
    assert!(Dataset::read(&p)
        .unwrap_err()
        .to_string()
        .contains("not a valid .npz"));
}

#[test]
fn writes_refuse_invalid_data_and_leave_nothing_behind() {
    let dir = tempfile::tempdir().unwrap();
    let mut d = Dataset::read(&write_variant(dir.path(), "ok.npz", |_| {})).unwrap();
    d.states[0] = f64::INFINITY;
    let out = dir.path().join("out.npz");
    assert!(matches!(
        d.write(&out, Layout::Experts).unwrap_err(),
        DataError::NonFinite { .. }
    ));
    assert!(!out.exists());
    let mut e = Dataset::empty(1, 1);
    e.episode_returns = None;
    assert!(e.write(&out, Layout::Paper).is_err());
    assert!(read_npz(&out).is_err());
}
