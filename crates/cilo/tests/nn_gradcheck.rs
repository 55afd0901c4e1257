//! Finite-difference gradient checks (f64) of every layer kind and loss, plus f32-vs-f64 checks
//! of the vectorised kernels.

use cilo::nn::{Grad, Loss, NetConfig, Network, Targets};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn loss_of(net: &mut Network<f64>, x: &[f64], loss: Loss, t: Targets<'_, f64>, train: bool) -> f64 {
    net.reseed_dropout(99);
    let w = net.output_width();
    let out = net.forward(x, train).unwrap().to_vec();
    let mut g = Vec::new();
    loss.evaluate(&out, w, t, 1.0, &mut g).unwrap()
}

/// Checks every parameter element (or a sample for big tensors) against central differences.
fn check(mut net: Network<f64>, rows: usize, loss: Loss, train: bool, seed: u64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    // Non-zero gammas so the attention path is exercised.
    for p in net.params_mut() {
        if p.name.ends_with("gamma") {
            p.value[0] = 0.7;
        }
    }
    let wi = net.input_width();
    let wo = net.output_width();
    let x: Vec<f64> = (0..rows * wi)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let tv: Vec<f64> = (0..rows * wo)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let tc: Vec<usize> = (0..rows).map(|_| rng.random_range(0..wo)).collect();
    let targets = |loss: Loss| match loss {
        Loss::CrossEntropy => Targets::Classes(&tc),
        _ => Targets::Values(&tv),
    };
    // Analytic.
    net.reseed_dropout(99);
    let out = net.forward(&x, train).unwrap().to_vec();
    let mut dl = Vec::new();
    loss.evaluate(&out, wo, targets(loss), 1.0, &mut dl)
        .unwrap();
    net.backward(&dl).unwrap();
    let grads: Vec<Vec<f64>> = net.params().iter().map(|p| p.grad_dense()).collect();
    let h = 1e-6;
    let mut checked = 0;
    for (pi, grad) in grads.iter().enumerate() {
        let n = net.params()[pi].len();
        let trainable = net.params()[pi].trainable;
        let idx: Vec<usize> = if n <= 64 {
            (0..n).collect()
        } else {
            (0..48).map(|_| rng.random_range(0..n)).collect()
        };
        for i in idx {
            let orig = net.params()[pi].value[i];
            net.params_mut()[pi].value[i] = orig + h;
            let lp = loss_of(&mut net, &x, loss, targets(loss), train);
            net.params_mut()[pi].value[i] = orig - h;
            let lm = loss_of(&mut net, &x, loss, targets(loss), train);
            net.params_mut()[pi].value[i] = orig;
            let fd = (lp - lm) / (2.0 * h);
            let an = if trainable { grad[i] } else { 0.0 };
            let name = &net.params()[pi].name;
            assert!(
                (fd - an).abs() <= 1e-6 + 1e-5 * fd.abs().max(an.abs()),
                "{name}[{i}]: finite difference {fd}, analytic {an} ({loss:?})"
            );
            checked += 1;
        }
    }
    assert!(checked > 50);
}

#[test]
fn attention_mlp_all_losses() {
    for (k, loss) in [Loss::L1, Loss::Mse, Loss::CrossEntropy]
        .into_iter()
        .enumerate()
    {
        let out = if loss == Loss::CrossEntropy { 3 } else { 2 };
        let cfg = NetConfig::policy(5, out)
            .with_hidden(16)
            .with_seed(k as u64);
        check(Network::new(cfg).unwrap(), 6, loss, true, 10 + k as u64);
    }
}

#[test]
fn inverse_dynamics_shape() {
    let cfg = NetConfig::inverse_dynamics(3, 2)
        .with_hidden(16)
        .with_seed(4);
    let net: Network<f64> = Network::new(cfg).unwrap();
    assert_eq!(net.input_width(), 6);
    check(net, 5, Loss::Mse, false, 5);
}

#[test]
fn discriminator_with_dropout_train_and_eval() {
    for train in [true, false] {
        let cfg = NetConfig::discriminator(7).with_hidden(16).with_seed(2);
        check(Network::new(cfg).unwrap(), 8, Loss::CrossEntropy, train, 3);
    }
}

#[test]
fn narrow_discriminator_leaky_relu() {
    let cfg = NetConfig::discriminator_narrow(9).with_seed(6);
    check(Network::new(cfg).unwrap(), 5, Loss::CrossEntropy, true, 7);
}

#[test]
fn factored_first_layer_gradient() {
    // Wide input at a small batch: the first layer's gradient is kept as rank-2 factors.
    let cfg = NetConfig::discriminator(9000).with_hidden(32).with_seed(8);
    let net: Network<f64> = Network::new(cfg).unwrap();
    let mut probe = net.clone();
    let x = vec![0.01; 2 * 9000];
    probe.forward(&x, false).unwrap();
    probe.backward(&[1.0, -1.0, 0.5, 0.25]).unwrap();
    assert!(matches!(probe.params()[0].grad, Grad::Factored { .. }));
    check(net, 2, Loss::CrossEntropy, true, 9);
}

#[test]
fn fast_tanh_is_accurate() {
    let mut worst = 0.0f64;
    let mut xs: Vec<f32> = (-200_000..=200_000).map(|i| i as f32 * 1e-4).collect();
    xs.extend([
        1e-30,
        -1e-30,
        0.0,
        -0.0,
        30.0,
        -30.0,
        1e4,
        f32::MAX,
        f32::MIN,
    ]);
    let mut ys = xs.clone();
    <f32 as cilo::nn::Float>::tanh_in_place(&mut ys);
    for (x, y) in xs.iter().zip(&ys) {
        let e = ((*x as f64).tanh() - *y as f64).abs();
        worst = worst.max(e);
    }
    assert!(worst < 2e-7, "worst tanh error {worst}");
    assert_eq!(ys[xs.len() - 9].to_bits(), 1e-30f32.to_bits());
    let mut nan = [f32::NAN, 1.0];
    <f32 as cilo::nn::Float>::tanh_in_place(&mut nan);
    assert!(nan[0].is_nan());
}

#[test]
fn f32_forward_backward_match_f64() {
    let cfg = NetConfig::inverse_dynamics(4, 3)
        .with_hidden(64)
        .with_seed(11);
    let mut n64: Network<f64> = Network::new(cfg.clone()).unwrap();
    let mut n32: Network<f32> = Network::new(cfg).unwrap();
    for (a, b) in n64.params_mut().iter_mut().zip(n32.params_mut()) {
        if a.name.ends_with("gamma") {
            a.value[0] = 0.3;
        }
        b.value = a.value.iter().map(|v| *v as f32).collect();
        a.value = b.value.iter().map(|v| *v as f64).collect();
    }
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let x: Vec<f64> = (0..32 * 8).map(|_| rng.random_range(-1.0..1.0)).collect();
    let x32: Vec<f32> = x.iter().map(|v| *v as f32).collect();
    let o64 = n64.forward(&x, false).unwrap().to_vec();
    let o32 = n32.forward(&x32, false).unwrap().to_vec();
    for (a, b) in o64.iter().zip(&o32) {
        assert!((a - *b as f64).abs() < 1e-5, "{a} vs {b}");
    }
    let d: Vec<f64> = (0..o64.len())
        .map(|i| ((i % 7) as f64 - 3.0) / 10.0)
        .collect();
    let d32: Vec<f32> = d.iter().map(|v| *v as f32).collect();
    n64.backward(&d).unwrap();
    n32.backward(&d32).unwrap();
    for (a, b) in n64.params().iter().zip(n32.params()) {
        for (ga, gb) in a.grad_dense().iter().zip(b.grad_dense()) {
            assert!((ga - gb as f64).abs() < 1e-5, "{}: {ga} vs {gb}", a.name);
        }
    }
}

#[test]
fn bad_inputs_are_errors_not_panics() {
    let mut net: Network<f32> = Network::new(NetConfig::policy(3, 2).with_hidden(8)).unwrap();
    assert!(net.forward(&[1.0; 4], false).is_err());
    assert!(net.forward(&[], false).is_err());
    net.forward(&[1.0; 6], false).unwrap();
    assert!(net.backward(&[1.0; 3]).is_err());
    let mut g = Vec::new();
    assert!(Loss::CrossEntropy
        .evaluate(&[0.0f32; 4], 2, Targets::Classes(&[0, 5]), 1.0, &mut g)
        .is_err());
    assert!(Loss::L1
        .evaluate(&[0.0f32; 4], 2, Targets::Classes(&[0, 1]), 1.0, &mut g)
        .is_err());
    assert!(Network::<f32>::new(NetConfig::policy(0, 2)).is_err());
}

#[test]
fn f32_matmul_matches_naive_f64() {
    use cilo::nn::matmul::matmul;
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let shapes = [
        (1, 5, 7),
        (4, 512, 600),
        (13, 33, 300),
        (200, 70, 513),
        (97, 31, 257),
        (16, 40, 20),
        (17, 3, 1),
    ];
    for &(m, n, k) in &shapes {
        for ta in [false, true] {
            for tb in [false, true] {
                for acc in [false, true] {
                    let a: Vec<f32> = (0..m * k).map(|_| rng.random_range(-1.0..1.0)).collect();
                    let b: Vec<f32> = (0..k * n).map(|_| rng.random_range(-1.0..1.0)).collect();
                    let c0: Vec<f32> = (0..m * n).map(|_| rng.random_range(-1.0..1.0)).collect();
                    let mut c = c0.clone();
                    matmul(&mut c, &a, &b, m, n, k, ta, tb, 0.5, acc);
                    for i in 0..m {
                        for j in 0..n {
                            let mut s = 0.0f64;
                            for p in 0..k {
                                let av = if ta { a[p * m + i] } else { a[i * k + p] } as f64;
                                let bv = if tb { b[j * k + p] } else { b[p * n + j] } as f64;
                                s += av * bv;
                            }
                            let want = 0.5 * s + if acc { c0[i * n + j] as f64 } else { 0.0 };
                            let got = c[i * n + j] as f64;
                            assert!(
                                (want - got).abs() < 1e-5 * (k as f64).sqrt().max(1.0),
                                "m{m} n{n} k{k} ta{ta} tb{tb} acc{acc} ({i},{j}): {got} vs {want}"
                            );
                        }
                    }
                }
            }
        }
    }
}

#[test]
fn folded_predict_matches_forward() {
    // predict() folds the attention blocks and, above 16 rows, uses pre-packed weights.
    let cfg = NetConfig::policy(9, 3).with_hidden(64).with_seed(12);
    let mut net: Network<f32> = Network::new(cfg).unwrap();
    for p in net.params_mut() {
        if p.name.ends_with("gamma") {
            p.value[0] = -0.6;
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    for rows in [1usize, 5, 17, 40, 130] {
        let x: Vec<f32> = (0..rows * 9).map(|_| rng.random_range(-2.0..2.0)).collect();
        let want = net.forward(&x, false).unwrap().to_vec();
        let got = net.predict(&x).unwrap().to_vec();
        for (a, b) in want.iter().zip(&got) {
            assert!((a - b).abs() < 1e-5, "rows {rows}: {a} vs {b}");
        }
    }
    // Changing a parameter invalidates the folded weights.
    let x = vec![0.5f32; 9];
    let before = net.predict(&x).unwrap().to_vec();
    net.params_mut()[4].value[0] = 0.9;
    let after = net.predict(&x).unwrap().to_vec();
    assert_ne!(before, after);
    let direct = net.forward(&x, false).unwrap().to_vec();
    for (a, b) in direct.iter().zip(&after) {
        assert!((a - b).abs() < 1e-5, "{a} vs {b}");
    }
}
