//! Hostile files: pickles naming dangerous globals, zip entries escaping the archive, and
//! tensors or arrays declaring more data than they hold. All refused, nothing executed.

use std::io::Write;

use cilo::policy::{load_state_dict, load_vecnormalize, PolicyError, ZooOptions, ZooPolicy};

fn global(module: &str, name: &str) -> Vec<u8> {
    format!("c{module}\n{name}\n").into_bytes()
}

fn unicode(s: &str) -> Vec<u8> {
    let mut v = vec![b'X'];
    v.extend_from_slice(&(s.len() as u32).to_le_bytes());
    v.extend_from_slice(s.as_bytes());
    v
}

fn int(i: i32) -> Vec<u8> {
    let mut v = vec![b'J'];
    v.extend_from_slice(&i.to_le_bytes());
    v
}

/// `os.system("echo pwned")` as a pickle.
fn os_system_pickle() -> Vec<u8> {
    let mut p = vec![0x80, 2];
    p.extend(global("os", "system"));
    p.extend(unicode("echo pwned > /tmp/cilo-pwned"));
    p.extend([0x85, b'R', b'.']);
    p
}

/// A state dict {"w": tensor(storage '0' of `numel` floats, size (size,), stride (1,))}.
fn state_dict_pickle(numel: i32, size: i32) -> Vec<u8> {
    let mut p = vec![0x80, 2];
    p.extend(global("collections", "OrderedDict"));
    p.extend([b')', b'R', b'(']);
    p.extend(unicode("w"));
    p.extend(global("torch._utils", "_rebuild_tensor_v2"));
    p.push(b'(');
    p.push(b'(');
    p.extend(unicode("storage"));
    p.extend(global("torch", "FloatStorage"));
    p.extend(unicode("0"));
    p.extend(unicode("cpu"));
    p.extend(int(numel));
    p.extend([b't', b'Q']);
    p.extend(int(0));
    p.extend(int(size));
    p.push(0x85);
    p.extend(int(1));
    p.push(0x85);
    p.push(0x89);
    p.extend(global("collections", "OrderedDict"));
    p.extend([b')', b'R', b't', b'R', b'u', b'.']);
    p
}

fn zip_bytes(entries: &[(&str, &[u8])]) -> Vec<u8> {
    let mut buf = std::io::Cursor::new(Vec::new());
    {
        let mut z = zip::ZipWriter::new(&mut buf);
        for (name, data) in entries {
            z.start_file(*name, zip::write::SimpleFileOptions::default())
                .unwrap();
            z.write_all(data).unwrap();
        }
        z.finish().unwrap();
    }
    buf.into_inner()
}

#[test]
fn a_valid_hand_made_state_dict_loads() {
    let data: Vec<u8> = [1.5f32, -2.0]
        .iter()
        .flat_map(|x| x.to_le_bytes())
        .collect();
    let pth = zip_bytes(&[
        ("archive/data.pkl", &state_dict_pickle(2, 2)),
        ("archive/data/0", &data),
    ]);
    let sd = load_state_dict(&pth, "ok.pth").unwrap();
    assert_eq!(sd["w"].shape, vec![2]);
    assert_eq!(sd["w"].data, vec![1.5, -2.0]);
}

#[test]
fn os_system_in_vecnormalize_is_refused() {
    let e = load_vecnormalize(&os_system_pickle(), "evil.pkl").unwrap_err();
    assert!(matches!(e, PolicyError::ForbiddenGlobal { .. }), "{e}");
    let msg = e.to_string();
    assert!(
        msg.contains("evil.pkl") && msg.contains("os.system"),
        "{msg}"
    );
    assert!(!std::path::Path::new("/tmp/cilo-pwned").exists());
}

#[test]
fn eval_and_subprocess_via_stack_global_are_refused() {
    for (module, name) in [
        ("builtins", "eval"),
        ("subprocess", "Popen"),
        ("posix", "system"),
    ] {
        let mut p = vec![0x80, 4];
        p.push(0x8c);
        p.push(module.len() as u8);
        p.extend_from_slice(module.as_bytes());
        p.push(0x8c);
        p.push(name.len() as u8);
        p.extend_from_slice(name.as_bytes());
        p.push(0x93);
        p.extend(unicode("print(1)"));
        p.extend([0x85, b'R', b'.']);
        let e = load_vecnormalize(&p, "evil.pkl").unwrap_err();
        assert!(
            e.to_string().contains(&format!("{module}.{name}")),
            "{module}.{name}: {e}"
        );
    }
}

#[test]
fn os_system_in_policy_pth_is_refused() {
    let pth = zip_bytes(&[("archive/data.pkl", &os_system_pickle())]);
    let e = load_state_dict(&pth, "policy.pth").unwrap_err();
    assert!(matches!(e, PolicyError::ForbiddenGlobal { .. }), "{e}");
}

#[test]
fn unsupported_opcodes_are_refused() {
    // INST (text-mode class instantiation) is outside the restricted set.
    let p = b"(ios\nsystem\nS'ls'\n.".to_vec();
    let e = load_vecnormalize(&p, "old.pkl").unwrap_err().to_string();
    assert!(e.contains("INST") || e.contains("not supported"), "{e}");
}

#[test]
fn zip_entries_escaping_the_archive_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let agent = dir.path().join("agent.zip");
    std::fs::write(&agent, zip_bytes(&[("data", b"{}"), ("../../x", b"boom")])).unwrap();
    let e = ZooPolicy::load(&agent, &ZooOptions::default()).unwrap_err();
    assert!(matches!(e, PolicyError::UnsafeEntry { .. }), "{e}");
    assert!(e.to_string().contains("../../x"));
    let pth = zip_bytes(&[("archive/data.pkl", b"."), ("/etc/passwd", b"x")]);
    assert!(matches!(
        load_state_dict(&pth, "p.pth").unwrap_err(),
        PolicyError::UnsafeEntry { .. }
    ));
}

#[test]
fn huge_declared_tensors_are_refused_before_allocating() {
    let data = [0u8; 8];
    // A tensor of 2e9 elements over a 2-element storage.
    let pth = zip_bytes(&[
        ("archive/data.pkl", &state_dict_pickle(2, 2_000_000_000)),
        ("archive/data/0", &data),
    ]);
    let e = load_state_dict(&pth, "huge.pth").unwrap_err();
    assert!(matches!(e, PolicyError::TooLarge { .. }), "{e}");
    // A storage declaring 2e9 floats backed by 8 bytes.
    let pth = zip_bytes(&[
        ("archive/data.pkl", &state_dict_pickle(2_000_000_000, 2)),
        ("archive/data/0", &data),
    ]);
    let e = load_state_dict(&pth, "huge.pth").unwrap_err();
    assert!(
        matches!(
            e,
            PolicyError::TooLarge {
                needed: 8_000_000_000,
                available: 8,
                ..
            }
        ),
        "{e}"
    );
}

#[test]
fn truncated_and_garbage_inputs_give_errors() {
    let p = state_dict_pickle(2, 2);
    for cut in [1, 5, p.len() / 2, p.len() - 1] {
        assert!(load_state_dict(&zip_bytes(&[("a/data.pkl", &p[..cut])]), "t.pth").is_err());
    }
    assert!(matches!(
        load_state_dict(b"not a zip", "g.pth").unwrap_err(),
        PolicyError::Zip { .. }
    ));
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("x.zip");
    std::fs::write(&f, b"PK\x03\x04garbage").unwrap();
    assert!(ZooPolicy::load(&f, &ZooOptions::default()).is_err());
    assert!(
        ZooPolicy::load(&dir.path().join("missing.zip"), &ZooOptions::default())
            .unwrap_err()
            .to_string()
            .contains("missing.zip")
    );
}

#[test]
fn deeply_nested_pickles_are_refused_without_overflowing_the_stack() {
    let mut p = vec![0x80, 2, b')'];
    p.extend(std::iter::repeat_n(0x85u8, 1_000_000));
    p.push(b'.');
    let e = load_vecnormalize(&p, "deep.pkl").unwrap_err().to_string();
    assert!(e.contains("nesting"), "{e}");
    // Just under the limit still parses (and drops) fine on a test thread's small stack.
    let mut p = vec![0x80, 2, b')'];
    p.extend(std::iter::repeat_n(0x85u8, 19_999));
    p.push(b'.');
    let e = load_vecnormalize(&p, "deep.pkl").unwrap_err().to_string();
    assert!(e.contains("expected a VecNormalize"), "{e}");
}
