//! The coaxial simulator in synthetic tubes: insertion and rotation are transmitted.

use std::path::Path;
use std::sync::Arc;

use mtnav::anatomy::{Anatomy, AnatomyConfig, Branch, Vec3};
use mtnav::lumen::Lumen;
use mtnav::sim::{Actuation, DeviceConfig, DeviceId, SimConfig, Simulator};

fn straight_tube(radius: f64) -> Anatomy {
    let toml = "id = \"tube\"\ncenterlines = \".\"\n[frame]\nremap = [[1.0,0.0,0.0],[0.0,1.0,0.0],[0.0,0.0,1.0]]\n\
                [insertion]\npoint_mm = [0.0, 0.0, 0.0]\ndirection = [0.0, 0.0, 1.0]\n[fluoroscopy]\nrot_z_deg = 0.0\nrot_x_deg = 0.0\n";
    let cfg = AnatomyConfig::parse(Path::new("tube.toml"), toml).unwrap();
    let pts: Vec<Vec3> = (0..=300).map(|k| Vec3::new(0.0, 0.0, k as f64)).collect();
    let b = Branch::new("tube".into(), pts.clone(), vec![radius; pts.len()]);
    Anatomy::from_branches(Path::new("tube.toml"), cfg, vec![b]).unwrap()
}

fn devices() -> (DeviceConfig, DeviceConfig) {
    (
        DeviceConfig::load(Path::new("configs/devices/guidewire.toml")).unwrap(),
        DeviceConfig::load(Path::new("configs/devices/catheter.toml")).unwrap(),
    )
}

/// μ = 0 and solves run to convergence (the validation setting).
fn frictionless() -> SimConfig {
    SimConfig {
        friction: 0.0,
        substeps: 5,
        iterations_per_substep: 60,
        ..SimConfig::default()
    }
}

#[test]
fn straight_tube_tip_advance_equals_commanded_insertion() {
    let a = straight_tube(3.0);
    let (gw, cath) = devices();
    let mut sim = Simulator::new(&a, Arc::new(Lumen::new(&a)), gw, cath, frictionless());
    let push = Actuation {
        translation_mm_s: 40.0,
        rotation_rad_s: 0.0,
    };
    let hold = Actuation::default();
    // First let the J tip (15 mm) settle against the wall into its steady shape (the wire
    // body snakes across the tube behind it), then measure.
    for _ in 0..12 {
        sim.step([push, hold]).unwrap();
    }
    let start = sim.tip(DeviceId::Guidewire).z;
    let start_inserted = sim.inserted(DeviceId::Guidewire);
    let steps = 15;
    for _ in 0..steps {
        sim.step([push, hold]).unwrap();
    }
    let commanded = 40.0 * steps as f64 / 7.5;
    assert!((sim.inserted(DeviceId::Guidewire) - start_inserted - commanded).abs() < 1e-9);
    let advance = sim.tip(DeviceId::Guidewire).z - start;
    assert!(
        (advance - commanded).abs() < 0.01 * commanded,
        "tip advanced {advance:.2} mm for {commanded:.2} mm commanded"
    );
    assert!(sim.max_node_outside() < 0.0, "every node inside the tube");
}

#[test]
fn cannot_pull_back_past_the_insertion_point() {
    let a = straight_tube(3.0);
    let (gw, cath) = devices();
    let mut sim = Simulator::new(&a, Arc::new(Lumen::new(&a)), gw, cath, frictionless());
    let back = Actuation {
        translation_mm_s: -40.0,
        rotation_rad_s: 0.0,
    };
    for _ in 0..5 {
        sim.step([back, back]).unwrap();
    }
    assert_eq!(sim.inserted(DeviceId::Guidewire), 0.0);
    assert_eq!(sim.inserted(DeviceId::Catheter), 0.0);
}

/// Azimuth of the guidewire tip about the tube axis (rad): the J tip rests against the wall
/// on the side it bends to.
fn tip_bend_angle(sim: &Simulator) -> f64 {
    let tip = sim.tip(DeviceId::Guidewire);
    tip.y.atan2(tip.x)
}

#[test]
fn straight_tube_tip_rotation_follows_proximal_rotation() {
    // A snug 1.5 mm tube (the catheter, 1.3 mm, fits; the wire body stays nearly straight, so
    // no writhe turns the transported frame); the J tip leans on the wall.
    let a = straight_tube(1.5);
    // A straight catheter: its shaped tip would otherwise bias the wire's exit toward the
    // catheter's own bending plane (a real, 2θ-periodic effect of a few degrees).
    let (gw, mut cath) = devices();
    cath.tip_angle_rad = 0.0;
    let mut sim = Simulator::new(&a, Arc::new(Lumen::new(&a)), gw, cath, frictionless());
    let push = Actuation {
        translation_mm_s: 40.0,
        rotation_rad_s: 0.0,
    };
    for _ in 0..8 {
        sim.step([push, Actuation::default()]).unwrap();
    }
    let before = tip_bend_angle(&sim);
    // Rotate the proximal end by exactly 90° over 5 control steps.
    let w = std::f64::consts::FRAC_PI_2 * 7.5 / 5.0;
    let turn = Actuation {
        translation_mm_s: 0.0,
        rotation_rad_s: w,
    };
    for _ in 0..5 {
        sim.step([turn, Actuation::default()]).unwrap();
    }
    assert!((sim.rotation(DeviceId::Guidewire) - std::f64::consts::FRAC_PI_2).abs() < 1e-9);
    let after = tip_bend_angle(&sim);
    let mut delta = (after - before).to_degrees();
    while delta > 180.0 {
        delta -= 360.0;
    }
    while delta < -180.0 {
        delta += 360.0;
    }
    assert!(
        (delta.abs() - 90.0).abs() < 2.0,
        "tip turned {delta:.2}° for 90° at the base"
    );
}

#[test]
fn non_finite_action_is_an_error_not_a_panic() {
    let a = straight_tube(3.0);
    let (gw, cath) = devices();
    let mut sim = Simulator::new(&a, Arc::new(Lumen::new(&a)), gw, cath, frictionless());
    let bad = Actuation {
        translation_mm_s: f64::NAN,
        rotation_rad_s: 0.0,
    };
    assert!(sim.step([bad, Actuation::default()]).is_err());
}
