//! `mtnav sim bench` and `mtnav sim run`.

use std::path::Path;
use std::time::Instant;

use anyhow::Context;
use rand::{Rng, SeedableRng};
use serde_json::json;

use mtnav::anatomy::Split;
use mtnav::env::{MtEnv, TargetRef, Tracking};
use mtnav::plot::{self, Line, Markers, Scene, Shape, colours};
use mtnav::sim::DeviceId;

/// Loads the environment config, optionally overriding the tracking mode.
fn load_env(env_config: &Path, tracking: Option<Tracking>) -> anyhow::Result<MtEnv> {
    let mut cfg = mtnav::env::EnvConfig::load(env_config)?;
    if let Some(t) = tracking {
        cfg.tracking = t;
    }
    Ok(MtEnv::from_config(cfg)?)
}

/// Random actions (uniform in [-1, 1] per device and axis) through the environment on
/// training targets; prints control steps per second on one thread, node count, substeps,
/// solver iterations, episodes and sim_errors.
pub fn bench(
    env_config: &Path,
    tracking: Option<Tracking>,
    steps: usize,
    seed: u64,
    json_out: bool,
) -> anyhow::Result<()> {
    let mut env = load_env(env_config, tracking)?;
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let train = mtnav::env::list_targets(env.anatomy(), Split::Train);
    let mut episodes = 1usize;
    let mut errors = 0usize;
    env.reset_to(&train[0], seed)?;
    let mut nodes = 0usize;
    let before = env.sim().totals();
    let (t0, cpu0) = (Instant::now(), thread_cpu_seconds());
    for _ in 0..steps {
        let action: [f64; 4] = std::array::from_fn(|_| rng.random_range(-1.0..=1.0));
        let tr = env.step_checked(&action)?;
        nodes += env.sim().nodes().len();
        if tr.info.sim_error.is_some() {
            errors += 1;
        }
        if tr.terminated || tr.truncated {
            let next = &train[rng.random_range(0..train.len())];
            env.reset_to(next, seed + episodes as u64)?;
            episodes += 1;
        }
    }
    let secs = t0.elapsed().as_secs_f64();
    let cpu_secs = thread_cpu_seconds() - cpu0;
    let per_cpu_second = steps as f64 / cpu_secs;
    let after = env.sim().totals();
    let (substeps, its, conv) = solver_work(&before, &after);
    let sps = steps as f64 / secs;
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mean_nodes = nodes as f64 / steps.max(1) as f64;
    let tracking = env.config().tracking;
    let per_step = env.sim().config().substeps;
    if json_out {
        outln!(
            "{}",
            serde_json::to_string_pretty(&json!({
                "workload": "random", "steps_per_second": sps, "steps": steps, "seconds": secs,
                "cpu_seconds": cpu_secs, "steps_per_cpu_second": per_cpu_second, "threads": 1, "cores": cores, "cpu": cpu_model(),
                "tracking": tracking.to_string(), "nodes_mean": mean_nodes, "substeps_per_step": per_step,
                "substeps": substeps, "iterations_per_substep": its, "converged_fraction": conv,
                "episodes": episodes, "sim_errors": errors, "max_normal_force_n": after.max_normal_force,
            }))?
        )?;
    } else {
        outln!(
            "sim bench: {steps} control steps of random actions, both devices, {tracking} tracking, 1 thread ({cores} cores on this machine)"
        )?;
        outln!(
            "  {sps:.0} control steps/s ({secs:.2} s; {per_cpu_second:.0} per CPU second of this thread)"
        )?;
        outln!(
            "  {mean_nodes:.0} nodes on average, {per_step} substeps per step, {its:.1} Gauss-Newton iterations per substep, {:.1} % of substeps converged",
            100.0 * conv
        )?;
        outln!(
            "  {episodes} episodes, {errors} sim_errors, largest wall force {:.3} N",
            after.max_normal_force
        )?;
    }
    Ok(())
}

/// Standard deviation of the noise on the normalised actions of the perturbed passes of the
/// navigation benchmark: far below any control resolution (the studio's speeds step by 1/4),
/// at the scale of a solver's rounding and tolerance differences.
const PERTURBATION: f64 = 1e-6;

/// The navigation workload: the scripted expert (as `mtnav sim run`) to every held-out target
/// in turn, through the environment; prints control steps per second on one thread, how many
/// substeps met the force tolerance, solver iterations, targets reached, the largest
/// end-of-step wall force, node count and sim_errors. With `perturbed` = N > 0, then N more
/// passes (untimed) with Gaussian noise of [`PERTURBATION`] on every action, seeded per pass:
/// whether the expert's outcome is a property of the simulator or of one chaotic trajectory.
pub fn bench_navigation(
    env_config: &Path,
    tracking: Option<Tracking>,
    perturbed: usize,
    json_out: bool,
) -> anyhow::Result<()> {
    let mut env = load_env(env_config, tracking)?;
    let targets = mtnav::env::list_targets(env.anatomy(), Split::Test);
    let before = env.sim().totals();
    let (mut steps, mut nodes, mut reached, mut errors) = (0usize, 0usize, 0usize, 0usize);
    let mut end_force = 0.0f64;
    let (mut tip_max, mut tip_sum, mut wall_max) = (0.0f64, 0.0f64, 0.0f64);
    let mut missed = Vec::new();
    let bar = progress_bar(targets.len() as u64, json_out);
    let (t0, cpu0) = (Instant::now(), thread_cpu_seconds());
    for (k, target) in targets.iter().enumerate() {
        let ep =
            mtnav::scripted::run_episode_observed(&mut env, target, k as u64, 0.0, &mut |e| {
                steps += 1;
                nodes += e.sim().nodes().len();
                end_force = end_force.max(e.sim().max_normal_force());
                let f = e.sim().contact_forces();
                tip_max = tip_max.max(f.max_tip());
                tip_sum += f.max_tip();
                wall_max = wall_max.max(f.total);
            })?;
        reached += usize::from(ep.info.success);
        errors += usize::from(ep.info.sim_error.is_some());
        if !ep.info.success {
            missed.push(target.to_string());
        }
        bar.inc(1);
    }
    let secs = t0.elapsed().as_secs_f64();
    let cpu_secs = thread_cpu_seconds() - cpu0;
    let per_cpu_second = steps as f64 / cpu_secs;
    bar.finish_and_clear();
    let after = env.sim().totals();
    // Perturbed passes: per target, in how many of them the expert reached it.
    let mut reached_perturbed = vec![0usize; targets.len()];
    let bar = progress_bar((perturbed * targets.len()) as u64, json_out);
    for pass in 1..=perturbed {
        for (k, target) in targets.iter().enumerate() {
            let seed = (pass * targets.len() + k) as u64;
            let ep = mtnav::scripted::run_episode_noisy(&mut env, target, seed, PERTURBATION)?;
            reached_perturbed[k] += usize::from(ep.info.success);
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    // Solver work over the perturbed passes: 20 × N navigations, so less dependent on one
    // chaotic trajectory than the timed pass's.
    let (_, perturbed_its, perturbed_conv) = solver_work(&after, &env.sim().totals());
    let perturbed_total: usize = reached_perturbed.iter().sum();
    let fragile: Vec<String> = targets
        .iter()
        .zip(&reached_perturbed)
        .filter(|(_, r)| **r < perturbed)
        .map(|(t, r)| format!("{t} {r}/{perturbed}"))
        .collect();
    let (substeps, its, conv) = solver_work(&before, &after);
    let splits = after.splits - before.splits;
    let sps = steps as f64 / secs;
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mean_nodes = nodes as f64 / steps.max(1) as f64;
    let tracking = env.config().tracking;
    if json_out {
        outln!(
            "{}",
            serde_json::to_string_pretty(&json!({
                "workload": "navigation", "steps_per_second": sps, "steps": steps, "seconds": secs,
                "cpu_seconds": cpu_secs, "steps_per_cpu_second": per_cpu_second,
                "perturbed_passes": perturbed, "perturbation": PERTURBATION,
                "perturbed_reached": perturbed_total, "perturbed_episodes": perturbed * targets.len(),
                "perturbed_missed": fragile,
                "perturbed_iterations_per_substep": (perturbed > 0).then_some(perturbed_its),
                "perturbed_converged_fraction": (perturbed > 0).then_some(perturbed_conv),
                "threads": 1, "cores": cores, "cpu": cpu_model(), "tracking": tracking.to_string(),
                "targets": targets.len(), "targets_reached": reached, "missed": missed,
                "substeps": substeps, "converged_fraction": conv, "iterations_per_substep": its,
                "split_substeps": splits, "max_wall_force_n": end_force, "nodes_mean": mean_nodes,
                "sim_errors": errors, "tip_force_mean_n": tip_sum / steps.max(1) as f64,
                "tip_force_max_n": tip_max, "total_wall_force_max_n": wall_max,
                "torsion": env.sim().config().torsion,
            }))?
        )?;
    } else {
        outln!(
            "sim bench (navigation): the scripted expert to the {} held-out targets, {tracking} tracking, torsion {}, 1 thread ({cores} cores, {})",
            targets.len(),
            if env.sim().config().torsion {
                "on"
            } else {
                "off"
            },
            cpu_model()
        )?;
        outln!(
            "  {sps:.0} control steps/s ({steps} steps in {secs:.2} s; {per_cpu_second:.0} per CPU second of this thread)"
        )?;
        outln!(
            "  targets reached {reached}/{}{}",
            targets.len(),
            if missed.is_empty() {
                String::new()
            } else {
                format!(" (missed: {})", missed.join(", "))
            }
        )?;
        outln!(
            "  {:.2} % of {substeps} substeps converged to the force tolerance ({splits} redone as halves), {its:.1} Gauss-Newton iterations per substep",
            100.0 * conv
        )?;
        outln!(
            "  {mean_nodes:.0} nodes on average, largest end-of-step node force {end_force:.3} N, {errors} sim_errors"
        )?;
        outln!(
            "  tip force mean {:.3} N, max {tip_max:.3} N; whole-wall force max {wall_max:.3} N",
            tip_sum / steps.max(1) as f64
        )?;
        if perturbed > 0 {
            outln!(
                "  perturbed (noise {PERTURBATION:e} on every action, {perturbed} passes): {perturbed_total}/{} reached, {perturbed_its:.2} iterations per substep, {:.2} % converged{}",
                perturbed * targets.len(),
                100.0 * perturbed_conv,
                if fragile.is_empty() {
                    String::new()
                } else {
                    format!(" (fewer: {})", fragile.join(", "))
                }
            )?;
        }
    }
    Ok(())
}

/// Solver work between two [`mtnav::sim::Simulator::totals`]: substeps, Gauss–Newton
/// iterations per substep, fraction of substeps that met the force tolerance.
fn solver_work(before: &mtnav::sim::StepStats, after: &mtnav::sim::StepStats) -> (usize, f64, f64) {
    let substeps = after.substeps - before.substeps;
    let per = substeps.max(1) as f64;
    (
        substeps,
        (after.iterations - before.iterations) as f64 / per,
        (after.converged_substeps - before.converged_substeps) as f64 / per,
    )
}

/// The CPU's model name (`/proc/cpuinfo`), or "unknown CPU".
fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into())
}

/// CPU time this thread has used (s; `CLOCK_THREAD_CPUTIME_ID`): beside the wall time, a
/// rate that other processes on the cores do not take away (0 where the clock is missing).
fn thread_cpu_seconds() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec through a valid pointer.
    if unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) } != 0 {
        return 0.0;
    }
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

/// A progress bar on stderr (hidden for JSON output or without a terminal).
fn progress_bar(len: u64, hidden: bool) -> indicatif::ProgressBar {
    if hidden {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(len);
    bar.set_style(
        indicatif::ProgressStyle::with_template("  {bar:30} {pos}/{len} targets {elapsed}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar
}

/// Drives the devices to one target with a policy (for now the scripted expert), prints the
/// outcome with the paper's metrics and optionally plots the result.
pub fn run(
    env_config: &Path,
    target: &str,
    policy: &str,
    plot_path: Option<&Path>,
    json_out: bool,
) -> anyhow::Result<()> {
    if policy != "scripted" {
        anyhow::bail!("unknown policy `{policy}` (available: scripted)");
    }
    let target: TargetRef = target.parse()?;
    if let Some(p) = plot_path {
        plot::check_format(p).context("--plot")?;
    }
    let mut env = load_env(env_config, None)?;
    let anatomy = env.anatomy().clone();
    let ep = mtnav::scripted::run_episode(&mut env, &target, 0)?;
    let info = ep.info;
    let trail: [Vec<[f64; 2]>; 2] = std::array::from_fn(|d| {
        ep.tips
            .iter()
            .map(|t| anatomy.fluoro.project(&t[d]))
            .collect()
    });
    if json_out {
        outln!("{}", serde_json::to_string_pretty(&info)?)?;
    } else {
        let outcome = if info.success {
            "reached"
        } else if let Some(e) = &info.sim_error {
            e.as_str()
        } else {
            "timeout"
        };
        outln!("target {target} ({policy} policy): {outcome}")?;
        outln!(
            "  steps {}, procedure time {:.1} s, path ratio {:.1} %, remaining path {:.1} mm of {:.1} mm",
            info.steps,
            info.procedure_time_s,
            100.0 * info.path_ratio,
            info.path_length_mm,
            info.initial_path_length_mm,
        )?;
        outln!(
            "  tip force mean {:.3} N, max {:.3} N; whole-wall force max {:.3} N; largest node force {:.3} N",
            info.tip_force_mean_n,
            info.tip_force_max_n,
            info.wall_force_max_n,
            info.max_contact_force_n
        )?;
        outln!(
            "  inserted: guidewire {:.0} mm, catheter {:.0} mm",
            env.sim().inserted(DeviceId::Guidewire),
            env.sim().inserted(DeviceId::Catheter)
        )?;
    }
    if let Some(path) = plot_path {
        let mut scene = Scene::anatomy(&anatomy);
        scene.title = format!("{target}: {policy} policy, {} steps", info.steps);
        // The catheter is drawn wide and first, so the wire inside it stays visible.
        for (d, c, name, width) in [
            (DeviceId::Catheter, colours::CATHETER, "catheter", 6),
            (DeviceId::Guidewire, colours::GUIDEWIRE, "guidewire", 2),
        ] {
            scene.lines.push(Line {
                points: trail[d.index()].clone(),
                colour: lighten(c),
                width_px: 1,
                label: Some(format!("{name} tip path")),
            });
            scene.lines.push(Line {
                points: env
                    .sim()
                    .device_points(d)
                    .iter()
                    .map(|p| anatomy.fluoro.project(p))
                    .collect(),
                colour: c,
                width_px: width,
                label: Some(format!("{name} (final)")),
            });
        }
        scene.markers.push(Markers {
            points: vec![anatomy.fluoro.project(&env.target_point())],
            colour: colours::TEST,
            size_px: 6,
            shape: Shape::Cross,
            label: Some("target".into()),
        });
        plot::save(&scene, path, 1100)
            .with_context(|| format!("writing the plot {}", path.display()))?;
        if !json_out {
            outln!("wrote {}", path.display())?;
        }
    }
    Ok(())
}

fn lighten(c: plot::Rgb) -> plot::Rgb {
    let l = |v: u8| (v as u16 + (255 - v as u16) / 2) as u8;
    (l(c.0), l(c.1), l(c.2))
}
