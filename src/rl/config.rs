//! All SAC hyperparameters in one struct, loaded from TOML (`configs/sac.toml`).
//!
//! Every field has a serde default (so a TOML may set only what it changes) and unknown keys
//! are rejected with an error naming the file.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::error::RlError;

/// Observation embedder in front of the critics and the policy.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EmbedderKind {
    /// No recurrence: identity (`embedder_size = 0`) or one dense ReLU layer of that width.
    Mlp,
    /// One LSTM layer of `embedder_size` units over the observation history (the paper's).
    Lstm,
}

/// Gradient updates per exploration step in stEVE's SAC trainer (the paper's code base,
/// Karstensen et al. 2023): one update per 20 exploration steps.
pub const STEVE_UPDATE_TO_DATA: f64 = 0.05;

/// SAC hyperparameters. Defaults = the Pendulum-v1 verification setting (rl-baselines3-zoo's
/// SAC Pendulum-v1 values: lr 1e-3, batch 256, γ 0.99, τ 0.005, auto entropy, [256, 256]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SacConfig {
    /// Seed for network initialisation, update noise, exploration and episode resets.
    pub seed: u64,
    /// Environment (exploration) steps of a training run.
    pub total_steps: u64,
    /// Steps with uniformly random actions before the first update.
    pub heatup_steps: u64,
    /// Replay capacity in transitions (whole oldest episodes are evicted).
    pub buffer_size: usize,
    /// Sequences per update (each contributes `seq_len` trained transitions).
    pub batch_size: usize,
    /// Trained transitions per sampled sequence (1 = ordinary transition sampling).
    pub seq_len: usize,
    /// Observations before the trained window that only warm up the LSTM state.
    pub burn_in: usize,
    /// Gradient updates per environment step (update-to-data ratio).
    pub update_to_data: f64,
    /// Discount factor γ.
    pub gamma: f32,
    /// Factor on every reward in the critics' targets (Haarnoja et al. 2018's "reward
    /// scale"): sets the reward's weight against the entropy bonus. Logged returns stay
    /// unscaled.
    pub reward_scale: f32,
    /// Polyak coefficient τ of the target critics (and target embedder).
    pub tau: f32,
    /// Rate of the exponential moving average of the acting networks (embedder + policy head)
    /// kept for evaluation: after every update `avg ← (1 − r)·avg + r·online` (Polyak
    /// averaging of the iterates; 1 = the online networks). 0 = off: evaluation acts with the
    /// online networks (the paper's SAC). Exploration always uses the online networks.
    pub polyak_policy_tau: f32,
    /// Adam learning rate of the critics and the embedder.
    pub q_lr: f32,
    /// Adam learning rate of the policy.
    pub policy_lr: f32,
    /// Adam learning rate of log α.
    pub alpha_lr: f32,
    /// Initial entropy coefficient α.
    pub init_alpha: f32,
    /// Upper bound of α (0 = off, the paper's SAC): after every temperature step log α is
    /// clamped to ln(`alpha_max`). With the automatic temperature α climbs from 0.2 to
    /// 0.56–0.63 over 250 k steps of the shipped defaults, the entropy held on its target
    /// (docs/training/README.md); a cap keeps the entropy bonus from growing against the reward.
    pub alpha_max: f32,
    /// Layer normalisation of the critics' hidden layers (not in the paper; off by default):
    /// bounds the critics' features against the Q over-estimation and rising critic loss seen
    /// in the runs that degraded late (Ball et al. 2023, "Efficient Online RL with Offline
    /// Data", RLPD). Targets are clones, so they have it too.
    pub critic_layer_norm: bool,
    /// Target entropy; `None` = −dim(A).
    pub target_entropy: Option<f32>,
    /// Hidden widths of each critic and of the policy head.
    pub hidden: Vec<usize>,
    /// Observation embedder kind.
    pub embedder: EmbedderKind,
    /// LSTM hidden size, or the dense embedder width (0 = identity) for `mlp`.
    pub embedder_size: usize,
    /// Clamp of the policy's log standard deviation.
    pub log_std_min: f32,
    pub log_std_max: f32,
    /// Global gradient-norm clip for each optimiser step (0 = off).
    pub grad_clip: f32,
    /// Behaviour cloning on the batch's demonstration windows ([`SeqBatch::demo_windows`]):
    /// the policy loss adds `bc_weight · max(mean|Q|, 1) · mean ‖tanh μ − a‖²`, the squared
    /// error summed over action components and averaged over the demonstration transitions
    /// (Q-normalised as in TD3+BC, Fujimoto & Gu 2021; per demonstration row 0.4 pulls about
    /// 8× as hard as their α = 2.5 with half the batch from demonstrations and 4 actions).
    /// 0 = pure SAC.
    ///
    /// [`SeqBatch::demo_windows`]: crate::rl::SeqBatch::demo_windows
    pub bc_weight: f32,
    /// Environment steps between evaluations / progress callbacks.
    pub eval_every: u64,
    /// Deterministic evaluation episodes per evaluation.
    pub eval_episodes: usize,
}

impl Default for SacConfig {
    fn default() -> Self {
        Self {
            seed: 0,
            total_steps: 20_000,
            heatup_steps: 1_000,
            buffer_size: 1_000_000,
            batch_size: 256,
            seq_len: 1,
            burn_in: 0,
            update_to_data: 1.0,
            gamma: 0.99,
            reward_scale: 1.0,
            tau: 0.005,
            polyak_policy_tau: 0.0,
            q_lr: 1e-3,
            policy_lr: 1e-3,
            alpha_lr: 1e-3,
            init_alpha: 1.0,
            alpha_max: 0.0,
            critic_layer_norm: false,
            target_entropy: None,
            hidden: vec![256, 256],
            embedder: EmbedderKind::Mlp,
            embedder_size: 0,
            log_std_min: -20.0,
            log_std_max: 2.0,
            grad_clip: 0.0,
            bc_weight: 0.0,
            eval_every: 2_000,
            eval_episodes: 10,
        }
    }
}

impl SacConfig {
    /// Parses a TOML string; `path` is only used in error messages.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Self, RlError> {
        let cfg: SacConfig = toml::from_str(text).map_err(|e| RlError::Config {
            path: path.to_path_buf(),
            msg: crate::env::config::toml_message(text, &e),
        })?;
        cfg.validate(path)?;
        Ok(cfg)
    }

    /// Loads and validates a TOML config file.
    pub fn load(path: &Path) -> Result<Self, RlError> {
        let text = std::fs::read_to_string(path).map_err(|source| RlError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml_str(&text, path)
    }

    /// Checks value ranges; errors name the file and the field.
    #[allow(clippy::neg_cmp_op_on_partial_ord)] // `!(x > 0)` also rejects NaN
    pub fn validate(&self, path: &Path) -> Result<(), RlError> {
        let bad = |field: &str, why: &str| {
            Err(RlError::Config {
                path: path.to_path_buf(),
                msg: format!("field `{field}`: {why}"),
            })
        };
        if self.batch_size == 0 {
            return bad("batch_size", "must be > 0");
        }
        if self.seq_len == 0 {
            return bad("seq_len", "must be > 0");
        }
        if !(0.0..=1.0).contains(&self.gamma) {
            return bad("gamma", "must be in [0, 1]");
        }
        if !(self.reward_scale > 0.0 && self.reward_scale.is_finite()) {
            return bad("reward_scale", "must be a finite number > 0");
        }
        if !(self.tau > 0.0 && self.tau <= 1.0) {
            return bad("tau", "must be in (0, 1]");
        }
        if !(0.0..=1.0).contains(&self.polyak_policy_tau) {
            return bad("polyak_policy_tau", "must be in [0, 1] (0: off)");
        }
        if !(self.update_to_data > 0.0 && self.update_to_data.is_finite()) {
            return bad(
                "update_to_data",
                "must be a finite number > 0 (at 0 the agent never learns)",
            );
        }
        if self.heatup_steps >= self.total_steps {
            return bad(
                "heatup_steps",
                &format!(
                    "{} must be < total_steps ({}): the run would end before its first update",
                    self.heatup_steps, self.total_steps
                ),
            );
        }
        for (f, v) in [
            ("q_lr", self.q_lr),
            ("policy_lr", self.policy_lr),
            ("alpha_lr", self.alpha_lr),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return bad(f, "must be a finite number > 0");
            }
        }
        if !(self.bc_weight >= 0.0 && self.bc_weight.is_finite()) {
            return bad("bc_weight", "must be a finite number >= 0");
        }
        if !(self.init_alpha > 0.0 && self.init_alpha.is_finite()) {
            return bad("init_alpha", "must be a finite number > 0");
        }
        if !(self.alpha_max >= 0.0 && self.alpha_max.is_finite()) {
            return bad("alpha_max", "must be a finite number >= 0 (0: off)");
        }
        if self.alpha_max > 0.0 && self.init_alpha > self.alpha_max {
            return bad(
                "alpha_max",
                &format!(
                    "{} is below init_alpha ({}): the cap would move the start",
                    self.alpha_max, self.init_alpha
                ),
            );
        }
        if let Some(t) = self.target_entropy.filter(|t| !t.is_finite()) {
            return bad("target_entropy", &format!("{t} is not a finite number"));
        }
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            return bad("hidden", "needs at least one layer, all widths > 0");
        }
        if self.embedder == EmbedderKind::Lstm && self.embedder_size == 0 {
            return bad("embedder_size", "must be > 0 for the lstm embedder");
        }
        if !(self.log_std_min.is_finite() && self.log_std_max.is_finite()) {
            return bad(
                "log_std_min",
                "log_std_min and log_std_max must be finite numbers",
            );
        }
        if self.log_std_min >= self.log_std_max {
            return bad("log_std_min", "must be < log_std_max");
        }
        if !(self.grad_clip >= 0.0 && self.grad_clip.is_finite()) {
            return bad("grad_clip", "must be a finite number >= 0 (0: no clipping)");
        }
        if self.buffer_size < self.batch_size {
            return bad("buffer_size", "must be >= batch_size");
        }
        Ok(())
    }

    /// Trained transitions per update (`batch_size · seq_len`).
    pub fn transitions_per_update(&self) -> usize {
        self.batch_size * self.seq_len
    }
}
