//! Issue 13 item 3 diagnostic: the scripted expert's navigation to a held-out target at the
//! shipped force tolerance, then its actions replayed open loop
//! - at a tight solve (1e-6 N and a Newton step ≤ 1e-3 mm), as recorded and with every
//!   translation speed scaled by 1 − EPS: how sensitive the navigation itself is;
//! - at the tolerances (force and Newton step) / 10, / 100 and / 1000: the wire-tip distance to the reference path (its
//!   maximum, the first step beyond 0.1, 1 and 5 mm, every 10th step) and to the previous
//!   tolerance's path.
//!
//! - the proposal for item 3 put to the owner: the same comparison (reference vs tolerance / 10)
//!   (and each tighter pair) with the snap-throughs set aside — a step where either path's wire tip moves more than
//!   twice the commanded insertion plus 2 mm, and the `SNAP_AFTER` steps after it — counting
//!   the snaps, the largest distance outside them, and whether the paths rejoin (< 1 mm)
//!   after each one.
//!
//! `cargo run --release --example replay_tolerance -- [lica|rica] [TEST_INDEX]
//! [STEP_TOLERANCE_MM] [EPS] [--configs DIR]` (defaults lica, 0, the shipped
//! `step_tolerance_mm`, 1e-9, `configs`: a copy of `configs/` with other simulator settings)
use std::sync::Arc;

use mtnav::anatomy::{Anatomy, Split, Vec3};
use mtnav::lumen::Lumen;
use mtnav::scripted::{ScriptedController, ScriptedParams};
use mtnav::sim::{Actuation, DeviceConfig, DeviceId, SimConfig, Simulator};

/// Builds simulators on one anatomy with the shipped devices.
struct Bench {
    anatomy: Anatomy,
    lumen: Arc<Lumen>,
    devices: (DeviceConfig, DeviceConfig),
}

impl Bench {
    fn sim(&self, cfg: &SimConfig) -> Simulator {
        let (gw, cath) = self.devices.clone();
        Simulator::new(&self.anatomy, self.lumen.clone(), gw, cath, cfg.clone())
    }

    /// The wire tip after each of `actions`, every translation speed scaled by `scale`, and
    /// the solver work of the replay.
    fn replay(
        &self,
        cfg: &SimConfig,
        actions: &[[Actuation; 2]],
        scale: f64,
    ) -> Result<(Vec<Vec3>, String), Box<dyn std::error::Error>> {
        let mut sim = self.sim(cfg);
        let mut tips = Vec::with_capacity(actions.len());
        for act in actions {
            let act = act.map(|mut d| {
                d.translation_mm_s *= scale;
                d
            });
            sim.step(act)?;
            tips.push(sim.tip(DeviceId::Guidewire));
        }
        Ok((tips, solver_work(&sim)))
    }
}

fn solver_work(sim: &Simulator) -> String {
    let t = sim.totals();
    format!(
        "{}/{} substeps converged, {:.1} it/substep",
        t.converged_substeps,
        t.substeps,
        t.iterations as f64 / t.substeps.max(1) as f64
    )
}

/// Per step, the distance between two tip paths (mm).
fn distances(a: &[Vec3], b: &[Vec3]) -> Vec<f64> {
    a.iter().zip(b).map(|(p, q)| (p - q).norm()).collect()
}

/// The largest distance, and the first step (1-based) beyond each limit.
fn summary(d: &[f64], limits: &[f64]) -> String {
    let max = d.iter().copied().fold(0.0, f64::max);
    let firsts: Vec<String> = limits
        .iter()
        .map(|&lim| {
            let k = d.iter().position(|&x| x > lim).map(|k| k + 1);
            format!("first > {lim} mm {k:?}")
        })
        .collect();
    format!("max {max:.3} mm; {}", firsts.join(", "))
}

/// Steps after a snap-through that are set aside with it (its settling).
const SNAP_AFTER: usize = 3;

/// Steps (0-based) where a tip path moves more than twice the commanded wire insertion
/// plus 2 mm (a J-tip swing by rotation alone moves the tip ~1–2 mm): snap-throughs.
fn snaps(path: &[Vec3], actions: &[[Actuation; 2]], control_hz: f64) -> Vec<usize> {
    (1..path.len())
        .filter(|&k| {
            let commanded = actions[k][0].translation_mm_s.abs() / control_hz;
            (path[k] - path[k - 1]).norm() > 2.0 * commanded + 2.0
        })
        .collect()
}

/// The item-3 comparison with the snap-throughs of either path set aside: the snaps of each,
/// the largest distance outside them and where, the steps outside them beyond 1 mm, and how
/// many snaps are followed by the paths rejoining within 1 mm before the next snap.
fn snap_summary(a: &[Vec3], b: &[Vec3], actions: &[[Actuation; 2]], control_hz: f64) -> String {
    let (sa, sb) = (snaps(a, actions, control_hz), snaps(b, actions, control_hz));
    let mut set_aside = vec![false; a.len()];
    let mut all: Vec<usize> = sa.iter().chain(&sb).copied().collect();
    all.sort_unstable();
    all.dedup();
    for &k in &all {
        for s in set_aside.iter_mut().skip(k).take(SNAP_AFTER + 1) {
            *s = true;
        }
    }
    let d = distances(a, b);
    let outside: Vec<(usize, f64)> = d
        .iter()
        .enumerate()
        .filter(|(k, _)| !set_aside[*k])
        .map(|(k, &x)| (k, x))
        .collect();
    let (worst_k, worst) = outside
        .iter()
        .copied()
        .fold((0, 0.0f64), |m, (k, x)| if x > m.1 { (k, x) } else { m });
    let beyond = outside.iter().filter(|(_, x)| *x > 1.0).count();
    let rejoined = all
        .iter()
        .enumerate()
        .filter(|&(i, &k)| {
            let end = all.get(i + 1).copied().unwrap_or(d.len());
            d[(k + 1).min(end)..end].iter().any(|&x| x < 1.0)
        })
        .count();
    format!(
        "snaps {} / {} (the looser / the tighter tolerance) at steps {:?}; outside them ({} of {} steps) max {worst:.3} mm at step {}, {beyond} steps > 1 mm; paths rejoin (< 1 mm) after {rejoined} of {} snaps",
        sa.len(),
        sb.len(),
        all.iter().map(|k| k + 1).collect::<Vec<_>>(),
        outside.len(),
        d.len(),
        worst_k + 1,
        all.len()
    )
}

fn every_10th(d: &[f64]) -> String {
    let row: Vec<String> = d.iter().step_by(10).map(|x| format!("{x:.2}")).collect();
    row.join(" ")
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args: Vec<String> = std::env::args().collect();
    let configs = match args.iter().position(|a| a == "--configs") {
        Some(i) if i + 1 < args.len() => {
            let dir = args.remove(i + 1);
            args.remove(i);
            std::path::PathBuf::from(dir)
        }
        Some(_) => return Err("--configs needs a directory".into()),
        None => "configs".into(),
    };
    let region = args.get(1).map_or("lica", String::as_str);
    let index: usize = args.get(2).map_or(Ok(0), |s| s.parse())?;
    let mut cfg = SimConfig::load(&configs.join("sim.toml"))?;
    if let Some(t) = args.get(3) {
        cfg.step_tolerance_mm = t.parse()?;
    }
    let eps: f64 = args.get(4).map_or(Ok(1e-9), |s| s.parse())?;
    let anatomy = Anatomy::load(&configs.join("anatomy/kcl-mt.toml"))?;
    let bench = Bench {
        lumen: Arc::new(Lumen::new(&anatomy)),
        devices: (
            DeviceConfig::load(&configs.join("devices/guidewire.toml"))?,
            DeviceConfig::load(&configs.join("devices/catheter.toml"))?,
        ),
        anatomy,
    };
    let a = &bench.anatomy;
    let target = a
        .region(region)
        .ok_or(format!("no target region `{region}`"))?
        .split(Split::Test)
        .nth(index)
        .ok_or(format!("no held-out target {index} in `{region}`"))?
        .clone();

    // The reference: the expert closed loop at the shipped tolerance.
    let mut sim = bench.sim(&cfg);
    let mut ctl = ScriptedController::new(a, target.pos, ScriptedParams::default());
    let (mut actions, mut reference) = (Vec::new(), Vec::new());
    for _ in 0..400 {
        let act = ctl.act(a, &sim);
        sim.step(act)?;
        actions.push(act);
        reference.push(sim.tip(DeviceId::Guidewire));
        if (sim.tip(DeviceId::Guidewire) - target.point).norm() <= 5.0 {
            break;
        }
    }
    println!(
        "reference tol {:.0e} N: {} steps, {}",
        cfg.force_tolerance_n,
        actions.len(),
        solver_work(&sim)
    );

    let tight = SimConfig {
        force_tolerance_n: 1e-6,
        step_tolerance_mm: 1e-3,
        ..cfg.clone()
    };
    let (p0, _) = bench.replay(&tight, &actions, 1.0)?;
    let (p1, _) = bench.replay(&tight, &actions, 1.0 - eps)?;
    println!(
        "tight solve, translations x (1 - {eps:e}): {}",
        summary(&distances(&p0, &p1), &[0.01, 0.1, 1.0])
    );

    let mut previous: Option<Vec<Vec3>> = None;
    for div in [10.0, 100.0, 1000.0] {
        // Both criteria tighter: the force tolerance and (if set) the Newton-step one.
        let c = SimConfig {
            force_tolerance_n: cfg.force_tolerance_n / div,
            step_tolerance_mm: cfg.step_tolerance_mm / div,
            ..cfg.clone()
        };
        let (path, work) = bench.replay(&c, &actions, 1.0)?;
        let d = distances(&path, &reference);
        println!(
            "tol {:.0e}: {}; {work}",
            c.force_tolerance_n,
            summary(&d, &[0.1, 1.0, 5.0])
        );
        println!("  every 10th step: {}", every_10th(&d));
        if div == 10.0 {
            println!(
                "  outside snap-throughs: {}",
                snap_summary(&reference, &path, &actions, cfg.control_hz)
            );
        }
        if let Some(p) = &previous {
            let dd = distances(&path, p);
            println!(
                "  vs the previous tolerance: {}; every 10th: {}",
                summary(&dd, &[1.0]),
                every_10th(&dd)
            );
            println!(
                "  vs the previous tolerance, outside snap-throughs: {}",
                snap_summary(p, &path, &actions, cfg.control_hz)
            );
        }
        previous = Some(path);
    }
    Ok(())
}
