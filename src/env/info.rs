//! Episode information (paper's metrics): success, procedure time, path ratio, contact force.

use serde::{Deserialize, Serialize};

use super::TargetRef;

/// The state of the episode after the last reset or step. Units: s, mm, N.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Info {
    /// The target of the episode.
    pub target: TargetRef,
    /// The seed passed to reset.
    pub seed: u64,
    /// The target was reached (the episode terminated).
    pub success: bool,
    /// Control steps since reset.
    pub steps: usize,
    /// `steps / control_hz` (s) — the paper's procedure time for a successful episode.
    pub procedure_time_s: f64,
    /// Guidewire tip → target path length along the centrelines now (mm).
    pub path_length_mm: f64,
    /// The same at reset (mm).
    pub initial_path_length_mm: f64,
    /// `1 − remaining / initial` path length (1 when the initial length is 0).
    pub path_ratio: f64,
    /// Largest wall normal force on any node over the episode (N). A per-node penalty
    /// force: it depends on the node spacing; the tip and wall forces below do not.
    pub max_contact_force_n: f64,
    /// Tip force at the end of the last step: the larger of the two devices' (N, see
    /// [`crate::sim::ContactForces`]).
    #[serde(default)]
    pub tip_force_n: f64,
    /// Mean of `tip_force_n` over the episode's steps (N).
    #[serde(default)]
    pub tip_force_mean_n: f64,
    /// Largest `tip_force_n` of the episode (N).
    #[serde(default)]
    pub tip_force_max_n: f64,
    /// Largest total wall force (Σ over the devices' length) at the end of a step (N).
    #[serde(default)]
    pub wall_force_max_n: f64,
    /// Substeps of the episode whose solve still missed the force tolerance after the
    /// simulator's retries (kept, so counted here; 0 = every substep was in equilibrium).
    #[serde(default)]
    pub unconverged_substeps: usize,
    /// Guidewire tip (mm, simulation frame).
    pub guidewire_tip: [f64; 3],
    /// Catheter tip (mm, simulation frame).
    pub catheter_tip: [f64; 3],
    /// The simulation (or the action) failed and the episode was truncated: the error text.
    pub sim_error: Option<String>,
}

/// `1 − remaining / initial`, 1 for a zero initial path.
pub fn path_ratio(remaining: f64, initial: f64) -> f64 {
    if initial > 1e-9 {
        1.0 - remaining / initial
    } else {
        1.0
    }
}
