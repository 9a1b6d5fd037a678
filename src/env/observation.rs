//! The observation (paper, Methods "Controller architecture"): tracking points of the
//! observed devices now and one step ago, the target, and the last action, all in [−1, 1].
//!
//! # Layout
//! With `P` = `tracking_points` (paper: 3) and `D` = tracked devices (single: guidewire;
//! dual: guidewire, catheter, in that order), `T = 2·P·D`:
//!
//! | range | content |
//! |---|---|
//! | `0 .. T` | current tracking: for each device, its points from the tip (point 1 = tip), each `(x', z')` |
//! | `T .. 2T` | the same one control step earlier (at reset: equal to the current) |
//! | `2T .. 2T+2` | target `(x', z')` |
//! | `2T+2 .. 2T+6` | last action: guidewire `[translation, rotation]`, catheter `[translation, rotation]` (at reset: 0) |
//!
//! Single tracking: `T = 6`, 18 values; dual: `T = 12`, 30 values. [`ObsLayout`] gives the
//! ranges. Points are `tracking_spacing_mm` apart along the device (arc length), projected
//! by the anatomy's fluoroscopy view. No vessel geometry is observed.
//!
//! # Normalisation
//! Image coordinates (mm) are mapped per axis by the affine map that takes the anatomy's
//! projected extent ([`Anatomy::projected_bounds`], centrelines ± lumen radius) onto
//! `[−1, 1]`: `n = 2 (q − min) / (max − min) − 1`, then clamped to `[−1, 1]` (only a node
//! pressed beyond the outermost wall, or a device withdrawn behind the insertion point, would
//! fall outside). The action is already in `[−1, 1]`.

use std::ops::Range;

use crate::anatomy::{Anatomy, Bounds2, Vec3};
use crate::sim::{DeviceId, Simulator};

use super::Tracking;

/// Index ranges of the observation vector (see the module docs).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ObsLayout {
    /// Observed devices, in observation order.
    pub devices: Vec<DeviceId>,
    /// Tracking points per device.
    pub points: usize,
}

impl ObsLayout {
    pub fn new(tracking: Tracking, points: usize) -> Self {
        let devices = match tracking {
            Tracking::Single => vec![DeviceId::Guidewire],
            Tracking::Dual => vec![DeviceId::Guidewire, DeviceId::Catheter],
        };
        ObsLayout { devices, points }
    }

    /// Length of one tracking block (all observed devices, one time step).
    pub fn tracking_len(&self) -> usize {
        2 * self.points * self.devices.len()
    }

    /// Length of the observation vector.
    pub fn dim(&self) -> usize {
        2 * self.tracking_len() + 2 + super::ACT_DIM
    }

    /// All current tracking values.
    pub fn current(&self) -> Range<usize> {
        0..self.tracking_len()
    }

    /// All previous-step tracking values.
    pub fn previous(&self) -> Range<usize> {
        self.tracking_len()..2 * self.tracking_len()
    }

    /// Tracking values of the `slot`-th observed device (`0` = guidewire), now or a step ago.
    pub fn device(&self, slot: usize, previous: bool) -> Range<usize> {
        let start = if previous { self.tracking_len() } else { 0 } + slot * 2 * self.points;
        start..start + 2 * self.points
    }

    /// Target `(x', z')`.
    pub fn target(&self) -> Range<usize> {
        let t = 2 * self.tracking_len();
        t..t + 2
    }

    /// Last action (4 values).
    pub fn action(&self) -> Range<usize> {
        let t = 2 * self.tracking_len() + 2;
        t..t + super::ACT_DIM
    }

    /// Whether an observation of this layout holds everything `to` reads (the same points
    /// per device and a superset of its devices), so [`ObsLayout::project`] can build it.
    pub fn covers(&self, to: &ObsLayout) -> bool {
        self.points == to.points && to.devices.iter().all(|d| self.devices.contains(d))
    }

    /// `obs` (of this layout) re-laid as `to` reads it: `to`'s devices' current and previous
    /// tracking values, the target and the last action. E.g. the guidewire-only (single
    /// tracking) observation inside a dual-tracking one. `None` unless
    /// [`ObsLayout::covers`]`(to)` and `obs` has this layout's length.
    pub fn project(&self, obs: &[f64], to: &ObsLayout) -> Option<Vec<f64>> {
        if !self.covers(to) || obs.len() != self.dim() {
            return None;
        }
        let mut out = Vec::with_capacity(to.dim());
        for previous in [false, true] {
            for d in &to.devices {
                let slot = self.devices.iter().position(|x| x == d)?;
                out.extend_from_slice(&obs[self.device(slot, previous)]);
            }
        }
        out.extend_from_slice(&obs[self.target()]);
        out.extend_from_slice(&obs[self.action()]);
        Some(out)
    }
}

/// Affine map of image coordinates (mm) onto `[−1, 1]²` by a projected extent.
#[derive(Debug, Clone, Copy)]
pub struct Normaliser {
    pub bounds: Bounds2,
}

impl Normaliser {
    pub fn new(anatomy: &Anatomy) -> Self {
        Normaliser {
            bounds: anatomy.projected_bounds(),
        }
    }

    /// Normalised `(x', z')`, clamped to `[−1, 1]`.
    #[inline]
    pub fn apply(&self, q: [f64; 2]) -> [f64; 2] {
        [0, 1].map(|k| {
            let (lo, hi) = (self.bounds.min[k], self.bounds.max[k]);
            let span = (hi - lo).max(1e-9);
            (2.0 * (q[k] - lo) / span - 1.0).clamp(-1.0, 1.0)
        })
    }

    /// Image coordinates (mm) of a normalised point (inverse of [`Normaliser::apply`] inside
    /// the extent).
    pub fn invert(&self, n: [f64; 2]) -> [f64; 2] {
        [0, 1].map(|k| {
            let (lo, hi) = (self.bounds.min[k], self.bounds.max[k]);
            lo + (n[k] + 1.0) * 0.5 * (hi - lo)
        })
    }
}

/// Builds observations and keeps the one-step memory.
#[derive(Debug, Clone)]
pub struct Observation {
    pub layout: ObsLayout,
    pub normaliser: Normaliser,
    /// Arc spacing of the tracking points (mm).
    pub spacing_mm: f64,
    previous: Vec<f64>,
    current: Vec<f64>,
    target: [f64; 2],
    action: [f64; super::ACT_DIM],
}

impl Observation {
    pub fn new(layout: ObsLayout, normaliser: Normaliser, spacing_mm: f64) -> Self {
        let n = layout.tracking_len();
        Observation {
            layout,
            normaliser,
            spacing_mm,
            previous: vec![0.0; n],
            current: vec![0.0; n],
            target: [0.0; 2],
            action: [0.0; super::ACT_DIM],
        }
    }

    /// Normalised tracking values of the observed devices in the simulator's current state.
    fn track(&self, sim: &Simulator, anatomy: &Anatomy, out: &mut Vec<f64>) {
        out.clear();
        for &d in &self.layout.devices {
            for k in 0..self.layout.points {
                let p = sim.point_from_tip(d, k as f64 * self.spacing_mm);
                out.extend(self.normaliser.apply(anatomy.fluoro.project(&p)));
            }
        }
    }

    /// Start of an episode: previous = current, last action = 0.
    pub fn reset(&mut self, sim: &Simulator, anatomy: &Anatomy, target: &Vec3) {
        let mut cur = std::mem::take(&mut self.current);
        self.track(sim, anatomy, &mut cur);
        self.current = cur;
        self.previous.clone_from(&self.current);
        self.target = self.normaliser.apply(anatomy.fluoro.project(target));
        self.action = [0.0; super::ACT_DIM];
    }

    /// After a control step with (clamped) `action`: the current tracking becomes the previous.
    pub fn step(&mut self, sim: &Simulator, anatomy: &Anatomy, action: &[f64; super::ACT_DIM]) {
        std::mem::swap(&mut self.previous, &mut self.current);
        let mut cur = std::mem::take(&mut self.current);
        self.track(sim, anatomy, &mut cur);
        self.current = cur;
        self.action = *action;
    }

    /// The observation vector (layout in the module docs).
    pub fn vector(&self) -> Vec<f64> {
        let mut v = Vec::with_capacity(self.layout.dim());
        v.extend_from_slice(&self.current);
        v.extend_from_slice(&self.previous);
        v.extend_from_slice(&self.target);
        v.extend_from_slice(&self.action);
        v
    }
}
