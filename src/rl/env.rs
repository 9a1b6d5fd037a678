//! The environment interface SAC trains on (Gymnasium-like, continuous actions in [−1, 1]).

/// Result of one environment step.
#[derive(Clone, Debug, PartialEq)]
pub struct Step {
    /// Observation after the step (`obs_dim` values).
    pub obs: Vec<f32>,
    /// Reward for the transition.
    pub reward: f64,
    /// The episode ended in a terminal state (no bootstrapping from `obs`).
    pub terminated: bool,
    /// The episode was cut off (time limit); `obs` is still bootstrapped from.
    pub truncated: bool,
}

/// A single-agent environment with a flat observation vector and a continuous action vector.
///
/// Actions are normalised to `[−1, 1]` per dimension; the environment scales them to its own
/// units. `reset` must be deterministic for a given seed, and `step` deterministic given the
/// state and action.
pub trait Env {
    /// Length of the observation vector.
    fn obs_dim(&self) -> usize;
    /// Length of the action vector.
    fn act_dim(&self) -> usize;
    /// Starts a new episode from `seed` and returns the first observation.
    fn reset(&mut self, seed: u64) -> Vec<f32>;
    /// Applies `action` (`act_dim` values in `[−1, 1]`) and advances one control step.
    fn step(&mut self, action: &[f32]) -> Step;
}
