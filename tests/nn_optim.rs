//! Adam, Polyak averaging and gradient clipping.

use faer::Mat;
use mtnav::nn::param::copy_params;
use mtnav::nn::{Activation, Adam, Mlp, Module, Param, clip_grad_norm, grad_norm, polyak_update};
use rand::SeedableRng;
use rand::rngs::StdRng;

#[test]
fn adam_matches_reference_first_steps() {
    // Scalar p = 1, constant gradient g = 0.5, lr = 0.1: with bias correction each step moves
    // by lr·m̂/(√v̂ + ε) = 0.1 exactly (m̂ = g, v̂ = g²).
    let mut p = Param::vector(&[1.0]);
    let mut adam = Adam::new(0.1);
    for k in 1..=3 {
        p.grad[(0, 0)] = 0.5;
        adam.step(&mut [&mut p]);
        let expect = 1.0 - 0.1 * k as f32;
        assert!(
            (p.value[(0, 0)] - expect).abs() < 1e-5,
            "step {k}: {}",
            p.value[(0, 0)]
        );
    }
    assert_eq!(adam.steps(), 3);
}

#[test]
fn adam_minimises_quadratic() {
    let mut p = Param::matrix(Mat::from_fn(3, 2, |i, j| (i + 2 * j) as f32));
    let mut adam = Adam::new(0.05);
    for _ in 0..2000 {
        for j in 0..2 {
            for i in 0..3 {
                p.grad[(i, j)] = 2.0 * (p.value[(i, j)] - 0.3);
            }
        }
        adam.step(&mut [&mut p]);
    }
    for j in 0..2 {
        for i in 0..3 {
            assert!((p.value[(i, j)] - 0.3).abs() < 1e-2);
        }
    }
}

#[test]
fn polyak_and_copy() {
    let mut rng = StdRng::seed_from_u64(1);
    let a = Mlp::new(&[2, 3, 1], Activation::Relu, Activation::Identity, &mut rng);
    let mut b = Mlp::new(&[2, 3, 1], Activation::Relu, Activation::Identity, &mut rng);
    let before = b.params()[0].value[(0, 0)];
    let src = a.params()[0].value[(0, 0)];
    polyak_update(&mut b, &a, 0.005);
    let after = b.params()[0].value[(0, 0)];
    assert!((after - (0.995 * before + 0.005 * src)).abs() < 1e-6);
    copy_params(&mut b, &a);
    for (x, y) in a.params().iter().zip(b.params()) {
        assert_eq!(x.to_flat(), y.to_flat());
    }
}

#[test]
fn clip_grad_norm_scales_globally() {
    let mut p = Param::vector(&[0.0, 0.0]);
    let mut q = Param::vector(&[0.0]);
    p.grad[(0, 0)] = 3.0;
    q.grad[(0, 0)] = 4.0;
    let n = clip_grad_norm(&mut [&mut p, &mut q], 1.0);
    assert!((n - 5.0).abs() < 1e-5);
    assert!((grad_norm(&[&p, &q]) - 1.0).abs() < 1e-4);
    assert!((p.grad[(0, 0)] - 0.6).abs() < 1e-4);
    // Below the threshold nothing changes.
    let n2 = clip_grad_norm(&mut [&mut p, &mut q], 10.0);
    assert!((n2 - 1.0).abs() < 1e-4);
    assert!((p.grad[(0, 0)] - 0.6).abs() < 1e-4);
}
