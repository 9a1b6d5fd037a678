//! The coaxial simulator in synthetic tubes: insertion and rotation are transmitted.

use std::path::Path;
use std::sync::Arc;

use mtnav::anatomy::Anatomy;
use mtnav::lumen::Lumen;
use mtnav::sim::{Actuation, DeviceConfig, DeviceId, SimConfig, Simulator, validate};

fn straight_tube(radius: f64) -> Anatomy {
    validate::straight_tube_anatomy(radius)
}

fn devices() -> (DeviceConfig, DeviceConfig) {
    (
        DeviceConfig::load(Path::new("configs/devices/guidewire.toml")).unwrap(),
        DeviceConfig::load(Path::new("configs/devices/catheter.toml")).unwrap(),
    )
}

/// μ = 0 and solves run to convergence (the validation setting).
fn frictionless() -> SimConfig {
    validate::frictionless_converged()
}

#[test]
fn straight_tube_tip_advance_equals_commanded_insertion() {
    let (gw, cath) = devices();
    let c = validate::tube_advance_case(&gw, &cath);
    assert!(c.passed(), "{c:?}: error {:.2} %", c.error_pct());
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

#[test]
fn straight_tube_tip_rotation_follows_proximal_rotation() {
    let (gw, cath) = devices();
    let c = validate::tube_rotation_case(&gw, &cath);
    assert!(c.passed(), "{c:?}: error {:.2} %", c.error_pct());
}

#[test]
fn a_curved_catheter_biases_the_tip_rotation() {
    // Sanity check that the rotation case can fail: with the catheter's shaped tip left in,
    // the wire's exit is pulled toward the catheter's bending plane and 90° is not reached
    // within 2° (measured about 94°).
    let (gw, cath) = devices();
    let mut sim = {
        let a = validate::straight_tube_anatomy(1.5);
        Simulator::new(
            &a,
            Arc::new(Lumen::new(&a)),
            gw,
            cath,
            validate::frictionless_converged(),
        )
    };
    let push = Actuation {
        translation_mm_s: 40.0,
        rotation_rad_s: 0.0,
    };
    for _ in 0..8 {
        sim.step([push, Actuation::default()]).unwrap();
    }
    let az = |s: &Simulator| {
        let t = s.tip(DeviceId::Guidewire);
        t.y.atan2(t.x).to_degrees()
    };
    let before = az(&sim);
    let turn = Actuation {
        translation_mm_s: 0.0,
        rotation_rad_s: std::f64::consts::FRAC_PI_2 * 7.5 / 5.0,
    };
    for _ in 0..5 {
        sim.step([turn, Actuation::default()]).unwrap();
    }
    let mut d = az(&sim) - before;
    while d < -180.0 {
        d += 360.0;
    }
    assert!((d.abs() - 90.0).abs() > 2.0, "turned {d:.2}°");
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
