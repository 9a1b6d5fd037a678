//! Safetensors save/load round trip and clear errors for wrong files.

use mtnav::nn::io::{load, load_arch, save};
use mtnav::nn::{Activation, Lstm, Mlp, Module, NnError};
use rand::SeedableRng;
use rand::rngs::StdRng;

mod common;
use common::TestDir;

#[derive(serde::Serialize, serde::Deserialize, PartialEq, Debug)]
struct Arch {
    sizes: Vec<usize>,
    hidden: usize,
}

#[test]
fn round_trip_and_pytorch_layout() {
    let dir = TestDir::new("rt");
    let path = dir.join("policy.safetensors");
    let mut rng = StdRng::seed_from_u64(1);
    let mlp = Mlp::new(&[3, 5, 2], Activation::Relu, Activation::Identity, &mut rng);
    let lstm = Lstm::new(3, 4, &mut rng);
    let arch = Arch {
        sizes: mlp.sizes(),
        hidden: 4,
    };
    save(&path, &[("policy", &mlp), ("embedder", &lstm)], &arch).expect("save");
    assert!(path.with_extension("json").exists());

    let mut mlp2 = Mlp::new(&[3, 5, 2], Activation::Relu, Activation::Identity, &mut rng);
    let mut lstm2 = Lstm::new(3, 4, &mut rng);
    load(
        &path,
        &mut [("policy", &mut mlp2), ("embedder", &mut lstm2)],
    )
    .expect("load");
    for (a, b) in mlp.params().iter().zip(mlp2.params()) {
        assert_eq!(a.to_flat(), b.to_flat());
    }
    for (a, b) in lstm.params().iter().zip(lstm2.params()) {
        assert_eq!(a.to_flat(), b.to_flat());
    }
    let arch2: Arch = load_arch(&path).expect("arch");
    assert_eq!(arch, arch2);

    // PyTorch layout: policy.0.weight is [out=5, in=3] row-major: element (o, i) = W[i, o].
    let bytes = std::fs::read(&path).expect("read");
    let st = safetensors::SafeTensors::deserialize(&bytes).expect("parse");
    let w = st.tensor("policy.0.weight").expect("tensor");
    assert_eq!(w.shape(), &[5, 3]);
    let vals: Vec<f32> = w
        .data()
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    let stored = &mlp.layers[0].weight.value;
    assert_eq!(vals[3 + 2], stored[(2, 1)]); // row o=1, col i=2
    assert_eq!(
        st.tensor("embedder.weight_ih_l0").expect("lstm").shape(),
        &[16, 3]
    );
    assert_eq!(st.tensor("policy.2.bias").expect("bias").shape(), &[2]);
}

#[test]
fn wrong_shape_missing_and_extra_tensors_are_named() {
    let dir = TestDir::new("err");
    let path = dir.join("q.safetensors");
    let mut rng = StdRng::seed_from_u64(2);
    let mlp = Mlp::new(&[3, 5, 1], Activation::Relu, Activation::Identity, &mut rng);
    save(&path, &[("q1", &mlp)], &()).expect("save");

    let mut wider = Mlp::new(&[3, 6, 1], Activation::Relu, Activation::Identity, &mut rng);
    let before = wider.params()[0].to_flat();
    match load(&path, &mut [("q1", &mut wider)]) {
        Err(NnError::Shape {
            name,
            expected,
            found,
            path: p,
        }) => {
            assert_eq!(name, "q1.0.weight");
            assert_eq!(expected, vec![6, 3]);
            assert_eq!(found, vec![5, 3]);
            assert_eq!(p, path);
        }
        other => panic!("expected shape error, got {other:?}"),
    }
    assert_eq!(
        wider.params()[0].to_flat(),
        before,
        "failed load must not modify"
    );

    let mut same = Mlp::new(&[3, 5, 1], Activation::Relu, Activation::Identity, &mut rng);
    let err = load(&path, &mut [("q2", &mut same)]).expect_err("missing");
    assert!(
        matches!(&err, NnError::MissingTensor { name, .. } if name == "q2.0.weight"),
        "{err}"
    );
    assert!(err.to_string().contains("q.safetensors"), "{err}");

    let mut shallow = Mlp::new(&[3, 1], Activation::Relu, Activation::Identity, &mut rng);
    // q1.0.weight would have shape [1, 3] vs [5, 3]: shape error first.
    assert!(matches!(
        load(&path, &mut [("q1", &mut shallow)]),
        Err(NnError::Shape { .. })
    ));

    std::fs::write(dir.join("junk.safetensors"), b"not a file").expect("write");
    let err = load(&dir.join("junk.safetensors"), &mut [("q1", &mut same)]).expect_err("junk");
    assert!(matches!(err, NnError::Format { .. }), "{err}");
    let err = load(&dir.join("absent.safetensors"), &mut [("q1", &mut same)]).expect_err("absent");
    assert!(matches!(err, NnError::Io { .. }), "{err}");
}

#[test]
fn extra_tensor_is_rejected() {
    let dir = TestDir::new("extra");
    let path = dir.join("two.safetensors");
    let mut rng = StdRng::seed_from_u64(3);
    let a = Mlp::new(&[2, 2], Activation::Relu, Activation::Identity, &mut rng);
    let b = Mlp::new(&[2, 2], Activation::Relu, Activation::Identity, &mut rng);
    save(&path, &[("a", &a), ("b", &b)], &()).expect("save");
    let mut a2 = a.clone();
    let err = load(&path, &mut [("a", &mut a2)]).expect_err("extra");
    assert!(
        matches!(&err, NnError::UnexpectedTensor { name, .. } if name.starts_with("b.")),
        "{err}"
    );
}

#[test]
fn non_finite_weights_are_neither_saved_nor_loaded() {
    let dir = TestDir::new("nan");
    let path = dir.join("nan.safetensors");
    let mut rng = StdRng::seed_from_u64(3);
    let mut mlp = Mlp::new(&[3, 4, 2], Activation::Relu, Activation::Identity, &mut rng);
    let arch = Arch {
        sizes: mlp.sizes(),
        hidden: 0,
    };
    mlp.params_mut()[1].value[(2, 0)] = f32::NAN;
    let err = save(&path, &[("policy", &mlp)], &arch).expect_err("NaN saved");
    assert!(
        matches!(&err, NnError::NonFinite { name, .. } if name == "policy.0.bias"),
        "{err}"
    );
    assert!(err.to_string().contains("nan.safetensors"), "{err}");
    assert!(!path.exists(), "nothing is written");
}
