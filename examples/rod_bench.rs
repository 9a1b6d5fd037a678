//! Rod-solver benchmark: the coaxial simulator in kcl-mt with the shipped configs, and pure
//! rod cases (compressed and large-deflection cantilevers).
//!
//! ```text
//! cargo run --release --example rod_bench -- [--iters N] [--substeps N] [--steps N] [--only kcl|rod|nav] [--targets N]
//! ```
//! nav (only with `--only nav`): the scripted expert (as `mtnav sim run`, but on the simulator
//! directly) to the first `--targets` (20) held-out targets, LICA then RICA interleaved
//! (lica:test:0, rica:test:0, lica:test:1, ...), ≤ 400 steps each: the real-navigation
//! workload. Prints per target the steps to reach it, and the total control steps/s.
//! `--record-actions FILE` writes the actions taken; `--replay-actions FILE` replays them open
//! loop (a fixed workload for comparing solver variants whose trajectories differ); `--sim
//! FILE` uses another simulator config (default configs/sim.toml).
//! kcl-mt: both devices pushed at 40 mm/s, and "wire leads" (wire 40, catheter 20 mm/s), for
//! `--steps` control steps (150) from reset, with `iterations_per_substep` = `--iters` and
//! `substeps` = `--substeps` (defaults: configs/sim.toml). Prints control steps/s, mean Gauss–Newton iterations per
//! substep, the fraction of substeps that converged, and the final tip positions.
//! Pure rod: 100-edge cantilever (L = 100 mm, EI = 1.32 N·mm²) loaded in 10 increments, each
//! solved to 1e-9 N: axial compression at 0.9 P_cr (with a 1e-2 lateral perturbation), and a
//! transverse tip load at α = F L²/EI = 10; prints iterations per increment and time.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use anyhow::Context;
use mtnav::anatomy::{Anatomy, Split, Vec3};
use mtnav::lumen::Lumen;
use mtnav::scripted::{ScriptedController, ScriptedParams};
use mtnav::sim::rod::{Loads, SolverParams, Workspace};
use mtnav::sim::validate::straight_cantilever;
use mtnav::sim::{Actuation, DeviceConfig, DeviceId, SimConfig, Simulator};

fn push(v: f64) -> Actuation {
    Actuation {
        translation_mm_s: v,
        rotation_rad_s: 0.0,
    }
}

fn kcl(iters: Option<usize>, substeps: Option<usize>, steps: usize) -> anyhow::Result<()> {
    let anatomy = Anatomy::load(Path::new("configs/anatomy/kcl-mt.toml")).context("anatomy")?;
    let lumen = Arc::new(Lumen::new(&anatomy));
    let gw = DeviceConfig::load(Path::new("configs/devices/guidewire.toml"))?;
    let cath = DeviceConfig::load(Path::new("configs/devices/catheter.toml"))?;
    let mut cfg = SimConfig::load(Path::new("configs/sim.toml"))?;
    if let Some(n) = iters {
        cfg.iterations_per_substep = n;
    }
    if let Some(n) = substeps {
        cfg.substeps = n;
    }
    println!(
        "kcl-mt, {steps} control steps, {} substeps x <= {} iterations",
        cfg.substeps, cfg.iterations_per_substep
    );
    for (name, act) in [
        ("both 40 mm/s", [push(40.0), push(40.0)]),
        ("wire leads 40/20", [push(40.0), push(20.0)]),
    ] {
        let mut sim = Simulator::new(
            &anatomy,
            lumen.clone(),
            gw.clone(),
            cath.clone(),
            cfg.clone(),
        );
        let (mut subs, mut its, mut conv) = (0usize, 0usize, 0usize);
        let mut error = None;
        let t0 = Instant::now();
        let mut done = 0;
        for _ in 0..steps {
            match sim.step(act) {
                Ok(s) => {
                    subs += s.substeps;
                    its += s.iterations;
                    conv += s.converged_substeps;
                    done += 1;
                }
                Err(e) => {
                    error = Some(e);
                    break;
                }
            }
        }
        let dt = t0.elapsed().as_secs_f64();
        let (tw, tc) = (sim.tip(DeviceId::Guidewire), sim.tip(DeviceId::Catheter));
        println!(
            "  {name:18} {:7.0} steps/s  {:5.2} it/substep  {:5.1} % converged  nodes {}  \
             wire tip ({:.2}, {:.2}, {:.2})  cath tip ({:.2}, {:.2}, {:.2})  Fmax {:.3} N{}",
            done as f64 / dt,
            its as f64 / subs.max(1) as f64,
            100.0 * conv as f64 / subs.max(1) as f64,
            sim.nodes().len(),
            tw.x,
            tw.y,
            tw.z,
            tc.x,
            tc.y,
            tc.z,
            sim.max_normal_force(),
            error.map(|e| format!("  ERROR {e}")).unwrap_or_default()
        );
    }
    Ok(())
}

/// Actions of a navigation, one control step per line: `target_index v0 w0 v1 w1`.
type Recorded = Vec<(usize, [Actuation; 2])>;

fn nav(
    iters: Option<usize>,
    substeps: Option<usize>,
    targets: usize,
    record: Option<&str>,
    replay: Option<&str>,
    sim_toml: &str,
) -> anyhow::Result<()> {
    let replayed: Option<Recorded> = match replay {
        Some(path) => Some(
            std::fs::read_to_string(path)?
                .lines()
                .map(|l| {
                    let v: Vec<f64> = l.split_whitespace().map(|x| x.parse().unwrap()).collect();
                    let a = |k: usize| Actuation {
                        translation_mm_s: v[k],
                        rotation_rad_s: v[k + 1],
                    };
                    (v[0] as usize, [a(1), a(3)])
                })
                .collect(),
        ),
        None => None,
    };
    let mut recorded: Recorded = Vec::new();
    let anatomy = Anatomy::load(Path::new("configs/anatomy/kcl-mt.toml")).context("anatomy")?;
    let lumen = Arc::new(Lumen::new(&anatomy));
    let gw = DeviceConfig::load(Path::new("configs/devices/guidewire.toml"))?;
    let cath = DeviceConfig::load(Path::new("configs/devices/catheter.toml"))?;
    let mut cfg = SimConfig::load(Path::new(sim_toml))?;
    if let Some(n) = iters {
        cfg.iterations_per_substep = n;
    }
    if let Some(n) = substeps {
        cfg.substeps = n;
    }
    let sim0 = Simulator::new(&anatomy, lumen, gw, cath, cfg.clone());
    let lists: Vec<Vec<_>> = ["lica", "rica"]
        .iter()
        .map(|r| {
            anatomy
                .region(r)
                .map(|g| g.split(Split::Test).cloned().collect())
                .unwrap_or_default()
        })
        .collect();
    let order: Vec<_> = (0..10)
        .flat_map(|k| (0..2).map(move |r| (r, k)))
        .filter_map(|(r, k)| lists[r].get(k).map(|t| (["lica", "rica"][r], k, t.clone())))
        .take(targets)
        .collect();
    println!(
        "scripted expert, {} held-out targets, {} substeps x <= {} iterations",
        order.len(),
        cfg.substeps,
        cfg.iterations_per_substep
    );
    let (mut steps, mut subs, mut its, mut conv, mut reached) = (0usize, 0, 0, 0, 0);
    let t0 = Instant::now();
    for (t, (region, k, target)) in order.iter().enumerate() {
        let mut sim = sim0.clone();
        let mut ctl = ScriptedController::new(&anatomy, target.pos, ScriptedParams::default());
        let mut outcome = String::from("not reached");
        let script: Vec<[Actuation; 2]> = replayed
            .iter()
            .flatten()
            .filter(|(i, _)| *i == t)
            .map(|(_, a)| *a)
            .collect();
        let limit = if replayed.is_some() {
            script.len()
        } else {
            400
        };
        for step in 1..=limit {
            let act = if replayed.is_some() {
                script[step - 1]
            } else {
                ctl.act(&anatomy, &sim)
            };
            recorded.push((t, act));
            match sim.step(act) {
                Ok(s) => {
                    subs += s.substeps;
                    its += s.iterations;
                    conv += s.converged_substeps;
                }
                Err(e) => {
                    outcome = format!("sim_error {e}");
                    steps += step;
                    break;
                }
            }
            if (sim.tip(DeviceId::Guidewire) - target.point).norm() <= 5.0 {
                outcome = format!("reached in {step}");
                reached += 1;
                steps += step;
                break;
            }
            if step == limit {
                steps += step;
                if replayed.is_some() {
                    outcome = format!("replayed {step}");
                }
            }
        }
        let tw = sim.tip(DeviceId::Guidewire);
        println!(
            "  {region}:test:{k:<2} {outcome:16} wire tip ({:.3}, {:.3}, {:.3})",
            tw.x, tw.y, tw.z
        );
    }
    let dt = t0.elapsed().as_secs_f64();
    if let Some(path) = record {
        let lines: Vec<String> = recorded
            .iter()
            .map(|(t, a)| {
                format!(
                    "{t} {:e} {:e} {:e} {:e}",
                    a[0].translation_mm_s,
                    a[0].rotation_rad_s,
                    a[1].translation_mm_s,
                    a[1].rotation_rad_s
                )
            })
            .collect();
        std::fs::write(path, lines.join("\n") + "\n")?;
    }
    println!(
        "  reached {reached}/{}  {steps} steps in {dt:.2} s = {:.1} steps/s  {:.2} it/substep  {:.1} % converged",
        order.len(),
        steps as f64 / dt,
        its as f64 / subs.max(1) as f64,
        100.0 * conv as f64 / subs.max(1) as f64
    );
    Ok(())
}

fn rod_cases() {
    let (l, ei, seg) = (100.0, 1.32, 100);
    let pcr = std::f64::consts::PI.powi(2) * ei / (4.0 * l * l);
    let params = SolverParams {
        max_iterations: 20_000,
        force_tolerance: 1e-9,
        max_step: 2.0,
        ..SolverParams::default()
    };
    println!("pure rod, L={l} mm, EI={ei}, {seg} edges, 10 increments to 1e-9 N");
    let cases: [(&str, Vec3); 2] = [
        (
            "compression 0.9 Pcr",
            Vec3::new(-0.9 * pcr, 0.0, -0.9e-2 * pcr),
        ),
        (
            "transverse alpha=10",
            Vec3::new(0.0, 0.0, -10.0 * ei / (l * l)),
        ),
    ];
    for (name, f) in cases {
        let mut rod = straight_cantilever(l, seg, ei);
        let mut ws = Workspace::default();
        let tip = rod.len() - 1;
        let (mut its, mut ok) = (Vec::new(), true);
        let t0 = Instant::now();
        for k in 1..=10 {
            let loads = Loads {
                forces: vec![(tip, f * (k as f64 / 10.0))],
                end_moment: None,
            };
            match rod.solve(&loads, None, &[], &params, &mut ws) {
                Ok(r) => {
                    its.push(r.iterations);
                    ok &= r.converged;
                }
                Err(_) => {
                    ok = false;
                    break;
                }
            }
        }
        let dt = t0.elapsed().as_secs_f64();
        let p = rod.x[tip];
        println!(
            "  {name:22} iterations {:?} (total {})  {:.1} ms  converged {ok}  tip ({:.4}, {:.4}, {:.4})",
            its,
            its.iter().sum::<usize>(),
            dt * 1e3,
            p.x,
            p.y,
            p.z
        );
    }
}

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let (mut iters, mut substeps, mut steps, mut only) = (None, None, 150usize, String::new());
    let mut targets = 20usize;
    let (mut record, mut replay) = (None, None);
    let mut sim_toml = String::from("configs/sim.toml");
    while let Some(a) = args.next() {
        let mut val = || args.next().with_context(|| format!("{a} needs a value"));
        match a.as_str() {
            "--iters" => iters = Some(val()?.parse()?),
            "--steps" => steps = val()?.parse()?,
            "--substeps" => substeps = Some(val()?.parse()?),
            "--only" => only = val()?,
            "--targets" => targets = val()?.parse()?,
            "--record-actions" => record = Some(val()?),
            "--replay-actions" => replay = Some(val()?),
            "--sim" => sim_toml = val()?,
            other => anyhow::bail!("unknown argument {other}"),
        }
    }
    if only == "nav" {
        return nav(
            iters,
            substeps,
            targets,
            record.as_deref(),
            replay.as_deref(),
            &sim_toml,
        );
    }
    if only != "rod" {
        kcl(iters, substeps, steps)?;
    }
    if only != "kcl" {
        rod_cases();
    }
    Ok(())
}
