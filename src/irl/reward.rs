//! The IRL rewards through the environment's reward trait: [`IrlReward`] (paper Eq. 5, R2)
//! and [`ShapedReward`] (paper Eq. 6, R3 = R1 + α·R2 with α = 0.001).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::demo::nearest;
use crate::env::{DenseReward, MtEnv, ObsLayout, Reward, RewardContext};

use super::model::{IrlModel, weights_file};
use super::{BRANCHES, IrlError};

/// Paper Eq. 6's scaling factor α.
pub const SHAPING_ALPHA: f64 = 0.001;

/// R2 (paper Eq. 5): `R_branch(target)(obs_t, nearest(a_t))`, the centred reward
/// ([`IrlModel::reward`]) of the network of the target's region (`ctx.target.region`), at
/// the observation the action was taken from (`ctx.obs_before`, as the demonstrations store
/// it) and the discrete action nearest to the (clamped) continuous action
/// ([`crate::demo::nearest`]). The demonstrations are recorded with guidewire (single)
/// tracking, so under dual tracking R2 reads the guidewire part of the observation
/// ([`ObsLayout::project`]): the IRL reward is a function of the guidewire's state, the
/// dense part of R3 and the agent's policy see both devices. Cloning is cheap (the networks
/// are shared).
///
/// Construct it with [`IrlReward::load`] / [`IrlReward::from_models`] and check it against the
/// environment with [`IrlReward::check_env`] (or use [`IrlReward::load_for_env`]). A region
/// without a model or an observation of another length (which `check_env` rules out) gives
/// reward 0.
#[derive(Debug, Clone)]
pub struct IrlReward {
    models: Vec<(String, Arc<IrlModel>)>,
}

impl IrlReward {
    /// Loads `irl-lica.safetensors` and `irl-rica.safetensors` (+ their JSON) from
    /// `models_dir`; both must observe the same layout and anatomy.
    pub fn load(models_dir: &Path) -> Result<Self, IrlError> {
        let mut models = Vec::new();
        for b in BRANCHES {
            let path = models_dir.join(weights_file(b));
            let m = IrlModel::load(&path)?;
            if m.meta.branch != b {
                return Err(IrlError::model(
                    &path,
                    "branch",
                    format!("the file is named for `{b}` but holds `{}`", m.meta.branch),
                ));
            }
            models.push(m);
        }
        Self::from_models(models)
    }

    /// From fitted or loaded models (one per branch, distinct branches, same observation
    /// layout and anatomy).
    pub fn from_models(models: Vec<IrlModel>) -> Result<Self, IrlError> {
        let path_of = |m: &IrlModel| {
            m.path
                .clone()
                .unwrap_or_else(|| PathBuf::from(weights_file(&m.meta.branch)))
        };
        if let Some(first) = models.first() {
            for m in &models[1..] {
                let (a, b) = (&first.meta, &m.meta);
                let field = if a.observation.dim != b.observation.dim
                    || a.observation.tracking != b.observation.tracking
                    || a.observation.tracking_points != b.observation.tracking_points
                    || a.observation.tracking_spacing_mm != b.observation.tracking_spacing_mm
                {
                    Some("observation")
                } else if a.anatomy_id != b.anatomy_id {
                    Some("anatomy_id")
                } else {
                    None
                };
                if let Some(field) = field {
                    return Err(IrlError::model(
                        &path_of(m),
                        field,
                        format!(
                            "differs from {} (models of one reward must agree)",
                            path_of(first).display()
                        ),
                    ));
                }
            }
        }
        let mut out: Vec<(String, Arc<IrlModel>)> = Vec::new();
        for m in models {
            if out.iter().any(|(b, _)| *b == m.meta.branch) {
                return Err(IrlError::model(
                    &path_of(&m),
                    "branch",
                    format!("two models for branch `{}`", m.meta.branch),
                ));
            }
            out.push((m.meta.branch.clone(), Arc::new(m)));
        }
        Ok(IrlReward { models: out })
    }

    /// [`IrlReward::load`] then [`IrlReward::check_env`].
    pub fn load_for_env(models_dir: &Path, env: &MtEnv) -> Result<Self, IrlError> {
        let r = Self::load(models_dir)?;
        r.check_env(env)?;
        Ok(r)
    }

    /// The model of a branch.
    pub fn model(&self, branch: &str) -> Option<&IrlModel> {
        self.models
            .iter()
            .find(|(b, _)| b == branch)
            .map(|(_, m)| &**m)
    }

    /// Branches with a model.
    pub fn branches(&self) -> impl Iterator<Item = &str> {
        self.models.iter().map(|(b, _)| b.as_str())
    }

    /// Errors unless every model reads what `env` observes (anatomy, tracking mode,
    /// tracking points and spacing, observation length) and every target region of the
    /// anatomy has a model.
    pub fn check_env(&self, env: &MtEnv) -> Result<(), IrlError> {
        let cfg = env.config();
        self.check(
            &env.anatomy().id,
            env.layout(),
            cfg.tracking_spacing_mm,
            env.anatomy().regions.iter().map(|r| r.name.as_str()),
        )
    }

    /// [`IrlReward::check_env`] on parts: anatomy id, observation layout, tracking spacing
    /// (mm) and the target regions that need a model.
    pub fn check<'a>(
        &self,
        anatomy_id: &str,
        layout: &ObsLayout,
        spacing_mm: f64,
        regions: impl IntoIterator<Item = &'a str>,
    ) -> Result<(), IrlError> {
        for (_, m) in &self.models {
            let path = m
                .path
                .clone()
                .unwrap_or_else(|| PathBuf::from(weights_file(&m.meta.branch)));
            let o = &m.meta.observation;
            let tracking = match layout.devices.len() {
                1 => "single",
                _ => "dual",
            };
            let mismatch = |field: &str, model: String, env: String| {
                Err(IrlError::EnvMismatch {
                    path: path.clone(),
                    field: field.into(),
                    model,
                    env,
                })
            };
            if m.meta.anatomy_id != anatomy_id {
                return mismatch("anatomy", m.meta.anatomy_id.clone(), anatomy_id.into());
            }
            if o.tracking_points != layout.points {
                return mismatch(
                    "tracking_points",
                    o.tracking_points.to_string(),
                    layout.points.to_string(),
                );
            }
            // A single-tracking (guidewire) model reads the guidewire part of a dual
            // observation; a dual model cannot read a single one.
            if !layout.covers(&m.layout()) {
                return mismatch("tracking", o.tracking.to_string(), tracking.into());
            }
            if o.tracking_spacing_mm != spacing_mm {
                return mismatch(
                    "tracking_spacing_mm",
                    o.tracking_spacing_mm.to_string(),
                    spacing_mm.to_string(),
                );
            }
            if o.dim != m.layout().dim() {
                return mismatch(
                    "observation dim",
                    o.dim.to_string(),
                    m.layout().dim().to_string(),
                );
            }
        }
        for r in regions {
            if self.model(r).is_none() {
                return Err(IrlError::EnvMismatch {
                    path: PathBuf::from(weights_file(r)),
                    field: "branch".into(),
                    model: format!(
                        "models for {}",
                        self.branches().collect::<Vec<_>>().join(", ")
                    ),
                    env: format!("target region `{r}` without a model"),
                });
            }
        }
        Ok(())
    }

    /// R2 for a region, an observation in the model's layout (f64, as the environment
    /// builds it) and a continuous action; 0 if the region has no model or the observation
    /// has another length.
    pub fn value(&self, region: &str, obs: &[f64], action: &[f64; 4]) -> f64 {
        let Some(m) = self.model(region) else {
            return 0.0;
        };
        let obs: Vec<f32> = obs.iter().map(|&v| v as f32).collect();
        m.reward(&obs, nearest(action)).unwrap_or(0.0)
    }

    /// [`IrlReward::value`] for an observation of the environment's `layout`, re-laid as the
    /// model reads it ([`ObsLayout::project`]: a guidewire model under dual tracking sees the
    /// guidewire part); 0 if it cannot be.
    pub fn value_in(
        &self,
        region: &str,
        layout: &ObsLayout,
        obs: &[f64],
        action: &[f64; 4],
    ) -> f64 {
        let Some(m) = self.model(region) else {
            return 0.0;
        };
        let model_layout = m.layout();
        if *layout == model_layout {
            return self.value(region, obs, action);
        }
        match layout.project(obs, &model_layout) {
            Some(o) => self.value(region, &o, action),
            None => 0.0,
        }
    }
}

impl Reward for IrlReward {
    fn reset(&mut self, _ctx: &RewardContext) {}

    fn reward(&mut self, ctx: &RewardContext) -> f64 {
        self.value_in(&ctx.target.region, ctx.layout, ctx.obs_before, ctx.action)
    }
}

/// R3 (paper Eq. 6): `R1 + α·R2` with the dense reward R1 ([`DenseReward`]) and the IRL
/// reward R2 (by default [`IrlReward`]; any [`Reward`], e.g. a boxed one or a test stub),
/// α = [`SHAPING_ALPHA`] = 0.001 by default.
#[derive(Debug, Clone)]
pub struct ShapedReward<R = IrlReward> {
    pub dense: DenseReward,
    pub irl: R,
    pub alpha: f64,
}

impl<R> ShapedReward<R> {
    /// The paper's R3: default dense reward, α = 0.001.
    pub fn new(irl: R) -> Self {
        ShapedReward {
            dense: DenseReward::default(),
            irl,
            alpha: SHAPING_ALPHA,
        }
    }

    /// Any dense reward and α.
    pub fn with_parts(dense: DenseReward, irl: R, alpha: f64) -> Self {
        ShapedReward { dense, irl, alpha }
    }
}

impl ShapedReward<IrlReward> {
    /// [`IrlReward::load`] wrapped by [`ShapedReward::new`].
    pub fn load(models_dir: &Path) -> Result<Self, IrlError> {
        Ok(Self::new(IrlReward::load(models_dir)?))
    }

    /// [`IrlReward::load_for_env`] wrapped by [`ShapedReward::new`].
    pub fn load_for_env(models_dir: &Path, env: &MtEnv) -> Result<Self, IrlError> {
        Ok(Self::new(IrlReward::load_for_env(models_dir, env)?))
    }
}

impl<R: Reward + Clone + Send + 'static> Reward for ShapedReward<R> {
    fn reset(&mut self, ctx: &RewardContext) {
        self.dense.reset(ctx);
        self.irl.reset(ctx);
    }

    fn reward(&mut self, ctx: &RewardContext) -> f64 {
        self.dense.reward(ctx) + self.alpha * self.irl.reward(ctx)
    }
}
