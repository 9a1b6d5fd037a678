//! The action: 4 values in `[−1, 1]`, guidewire `[translation, rotation]` then catheter
//! `[translation, rotation]`, scaled to the simulator's speed limits (paper: 40 mm/s and
//! 180°/s = π rad/s). Values outside `[−1, 1]` are clamped; NaN or infinity is an error.

use crate::sim::{Actuation, SimConfig};

use super::EnvError;

/// Number of action values (both devices, in both tracking modes).
pub const ACT_DIM: usize = 4;

/// Checks and clamps a normalised action to `[−1, 1]`.
pub fn clamp_action(a: &[f64]) -> Result<[f64; ACT_DIM], EnvError> {
    if a.len() != ACT_DIM {
        return Err(EnvError::ActionLength {
            got: a.len(),
            expected: ACT_DIM,
        });
    }
    if a.iter().any(|x| !x.is_finite()) {
        return Err(EnvError::NonFiniteAction(a.to_vec()));
    }
    Ok([0, 1, 2, 3].map(|i| a[i].clamp(-1.0, 1.0)))
}

/// Proximal speeds (mm/s, rad/s) for a clamped action: index 0 = guidewire, 1 = catheter.
pub fn to_actuation(a: &[f64; ACT_DIM], cfg: &SimConfig) -> [Actuation; 2] {
    [0, 1].map(|d| Actuation {
        translation_mm_s: a[2 * d] * cfg.max_translation_mm_s,
        rotation_rad_s: a[2 * d + 1] * cfg.max_rotation_rad_s,
    })
}
