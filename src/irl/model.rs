//! A fitted reward network with its metadata, saved as `irl-<branch>.safetensors` (weights,
//! tensor prefix [`TENSOR_PREFIX`], PyTorch `nn.Sequential` names) plus `irl-<branch>.json`
//! (the `nn::io` architecture file, which here carries the whole [`IrlModelMeta`]: the
//! architecture, the observation layout and normalisation, the action set, the demos' content
//! hash, the fit settings and the metrics). Both are written atomically.
//!
//! # Reward values
//! `R(s, a) = net(s)[a]` is only identified up to a per-state constant (the Boltzmann policy
//! is invariant to adding `c(s)` to every action). The reward handed to RL is therefore
//! **centred per state**: `R̄(s, a) = net(s)[a] − (1/81) Σ_a' net(s)[a']`, so a uniformly
//! random action has zero expected reward in every state and only the learned preferences
//! remain ([`IrlModel::reward`]). [`IrlModel::logits`] gives the raw outputs.

use std::path::{Path, PathBuf};

use rand::SeedableRng;
use rand::rngs::StdRng;
use serde::{Deserialize, Serialize};

use crate::demo::{ACTION_SET_ID, ActionId, N_ACTIONS};
use crate::env::{ObsLayout, Tracking};
use crate::nn::{self, Activation, Mlp};

use super::IrlError;
use super::fit::{FitConfig, Metrics};

/// Format id in every model JSON; [`IrlModel::load`] rejects any other.
pub const MODEL_FORMAT: &str = "mtnav.irl.v1";
/// Tensor name prefix in the safetensors file (`reward.0.weight`, …).
pub const TENSOR_PREFIX: &str = "reward";
/// How the reward handed to RL is derived from the net (see the module docs).
pub const REWARD_NORMALISATION: &str =
    "centred per state: R(s,a) = net(s)[a] - mean over the 81 actions of net(s)[a']";

/// File name of a branch's weights, e.g. `irl-lica.safetensors`.
pub fn weights_file(branch: &str) -> String {
    format!("irl-{branch}.safetensors")
}

/// The network's layers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Architecture {
    /// `"mlp"`: fully connected layers.
    pub kind: String,
    /// Layer widths `[obs dim, hidden…, n_actions]` (four fully connected layers).
    pub sizes: Vec<usize>,
    pub hidden_activation: Activation,
    pub output_activation: Activation,
    /// Tensor prefix in the safetensors file.
    pub tensor_prefix: String,
    /// What the output means.
    pub output: String,
}

/// The observation the net reads.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObservationMeta {
    pub dim: usize,
    pub tracking: Tracking,
    pub tracking_points: usize,
    pub tracking_spacing_mm: f64,
    /// Index ranges (as recorded in the demonstrations).
    pub layout: String,
    /// How the values were normalised (by the environment, before recording).
    pub normalisation: String,
}

/// The demonstrations a model was fitted on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DemosMeta {
    /// The directory given to `irl fit`.
    pub dir: String,
    /// Content hash of every demonstration file of the fit (both branches).
    pub hash: String,
    pub hash_algorithm: String,
    /// This branch's demonstration files (names), in group order.
    pub files: Vec<String>,
    /// This branch's (observation, action) pairs.
    pub steps: usize,
}

/// Fit metrics (nats per step and fractions), with the uniform-policy baseline.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FitMetrics {
    /// The shipped net on all of its training pairs.
    pub train: Metrics,
    /// Leave-demos-out, pooled over folds.
    pub heldout: Metrics,
    /// The fold nets on their own training pairs (compare with `heldout`).
    pub fold_train: Metrics,
    pub folds: usize,
    /// `ln 81`.
    pub uniform_nll: f64,
    /// `1/81`.
    pub uniform_accuracy: f64,
    /// Final loss of the all-data fit.
    pub final_loss: f64,
    /// Wall-clock seconds of this branch's fit (folds + final), one thread.
    pub fit_seconds: f64,
}

/// Everything in `irl-<branch>.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IrlModelMeta {
    /// [`MODEL_FORMAT`].
    pub format: String,
    /// Target branch (`"lica"`, `"rica"`).
    pub branch: String,
    pub anatomy_id: String,
    /// [`ACTION_SET_ID`].
    pub action_set: String,
    pub n_actions: usize,
    pub architecture: Architecture,
    pub observation: ObservationMeta,
    /// [`REWARD_NORMALISATION`].
    pub reward_normalisation: String,
    /// The loss that was minimised.
    pub objective: String,
    pub fit: FitConfig,
    pub metrics: FitMetrics,
    pub demos: DemosMeta,
    pub mtnav_version: String,
}

/// A reward network and its metadata.
#[derive(Debug, Clone)]
pub struct IrlModel {
    pub meta: IrlModelMeta,
    pub net: Mlp,
    /// The weight file it was loaded from or saved to.
    pub path: Option<PathBuf>,
}

impl IrlModel {
    /// The observation layout the net reads (its tracking mode and points per device).
    pub fn layout(&self) -> ObsLayout {
        ObsLayout::new(
            self.meta.observation.tracking,
            self.meta.observation.tracking_points,
        )
    }

    /// Observation length the net reads.
    pub fn dim(&self) -> usize {
        self.meta.observation.dim
    }

    /// Raw outputs `net(s)` (one per action), or `None` if `obs` has the wrong length.
    pub fn logits(&self, obs: &[f32]) -> Option<Vec<f32>> {
        (obs.len() == self.dim()).then(|| self.net.forward_vec(obs))
    }

    /// Centred rewards `R̄(s, ·)` of every action (module docs), or `None` on a wrong length.
    pub fn rewards(&self, obs: &[f32]) -> Option<Vec<f64>> {
        let z = self.logits(obs)?;
        let mean = z.iter().map(|&v| f64::from(v)).sum::<f64>() / z.len().max(1) as f64;
        Some(z.iter().map(|&v| f64::from(v) - mean).collect())
    }

    /// Centred reward `R̄(s, a)`, or `None` on a wrong observation length.
    pub fn reward(&self, obs: &[f32], action: ActionId) -> Option<f64> {
        self.rewards(obs)?.get(action.index()).copied()
    }

    /// The Boltzmann policy `π(·|s)` (paper Eq. 3), or `None` on a wrong length.
    pub fn policy(&self, obs: &[f32]) -> Option<Vec<f64>> {
        let z = self.logits(obs)?;
        let m = z.iter().fold(f32::NEG_INFINITY, |a, &b| a.max(b));
        let e: Vec<f64> = z.iter().map(|&v| f64::from(v - m).exp()).collect();
        let s: f64 = e.iter().sum();
        Some(e.into_iter().map(|v| v / s).collect())
    }

    /// Writes the weights to `path` and the metadata to `path.with_extension("json")`, both
    /// atomically (temporary name, then rename).
    pub fn save(&mut self, path: &Path) -> Result<(), IrlError> {
        nn::io::save(path, &[(TENSOR_PREFIX, &self.net)], &self.meta)?;
        self.path = Some(path.to_path_buf());
        Ok(())
    }

    /// Loads a model written by [`IrlModel::save`] and checks its metadata (format, action
    /// set, architecture vs observation layout); errors name the file and the field.
    pub fn load(path: &Path) -> Result<IrlModel, IrlError> {
        let meta: IrlModelMeta = nn::io::load_arch(path)?;
        let json = nn::io::arch_path(path);
        let bad = |field: &str, cause: String| Err(IrlError::model(&json, field, cause));
        if meta.format != MODEL_FORMAT {
            return bad(
                "format",
                format!("`{}`, expected `{MODEL_FORMAT}`", meta.format),
            );
        }
        if meta.action_set != ACTION_SET_ID || meta.n_actions != N_ACTIONS {
            return bad(
                "action_set",
                format!(
                    "`{}` with {} actions; this mtnav uses `{ACTION_SET_ID}` ({N_ACTIONS})",
                    meta.action_set, meta.n_actions
                ),
            );
        }
        let sizes = &meta.architecture.sizes;
        if sizes.len() < 2 || sizes.iter().any(|&s| s == 0 || s > 65_536) {
            return bad(
                "architecture.sizes",
                format!("{sizes:?}: need at least [in, out], each in 1..=65536"),
            );
        }
        if meta.architecture.tensor_prefix != TENSOR_PREFIX {
            return bad(
                "architecture.tensor_prefix",
                format!(
                    "`{}`, expected `{TENSOR_PREFIX}`",
                    meta.architecture.tensor_prefix
                ),
            );
        }
        if sizes[0] != meta.observation.dim {
            return bad(
                "architecture.sizes",
                format!(
                    "input width {} but observation.dim is {}",
                    sizes[0], meta.observation.dim
                ),
            );
        }
        if sizes[sizes.len() - 1] != N_ACTIONS {
            return bad(
                "architecture.sizes",
                format!(
                    "output width {} but the action set has {N_ACTIONS} actions",
                    sizes[sizes.len() - 1]
                ),
            );
        }
        let layout = ObsLayout::new(meta.observation.tracking, meta.observation.tracking_points);
        if layout.dim() != meta.observation.dim {
            return bad(
                "observation.dim",
                format!(
                    "{} but {} tracking with {} points has {} values",
                    meta.observation.dim,
                    meta.observation.tracking,
                    meta.observation.tracking_points,
                    layout.dim()
                ),
            );
        }
        let mut net = Mlp::new(
            sizes,
            meta.architecture.hidden_activation,
            meta.architecture.output_activation,
            &mut StdRng::seed_from_u64(0),
        );
        nn::io::load(path, &mut [(TENSOR_PREFIX, &mut net)])?;
        Ok(IrlModel {
            meta,
            net,
            path: Some(path.to_path_buf()),
        })
    }
}
