//! The single-threaded SAC training loop and deterministic evaluation.

use std::time::Instant;

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use serde::Serialize;

use super::env::Env;
use super::replay::{EpisodeReplay, SeqBatch};
use super::sac::{Act, Losses, Sac};

/// What the progress callback sees (every `cfg.eval_every` steps and at the end).
#[derive(Clone, Debug, Serialize)]
pub struct Progress {
    /// Environment (exploration) steps so far.
    pub step: u64,
    /// Finished training episodes.
    pub episodes: u64,
    /// Gradient updates so far.
    pub updates: u64,
    /// Losses of the latest update (None during heatup).
    pub losses: Option<Losses>,
    /// Mean undiscounted return of the last (up to) 10 finished training episodes.
    pub recent_return: Option<f64>,
    /// Wall-clock seconds since the loop started.
    pub elapsed_s: f64,
}

/// Callback verdict.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Control {
    Continue,
    Stop,
}

/// Totals of a training run.
#[derive(Clone, Debug, Serialize)]
pub struct TrainSummary {
    pub steps: u64,
    pub episodes: u64,
    pub updates: u64,
    pub elapsed_s: f64,
    /// Environment steps per wall-clock second of the whole loop (acting + env + updates).
    pub steps_per_second: f64,
}

/// Result of deterministic evaluation.
#[derive(Clone, Debug, Serialize)]
pub struct EvalResult {
    /// Undiscounted return of each episode.
    pub returns: Vec<f64>,
    pub mean_return: f64,
    pub std_return: f64,
    pub mean_length: f64,
}

/// Runs `episodes` deterministic episodes (`tanh(mean)` actions); episode `i` is reset with
/// seed `seed + i`.
pub fn evaluate<A: Act + ?Sized, E: Env + ?Sized>(
    agent: &A,
    env: &mut E,
    episodes: usize,
    seed: u64,
) -> EvalResult {
    let mut rng = StdRng::seed_from_u64(seed); // unused by deterministic acting
    let mut returns = Vec::with_capacity(episodes);
    let mut lengths = 0usize;
    for i in 0..episodes {
        let mut obs = env.reset(seed.wrapping_add(i as u64));
        let mut state = agent.initial_state();
        let mut ret = 0.0;
        loop {
            let a = agent.act(&obs, &mut state, true, &mut rng);
            let st = env.step(&a);
            ret += st.reward;
            lengths += 1;
            obs = st.obs;
            if st.terminated || st.truncated {
                break;
            }
        }
        returns.push(ret);
    }
    let n = returns.len().max(1) as f64;
    let mean = returns.iter().sum::<f64>() / n;
    let var = returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n;
    EvalResult {
        returns,
        mean_return: mean,
        std_return: var.sqrt(),
        mean_length: lengths as f64 / n,
    }
}

/// Trains `agent` on `env` for `agent.cfg.total_steps` environment steps.
///
/// Each step: act (uniform random actions during `heatup_steps`, policy samples after; the
/// recurrent state is advanced either way), step the environment, store the transition, then
/// do `update_to_data` gradient updates on average (fractional ratios accumulate). Episode `k`
/// is reset with a seed drawn from an RNG seeded by `cfg.seed`, so a run is reproducible.
/// `callback` runs every `cfg.eval_every` steps and after the last one; returning
/// [`Control::Stop`] ends training early.
pub fn train<E: Env + ?Sized>(
    agent: &mut Sac,
    env: &mut E,
    mut callback: impl FnMut(&Sac, &Progress) -> Control,
) -> TrainSummary {
    let cfg = agent.cfg.clone();
    let (od, ad) = (env.obs_dim(), env.act_dim());
    assert_eq!(
        (od, ad),
        (agent.obs_dim, agent.act_dim),
        "train: env and agent dimensions differ"
    );
    let mut replay = EpisodeReplay::new(od, ad, cfg.buffer_size);
    let mut batch = SeqBatch::new();
    let mut explore_rng = StdRng::seed_from_u64(cfg.seed ^ 0x00E1_9A0E);
    let mut seed_rng = StdRng::seed_from_u64(cfg.seed ^ 0x5EED_0000);
    let mut sample_rng = StdRng::seed_from_u64(cfg.seed ^ 0x0BA7_C400);
    let start = Instant::now();

    let mut obs = env.reset(seed_rng.random());
    replay.start_episode(&obs);
    let mut state = agent.initial_state();
    let (mut ep_return, mut episodes, mut credit) = (0.0f64, 0u64, 0.0f64);
    let mut recent: Vec<f64> = Vec::new();
    let mut losses = None;
    let mut step = 0u64;
    while step < cfg.total_steps {
        let policy_action = agent.act(&obs, &mut state, false, &mut explore_rng);
        let action: Vec<f32> = if step < cfg.heatup_steps {
            (0..ad)
                .map(|_| explore_rng.random_range(-1.0f32..=1.0))
                .collect()
        } else {
            policy_action
        };
        let st = env.step(&action);
        replay.push(
            &action,
            st.reward as f32,
            &st.obs,
            st.terminated,
            st.truncated,
        );
        ep_return += st.reward;
        step += 1;
        if st.terminated || st.truncated {
            episodes += 1;
            recent.push(ep_return);
            if recent.len() > 10 {
                recent.remove(0);
            }
            ep_return = 0.0;
            obs = env.reset(seed_rng.random());
            replay.start_episode(&obs);
            state.reset();
        } else {
            obs = st.obs;
        }

        if step >= cfg.heatup_steps {
            credit += cfg.update_to_data;
            while credit >= 1.0 {
                replay.sample(
                    cfg.batch_size,
                    cfg.seq_len,
                    cfg.burn_in,
                    &mut sample_rng,
                    &mut batch,
                );
                losses = Some(agent.update(&batch));
                credit -= 1.0;
            }
        }

        if (cfg.eval_every > 0 && step.is_multiple_of(cfg.eval_every)) || step == cfg.total_steps {
            let p = Progress {
                step,
                episodes,
                updates: agent.updates,
                losses,
                recent_return: (!recent.is_empty())
                    .then(|| recent.iter().sum::<f64>() / recent.len() as f64),
                elapsed_s: start.elapsed().as_secs_f64(),
            };
            if callback(agent, &p) == Control::Stop {
                break;
            }
        }
    }
    let elapsed = start.elapsed().as_secs_f64();
    TrainSummary {
        steps: step,
        episodes,
        updates: agent.updates,
        elapsed_s: elapsed,
        steps_per_second: step as f64 / elapsed.max(1e-9),
    }
}
