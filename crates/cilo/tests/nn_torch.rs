//! Forward outputs and Adam steps against PyTorch (fixtures from
//! `scripts/fixtures/make_nn_fixtures.py`, committed under `tests/fixtures/nn`).

use cilo::nn::{AdamConfig, Arch, Loss, Model, NetConfig, Network, Targets, TrainConfig};
use safetensors::{Dtype, SafeTensors};
use std::path::PathBuf;

fn fixture(name: &str) -> Vec<u8> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join(format!("tests/fixtures/nn/{name}.safetensors"));
    let p = if p.exists() {
        p
    } else {
        PathBuf::from("/work/main/crates/cilo")
            .join(format!("tests/fixtures/nn/{name}.safetensors"))
    };
    std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn f32s(st: &SafeTensors, name: &str) -> Vec<f32> {
    let t = st
        .tensor(name)
        .unwrap_or_else(|_| panic!("no tensor {name}"));
    assert_eq!(t.dtype(), Dtype::F32, "{name}");
    t.data()
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

fn labels(st: &SafeTensors, name: &str) -> Vec<usize> {
    let t = st.tensor(name).unwrap();
    assert_eq!(t.dtype(), Dtype::I64);
    t.data()
        .chunks_exact(8)
        .map(|c| i64::from_le_bytes(c.try_into().unwrap()) as usize)
        .collect()
}

fn close(what: &str, a: &[f32], b: &[f32], tol: f32) {
    assert_eq!(a.len(), b.len(), "{what}: lengths");
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        assert!((x - y).abs() <= tol, "{what}[{i}]: rust {x}, torch {y}");
    }
}

fn run_case(name: &str) {
    let bytes = fixture(name);
    let (_, meta) = SafeTensors::read_metadata(&bytes).unwrap();
    let case: serde_json::Value =
        serde_json::from_str(meta.metadata().as_ref().unwrap().get("case").unwrap()).unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let arch = match case["arch"].as_str().unwrap() {
        "AttentionMlp" => Arch::AttentionMlp,
        "Discriminator" => Arch::Discriminator,
        _ => Arch::NarrowDiscriminator,
    };
    let (inp, out, hidden) = (
        case["input"].as_u64().unwrap() as usize,
        case["output"].as_u64().unwrap() as usize,
        case["hidden"].as_u64().unwrap() as usize,
    );
    let cfg = match arch {
        Arch::AttentionMlp => NetConfig::policy(inp, out),
        Arch::Discriminator => NetConfig {
            dropout: 0.0,
            ..NetConfig::discriminator(inp)
        },
        Arch::NarrowDiscriminator => NetConfig {
            dropout: 0.0,
            ..NetConfig::discriminator_narrow(inp)
        },
    }
    .with_hidden(hidden);
    let mut net: Network<f32> = Network::new(cfg).unwrap();
    for p in net.params_mut() {
        let v = f32s(&st, &p.name);
        assert_eq!(
            st.tensor(&p.name).unwrap().shape(),
            &p.shape[..],
            "{}",
            p.name
        );
        p.value = v;
    }
    let loss = match case["loss"].as_str().unwrap() {
        "L1" => Loss::L1,
        "Mse" => Loss::Mse,
        _ => Loss::CrossEntropy,
    };
    let mut adam = AdamConfig::new(case["lr"].as_f64().unwrap());
    adam.grad_clamp = case["grad_clamp"].as_f64();
    let train = TrainConfig {
        loss,
        loss_scale: case["loss_scale"].as_f64().unwrap(),
        adam,
        micro_batch: None,
    };
    let mut model = Model::from_network(net, train).unwrap();
    let x = f32s(&st, "x");
    close(
        &format!("{name} out"),
        model.predict(&x).unwrap(),
        &f32s(&st, "out"),
        1e-5,
    );
    let yv;
    let yc;
    let targets = if loss == Loss::CrossEntropy {
        yc = labels(&st, "y");
        Targets::Classes(&yc)
    } else {
        yv = f32s(&st, "y");
        Targets::Values(&yv)
    };
    for step in 1..=3 {
        let l = model.train_step(&x, targets).unwrap();
        if step == 1 {
            let tl = f32s(&st, "loss1")[0];
            assert!(
                (l as f32 - tl).abs() <= 1e-5 * tl.abs().max(1.0),
                "{name} loss {l} vs {tl}"
            );
        }
        if step == 1 || step == 3 {
            for p in model.network().params() {
                close(
                    &format!("{name} step{step}.{}", p.name),
                    &p.value,
                    &f32s(&st, &format!("step{step}.{}", p.name)),
                    1e-5,
                );
            }
        }
    }
}

#[test]
fn inverse_dynamics_l1_authors_settings() {
    run_case("m_l1_authors");
}

#[test]
fn policy_mse() {
    run_case("pi_mse");
}

#[test]
fn discriminator_tanh_cross_entropy() {
    run_case("d_tanh_ce");
}

#[test]
fn discriminator_narrow_leaky_cross_entropy() {
    run_case("d_narrow_ce");
}
