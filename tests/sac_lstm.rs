//! SAC mechanics: LSTM embedder updates, embedder trained through Q1 only, determinism,
//! policy / checkpoint save-load.

use mtnav::nn::Module;
use mtnav::rl::{
    Control, EmbedderKind, Env, EpisodeReplay, Pendulum, PolicyModel, Sac, SacConfig, SeqBatch,
    train,
};
use rand::SeedableRng;
use rand::rngs::StdRng;

mod common;
use common::TestDir;

fn small_lstm_cfg() -> SacConfig {
    SacConfig {
        total_steps: 600,
        heatup_steps: 300,
        hidden: vec![32, 32],
        embedder: EmbedderKind::Lstm,
        embedder_size: 16,
        batch_size: 8,
        seq_len: 4,
        burn_in: 4,
        eval_every: 0,
        ..SacConfig::default()
    }
}

fn filled_replay(no_vel: bool) -> EpisodeReplay {
    let mut env = if no_vel {
        Pendulum::no_velocity()
    } else {
        Pendulum::new()
    };
    let mut rp = EpisodeReplay::new(env.obs_dim(), 1, 10_000);
    for e in 0..3u64 {
        rp.start_episode(&env.reset(e));
        for i in 0..200 {
            let a = [((i as f32) * 0.37).sin()];
            let st = env.step(&a);
            rp.push(&a, st.reward as f32, &st.obs, st.terminated, st.truncated);
        }
    }
    rp
}

fn flat(m: &dyn Module) -> Vec<f32> {
    m.params().iter().flat_map(|p| p.to_flat()).collect()
}

#[test]
fn lstm_sac_trains_and_is_deterministic() {
    let cfg = small_lstm_cfg();
    let run = || {
        let mut env = Pendulum::no_velocity();
        let mut agent = Sac::new(&cfg, env.obs_dim(), env.act_dim());
        let mut last = None;
        train(&mut agent, &mut env, |_, p| {
            last = p.losses;
            Control::Continue
        });
        (agent, last.expect("updates ran"))
    };
    let (a1, l1) = run();
    let (a2, l2) = run();
    assert_eq!(l1, l2, "same seed, same losses bit for bit");
    assert_eq!(flat(&a1.embedder), flat(&a2.embedder));
    for v in [l1.q1_loss, l1.q2_loss, l1.policy_loss, l1.alpha, l1.entropy] {
        assert!(v.is_finite());
    }
    assert_eq!(a1.updates, 301);
}

/// Perturbing Q2 (not its target) must not change the embedder after an update: the
/// embedder only receives gradient through the Q1 loss (Q2 and the policy read it detached).
#[test]
fn embedder_is_updated_only_through_q1() {
    let cfg = small_lstm_cfg();
    let rp = filled_replay(true);
    let mut batch = SeqBatch::new();
    rp.sample(
        cfg.batch_size,
        cfg.seq_len,
        cfg.burn_in,
        &mut StdRng::seed_from_u64(3),
        &mut batch,
    );

    let mut base = Sac::new(&cfg, 2, 1);
    let mut perturbed = base.clone();
    for p in perturbed.q2.params_mut() {
        for j in 0..p.value.ncols() {
            for v in p.value.col_as_slice_mut(j) {
                *v = 2.0 * *v + 0.1;
            }
        }
    }
    let emb0 = flat(&base.embedder);
    let lb = base.update(&batch);
    let lp = perturbed.update(&batch);
    assert_ne!(lb.q2_loss, lp.q2_loss, "the perturbation matters for Q2");
    assert_eq!(lb.q1_loss, lp.q1_loss);
    assert_ne!(flat(&base.embedder), emb0, "the embedder was trained");
    assert_eq!(
        flat(&base.embedder),
        flat(&perturbed.embedder),
        "Q2 must not train the embedder"
    );

    // And changing Q1 does change the embedder update.
    let mut q1p = Sac::new(&cfg, 2, 1);
    for p in q1p.q1.params_mut() {
        p.value[(0, 0)] += 0.5;
    }
    q1p.update(&batch);
    assert_ne!(flat(&q1p.embedder), flat(&base.embedder));
}

#[test]
fn policy_and_checkpoint_round_trip() {
    let dir = TestDir::new("sac-io");
    let cfg = small_lstm_cfg();
    let rp = filled_replay(true);
    let mut agent = Sac::new(&cfg, 2, 1);
    let mut batch = SeqBatch::new();
    let mut rng = StdRng::seed_from_u64(4);
    for _ in 0..3 {
        rp.sample(
            cfg.batch_size,
            cfg.seq_len,
            cfg.burn_in,
            &mut rng,
            &mut batch,
        );
        agent.update(&batch);
    }
    let ppath = dir.join("policy.safetensors");
    agent.save_policy(&ppath).expect("save policy");
    let model = PolicyModel::load(&ppath).expect("load policy");
    // Same deterministic actions over an episode prefix (recurrent state included).
    let mut env = Pendulum::no_velocity();
    let mut obs = env.reset(7);
    let (mut s1, mut s2) = (agent.initial_state(), model.initial_state());
    for _ in 0..20 {
        let a1 = agent.act(&obs, &mut s1, true, &mut rng);
        let a2 = model.act(&obs, &mut s2, true, &mut rng);
        assert_eq!(a1, a2);
        assert!(a1[0].abs() <= 1.0);
        obs = env.step(&a1).obs;
    }

    let cpath = dir.join("ckpt.safetensors");
    agent.save_checkpoint(&cpath).expect("save ckpt");
    let mut fresh = Sac::new(
        &SacConfig {
            seed: 99,
            ..cfg.clone()
        },
        2,
        1,
    );
    let moments = fresh
        .load_checkpoint(&cpath, agent.updates)
        .expect("load ckpt");
    assert!(moments, "the checkpoint carries Adam's moments");
    assert_eq!(flat(&fresh.q1_target), flat(&agent.q1_target));
    assert_eq!(flat(&fresh.embedder), flat(&agent.embedder));
    assert_eq!(fresh.alpha(), agent.alpha());

    // The restored agent makes the same next updates as the original (Adam's moments and
    // step count restored; the update noise re-seeded alike), bit for bit.
    agent.reseed_updates(11);
    fresh.reseed_updates(11);
    for _ in 0..3 {
        rp.sample(
            cfg.batch_size,
            cfg.seq_len,
            cfg.burn_in,
            &mut rng,
            &mut batch,
        );
        assert_eq!(agent.update(&batch), fresh.update(&batch));
    }
    assert_eq!(flat(&fresh.q1), flat(&agent.q1));
    assert_eq!(flat(&fresh.policy), flat(&agent.policy));
    assert_eq!(flat(&fresh.embedder), flat(&agent.embedder));

    // A checkpoint for a different architecture is refused with the file named.
    let mut other = Sac::new(
        &SacConfig {
            hidden: vec![16],
            ..cfg.clone()
        },
        2,
        1,
    );
    let err = other.load_checkpoint(&cpath, 0).expect_err("mismatch");
    assert!(err.to_string().contains("ckpt.json"), "{err}");
}

#[test]
fn dense_embedder_option_runs() {
    let cfg = SacConfig {
        embedder: EmbedderKind::Mlp,
        embedder_size: 16,
        ..small_lstm_cfg()
    };
    let mut env = Pendulum::new();
    let mut agent = Sac::new(&cfg, env.obs_dim(), env.act_dim());
    let before = flat(&agent.embedder);
    train(&mut agent, &mut env, |_, _| Control::Continue);
    assert_ne!(flat(&agent.embedder), before);
}

/// Deterministic-action error against `target` along a fresh Pendulum episode.
fn bc_error(agent: &Sac, target: f32) -> f32 {
    let mut env = Pendulum::no_velocity();
    let mut rng = StdRng::seed_from_u64(0);
    let mut obs = env.reset(11);
    let mut st = agent.initial_state();
    let mut err = 0.0;
    for _ in 0..50 {
        let a = agent.act(&obs, &mut st, true, &mut rng);
        err += (a[0] - target).abs() / 50.0;
        obs = env.step(&[target]).obs;
    }
    err
}

#[test]
fn behaviour_cloning_pulls_the_policy_to_the_demonstrated_actions() {
    // Demonstrations: a constant action 0.6; online data: a sinusoidal action.
    let online = filled_replay(true);
    let mut env = Pendulum::no_velocity();
    let mut demo = EpisodeReplay::new(env.obs_dim(), 1, 10_000);
    for e in 0..3u64 {
        demo.start_episode(&env.reset(100 + e));
        for _ in 0..200 {
            let st = env.step(&[0.6]);
            demo.push(
                &[0.6],
                st.reward as f32,
                &st.obs,
                st.terminated,
                st.truncated,
            );
        }
    }
    let train_with = |bc_weight: f32| {
        let cfg = SacConfig {
            bc_weight,
            ..small_lstm_cfg()
        };
        let mut agent = Sac::new(&cfg, 2, 1);
        let mut batch = SeqBatch::new();
        let mut rng = StdRng::seed_from_u64(5);
        let mut bc_loss = f32::NAN;
        for _ in 0..300 {
            online.sample_with(&demo, 4, 8, cfg.seq_len, cfg.burn_in, &mut rng, &mut batch);
            bc_loss = agent.update(&batch).bc_loss;
        }
        (bc_error(&agent, 0.6), bc_loss)
    };
    let (plain, plain_loss) = train_with(0.0);
    let (cloned, cloned_loss) = train_with(1.0);
    assert_eq!(plain_loss, 0.0, "no BC loss without bc_weight");
    assert!(
        cloned_loss > 0.0 && cloned_loss < 0.05,
        "BC loss {cloned_loss}"
    );
    assert!(
        cloned < 0.2 && cloned < 0.5 * plain,
        "BC should imitate the demonstrations: |a - 0.6| = {cloned} with BC, {plain} without"
    );
}

/// The averaged acting networks (`polyak_policy_tau`): off at 0, the online networks at 1,
/// a lagging average in between (evaluation acts with it), carried by the checkpoint; a
/// checkpoint without them starts the average at the online networks.
#[test]
fn polyak_averaged_policy_lags_the_online_one_and_is_checkpointed() {
    let dir = TestDir::new("sac-ema");
    let rp = filled_replay(true);
    let mut rng = StdRng::seed_from_u64(5);
    let mut batch = SeqBatch::new();
    let with = |r: f32| SacConfig {
        polyak_policy_tau: r,
        ..small_lstm_cfg()
    };
    let (mut off, mut one, mut ema) = (
        Sac::new(&with(0.0), 2, 1),
        Sac::new(&with(1.0), 2, 1),
        Sac::new(&with(0.05), 2, 1),
    );
    assert!(off.averaged.is_none());
    for _ in 0..4 {
        rp.sample(8, 4, 4, &mut rng, &mut batch);
        let l = off.update(&batch);
        // The average does not touch training: same losses with and without it.
        assert_eq!(l, one.update(&batch));
        assert_eq!(l, ema.update(&batch));
    }
    let avg = |s: &Sac| {
        let a = s.averaged.as_ref().expect("averaged policy on");
        (flat(&a.embedder), flat(&a.policy))
    };
    assert_eq!(flat(&one.policy), flat(&off.policy));
    assert_eq!(
        avg(&one),
        (flat(&one.embedder), flat(&one.policy)),
        "tau 1 = online"
    );
    let (e, p) = avg(&ema);
    assert_ne!(p, flat(&ema.policy), "the average lags the online policy");
    assert_ne!(e, flat(&ema.embedder), "and the online embedder");
    let init = Sac::new(&with(0.05), 2, 1);
    assert_ne!(p, flat(&init.policy), "and moved from the initial one");
    // Evaluation acts with the average; exploration (`act`) with the online networks.
    assert_eq!(flat(&ema.eval_policy().policy), p);
    assert_eq!(flat(&ema.online_policy().policy), flat(&ema.policy));
    assert_eq!(flat(&off.eval_policy().policy), flat(&off.policy));

    // Checkpointed: a fresh agent restores the average bit for bit ...
    let cpath = dir.join("ema.safetensors");
    ema.save_checkpoint(&cpath).expect("save");
    let mut fresh = Sac::new(&with(0.05), 2, 1);
    fresh.load_checkpoint(&cpath, ema.updates).expect("load");
    assert_eq!(avg(&fresh), avg(&ema));
    // ... and a checkpoint without it (tau 0) starts the average at the online networks.
    let opath = dir.join("plain.safetensors");
    off.save_checkpoint(&opath).expect("save");
    let mut from_plain = Sac::new(&with(0.05), 2, 1);
    assert!(
        from_plain
            .load_checkpoint(&opath, off.updates)
            .expect("load")
    );
    assert_eq!(avg(&from_plain), (flat(&off.embedder), flat(&off.policy)));
}

/// `alpha_max` caps the entropy temperature: with a target entropy far above the policy's,
/// the automatic temperature climbs; capped it stops at the cap, and the cap changes nothing
/// while α stays below it.
#[test]
fn alpha_max_caps_the_temperature() {
    let rp = filled_replay(true);
    let with = |cap: f32| SacConfig {
        target_entropy: Some(10.0),
        alpha_lr: 0.05,
        init_alpha: 0.2,
        alpha_max: cap,
        ..small_lstm_cfg()
    };
    let run = |cap: f32, updates: usize| {
        let mut agent = Sac::new(&with(cap), 2, 1);
        let mut rng = StdRng::seed_from_u64(9);
        let mut batch = SeqBatch::new();
        let mut alphas = Vec::new();
        for _ in 0..updates {
            rp.sample(8, 4, 4, &mut rng, &mut batch);
            alphas.push(agent.update(&batch).alpha);
        }
        alphas
    };
    let free = run(0.0, 30);
    let capped = run(0.3, 30);
    assert!(
        *free.last().unwrap() > 0.5,
        "alpha should climb: {:?}",
        free
    );
    assert!(
        capped.iter().all(|&a| a <= 0.3 * (1.0 + 1e-6)),
        "{capped:?}"
    );
    assert!((capped.last().unwrap() - 0.3).abs() < 1e-6, "{capped:?}");
    // Identical while both are below the cap.
    let k = free
        .iter()
        .position(|&a| a > 0.3)
        .expect("free alpha passes the cap");
    assert!(k > 0);
    assert_eq!(free[..k], capped[..k]);
}
