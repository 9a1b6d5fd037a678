//! Finite-difference checks of every analytic backward pass in `mtnav::nn`.
//!
//! Loss `L = Σ y ⊙ R` for a fixed random `R`, evaluated in f64 from f32 outputs. Central
//! differences with `EPS = 1e-3` (f32 parameters). Tolerance: for every element,
//! `|analytic − numeric| ≤ 1e-2 · max(|analytic|, |numeric|) + 2e-3` (relative error < 1e-2
//! with an absolute floor for near-zero gradients, which f32 round-off dominates).

use faer::{Mat, MatRef};
use mtnav::nn::{Activation, Dense, Lstm, Mlp, Module, zero_grad};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

const EPS: f32 = 1e-3;
const REL: f64 = 1e-2;
const ABS: f64 = 2e-3;

fn rand_mat(rng: &mut StdRng, r: usize, c: usize) -> Mat<f32> {
    Mat::from_fn(r, c, |_, _| rng.random_range(-1.0f32..1.0))
}

fn dot(y: MatRef<'_, f32>, w: &Mat<f32>) -> f64 {
    let mut s = 0.0f64;
    for j in 0..y.ncols() {
        for i in 0..y.nrows() {
            s += y[(i, j)] as f64 * w[(i, j)] as f64;
        }
    }
    s
}

fn check(what: &str, analytic: f64, numeric: f64) {
    let err = (analytic - numeric).abs();
    let tol = REL * analytic.abs().max(numeric.abs()) + ABS;
    assert!(
        err <= tol,
        "{what}: analytic {analytic:.6} vs numeric {numeric:.6} (err {err:.2e} > tol {tol:.2e})"
    );
}

/// Checks all parameter gradients of `m` and the input gradient, given closures that run the
/// forward pass (returning the loss) and the backward pass (returning ∂L/∂x).
fn check_module<M: Module>(
    name: &str,
    m: &mut M,
    x: &mut Mat<f32>,
    loss: &mut dyn FnMut(&mut M, &Mat<f32>) -> f64,
    backward: &mut dyn FnMut(&mut M, &Mat<f32>) -> Mat<f32>,
) {
    zero_grad(m);
    let dx = backward(m, x);
    let names = m.param_names();
    let grads: Vec<Mat<f32>> = m.params().iter().map(|p| p.grad.clone()).collect();
    for (pi, pname) in names.iter().enumerate() {
        let (r, c) = grads[pi].shape();
        for i in 0..r {
            for j in 0..c {
                let orig = m.params()[pi].value[(i, j)];
                m.params_mut()[pi].value[(i, j)] = orig + EPS;
                let lp = loss(m, x);
                m.params_mut()[pi].value[(i, j)] = orig - EPS;
                let lm = loss(m, x);
                m.params_mut()[pi].value[(i, j)] = orig;
                let num = (lp - lm) / (2.0 * EPS as f64);
                check(
                    &format!("{name} {pname}[{i},{j}]"),
                    grads[pi][(i, j)] as f64,
                    num,
                );
            }
        }
    }
    for i in 0..x.nrows() {
        for j in 0..x.ncols() {
            let orig = x[(i, j)];
            x[(i, j)] = orig + EPS;
            let lp = loss(m, x);
            x[(i, j)] = orig - EPS;
            let lm = loss(m, x);
            x[(i, j)] = orig;
            let num = (lp - lm) / (2.0 * EPS as f64);
            check(&format!("{name} input[{i},{j}]"), dx[(i, j)] as f64, num);
        }
    }
}

#[test]
fn dense_gradients() {
    let mut rng = StdRng::seed_from_u64(1);
    let mut layer = Dense::new(5, 4, &mut rng);
    let mut x = rand_mat(&mut rng, 6, 5);
    let r = rand_mat(&mut rng, 6, 4);
    let mut y = Mat::zeros(0, 0);
    let mut loss = |l: &mut Dense, x: &Mat<f32>| {
        let mut y = Mat::zeros(0, 0);
        l.forward(x.as_ref(), &mut y);
        dot(y.as_ref(), &r)
    };
    let r2 = r.clone();
    let mut backward = |l: &mut Dense, x: &Mat<f32>| {
        l.forward(x.as_ref(), &mut y);
        let mut dx = Mat::zeros(0, 0);
        l.backward(x.as_ref(), r2.as_ref(), Some(&mut dx), true);
        dx
    };
    check_module("dense", &mut layer, &mut x, &mut loss, &mut backward);
}

fn check_mlp(act: Activation, out: Activation, seed: u64) {
    check_mlp_ln(act, out, seed, false);
}

fn check_mlp_ln(act: Activation, out: Activation, seed: u64, layer_norm: bool) {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut mlp = Mlp::new(&[4, 7, 6, 3], act, out, &mut rng);
    if layer_norm {
        mlp = mlp.with_layer_norm();
    }
    let mut x = rand_mat(&mut rng, 5, 4);
    let r = rand_mat(&mut rng, 5, 3);
    let mut loss = |m: &mut Mlp, x: &Mat<f32>| dot(m.forward(x.as_ref()), &r);
    let r2 = r.clone();
    let mut backward = |m: &mut Mlp, x: &Mat<f32>| {
        m.forward(x.as_ref());
        m.backward(r2.as_ref(), true, true)
            .expect("input grad")
            .to_owned()
    };
    check_module(
        &format!("mlp {act:?}/{out:?} layer norm {layer_norm}"),
        &mut mlp,
        &mut x,
        &mut loss,
        &mut backward,
    );
}

#[test]
fn mlp_relu_gradients() {
    check_mlp(Activation::Relu, Activation::Identity, 2);
}

#[test]
fn mlp_tanh_gradients() {
    check_mlp(Activation::Tanh, Activation::Tanh, 3);
}

#[test]
fn mlp_layer_norm_gradients() {
    check_mlp_ln(Activation::Relu, Activation::Identity, 6, true);
    check_mlp_ln(Activation::Tanh, Activation::Identity, 7, true);
}

#[test]
fn mlp_forward_vec_matches_batch() {
    for layer_norm in [false, true] {
        let mut rng = StdRng::seed_from_u64(4);
        let mut mlp = Mlp::new(&[3, 8, 5, 2], Activation::Relu, Activation::Tanh, &mut rng);
        if layer_norm {
            mlp = mlp.with_layer_norm();
        }
        let x = rand_mat(&mut rng, 2, 3);
        let y = mlp.forward(x.as_ref()).to_owned();
        for b in 0..2 {
            let row: Vec<f32> = (0..3).map(|j| x[(b, j)]).collect();
            let v = mlp.forward_vec(&row);
            for j in 0..2 {
                assert!((v[j] - y[(b, j)]).abs() < 1e-5, "layer norm {layer_norm}");
            }
        }
    }
}

/// A layer-normalised hidden layer's pre-activations have zero mean and unit variance per
/// sample, whatever the input's scale.
#[test]
fn layer_norm_normalises_each_sample() {
    let mut rng = StdRng::seed_from_u64(8);
    let mut mlp = Mlp::new(
        &[3, 16, 1],
        Activation::Identity,
        Activation::Identity,
        &mut rng,
    )
    .with_layer_norm();
    let mut x = rand_mat(&mut rng, 4, 3);
    let y_small = mlp.forward(x.as_ref()).to_owned();
    for j in 0..3 {
        for i in 0..4 {
            x[(i, j)] *= 1000.0;
        }
    }
    let y_big = mlp.forward(x.as_ref()).to_owned();
    // Without a bias the hidden layer is linear in x, so normalisation removes the scale
    // (up to the bias, small against 1000 x).
    for i in 0..4 {
        assert!(
            (y_small[(i, 0)] - y_big[(i, 0)]).abs() < 0.5,
            "{y_small:?} {y_big:?}"
        );
    }
    let plain = Mlp::new(
        &[3, 16, 1],
        Activation::Identity,
        Activation::Identity,
        &mut rng,
    );
    assert!(!plain.layer_norm());
}

/// LSTM over T = 6 steps, B = 3 sequences, with left padding (sequence 1 starts at t = 2),
/// right padding (sequence 2 ends after t = 3) and an interior gap, so every mask path is hit.
#[test]
fn lstm_gradients_with_mask() {
    let (b, t, d, h) = (3usize, 6usize, 3usize, 4usize);
    let mut rng = StdRng::seed_from_u64(5);
    let mut lstm = Lstm::new(d, h, &mut rng);
    let mut x = rand_mat(&mut rng, t * b, d);
    let mut mask = vec![1.0f32; t * b];
    for tt in 0..2 {
        mask[tt * b + 1] = 0.0;
    }
    for tt in 4..6 {
        mask[tt * b + 2] = 0.0;
    }
    mask[3 * b] = 0.0;
    let r = rand_mat(&mut rng, t * b, h);
    let m2 = mask.clone();
    let mut loss = |l: &mut Lstm, x: &Mat<f32>| dot(l.forward(x.as_ref(), &m2, b), &r);
    let r2 = r.clone();
    let m3 = mask.clone();
    let mut backward = |l: &mut Lstm, x: &Mat<f32>| {
        l.forward(x.as_ref(), &m3, b);
        l.backward(r2.as_ref(), true)
            .expect("input grad")
            .to_owned()
    };
    check_module("lstm", &mut lstm, &mut x, &mut loss, &mut backward);

    // Masked steps: zero output, and no gradient reaches their inputs.
    let y = lstm.forward(x.as_ref(), &mask, b).to_owned();
    let dx = lstm
        .backward(r.as_ref(), true)
        .expect("input grad")
        .to_owned();
    for row in 0..t * b {
        if mask[row] == 0.0 {
            for j in 0..h {
                assert_eq!(y[(row, j)], 0.0);
            }
            for j in 0..d {
                assert_eq!(dx[(row, j)], 0.0);
            }
        }
    }
}

/// Left padding must not change the outputs of the real steps; `step` must match `forward`.
#[test]
fn lstm_padding_invariance_and_step() {
    let (d, h) = (2usize, 5usize);
    let mut rng = StdRng::seed_from_u64(6);
    let mut lstm = Lstm::new(d, h, &mut rng);
    let seq = rand_mat(&mut rng, 4, d);
    // batch 2: sequence 0 = seq at t=0..4 then 2 pads; sequence 1 = 2 pads then seq.
    let t = 6;
    let x = Mat::from_fn(t * 2, d, |r, k| {
        let (tt, bb) = (r / 2, r % 2);
        match bb {
            0 if tt < 4 => seq[(tt, k)],
            1 if tt >= 2 => seq[(tt - 2, k)],
            _ => 9.0, // garbage in padded steps must not matter
        }
    });
    let mask: Vec<f32> = (0..t * 2)
        .map(|r| {
            let (tt, bb) = (r / 2, r % 2);
            if (bb == 0 && tt < 4) || (bb == 1 && tt >= 2) {
                1.0
            } else {
                0.0
            }
        })
        .collect();
    let y = lstm.forward(x.as_ref(), &mask, 2).to_owned();
    let mut st = mtnav::nn::LstmState::zeros(h);
    for s in 0..4 {
        let xs: Vec<f32> = (0..d).map(|k| seq[(s, k)]).collect();
        lstm.step(&xs, &mut st);
        for j in 0..h {
            assert!((y[(s * 2, j)] - y[((s + 2) * 2 + 1, j)]).abs() < 1e-6);
            assert!((y[(s * 2, j)] - st.h[j]).abs() < 1e-5);
        }
    }
    // The carried state after the trailing pads equals the state after the last real step.
    let last = lstm.last_hidden().to_owned();
    for j in 0..h {
        assert!((last[(0, j)] - last[(1, j)]).abs() < 1e-6);
    }
}

#[test]
fn stack_batch_first_layout() {
    // [B=2, T=3, D=1]
    let data = [1.0, 2.0, 3.0, 10.0, 20.0, 30.0];
    let mask = [1.0, 1.0, 0.0, 1.0, 0.0, 0.0];
    let (x, m) = mtnav::nn::lstm::stack_batch_first(&data, &mask, 2, 3, 1);
    let col: Vec<f32> = (0..6).map(|r| x[(r, 0)]).collect();
    assert_eq!(col, vec![1.0, 10.0, 2.0, 20.0, 3.0, 30.0]);
    assert_eq!(m, vec![1.0, 1.0, 1.0, 0.0, 0.0, 0.0]);
}

#[test]
fn fastmath_accuracy() {
    use mtnav::nn::fastmath;
    let mut worst = (0.0f64, 0.0f64, 0.0f64);
    let mut x = -30.0f32;
    while x < 30.0 {
        let e = fastmath::exp(x) as f64;
        let er = ((e - (x as f64).exp()) / (x as f64).exp()).abs();
        let t = (fastmath::tanh(x) as f64 - (x as f64).tanh()).abs();
        let s = (fastmath::sigmoid(x) as f64 - 1.0 / (1.0 + (-(x as f64)).exp())).abs();
        worst = (worst.0.max(er), worst.1.max(t), worst.2.max(s));
        x += 0.00731;
    }
    assert!(worst.0 < 5e-7, "exp rel err {}", worst.0);
    assert!(worst.1 < 5e-7, "tanh abs err {}", worst.1);
    assert!(worst.2 < 5e-7, "sigmoid abs err {}", worst.2);
    assert_eq!(fastmath::tanh(100.0), 1.0);
    assert_eq!(fastmath::tanh(-100.0), -1.0);
    assert_eq!(
        fastmath::sigmoid(-200.0),
        fastmath::sigmoid(-200.0).max(0.0)
    );
}
