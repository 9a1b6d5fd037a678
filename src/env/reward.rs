//! Rewards plug into the environment through [`Reward`]. The dense reward of Karstensen et
//! al. 2023 (paper Eq. R1) is [`DenseReward`]; the IRL (R2) and shaped (R3) rewards implement
//! the same trait.

use crate::anatomy::{Anatomy, TargetRegion, Vec3};

use super::{ACT_DIM, ObsLayout, TargetRef};

/// Everything a reward may use for one transition (or, at reset, the initial state: then
/// `obs_before == obs_after`, the action is zero and the path lengths are equal).
#[derive(Debug, Clone, Copy)]
pub struct RewardContext<'a> {
    pub anatomy: &'a Anatomy,
    pub target: &'a TargetRef,
    /// The region the target lies in (e.g. "lica", "rica": R2 picks its network by it).
    pub region: &'a TargetRegion,
    /// Target position (mm, 3D).
    pub target_point: Vec3,
    /// Observation before the step (normalised, layout `layout`).
    pub obs_before: &'a [f64],
    /// Observation after the step.
    pub obs_after: &'a [f64],
    pub layout: &'a ObsLayout,
    /// The (clamped) normalised action of the step.
    pub action: &'a [f64; ACT_DIM],
    /// Centreline path length guidewire tip → target before the step (mm).
    pub path_length_before: f64,
    /// The same after the step (mm).
    pub path_length_after: f64,
    /// The guidewire tip is within the threshold of the target after the step.
    pub target_reached: bool,
    /// Control steps taken in the episode, this one included (0 at reset).
    pub step: usize,
}

/// A reward function. Object safe: the environment holds a `Box<dyn Reward + Send>`.
/// Implementors that are `Clone + Send + 'static` get [`RewardClone`] for free, which makes
/// the boxed reward (and so the environment) `Clone`.
pub trait Reward: RewardClone {
    /// Called at the start of each episode (after the environment is reset).
    fn reset(&mut self, ctx: &RewardContext);
    /// The reward of the transition described by `ctx`.
    fn reward(&mut self, ctx: &RewardContext) -> f64;
}

/// Boxed cloning for rewards (blanket-implemented for every `Reward + Clone + Send`).
pub trait RewardClone {
    fn clone_box(&self) -> Box<dyn Reward + Send>;
}

impl<T: Reward + Clone + Send + 'static> RewardClone for T {
    fn clone_box(&self) -> Box<dyn Reward + Send> {
        Box::new(self.clone())
    }
}

impl Clone for Box<dyn Reward + Send> {
    fn clone(&self) -> Self {
        // The inner reward's clone (the box itself is a `RewardClone` too).
        (**self).clone_box()
    }
}

/// A boxed reward is a reward (so combinators such as `irl::ShapedReward` take any R2).
impl Reward for Box<dyn Reward + Send> {
    fn reset(&mut self, ctx: &RewardContext) {
        (**self).reset(ctx)
    }
    fn reward(&mut self, ctx: &RewardContext) -> f64 {
        (**self).reward(ctx)
    }
}

/// Paper Eq. R1: `−0.005 − 0.001·Δpathlength + (1.0 if target reached)`, with Δpathlength
/// the change of the guidewire tip's centreline path length to the target (mm) over the step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DenseReward {
    /// Per-step cost (paper: 0.005).
    pub step_cost: f64,
    /// Weight of the path length change, per mm (paper: 0.001).
    pub path_factor: f64,
    /// Bonus when the target is reached (paper: 1.0).
    pub target_bonus: f64,
}

impl Default for DenseReward {
    fn default() -> Self {
        DenseReward {
            step_cost: 0.005,
            path_factor: 0.001,
            target_bonus: 1.0,
        }
    }
}

impl Reward for DenseReward {
    fn reset(&mut self, _ctx: &RewardContext) {}

    fn reward(&mut self, ctx: &RewardContext) -> f64 {
        let delta = ctx.path_length_after - ctx.path_length_before;
        let bonus = if ctx.target_reached {
            self.target_bonus
        } else {
            0.0
        };
        -self.step_cost - self.path_factor * delta + bonus
    }
}
