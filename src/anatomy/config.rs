//! The anatomy config (TOML): which files, the frame remap, insertion, fluoroscopy angles and
//! target regions. A new anatomy is a new TOML plus its data; no code change.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::AnatomyError;

/// Top level of an anatomy TOML (see `configs/anatomy/kcl-mt.toml` for a documented example).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AnatomyConfig {
    /// Short identifier recorded in demonstrations and runs, e.g. "kcl-mt".
    pub id: String,
    #[serde(default)]
    pub description: String,
    /// Directory of `.mrk.json` centreline curves, relative to the TOML.
    pub centerlines: PathBuf,
    /// Optional lumen surface (OBJ), relative to the TOML; used to check the lumen model.
    #[serde(default)]
    pub mesh: Option<PathBuf>,
    /// Curve ends closer than this to another curve join it (mm).
    #[serde(default = "default_junction_tolerance")]
    pub junction_tolerance_mm: f64,
    pub frame: FrameConfig,
    pub insertion: InsertionConfig,
    pub fluoroscopy: FluoroscopyConfig,
    #[serde(default)]
    pub lumen: LumenConfig,
    #[serde(default)]
    pub target_region: Vec<TargetRegionConfig>,
}

fn default_junction_tolerance() -> f64 {
    1.0
}

/// Map from the data's raw frame to the simulation frame: `sim = remap * raw`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrameConfig {
    pub remap: [[f64; 3]; 3],
}

/// Where and in which direction the devices enter (simulation frame, mm).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InsertionConfig {
    pub point_mm: [f64; 3],
    pub direction: [f64; 3],
}

/// Where the lumen radius of each centreline point comes from.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RadiusSource {
    /// The curve file's `Radius` measurement as is.
    #[default]
    Centerline,
    /// Measured on the surface mesh (see `anatomy::mesh_radius`).
    Mesh,
}

/// How the lumen radius per centreline point is obtained.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LumenConfig {
    #[serde(default)]
    pub radius: RadiusSource,
    /// Rays per centreline point when measuring on the mesh.
    #[serde(default = "default_rays")]
    pub rays: usize,
}

impl Default for LumenConfig {
    fn default() -> Self {
        LumenConfig {
            radius: RadiusSource::Centerline,
            rays: default_rays(),
        }
    }
}

fn default_rays() -> usize {
    16
}

/// Fluoroscopy view: rotate about z, then about x (degrees), then drop y.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FluoroscopyConfig {
    pub rot_z_deg: f64,
    pub rot_x_deg: f64,
}

/// `count` evenly spaced centreline targets on `branch` between two arc lengths (mm), split
/// into training and held-out points by index (`i % test_every == test_offset` is held out).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetRegionConfig {
    pub name: String,
    pub branch: String,
    pub arc_start_mm: f64,
    pub arc_end_mm: f64,
    pub count: usize,
    pub test_every: usize,
    pub test_offset: usize,
}

impl AnatomyConfig {
    /// Reads and parses an anatomy TOML.
    pub fn load(path: &Path) -> Result<Self, AnatomyError> {
        let text = std::fs::read_to_string(path).map_err(|source| AnatomyError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(path, &text)
    }

    /// Parses anatomy TOML text; `path` names the source in errors and anchors relative paths.
    pub fn parse(path: &Path, text: &str) -> Result<Self, AnatomyError> {
        let config: AnatomyConfig = toml::from_str(text).map_err(|e| AnatomyError::Toml {
            path: path.to_path_buf(),
            message: e.message().to_string(),
        })?;
        config.validate(path)?;
        Ok(config)
    }

    fn validate(&self, path: &Path) -> Result<(), AnatomyError> {
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        if !self.frame.remap.iter().all(|row| finite(row)) {
            return Err(AnatomyError::field(
                path,
                "frame.remap",
                "must be finite numbers",
            ));
        }
        if !finite(&self.insertion.point_mm) {
            return Err(AnatomyError::field(
                path,
                "insertion.point_mm",
                "must be finite numbers",
            ));
        }
        let d = self.insertion.direction;
        if !finite(&d) || (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) < 1e-12 {
            return Err(AnatomyError::field(
                path,
                "insertion.direction",
                "must be a finite, non-zero vector",
            ));
        }
        if !(self.fluoroscopy.rot_z_deg.is_finite() && self.fluoroscopy.rot_x_deg.is_finite()) {
            return Err(AnatomyError::field(
                path,
                "fluoroscopy",
                "angles must be finite numbers",
            ));
        }
        if !(self.junction_tolerance_mm.is_finite() && self.junction_tolerance_mm >= 0.0) {
            return Err(AnatomyError::field(
                path,
                "junction_tolerance_mm",
                "must be a non-negative number",
            ));
        }
        if self.lumen.radius == RadiusSource::Mesh && self.mesh.is_none() {
            return Err(AnatomyError::field(
                path,
                "lumen.radius",
                "\"mesh\" needs a `mesh` file",
            ));
        }
        if self.lumen.rays < 4 {
            return Err(AnatomyError::field(
                path,
                "lumen.rays",
                "need at least 4 rays",
            ));
        }
        for (i, r) in self.target_region.iter().enumerate() {
            let f = |name: &str| format!("target_region[{i}].{name}");
            if r.count < 2 {
                return Err(AnatomyError::field(
                    path,
                    f("count"),
                    "need at least 2 targets",
                ));
            }
            if r.test_every == 0 || r.test_offset >= r.test_every {
                return Err(AnatomyError::field(
                    path,
                    f("test_every"),
                    "need test_every >= 1 and test_offset < test_every",
                ));
            }
            if !(r.arc_start_mm.is_finite()
                && r.arc_end_mm.is_finite()
                && r.arc_start_mm < r.arc_end_mm)
            {
                return Err(AnatomyError::field(
                    path,
                    f("arc_start_mm"),
                    "need finite arc_start_mm < arc_end_mm",
                ));
            }
        }
        Ok(())
    }
}
