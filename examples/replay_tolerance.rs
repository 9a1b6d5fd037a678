//! Issue 13 item 3 diagnostic: the scripted expert's navigation to a held-out target at the
//! default force tolerance, replayed open loop at tolerance / 10 and / 100. Prints, per replay,
//! the wire-tip distance to the reference path: its maximum, the first step it exceeds 0.1,
//! 1 and 5 mm, and every 10th step.
//! `cargo run --release --example replay_tolerance -- [lica|rica] [TEST_INDEX] [STEP_TOLERANCE_MM]`
use std::path::Path;
use std::sync::Arc;

use mtnav::anatomy::{Anatomy, Split};
use mtnav::lumen::Lumen;
use mtnav::scripted::{ScriptedController, ScriptedParams};
use mtnav::sim::{DeviceConfig, DeviceId, SimConfig, Simulator};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let region = args.get(1).map(String::as_str).unwrap_or("lica");
    let index: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(0);
    let a = Anatomy::load(Path::new("configs/anatomy/kcl-mt.toml")).unwrap();
    let gw = DeviceConfig::load(Path::new("configs/devices/guidewire.toml")).unwrap();
    let cath = DeviceConfig::load(Path::new("configs/devices/catheter.toml")).unwrap();
    let mut cfg = SimConfig::load(Path::new("configs/sim.toml")).unwrap();
    if let Some(t) = args.get(3).and_then(|s| s.parse().ok()) {
        cfg.step_tolerance_mm = t;
    }
    let lumen = Arc::new(Lumen::new(&a));
    let target = a
        .region(region)
        .unwrap()
        .split(Split::Test)
        .nth(index)
        .unwrap()
        .clone();
    let mut sim = Simulator::new(&a, lumen.clone(), gw.clone(), cath.clone(), cfg.clone());
    let mut ctl = ScriptedController::new(&a, target.pos, ScriptedParams::default());
    let (mut actions, mut tips) = (Vec::new(), Vec::new());
    for _ in 0..400 {
        let act = ctl.act(&a, &sim);
        sim.step(act).unwrap();
        actions.push(act);
        tips.push(sim.tip(DeviceId::Guidewire));
        if (sim.tip(DeviceId::Guidewire) - target.point).norm() <= 5.0 {
            break;
        }
    }
    let t = sim.totals();
    println!(
        "reference tol {:.0e} N: {} steps, {}/{} substeps converged, {:.1} it/substep",
        cfg.force_tolerance_n,
        actions.len(),
        t.converged_substeps,
        t.substeps,
        t.iterations as f64 / t.substeps as f64
    );
    // Sensitivity of the physics itself: the same actions at a tight solve (1e-6 N, 1e-3 mm
    // steps), once as recorded and once with every translation speed reduced by a factor 1 - EPS (env, default 1e-9).
    {
        let mut c = cfg.clone();
        c.force_tolerance_n = 1e-6;
        c.step_tolerance_mm = 1e-3;
        let run = |eps: f64| {
            let mut r = Simulator::new(&a, lumen.clone(), gw.clone(), cath.clone(), c.clone());
            actions
                .iter()
                .map(|act| {
                    let mut act = *act;
                    for d in &mut act {
                        d.translation_mm_s *= 1.0 - eps;
                    }
                    r.step(act).unwrap();
                    r.tip(DeviceId::Guidewire)
                })
                .collect::<Vec<_>>()
        };
        let (p0, p1) = (
            run(0.0),
            run(std::env::var("EPS")
                .ok()
                .and_then(|s| s.parse().ok())
                .unwrap_or(1e-9)),
        );
        let d: Vec<f64> = p0.iter().zip(&p1).map(|(x, y)| (x - y).norm()).collect();
        let first = |lim: f64| d.iter().position(|&x| x > lim).map(|k| k + 1);
        println!(
            "tight solve, actions x (1 - eps): max {:.3} mm; first > 0.01 mm {:?}, > 0.1 mm {:?}, > 1 mm {:?}",
            d.iter().cloned().fold(0.0, f64::max),
            first(0.01),
            first(0.1),
            first(1.0)
        );
    }
    let mut prev: Option<Vec<_>> = None;
    for div in [10.0, 100.0, 1000.0] {
        let mut c = cfg.clone();
        c.force_tolerance_n /= div;
        let mut r = Simulator::new(&a, lumen.clone(), gw.clone(), cath.clone(), c.clone());
        let mut path = Vec::new();
        for act in &actions {
            r.step(*act).unwrap();
            path.push(r.tip(DeviceId::Guidewire));
        }
        let d: Vec<f64> = path
            .iter()
            .zip(&tips)
            .map(|(p, q)| (p - q).norm())
            .collect();
        let first = |lim: f64| d.iter().position(|&x| x > lim).map(|k| k + 1);
        let max = d.iter().cloned().fold(0.0, f64::max);
        let t = r.totals();
        println!(
            "tol {:.0e}: max {:.3} mm; first > 0.1 mm {:?}, > 1 mm {:?}, > 5 mm {:?}; {}/{} converged, {:.1} it/substep",
            c.force_tolerance_n,
            max,
            first(0.1),
            first(1.0),
            first(5.0),
            t.converged_substeps,
            t.substeps,
            t.iterations as f64 / t.substeps as f64
        );
        let row: Vec<String> = d.iter().step_by(10).map(|x| format!("{x:.2}")).collect();
        println!("  every 10th step: {}", row.join(" "));
        if let Some(p) = &prev {
            let dd: Vec<f64> = path
                .iter()
                .zip(p.iter())
                .map(|(x, y): (&mtnav::anatomy::Vec3, &mtnav::anatomy::Vec3)| (x - y).norm())
                .collect();
            let row: Vec<String> = dd.iter().step_by(10).map(|x| format!("{x:.2}")).collect();
            let near: Vec<String> = dd
                .iter()
                .enumerate()
                .skip(85)
                .take(40)
                .map(|(k, x)| format!("{}:{x:.2}", k + 1))
                .collect();
            println!("  vs previous, steps 86-125: {}", near.join(" "));
            println!(
                "  vs previous tolerance: max {:.3} mm; every 10th: {}",
                dd.iter().cloned().fold(0.0, f64::max),
                row.join(" ")
            );
        }
        prev = Some(path);
    }
}
