//! Wall forces as a safety metric: the tip force and the whole-wall force are sums over the
//! nodes, so they do not depend on the node spacing; the tip-force limit truncates a step;
//! the reward's force penalty.

mod common;

use std::path::Path;
use std::sync::Arc;

use mtnav::env::{EnvConfig, MtEnv};
use mtnav::lumen::Lumen;
use mtnav::rl::Env;
use mtnav::sim::{Actuation, DeviceConfig, SimConfig, SimError, Simulator, validate};

fn devices() -> (DeviceConfig, DeviceConfig) {
    (
        DeviceConfig::load(Path::new("configs/devices/guidewire.toml")).unwrap(),
        DeviceConfig::load(Path::new("configs/devices/catheter.toml")).unwrap(),
    )
}

const PUSH: Actuation = Actuation {
    translation_mm_s: 40.0,
    rotation_rad_s: 0.0,
};

/// The J-tipped guidewire pushed 43 mm out of the catheter into a snug 1.5 mm tube (μ = 0,
/// converged solves): the J (12.1 mm radius) and the catheter's shaped tip are straightened
/// by the wall, which carries the load near the tips. Returns (guidewire tip force, catheter
/// tip force, whole-wall force, node count) at the end, and prints the largest single-node
/// force beside them.
fn loaded_tips(node_spacing_mm: f64) -> (f64, f64, f64, usize) {
    let a = validate::straight_tube_anatomy(1.5);
    let (gw, cath) = devices();
    let cfg = SimConfig {
        node_spacing_mm,
        ..validate::frictionless_converged()
    };
    let mut sim = Simulator::new(&a, Arc::new(Lumen::new(&a)), gw, cath, cfg);
    for _ in 0..8 {
        sim.step([PUSH, Actuation::default()]).unwrap();
    }
    let f = sim.contact_forces();
    eprintln!(
        "node spacing {node_spacing_mm} mm: largest node force {:.4} N",
        sim.max_normal_force()
    );
    (f.tip[0], f.tip[1], f.total, sim.nodes().len())
}

#[test]
fn tip_force_does_not_depend_on_the_node_spacing() {
    // 1 mm against 0.5 mm, and the shipped spacing against half of it.
    let shipped = SimConfig::load(Path::new("configs/sim.toml"))
        .unwrap()
        .node_spacing_mm;
    for (h1, h2) in [(1.0, 0.5), (shipped, 0.5 * shipped)] {
        let (gw1, cath1, wall1, n1) = loaded_tips(h1);
        let (gw2, cath2, wall2, n2) = loaded_tips(h2);
        eprintln!(
            "node spacing {h1} mm ({n1} nodes): guidewire tip {gw1:.4} N, catheter tip {cath1:.4} N, wall {wall1:.4} N; \
             {h2} mm ({n2} nodes): {gw2:.4} N, {cath2:.4} N, {wall2:.4} N"
        );
        assert!(
            n2 > n1 * 3 / 2,
            "halving the spacing should about double the nodes ({n1} -> {n2})"
        );
        for (name, a, b) in [
            ("guidewire tip", gw1, gw2),
            ("catheter tip", cath1, cath2),
            ("whole wall", wall1, wall2),
        ] {
            assert!(
                a > 0.01,
                "{name}: the straightened tip must press on the wall ({a} N)"
            );
            assert!(
                (b - a).abs() <= 0.1 * a,
                "{name} force {a} N at {h1} mm vs {b} N at {h2} mm"
            );
        }
    }
}

#[test]
fn a_tip_force_above_the_limit_is_a_sim_error_and_undoes_the_step() {
    let a = validate::straight_tube_anatomy(1.5);
    let (gw, cath) = devices();
    let cfg = SimConfig {
        tip_force_limit_n: 0.2,
        ..validate::frictionless_converged()
    };
    let mut sim = Simulator::new(&a, Arc::new(Lumen::new(&a)), gw, cath, cfg);
    let mut hit = None;
    for k in 0..40 {
        let before = (sim.nodes().to_vec(), sim.time(), sim.contact_forces());
        match sim.step([PUSH, PUSH]) {
            Ok(_) => assert!(sim.contact_forces().max_tip() <= 0.2),
            Err(e) => {
                assert!(
                    matches!(e, SimError::ForceLimit { force_n, limit_n, .. } if force_n > limit_n && limit_n == 0.2),
                    "{e}"
                );
                assert!(e.to_string().contains("tip_force_limit_n"), "{e}");
                assert_eq!(sim.nodes(), &before.0[..], "the failed step must be undone");
                assert_eq!((sim.time(), sim.contact_forces()), (before.1, before.2));
                hit = Some(k);
                break;
            }
        }
    }
    // Both devices pushed into the snug tube: the catheter's shaped tip alone carries 0.36 N
    // (the case above), so the 0.2 N limit must be crossed.
    assert!(hit.is_some(), "the 0.2 N limit was never reached");
}

/// The snug tube of the cases above as an environment (targets along it), with `force_penalty`.
fn snug_tube_env(force_penalty: f64) -> MtEnv {
    let a = common::tube_with_targets(1.5, 150.0, 250.0);
    let lumen = Arc::new(Lumen::new(&a));
    let (gw, cath) = devices();
    let env_cfg = EnvConfig {
        force_penalty,
        ..EnvConfig::default()
    };
    MtEnv::new(
        env_cfg,
        Arc::new(a),
        lumen,
        gw,
        cath,
        validate::frictionless_converged(),
    )
    .unwrap()
}

#[test]
fn the_force_penalty_lowers_the_reward_by_penalty_times_tip_force() {
    let mut plain = snug_tube_env(0.0);
    let mut gentle = snug_tube_env(2.0);
    plain.reset(0);
    gentle.reset(0);
    let push = [1.0, 0.0, 1.0, 0.0];
    let mut pressed = 0;
    for _ in 0..10 {
        let a = plain.step_checked(&push).unwrap();
        let b = gentle.step_checked(&push).unwrap();
        assert_eq!(a.info.tip_force_n, b.info.tip_force_n, "same dynamics");
        let expected = a.reward - 2.0 * a.info.tip_force_n;
        assert!(
            (b.reward - expected).abs() < 1e-12,
            "{} vs {expected}",
            b.reward
        );
        pressed += usize::from(a.info.tip_force_n > 0.05);
        let i = &a.info;
        assert!(i.tip_force_max_n >= i.tip_force_n && i.tip_force_max_n >= i.tip_force_mean_n);
        assert!(i.wall_force_max_n >= i.tip_force_n);
    }
    assert!(pressed > 0, "the tips never pressed on the wall");
}

#[test]
fn a_negative_force_penalty_is_refused_naming_the_field() {
    let e = EnvConfig::parse(Path::new("env.toml"), "force_penalty = -1.0\n").unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains("env.toml") && msg.contains("force_penalty"),
        "{msg}"
    );
}
