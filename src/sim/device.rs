//! Device models (guidewire, catheter): geometry, stiffness and tip shape, loaded from TOML.

use std::path::Path;

use serde::{Deserialize, Serialize};

/// One elongated device, as in `configs/devices/*.toml`. Units: mm, MPa, rad.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DeviceConfig {
    pub name: String,
    pub outer_diameter_mm: f64,
    /// 0 for a solid wire.
    pub inner_diameter_mm: f64,
    pub youngs_modulus_mpa: f64,
    /// Usable length: the most that can be inserted (mm).
    pub length_mm: f64,
    /// Rest curvature radius of the shaped distal tip (mm).
    pub tip_radius_mm: f64,
    /// Total turning angle of the shaped tip (rad); the curved part is radius × angle long.
    pub tip_angle_rad: f64,
    /// Poisson ratio ν of the material, for the shear modulus G = E / (2(1 + ν)) of the
    /// torsional stiffness (nitinol ≈ 0.33, polymer catheter shafts ≈ 0.4).
    #[serde(default = "default_poisson")]
    pub poisson_ratio: f64,
}

fn default_poisson() -> f64 {
    0.33
}

/// A device or simulator config could not be used.
#[derive(Debug, thiserror::Error)]
pub enum DeviceError {
    #[error("{path}: cannot read: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: invalid config: {message}")]
    Invalid { path: String, message: String },
}

/// Reads and parses a TOML config file; errors name the file (and toml's message the key).
pub(crate) fn load_toml<T: serde::de::DeserializeOwned>(
    path: &Path,
) -> Result<(T, String), DeviceError> {
    let name = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| DeviceError::Io {
        path: name.clone(),
        source,
    })?;
    let cfg = toml::from_str(&text).map_err(|e| DeviceError::Invalid {
        path: name.clone(),
        message: e.message().to_string(),
    })?;
    Ok((cfg, name))
}

impl DeviceConfig {
    pub fn load(path: &Path) -> Result<Self, DeviceError> {
        let (cfg, name): (DeviceConfig, String) = load_toml(path)?;
        let positive = [
            ("outer_diameter_mm", cfg.outer_diameter_mm),
            ("youngs_modulus_mpa", cfg.youngs_modulus_mpa),
            ("length_mm", cfg.length_mm),
            ("tip_radius_mm", cfg.tip_radius_mm),
        ];
        for (field, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(DeviceError::Invalid {
                    path: name,
                    message: format!("`{field}` must be a positive number, found {v}"),
                });
            }
        }
        if !(cfg.inner_diameter_mm >= 0.0 && cfg.inner_diameter_mm < cfg.outer_diameter_mm) {
            return Err(DeviceError::Invalid {
                path: name,
                message: "`inner_diameter_mm` must be in [0, outer_diameter_mm)".into(),
            });
        }
        if !(cfg.tip_angle_rad.is_finite() && cfg.tip_angle_rad >= 0.0) {
            return Err(DeviceError::Invalid {
                path: name,
                message: "`tip_angle_rad` must be a non-negative number".into(),
            });
        }
        if !(cfg.poisson_ratio.is_finite() && (0.0..0.5).contains(&cfg.poisson_ratio)) {
            return Err(DeviceError::Invalid {
                path: name,
                message: format!(
                    "`poisson_ratio` must be in [0, 0.5), found {}",
                    cfg.poisson_ratio
                ),
            });
        }
        Ok(cfg)
    }

    /// Torsional stiffness GJ (N·mm²) of the round section: G = E / (2(1 + ν)) and
    /// J = 2I, so GJ = EI / (1 + ν).
    pub fn torsional_stiffness(&self) -> f64 {
        self.bending_stiffness() / (1.0 + self.poisson_ratio)
    }

    /// Bending stiffness EI (N·mm²) of the annular cross-section: E π (D⁴ − d⁴) / 64.
    pub fn bending_stiffness(&self) -> f64 {
        let (d_o, d_i) = (self.outer_diameter_mm, self.inner_diameter_mm);
        self.youngs_modulus_mpa * std::f64::consts::PI * (d_o.powi(4) - d_i.powi(4)) / 64.0
    }

    pub fn outer_radius(&self) -> f64 {
        0.5 * self.outer_diameter_mm
    }

    /// Length of the curved tip (mm).
    pub fn tip_length(&self) -> f64 {
        self.tip_radius_mm * self.tip_angle_rad
    }

    /// Rest curvature (1/mm) at a distance `from_tip` (mm) behind the tip.
    pub fn rest_curvature(&self, from_tip: f64) -> f64 {
        if from_tip >= 0.0 && from_tip <= self.tip_length() {
            1.0 / self.tip_radius_mm
        } else {
            0.0
        }
    }
}

/// Checks that the devices can work together in the simulator: the guidewire must be thinner
/// than the catheter's lumen (outer diameter < inner diameter), and the initial insertion of
/// the simulator config must be shorter than each device. Errors name the files and fields.
pub fn check_compatible(
    guidewire: (&Path, &DeviceConfig),
    catheter: (&Path, &DeviceConfig),
    sim: (&Path, &super::SimConfig),
) -> Result<(), DeviceError> {
    let (gw_path, gw) = guidewire;
    let (cath_path, cath) = catheter;
    if gw.outer_diameter_mm >= cath.inner_diameter_mm {
        return Err(DeviceError::Invalid {
            path: gw_path.display().to_string(),
            message: format!(
                "`outer_diameter_mm` {} mm does not fit inside the catheter of {} (`inner_diameter_mm` {} mm): the guidewire must be thinner than the catheter's lumen",
                gw.outer_diameter_mm,
                cath_path.display(),
                cath.inner_diameter_mm
            ),
        });
    }
    let (sim_path, sim) = sim;
    for (path, d) in [(gw_path, gw), (cath_path, cath)] {
        if sim.initial_insertion_mm >= d.length_mm {
            return Err(DeviceError::Invalid {
                path: sim_path.display().to_string(),
                message: format!(
                    "`initial_insertion_mm` {} mm is not shorter than the {} ({}: `length_mm` {} mm)",
                    sim.initial_insertion_mm,
                    d.name,
                    path.display(),
                    d.length_mm
                ),
            });
        }
    }
    Ok(())
}
