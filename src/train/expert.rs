//! Expert transitions in the replay (learning from demonstrations; not in the paper).
//!
//! The paper's SAC learns from its own exploration only and needed ~5.5e6 steps. Here, before
//! training, the scripted expert ([`crate::scripted`], the controller behind `mtnav record
//! --auto`, here with continuous actions rather than the recording's discrete set) drives `[expert] episodes` episodes through the run's own environment (same
//! tracking, same reward) on the *training* targets, cycling them in anatomy order (episode
//! `i` → training target `i mod 40`, reset seed [`EXPERT_SEED`]` + i`; the simulator's start
//! is deterministic, so after the first pass over the targets each episode adds Gaussian
//! noise of `action_noise` to the expert's normalised actions and the expert corrects from
//! where the noise takes it: noise injection as in DART, except that the stored action — also
//! the behaviour-cloning target — is the applied, noisy one). Those transitions sit
//! in a second replay that is never evicted, and every update draws `batch_fraction` of its
//! windows from it and the rest from the agent's own replay (RLPD's symmetric sampling, Ball
//! et al. 2023, "Efficient online reinforcement learning with offline data"). The held-out
//! targets are never driven. `episodes = 0` is the paper's SAC.
//!
//! Over several training anatomies ([`expert_replay_set`]) episode `i` goes to the anatomy and
//! training target of [`super::anatomies::schedule`] (anatomies in turn, each one's targets
//! alternating between the sides) and the first pass — as many episodes as the set has
//! training targets — is noise-free. The scripted expert reads the anatomy's centrelines, so
//! it drives every anatomy (generated ones included) as it drives kcl-mt.
//!
//! The expert replay is a pure function of the environment config, the anatomy set and the
//! episode count, so a resumed run rebuilds it instead of checkpointing it.

use serde::{Deserialize, Serialize};

use super::TrainError;
use crate::anatomy::Split;
use crate::env::{MtEnv, list_targets};
use crate::rl::{Env, EpisodeReplay};

/// Reset seed of expert episode 0.
pub const EXPERT_SEED: u64 = 2_000_000;

/// `[expert]` of `configs/train.toml`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExpertConfig {
    /// Scripted-expert episodes on the training targets put in the expert replay (0 = off).
    pub episodes: usize,
    /// Share of each update's windows drawn from the expert replay, in [0, 1).
    pub batch_fraction: f64,
    /// Standard deviation of the noise on the normalised actions of episodes after the
    /// first pass over the training targets (the first pass is noise-free).
    pub action_noise: f64,
}

impl Default for ExpertConfig {
    fn default() -> Self {
        ExpertConfig {
            episodes: 0,
            batch_fraction: 0.5,
            action_noise: 0.3,
        }
    }
}

impl ExpertConfig {
    /// Windows of a `batch`-window update that come from the expert replay (0 = the expert is
    /// inert: no replay is built).
    pub fn windows_of(&self, batch: usize) -> usize {
        if self.episodes == 0 {
            0
        } else {
            ((self.batch_fraction * batch as f64).round() as usize).min(batch.saturating_sub(1))
        }
    }
}

/// What the expert replay holds (the run directory's `expert.json`).
#[derive(Clone, Debug, Serialize)]
pub struct ExpertStats {
    pub episodes: usize,
    pub successes: usize,
    pub transitions: usize,
    /// Mean path ratio (%) of the expert episodes.
    pub path_ratio_pct: f64,
    pub wall_s: f64,
}

/// Drives `cfg.episodes` scripted-expert episodes through clones of `env` on `threads`
/// threads (0 = one per core) and returns them as a replay (capacity: all of them).
pub fn expert_replay(
    env: &MtEnv,
    cfg: &ExpertConfig,
    threads: usize,
) -> Result<(EpisodeReplay, ExpertStats), TrainError> {
    expert_replay_set(std::slice::from_ref(env), cfg, threads)
}

/// [`expert_replay`] over the training targets of several anatomies (see the module docs).
pub fn expert_replay_set(
    envs: &[MtEnv],
    cfg: &ExpertConfig,
    threads: usize,
) -> Result<(EpisodeReplay, ExpertStats), TrainError> {
    let t0 = std::time::Instant::now();
    let plan = super::anatomies::schedule(envs, Split::Train, cfg.episodes);
    let clean: usize = envs
        .iter()
        .map(|e| list_targets(e.anatomy(), Split::Train).len())
        .sum();
    let eps = super::eval::parallel_episodes(envs, plan.len(), threads, |envs, i| {
        let (a, t) = &plan[i];
        let noise = if i < clean { 0.0 } else { cfg.action_noise };
        let seed = EXPERT_SEED + i as u64;
        crate::scripted::run_episode_noisy(&mut envs[*a], t, seed, noise).map_err(TrainError::from)
    })?;
    let total: usize = eps.iter().map(|e| e.actions.len()).sum();
    let (od, ad) = envs.first().map_or((0, 0), |e| (e.obs_dim(), e.act_dim()));
    let mut replay = EpisodeReplay::new(od, ad, total.max(1));
    let (mut successes, mut ratio) = (0, 0.0);
    for ep in &eps {
        successes += usize::from(ep.info.success);
        ratio += ep.info.path_ratio;
        let obs: Vec<f32> = ep.obs.iter().flatten().map(|&x| x as f32).collect();
        let act: Vec<f32> = ep.actions.iter().flatten().map(|&x| x as f32).collect();
        let rew: Vec<f32> = ep.rewards.iter().map(|&r| r as f32).collect();
        replay.push_episode(&obs, &act, &rew, ep.terminated);
    }
    Ok((
        replay,
        ExpertStats {
            episodes: eps.len(),
            successes,
            transitions: total,
            path_ratio_pct: 100.0 * ratio / eps.len().max(1) as f64,
            wall_s: t0.elapsed().as_secs_f64(),
        },
    ))
}
