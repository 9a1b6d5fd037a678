//! The navigation environment: observation layout and range, memory, determinism, targets,
//! the dense reward R1, termination, truncation and error handling.

mod common;

use std::path::Path;
use std::sync::{Arc, Mutex, OnceLock};

use mtnav::anatomy::{Anatomy, Split, Vec3};
use mtnav::env::{
    ACT_DIM, DenseReward, EnvConfig, EnvError, MtEnv, Reward, RewardContext, TargetRef, Tracking,
    draw_target, list_targets,
};
use mtnav::lumen::Lumen;
use mtnav::rl::Env;
use mtnav::sim::{DeviceConfig, DeviceId, SimConfig};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

/// kcl-mt with the shipped config, built once; tests clone it (cheap: geometry is shared).
fn kcl(tracking: Tracking) -> MtEnv {
    static ENV: OnceLock<Mutex<MtEnv>> = OnceLock::new();
    let base = ENV
        .get_or_init(|| Mutex::new(MtEnv::load(Path::new("configs/env.toml")).expect("loads")))
        .lock()
        .unwrap()
        .clone();
    if base.config().tracking == tracking {
        return base;
    }
    let cfg = EnvConfig {
        tracking,
        ..base.config().clone()
    };
    with_config(&base, cfg)
}

/// `base`'s anatomy, devices and simulator with another env config.
fn with_config(base: &MtEnv, cfg: EnvConfig) -> MtEnv {
    let sim = base.sim();
    MtEnv::new(
        cfg,
        base.anatomy().clone(),
        base.lumen().clone(),
        sim.device(DeviceId::Guidewire).clone(),
        sim.device(DeviceId::Catheter).clone(),
        sim.config().clone(),
    )
    .unwrap()
}

/// A straight 300 mm tube along +z (radius 3 mm), inserted at the origin, with targets at
/// arc 30, 86.7, 143.3 and 200 mm (train: 30 and 143.3).
fn tube_env(max_steps: usize) -> MtEnv {
    let a = common::tube_with_targets(3.0, 30.0, 200.0);
    let lumen = Arc::new(Lumen::new(&a));
    let env_cfg = EnvConfig {
        max_steps,
        ..EnvConfig::default()
    };
    MtEnv::new(
        env_cfg,
        Arc::new(a),
        lumen,
        DeviceConfig::load(Path::new("configs/devices/guidewire.toml")).unwrap(),
        DeviceConfig::load(Path::new("configs/devices/catheter.toml")).unwrap(),
        SimConfig::load(Path::new("configs/sim.toml")).unwrap(),
    )
    .unwrap()
}

fn random_action(rng: &mut StdRng) -> [f64; ACT_DIM] {
    [0; ACT_DIM].map(|_| rng.random_range(-1.0..=1.0))
}

/// R1's path length by hand: the anatomy's own snap and a fresh distance field.
fn path_length_by_hand(a: &Anatomy, target: &TargetRef, p: &Vec3) -> f64 {
    let (_, t) = target.resolve(a).unwrap();
    a.distance_field(t.pos).path_length(&a.branches, &a.snap(p))
}

#[test]
fn shipped_config_has_the_paper_defaults() {
    let cfg = EnvConfig::load(Path::new("configs/env.toml")).unwrap();
    assert_eq!(cfg.tracking, Tracking::Single);
    assert_eq!(cfg.max_steps, 400);
    assert_eq!(cfg.target_threshold_mm, 5.0);
    assert_eq!(cfg.tracking_points, 3);
    assert_eq!(cfg.tracking_spacing_mm, 2.0);
    assert_eq!(cfg.start_rotation_deg, 0.0);
    assert_eq!(cfg.anatomy, Path::new("configs/anatomy/kcl-mt.toml"));
    assert!(cfg.sim.exists() && cfg.guidewire.exists() && cfg.catheter.exists());
}

#[test]
fn config_errors_name_the_file_and_the_field() {
    let p = Path::new("my-env.toml");
    let e = EnvConfig::parse(p, "max_step = 10\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("my-env.toml") && e.contains("max_step"), "{e}");
    let e = EnvConfig::parse(p, "tracking = \"dual\"\nmax_steps = \"many\"\n")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("my-env.toml") && e.contains("line 2") && e.contains("max_steps"),
        "{e}"
    );
    let e = EnvConfig::parse(p, "tracking = \"triple\"\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("tracking") && e.contains("triple"), "{e}");
    let e = EnvConfig::parse(p, "max_steps = 0\n").unwrap_err();
    assert!(
        matches!(&e, EnvError::Field { field, .. } if field == "max_steps"),
        "{e}"
    );
    let e = EnvConfig::parse(p, "target_threshold_mm = -1.0\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("target_threshold_mm"), "{e}");
    let e = EnvConfig::load(Path::new("configs/no-such-env.toml"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("no-such-env.toml"), "{e}");
}

#[test]
fn target_refs_parse_resolve_and_list() {
    let a = kcl(Tracking::Single).anatomy().clone();
    let t: TargetRef = "lica:test:0".parse().unwrap();
    assert_eq!(t, TargetRef::new("lica", Split::Test, 0));
    assert_eq!(t.to_string(), "lica:test:0");
    let (region, target) = t.resolve(&a).unwrap();
    assert_eq!(region.name, "lica");
    // Index 0 of the test split is region point 1 (points 1, 4, 7, ... are held out).
    assert_eq!((target.index, target.split), (1, Split::Test));
    let t: TargetRef = "rica:train:19".parse().unwrap();
    assert_eq!(t.resolve(&a).unwrap().1.index, 29);

    for (bad, needle) in [
        ("lica:test", "region:split:index"),
        ("lica:test:0:1", "region:split:index"),
        ("lica:val:0", "unknown split `val`"),
        ("lica:test:-1", "`-1`"),
        ("lica:test:x", "`x`"),
        (":test:0", "empty region"),
    ] {
        let e = bad.parse::<TargetRef>().unwrap_err().to_string();
        assert!(e.contains(bad) && e.contains(needle), "{bad}: {e}");
    }
    let e = "lica:test:10"
        .parse::<TargetRef>()
        .unwrap()
        .resolve(&a)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("out of range") && e.contains("10 test targets"),
        "{e}"
    );
    let e = "basilar:train:0"
        .parse::<TargetRef>()
        .unwrap()
        .resolve(&a)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("no region `basilar`") && e.contains("lica"),
        "{e}"
    );

    let train = list_targets(&a, Split::Train);
    let test = list_targets(&a, Split::Test);
    assert_eq!((train.len(), test.len()), (40, 20));
    assert!(
        train
            .iter()
            .all(|t| t.resolve(&a).unwrap().1.split == Split::Train)
    );
    assert!(
        test.iter()
            .all(|t| t.resolve(&a).unwrap().1.split == Split::Test)
    );
}

#[test]
fn seeded_draws_cover_both_sides_of_the_training_split() {
    let a = kcl(Tracking::Single).anatomy().clone();
    let draws: Vec<TargetRef> = (0..40)
        .map(|s| draw_target(&a, Split::Train, s).unwrap())
        .collect();
    assert_eq!(draw_target(&a, Split::Train, 7), Some(draws[7].clone()));
    assert!(draws.iter().all(|t| t.split == Split::Train));
    assert!(draws.iter().any(|t| t.region == "lica") && draws.iter().any(|t| t.region == "rica"));
    let distinct: std::collections::BTreeSet<String> =
        draws.iter().map(|t| t.to_string()).collect();
    assert!(
        distinct.len() > 15,
        "seeds give varied targets: {distinct:?}"
    );
}

#[test]
fn obs_dims_and_every_value_in_range() {
    for (tracking, dim) in [(Tracking::Single, 18), (Tracking::Dual, 30)] {
        let mut env = kcl(tracking);
        assert_eq!((env.obs_dim(), env.act_dim()), (dim, 4));
        assert_eq!(env.layout().dim(), dim);
        let mut rng = StdRng::seed_from_u64(5);
        let obs = env.reset(11);
        assert_eq!(obs.len(), dim);
        let mut all = vec![obs];
        for _ in 0..25 {
            // Mostly forward so the devices leave the insertion point.
            let mut a = random_action(&mut rng);
            a[0] = 0.5 + 0.5 * a[0];
            a[2] = 0.5 + 0.5 * a[2];
            let t = env.step_checked(&a).unwrap();
            assert!(!t.truncated && t.info.sim_error.is_none());
            all.push(t.obs.iter().map(|&x| x as f32).collect());
        }
        for o in &all {
            assert_eq!(o.len(), dim);
            assert!(
                o.iter().all(|x| x.is_finite() && (-1.0..=1.0).contains(x)),
                "{o:?}"
            );
        }
        // The tracking points are inside the image extent, not pinned to its edge.
        let cur = &all.last().unwrap()[env.layout().current()];
        assert!(cur.iter().all(|x| x.abs() < 0.999), "{cur:?}");
    }
}

#[test]
fn memory_previous_equals_current_at_reset_then_shifts_by_one_step() {
    let mut env = kcl(Tracking::Dual);
    let l = env.layout().clone();
    let target: TargetRef = "rica:train:4".parse().unwrap();
    let o0 = env.reset_to(&target, 3).unwrap();
    assert_eq!(o0[l.current()], o0[l.previous()]);
    assert_eq!(o0[l.action()], [0.0; 4]);
    let tp = env.target_point();
    let expect = env.normaliser().apply(env.anatomy().fluoro.project(&tp));
    assert_eq!(o0[l.target()], expect);
    // The tip point of the guidewire is the simulator's tip, normalised.
    let tip = env.sim().tip(mtnav::sim::DeviceId::Guidewire);
    let n = env.normaliser().apply(env.anatomy().fluoro.project(&tip));
    assert_eq!(o0[l.device(0, false)][..2], n);

    let a = [1.0, 0.25, 0.5, -0.5];
    let o1 = env.step_checked(&a).unwrap().obs;
    assert_eq!(o1[l.previous()], o0[l.current()]);
    assert_eq!(o1[l.action()], a);
    assert_eq!(o1[l.target()], o0[l.target()]);
    assert_ne!(
        o1[l.current()],
        o0[l.current()],
        "pushing moves the tracked points"
    );
    let o2 = env.step_checked(&[2.0, -3.0, 0.0, 0.0]).unwrap().obs;
    assert_eq!(o2[l.previous()], o1[l.current()]);
    assert_eq!(
        o2[l.action()],
        [1.0, -1.0, 0.0, 0.0],
        "the action is clamped to [-1, 1]"
    );
}

#[test]
fn same_seed_gives_same_target_and_bit_identical_obs() {
    let base = kcl(Tracking::Dual);
    let run = |seed: u64| {
        let mut env = base.clone();
        let mut rng = StdRng::seed_from_u64(99);
        let mut out = vec![env.reset(seed)];
        let target = env.target().clone();
        let mut rewards = Vec::new();
        for _ in 0..20 {
            let a: Vec<f32> = (0..4).map(|_| rng.random_range(-0.2f32..=1.0)).collect();
            let s = env.step(&a);
            out.push(s.obs);
            rewards.push(s.reward.to_bits());
        }
        (target, out, rewards)
    };
    let (t1, o1, r1) = run(42);
    let (t2, o2, r2) = run(42);
    assert_eq!(t1, t2);
    let bits =
        |o: &Vec<Vec<f32>>| -> Vec<u32> { o.iter().flatten().map(|x| x.to_bits()).collect() };
    assert_eq!(bits(&o1), bits(&o2));
    assert_eq!(r1, r2);
    // Clones are independent: the base env was never stepped.
    assert_eq!(base.info().steps, 0);
    assert!(Arc::ptr_eq(base.anatomy(), &base.clone().anatomy().clone()));
    // A different seed draws a different target (seeds 42 and 43 differ in kcl-mt).
    let (t3, _, _) = run(43);
    assert_ne!(t1, t3);
}

#[test]
fn perturbed_starts_turn_the_devices_by_seed_within_the_bound() {
    let base = kcl(Tracking::Dual);
    let target = TargetRef::new("lica", Split::Test, 0);
    // The shipped config: every seed starts the same (the paper's fixed start).
    let tip = |env: &mut MtEnv, seed: u64| {
        env.reset_to(&target, seed).unwrap();
        (
            env.sim().rotation(DeviceId::Guidewire),
            env.info().guidewire_tip,
        )
    };
    let mut env = base.clone();
    assert_eq!(tip(&mut env, 1), tip(&mut env, 2));
    assert_eq!(tip(&mut env, 1).0, 0.0);
    let cfg = EnvConfig {
        start_rotation_deg: 90.0,
        ..base.config().clone()
    };
    let mut env = with_config(&base, cfg);
    let (r1, p1) = tip(&mut env, 1);
    let (r2, p2) = tip(&mut env, 2);
    assert_eq!(tip(&mut env, 1), (r1, p1), "same seed, same start");
    assert_ne!(r1, r2);
    // The J tip starts in another bending plane: its tip is elsewhere.
    let d = (Vec3::from(p1) - Vec3::from(p2)).norm();
    assert!(d > 0.1, "tips {d:.3} mm apart");
    let angles: Vec<f64> = (0..200)
        .flat_map(|s| mtnav::env::start_rotation(90.0, s))
        .collect();
    let max = angles.iter().fold(0.0f64, |m, a| m.max(a.abs()));
    assert!(
        max <= 90f64.to_radians() && max > 80f64.to_radians(),
        "{max}"
    );
    let mean = angles.iter().sum::<f64>() / angles.len() as f64;
    assert!(mean.abs() < 0.15, "mean {mean}");
    assert_eq!(mtnav::env::start_rotation(0.0, 7), [0.0; 2]);
    let e = EnvConfig::parse(Path::new("e.toml"), "start_rotation_deg = 200.0\n")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("e.toml") && e.contains("start_rotation_deg"),
        "{e}"
    );
}

#[test]
fn the_guidewire_part_of_a_dual_observation_is_the_single_observation() {
    let (mut dual, mut single) = (kcl(Tracking::Dual), kcl(Tracking::Single));
    let target: TargetRef = "lica:train:3".parse().unwrap();
    let mut od = dual.reset_to(&target, 7).unwrap();
    let mut os = single.reset_to(&target, 7).unwrap();
    let (ld, ls) = (dual.layout().clone(), single.layout().clone());
    assert!(ld.covers(&ls) && !ls.covers(&ld));
    assert_eq!(ls.project(&os, &ld), None);
    let mut rng = StdRng::seed_from_u64(5);
    for _ in 0..15 {
        assert_eq!(ld.project(&od, &ls).unwrap(), os);
        assert_eq!(ls.project(&os, &ls).unwrap(), os);
        let a = random_action(&mut rng);
        od = dual.step_checked(&a).unwrap().obs;
        os = single.step_checked(&a).unwrap().obs;
    }
    // The catheter values are what the projection drops, and they moved.
    assert_ne!(od[ld.device(1, false)], od[ld.device(1, true)]);
}

#[test]
fn dense_reward_equals_r1_by_hand() {
    let mut env = kcl(Tracking::Single);
    let target: TargetRef = "lica:train:3".parse().unwrap();
    env.reset_to(&target, 0).unwrap();
    let a = env.anatomy().clone();
    let gw = mtnav::sim::DeviceId::Guidewire;
    let mut before = path_length_by_hand(&a, &target, &env.sim().tip(gw));
    assert!((env.info().initial_path_length_mm - before).abs() < 1e-9);
    let mut saw_decrease = false;
    for k in 0..6 {
        let action = if k < 5 {
            [1.0, 0.0, 1.0, 0.0]
        } else {
            [-1.0, 0.3, 0.0, 0.0]
        };
        let t = env.step_checked(&action).unwrap();
        let after = path_length_by_hand(&a, &target, &env.sim().tip(gw));
        let r1 = -0.005 - 0.001 * (after - before);
        assert!(
            (t.reward - r1).abs() < 1e-12,
            "step {k}: {} vs {r1}",
            t.reward
        );
        assert!((t.info.path_length_mm - after).abs() < 1e-9);
        let ratio = 1.0 - after / t.info.initial_path_length_mm;
        assert!((t.info.path_ratio - ratio).abs() < 1e-12);
        saw_decrease |= after < before - 1.0;
        before = after;
    }
    assert!(
        saw_decrease,
        "pushing shortens the path, so Δpathlength is exercised"
    );
}

#[test]
fn reaching_the_target_terminates_with_success_and_bonus() {
    let mut env = tube_env(400);
    let target: TargetRef = "tube:train:0".parse().unwrap(); // arc 30 mm
    env.reset_to(&target, 0).unwrap();
    assert!((env.target_point() - Vec3::new(0.0, 0.0, 30.0)).norm() < 1e-9);
    let a = env.anatomy().clone();
    let gw = mtnav::sim::DeviceId::Guidewire;
    let mut before = path_length_by_hand(&a, &target, &env.sim().tip(gw));
    let mut last = None;
    for _ in 0..10 {
        let t = env.step_checked(&[1.0, 0.0, 0.0, 0.0]).unwrap();
        let tip = env.sim().tip(gw);
        let after = path_length_by_hand(&a, &target, &tip);
        let near = (tip - env.target_point()).norm() <= 5.0;
        assert_eq!(t.terminated, near);
        let r1 = -0.005 - 0.001 * (after - before) + if near { 1.0 } else { 0.0 };
        assert!((t.reward - r1).abs() < 1e-12, "{} vs {r1}", t.reward);
        before = after;
        if t.terminated {
            last = Some(t);
            break;
        }
    }
    let t = last.expect("pushing 5.3 mm per step reaches a target 20 mm ahead");
    assert!(t.reward > 0.9, "the +1 bonus: {}", t.reward);
    assert!(t.info.success && !t.truncated && t.info.sim_error.is_none());
    assert!((t.info.procedure_time_s - t.info.steps as f64 / 7.5).abs() < 1e-12);
    assert!(t.info.path_ratio > 0.6, "{}", t.info.path_ratio);
    assert!(t.info.max_contact_force_n >= 0.0 && t.info.max_contact_force_n.is_finite());
    assert!((Vec3::from(t.info.guidewire_tip) - env.sim().tip(gw)).norm() < 1e-12);
    assert!(env.is_done());
    assert!(matches!(
        env.step_checked(&[0.0; 4]),
        Err(EnvError::EpisodeOver)
    ));
    let json = serde_json::to_string(&t.info).unwrap();
    assert!(
        json.contains("\"success\":true") && json.contains("\"sim_error\":null"),
        "{json}"
    );
}

#[test]
fn max_steps_truncates() {
    let mut env = tube_env(3);
    env.reset(0);
    for k in 1..=3 {
        let t = env.step_checked(&[0.0, 0.5, 0.0, 0.0]).unwrap();
        assert_eq!(t.truncated, k == 3, "step {k}");
        assert!(!t.terminated && t.info.sim_error.is_none());
        assert_eq!(t.info.steps, k);
    }
    assert!(env.is_done());
    // A new episode starts afresh.
    env.reset(1);
    assert!(!env.is_done());
    assert_eq!(env.info().steps, 0);
    assert!(!env.step_checked(&[0.0; 4]).unwrap().truncated);
}

#[test]
fn non_finite_action_is_an_error_or_a_truncation_never_a_panic() {
    let mut env = tube_env(400);
    let o0 = env.reset(0);
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let e = env.step_checked(&[0.0, 0.0, bad, 0.0]).unwrap_err();
        assert!(matches!(e, EnvError::NonFiniteAction(_)), "{e}");
    }
    // The rich API leaves the episode untouched.
    assert_eq!(env.info().steps, 0);
    assert!(!env.is_done());
    let time = env.sim().time();
    // Through rl::Env: truncation with sim_error, the last valid observation, reward 0.
    let s = env.step(&[f32::NAN, 0.0, 0.0, 0.0]);
    assert!(s.truncated && !s.terminated);
    assert_eq!(s.reward, 0.0);
    assert_eq!(s.obs, o0);
    assert_eq!(env.sim().time(), time, "the simulator was not stepped");
    let msg = env.info().sim_error.clone().expect("sim_error is set");
    assert!(msg.contains("not finite"), "{msg}");
    // Wrong action length through rl::Env as well.
    env.reset(0);
    assert!(env.info().sim_error.is_none());
    let s = env.step(&[0.0, 0.0, 0.0]);
    assert!(s.truncated);
    assert!(
        env.info()
            .sim_error
            .as_deref()
            .unwrap()
            .contains("3 values")
    );
}

/// A reward that counts resets and steps: rewards plug in through the trait.
#[derive(Clone, Default)]
struct Counting {
    resets: usize,
    steps: usize,
}

impl Reward for Counting {
    fn reset(&mut self, ctx: &RewardContext) {
        assert_eq!(ctx.obs_before, ctx.obs_after);
        assert_eq!(ctx.step, 0);
        self.resets += 1;
        self.steps = 0;
    }
    fn reward(&mut self, ctx: &RewardContext) -> f64 {
        self.steps += 1;
        assert_eq!(ctx.step, self.steps);
        assert_eq!(ctx.region.name, ctx.target.region);
        let dense = DenseReward::default().reward(ctx);
        100.0 * self.resets as f64 + self.steps as f64 + 0.0 * dense
    }
}

#[test]
fn rewards_plug_in_through_the_trait() {
    fn assert_send<T: Send>() {}
    assert_send::<MtEnv>();
    let mut env = tube_env(400).with_reward(Box::new(Counting::default()));
    env.reset(0);
    assert_eq!(env.step(&[0.0; 4]).reward, 101.0);
    assert_eq!(env.step(&[0.0; 4]).reward, 102.0);
    let mut copy = env.clone();
    assert_eq!(
        copy.step(&[0.0; 4]).reward,
        103.0,
        "the clone carries the reward state"
    );
    env.reset(1);
    assert_eq!(env.step(&[0.0; 4]).reward, 201.0);
}

/// Throughput with random actions on one thread (not a test: run with `--ignored`).
#[test]
#[ignore]
fn bench_random_steps() {
    for tracking in [Tracking::Single, Tracking::Dual] {
        let mut env = kcl(tracking);
        let mut rng = StdRng::seed_from_u64(1);
        let (mut n, mut errors, mut episodes) = (0usize, 0usize, 0usize);
        let start = std::time::Instant::now();
        while n < 4000 {
            env.reset(episodes as u64);
            episodes += 1;
            loop {
                let a: Vec<f32> = (0..4).map(|_| rng.random_range(-1.0f32..=1.0)).collect();
                let s = env.step(&a);
                n += 1;
                if s.terminated || s.truncated {
                    errors += env.info().sim_error.is_some() as usize;
                    break;
                }
            }
        }
        let dt = start.elapsed().as_secs_f64();
        // The simulator alone on the same kind of actions, for the env's overhead.
        let mut sim = env.sim().clone();
        sim.reset();
        let limits = [40.0, std::f64::consts::PI];
        let sim_start = std::time::Instant::now();
        for k in 0..n {
            if k % 400 == 0 {
                sim.reset();
            }
            let act = [0, 1].map(|_| mtnav::sim::Actuation {
                translation_mm_s: rng.random_range(-1.0..=1.0) * limits[0],
                rotation_rad_s: rng.random_range(-1.0..=1.0) * limits[1],
            });
            let _ = sim.step(act);
        }
        let sim_dt = sim_start.elapsed().as_secs_f64();
        println!(
            "{tracking}: {n} steps, {episodes} episodes, {errors} sim errors, {:.0} env steps/s, \
             simulator alone {:.0} steps/s",
            n as f64 / dt,
            n as f64 / sim_dt
        );
    }
}
