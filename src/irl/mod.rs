//! Maximum-entropy IRL (paper, Methods "IRL algorithm"): one reward network per target
//! branch, fitted from the demonstrations, and the rewards R2 (Eq. 5) and R3 (Eq. 6) that
//! plug into the environment.
//!
//! - [`data`]: demonstrations → per-branch (observation, discrete action) datasets, checked
//!   for consistency (action set, anatomy, tracking, observation layout); content hash.
//! - [`fit`]: what is optimised (per-state MaxEnt IRL = maximum likelihood of the Boltzmann
//!   policy of Eq. 3, optional entropy bonus), full-batch Adam, leave-demos-out metrics.
//! - [`model`]: [`IrlModel`] — net + metadata, safetensors + JSON, centred reward values.
//! - [`reward`]: [`IrlReward`] (R2) and [`ShapedReward`] (R3 = R1 + 0.001·R2).
//! - [`show`]: the learned reward over the 2D anatomy (`mtnav irl show`).
//!
//! `R(s, a) = net(s)[a]`: the network reads the normalised observation and outputs one value
//! per action of the 81-action set, so all actions of a state cost one forward pass and the
//! Boltzmann normaliser is exact.

pub mod data;
mod error;
pub mod fit;
pub mod model;
pub mod reward;
pub mod show;

use std::path::Path;
use std::time::Instant;

use crate::demo::{ACTION_SET_ID, N_ACTIONS};
use crate::nn::Activation;

pub use data::{BRANCHES, BranchData, Dataset, DemoSet, content_hash, load_demos};
pub use error::IrlError;
pub use fit::{BranchFit, DEFAULT_ITERATIONS, FitConfig, Metrics, fit_branch};
pub use model::{IrlModel, IrlModelMeta, weights_file};
pub use reward::{IrlReward, SHAPING_ALPHA, ShapedReward};

/// The loss of [`fit`], as recorded in the model JSON.
pub const OBJECTIVE: &str = "minimise mean_i[-log pi(a_i|s_i)] - entropy_weight * \
    mean_i[H(pi(.|s_i))] + reward_penalty/2 * mean_i[sum_a Rc(s_i,a)^2] + weight_decay/2 * \
    sum ||W||^2 (Rc = R centred over actions), pi = softmax over the 81 actions of \
    R(s,.) = net(s) (paper Eqs. 1-3; per-state MaxEnt IRL); full-batch Adam, one iteration = \
    one step on all of the branch's demonstrated (obs, action) pairs";

/// Fits one model per branch of `set` (in its order). `progress(branch, steps)` is called
/// as full-batch steps complete ([`fit::total_steps`] per branch in all).
pub fn fit_demos(
    set: &DemoSet,
    cfg: &FitConfig,
    progress: &mut dyn FnMut(&str, u64),
) -> Result<Vec<IrlModel>, IrlError> {
    cfg.validate()?;
    let mut models = Vec::new();
    for bd in &set.branches {
        let t0 = Instant::now();
        let fit = fit_branch(&bd.data, cfg, &bd.branch, &mut |n| progress(&bd.branch, n))?;
        let seconds = t0.elapsed().as_secs_f64();
        models.push(model_of(set, bd, cfg, fit, seconds));
    }
    Ok(models)
}

fn model_of(
    set: &DemoSet,
    bd: &BranchData,
    cfg: &FitConfig,
    fit: BranchFit,
    secs: f64,
) -> IrlModel {
    let sizes = fit.net.sizes();
    let meta = IrlModelMeta {
        format: model::MODEL_FORMAT.into(),
        branch: bd.branch.clone(),
        anatomy_id: set.anatomy_id.clone(),
        action_set: ACTION_SET_ID.into(),
        n_actions: N_ACTIONS,
        architecture: model::Architecture {
            kind: "mlp".into(),
            sizes,
            hidden_activation: Activation::Relu,
            output_activation: Activation::Identity,
            tensor_prefix: model::TENSOR_PREFIX.into(),
            output: "R(s, a) = output[a] for action id a of the action set (raw; the reward \
                     used in RL is centred per state, see reward_normalisation)"
                .into(),
        },
        observation: model::ObservationMeta {
            dim: set.obs_layout.dim,
            tracking: set.tracking,
            tracking_points: set.obs_layout.tracking_points,
            tracking_spacing_mm: set.obs_layout.tracking_spacing_mm,
            layout: set.obs_layout.description.clone(),
            normalisation: format!(
                "as recorded by the environment (env::observation): image coordinates (x', z') \
                 mapped per axis by anatomy `{}`'s projected extent onto [-1, 1] and clamped; \
                 the last action is already in [-1, 1]; no further scaling",
                set.anatomy_id
            ),
        },
        reward_normalisation: model::REWARD_NORMALISATION.into(),
        objective: OBJECTIVE.into(),
        fit: cfg.clone(),
        metrics: model::FitMetrics {
            train: fit.train,
            heldout: fit.heldout,
            fold_train: fit.fold_train,
            folds: fit.folds,
            uniform_nll: fit::uniform_nll(N_ACTIONS),
            uniform_accuracy: fit::uniform_accuracy(N_ACTIONS),
            final_loss: fit.final_loss,
            fit_seconds: secs,
        },
        demos: model::DemosMeta {
            dir: set.dir.display().to_string(),
            hash: set.hash.clone(),
            hash_algorithm: "FNV-1a 64 over the demonstration files sorted by name (name, 0, \
                             length u64 LE, bytes)"
                .into(),
            files: bd
                .files
                .iter()
                .map(|p| {
                    p.file_name()
                        .map(|n| n.to_string_lossy().into_owned())
                        .unwrap_or_default()
                })
                .collect(),
            steps: bd.data.len(),
        },
        mtnav_version: env!("CARGO_PKG_VERSION").into(),
    };
    IrlModel {
        meta,
        net: fit.net,
        path: None,
    }
}

/// Saves every model as `out_dir/irl-<branch>.safetensors` (+ `.json`), atomically; returns
/// the weight paths.
pub fn save_models(
    models: &mut [IrlModel],
    out_dir: &Path,
) -> Result<Vec<std::path::PathBuf>, IrlError> {
    let mut paths = Vec::new();
    for m in models.iter_mut() {
        let p = out_dir.join(weights_file(&m.meta.branch));
        m.save(&p)?;
        paths.push(p);
    }
    Ok(paths)
}
