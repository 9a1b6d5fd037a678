//! Simulation of the coaxial guidewire + catheter in the rigid vessel lumen.

pub mod band;
pub mod rod;
pub mod validate;
