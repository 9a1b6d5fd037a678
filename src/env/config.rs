//! The environment config (`configs/env.toml`): which anatomy, devices and simulator settings,
//! the tracking mode and the episode limits. Every default is the paper's value.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::EnvError;

/// Which devices the agent observes. In both modes it acts on both devices (paper, Methods:
/// "solely guidewire-tracking (single-tracking) and combined guidewire and catheter-tracking
/// (dual-tracking)").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Tracking {
    /// The guidewire only.
    #[default]
    Single,
    /// The guidewire and the catheter.
    Dual,
}

impl std::str::FromStr for Tracking {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "single" => Ok(Tracking::Single),
            "dual" => Ok(Tracking::Dual),
            other => Err(format!(
                "unknown tracking mode `{other}` (expected `single` or `dual`)"
            )),
        }
    }
}

impl std::fmt::Display for Tracking {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Tracking::Single => "single",
            Tracking::Dual => "dual",
        })
    }
}

/// Top level of `configs/env.toml`. Paths are relative to the TOML's directory (as in the
/// anatomy config); [`EnvConfig::load`] resolves them. Units: mm.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvConfig {
    /// Anatomy TOML.
    #[serde(default = "default_anatomy")]
    pub anatomy: PathBuf,
    /// Guidewire device TOML.
    #[serde(default = "default_guidewire")]
    pub guidewire: PathBuf,
    /// Catheter device TOML.
    #[serde(default = "default_catheter")]
    pub catheter: PathBuf,
    /// Simulator TOML (control rate, speed limits).
    #[serde(default = "default_sim")]
    pub sim: PathBuf,
    /// Observed devices.
    #[serde(default)]
    pub tracking: Tracking,
    /// Truncation after this many control steps (paper: 400, ≈ 53 s at 7.5 Hz).
    #[serde(default = "default_max_steps")]
    pub max_steps: usize,
    /// The target is reached when the guidewire tip is within this 3D distance (paper: 5 mm).
    #[serde(default = "default_threshold")]
    pub target_threshold_mm: f64,
    /// Tracking points per device, the first at the tip (paper: 3).
    #[serde(default = "default_points")]
    pub tracking_points: usize,
    /// Arc-length spacing of the tracking points along the device (mm; stEVE: 2 mm).
    #[serde(default = "default_spacing")]
    pub tracking_spacing_mm: f64,
    /// Reward penalty per newton of tip force per step (the larger device tip force,
    /// [`crate::sim::ContactForces`]): reward −= `force_penalty` × F_tip. 0 (default) = the
    /// paper's rewards; > 0 trains for gentleness (the paper's future work).
    #[serde(default)]
    pub force_penalty: f64,
    /// Perturbed starts (not in the paper): at reset each device is turned about its axis by
    /// an angle drawn uniformly in ±`start_rotation_deg` (deg) from the reset seed, so each
    /// seed is its own start and evaluations over more episodes than targets measure a
    /// policy's success rate rather than one deterministic outcome per target. 0 (default) =
    /// the paper's fixed start (both devices at rotation 0).
    #[serde(default)]
    pub start_rotation_deg: f64,
}

fn default_anatomy() -> PathBuf {
    "anatomy/kcl-mt.toml".into()
}
fn default_guidewire() -> PathBuf {
    "devices/guidewire.toml".into()
}
fn default_catheter() -> PathBuf {
    "devices/catheter.toml".into()
}
fn default_sim() -> PathBuf {
    "sim.toml".into()
}
fn default_max_steps() -> usize {
    400
}
fn default_threshold() -> f64 {
    5.0
}
fn default_points() -> usize {
    3
}
fn default_spacing() -> f64 {
    2.0
}

impl Default for EnvConfig {
    /// The paper's settings with the shipped files, relative to `configs/`.
    fn default() -> Self {
        EnvConfig {
            anatomy: default_anatomy(),
            guidewire: default_guidewire(),
            catheter: default_catheter(),
            sim: default_sim(),
            tracking: Tracking::default(),
            max_steps: default_max_steps(),
            target_threshold_mm: default_threshold(),
            tracking_points: default_points(),
            tracking_spacing_mm: default_spacing(),
            force_penalty: 0.0,
            start_rotation_deg: 0.0,
        }
    }
}

impl EnvConfig {
    /// Reads an env TOML and resolves its file paths against the TOML's directory.
    pub fn load(path: &Path) -> Result<Self, EnvError> {
        let text = std::fs::read_to_string(path).map_err(|source| EnvError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let mut cfg = Self::parse(path, &text)?;
        let base = path.parent().unwrap_or(Path::new("."));
        for p in [
            &mut cfg.anatomy,
            &mut cfg.guidewire,
            &mut cfg.catheter,
            &mut cfg.sim,
        ] {
            if p.is_relative() {
                *p = base.join(&*p);
            }
        }
        Ok(cfg)
    }

    /// Parses env TOML text (paths left as written); `path` names the source in errors.
    pub fn parse(path: &Path, text: &str) -> Result<Self, EnvError> {
        let cfg: EnvConfig = toml::from_str(text).map_err(|e| EnvError::Toml {
            path: path.to_path_buf(),
            message: toml_message(text, &e),
        })?;
        cfg.validate(path)?;
        Ok(cfg)
    }

    /// Checks the values (not the files).
    pub fn validate(&self, path: &Path) -> Result<(), EnvError> {
        if self.max_steps == 0 {
            return Err(EnvError::field(path, "max_steps", "must be at least 1"));
        }
        if !(self.target_threshold_mm.is_finite() && self.target_threshold_mm > 0.0) {
            return Err(EnvError::field(
                path,
                "target_threshold_mm",
                format!(
                    "must be a positive number, found {}",
                    self.target_threshold_mm
                ),
            ));
        }
        if self.tracking_points == 0 {
            return Err(EnvError::field(
                path,
                "tracking_points",
                "must be at least 1",
            ));
        }
        if !(self.start_rotation_deg.is_finite()
            && (0.0..=180.0).contains(&self.start_rotation_deg))
        {
            return Err(EnvError::field(
                path,
                "start_rotation_deg",
                format!(
                    "must be an angle in 0..=180 (deg), found {}",
                    self.start_rotation_deg
                ),
            ));
        }
        for (field, value, unit) in [
            ("tracking_spacing_mm", self.tracking_spacing_mm, ""),
            (
                "force_penalty",
                self.force_penalty,
                " (reward per N of tip force)",
            ),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(EnvError::field(
                    path,
                    field,
                    format!("must be a non-negative number{unit}, found {value}"),
                ));
            }
        }
        Ok(())
    }
}

/// One line: the TOML error with the offending line's text, e.g.
/// ``line 3 (`max_steps = "x"`): invalid type: string "x", expected usize``.
/// A TOML error on one line: the line number, its text and the parser's message.
pub(crate) fn toml_message(text: &str, e: &toml::de::Error) -> String {
    match e.span() {
        Some(span) if span.start <= text.len() => {
            let line = text[..span.start].matches('\n').count() + 1;
            let src = text.lines().nth(line - 1).unwrap_or("").trim();
            format!("line {line} (`{src}`): {}", e.message())
        }
        _ => e.message().to_string(),
    }
}
