//! Torsional compliance (src/sim/torsion.rs): the analytic twisted rod, the tip following the
//! proximal rotation in a straight tube at μ = 0, and lag plus whip in a bent tube with
//! friction — the cases of `mtnav sim validate` — and that they can fail.

use std::path::Path;

use mtnav::sim::{DeviceConfig, SimConfig, validate};

fn devices() -> (DeviceConfig, DeviceConfig) {
    (
        DeviceConfig::load(Path::new("configs/devices/guidewire.toml")).unwrap(),
        DeviceConfig::load(Path::new("configs/devices/catheter.toml")).unwrap(),
    )
}

#[test]
fn torsion_validation_cases_pass() {
    let (gw, cath) = devices();
    for c in validate::torsion_cases(&gw, &cath) {
        println!(
            "{:<50} {:<50} {:.4} vs {:.4}",
            c.name, c.inputs, c.simulated, c.reference
        );
        assert!(c.passed(), "{c:?}: error {:.3} %", c.error_pct());
    }
}

/// The solved end twist scales with 1 + ν (G = E/(2(1 + ν))): the case sees the device's
/// Poisson ratio, and a GJ without it would be 33 % off for the guidewire.
#[test]
fn twisted_rod_depends_on_the_poisson_ratio() {
    let (gw, _) = devices();
    let c = validate::twisted_rod_case(&gw);
    let mut stiff = gw.clone();
    stiff.poisson_ratio = 0.0;
    let c0 = validate::twisted_rod_case(&stiff);
    assert!(c.passed() && c0.passed(), "{c:?} {c0:?}");
    let ratio = c.simulated / c0.simulated;
    assert!((ratio - (1.0 + gw.poisson_ratio)).abs() < 1e-4, "{ratio}");
}

/// Without torsion the tip angle is the proximal one at every step (no lag, no whip); with
/// it and friction the tip lags by tens of degrees and then whips ahead, more than the
/// frictionless wire does.
#[test]
fn bent_tube_lag_and_whip_come_from_torsion_and_friction() {
    let (gw, cath) = devices();
    let rigid = validate::bent_tube_turn(
        &gw,
        &cath,
        SimConfig {
            torsion: false,
            ..validate::torsion_config(0.03)
        },
        0,
    )
    .expect("rigid run");
    assert!(rigid.max_lag_deg.abs() < 1e-9, "{rigid:?}");
    assert!((rigid.max_tip_step_deg - 24.0).abs() < 1e-6, "{rigid:?}");
    let twisted = validate::bent_tube_turn(&gw, &cath, validate::torsion_config(0.03), 10)
        .expect("torsion run");
    println!("μ = 0.03: {twisted:?}");
    assert!(twisted.max_lag_deg > 15.0, "{twisted:?}");
    assert!(twisted.max_tip_step_deg > 2.0 * 24.0, "{twisted:?}");
    assert!((twisted.rate_ratio - 1.0).abs() < 0.1, "{twisted:?}");
    let (ok, all) = twisted.converged;
    assert_eq!(ok, all, "every substep converged: {twisted:?}");
}

/// The twist nodes' spacing along the straight body is a discretisation: 10 mm (default)
/// and 2.5 mm give the same lag within 10 %.
#[test]
fn twist_spacing_is_converged() {
    let (gw, cath) = devices();
    let run = |spacing: f64| {
        let cfg = SimConfig {
            twist_spacing_mm: spacing,
            ..validate::torsion_config(0.03)
        };
        validate::bent_tube_turn(&gw, &cath, cfg, 0).expect("run")
    };
    let (coarse, fine) = (run(10.0), run(2.5));
    println!("10 mm: {coarse:?}\n2.5 mm: {fine:?}");
    let rel = (coarse.max_lag_deg - fine.max_lag_deg).abs() / fine.max_lag_deg;
    assert!(
        rel < 0.1,
        "lag {:.2}° vs {:.2}°",
        coarse.max_lag_deg,
        fine.max_lag_deg
    );
}

#[test]
fn bad_torsion_settings_are_rejected_with_the_file_and_field() {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("sim-torsion-config");
    std::fs::create_dir_all(&dir).unwrap();
    let dev = std::fs::read_to_string("configs/devices/guidewire.toml").unwrap();
    let bad = dev.replace("poisson_ratio = 0.33", "poisson_ratio = 0.7");
    assert_ne!(dev, bad);
    let p = dir.join("gw.toml");
    std::fs::write(&p, bad).unwrap();
    let e = DeviceConfig::load(&p).unwrap_err().to_string();
    assert!(e.contains("gw.toml") && e.contains("poisson_ratio"), "{e}");
    let sim = std::fs::read_to_string("configs/sim.toml").unwrap();
    let bad = sim.replace("twist_spacing_mm = 10.0", "twist_spacing_mm = 0.0");
    assert_ne!(sim, bad);
    let p = dir.join("sim.toml");
    std::fs::write(&p, bad).unwrap();
    let e = SimConfig::load(&p).unwrap_err().to_string();
    assert!(
        e.contains("sim.toml") && e.contains("twist_spacing_mm"),
        "{e}"
    );
}
