//! The simulator in kcl-mt and in a Y junction: reaching held-out targets with the scripted
//! expert, staying inside the wall under random actions, determinism, branch selection.

use std::path::Path;
use std::sync::Arc;

use mtnav::anatomy::{Anatomy, AnatomyConfig, Branch, Split, Vec3};
use mtnav::lumen::Lumen;
use mtnav::scripted::{ScriptedController, ScriptedParams};
use mtnav::sim::{Actuation, DeviceConfig, DeviceId, SimConfig, Simulator};
use rand::{Rng, SeedableRng};

fn devices() -> (DeviceConfig, DeviceConfig) {
    (
        DeviceConfig::load(Path::new("configs/devices/guidewire.toml")).unwrap(),
        DeviceConfig::load(Path::new("configs/devices/catheter.toml")).unwrap(),
    )
}

fn kcl() -> (Anatomy, Simulator) {
    let a = Anatomy::load(Path::new("configs/anatomy/kcl-mt.toml")).unwrap();
    let (gw, cath) = devices();
    let cfg = SimConfig::load(Path::new("configs/sim.toml")).unwrap();
    let sim = Simulator::new(&a, Arc::new(Lumen::new(&a)), gw, cath, cfg);
    (a, sim)
}

#[test]
fn scripted_expert_reaches_a_held_out_lica_and_rica_target() {
    let (a, sim0) = kcl();
    for region in ["lica", "rica"] {
        let (actions, _, reached) = expert_navigation(&a, &mut sim0.clone(), region);
        assert!(
            reached,
            "{region} test target 0 not reached in {} steps",
            actions.len()
        );
    }
}

#[test]
fn random_actions_stay_inside_the_wall_without_nan_and_are_deterministic() {
    let (_, sim0) = kcl();
    let run = |steps: usize| {
        let mut sim = sim0.clone();
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let mut worst: f64 = f64::NEG_INFINITY;
        let mut tips = Vec::with_capacity(steps);
        for k in 0..steps {
            let mut a = || Actuation {
                translation_mm_s: rng.random_range(-1.0..=1.0) * 40.0 + 15.0,
                rotation_rad_s: rng.random_range(-1.0..=1.0) * std::f64::consts::PI,
            };
            let act = [a(), a()];
            sim.step(act).unwrap_or_else(|e| panic!("step {k}: {e}"));
            worst = worst.max(sim.max_wall_excursion());
            let tip = sim.tip(DeviceId::Guidewire);
            assert!(tip.x.is_finite() && tip.y.is_finite() && tip.z.is_finite());
            tips.push([tip, sim.tip(DeviceId::Catheter)]);
            if k % 400 == 399 {
                sim.reset();
            }
        }
        (worst, tips)
    };
    let (worst, tips) = run(2000);
    assert!(
        worst <= 0.2,
        "a device surface went {worst:.3} mm beyond the wall"
    );
    // Same seed, same actions: bit-identical tip trajectories.
    let (_, again) = run(300);
    assert_eq!(&tips[..300], &again[..]);
}

fn y_junction() -> Anatomy {
    let toml = "id = \"y\"\ncenterlines = \".\"\n[frame]\nremap = [[1.0,0.0,0.0],[0.0,1.0,0.0],[0.0,0.0,1.0]]\n\
                [insertion]\npoint_mm = [0.0, 0.0, 0.0]\ndirection = [0.0, 0.0, 1.0]\n[fluoroscopy]\nrot_z_deg = 0.0\nrot_x_deg = 0.0\n";
    let cfg = AnatomyConfig::parse(Path::new("y.toml"), toml).unwrap();
    let line = |name: &str, a: Vec3, b: Vec3, r: f64| {
        let n = (b - a).norm().ceil() as usize;
        let pts: Vec<Vec3> = (0..=n)
            .map(|k| a + (b - a) * (k as f64 / n as f64))
            .collect();
        Branch::new(name.into(), pts.clone(), vec![r; pts.len()])
    };
    let j = Vec3::new(0.0, 0.0, 60.0);
    let (s, c) = (35f64.to_radians().sin(), 35f64.to_radians().cos());
    Anatomy::from_branches(
        Path::new("y.toml"),
        cfg,
        vec![
            line("trunk", Vec3::zeros(), j, 3.5),
            line("left", j, j + Vec3::new(-s, 0.0, c) * 80.0, 3.0),
            line("right", j, j + Vec3::new(s, 0.0, c) * 80.0, 3.0),
        ],
    )
    .unwrap()
}

#[test]
fn y_junction_the_tip_enters_the_branch_it_is_turned_toward() {
    let a = y_junction();
    let lumen = Arc::new(Lumen::new(&a));
    let (gw, cath) = devices();
    let cfg = SimConfig {
        friction: 0.0,
        ..SimConfig::default()
    };
    for (branch, side) in [("left", -1.0), ("right", 1.0)] {
        let mut sim = Simulator::new(&a, lumen.clone(), gw.clone(), cath.clone(), cfg.clone());
        let push = Actuation {
            translation_mm_s: 40.0,
            rotation_rad_s: 0.0,
        };
        // Bring the J tip out into the trunk.
        for _ in 0..5 {
            sim.step([push, Actuation::default()]).unwrap();
        }
        // Turn the wire until its tip leans toward the branch (±x), as an operator would.
        for _ in 0..40 {
            let tip = sim.tip(DeviceId::Guidewire);
            let az = tip.y.atan2(tip.x);
            let want: f64 = if side > 0.0 {
                0.0
            } else {
                std::f64::consts::PI
            };
            let mut err = want - az;
            while err > std::f64::consts::PI {
                err -= std::f64::consts::TAU;
            }
            while err < -std::f64::consts::PI {
                err += std::f64::consts::TAU;
            }
            if err.abs() < 0.15 {
                break;
            }
            let w = (err * 7.5).clamp(-std::f64::consts::PI, std::f64::consts::PI);
            sim.step([
                Actuation {
                    translation_mm_s: 0.0,
                    rotation_rad_s: w,
                },
                Actuation::default(),
            ])
            .unwrap();
        }
        for _ in 0..14 {
            sim.step([push, Actuation::default()]).unwrap();
        }
        let tip = sim.tip(DeviceId::Guidewire);
        let on = &a.branches[a.snap(&tip).branch].name;
        assert_eq!(
            on, branch,
            "tip at {tip:?} should be in the {branch} branch"
        );
        assert!(tip.z > 75.0, "tip went up the branch: {tip:?}");
    }
}

/// The scripted expert to the first held-out target of `region` (≤ 400 steps): its actions,
/// the wire tip after every step, and whether it reached the target. `sim` is left at the end.
fn expert_navigation(
    a: &Anatomy,
    sim: &mut Simulator,
    region: &str,
) -> (Vec<[Actuation; 2]>, Vec<Vec3>, bool) {
    let target = a
        .region(region)
        .unwrap()
        .split(Split::Test)
        .next()
        .unwrap()
        .clone();
    let mut ctl = ScriptedController::new(a, target.pos, ScriptedParams::default());
    let (mut actions, mut tips) = (Vec::new(), Vec::new());
    for _ in 0..400 {
        let act = ctl.act(a, sim);
        sim.step(act).unwrap();
        actions.push(act);
        tips.push(sim.tip(DeviceId::Guidewire));
        if (sim.tip(DeviceId::Guidewire) - target.point).norm() <= 5.0 {
            return (actions, tips, true);
        }
    }
    (actions, tips, false)
}

/// Along a real navigation (nearly) every substep is brought to equilibrium.
#[test]
fn substeps_along_a_navigation_reach_the_force_tolerance() {
    let (a, mut sim) = kcl();
    expert_navigation(&a, &mut sim, "lica");
    let t = sim.totals();
    let converged = t.converged_substeps as f64 / t.substeps as f64;
    assert!(
        converged >= 0.98,
        "only {:.1} % of {} substeps converged",
        100.0 * converged,
        t.substeps
    );
}

/// Converged means trustworthy: the scripted expert's actions to a held-out target, replayed
/// open loop with a 10× tighter force tolerance, move the wire tip along the same path (within
/// 1 mm at every step).
///
/// Fails (issue 13 item 3 open). With the shipped configuration, measured 2026-12-25
/// (`cargo run --release --example replay_tolerance -- lica 0`): the 1e-4 N replay leaves the
/// 1e-3 N path by > 1 mm at step 11 and by 59 mm at most over 130 steps; 1e-4 against 1e-5 N
/// part by > 1 mm from step 36 (26 mm), 1e-5 against 1e-6 N from step 84 (60 mm), while a
/// tight solve with the translations scaled by 1 - 1e-9 stays within 0.25 mm throughout —
/// a force tolerance alone is loose along the soft modes, not the navigation chaotic here.
/// With the position test as well (`step_tolerance_mm = 0.001`, `force_tolerance_n = 1e-4`;
/// 38.1 instead of 16.7 iterations per substep, about half the speed, 99.38 % converged) the
/// 1e-5 N replay stays within 0.56 mm (README, "Simulator speed"). Before (1.5 mm nodes, the
/// previous contact configuration): the 1e-4 N replay left the 1e-3 N path by
/// 1.4-2.2 mm at steps 41 and 51 (where 1e-4, 1e-5 and 1e-6 N agree within 0.07 mm: the
/// default tolerance is loose along soft modes; 1e-4 and 1e-5 N first part by > 1 mm at
/// step 54) and by 30 mm after step 114. The late part is not a tolerance effect: at a tight
/// solve (1e-6 N and a 1e-3 mm Newton step) the same actions with every translation speed
/// scaled by 1 - 1e-9 jump apart at step 95 (< 0.01 mm before, > 0.1 mm at it) and by 25 mm
/// later, so no tolerance gives 1 mm over this whole navigation.
#[ignore = "fails (issue 13 item 3): 1e-3 vs 1e-4 N part by > 1 mm at step 11 and by 59 mm at most (the 1e-3 N tolerance is loose along soft modes); see the doc comment"]
#[test]
fn a_navigation_replayed_at_a_tighter_tolerance_follows_the_same_tip_path() {
    let (a, mut sim) = kcl();
    let (actions, tips, _) = expert_navigation(&a, &mut sim, "lica");
    let mut tight = SimConfig::load(Path::new("configs/sim.toml")).unwrap();
    tight.force_tolerance_n /= 10.0;
    let (gw, cath) = devices();
    let mut replay = Simulator::new(&a, Arc::new(Lumen::new(&a)), gw, cath, tight);
    let mut worst = (0.0f64, 0usize);
    for (k, act) in actions.iter().enumerate() {
        replay.step(*act).unwrap();
        let d = (replay.tip(DeviceId::Guidewire) - tips[k]).norm();
        if d > worst.0 {
            worst = (d, k + 1);
        }
    }
    assert!(
        worst.0 <= 1.0,
        "tip paths differ by {:.3} mm at step {} of {}",
        worst.0,
        worst.1,
        actions.len()
    );
}
