//! Checkpoints: round trip, safetensors compatibility, PyTorch names, mismatch reports,
//! and the file-backed Adam state (same arithmetic as in memory).

use cilo::nn::{
    checkpoint, AdamConfig, Loss, Model, NetConfig, Network, StateStorage, TrainConfig,
};
use safetensors::SafeTensors;

fn tmpdir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("cilo-nn-test-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn round_trip_and_pytorch_layout() {
    let dir = tmpdir("rt");
    let path = dir.join("pi.safetensors");
    let mut net: Network<f32> =
        Network::new(NetConfig::policy(5, 3).with_hidden(16).with_seed(3)).unwrap();
    net.params_mut()[4].value[0] = 0.25; // attention.gamma
    checkpoint::save(&net, &path).unwrap();
    assert!(path.with_extension("json").exists());
    let bytes = std::fs::read(&path).unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let mut names: Vec<String> = st.names().into_iter().cloned().collect();
    names.sort();
    let expect = [
        "attention.gamma",
        "attention.key_conv.bias",
        "attention.key_conv.weight",
        "attention.query_conv.bias",
        "attention.query_conv.weight",
        "attention.value_conv.bias",
        "attention.value_conv.weight",
        "attention2.gamma",
        "attention2.key_conv.bias",
        "attention2.key_conv.weight",
        "attention2.query_conv.bias",
        "attention2.query_conv.weight",
        "attention2.value_conv.bias",
        "attention2.value_conv.weight",
        "fc.bias",
        "fc.weight",
        "fc2.bias",
        "fc2.weight",
        "fc3.bias",
        "fc3.weight",
        "fc4.bias",
        "fc4.weight",
        "input.bias",
        "input.weight",
        "output.bias",
        "output.weight",
    ];
    assert_eq!(names, expect);
    assert_eq!(
        st.tensor("attention.query_conv.weight").unwrap().shape(),
        &[2, 16, 1]
    );
    assert_eq!(
        st.tensor("attention.value_conv.weight").unwrap().shape(),
        &[16, 16, 1]
    );
    assert_eq!(st.tensor("input.weight").unwrap().shape(), &[16, 5]);
    assert_eq!(st.tensor("attention.gamma").unwrap().shape(), &[1]);
    let mut back: Network<f32> = checkpoint::load(&path).unwrap();
    assert_eq!(back.config(), net.config());
    for (a, b) in back.params().iter().zip(net.params()) {
        assert_eq!(a.value, b.value, "{}", a.name);
    }
    let x = [0.1f32, -0.2, 0.3, 0.4, -0.5];
    let o1 = net.forward(&x, false).unwrap().to_vec();
    assert_eq!(back.forward(&x, false).unwrap(), &o1[..]);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn mismatches_are_reported() {
    let dir = tmpdir("mm");
    let path = dir.join("d.safetensors");
    let d: Network<f32> = Network::new(NetConfig::discriminator(10).with_hidden(16)).unwrap();
    checkpoint::save(&d, &path).unwrap();
    let mut other: Network<f32> =
        Network::new(NetConfig::discriminator(12).with_hidden(16)).unwrap();
    let e = checkpoint::load_into(&mut other, &path)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("input.weight: shape [16, 10] in file, [16, 12] expected"),
        "{e}"
    );
    let mut pi: Network<f32> = Network::new(NetConfig::policy(10, 2).with_hidden(16)).unwrap();
    let e = checkpoint::load_into(&mut pi, &path)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("missing attention.gamma") && e.contains("missing fc3.weight"),
        "{e}"
    );
    std::fs::write(dir.join("junk.safetensors"), b"not a checkpoint").unwrap();
    assert!(checkpoint::load::<f32>(&dir.join("junk.safetensors")).is_err());
    assert!(checkpoint::load::<f32>(&dir.join("absent.safetensors")).is_err());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn file_backed_adam_state_is_identical() {
    // Wide first layer at batch 3: factored gradient; moments in memory vs in a file.
    let cfg = NetConfig::discriminator(9000).with_hidden(32).with_seed(5);
    let dir = tmpdir("adam");
    let mk = |state: StateStorage| {
        let mut adam = AdamConfig::new(1e-3).with_grad_clamp(0.5);
        adam.state = state;
        Model::<f32>::new(
            cfg.clone(),
            TrainConfig {
                loss: Loss::CrossEntropy,
                loss_scale: 1.0,
                adam,
                micro_batch: None,
            },
        )
        .unwrap()
    };
    let mut a = mk(StateStorage::Memory);
    let mut b = mk(StateStorage::File {
        dir: dir.clone(),
        min_len: 1000,
    });
    let x: Vec<f32> = (0..3 * 9000)
        .map(|i| ((i * 37 % 101) as f32 - 50.0) / 50.0)
        .collect();
    for _ in 0..3 {
        let la = a.train_step(&x, &[0usize, 1, 1][..]).unwrap();
        let lb = b.train_step(&x, &[0usize, 1, 1][..]).unwrap();
        assert_eq!(la, lb);
    }
    for (p, q) in a.network().params().iter().zip(b.network().params()) {
        assert!(p.value == q.value, "{} differs", p.name);
    }
    assert!(b.optimizer().resident_state_bytes() < a.optimizer().resident_state_bytes() / 100);
    // Optimiser checkpoints: save from the file-backed one, restore into a fresh in-memory one,
    // and both continue identically.
    let opt_path = dir.join("d.adam.safetensors");
    checkpoint::save_optimizer(b.optimizer(), &opt_path).unwrap();
    let mut c = mk(StateStorage::Memory);
    checkpoint::load_into(c.network_mut(), &{
        let p = dir.join("d.safetensors");
        checkpoint::save(b.network(), &p).unwrap();
        p
    })
    .unwrap();
    checkpoint::load_optimizer(c.optimizer_mut(), &opt_path).unwrap();
    assert_eq!(c.optimizer().steps(), 3);
    // The dropout stream is not part of the checkpoint: align it.
    a.network_mut().reseed_dropout(42);
    c.network_mut().reseed_dropout(42);
    a.train_step(&x, &[1usize, 0, 1][..]).unwrap();
    c.train_step(&x, &[1usize, 0, 1][..]).unwrap();
    for (p, q) in a.network().params().iter().zip(c.network().params()) {
        assert!(p.value == q.value, "{} differs after resume", p.name);
    }
    assert!(checkpoint::load_optimizer(c.optimizer_mut(), &dir.join("d.safetensors")).is_err());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn dropout_masks_are_seeded_and_scaled() {
    let cfg = NetConfig::discriminator(6).with_hidden(64).with_seed(1);
    let mut a: Network<f64> = Network::new(cfg.clone()).unwrap();
    let mut b: Network<f64> = Network::new(cfg).unwrap();
    let x = vec![0.3; 6 * 20];
    let oa = a.forward(&x, true).unwrap().to_vec();
    let ob = b.forward(&x, true).unwrap().to_vec();
    assert_eq!(oa, ob, "same seed, same masks");
    let oa2 = a.forward(&x, true).unwrap().to_vec();
    assert_ne!(oa, oa2, "a fresh mask each step");
    let e1 = a.forward(&x, false).unwrap().to_vec();
    let e2 = a.forward(&x, false).unwrap().to_vec();
    assert_eq!(e1, e2, "eval mode has no dropout");
}

#[test]
fn train_epoch_learns_and_is_reproducible() {
    use rand::SeedableRng;
    let run = || {
        let mut m: Model<f32> = Model::new(
            NetConfig::policy(2, 1).with_hidden(16).with_seed(7),
            TrainConfig::new(Loss::Mse, 1e-2),
        )
        .unwrap();
        let x: Vec<f32> = (0..200).map(|i| (i as f32 / 100.0) - 1.0).collect();
        let y: Vec<f32> = x.chunks(2).map(|r| r[0] * 0.5 - r[1]).collect();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let first = m.train_epoch(&x, &y, 16, &mut rng).unwrap();
        let mut last = first;
        for _ in 0..30 {
            last = m.train_epoch(&x, &y, 16, &mut rng).unwrap();
        }
        (first, last, m.predict_one(&[0.2, 0.1]).unwrap()[0])
    };
    let (first, last, p) = run();
    assert!(last < first * 0.2, "{first} -> {last}");
    assert_eq!(run().2, p);
}

/// A parameter's values, wherever they are kept.
fn values(p: &cilo::nn::Param<f32>) -> Vec<f32> {
    let mut v = vec![0.0; p.len()];
    p.read_values(0, &mut v).unwrap();
    v
}

#[test]
fn a_first_layer_kept_in_a_file_updates_saves_and_loads_exactly() {
    // 40 rows of 9000 inputs: the blocked forward pass reads blocks of 16, 16 and 8 rows.
    let cfg = NetConfig::discriminator(9000).with_hidden(40).with_seed(7);
    let dir = tmpdir("weight-file");
    let file_state = || StateStorage::File {
        dir: dir.clone(),
        min_len: 1000,
    };
    let mut a: Network<f32> = Network::new(cfg.clone()).unwrap();
    let mut b: Network<f32> = Network::new(cfg.clone()).unwrap();
    assert!(
        !b.move_input_weight_to_file(&dir, 1_000_000).unwrap(),
        "under the threshold"
    );
    assert!(b.move_input_weight_to_file(&dir, 1000).unwrap());
    let w = &b.params()[0];
    assert!(w.is_in_file() && w.value.is_empty() && w.len() == 40 * 9000);
    assert!(
        !b.params()[1].is_in_file(),
        "only the first layer's weight moves"
    );
    assert!(values(&a.params()[0]) == values(&b.params()[0]));
    // Drawn straight into the file: the same values, never whole in memory.
    let f: Network<f32> = Network::with_input_weight_in_file(cfg.clone(), &dir, 1000).unwrap();
    assert!(f.params()[0].is_in_file() && !f.params()[1].is_in_file());
    for (p, q) in a.params().iter().zip(f.params()) {
        assert!(values(p) == values(q), "{} drawn differently", p.name);
    }
    let g: Network<f32> = Network::with_input_weight_in_file(cfg.clone(), &dir, 1 << 20).unwrap();
    assert!(!g.params()[0].is_in_file(), "under the threshold");

    // Adam on the same gradients: bit for bit, factored (batch 3) and dense (batch 8).
    let mut oa =
        cilo::nn::Adam::<f32>::new(AdamConfig::new(1e-3).with_state(file_state())).unwrap();
    let mut ob =
        cilo::nn::Adam::<f32>::new(AdamConfig::new(1e-3).with_state(file_state())).unwrap();
    for (step, batch) in [3usize, 3, 8, 3].into_iter().enumerate() {
        let x: Vec<f32> = (0..batch * 9000)
            .map(|i| (((i + step * 11) * 37 % 101) as f32 - 50.0) / 50.0)
            .collect();
        let out = a.forward(&x, false).unwrap().to_vec();
        a.backward(&out).unwrap();
        for (p, q) in a.params().iter().zip(b.params_mut()) {
            q.grad = p.grad.clone();
        }
        assert_eq!(
            matches!(a.params()[0].grad, cilo::nn::Grad::Factored { .. }),
            batch == 3
        );
        oa.step(a.params_mut()).unwrap();
        ob.step(b.params_mut()).unwrap();
        for (p, q) in a.params().iter().zip(b.params()) {
            assert!(
                values(p) == values(q),
                "{} differs after step {step}",
                p.name
            );
        }
    }
    // The file's weight needs the file's moments.
    let mut om = cilo::nn::Adam::<f32>::new(AdamConfig::new(1e-3)).unwrap();
    let err = om.step(b.params_mut()).unwrap_err().to_string();
    assert!(
        err.contains("input.weight") && err.contains("StateStorage::File"),
        "{err}"
    );

    // Forward passes (training and inference, 3 and 20 rows) equal up to f32 rounding.
    for rows in [3usize, 20] {
        let x: Vec<f32> = (0..rows * 9000)
            .map(|i| ((i * 29 % 89) as f32 - 44.0) / 44.0)
            .collect();
        let pa = a.predict(&x).unwrap().to_vec();
        let pb = b.predict(&x).unwrap().to_vec();
        for (u, v) in pa.iter().zip(&pb) {
            assert!((u - v).abs() <= 1e-5 * (1.0 + u.abs()), "{u} against {v}");
        }
    }

    // Checkpoints stream the file: saved, loaded into memory and into another file, the same.
    let path = dir.join("wf.safetensors");
    checkpoint::save(&b, &path).unwrap();
    let back: Network<f32> = checkpoint::load(&path).unwrap();
    let mut c: Network<f32> = Network::new(cfg.clone().with_seed(8)).unwrap();
    c.move_input_weight_to_file(&dir, 1000).unwrap();
    checkpoint::load_into(&mut c, &path).unwrap();
    assert!(c.params()[0].is_in_file());
    for ((p, q), r) in b.params().iter().zip(back.params()).zip(c.params()) {
        assert!(
            values(p) == values(q) && values(p) == values(r),
            "{}",
            p.name
        );
    }

    // A copy holds the weight in memory; averaging refuses values it cannot reach.
    let copy = b.clone();
    assert!(!copy.params()[0].is_in_file());
    assert!(copy.params()[0].value == values(&b.params()[0]));
    let mut other = copy.clone();
    let err = other.blend_towards(&b, 0.5).unwrap_err().to_string();
    assert!(err.contains("kept in a file"), "{err}");
    // The file's weight gets its moments in a file even under a larger size threshold.
    let mut late =
        cilo::nn::Adam::<f32>::new(AdamConfig::new(1e-3).with_state(StateStorage::File {
            dir: dir.clone(),
            min_len: usize::MAX,
        }))
        .unwrap();
    late.step(b.params_mut()).unwrap();
    assert!(
        late.resident_state_bytes() < 40 * 9000 * 4,
        "the weight's moments in memory"
    );
    std::fs::remove_dir_all(&dir).ok();
}
