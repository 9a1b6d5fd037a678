//! Measurements behind `mtnav bench nn` and the Pendulum learning-curve example.
//! Timings are wall clock, single thread (`Par::Seq`), release build.

use std::time::Instant;

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use serde::Serialize;

use super::config::{EmbedderKind, SacConfig};
use super::env::Env;
use super::pendulum::Pendulum;
use super::replay::{EpisodeReplay, SeqBatch};
use super::sac::Sac;
use super::train::{Control, evaluate, train};

/// The LSTM benchmark setting: 32 windows × (8 burn-in + 8 trained + 1) steps, LSTM 64,
/// heads [256, 256] → 256 trained transitions per update, as the MLP case.
pub fn lstm_bench_config(base: &SacConfig) -> SacConfig {
    SacConfig {
        embedder: EmbedderKind::Lstm,
        embedder_size: 64,
        batch_size: 32,
        seq_len: 8,
        burn_in: 8,
        ..base.clone()
    }
}

/// Mean µs per full [`Sac::update`] (critics + policy + α + targets) with `cfg`, on a replay
/// filled with `fill` random Pendulum transitions; `warmup` untimed updates first.
pub fn update_us(cfg: &SacConfig, fill: usize, warmup: usize, iters: usize) -> f64 {
    let mut env = Pendulum::new();
    let (od, ad) = (env.obs_dim(), env.act_dim());
    let mut replay = EpisodeReplay::new(od, ad, fill.max(cfg.batch_size));
    let mut rng = StdRng::seed_from_u64(cfg.seed);
    let mut obs = env.reset(0);
    replay.start_episode(&obs);
    for i in 0..fill {
        let a = [rng.random_range(-1.0f32..=1.0)];
        let st = env.step(&a);
        replay.push(&a, st.reward as f32, &st.obs, st.terminated, st.truncated);
        obs = st.obs;
        if st.truncated {
            obs = env.reset(i as u64 + 1);
            replay.start_episode(&obs);
        }
    }
    let _ = obs;
    let mut agent = Sac::new(cfg, od, ad);
    let mut batch = SeqBatch::new();
    // Sampling is part of each timed iteration (it is part of every real update).
    let mut update = || {
        replay.sample(
            cfg.batch_size,
            cfg.seq_len,
            cfg.burn_in,
            &mut rng,
            &mut batch,
        );
        agent.update(&batch);
    };
    (0..warmup).for_each(|_| update());
    let t = Instant::now();
    (0..iters).for_each(|_| update());
    t.elapsed().as_secs_f64() * 1e6 / iters.max(1) as f64
}

/// Environment steps per second of the whole training loop on Pendulum (acting, env,
/// replay sampling, one update per step), measured after `heatup_steps` (whose steps do no
/// updates) over the following `steps` steps, without evaluation.
pub fn train_steps_per_second(cfg: &SacConfig, steps: u64) -> f64 {
    let heat = cfg.heatup_steps.max(1);
    let cfg = SacConfig {
        total_steps: heat + steps,
        eval_every: heat,
        ..cfg.clone()
    };
    let mut env = Pendulum::new();
    let mut agent = Sac::new(&cfg, env.obs_dim(), env.act_dim());
    let mut t_heat = None;
    let summary = train(&mut agent, &mut env, |_, p| {
        if t_heat.is_none() {
            t_heat = Some(p.elapsed_s);
        }
        Control::Continue
    });
    let t0 = t_heat.unwrap_or(0.0);
    (summary.steps - heat) as f64 / (summary.elapsed_s - t0).max(1e-9)
}

/// Figures printed by `mtnav bench nn`.
#[derive(Clone, Debug, Serialize)]
pub struct NnBench {
    /// µs per full SAC update, MLP [256, 256], batch 256, identity embedder.
    pub sac_update_us: f64,
    /// µs per full SAC update with the LSTM embedder ([`lstm_bench_config`]).
    pub sac_lstm_update_us: f64,
    /// Whole-loop environment steps per second on Pendulum after heat-up (MLP, 1 update
    /// per step).
    pub train_steps_per_second: f64,
    /// The same with `update_to_data` = 0.05 (stEVE's one update per 20 steps).
    pub train_steps_per_second_utd_0_05: f64,
    /// Logical cores of the machine (the benchmark itself uses one).
    pub cores: usize,
    /// Human-readable description of the LSTM setting.
    pub lstm_setting: String,
}

/// Runs the three measurements with the defaults of `base` (normally `configs/sac.toml`).
pub fn run(base: &SacConfig) -> NnBench {
    let mlp = SacConfig {
        embedder: EmbedderKind::Mlp,
        embedder_size: 0,
        batch_size: 256,
        seq_len: 1,
        burn_in: 0,
        hidden: vec![256, 256],
        ..base.clone()
    };
    let lstm = lstm_bench_config(&mlp);
    let sac_update_us = update_us(&mlp, 5_000, 20, 200);
    let sac_lstm_update_us = update_us(&lstm, 5_000, 20, 200);
    let train_cfg = SacConfig {
        heatup_steps: 1_000,
        ..mlp.clone()
    };
    let steve_utd = SacConfig {
        update_to_data: super::STEVE_UPDATE_TO_DATA,
        ..train_cfg.clone()
    };
    let train_steps_per_second_utd_0_05 = train_steps_per_second(&steve_utd, 20_000);
    let train_steps_per_second = train_steps_per_second(&train_cfg, 2_000);
    NnBench {
        sac_update_us,
        sac_lstm_update_us,
        train_steps_per_second,
        train_steps_per_second_utd_0_05,
        cores: std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1),
        lstm_setting: format!(
            "LSTM {} units, {} windows x ({} burn-in + {} trained + 1) steps, heads {:?}",
            lstm.embedder_size, lstm.batch_size, lstm.burn_in, lstm.seq_len, lstm.hidden
        ),
    }
}

/// One point of a learning curve: deterministic evaluation after `step` training steps.
#[derive(Clone, Debug, Serialize)]
pub struct CurvePoint {
    pub step: u64,
    pub mean_return: f64,
    pub std_return: f64,
}

/// Trains on Pendulum (`no_velocity`: observation without θ̇) with `cfg`, evaluating
/// `eval_episodes` deterministic episodes (seeds `1_000_000 + i`) every `cfg.eval_every` steps.
pub fn pendulum_curve(cfg: &SacConfig, no_velocity: bool, eval_episodes: usize) -> Vec<CurvePoint> {
    let mut env = if no_velocity {
        Pendulum::no_velocity()
    } else {
        Pendulum::new()
    };
    let mut eval_env = env.clone();
    let mut agent = Sac::new(cfg, env.obs_dim(), env.act_dim());
    let mut curve = Vec::new();
    train(&mut agent, &mut env, |a, p| {
        let r = evaluate(a, &mut eval_env, eval_episodes, 1_000_000);
        curve.push(CurvePoint {
            step: p.step,
            mean_return: r.mean_return,
            std_return: r.std_return,
        });
        Control::Continue
    });
    curve
}
