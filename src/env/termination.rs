//! Termination (paper: "deemed complete once the target was reached within a 5 mm
//! threshold"): the guidewire tip within `threshold_mm` of the target, in 3D.

use crate::anatomy::Vec3;

/// Target reached by the guidewire tip.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetReached {
    pub threshold_mm: f64,
}

impl TargetReached {
    pub fn check(&self, guidewire_tip: &Vec3, target: &Vec3) -> bool {
        (guidewire_tip - target).norm() <= self.threshold_mm
    }
}
