//! The one place that turns `--reward dense|irl|shaped` into the environment's reward.
//!
//! R1 is [`DenseReward`]. R2 is `mtnav::irl::IrlReward` (loaded by [`load_irl`] from the
//! models directory and checked against the environment's observation layout; any failure is
//! "IRL models not available: run `mtnav irl fit demos/`"). R3 = R1 + 0.001 · R2 is
//! `mtnav::irl::ShapedReward` over the boxed R2 (so tests can wire a stub R2).

use std::path::Path;

use super::{RewardKind, TrainError};
use crate::env::{DenseReward, MtEnv, Reward};
pub use crate::irl::SHAPING_ALPHA;
use crate::irl::ShapedReward;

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
        RewardKind::Shaped => Box::new(ShapedReward::new(load_irl()?)),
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
