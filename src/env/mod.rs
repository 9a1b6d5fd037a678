//! The navigation environment (Gymnasium semantics) on top of the simulator: observation,
//! reward, termination, truncation and info, assembled from small typed parts as in stEVE
//! (Karstensen et al.): [`observation`], [`action`], [`reward`], [`termination`],
//! [`truncation`], [`info`], with [`target`] for the targets and [`pathlength`] for the
//! centreline distance the dense reward and the path ratio use.
//!
//! An episode: [`MtEnv::reset_to`] (or [`rl::Env::reset`], which draws
//! the side and a target of the reset split from the seed) puts both devices back at the
//! insertion point; each [`MtEnv::step_checked`] applies one control step (1/7.5 s) of the
//! normalised action. The episode terminates when the guidewire tip is within
//! `target_threshold_mm` of the target (3D) and is truncated after `max_steps` steps or when
//! the simulation fails (info `sim_error`). Stepping after the end is an error: reset first.
//!
//! The observation layout is documented in [`observation`]; the action is
//! `[guidewire translation, guidewire rotation, catheter translation, catheter rotation]` in
//! `[−1, 1]`, scaled to 40 mm/s and π rad/s (from the simulator config).

pub mod action;
pub mod config;
mod error;
pub mod info;
pub mod observation;
pub mod pathlength;
pub mod reward;
pub mod target;
pub mod termination;
pub mod truncation;

use std::path::Path;
use std::sync::Arc;

use crate::anatomy::{Anatomy, Split, TargetRegion, Vec3};
use crate::lumen::Lumen;
use crate::rl;
use crate::sim::{DeviceConfig, DeviceId, SimConfig, Simulator};

pub use action::{ACT_DIM, clamp_action, to_actuation};
pub use config::{EnvConfig, Tracking};
pub use error::EnvError;
pub use info::Info;
pub use observation::{Normaliser, ObsLayout, Observation};
pub use pathlength::PathLengths;
pub use reward::{DenseReward, Reward, RewardClone, RewardContext};
pub use target::{TargetRef, draw_target, list_targets};
pub use termination::TargetReached;
pub use truncation::Truncation;

/// A normalised observation (layout: [`ObsLayout`], see [`observation`]).
pub type Obs = Vec<f64>;

/// The result of one step: Gymnasium's `(obs, reward, terminated, truncated, info)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Transition {
    pub obs: Obs,
    pub reward: f64,
    /// The target was reached (no bootstrapping from `obs`).
    pub terminated: bool,
    /// Time limit or simulation failure (`info.sim_error`).
    pub truncated: bool,
    pub info: Info,
}

/// The guidewire + catheter navigation environment. Cloning is cheap: the anatomy, lumen
/// grid and distance fields are shared; the simulator state and the reward are copied.
#[derive(Clone)]
pub struct MtEnv {
    cfg: EnvConfig,
    anatomy: Arc<Anatomy>,
    lumen: Arc<Lumen>,
    paths: Arc<PathLengths>,
    sim: Simulator,
    obs: Observation,
    reward: Box<dyn Reward + Send>,
    termination: TargetReached,
    truncation: Truncation,
    reset_split: Split,
    target: TargetRef,
    /// Region index in the anatomy and the target's index within the whole region.
    region_idx: usize,
    target_idx: usize,
    target_point: Vec3,
    info: Info,
    done: bool,
}

impl std::fmt::Debug for MtEnv {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MtEnv")
            .field("anatomy", &self.anatomy.id)
            .field("tracking", &self.cfg.tracking)
            .field("target", &self.target.to_string())
            .field("info", &self.info)
            .finish_non_exhaustive()
    }
}

impl MtEnv {
    /// Loads `configs/env.toml`-style config and every file it names; dense reward (R1).
    pub fn load(path: &Path) -> Result<Self, EnvError> {
        Self::from_config(EnvConfig::load(path)?)
    }

    /// Loads the anatomy, devices and simulator settings named by `cfg` (paths as given).
    pub fn from_config(cfg: EnvConfig) -> Result<Self, EnvError> {
        // The small device / simulator files first: an impossible combination is refused
        // before the anatomy and its lumen grid are built.
        let gw = DeviceConfig::load(&cfg.guidewire)?;
        let cath = DeviceConfig::load(&cfg.catheter)?;
        let sim_cfg = SimConfig::load(&cfg.sim)?;
        crate::sim::device::check_compatible(
            (&cfg.guidewire, &gw),
            (&cfg.catheter, &cath),
            (&cfg.sim, &sim_cfg),
        )?;
        let anatomy = Arc::new(Anatomy::load(&cfg.anatomy)?);
        let lumen = Arc::new(Lumen::new(&anatomy));
        Self::new(cfg, anatomy, lumen, gw, cath, sim_cfg)
    }

    /// An environment on already loaded parts (the file paths in `cfg` are not read). The
    /// anatomy needs at least one training target. Precomputes one distance field per target
    /// and resets to the first training target. Dense reward (R1).
    pub fn new(
        cfg: EnvConfig,
        anatomy: Arc<Anatomy>,
        lumen: Arc<Lumen>,
        guidewire: DeviceConfig,
        catheter: DeviceConfig,
        sim_cfg: SimConfig,
    ) -> Result<Self, EnvError> {
        cfg.validate(Path::new("<env config>"))?;
        let first = list_targets(&anatomy, Split::Train)
            .into_iter()
            .next()
            .ok_or_else(|| EnvError::AnatomyContent {
                anatomy: anatomy.id.clone(),
                cause: "no training targets (add a [[target_region]])".into(),
            })?;
        let (region, target) = first.resolve(&anatomy)?;
        let (region_idx, target_idx, target_point) =
            (region_index(&anatomy, region), target.index, target.point);
        let paths = Arc::new(PathLengths::new(&anatomy));
        let sim = Simulator::new(&anatomy, lumen.clone(), guidewire, catheter, sim_cfg);
        let layout = ObsLayout::new(cfg.tracking, cfg.tracking_points);
        let obs = Observation::new(layout, Normaliser::new(&anatomy), cfg.tracking_spacing_mm);
        let info = Info {
            target: first.clone(),
            seed: 0,
            success: false,
            steps: 0,
            procedure_time_s: 0.0,
            path_length_mm: 0.0,
            initial_path_length_mm: 0.0,
            path_ratio: 0.0,
            max_contact_force_n: 0.0,
            tip_force_n: 0.0,
            tip_force_mean_n: 0.0,
            tip_force_max_n: 0.0,
            wall_force_max_n: 0.0,
            unconverged_substeps: 0,
            guidewire_tip: [0.0; 3],
            catheter_tip: [0.0; 3],
            sim_error: None,
        };
        let mut env = MtEnv {
            termination: TargetReached {
                threshold_mm: cfg.target_threshold_mm,
            },
            truncation: Truncation {
                max_steps: cfg.max_steps,
            },
            cfg,
            anatomy,
            lumen,
            paths,
            sim,
            obs,
            reward: Box::new(DenseReward::default()),
            reset_split: Split::Train,
            target: first.clone(),
            region_idx,
            target_idx,
            target_point,
            info,
            done: false,
        };
        env.reset_to(&first, 0)?;
        Ok(env)
    }

    /// Replaces the reward (takes effect from the next reset; R1 is the default).
    pub fn with_reward(mut self, reward: Box<dyn Reward + Send>) -> Self {
        self.reward = reward;
        self
    }

    /// A copy of the reward (e.g. for an environment on another anatomy).
    pub fn clone_reward(&self) -> Box<dyn Reward + Send> {
        self.reward.clone()
    }

    /// Replaces the reward (takes effect from the next reset).
    pub fn set_reward(&mut self, reward: Box<dyn Reward + Send>) {
        self.reward = reward;
    }

    /// Which split [`rl::Env::reset`] draws targets from (default: training).
    pub fn set_reset_split(&mut self, split: Split) -> Result<(), EnvError> {
        if list_targets(&self.anatomy, split).is_empty() {
            return Err(EnvError::AnatomyContent {
                anatomy: self.anatomy.id.clone(),
                cause: format!("no {split:?} targets"),
            });
        }
        self.reset_split = split;
        Ok(())
    }

    pub fn reset_split(&self) -> Split {
        self.reset_split
    }

    /// Starts an episode navigating to `target`. The simulator's initial state is
    /// deterministic, the same for every seed unless `start_rotation_deg` > 0 (then the seed
    /// draws both devices' initial rotations, [`start_rotation`]); `seed` is recorded in the
    /// info.
    pub fn reset_to(&mut self, target: &TargetRef, seed: u64) -> Result<Obs, EnvError> {
        let (region, t) = target.resolve(&self.anatomy)?;
        self.region_idx = region_index(&self.anatomy, region);
        self.target_idx = t.index;
        self.target_point = t.point;
        self.target = target.clone();
        self.sim
            .reset_turned(start_rotation(self.cfg.start_rotation_deg, seed));
        self.obs.reset(&self.sim, &self.anatomy, &self.target_point);
        let gw = self.sim.tip(DeviceId::Guidewire);
        let path = self.path_length_from(&gw);
        let reached = self.termination.check(&gw, &self.target_point);
        let forces = self.sim.contact_forces();
        self.info = Info {
            target: target.clone(),
            seed,
            success: false,
            steps: 0,
            procedure_time_s: 0.0,
            path_length_mm: path,
            initial_path_length_mm: path,
            path_ratio: 0.0,
            max_contact_force_n: self.sim.max_normal_force(),
            tip_force_n: forces.max_tip(),
            tip_force_mean_n: forces.max_tip(),
            tip_force_max_n: forces.max_tip(),
            wall_force_max_n: forces.total,
            unconverged_substeps: 0,
            guidewire_tip: gw.into(),
            catheter_tip: self.sim.tip(DeviceId::Catheter).into(),
            sim_error: None,
        };
        self.done = false;
        let obs = self.obs.vector();
        let zero = [0.0; ACT_DIM];
        let ctx = RewardContext {
            anatomy: &self.anatomy,
            target: &self.target,
            region: &self.anatomy.regions[self.region_idx],
            target_point: self.target_point,
            obs_before: &obs,
            obs_after: &obs,
            layout: &self.obs.layout,
            action: &zero,
            path_length_before: path,
            path_length_after: path,
            target_reached: reached,
            step: 0,
        };
        self.reward.reset(&ctx);
        Ok(obs)
    }

    /// One control step with a normalised action (clamped to `[−1, 1]`). A NaN or infinite
    /// action is an error and leaves the episode untouched; a simulation failure truncates
    /// the episode (`info.sim_error`; the observation and tips are the last valid ones and the
    /// reward sees no motion, R1 = −0.005). Stepping after the episode ended is
    /// [`EnvError::EpisodeOver`].
    pub fn step_checked(&mut self, action: &[f64; ACT_DIM]) -> Result<Transition, EnvError> {
        if self.done {
            return Err(EnvError::EpisodeOver);
        }
        let a = clamp_action(action)?;
        let obs_before = self.obs.vector();
        let path_before = self.info.path_length_mm;
        let result = self.sim.step(to_actuation(&a, self.sim.config()));
        self.info.steps += 1;
        let (path_after, reached) = match result {
            Ok(stats) => {
                self.obs.step(&self.sim, &self.anatomy, &a);
                let gw = self.sim.tip(DeviceId::Guidewire);
                let force = stats.max_normal_force.max(self.sim.max_normal_force());
                self.info.max_contact_force_n = self.info.max_contact_force_n.max(force);
                self.info.unconverged_substeps += stats.substeps - stats.converged_substeps;
                let forces = self.sim.contact_forces();
                let tip = forces.max_tip();
                let info = &mut self.info;
                info.tip_force_n = tip;
                // Running mean over the steps simulated (the reset state is step 0).
                info.tip_force_mean_n += (tip - info.tip_force_mean_n) / (info.steps as f64 + 1.0);
                info.tip_force_max_n = info.tip_force_max_n.max(tip);
                info.wall_force_max_n = info.wall_force_max_n.max(forces.total);
                self.info.guidewire_tip = gw.into();
                self.info.catheter_tip = self.sim.tip(DeviceId::Catheter).into();
                (
                    self.path_length_from(&gw),
                    self.termination.check(&gw, &self.target_point),
                )
            }
            Err(e) => {
                // The simulator state is unusable: keep the last valid observation and tips.
                self.info.sim_error = Some(e.to_string());
                (path_before, false)
            }
        };
        let obs = self.obs.vector();
        let ctx = RewardContext {
            anatomy: &self.anatomy,
            target: &self.target,
            region: &self.anatomy.regions[self.region_idx],
            target_point: self.target_point,
            obs_before: &obs_before,
            obs_after: &obs,
            layout: &self.obs.layout,
            action: &a,
            path_length_before: path_before,
            path_length_after: path_after,
            target_reached: reached,
            step: self.info.steps,
        };
        let reward = self.reward.reward(&ctx) - self.cfg.force_penalty * self.info.tip_force_n;
        let terminated = reached;
        let truncated = self
            .truncation
            .check(self.info.steps, self.info.sim_error.is_some());
        let info = &mut self.info;
        info.success = reached;
        info.procedure_time_s = info.steps as f64 / self.sim.config().control_hz;
        info.path_length_mm = path_after;
        info.path_ratio = info::path_ratio(path_after, info.initial_path_length_mm);
        self.done = terminated || truncated;
        Ok(Transition {
            obs,
            reward,
            terminated,
            truncated,
            info: self.info.clone(),
        })
    }

    /// Centreline path length from a point (snapped) to the current target (mm).
    pub fn path_length_from(&self, p: &Vec3) -> f64 {
        self.paths
            .path_length(&self.anatomy, self.region_idx, self.target_idx, p)
    }

    // ---- read-out ----

    pub fn config(&self) -> &EnvConfig {
        &self.cfg
    }

    pub fn sim(&self) -> &Simulator {
        &self.sim
    }

    pub fn anatomy(&self) -> &Arc<Anatomy> {
        &self.anatomy
    }

    pub fn lumen(&self) -> &Arc<Lumen> {
        &self.lumen
    }

    /// The distance fields of all targets (shared between clones).
    pub fn path_lengths(&self) -> &Arc<PathLengths> {
        &self.paths
    }

    /// The current episode's target.
    pub fn target(&self) -> &TargetRef {
        &self.target
    }

    /// The current target's region.
    pub fn target_region(&self) -> &TargetRegion {
        &self.anatomy.regions[self.region_idx]
    }

    /// The current target's position (mm, 3D).
    pub fn target_point(&self) -> Vec3 {
        self.target_point
    }

    pub fn layout(&self) -> &ObsLayout {
        &self.obs.layout
    }

    pub fn normaliser(&self) -> &Normaliser {
        &self.obs.normaliser
    }

    /// The current observation.
    pub fn obs(&self) -> Obs {
        self.obs.vector()
    }

    /// The info after the last reset or step.
    pub fn info(&self) -> &Info {
        &self.info
    }

    /// The episode has terminated or been truncated.
    pub fn is_done(&self) -> bool {
        self.done
    }
}

/// Both devices' initial rotations (rad, [guidewire, catheter]) for reset `seed`: uniform in
/// ±`max_deg` degrees, independent of the seed's target draw ([`draw_target`]); zero when
/// `max_deg` is 0.
pub fn start_rotation(max_deg: f64, seed: u64) -> [f64; 2] {
    use rand::{Rng, SeedableRng};
    if max_deg <= 0.0 {
        return [0.0; 2];
    }
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed ^ 0x5747_2a7e_0000_0000);
    let m = max_deg.to_radians();
    [rng.random_range(-m..=m), rng.random_range(-m..=m)]
}

fn region_index(anatomy: &Anatomy, region: &TargetRegion) -> usize {
    anatomy
        .regions
        .iter()
        .position(|r| r.name == region.name)
        .unwrap_or(0)
}

impl rl::Env for MtEnv {
    fn obs_dim(&self) -> usize {
        self.obs.layout.dim()
    }

    fn act_dim(&self) -> usize {
        ACT_DIM
    }

    /// Draws the side and a target of the reset split from `seed` ([`draw_target`]).
    fn reset(&mut self, seed: u64) -> Vec<f32> {
        let target = draw_target(&self.anatomy, self.reset_split, seed)
            .unwrap_or_else(|| self.target.clone());
        let obs = match self.reset_to(&target, seed) {
            Ok(o) => o,
            // Unreachable: the target was drawn from the anatomy (or is the current one).
            Err(_) => self.obs.vector(),
        };
        to_f32(&obs)
    }

    /// A bad action (wrong length, NaN, infinite) or stepping after the end truncates the
    /// episode with info `sim_error` = the error text and reward 0; never panics.
    fn step(&mut self, action: &[f32]) -> rl::Step {
        let mut a = [f64::NAN; ACT_DIM];
        let err = if action.len() == ACT_DIM {
            for (x, &y) in a.iter_mut().zip(action) {
                *x = f64::from(y);
            }
            None
        } else {
            Some(EnvError::ActionLength {
                got: action.len(),
                expected: ACT_DIM,
            })
        };
        let result = match err {
            Some(e) => Err(e),
            None => self.step_checked(&a),
        };
        match result {
            Ok(t) => rl::Step {
                obs: to_f32(&t.obs),
                reward: t.reward,
                terminated: t.terminated,
                truncated: t.truncated,
            },
            Err(e) => {
                self.info.sim_error = Some(e.to_string());
                self.done = true;
                rl::Step {
                    obs: to_f32(&self.obs.vector()),
                    reward: 0.0,
                    terminated: false,
                    truncated: true,
                }
            }
        }
    }
}

fn to_f32(v: &[f64]) -> Vec<f32> {
    v.iter().map(|&x| x as f32).collect()
}
