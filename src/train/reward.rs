//! The one place that turns `--reward dense|irl|shaped` into the environment's reward.
//!
//! R1 is [`DenseReward`]. R2 is `mtnav::irl::IrlReward` (loaded by [`load_irl`] from the
//! models directory and checked against the environment's observation layout; any failure is
//! "IRL models not available: run `mtnav irl fit demos/`"). R3 = R1 + 0.001 · R2 is the
//! private `Shaped` below over any R2 (same formula as `mtnav::irl::ShapedReward`; kept
//! generic so tests can wire a stub R2).

use std::path::Path;

use super::{RewardKind, TrainError};
use crate::env::{DenseReward, MtEnv, Reward, RewardContext};

/// Paper Eq. R3's scaling factor α ("a scaling factor of 0.001 was used").
pub const SHAPING_ALPHA: f64 = 0.001;

/// The reward of `kind` for `env`, with the IRL networks (if needed) from `models_dir`.
pub fn make_reward(
    kind: RewardKind,
    models_dir: &Path,
    env: &MtEnv,
) -> Result<Box<dyn Reward + Send>, TrainError> {
    make_reward_with(kind, || load_irl(models_dir, env))
}

/// Like [`make_reward`] with an explicit source of R2 (tests pass a stub).
pub fn make_reward_with(
    kind: RewardKind,
    load_irl: impl FnOnce() -> Result<Box<dyn Reward + Send>, TrainError>,
) -> Result<Box<dyn Reward + Send>, TrainError> {
    Ok(match kind {
        RewardKind::Dense => Box::new(DenseReward::default()),
        RewardKind::Irl => load_irl()?,
        RewardKind::Shaped => Box::new(Shaped {
            dense: DenseReward::default(),
            irl: load_irl()?,
            alpha: SHAPING_ALPHA,
        }),
    })
}

/// R2 from `models_dir` for `env` (`mtnav::irl::IrlReward::load_for_env`, which also checks
/// that the networks read this environment's observation layout); any failure is
/// [`TrainError::IrlUnavailable`] with the IRL error as the cause.
pub fn load_irl(models_dir: &Path, env: &MtEnv) -> Result<Box<dyn Reward + Send>, TrainError> {
    crate::irl::IrlReward::load_for_env(models_dir, env)
        .map(|r| Box::new(r) as Box<dyn Reward + Send>)
        .map_err(|e| TrainError::IrlUnavailable {
            models_dir: models_dir.to_path_buf(),
            cause: e.to_string(),
        })
}

/// R3 = R1 + α · R2 over any R2. Interim: to be replaced by `mtnav::irl::ShapedReward` when
/// the IRL module lands (same formula).
#[derive(Clone)]
struct Shaped {
    dense: DenseReward,
    irl: Box<dyn Reward + Send>,
    alpha: f64,
}

impl Reward for Shaped {
    fn reset(&mut self, ctx: &RewardContext) {
        self.dense.reset(ctx);
        self.irl.reset(ctx);
    }
    fn reward(&mut self, ctx: &RewardContext) -> f64 {
        self.dense.reward(ctx) + self.alpha * self.irl.reward(ctx)
    }
}
