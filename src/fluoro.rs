//! Fluoroscopy projection: the 2D tracking coordinates (x', z') the agent observes.
//!
//! A point in the simulation frame (mm) is rotated about z by `rot_z`, then about x by
//! `rot_x` (right-handed, active rotations), and the y axis (the beam direction) is dropped.

use nalgebra::{Matrix3, Rotation3, Vector3};

/// A fixed C-arm view. Angles in radians.
#[derive(Debug, Clone, Copy)]
pub struct Fluoro {
    /// Combined rotation `R = Rx(rot_x) * Rz(rot_z)`.
    rotation: Matrix3<f64>,
}

impl Fluoro {
    /// A view rotated about z by `rot_z_deg`, then about x by `rot_x_deg` (degrees).
    pub fn from_degrees(rot_z_deg: f64, rot_x_deg: f64) -> Self {
        let rz = Rotation3::from_axis_angle(&Vector3::z_axis(), rot_z_deg.to_radians());
        let rx = Rotation3::from_axis_angle(&Vector3::x_axis(), rot_x_deg.to_radians());
        Fluoro {
            rotation: (rx * rz).into_inner(),
        }
    }

    /// Projects a simulation-frame point (mm) to image coordinates (x', z') in mm.
    #[inline]
    pub fn project(&self, p: &Vector3<f64>) -> [f64; 2] {
        let q = self.rotation * p;
        [q.x, q.z]
    }

    /// The rotation applied before dropping y (orthographic: lengths in the image plane are
    /// preserved, so a lumen radius in mm is also a radius in the image).
    pub fn rotation(&self) -> &Matrix3<f64> {
        &self.rotation
    }
}
