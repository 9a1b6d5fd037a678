//! SAC with the MLP (identity) embedder learns Pendulum-v1 within a small budget.
//!
//! Budget: 6 000 environment steps (1 000 heat-up), critics/policy [64, 64], one update per
//! step; about 10 s in release on 2 cores. Deterministic (seed 0): the final mean
//! deterministic return over 10 held-out episodes must be ≥ −400 (random policy ≈ −1200).

use mtnav::rl::{Control, Env, Pendulum, Sac, SacConfig, evaluate, train};

/// Trains SAC on Pendulum-v1 with the test's budget; returns the mean deterministic return
/// over 10 held-out episodes before and after.
fn learn_pendulum(critic_layer_norm: bool) -> (f64, f64) {
    let cfg = SacConfig {
        total_steps: 6_000,
        hidden: vec![64, 64],
        eval_every: 0,
        critic_layer_norm,
        ..SacConfig::default()
    };
    let mut env = Pendulum::new();
    let mut agent = Sac::new(&cfg, env.obs_dim(), env.act_dim());
    assert_eq!(agent.q1.layer_norm(), critic_layer_norm);
    assert_eq!(agent.q1_target.layer_norm(), critic_layer_norm);
    let before = evaluate(&agent, &mut Pendulum::new(), 10, 1_000_000).mean_return;
    let summary = train(&mut agent, &mut env, |_, _| Control::Continue);
    assert_eq!(summary.steps, 6_000);
    assert_eq!(summary.updates, 5_001);
    let after = evaluate(&agent, &mut Pendulum::new(), 10, 1_000_000);
    eprintln!(
        "Pendulum MLP, critic layer norm {critic_layer_norm}: before {before:.1}, after {:.1} ± {:.1}",
        after.mean_return, after.std_return
    );
    (before, after.mean_return)
}

#[test]
fn sac_mlp_learns_pendulum() {
    let (before, after) = learn_pendulum(false);
    assert!(
        after >= -400.0,
        "mean deterministic return {after:.1} < -400"
    );
    assert!(after > before + 300.0);
}

/// The same budget with layer-normalised critics (`critic_layer_norm`) learns it too.
#[test]
fn sac_with_layer_norm_critics_learns_pendulum() {
    let (before, after) = learn_pendulum(true);
    assert!(
        after >= -400.0,
        "mean deterministic return {after:.1} < -400"
    );
    assert!(after > before + 300.0);
}
