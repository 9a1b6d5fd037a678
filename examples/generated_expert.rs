//! The scripted expert on generated anatomies: for SEEDS seeds of each arch type (I, II, III,
//! bovine), generate the patient, load it back from its files and drive the expert to every
//! held-out target (10 LICA + 10 RICA); prints one line per anatomy (reached / 20, mean
//! steps, where the failures ended) and the totals per type.
//!
//! `cargo run --release --example generated_expert -- [SEEDS] [FIRST_SEED] [EVERY]
//! [--centreline-aim] [--no-hold] [--attempts=K] [--torsion [--no-twisting-catheter]]` (default 5, 0, 1; `--torsion`
//! turns the simulator's torsion on, and with it `ScriptedParams::twisting_catheter` unless
//! `--no-twisting-catheter`; EVERY = k drives only
//! every k-th held-out target of each side, for a quick look; the flags turn
//! `ScriptedParams::aim_past_ostium` off, the expert before 2026-12-20, and
//! `ScriptedParams::hold_engaged_catheter` off, the expert before 2026-12-21 —
//! `--hold-engaged-catheter`, which turned it on before, is still accepted and is now the
//! default; `--attempts=K` (default 1) drives a missed
//! target again from the insertion with the parameters of the next attempt, up to K episodes
//! in all (`mtnav::scripted::run_with_retries`; `mtnav record --auto` uses
//! `scripted::ATTEMPTS` = 8), and counts both the first attempts and the targets reached within K)

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use mtnav::anatomy::generate::{ArchType, generate};
use mtnav::anatomy::{Anatomy, Split};
use mtnav::env::{EnvConfig, MtEnv, list_targets};
use mtnav::lumen::Lumen;
use mtnav::sim::{DeviceConfig, SimConfig};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let (flags, positional): (Vec<String>, Vec<String>) =
        std::env::args().skip(1).partition(|a| a.starts_with("--"));
    const FLAGS: [&str; 6] = [
        "--centreline-aim",
        "--no-hold",
        "--hold-engaged-catheter",
        "--attempts=",
        "--torsion",
        "--no-twisting-catheter",
    ];
    if let Some(f) = flags.iter().find(|f| {
        !FLAGS
            .iter()
            .any(|k| f.as_str() == *k || (k.ends_with('=') && f.starts_with(k)))
    }) {
        return Err(format!("unknown flag `{f}` (known: {})", FLAGS.join(", ")).into());
    }
    let has = |f: &str| flags.iter().any(|g| g == f);
    let attempts: u32 = match flags.iter().find_map(|f| f.strip_prefix("--attempts=")) {
        Some(k) => k.parse().map_err(|e| format!("--attempts={k}: {e}"))?,
        None => 1,
    };
    if attempts == 0 {
        return Err("--attempts must be at least 1".into());
    }
    let params = mtnav::scripted::ScriptedParams {
        aim_past_ostium: !has("--centreline-aim"),
        hold_engaged_catheter: !has("--no-hold"),
        twisting_catheter: has("--no-twisting-catheter").then_some(false),
        ..Default::default()
    };
    let mut args = positional.into_iter();
    let seeds: u64 = args.next().map_or(Ok(5), |s| s.parse())?;
    let first: u64 = args.next().map_or(Ok(0), |s| s.parse())?;
    let every: usize = args.next().map_or(Ok(1), |s| s.parse())?;
    let gw = DeviceConfig::load(Path::new("configs/devices/guidewire.toml"))?;
    let cath = DeviceConfig::load(Path::new("configs/devices/catheter.toml"))?;
    let mut sim = SimConfig::load(Path::new("configs/sim.toml"))?;
    sim.torsion = has("--torsion");
    let root = std::env::temp_dir().join(format!("mtnav-generated-expert-{}", std::process::id()));
    let t0 = Instant::now();
    let mut totals = Vec::new();
    for arch_type in ArchType::ALL {
        let (mut reached, mut first_reached, mut total) = (0, 0, 0);
        for seed in first..first + seeds {
            let g = generate(arch_type, seed);
            let toml = g.write(&root.join(&g.id))?;
            let anatomy = Arc::new(Anatomy::load(&toml)?);
            let lumen = Arc::new(Lumen::new(&anatomy));
            let mut env = MtEnv::new(
                EnvConfig::default(),
                anatomy.clone(),
                lumen,
                gw.clone(),
                cath.clone(),
                sim.clone(),
            )?;
            let (mut ok, mut first_ok, mut steps, mut fails, mut retried) =
                (0, 0, 0, Vec::new(), Vec::new());
            let targets: Vec<_> = list_targets(&anatomy, Split::Test)
                .into_iter()
                .filter(|t| t.index % every.max(1) == (seed as usize) % every.max(1))
                .collect();
            for t in &targets {
                let (ep, attempt) =
                    mtnav::scripted::run_with_retries(&mut env, t, attempts, params)?;
                if ep.info.success {
                    ok += 1;
                    first_ok += usize::from(attempt == 1);
                    if attempt > 1 {
                        retried.push(format!("{t} (attempt {attempt})"));
                    }
                    steps += ep.info.steps;
                } else {
                    let tip = mtnav::anatomy::Vec3::from(ep.info.guidewire_tip);
                    let b = &anatomy.branches[anatomy.snap(&tip).branch].name;
                    fails.push(format!(
                        "{t} ({b}{})",
                        ep.info
                            .sim_error
                            .as_ref()
                            .map_or(String::new(), |e| format!(", {e}"))
                    ));
                }
            }
            println!(
                "{:<16} reached {ok:>2}/{}  mean {:>5.1} steps  {:>6.1} s elapsed  {}{}",
                g.id,
                targets.len(),
                steps as f64 / ok.max(1) as f64,
                t0.elapsed().as_secs_f64(),
                if fails.is_empty() {
                    String::new()
                } else {
                    format!("not reached: {}", fails.join(", "))
                },
                if retried.is_empty() {
                    String::new()
                } else {
                    format!("  after a retry: {}", retried.join(", "))
                }
            );
            reached += ok;
            first_reached += first_ok;
            total += targets.len();
        }
        totals.push((arch_type, reached, first_reached, total));
    }
    let _ = std::fs::remove_dir_all(&root);
    let pct = |a: usize, b: usize| 100.0 * a as f64 / b.max(1) as f64;
    if attempts > 1 {
        println!("\ntype     reached within {attempts} attempts   on the first attempt");
    } else {
        println!("\ntype     reached");
    }
    let (mut r, mut r1, mut n) = (0, 0, 0);
    for (t, reached, first, total) in totals {
        let within = format!("{reached}/{total} ({:.0} %)", pct(reached, total));
        if attempts > 1 {
            println!(
                "{:<8} {within:<27} {first}/{total} ({:.0} %)",
                t.name(),
                pct(first, total)
            );
        } else {
            println!("{:<8} {within}", t.name());
        }
        r += reached;
        r1 += first;
        n += total;
    }
    let within = format!("{r}/{n} ({:.1} %)", pct(r, n));
    if attempts > 1 {
        println!(
            "all      {within:<27} {r1}/{n} ({:.1} %)   in {:.0} s",
            pct(r1, n),
            t0.elapsed().as_secs_f64()
        );
    } else {
        println!("all      {within} in {:.0} s", t0.elapsed().as_secs_f64());
    }
    Ok(())
}
