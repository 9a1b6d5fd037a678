//! SAC config loading: shipped file, defaults, unknown keys, invalid values.

use std::path::Path;

use mtnav::rl::{EmbedderKind, RlError, SacConfig};

#[test]
fn shipped_config_loads_and_equals_defaults() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/sac.toml");
    let cfg = SacConfig::load(&path).expect("configs/sac.toml");
    assert_eq!(cfg, SacConfig::default());
    assert_eq!(cfg.gamma, 0.99);
    assert_eq!(cfg.tau, 0.005);
    assert_eq!(cfg.hidden, vec![256, 256]);
}

#[test]
fn omitted_keys_take_defaults() {
    let cfg = SacConfig::from_toml_str(
        "embedder = \"lstm\"\nembedder_size = 32\n",
        Path::new("x.toml"),
    )
    .expect("parse");
    assert_eq!(cfg.embedder, EmbedderKind::Lstm);
    assert_eq!(cfg.embedder_size, 32);
    assert_eq!(cfg.batch_size, SacConfig::default().batch_size);
}

#[test]
fn unknown_key_is_rejected_naming_file() {
    let err = SacConfig::from_toml_str(
        "gamma = 0.9\nlearning_rate = 3e-4\n",
        Path::new("configs/bad.toml"),
    )
    .expect_err("unknown key");
    let msg = err.to_string();
    assert!(matches!(err, RlError::Config { .. }));
    assert!(msg.contains("configs/bad.toml"), "{msg}");
    assert!(msg.contains("learning_rate"), "{msg}");
}

#[test]
fn invalid_values_name_the_field() {
    for (text, field) in [
        ("tau = 0.0", "tau"),
        ("polyak_policy_tau = 1.5", "polyak_policy_tau"),
        ("polyak_policy_tau = nan", "polyak_policy_tau"),
        ("gamma = 1.5", "gamma"),
        ("reward_scale = 0.0", "reward_scale"),
        ("embedder = \"lstm\"\nembedder_size = 0", "embedder_size"),
        ("hidden = []", "hidden"),
        ("batch_size = 0", "batch_size"),
        ("alpha_max = -1.0", "alpha_max"),
        // A cap below the start would move it.
        ("init_alpha = 0.2\nalpha_max = 0.1", "alpha_max"),
    ] {
        let err = SacConfig::from_toml_str(text, Path::new("c.toml")).expect_err(text);
        let msg = err.to_string();
        assert!(
            msg.contains(field) && msg.contains("c.toml"),
            "{text}: {msg}"
        );
    }
    SacConfig::from_toml_str("init_alpha = 0.2\nalpha_max = 0.5", Path::new("c.toml"))
        .expect("a cap above the start");
    let err = SacConfig::from_toml_str("embedder = \"gru\"", Path::new("c.toml")).expect_err("gru");
    assert!(err.to_string().contains("c.toml"));
}

#[test]
fn missing_file_is_io_error() {
    let err = SacConfig::load(Path::new("/nonexistent/sac.toml")).expect_err("missing");
    assert!(matches!(err, RlError::Io { .. }));
    assert!(err.to_string().contains("/nonexistent/sac.toml"));
}
