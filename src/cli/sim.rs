//! `mtnav sim bench` and `mtnav sim run`.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use rand::{Rng, SeedableRng};
use serde_json::json;

use mtnav::anatomy::Anatomy;
use mtnav::lumen::Lumen;
use mtnav::sim::{Actuation, DeviceConfig, SimConfig, Simulator};

/// Config files a simulator is built from.
pub struct SimFiles {
    pub anatomy: PathBuf,
    pub guidewire: PathBuf,
    pub catheter: PathBuf,
    pub sim: PathBuf,
}

/// Loads the anatomy, lumen and devices and builds a simulator.
pub fn build(files: &SimFiles) -> anyhow::Result<(Anatomy, Simulator)> {
    let anatomy = Anatomy::load(&files.anatomy)?;
    let lumen = Arc::new(Lumen::new(&anatomy));
    let gw = DeviceConfig::load(&files.guidewire)?;
    let cath = DeviceConfig::load(&files.catheter)?;
    let cfg = SimConfig::load(&files.sim)?;
    let sim = Simulator::new(&anatomy, lumen, gw, cath, cfg);
    Ok((anatomy, sim))
}

/// Random actions (uniform in [-1, 1] per device and axis, scaled to the limits), episodes of
/// `episode_steps`, reset on a simulation error; prints control steps per second on one thread.
pub fn bench(
    files: &SimFiles,
    steps: usize,
    episode_steps: usize,
    seed: u64,
    json_out: bool,
) -> anyhow::Result<()> {
    let (_, mut sim) = build(files)?;
    let cfg = sim.config().clone();
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let (mut episodes, mut errors, mut in_episode) = (1usize, 0usize, 0usize);
    let (mut iterations, mut substeps, mut converged, mut nodes) = (0usize, 0usize, 0usize, 0usize);
    let mut max_force: f64 = 0.0;
    let t0 = Instant::now();
    for _ in 0..steps {
        let mut a = || Actuation {
            translation_mm_s: rng.random_range(-1.0..=1.0) * cfg.max_translation_mm_s,
            rotation_rad_s: rng.random_range(-1.0..=1.0) * cfg.max_rotation_rad_s,
        };
        let act = [a(), a()];
        match sim.step(act) {
            Ok(s) => {
                iterations += s.iterations;
                substeps += s.substeps;
                converged += s.converged_substeps;
                max_force = max_force.max(s.max_normal_force);
                in_episode += 1;
            }
            Err(_) => {
                errors += 1;
                in_episode = episode_steps;
            }
        }
        nodes += sim.nodes().len();
        if in_episode >= episode_steps {
            sim.reset();
            episodes += 1;
            in_episode = 0;
        }
    }
    let secs = t0.elapsed().as_secs_f64();
    let sps = steps as f64 / secs;
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mean_nodes = nodes as f64 / steps.max(1) as f64;
    let conv = converged as f64 / substeps.max(1) as f64;
    let its = iterations as f64 / substeps.max(1) as f64;
    if json_out {
        println!(
            "{}",
            serde_json::to_string_pretty(&json!({
                "steps_per_second": sps, "steps": steps, "seconds": secs, "threads": 1, "cores": cores,
                "mean_nodes": mean_nodes, "substeps_per_step": cfg.substeps,
                "mean_iterations_per_substep": its, "converged_fraction": conv,
                "episodes": episodes, "sim_errors": errors, "max_normal_force_n": max_force,
            }))?
        );
    } else {
        println!(
            "sim bench: {steps} control steps of random actions, both devices, 1 thread ({cores} cores on this machine)"
        );
        println!("  {:.0} control steps/s ({secs:.2} s)", sps);
        println!(
            "  {:.0} nodes on average, {} substeps per step, {:.1} Gauss-Newton iterations per substep, {:.1} % of substeps converged",
            mean_nodes,
            cfg.substeps,
            its,
            100.0 * conv
        );
        println!(
            "  {episodes} episodes of up to {episode_steps} steps, {errors} sim_errors, largest wall force {max_force:.3} N"
        );
    }
    Ok(())
}

pub fn default_files(anatomy: &Path) -> SimFiles {
    SimFiles {
        anatomy: anatomy.to_path_buf(),
        guidewire: "configs/devices/guidewire.toml".into(),
        catheter: "configs/devices/catheter.toml".into(),
        sim: "configs/sim.toml".into(),
    }
}
