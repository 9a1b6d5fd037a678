//! The training config (`configs/train.toml`): which environment, reward and tracking mode,
//! the parallelism, the checkpoint cadence and every SAC hyperparameter (`[sac]`, the
//! [`SacConfig`] of `mtnav::rl`). Unknown keys are rejected; errors name the file and field.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::TrainError;
use super::anatomies::AnatomiesConfig;
use super::expert::ExpertConfig;
use crate::env::Tracking;
use crate::rl::SacConfig;

/// The reward the agent is trained on (paper Eqs. R1–R3).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RewardKind {
    /// R1, the dense reward of Karstensen et al. 2023.
    #[default]
    Dense,
    /// R2, the MaxEnt-IRL reward (per-branch networks fitted to the demonstrations).
    Irl,
    /// R3 = R1 + 0.001 · R2.
    Shaped,
}

impl std::str::FromStr for RewardKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "dense" => Ok(RewardKind::Dense),
            "irl" => Ok(RewardKind::Irl),
            "shaped" => Ok(RewardKind::Shaped),
            other => Err(format!(
                "unknown reward `{other}` (expected `dense`, `irl` or `shaped`)"
            )),
        }
    }
}

impl std::fmt::Display for RewardKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            RewardKind::Dense => "dense",
            RewardKind::Irl => "irl",
            RewardKind::Shaped => "shaped",
        })
    }
}

/// Top level of `configs/train.toml`. Paths are relative to the TOML's directory;
/// [`TrainConfig::load`] resolves them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Environment config (anatomy, devices, simulator, timeout).
    #[serde(default = "default_env")]
    pub env: PathBuf,
    /// Directory with the IRL reward networks (`mtnav irl fit` output).
    #[serde(default = "default_models")]
    pub irl_models: PathBuf,
    #[serde(default)]
    pub reward: RewardKind,
    /// Observed devices (overrides the env config's `tracking`).
    #[serde(default = "default_tracking")]
    pub tracking: Tracking,
    /// Rollout worker threads stepping their own environment copy while the learner thread
    /// updates; 0 = one thread that alternates acting and updating (bit-reproducible).
    #[serde(default = "default_workers")]
    pub workers: usize,
    /// Threads running evaluation episodes in parallel (0 = one per core).
    #[serde(default)]
    pub eval_threads: usize,
    /// Exploration steps between checkpoints (a checkpoint is also written after every
    /// evaluation and at the end).
    #[serde(default = "default_checkpoint_every")]
    pub checkpoint_every: u64,
    /// Write the evaluation episodes' tip trajectories (`trajectories/eval-STEP.csv`).
    #[serde(default = "default_true")]
    pub trajectories: bool,
    /// Validation episodes at every evaluation, on distinct training targets spread over the
    /// branches ([`super::eval::validation_schedule`]); the checkpoint with the best
    /// validation success is the run's "selected on validation" model. 0 = no validation.
    #[serde(default = "default_validation_targets")]
    pub validation_targets: usize,
    /// SAC's reward scale per reward kind (sets `sac.reward_scale` for the run's reward).
    #[serde(default)]
    pub reward_scale: RewardScale,
    /// Scripted-expert transitions in the replay (`[expert]`, [`super::expert`]; not in
    /// the paper; absent = off).
    #[serde(default)]
    pub expert: ExpertConfig,
    /// Training and held-out anatomy sets (`[anatomies]`, [`super::anatomies`]; absent = the
    /// env config's anatomy only, as in the paper).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub anatomies: Option<AnatomiesConfig>,
    /// SAC hyperparameters, incl. `seed`, `total_steps`, `eval_every`, `eval_episodes`.
    #[serde(default)]
    pub sac: SacConfig,
}

/// `[reward_scale]`: the factor on each reward in SAC's critic targets (its weight against
/// the entropy bonus; the rewards themselves, and every logged return, are the paper's). R1
/// and R3 are ~0.005 per step while the IRL reward R2 is ~10, hence separate values.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RewardScale {
    pub dense: f32,
    pub irl: f32,
    pub shaped: f32,
}

impl Default for RewardScale {
    fn default() -> Self {
        RewardScale {
            dense: 1.0,
            irl: 1.0,
            shaped: 1.0,
        }
    }
}

impl RewardScale {
    /// The scale of `kind`.
    pub fn of(&self, kind: RewardKind) -> f32 {
        match kind {
            RewardKind::Dense => self.dense,
            RewardKind::Irl => self.irl,
            RewardKind::Shaped => self.shaped,
        }
    }
}

/// Most rollout worker threads a run may use.
pub const MAX_WORKERS: usize = 64;

fn default_env() -> PathBuf {
    "env.toml".into()
}
fn default_models() -> PathBuf {
    "../models".into()
}
fn default_tracking() -> Tracking {
    Tracking::Dual
}
fn default_workers() -> usize {
    1
}
fn default_checkpoint_every() -> u64 {
    10_000
}
fn default_validation_targets() -> usize {
    10
}
fn default_true() -> bool {
    true
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            env: default_env(),
            irl_models: default_models(),
            reward: RewardKind::Dense,
            tracking: default_tracking(),
            workers: default_workers(),
            eval_threads: 0,
            checkpoint_every: default_checkpoint_every(),
            trajectories: true,
            validation_targets: default_validation_targets(),
            reward_scale: RewardScale::default(),
            expert: ExpertConfig::default(),
            anatomies: None,
            sac: SacConfig::default(),
        }
    }
}

impl TrainConfig {
    /// The paper's SAC protocol (`--paper-sac`): learning from its own exploration only (no
    /// scripted-expert replay, no behaviour cloning) at stEVE's update-to-data ratio.
    pub fn use_paper_sac(&mut self) {
        self.expert.episodes = 0;
        self.sac.bc_weight = 0.0;
        self.sac.update_to_data = crate::rl::STEVE_UPDATE_TO_DATA;
    }

    /// Reads a train TOML and resolves `env` and `irl_models` against its directory.
    pub fn load(path: &Path) -> Result<Self, TrainError> {
        let text = std::fs::read_to_string(path).map_err(super::error::io(path, "cannot read"))?;
        let mut cfg = Self::parse(path, &text)?;
        let base = path.parent().unwrap_or(Path::new("."));
        for p in [&mut cfg.env, &mut cfg.irl_models] {
            if p.is_relative() {
                *p = base.join(&*p);
            }
        }
        if let Some(a) = &mut cfg.anatomies {
            a.resolve_paths(base);
        }
        Ok(cfg)
    }

    /// Parses TOML text (paths left as written); `path` names the source in errors.
    pub fn parse(path: &Path, text: &str) -> Result<Self, TrainError> {
        let cfg: TrainConfig = toml::from_str(text).map_err(|e| TrainError::Config {
            path: path.to_path_buf(),
            msg: crate::env::config::toml_message(text, &e),
        })?;
        cfg.validate(path)?;
        Ok(cfg)
    }

    /// Checks the values; errors name the field.
    pub fn validate(&self, path: &Path) -> Result<(), TrainError> {
        self.sac.validate(path)?;
        let bad = |field: &str, why: &str| {
            Err(TrainError::Config {
                path: path.to_path_buf(),
                msg: format!("field `{field}`: {why}"),
            })
        };
        if self.checkpoint_every == 0 {
            return bad("checkpoint_every", "must be > 0");
        }
        if self.sac.eval_every == 0 {
            return bad("sac.eval_every", "must be > 0");
        }
        if self.sac.eval_episodes == 0 {
            return bad("sac.eval_episodes", "must be > 0");
        }
        if self.workers > MAX_WORKERS {
            return bad("workers", &format!("must be <= {MAX_WORKERS}"));
        }
        if !(0.0..1.0).contains(&self.expert.batch_fraction) {
            return bad("expert.batch_fraction", "must be in [0, 1)");
        }
        if !(self.expert.action_noise >= 0.0 && self.expert.action_noise.is_finite()) {
            return bad("expert.action_noise", "must be a finite number >= 0");
        }
        if let Some(a) = &self.anatomies {
            a.check().map_err(|msg| TrainError::Config {
                path: path.to_path_buf(),
                msg,
            })?;
        }
        for (name, v) in [
            ("dense", self.reward_scale.dense),
            ("irl", self.reward_scale.irl),
            ("shaped", self.reward_scale.shaped),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return bad(
                    &format!("reward_scale.{name}"),
                    "must be a finite number > 0",
                );
            }
        }
        Ok(())
    }

    /// The TOML text of this config (the run directory's `config.toml`).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_else(|e| format!("# cannot serialise the config: {e}\n"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `--paper-sac` on the shipped config: no expert, no behaviour cloning, stEVE's 1 update
    /// per 20 steps, and the result is still a valid config.
    #[test]
    fn the_paper_protocol_turns_off_the_expert_at_steves_update_ratio() {
        let path = Path::new("configs/train.toml");
        let mut cfg = TrainConfig::load(path).unwrap();
        assert!(cfg.expert.episodes > 0 && cfg.sac.bc_weight > 0.0);
        assert_eq!(cfg.sac.update_to_data, 1.0);
        cfg.use_paper_sac();
        assert_eq!(cfg.expert.episodes, 0);
        assert_eq!(cfg.sac.bc_weight, 0.0);
        assert_eq!(cfg.sac.update_to_data, 0.05);
        cfg.validate(path).unwrap();
    }
}
