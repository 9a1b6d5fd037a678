//! Simulation of the coaxial guidewire + catheter in the rigid vessel lumen.
//!
//! Model (quasi-static, one equilibrium solve per substep; see [`rod`] for the mechanics):
//! - **Coaxial rod.** As BeamAdapter's InterventionalRadiologyController does, the two devices
//!   share one centreline parametrised by the arc length `s` from the insertion point. Where
//!   both are present (s ≤ both inserted lengths) the section is one rod with the summed
//!   bending stiffness, the stiffness-weighted rest curvature of the two devices and the
//!   catheter's outer radius for contact; beyond the trailing tip only the leading device
//!   remains. Either device can lead; the wire can be withdrawn into the catheter and pushed
//!   out again.
//! - **Actuation.** Each device's proximal end is pushed (inserted length L, mm) and rotated
//!   (θ, rad) at the commanded speeds, clamped to the configured limits, for `1/control_hz`
//!   seconds split into `substeps`. L ≥ 0: a device cannot be pulled back past the insertion
//!   point. The rod is clamped at the insertion point along the insertion direction (a ghost
//!   edge outside the body fixes the tangent, like an introducer sheath).
//! - **Pushing.** Each substep the centreline is resampled (dense, 1 mm, near both tips;
//!   up to 4 mm along the body), kept where it was and extended at the leading tip along its
//!   tangent by the inserted length, then relaxed to equilibrium. Friction acts on each
//!   node's material displacement: the outermost device's material at `s` came from
//!   `s − ΔL` on the previous centreline, so sliding against the wall costs μ·F_n.
//! - **Torsion** ([`torsion`]): each device's bending plane at every node is its material
//!   angle φ about the centreline, measured from the parallel-transported (Bishop) frame
//!   carried from the insertion point, where φ = θ (the proximal rotation). Along the device
//!   φ follows from torsional equilibrium: the twist stiffness GJ, the torque of the shaped
//!   tip pressed out of its rest plane, and Coulomb friction torque from the wall. Each
//!   substep alternates the twist solve and the position solve until the positions are in
//!   equilibrium with the twist computed at them. `torsion = false` gives the rigid model
//!   (φ = θ everywhere).
//! - **Contact**: every node with the lumen wall (penalty, [`crate::lumen`]), with Coulomb
//!   friction; the per-node normal force (N) is kept for safety metrics.
//! - Numerical trouble never panics: [`Simulator::step`] returns a [`SimError`].

pub mod band;
pub mod device;
pub mod rod;
pub mod torsion;
pub mod validate;

use std::path::Path;
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::anatomy::{Anatomy, Vec3};
use crate::lumen::Lumen;

pub use device::{DeviceConfig, DeviceError};
use rod::{Contact, Loads, Rod, SolveError, SolverParams, Workspace};
use torsion::{TwistNode, TwistParams, TwistProblem, TwistWorkspace};

/// Simulator settings (`configs/sim.toml`). Units: mm, s, rad, N.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimConfig {
    pub control_hz: f64,
    pub max_translation_mm_s: f64,
    pub max_rotation_rad_s: f64,
    pub substeps: usize,
    pub iterations_per_substep: usize,
    pub friction: f64,
    pub contact_stiffness_n_per_mm: f64,
    pub axial_stiffness_n: f64,
    /// A substep's equilibrium is accepted when no free node has a net force above this (N).
    #[serde(default = "default_force_tolerance")]
    pub force_tolerance_n: f64,
    /// And when the Newton step from it moves no node more than this (mm; 0 = the force
    /// test alone), see [`rod::SolverParams::step_tolerance`].
    #[serde(default)]
    pub step_tolerance_mm: f64,
    /// Largest node displacement per solver iteration (mm), see [`rod::SolverParams::max_step`].
    #[serde(default = "default_max_step")]
    pub max_step_mm: f64,
    /// Trial points turn the rod's edges instead of adding the step to the nodes, see
    /// [`rod::SolverParams::rotate_edges`] (on by default since 2026-12-19).
    #[serde(default = "default_true")]
    pub rotate_edges: bool,
    /// Width of the smoothed onset of the wall penalty (mm; 0 = plain penalty), see
    /// [`rod::Contact::energy`].
    #[serde(default)]
    pub contact_smoothing_mm: f64,
    /// Depth inside the wall (mm) of the middle of that onset, see [`rod::Contact::offset`].
    #[serde(default)]
    pub contact_offset_mm: f64,
    /// Blend width of the wall between neighbouring centreline cones (mm; 0 = nearest cone),
    /// see [`crate::lumen::Lumen::query_blended`].
    #[serde(default)]
    pub wall_blend_mm: f64,
    /// A substep whose solve misses the force tolerance is redone as two halves, at most
    /// this many times nested (0 = keep it, counted as unconverged).
    #[serde(default = "default_splits")]
    pub max_substep_splits: usize,
    /// Catheter insertion at reset (mm).
    pub initial_insertion_mm: f64,
    /// How far the guidewire tip starts ahead of the catheter tip (mm).
    #[serde(default = "default_wire_lead")]
    pub initial_wire_lead_mm: f64,
    /// Node spacing within 25 mm of either device tip (mm); along the body it grows to
    /// `body_spacing_ratio` × this over the next 75 mm. Halving it halves every spacing (a
    /// discretisation study).
    #[serde(default = "default_node_spacing")]
    pub node_spacing_mm: f64,
    /// Node spacing along the devices' bodies, more than 100 mm from either tip, in multiples
    /// of `node_spacing_mm` (≥ 1).
    #[serde(default = "default_body_spacing_ratio")]
    pub body_spacing_ratio: f64,
    /// The solver's contact predictor, see [`rod::SolverParams::predict_contact`].
    #[serde(default)]
    pub predict_contact: bool,
    /// The tip force is the wall force summed over this distal length of each device (mm),
    /// see [`ContactForces`].
    #[serde(default = "default_tip_force_length")]
    pub tip_force_length_mm: f64,
    /// A control step that ends with a tip force above this (N) is a simulation error
    /// ([`SimError::ForceLimit`]); navigation forces are ~0.01–0.3 N, vessel rupture
    /// ~1.5 N (Robertshaw et al. 2026, TD-MPC2 vs SAC follow-up).
    #[serde(default = "default_tip_force_limit")]
    pub tip_force_limit_n: f64,
    /// Contact between segments of the devices that are apart along them (a wire folding
    /// back, a loop), with their outer radii and the wall's penalty law.
    #[serde(default = "default_true")]
    pub self_contact: bool,
    /// Width of the smoothed onset of the self-contact penalty (mm; 0 = plain penalty). Apart
    /// from the wall's: a folding wire in a snug tube needs the strands close (0.3 mm jammed
    /// the closed-tube push of `tests/sim_self_contact.rs` at 17 N).
    #[serde(default = "default_self_contact_smoothing")]
    pub self_contact_smoothing_mm: f64,
    /// Torsional compliance with friction torque ([`torsion`]); false (the default) = torque
    /// reaches the tip at once (the rigid model the shipped demos, models and runs use).
    #[serde(default)]
    pub torsion: bool,
    /// Spacing of the twist nodes along the devices' straight bodies (mm; every node of a
    /// shaped tip is one), see [`torsion`].
    #[serde(default = "default_twist_spacing")]
    pub twist_spacing_mm: f64,
}

fn default_twist_spacing() -> f64 {
    10.0
}

fn default_true() -> bool {
    true
}

fn default_node_spacing() -> f64 {
    1.0
}

fn default_self_contact_smoothing() -> f64 {
    0.05
}

fn default_body_spacing_ratio() -> f64 {
    4.0
}

fn default_tip_force_length() -> f64 {
    10.0
}

fn default_tip_force_limit() -> f64 {
    5.0
}

fn default_force_tolerance() -> f64 {
    1e-3
}

fn default_splits() -> usize {
    3
}

fn default_max_step() -> f64 {
    1.0
}

fn default_wire_lead() -> f64 {
    5.0
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            control_hz: 7.5,
            max_translation_mm_s: 40.0,
            max_rotation_rad_s: std::f64::consts::PI,
            substeps: 1,
            iterations_per_substep: 120,
            friction: 0.03,
            contact_stiffness_n_per_mm: 50.0,
            axial_stiffness_n: 200.0,
            force_tolerance_n: default_force_tolerance(),
            step_tolerance_mm: 0.0,
            max_step_mm: default_max_step(),
            rotate_edges: true,
            contact_smoothing_mm: 0.05,
            contact_offset_mm: 0.0,
            wall_blend_mm: 0.25,
            max_substep_splits: default_splits(),
            initial_insertion_mm: 10.0,
            initial_wire_lead_mm: default_wire_lead(),
            node_spacing_mm: default_node_spacing(),
            body_spacing_ratio: default_body_spacing_ratio(),
            predict_contact: false,
            tip_force_length_mm: default_tip_force_length(),
            tip_force_limit_n: default_tip_force_limit(),
            self_contact: true,
            self_contact_smoothing_mm: default_self_contact_smoothing(),
            torsion: false,
            twist_spacing_mm: default_twist_spacing(),
        }
    }
}

impl SimConfig {
    pub fn load(path: &Path) -> Result<Self, DeviceError> {
        let (cfg, name): (SimConfig, String) = device::load_toml(path)?;
        // (field, value, finite and > 0 if true, finite and >= 0 if false)
        let reals = [
            ("control_hz", cfg.control_hz, true),
            ("max_translation_mm_s", cfg.max_translation_mm_s, true),
            ("max_rotation_rad_s", cfg.max_rotation_rad_s, true),
            ("friction", cfg.friction, false),
            (
                "contact_stiffness_n_per_mm",
                cfg.contact_stiffness_n_per_mm,
                true,
            ),
            ("axial_stiffness_n", cfg.axial_stiffness_n, true),
            ("force_tolerance_n", cfg.force_tolerance_n, true),
            ("step_tolerance_mm", cfg.step_tolerance_mm, false),
            ("max_step_mm", cfg.max_step_mm, true),
            ("contact_smoothing_mm", cfg.contact_smoothing_mm, false),
            ("contact_offset_mm", cfg.contact_offset_mm, false),
            ("wall_blend_mm", cfg.wall_blend_mm, false),
            (
                "self_contact_smoothing_mm",
                cfg.self_contact_smoothing_mm,
                false,
            ),
            ("initial_insertion_mm", cfg.initial_insertion_mm, false),
            ("node_spacing_mm", cfg.node_spacing_mm, true),
            ("body_spacing_ratio", cfg.body_spacing_ratio, true),
            ("tip_force_length_mm", cfg.tip_force_length_mm, true),
            ("tip_force_limit_n", cfg.tip_force_limit_n, true),
            ("twist_spacing_mm", cfg.twist_spacing_mm, true),
        ];
        for (field, v, strict) in reals {
            let ok = v.is_finite() && if strict { v > 0.0 } else { v >= 0.0 };
            if !ok {
                let want = if strict { "> 0" } else { ">= 0" };
                return Err(DeviceError::Invalid {
                    path: name,
                    message: format!("`{field}` must be a finite number {want}, found {v}"),
                });
            }
        }
        let counts = [
            ("substeps", cfg.substeps >= 1),
            ("iterations_per_substep", cfg.iterations_per_substep >= 1),
            ("initial_wire_lead_mm", cfg.initial_wire_lead_mm.is_finite()),
        ];
        if let Some((field, _)) = counts.iter().find(|(_, ok)| !ok) {
            return Err(DeviceError::Invalid {
                path: name,
                message: format!("`{field}` is out of range"),
            });
        }
        Ok(cfg)
    }
}

/// Which device.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DeviceId {
    Guidewire = 0,
    Catheter = 1,
}

impl DeviceId {
    pub const BOTH: [DeviceId; 2] = [DeviceId::Guidewire, DeviceId::Catheter];
    pub fn index(self) -> usize {
        self as usize
    }
}

/// Proximal command for one device: translation (mm/s) and rotation (rad/s) speeds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Actuation {
    pub translation_mm_s: f64,
    pub rotation_rad_s: f64,
}

/// A step could not be simulated.
#[derive(Debug, Clone, thiserror::Error, PartialEq)]
pub enum SimError {
    #[error("action is not finite: {0:?}")]
    NonFiniteAction([Actuation; 2]),
    #[error("simulation failed at substep {substep}: {source}")]
    Solve {
        substep: usize,
        #[source]
        source: SolveError,
    },
    #[error(
        "{device:?} tip force {force_n:.2} N exceeds the limit of {limit_n} N (`tip_force_limit_n`)"
    )]
    ForceLimit {
        device: DeviceId,
        force_n: f64,
        limit_n: f64,
    },
}

/// Wall contact forces at the end of a control step (N). Sums over nodes, so they do not
/// depend on the node spacing (a single node's penalty force does: it carries the wall
/// load of its Voronoi length).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ContactForces {
    /// Per device (guidewire, catheter): Σ |F| over the nodes within `tip_force_length_mm`
    /// of its tip where it is the outer device (the guidewire's tip inside the catheter
    /// touches no wall) — the load the tip puts on the wall, wherever it touches.
    pub tip: [f64; 2],
    /// Σ |F| over all nodes: the total load on the vessel wall.
    pub total: f64,
}

impl ContactForces {
    /// The larger of the two devices' tip forces (N).
    pub fn max_tip(&self) -> f64 {
        self.tip[0].max(self.tip[1])
    }
}

/// What one control step did.
#[derive(Debug, Clone, Copy, Default)]
pub struct StepStats {
    pub substeps: usize,
    pub iterations: usize,
    /// Substeps whose solve met the force tolerance within the iteration budget.
    pub converged_substeps: usize,
    /// Solves that missed the tolerance and were redone as two half substeps.
    pub splits: usize,
    /// Largest per-node wall normal force during the step (N).
    pub max_normal_force: f64,
}

/// A simulator state to return to: inserted lengths, rotations, arc coordinates, nodes,
/// material angles.
type Saved = ([f64; 2], [f64; 2], Vec<f64>, Vec<Vec3>, Vec<[f64; 2]>);

/// Length of the ghost edge outside the body that clamps the tangent (mm).
const GHOST_MM: f64 = 2.0;

/// Deepest self-contact overlap (fraction of the two strands' summed radii) a substep may
/// end with; deeper means the strands crossed within the step (see
/// [`rod::Rod::max_self_overlap`]), and the substep is redone as halves.
const MAX_SELF_OVERLAP: f64 = 0.1;

/// The coaxial guidewire + catheter in one anatomy.
#[derive(Debug, Clone)]
pub struct Simulator {
    lumen: Arc<Lumen>,
    insertion: Vec3,
    direction: Vec3,
    devices: [DeviceConfig; 2],
    cfg: SimConfig,
    inserted: [f64; 2],
    rotation: [f64; 2],
    /// Arc coordinate of each node (mm): node 0 is the ghost at −2 mm, node 1 the insertion.
    s: Vec<f64>,
    rod: Rod,
    ws: Workspace,
    params: SolverParams,
    /// Material angle of each device at each node (rad, see [`torsion`]).
    twist: Vec<[f64; 2]>,
    /// Geometry of the nodes from the insertion on, for the twist solve.
    twist_nodes: Vec<TwistNode>,
    twist_grid: TwistGrid,
    twist_ws: TwistWorkspace,
    normal_force: Vec<f64>,
    forces: ContactForces,
    time: f64,
    /// Solver work summed over all steps since construction (for benchmarks).
    totals: StepStats,
}

impl Simulator {
    /// A simulator for `anatomy` with the two devices (guidewire, catheter).
    pub fn new(
        anatomy: &Anatomy,
        lumen: Arc<Lumen>,
        guidewire: DeviceConfig,
        catheter: DeviceConfig,
        cfg: SimConfig,
    ) -> Self {
        let params = SolverParams {
            axial_stiffness: cfg.axial_stiffness_n,
            max_iterations: cfg.iterations_per_substep,
            force_tolerance: cfg.force_tolerance_n,
            max_step: cfg.max_step_mm,
            step_tolerance: cfg.step_tolerance_mm,
            rotate_edges: cfg.rotate_edges,
            predict_contact: cfg.predict_contact,
        };
        // The devices enter through a sheath on the centreline, aligned with the vessel: the
        // centreline point nearest the configured insertion point, along the centreline
        // tangent in the configured direction's sense.
        let pos = anatomy.insertion.pos;
        let branch = &anatomy.branches[pos.branch];
        let tangent = (branch.points[pos.segment + 1] - branch.points[pos.segment]).normalize();
        let direction = if tangent.dot(&anatomy.insertion.direction) >= 0.0 {
            tangent
        } else {
            -tangent
        };
        let mut sim = Simulator {
            lumen,
            insertion: anatomy.position(&pos),
            direction,
            devices: [guidewire, catheter],
            cfg,
            inserted: [0.0; 2],
            rotation: [0.0; 2],
            s: Vec::new(),
            rod: Rod::default(),
            ws: Workspace::default(),
            params,
            twist: Vec::new(),
            twist_nodes: Vec::new(),
            twist_grid: TwistGrid::default(),
            twist_ws: TwistWorkspace::default(),
            normal_force: Vec::new(),
            forces: ContactForces::default(),
            time: 0.0,
            totals: StepStats::default(),
        };
        sim.reset();
        sim
    }

    /// Both devices back to the initial insertion, straight along the insertion direction,
    /// rotation zero, then relaxed (the shaped tips take their rest shape).
    pub fn reset(&mut self) {
        self.reset_turned([0.0; 2]);
    }

    /// [`Self::reset`] with each device turned about its axis by `rotation` (rad,
    /// [guidewire, catheter]): the shaped tips start in those bending planes.
    pub fn reset_turned(&mut self, rotation: [f64; 2]) {
        let l0 = self.cfg.initial_insertion_mm.max(0.0);
        self.inserted = [
            l0.min(self.devices[0].length_mm),
            l0.min(self.devices[1].length_mm),
        ];
        self.rotation = rotation;
        self.time = 0.0;
        self.s = self.sample();
        self.rod.x = self
            .s
            .iter()
            .map(|&s| self.insertion + self.direction * s)
            .collect();
        self.twist = vec![rotation; self.s.len()];
        self.update_material();
        let slip_ref = self.rod.x.clone();
        let mut params = self.params;
        params.max_iterations = 50;
        let lumen = Arc::clone(&self.lumen);
        let contact = self.contact(&lumen, 0.0);
        let previous = self.twist.clone();
        let _ = self.relax(&contact, &slip_ref, &params, &previous);
        self.normal_force = self.ws.normal_force.clone();
        self.forces = self.measure_forces(&self.normal_force);
    }

    /// Advances one control step (1 / control_hz seconds).
    pub fn step(&mut self, act: [Actuation; 2]) -> Result<StepStats, SimError> {
        if act
            .iter()
            .any(|a| !(a.translation_mm_s.is_finite() && a.rotation_rad_s.is_finite()))
        {
            return Err(SimError::NonFiniteAction(act));
        }
        let dt = 1.0 / self.cfg.control_hz / self.cfg.substeps as f64;
        let v: [f64; 2] = [0, 1].map(|i| {
            act[i].translation_mm_s.clamp(
                -self.cfg.max_translation_mm_s,
                self.cfg.max_translation_mm_s,
            )
        });
        let w: [f64; 2] = [0, 1].map(|i| {
            act[i]
                .rotation_rad_s
                .clamp(-self.cfg.max_rotation_rad_s, self.cfg.max_rotation_rad_s)
        });
        let mut stats = StepStats::default();
        // On failure the simulator returns to the state before this step.
        let saved = self.save();
        for _ in 0..self.cfg.substeps {
            if let Err(e) = self.advance(v, w, dt, 0, &mut stats) {
                self.restore(&saved);
                return Err(e);
            }
        }
        let forces = self.measure_forces(&self.ws.normal_force);
        for d in DeviceId::BOTH {
            let f = forces.tip[d.index()];
            if f > self.cfg.tip_force_limit_n {
                self.restore(&saved);
                return Err(SimError::ForceLimit {
                    device: d,
                    force_n: f,
                    limit_n: self.cfg.tip_force_limit_n,
                });
            }
        }
        self.normal_force.clone_from(&self.ws.normal_force);
        self.forces = forces;
        self.time += 1.0 / self.cfg.control_hz;
        self.totals.substeps += stats.substeps;
        self.totals.iterations += stats.iterations;
        self.totals.converged_substeps += stats.converged_substeps;
        self.totals.splits += stats.splits;
        self.totals.max_normal_force = self.totals.max_normal_force.max(stats.max_normal_force);
        Ok(stats)
    }

    fn save(&self) -> Saved {
        (
            self.inserted,
            self.rotation,
            self.s.clone(),
            self.rod.x.clone(),
            self.twist.clone(),
        )
    }

    fn restore(&mut self, saved: &Saved) {
        (self.inserted, self.rotation) = (saved.0, saved.1);
        self.s.clone_from(&saved.2);
        self.rod.x.clone_from(&saved.3);
        self.twist.clone_from(&saved.4);
        self.update_material();
    }

    /// Advances the proximal ends at speeds `v` (mm/s), `w` (rad/s) for `dt` seconds and
    /// relaxes to equilibrium. A solve that does not reach the force tolerance is not
    /// accepted: the substep is undone and done again as two halves, down to
    /// `max_substep_splits` halvings; only a solve at the smallest size that still fails is
    /// kept, and counted as unconverged in `stats`.
    fn advance(
        &mut self,
        v: [f64; 2],
        w: [f64; 2],
        dt: f64,
        depth: usize,
        stats: &mut StepStats,
    ) -> Result<(), SimError> {
        let before = (depth < self.cfg.max_substep_splits).then(|| self.save());
        let mut report = self.substep(v, w, dt, stats.substeps)?;
        stats.iterations += report.iterations;
        // Strands crossed deeper than a tenth of their radii are not an equilibrium of
        // self-contact (the step carried one into the other): not converged either.
        if self.rod.max_self_overlap(&self.ws) > MAX_SELF_OVERLAP {
            report.converged = false;
        }
        match before {
            Some(saved) if !report.converged => {
                stats.splits += 1;
                self.restore(&saved);
                self.advance(v, w, 0.5 * dt, depth + 1, stats)?;
                self.advance(v, w, 0.5 * dt, depth + 1, stats)
            }
            _ => {
                stats.substeps += 1;
                stats.converged_substeps += report.converged as usize;
                let fmax = self.ws.normal_force.iter().copied().fold(0.0, f64::max);
                stats.max_normal_force = stats.max_normal_force.max(fmax);
                Ok(())
            }
        }
    }

    /// One quasi-static solve: move the proximal ends for `dt`, predict the new centreline
    /// (follow the old one, extend at the tip along the wall), relax to equilibrium.
    fn substep(
        &mut self,
        v: [f64; 2],
        w: [f64; 2],
        dt: f64,
        index: usize,
    ) -> Result<rod::SolveReport, SimError> {
        let old_s = std::mem::take(&mut self.s);
        let old_x = std::mem::take(&mut self.rod.x);
        let old_twist = std::mem::take(&mut self.twist);
        let old_rotation = self.rotation;
        let mut moved = [0.0; 2];
        for i in 0..2 {
            let l = (self.inserted[i] + v[i] * dt).clamp(0.0, self.devices[i].length_mm);
            moved[i] = l - self.inserted[i];
            self.inserted[i] = l;
            self.rotation[i] += w[i] * dt;
        }
        self.s = self.sample();
        let (p, d) = (self.insertion, self.direction);
        let smooth = smooth_centreline(&old_s, &old_x, SMOOTH_SUBDIVISIONS);
        self.rod.x = follow_curve(&smooth, &self.s, p, d);
        // Predictor, beyond the old tip: extend along the tip tangent, sliding along the
        // wall where the extension would enter it (edge lengths stay exact).
        let old_tip = old_s.last().copied().unwrap_or(0.0);
        for j in 2..self.s.len() {
            if self.s[j] <= old_tip + 1e-9 {
                continue;
            }
            let prev = self.rod.x[j - 1];
            let h = self.s[j] - self.s[j - 1];
            let straight = (self.rod.x[j] - prev).try_normalize(1e-12).unwrap_or(d);
            let mut dir = straight;
            let r = self.contact_radius(self.s[j]);
            for _ in 0..3 {
                let candidate = prev + dir * h;
                let q = self.lumen.query(&candidate, r);
                if q.penetration <= 0.0 {
                    break;
                }
                dir = (candidate - q.normal * q.penetration - prev)
                    .try_normalize(1e-9)
                    .unwrap_or(dir);
            }
            // Slide along the wall by at most 60° per node: in a lumen narrower than the
            // device the projection can point back along the rod (a fold the bending
            // energy cannot evaluate); the solve then pushes the straight guess out.
            if dir.dot(&straight) < 0.5 {
                dir = straight;
            }
            let shift = prev + dir * h - self.rod.x[j];
            for x in &mut self.rod.x[j..] {
                *x += shift;
            }
        }
        // Predictor, on the wall: a node the followed curve carries past the contact force's
        // onset goes back along the wall normal to the onset. From deep inside the
        // quadratic onset of the wall force Newton only halves the distance to it per
        // iteration (nodes near the insertion started at 0.3–0.5 mm, 5–13 N). With torsion
        // too since 2026-12-21 (twentieth session): skipping it there had rested on the
        // unperturbed bench (20/20 without, 10/20 with it, every RICA target lost), whose
        // ten RICA navigations share their path up to the arch and so are one outcome; over
        // the perturbed navigations (`sim bench --perturbed 5`) 39/100 with it against
        // 48/100 without (p ≈ 0.2), with 3.6 % fewer iterations per substep.
        let lumen = Arc::clone(&self.lumen);
        let contact = self.contact(&lumen, self.cfg.friction);
        for j in self.rod.fixed..self.s.len() {
            let q = contact
                .wall(&self.rod.x[j], self.contact_radius(self.s[j]))
                .contact;
            if q.penetration > contact.onset() {
                self.rod.x[j] -= q.normal * (q.penetration - contact.onset());
            }
        }
        // Material angles carried with each device's material (it slid by its insertion
        // change; material that was outside the body had the proximal angle), then turned by
        // the proximal rotation as a start for the twist solve.
        let torsion = self.cfg.torsion;
        let previous: Vec<[f64; 2]> = self
            .s
            .iter()
            .filter(|_| torsion)
            .map(|&s| {
                [0, 1].map(|i| {
                    let from = s - moved[i];
                    if from <= 0.0 || old_twist.len() != old_s.len() {
                        old_rotation[i]
                    } else {
                        interpolate_scalar(&old_s, |k| old_twist[k][i], from)
                    }
                })
            })
            .collect();
        if torsion {
            self.twist = previous
                .iter()
                .map(|p| [0, 1].map(|i| p[i] + self.rotation[i] - old_rotation[i]))
                .collect();
        }
        self.update_material();
        // Material position of each node at the previous substep (for friction): the
        // outermost device present there slid by its own insertion change.
        let slip_ref: Vec<Vec3> = self
            .s
            .iter()
            .map(|&s| {
                let outer = if s <= self.inserted[1] { 1 } else { 0 };
                interpolate(&old_s, &old_x, s - moved[outer], p, d)
            })
            .collect();
        let params = self.params;
        let report = self
            .relax(&contact, &slip_ref, &params, &previous)
            .map_err(|source| SimError::Solve {
                substep: index,
                source,
            })?;
        if self
            .rod
            .x
            .iter()
            .any(|x| !(x.x.is_finite() && x.y.is_finite() && x.z.is_finite()))
        {
            return Err(SimError::Solve {
                substep: index,
                source: SolveError::NonFinite {
                    iteration: report.iterations,
                },
            });
        }
        Ok(report)
    }

    /// Relaxes to equilibrium. With torsion the devices' material angles are solved at
    /// every iterate of the position solve ([`torsion`], friction torque from the iterate's
    /// wall forces and the angles `previous` of the last substep), so the end state balances
    /// forces and torques together; without, one position solve at the current rest
    /// curvature.
    fn relax(
        &mut self,
        contact: &Contact,
        slip_ref: &[Vec3],
        params: &SolverParams,
        previous: &[[f64; 2]],
    ) -> Result<rod::SolveReport, SolveError> {
        let loads = Loads::default();
        if !self.cfg.torsion {
            return self
                .rod
                .solve(&loads, Some(contact), slip_ref, params, &mut self.ws);
        }
        let Simulator {
            rod,
            ws,
            twist,
            twist_nodes,
            twist_ws,
            twist_grid,
            s,
            devices,
            inserted,
            rotation,
            direction,
            ..
        } = self;
        let mut coupling = TwistCoupling {
            s,
            inserted: *inserted,
            devices,
            direction: *direction,
            rotation: *rotation,
            previous,
            friction: contact.friction,
            grid: twist_grid,
            twist,
            nodes: twist_nodes,
            ws: twist_ws,
            grid_nodes: Vec::new(),
            contacts: Vec::new(),
            trial: Vec::new(),
            trial_nodes: Vec::new(),
            trial_grid_nodes: Vec::new(),
            trial_contacts: Vec::new(),
            phi: Vec::new(),
            modes_y: Vec::new(),
        };
        rod.solve_with(
            &loads,
            Some(contact),
            slip_ref,
            params,
            ws,
            Some(&mut coupling),
        )
    }

    /// The wall and self-contact laws of the configuration on `lumen`, with Coulomb
    /// coefficient `friction`.
    fn contact<'a>(&self, lumen: &'a Lumen, friction: f64) -> Contact<'a> {
        Contact {
            lumen,
            stiffness: self.cfg.contact_stiffness_n_per_mm,
            friction,
            slip_epsilon: 0.01,
            smoothing: self.cfg.contact_smoothing_mm,
            blend: self.cfg.wall_blend_mm,
            self_contact: self.cfg.self_contact,
            self_smoothing: self.cfg.self_contact_smoothing_mm,
            offset: self.cfg.contact_offset_mm,
        }
    }

    /// Node arc coordinates for the current inserted lengths (ascending, ghost first).
    fn sample(&self) -> Vec<f64> {
        let tip = self.inserted[0].max(self.inserted[1]);
        let h0 = self.cfg.node_spacing_mm;
        let ratio = self.cfg.body_spacing_ratio.max(1.0);
        let spacing = |s: f64| {
            let f = |d: f64| {
                h0 * if d < 25.0 {
                    1.0
                } else {
                    (1.0 + (ratio - 1.0) * (d - 25.0) / 75.0).min(ratio)
                }
            };
            f((self.inserted[0] - s).abs()).min(f((self.inserted[1] - s).abs()))
        };
        let mut out = Vec::new();
        if tip > 0.05 {
            out.push(tip);
            let mut s = tip;
            loop {
                let h = spacing(s);
                let next = s - h;
                if next <= 0.3 * h {
                    break;
                }
                out.push(next);
                s = next;
            }
        }
        out.push(0.0);
        out.push(-GHOST_MM);
        out.reverse();
        out
    }

    /// Outer radius for wall contact at arc coordinate `s` (mm): the widest device present
    /// there.
    fn contact_radius(&self, s: f64) -> f64 {
        let rad = [
            self.devices[0].outer_radius(),
            self.devices[1].outer_radius(),
        ];
        let r = (0..2)
            .filter(|&i| s <= self.inserted[i] + 1e-9)
            .map(|i| rad[i])
            .fold(0.0, f64::max);
        if r > 0.0 { r } else { rad[0].min(rad[1]) }
    }

    /// Rest lengths, stiffness, radius, the twist solve's node geometry and the rest
    /// curvature of every node for the current sampling, positions, inserted lengths and
    /// material angles.
    fn update_material(&mut self) {
        let n = self.s.len();
        let ei = [
            self.devices[0].bending_stiffness(),
            self.devices[1].bending_stiffness(),
        ];
        if !self.cfg.torsion || self.twist.len() != n {
            self.twist = vec![self.rotation; n];
        }
        self.rod.fixed = 2;
        self.rod.rest_len = self.s.windows(2).map(|w| w[1] - w[0]).collect();
        self.rod.bend_stiffness.clear();
        self.rod.radius.clear();
        for j in 0..n {
            let stiff: f64 = (0..2)
                .filter(|&i| self.s[j] <= self.inserted[i] + 1e-9)
                .map(|i| ei[i])
                .sum();
            let stiff = if stiff > 0.0 { stiff } else { ei[0].min(ei[1]) };
            self.rod.bend_stiffness.push(stiff);
            self.rod.radius.push(self.contact_radius(self.s[j]));
        }
        if self.cfg.torsion {
            self.twist_grid = TwistGrid::new(
                &self.s,
                self.inserted,
                &self.devices,
                self.cfg.twist_spacing_mm,
            );
        }
        twist_frames(
            &self.s,
            &self.rod.x,
            &self.rod,
            self.inserted,
            &self.devices,
            self.direction,
            &mut self.twist_nodes,
        );
        rest_curvature(&self.twist_nodes, &self.twist, &mut self.rod.rest_kappa);
    }

    // ---- read-out ----

    pub fn config(&self) -> &SimConfig {
        &self.cfg
    }

    pub fn device(&self, d: DeviceId) -> &DeviceConfig {
        &self.devices[d.index()]
    }

    /// Inserted length of a device (mm).
    pub fn inserted(&self, d: DeviceId) -> f64 {
        self.inserted[d.index()]
    }

    /// Proximal rotation of a device (rad).
    pub fn rotation(&self, d: DeviceId) -> f64 {
        self.rotation[d.index()]
    }

    /// Material angle of a device's bending plane at its tip (rad, from the Bishop frame
    /// carried from the insertion point; equal to [`Self::rotation`] without torsion).
    pub fn tip_angle(&self, d: DeviceId) -> f64 {
        let i = d.index();
        let l = self.inserted[i];
        let k = self
            .s
            .partition_point(|&s| s <= l + 1e-9)
            .clamp(1, self.s.len());
        self.twist.get(k - 1).map_or(self.rotation[i], |p| p[i])
    }

    /// Simulated time since reset (s).
    /// Solver work summed over every step since construction (substeps, Gauss–Newton
    /// iterations, converged substeps, largest normal force).
    pub fn totals(&self) -> StepStats {
        self.totals
    }

    pub fn time(&self) -> f64 {
        self.time
    }

    /// The point of a device `from_tip` mm behind its tip (along the shared centreline). For a
    /// device inserted less than `from_tip`, the point lies on the insertion line outside the
    /// body (the sheath).
    pub fn point_from_tip(&self, d: DeviceId, from_tip: f64) -> Vec3 {
        interpolate(
            &self.s,
            &self.rod.x,
            self.inserted[d.index()] - from_tip,
            self.insertion,
            self.direction,
        )
    }

    /// Tip position of a device (mm).
    pub fn tip(&self, d: DeviceId) -> Vec3 {
        self.point_from_tip(d, 0.0)
    }

    /// The device's inserted part as a polyline from the insertion point to its tip.
    pub fn device_points(&self, d: DeviceId) -> Vec<Vec3> {
        let l = self.inserted[d.index()];
        let mut pts: Vec<Vec3> = self
            .s
            .iter()
            .zip(&self.rod.x)
            .filter(|(s, _)| **s >= 0.0 && **s < l)
            .map(|(_, x)| *x)
            .collect();
        pts.push(self.tip(d));
        pts
    }

    /// All nodes of the shared centreline (mm), ghost first.
    pub fn nodes(&self) -> &[Vec3] {
        &self.rod.x
    }

    /// Arc coordinate of each node (mm).
    pub fn arcs(&self) -> &[f64] {
        &self.s
    }

    /// Wall normal force on each node after the last step (N).
    pub fn normal_forces(&self) -> &[f64] {
        &self.normal_force
    }

    /// Largest wall normal force on any node after the last step (N).
    /// Wall forces at the end of the last step (or reset).
    pub fn contact_forces(&self) -> ContactForces {
        self.forces
    }

    /// Wall forces from the per-node normal forces `normal_force` (N) of the current nodes,
    /// summed as [`ContactForces`] describes.
    fn measure_forces(&self, normal_force: &[f64]) -> ContactForces {
        let mut out = ContactForces::default();
        let l = self.cfg.tip_force_length_mm;
        for (&f, &s) in normal_force.iter().zip(&self.s) {
            if f <= 0.0 {
                continue;
            }
            out.total += f;
            // The outer device at s: the catheter where it is present.
            let outer = if s <= self.inserted[1] + 1e-9 { 1 } else { 0 };
            if s >= self.inserted[outer] - l {
                out.tip[outer] += f;
            }
        }
        out
    }

    pub fn max_normal_force(&self) -> f64 {
        self.normal_force.iter().copied().fold(0.0, f64::max)
    }

    /// Largest distance by which a node's surface reaches beyond the wall the simulator's
    /// contact uses (the lumen blended over `wall_blend_mm`, which lies up to
    /// `wall_blend_mm`·ln 4 outside the plain union of cones at their joins) (mm; > 0 =
    /// outside).
    pub fn max_wall_excursion(&self) -> f64 {
        self.rod
            .x
            .iter()
            .zip(&self.rod.radius)
            .skip(2)
            .map(|(x, r)| {
                self.lumen
                    .query_blended(x, *r, self.cfg.wall_blend_mm)
                    .contact
                    .penetration
            })
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// Distance of every node's centre beyond the wall (mm; > 0 = the node is outside).
    pub fn max_node_outside(&self) -> f64 {
        self.rod
            .x
            .iter()
            .skip(2)
            .map(|x| self.lumen.signed_distance(x).0)
            .fold(f64::NEG_INFINITY, f64::max)
    }
}

/// Pieces per edge of the predictor's smoothed centreline ([`smooth_centreline`]).
const SMOOTH_SUBDIVISIONS: usize = 4;

/// The sampled centreline `x` (arc coordinates `arcs`) refined into `pieces` per edge along
/// the cubic Hermite curve through its nodes (tangents from central differences in arc
/// length), keeping nodes 0 and 1 (the insertion line) as they are. Sliding nodes placed on
/// this curve instead of the polyline do not cut the chords of a curved wall: on a wall of
/// radius R the chord of an edge h dips h²/8R into it (0.2 mm for 4 mm edges on R = 10 mm).
fn smooth_centreline(arcs: &[f64], x: &[Vec3], pieces: usize) -> Vec<Vec3> {
    let n = x.len();
    if n < 4 || pieces < 2 {
        return x.to_vec();
    }
    let tangent = |k: usize| -> Vec3 {
        let (a, b) = (k.saturating_sub(1).max(1), (k + 1).min(n - 1));
        let ds = arcs[b] - arcs[a];
        if ds > 0.0 {
            (x[b] - x[a]) / ds
        } else {
            Vec3::zeros()
        }
    };
    let mut out = Vec::with_capacity(2 + (n - 2) * pieces);
    out.extend_from_slice(&x[..2]);
    for k in 1..n - 1 {
        let h = arcs[k + 1] - arcs[k];
        let (m0, m1) = (tangent(k) * h, tangent(k + 1) * h);
        for i in 1..=pieces {
            let t = i as f64 / pieces as f64;
            let (t2, t3) = (t * t, t * t * t);
            out.push(
                x[k] * (2.0 * t3 - 3.0 * t2 + 1.0)
                    + m0 * (t3 - 2.0 * t2 + t)
                    + x[k + 1] * (-2.0 * t3 + 3.0 * t2)
                    + m1 * (t3 - t2),
            );
        }
    }
    out
}

/// New node positions for arc coordinates `arcs` that keep every edge at its rest length
/// (so the predictor has no stretch): node 0 and 1 on the insertion line, then each next node
/// is the first point ahead on the previous centreline `old` at exactly the edge length from
/// the last one, continuing straight along the last edge beyond the old tip.
fn follow_curve(old: &[Vec3], arcs: &[f64], insertion: Vec3, direction: Vec3) -> Vec<Vec3> {
    let mut out = Vec::with_capacity(arcs.len());
    out.push(insertion + direction * arcs[0]);
    if arcs.len() < 2 {
        return out;
    }
    out.push(insertion + direction * arcs[1]);
    // Walk the old polyline from the insertion node (index 1): segment k = old[k]..old[k+1].
    let mut k = 1usize;
    let mut t = 0.0f64;
    for j in 2..arcs.len() {
        let h = arcs[j] - arcs[j - 1];
        let c = out[j - 1];
        let next = loop {
            let (a, b) = if k + 1 < old.len() {
                (old[k], old[k + 1])
            } else {
                // Beyond the old tip: a ray along the last edge.
                let last = old.len() - 1;
                let dir = if last >= 1 {
                    (old[last] - old[last - 1])
                        .try_normalize(1e-12)
                        .unwrap_or(direction)
                } else {
                    direction
                };
                (old[last], old[last] + dir * (h + 1.0) * 2.0)
            };
            // Solve |a + τ(b − a) − c| = h for the largest τ ∈ [t, 1] (moving forward).
            let ab = b - a;
            let ac = a - c;
            let qa = ab.norm_squared();
            let qb = 2.0 * ab.dot(&ac);
            let qc = ac.norm_squared() - h * h;
            let disc = qb * qb - 4.0 * qa * qc;
            if qa > 0.0 && disc >= 0.0 {
                let tau = (-qb + disc.sqrt()) / (2.0 * qa);
                if tau >= t - 1e-12 && tau <= 1.0 {
                    t = tau;
                    break a + ab * tau;
                }
            }
            if k + 1 < old.len() {
                k += 1;
                t = 0.0;
            } else {
                // Numerically no hit on the ray (should not happen): step straight ahead.
                break c + (b - a).normalize() * h;
            }
        };
        out.push(next);
    }
    out
}

/// Position at arc coordinate `s` on a sampled centreline: linear between nodes, straight
/// along the insertion line before it (s < first node) and along the last edge beyond the tip.
fn interpolate(arcs: &[f64], x: &[Vec3], s: f64, insertion: Vec3, direction: Vec3) -> Vec3 {
    let n = arcs.len();
    if n < 2 || s <= arcs[0] {
        return insertion + direction * s;
    }
    if s >= arcs[n - 1] {
        let t = (x[n - 1] - x[n - 2])
            .try_normalize(1e-12)
            .unwrap_or(direction);
        return x[n - 1] + t * (s - arcs[n - 1]);
    }
    let (k, t) = bracket(arcs, s);
    x[k - 1] * (1.0 - t) + x[k] * t
}

/// The segment (k − 1, k) of the sorted arc coordinates `arcs` (≥ 2 of them) holding `s`,
/// and the fraction t ∈ [0, 1] of the way along it.
fn bracket(arcs: &[f64], s: f64) -> (usize, f64) {
    let k = arcs.partition_point(|&a| a <= s).clamp(1, arcs.len() - 1);
    let (a, b) = (arcs[k - 1], arcs[k]);
    (
        k,
        if b > a {
            ((s - a) / (b - a)).clamp(0.0, 1.0)
        } else {
            0.0
        },
    )
}

/// The devices' twist as the hidden variables of the position solve ([`rod::RestShape`]):
/// at given positions the twist problem of [`torsion`] is solved on the twist nodes from the
/// accepted angles, and the angles of the other nodes interpolated.
struct TwistCoupling<'a> {
    s: &'a [f64],
    inserted: [f64; 2],
    devices: &'a [DeviceConfig; 2],
    direction: Vec3,
    rotation: [f64; 2],
    /// Angles of the last substep at every node (friction reference).
    previous: &'a [[f64; 2]],
    friction: f64,
    grid: &'a TwistGrid,
    /// Accepted angles (every node) and node geometry (every node from the insertion on);
    /// the twist nodes' geometry and contacts of the accepted state.
    twist: &'a mut Vec<[f64; 2]>,
    nodes: &'a mut Vec<TwistNode>,
    ws: &'a mut TwistWorkspace,
    grid_nodes: Vec<TwistNode>,
    contacts: Vec<torsion::FrictionContact>,
    /// The same for the last relax's trial, and its angles on the twist nodes.
    trial: Vec<[f64; 2]>,
    trial_nodes: Vec<TwistNode>,
    trial_grid_nodes: Vec<TwistNode>,
    trial_contacts: Vec<torsion::FrictionContact>,
    phi: Vec<[f64; 2]>,
    modes_y: Vec<[Vec3; 2]>,
}

impl TwistCoupling<'_> {
    fn problem<'p>(
        &'p self,
        nodes: &'p [TwistNode],
        contacts: &'p [torsion::FrictionContact],
    ) -> TwistProblem<'p> {
        TwistProblem {
            nodes,
            edge_len: &self.grid.edge_len,
            contacts,
            torsional_stiffness: [
                self.devices[0].torsional_stiffness(),
                self.devices[1].torsional_stiffness(),
            ],
            proximal: self.rotation,
            friction: self.friction,
            slip_epsilon: 0.01,
            tip_torque: [0.0; 2],
        }
    }
}

impl rod::RestShape for TwistCoupling<'_> {
    fn relax(
        &mut self,
        rod: &Rod,
        x: &[Vec3],
        wall: &[f64],
        rest_kappa: &mut Vec<Vec3>,
    ) -> (f64, bool) {
        let mut nodes = std::mem::take(&mut self.trial_nodes);
        twist_frames(
            self.s,
            x,
            rod,
            self.inserted,
            self.devices,
            self.direction,
            &mut nodes,
        );
        let mut gnodes = std::mem::take(&mut self.trial_grid_nodes);
        gnodes.clear();
        gnodes.extend(self.grid.nodes.iter().map(|&j| nodes[j - 1]));
        let mut contacts = std::mem::take(&mut self.trial_contacts);
        contacts.clear();
        for j in 2..self.s.len() {
            if wall[j] > 0.0 {
                let (node, weight) = self.grid.map[j];
                let device = if nodes[j - 1].present[1] { 1 } else { 0 };
                contacts.push(torsion::FrictionContact {
                    node,
                    weight,
                    device,
                    radius: rod.radius[j],
                    force: wall[j],
                    previous: self.previous[j][device],
                });
            }
        }
        let mut phi = std::mem::take(&mut self.phi);
        phi.clear();
        phi.extend(self.grid.nodes.iter().map(|&j| self.twist[j]));
        let mut ws = std::mem::take(self.ws);
        let problem = self.problem(&gnodes, &contacts);
        let report = problem.solve(&mut phi, &TwistParams::default(), &mut ws);
        let energy = problem.twist_energy(&phi);
        *self.ws = ws;
        let mut trial = std::mem::take(&mut self.trial);
        self.grid.interpolate(&phi, self.rotation, &mut trial);
        rest_curvature(&nodes, &trial, rest_kappa);
        self.trial = trial;
        self.trial_nodes = nodes;
        self.trial_grid_nodes = gnodes;
        self.trial_contacts = contacts;
        self.phi = phi;
        (energy, report.converged)
    }

    fn accept(&mut self) {
        std::mem::swap(self.twist, &mut self.trial);
        std::mem::swap(self.nodes, &mut self.trial_nodes);
        std::mem::swap(&mut self.grid_nodes, &mut self.trial_grid_nodes);
        std::mem::swap(&mut self.contacts, &mut self.trial_contacts);
    }

    fn modes(&mut self, _rod: &Rod, out: &mut rod::SoftModes) {
        let phi: Vec<[f64; 2]> = self.grid.nodes.iter().map(|&j| self.twist[j]).collect();
        let mut ws = std::mem::take(self.ws);
        let mut y = std::mem::take(&mut self.modes_y);
        let problem = self.problem(&self.grid_nodes, &self.contacts);
        out.y.clear();
        out.y.resize(self.s.len(), [Vec3::zeros(); 2]);
        let mut grid_modes = rod::SoftModes {
            y: std::mem::take(&mut y),
            ..rod::SoftModes::default()
        };
        problem.soft_modes(&phi, &mut ws, &mut grid_modes);
        // soft_modes indexes its y by twist node + 1; the rod by node.
        for (k, &j) in self.grid.nodes.iter().enumerate() {
            out.y[j] = grid_modes.y[k + 1];
        }
        out.stiffness = grid_modes.stiffness;
        out.active = grid_modes.active;
        self.modes_y = grid_modes.y;
        *self.ws = ws;
    }
}

/// The twist nodes of the current sampling ([`torsion`]): which nodes carry an angle, the
/// edge lengths between them and, for every node, the twist node before it and the
/// interpolation weight of the next one.
#[derive(Debug, Clone, Default)]
struct TwistGrid {
    /// Node index of each twist node (the first is the insertion, node 1).
    nodes: Vec<usize>,
    edge_len: Vec<f64>,
    map: Vec<(usize, f64)>,
}

impl TwistGrid {
    /// Twist nodes for arc coordinates `s`: the insertion, every node of a shaped tip and its
    /// neighbours, each device's distal node, and along the bodies nodes `spacing` mm apart.
    fn new(s: &[f64], inserted: [f64; 2], devices: &[DeviceConfig; 2], spacing: f64) -> Self {
        let n = s.len();
        let curved = |j: usize| {
            j < n
                && (0..2).any(|i| {
                    s[j] <= inserted[i] + 1e-9
                        && devices[i].rest_curvature(inserted[i] - s[j]) > 0.0
                })
        };
        let distal = |j: usize| {
            (0..2).any(|i| {
                s[j] <= inserted[i] + 1e-9 && (j + 1 >= n || s[j + 1] > inserted[i] + 1e-9)
            })
        };
        let mut grid = TwistGrid::default();
        if n < 2 {
            return grid;
        }
        grid.nodes.push(1);
        for j in 2..n {
            let last = *grid.nodes.last().expect("insertion node");
            if curved(j)
                || curved(j - 1)
                || curved(j + 1)
                || distal(j)
                || s[j] - s[last] >= spacing - 1e-9
            {
                grid.nodes.push(j);
                grid.edge_len.push(s[j] - s[last]);
            }
        }
        grid.map = vec![(0, 0.0); n];
        let mut k = 0;
        for j in 1..n {
            while k + 1 < grid.nodes.len() && grid.nodes[k + 1] <= j {
                k += 1;
            }
            let a = grid.nodes[k];
            grid.map[j] = if a == j || k + 1 == grid.nodes.len() {
                (k, 0.0)
            } else {
                let b = grid.nodes[k + 1];
                (k, (s[j] - s[a]) / (s[b] - s[a]))
            };
        }
        grid
    }

    /// Angles at every node from those of the twist nodes `phi` (ghost node: `rotation`).
    fn interpolate(&self, phi: &[[f64; 2]], rotation: [f64; 2], out: &mut Vec<[f64; 2]>) {
        out.clear();
        out.push(rotation);
        out.extend(self.map[1..].iter().map(|&(k, t)| {
            if t > 0.0 {
                [0, 1].map(|i| phi[k][i] + t * (phi[k + 1][i] - phi[k][i]))
            } else {
                phi[k]
            }
        }));
    }
}

/// The twist solve's geometry of nodes 1.. (from the insertion point) of `rod` at arc
/// coordinates `s` at positions `x`: presence of the devices, Bishop frame (reference direction transported
/// along the centreline from the insertion), current curvature, bending weight and each
/// device's share of the rest curvature.
fn twist_frames(
    s: &[f64],
    x: &[Vec3],
    rod: &Rod,
    inserted: [f64; 2],
    devices: &[DeviceConfig; 2],
    direction: Vec3,
    out: &mut Vec<TwistNode>,
) {
    let n = s.len();
    let ei = [
        devices[0].bending_stiffness(),
        devices[1].bending_stiffness(),
    ];
    out.clear();
    let mut u = any_perpendicular(&direction);
    let mut prev_t = direction;
    for j in 1..n {
        let present = [0, 1].map(|i| s[j] <= inserted[i] + 1e-9);
        let interior = j + 1 < n;
        let t0 = (x[j] - x[j - 1]).normalize();
        let t1 = if interior {
            (x[j + 1] - x[j]).normalize()
        } else {
            t0
        };
        let t = (t0 + t1).try_normalize(1e-12).unwrap_or(t1);
        u = transport(&u, &prev_t, &t);
        prev_t = t;
        let mut node = TwistNode {
            present,
            t,
            u,
            v: t.cross(&u),
            ..TwistNode::default()
        };
        // Endpoints carry no bending (the rod's energy has none there).
        if interior {
            let (a, b) = (x[j] - x[j - 1], x[j + 1] - x[j]);
            node.kb = a.cross(&b) * (2.0 / (a.norm() * b.norm() + a.dot(&b)));
            node.voronoi = rod.voronoi(j);
            let stiff = rod.bend_stiffness[j];
            node.bend_weight = stiff / node.voronoi;
            node.stiffness = stiff;
            for i in 0..2 {
                if present[i] {
                    node.kappa_ei[i] = devices[i].rest_curvature(inserted[i] - s[j]) * ei[i];
                }
            }
        }
        out.push(node);
    }
}

/// Rest curvature binormal of every node (ghost first, zero) from the devices' material
/// angles `twist` in the frames `nodes` of nodes 1.. .
fn rest_curvature(nodes: &[TwistNode], twist: &[[f64; 2]], out: &mut Vec<Vec3>) {
    out.clear();
    out.push(Vec3::zeros());
    out.extend(
        nodes
            .iter()
            .zip(&twist[1..])
            .map(|(node, phi)| torsion::rest_binormal(node, *phi).0),
    );
}

/// Value at arc coordinate `s` of a per-node quantity `value(k)` sampled at `arcs`: linear
/// between nodes, the end values beyond them.
fn interpolate_scalar(arcs: &[f64], value: impl Fn(usize) -> f64, s: f64) -> f64 {
    let n = arcs.len();
    if n == 0 {
        return 0.0;
    }
    if s <= arcs[0] {
        return value(0);
    }
    if s >= arcs[n - 1] {
        return value(n - 1);
    }
    let (k, t) = bracket(arcs, s);
    value(k - 1) * (1.0 - t) + value(k) * t
}

fn any_perpendicular(u: &Vec3) -> Vec3 {
    let helper = if u.z.abs() < 0.9 {
        Vec3::z()
    } else {
        Vec3::x()
    };
    u.cross(&helper).normalize()
}

/// Parallel transport of `u` (⊥ `from`) to be ⊥ `to`: the minimal rotation taking `from` to `to`.
fn transport(u: &Vec3, from: &Vec3, to: &Vec3) -> Vec3 {
    let axis = from.cross(to);
    let s = axis.norm();
    let c = from.dot(to);
    if s < 1e-12 {
        return (u - to * to.dot(u)).try_normalize(1e-12).unwrap_or(*u);
    }
    let k = axis / s;
    // Rodrigues' rotation by the angle between from and to.
    let r = u * c + k.cross(u) * s + k * k.dot(u) * (1.0 - c);
    (r - to * to.dot(&r)).normalize()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Nodes 4 mm apart on a circle of radius 10 mm (as the body against a bend): the
    /// predictor's smoothed centreline stays on the circle where the polyline's chords dip
    /// h²/8R = 0.2 mm inside it.
    #[test]
    fn smoothed_centreline_follows_a_bend_the_chords_cut() {
        let (r, h) = (10.0, 4.0);
        let n = 12;
        let mut arcs = vec![-1.0, 0.0];
        let mut x = vec![Vec3::new(0.0, -1.0, 0.0), Vec3::zeros()];
        for k in 1..n {
            let s = k as f64 * h;
            let phi = s / r;
            arcs.push(s);
            x.push(Vec3::new(r - r * phi.cos(), r * phi.sin(), 0.0));
        }
        let off_circle = |p: &Vec3| ((p - Vec3::new(r, 0.0, 0.0)).norm() - r).abs();
        let smooth = smooth_centreline(&arcs, &x, SMOOTH_SUBDIVISIONS);
        assert_eq!(smooth.len(), 2 + (x.len() - 2) * SMOOTH_SUBDIVISIONS);
        // Away from the ends, where the tangents are one-sided.
        let inner = &smooth[2 + 2 * SMOOTH_SUBDIVISIONS..smooth.len() - 2 * SMOOTH_SUBDIVISIONS];
        let worst = inner.iter().map(off_circle).fold(0.0, f64::max);
        let chord_mid = off_circle(&((x[5] + x[6]) * 0.5));
        assert!(chord_mid > 0.19, "chord midpoint {chord_mid} mm inside");
        assert!(
            worst < 0.02,
            "smoothed centreline {worst} mm off the circle"
        );
    }
}
