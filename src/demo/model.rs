//! The demonstration data model: one [`DemoMeta`] per file, one [`DemoStep`] per control
//! step, one [`DemoSummary`] at the end. All serde (JSON in the MCAP file; the JSON Schemas in
//! `src/demo/schemas/` describe exactly these types). Units: mm, s, rad; frames: positions
//! in the simulation frame (mm), `*_2d` in fluoroscopy image coordinates (x', z', mm).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::anatomy::Split;
use crate::env::Tracking;

use super::action_set::ActionId;

/// Who drove the devices.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Demonstrator {
    /// A person at the keyboard (`mtnav record`).
    Human,
    /// The scripted demonstrator with privileged path knowledge (`mtnav record --auto`).
    Scripted,
}

impl std::fmt::Display for Demonstrator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Demonstrator::Human => "human",
            Demonstrator::Scripted => "scripted",
        })
    }
}

/// The observation vector's layout (see `env::observation`): the reader checks every step's
/// `obs` / `next_obs` has `dim` values.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObsLayoutMeta {
    /// Length of the observation vector (single tracking: 18, dual: 30).
    pub dim: usize,
    /// Tracking points per observed device (paper: 3).
    pub tracking_points: usize,
    /// Arc-length spacing of the tracking points (mm).
    pub tracking_spacing_mm: f64,
    /// Human-readable ranges, e.g.
    /// `"0..6 tracking now | 6..12 tracking prev | 12..14 target | 14..18 last action"`.
    pub description: String,
}

/// Everything about a demonstration that does not change per step. Stored in the MCAP
/// `Metadata` record [`super::METADATA_NAME`] (authoritative) and as the single message on
/// [`super::TOPIC_META`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DemoMeta {
    /// Anatomy id (e.g. `"kcl-mt"`).
    pub anatomy_id: String,
    /// Target region / branch name (`"lica"` or `"rica"`).
    pub branch: String,
    /// Target index within the region (0-based, proximal to distal).
    pub target_index: usize,
    /// Whether the target is a training or a held-out test target.
    pub target_split: Split,
    /// Target position (mm, simulation frame).
    pub target_mm: [f64; 3],
    /// The guidewire's device config (`sim::DeviceConfig` as JSON; see [`device_json`]).
    pub guidewire: serde_json::Value,
    /// The catheter's device config.
    pub catheter: serde_json::Value,
    /// The simulator config (`sim::SimConfig` as JSON), `null` if not recorded.
    #[serde(default)]
    pub sim: serde_json::Value,
    /// Control frequency (Hz; paper: 7.5).
    pub control_hz: f64,
    /// Translation speed limit the action levels scale (mm/s; paper: 40).
    pub max_translation_mm_s: f64,
    /// Rotation speed limit the action levels scale (rad/s; paper: π).
    pub max_rotation_rad_s: f64,
    /// `CARGO_PKG_VERSION` of the mtnav that recorded the file.
    pub mtnav_version: String,
    pub demonstrator: Demonstrator,
    /// [`super::ACTION_SET_ID`] of the action set the ids refer to.
    pub action_set: String,
    /// Tracking mode of the observation.
    pub tracking: Tracking,
    pub obs_layout: ObsLayoutMeta,
    /// Wall-clock start, RFC 3339 UTC (e.g. `"2024-05-01T12:00:00Z"`; see [`rfc3339_utc`]).
    pub started_at: String,
    /// Seed passed to the environment's reset.
    #[serde(default)]
    pub seed: u64,
}

/// One control step: one Gymnasium transition `obs —action→ next_obs`.
///
/// `step` counts `env.step` calls (1 for the first step); `time_s = step / control_hz` is the
/// simulated time at the end of the step, when `*_nodes`, `target_2d`, the reward and the
/// flags were taken. `obs` is the observation the action was chosen from (the reset
/// observation for step 1, otherwise the previous step's `next_obs`), exactly as the policy
/// sees it (`rl::Env`, f32); `next_obs` the one the step returned.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DemoStep {
    pub step: usize,
    pub time_s: f64,
    /// The discrete action of the step.
    pub action_id: ActionId,
    /// The normalised continuous action sent to the environment (env order
    /// `[gw_trans, gw_rot, cath_trans, cath_rot]`, each in `[−1, 1]`).
    pub action: [f64; 4],
    pub obs: Vec<f32>,
    pub next_obs: Vec<f32>,
    /// Guidewire node positions after the step, proximal to distal (mm, simulation frame).
    pub guidewire_nodes: Vec<[f64; 3]>,
    /// Catheter node positions after the step, proximal to distal.
    pub catheter_nodes: Vec<[f64; 3]>,
    /// Target (mm, simulation frame).
    pub target_mm: [f64; 3],
    /// Target in image coordinates (x', z', mm).
    pub target_2d: [f64; 2],
    /// The environment's reward of the transition.
    pub reward: f64,
    /// Named parts of the reward or diagnostics (e.g. `"path_delta_mm"`, `"step_penalty"`,
    /// `"path_length_mm"`, `"max_wall_force_n"`).
    #[serde(default)]
    pub reward_components: BTreeMap<String, f64>,
    /// The target was reached (the episode ends, Gymnasium `terminated`).
    pub terminated: bool,
    /// The episode was cut (timeout, simulation error; Gymnasium `truncated`).
    pub truncated: bool,
    /// The guidewire tip is within the target threshold.
    pub success: bool,
}

/// The end of a demonstration, written by [`super::DemoWriter::finish`] (or by the drop guard,
/// then with `complete = false`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DemoSummary {
    /// Steps written.
    pub steps: usize,
    /// The target was reached.
    pub success: bool,
    /// `steps / control_hz` (s) — the paper's procedure time for a successful demo.
    pub procedure_time_s: f64,
    /// `1 − remaining / initial` guidewire-tip path length to the target (paper's path
    /// ratio, as a fraction); `None` if unknown (drop guard).
    pub path_ratio: Option<f64>,
    /// Largest wall normal force on any node over the demo (N); `None` if unknown.
    pub max_contact_force_n: Option<f64>,
    /// Why it ended: `"target"`, `"timeout"`, `"sim_error"`, `"quit"`, `"interrupted"`, ….
    pub end_reason: String,
    /// `true` when written by `finish`; `false` when the writer was dropped (quit, panic)
    /// and the summary was made from the steps written so far.
    pub complete: bool,
}

/// One demonstration read back.
#[derive(Debug, Clone, PartialEq)]
pub struct Demo {
    /// The file it was read from.
    pub path: std::path::PathBuf,
    pub meta: DemoMeta,
    pub steps: Vec<DemoStep>,
    pub summary: DemoSummary,
}

/// A device (or any serialisable) config as the JSON value stored in [`DemoMeta`].
pub fn device_json<T: Serialize>(config: &T) -> serde_json::Value {
    serde_json::to_value(config).unwrap_or(serde_json::Value::Null)
}

/// `seconds` since the Unix epoch as RFC 3339 UTC, e.g. `"2024-05-01T12:00:00Z"`.
pub fn rfc3339_utc(seconds: u64) -> String {
    let days = (seconds / 86_400) as i64;
    let rem = seconds % 86_400;
    let (y, m, d) = civil_from_days(days);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z",
        rem / 3600,
        (rem / 60) % 60,
        rem % 60
    )
}

/// The current wall-clock time as RFC 3339 UTC.
pub fn now_rfc3339() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    rfc3339_utc(secs)
}

/// Days since 1970-01-01 → (year, month, day) in the proleptic Gregorian calendar
/// (H. Hinnant's `civil_from_days`).
fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    (if m <= 2 { y + 1 } else { y }, m, d)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rfc3339_known_dates() {
        assert_eq!(rfc3339_utc(0), "1970-01-01T00:00:00Z");
        assert_eq!(rfc3339_utc(951_782_400), "2000-02-29T00:00:00Z");
        assert_eq!(rfc3339_utc(1_714_564_800), "2024-05-01T12:00:00Z");
    }
}
