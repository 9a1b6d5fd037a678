//! Quasi-static elastic rod: the equilibrium of a discrete elastic rod (Bergou et al. 2008)
//! under wall contact, Coulomb friction and external loads, found by damped Gauss–Newton
//! (Levenberg–Marquardt) on the total potential energy with a banded direct solve.
//!
//! Why this method: inertia is negligible at ≤ 40 mm/s, so each substep is a static
//! equilibrium. Writing every energy as a sum of squared residuals gives an exact gradient
//! (so the converged state is a true equilibrium, which the beam-theory validation checks)
//! and a positive semi-definite Gauss–Newton matrix whose band (bending couples nodes two
//! apart) is solved in O(n) — the same structure BeamAdapter exploits with its
//! block-tridiagonal solve, without XPBD's iteration-count-dependent stiffness.
//!
//! Energies (N·mm; positions in mm, forces in N):
//! - stretch, near-inextensible: ½ (EA/h) (|e| − h)² per edge, EA = `axial_stiffness`;
//! - bending: ½ (EI/ℓ) |κb − κ̄b|² per interior node, κb = 2 e₀×e₁ / (|e₀||e₁| + e₀·e₁) the
//!   discrete curvature binormal, ℓ the Voronoi length, κ̄b the rest curvature (world frame;
//!   the caller orients it with the device's rotation, see `sim`);
//! - wall contact, penalty per node on the penetration p = d + r (d: signed distance to the
//!   lumen wall, blended between neighbouring centreline cones so it is smooth across their
//!   joins, [`Lumen::query_blended`]; r: node outer radius): normal force k_c p, with its onset
//!   smoothed over |p| < δ (force k_c (p + δ)²/4δ there, [`Contact::energy`]) so the contact
//!   stiffness is continuous; δ = 0 gives the plain ½ k_c max(0, p)². The matrix carries the
//!   normal stiffness and the wall's curvature under a pressed node (F ∇²d);
//! - Coulomb friction, lagged as in IPC (Li et al. 2020): μ λ f0(|P u|) with u the node's
//!   displacement since the previous substep, P the tangent projector, λ the normal force and
//!   f0 IPC's C² mollifier of |·| below the static slip ε (both λ and P taken at the current
//!   iterate), so the converged friction force is μ F_n against the slip (static below ε);
//! - loads: −F·x for point forces; −M φ for an end moment about an axis (φ: angle of the last
//!   edge about that axis).

use crate::anatomy::Vec3;
use crate::lumen::{BlendedContact, Lumen};

use super::band::BandMatrix;

/// A rod's state and material, nodes ordered from the clamped base (index 0) to the tip.
#[derive(Debug, Clone, Default)]
pub struct Rod {
    /// Node positions (mm).
    pub x: Vec<Vec3>,
    /// Rest length of each edge (mm); `x.len() − 1` entries.
    pub rest_len: Vec<f64>,
    /// Bending stiffness EI at each node (N·mm²); used at interior nodes.
    pub bend_stiffness: Vec<f64>,
    /// Rest curvature binormal κ̄b at each node (world frame, dimensionless 2·tan(φ/2)).
    pub rest_kappa: Vec<Vec3>,
    /// Outer radius at each node for wall contact (mm).
    pub radius: Vec<f64>,
    /// The first `fixed` nodes are prescribed (2 = clamped position and tangent).
    pub fixed: usize,
}

/// External loads for validation scenarios.
#[derive(Debug, Clone, Default)]
pub struct Loads {
    /// Dead point forces (node, force N).
    pub forces: Vec<(usize, Vec3)>,
    /// End moment M (N·mm) about a unit axis, acting on the last edge (a conservative couple).
    pub end_moment: Option<EndMoment>,
}

/// A conservative end moment: potential −M·φ, φ the last edge's angle about `axis`, measured
/// from `reference` (a unit vector ⊥ axis).
#[derive(Debug, Clone, Copy)]
pub struct EndMoment {
    pub axis: Vec3,
    pub reference: Vec3,
    pub moment: f64,
}

/// Wall contact and friction settings for a solve.
#[derive(Debug, Clone, Copy)]
pub struct Contact<'a> {
    pub lumen: &'a Lumen,
    /// Penalty stiffness k_c (N/mm).
    pub stiffness: f64,
    /// Coulomb friction coefficient μ.
    pub friction: f64,
    /// Slip below which friction is static (mm).
    pub slip_epsilon: f64,
    /// Width δ (mm) of the smoothed onset of the penalty (0 = the plain ½ k_c max(0, p)²).
    pub smoothing: f64,
    /// Blend width k (mm) of the wall between neighbouring cones ([`Lumen::query_blended`]).
    pub blend: f64,
    /// Self-contact between segments of the rod that are apart along it (the wall's penalty
    /// with its own onset width, see [`SelfPair`]).
    pub self_contact: bool,
    /// Width (mm) of the smoothed onset of the self-contact penalty.
    pub self_smoothing: f64,
    /// Depth (mm) inside the wall of the middle of the smoothed onset: the force ramps in
    /// over penetrations offset ± δ. With a wide onset (δ = 0.3 mm) and no offset a node
    /// pressed with 0.1 N rests 0.21 mm off the wall — a lumen narrower by that, in which a
    /// wire folding back in a 3 mm tube jammed at 7.5 N; offset 0.2 puts it on the wall.
    pub offset: f64,
}

/// Two rod segments, (a, a+1) and (b, b+1) with a < b, far apart along the rod, that may
/// touch (less than their radii plus [`SELF_MARGIN_MM`] apart when listed). The penalty
/// acts on the overlap p = r_a + r_b − d, d the distance between their closest points, with
/// the wall's force law ([`Contact::force`]). Segment against segment, not node against
/// segment: two segments crossing in an X have their nodes farther apart than their
/// crossing point, and node–segment forces on a crossing segment cancel (a wire tip
/// caught across its own loop stayed crossed).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SelfPair {
    pub a: usize,
    pub b: usize,
}

/// Candidate self-contact pairs are those within this of touching (mm); the list is rebuilt
/// when a node has moved half of it.
pub const SELF_MARGIN_MM: f64 = 2.0;

/// Variables the rest curvature depends on that the position solve eliminates: at given
/// positions they take their minimum-energy values (the devices' twist, see
/// [`super::torsion`]), so the solve minimises the reduced energy E(x, φ*(x)).
pub trait RestShape {
    /// At positions `x` (wall normal forces `wall`, N per node) minimises the hidden energy
    /// from the accepted state into a trial state and writes the rest curvature binormal
    /// there into `rest_kappa`. Returns the hidden energy (N·mm, without the bending term,
    /// which the rod's energy holds) and whether the minimisation converged.
    fn relax(
        &mut self,
        rod: &Rod,
        x: &[Vec3],
        wall: &[f64],
        rest_kappa: &mut Vec<Vec3>,
    ) -> (f64, bool);
    /// Makes the last [`Self::relax`] the accepted state.
    fn accept(&mut self);
    /// The accepted state's soft modes for the Newton matrix, see [`SoftModes`].
    fn modes(&mut self, rod: &Rod, out: &mut SoftModes);
}

/// Up to two soft modes v of the hidden variables (the response of each device's twist to a
/// unit torque on its shaped tip) and how they couple with the positions. The reduced
/// Newton matrix is H_xx − B S⁻¹ Bᵀ with B = H_xφ V and S = Vᵀ H_φφ V: the Schur complement
/// of the joint matrix with H_φφ⁻¹ approximated on these modes (never below the true one,
/// so the matrix stays positive semi-definite). Without it the positions see the tip's
/// bending plane as fixed, and turning it — which only the long, soft twist of the device
/// resists — takes many short steps.
#[derive(Debug, Clone, Default)]
pub struct SoftModes {
    /// Per node and mode, w D v: B's column is Σ_j J_jᵀ y_j with J_j the Jacobian of node j's
    /// curvature binormal (N·mm).
    pub y: Vec<[Vec3; 2]>,
    /// S = Vᵀ H_φφ V (N·mm).
    pub stiffness: [[f64; 2]; 2],
    pub active: [bool; 2],
}

/// Closest points of segments p1–q1 and p2–q2 (Ericson, *Real-Time Collision Detection*,
/// 5.1.9): parameters (s, t) ∈ [0, 1]² and the vector from the second point to the first.
#[inline]
fn segment_segment(p1: &Vec3, q1: &Vec3, p2: &Vec3, q2: &Vec3) -> (f64, f64, Vec3) {
    let (d1, d2, r) = (q1 - p1, q2 - p2, p1 - p2);
    let (a, e, f) = (d1.norm_squared(), d2.norm_squared(), d2.dot(&r));
    const EPS: f64 = 1e-18;
    let (s, t) = if a <= EPS && e <= EPS {
        (0.0, 0.0)
    } else if a <= EPS {
        (0.0, (f / e).clamp(0.0, 1.0))
    } else {
        let c = d1.dot(&r);
        if e <= EPS {
            ((-c / a).clamp(0.0, 1.0), 0.0)
        } else {
            let b = d1.dot(&d2);
            let denom = a * e - b * b;
            let s = if denom > EPS {
                ((b * f - c * e) / denom).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let t = (b * s + f) / e;
            if t < 0.0 {
                ((-c / a).clamp(0.0, 1.0), 0.0)
            } else if t > 1.0 {
                (((b - c) / a).clamp(0.0, 1.0), 1.0)
            } else {
                (s, t)
            }
        }
    };
    (s, t, (p1 + d1 * s) - (p2 + d2 * t))
}

impl<'a> Contact<'a> {
    /// The wall as the solver sees it at node position `x` with outer radius `r` (mm).
    #[inline]
    pub fn wall(&self, x: &Vec3, r: f64) -> BlendedContact {
        self.lumen.query_blended(x, r, self.blend)
    }

    /// The penalty law of self-contact: the wall's with the onset width `self_smoothing`.
    pub fn self_law(&self) -> Contact<'a> {
        Contact {
            smoothing: self.self_smoothing,
            offset: 0.0,
            ..*self
        }
    }

    /// Penetration (mm) at which the penalty's force begins.
    #[inline]
    pub fn onset(&self) -> f64 {
        self.offset - self.smoothing
    }

    /// Penalty energy (N·mm) at penetration `p` (mm). With δ > 0 the normal force
    /// k_c (q + δ)² / 4δ, q = p − offset, ramps in over |q| < δ and is k_c q beyond, so force
    /// and stiffness are continuous (the plain penalty's stiffness jumps from 0 to k_c at
    /// contact).
    #[inline]
    pub fn energy(&self, p: f64) -> f64 {
        let (k, d) = (self.stiffness, self.smoothing);
        let p = p - self.offset;
        if p <= -d {
            0.0
        } else if p < d {
            k * (p + d).powi(3) / (12.0 * d)
        } else {
            0.5 * k * p * p + k * d * d / 6.0
        }
    }

    /// Normal force (N) at penetration `p` (mm): the energy's derivative.
    #[inline]
    pub fn force(&self, p: f64) -> f64 {
        let (k, d) = (self.stiffness, self.smoothing);
        let p = p - self.offset;
        if p <= -d {
            0.0
        } else if p < d {
            k * (p + d).powi(2) / (4.0 * d)
        } else {
            k * p
        }
    }

    /// Contact stiffness (N/mm) at penetration `p` (mm): the force's derivative.
    #[inline]
    pub fn stiffness_at(&self, p: f64) -> f64 {
        let (k, d) = (self.stiffness, self.smoothing);
        let p = p - self.offset;
        if p <= -d {
            0.0
        } else if p < d {
            k * (p + d) / (2.0 * d)
        } else {
            k
        }
    }
}

/// Solver settings.
#[derive(Debug, Clone, Copy)]
pub struct SolverParams {
    /// EA of the stretch penalty (N): large, for near-inextensibility.
    pub axial_stiffness: f64,
    pub max_iterations: usize,
    /// Converged when every free node's net force is below this (N).
    pub force_tolerance: f64,
    /// Largest node displacement per iteration (mm): keeps contact linearisation valid.
    pub max_step: f64,
    /// Also converged only when the Newton step from the final iterate moves no node more
    /// than this (mm; 0 = force test only): an estimate of the remaining position error,
    /// which a force tolerance alone leaves large along soft modes (a free J tip: lateral
    /// stiffness ~4e-4 N/mm, so 1e-3 N allows ~2 mm).
    pub step_tolerance: f64,
    /// Trial points turn each free edge the way the step moves its ends, with the step's
    /// linearised change of its length, sweeping from the clamp, instead of adding the step
    /// to the nodes. Added steps stretch an edge of length l turned by a lateral δ by δ²/2l:
    /// with the stretch penalty EA/l that is a tension of EA·δ²/2l² (0.007 N for δ =
    /// 0.013 mm, l = 1.5 mm, EA = 200 N), which kept the wire's tip node above the force
    /// tolerance for most of the iterations of a navigation solve. Same equilibria, shorter
    /// path to them. Not used with a [`RestShape`] (torsion): there the trial adds the step.
    pub rotate_edges: bool,
    /// Contact predictor: a node clear of the wall's force onset (no contact term in the
    /// Newton matrix) that the undamped step would carry past the onset is treated as in
    /// contact for that step, its penalty linearised from the onset — stiffness k_c along the
    /// wall normal, no force at the onset — and the step is solved again. Without it such a
    /// node is carried deep into the wall, the trial's energy rises and the step is damped
    /// and refactored: along the navigation workload 96 % of rejected trials were this (a
    /// node ≤ 0.1 mm outside the onset entering it). Trials are still accepted only on the
    /// true energy and convergence is still the true net force, so equilibria are unchanged.
    pub predict_contact: bool,
}

impl Default for SolverParams {
    fn default() -> Self {
        SolverParams {
            axial_stiffness: 1.0e4,
            max_iterations: 50,
            force_tolerance: 1e-6,
            max_step: 0.5,
            step_tolerance: 0.0,
            rotate_edges: false,
            predict_contact: false,
        }
    }
}

/// Outcome of one equilibrium solve.
#[derive(Debug, Clone, Copy)]
pub struct SolveReport {
    pub iterations: usize,
    /// Largest net force on a free node at the end (N).
    pub residual_force: f64,
    pub converged: bool,
}

/// The solve failed numerically (the caller truncates the episode with `sim_error`).
#[derive(Debug, Clone, thiserror::Error, PartialEq)]
pub enum SolveError {
    #[error("rod solve produced a non-finite value (iteration {iteration})")]
    NonFinite { iteration: usize },
    #[error("rod solve diverged: largest node displacement {displacement_mm:.1} mm")]
    Diverged { displacement_mm: f64 },
}

/// Wall queries taken while evaluating a trial's energy: `Some` for the nodes queried.
type TrialQueries = Vec<Option<BlendedContact>>;

/// Buffers reused across solves (no allocation in the hot loop once warmed up).
#[derive(Debug, Clone)]
pub struct Workspace {
    h: BandMatrix,
    g: Vec<f64>,
    step: Vec<f64>,
    trial: Vec<Vec3>,
    friction_w: Vec<f64>,
    friction_n: Vec<Vec3>,
    /// Wall query at the current iterate (penetration in mm, normal, blended cones), and where
    /// it was taken; `contact_pen` is also the clearance bound of nodes not queried again.
    contact_pen: Vec<f64>,
    contact_wall: Vec<Option<BlendedContact>>,
    contact_at: Vec<Vec3>,
    factor: BandMatrix,
    diag: Vec<f64>,
    shift: Vec<f64>,
    /// Gradient of the contact predictor's linearised penalties ([`SolverParams::predict_contact`]).
    predicted_g: Vec<f64>,
    /// Queries of the last accepted trial (valid for the current iterate when `tq_valid`).
    tq: TrialQueries,
    /// Self-contact candidates and the node positions they were listed at.
    pairs: Vec<SelfPair>,
    pairs_at: Vec<Vec3>,
    /// The pressed pairs' rank-one Hessian terms k·J Jᵀ at the current iterate, as √k·J
    /// over (dof offset, 3-vector) entries; they couple nodes far apart along the rod, off
    /// the band, and enter the Newton step through the Woodbury identity.
    self_rows: Vec<[(Option<usize>, Vec3); 4]>,
    /// Broad-phase buffers of [`Rod::list_pairs`]: arc coordinate per node, and per block of
    /// nodes its first node, end, sphere centre and radius.
    arc: Vec<f64>,
    /// Current segment lengths (mm), for the pair listing's distance bound.
    seg_len: Vec<f64>,
    blocks: Vec<(usize, usize, Vec3, f64)>,
    /// Rest curvature of a trial (with a [`RestShape`]), the soft modes and their dense
    /// columns B (dof × 2).
    rest_trial: Vec<Vec3>,
    modes: SoftModes,
    mode_cols: Vec<f64>,
    /// Normal contact force per node at the solution (N).
    pub normal_force: Vec<f64>,
}

impl Default for Workspace {
    fn default() -> Self {
        Workspace {
            h: BandMatrix::new(0, 8),
            g: Vec::new(),
            step: Vec::new(),
            trial: Vec::new(),
            friction_w: Vec::new(),
            friction_n: Vec::new(),
            contact_pen: Vec::new(),
            contact_wall: Vec::new(),
            contact_at: Vec::new(),
            factor: BandMatrix::new(0, 8),
            diag: Vec::new(),
            shift: Vec::new(),
            predicted_g: Vec::new(),
            tq: TrialQueries::default(),
            pairs: Vec::new(),
            pairs_at: Vec::new(),
            self_rows: Vec::new(),
            arc: Vec::new(),
            seg_len: Vec::new(),
            blocks: Vec::new(),
            rest_trial: Vec::new(),
            modes: SoftModes::default(),
            mode_cols: Vec::new(),
            normal_force: Vec::new(),
        }
    }
}

/// Discrete curvature binormal at the node between edges `a` and `b`, with its derivatives
/// with respect to `a` and `b` (3×3, columns = components of the edge).
#[inline]
fn curvature_binormal(
    a: &Vec3,
    b: &Vec3,
) -> (Vec3, nalgebra::Matrix3<f64>, nalgebra::Matrix3<f64>) {
    let (la, lb) = (a.norm(), b.norm());
    let denom = la * lb + a.dot(b);
    let kb = a.cross(b) * (2.0 / denom);
    let skew = |v: &Vec3| v.cross_matrix();
    // ∂κb/∂a = (−2[b]× − κb (|b| â + b)ᵀ) / D ; ∂κb/∂b = (2[a]× − κb (|a| b̂ + a)ᵀ) / D
    let da = (skew(b) * -2.0 - kb * (a * (lb / la) + b).transpose()) / denom;
    let db = (skew(a) * 2.0 - kb * (b * (la / lb) + a).transpose()) / denom;
    (kb, da, db)
}

/// Angle of edge `e` about `m.axis`, measured from `m.reference`.
fn end_angle(e: &Vec3, m: &EndMoment) -> (f64, Vec3) {
    let r1 = m.axis.cross(&m.reference);
    let (c, s) = (e.dot(&m.reference), e.dot(&r1));
    let phi = s.atan2(c);
    let q = c * c + s * s;
    // ∂φ/∂e = (c r1 − s r0) / (c² + s²)
    let grad = if q > 0.0 {
        (r1 * c - m.reference * s) / q
    } else {
        Vec3::zeros()
    };
    (phi, grad)
}

/// IPC's mollified slip magnitude f0(y) (Li et al. 2020): y²/ε − y³/3ε² + ε/3 below the
/// static slip ε (mm), y beyond; C² at ε, so the friction potential μ λ f0(|u_T|) with lagged
/// λ has a continuous Hessian.
#[inline]
pub(crate) fn slip_f0(y: f64, eps: f64) -> f64 {
    if y >= eps {
        y
    } else {
        y * y / eps - y * y * y / (3.0 * eps * eps) + eps / 3.0
    }
}

/// f0′(y) / y (finite at 0) and f0″(y): the friction force is μ λ f0′(y) along the slip.
#[inline]
pub(crate) fn slip_f1(y: f64, eps: f64) -> (f64, f64) {
    if y >= eps {
        (1.0 / y, 0.0)
    } else {
        (
            2.0 / eps - y / (eps * eps),
            2.0 / eps - 2.0 * y / (eps * eps),
        )
    }
}

/// `ws.step` ← (A + U Uᵀ − B S⁻¹ Bᵀ)⁻¹ `ws.step`, with A the factored band matrix in
/// `ws.factor`, U the self-contact columns `ws.self_rows` and B, S the soft modes'
/// coupling (`ws.mode_cols`, [`SoftModes`]). Woodbury with C = [U B], E = diag(I, −S⁻¹):
/// A⁻¹b − A⁻¹C (E⁻¹ + CᵀA⁻¹C)⁻¹ CᵀA⁻¹b; one band solve for all pairs' columns, one per soft
/// mode, plus a small dense solve.
fn newton_step(ws: &mut Workspace) {
    ws.factor.solve_in_place(&mut ws.step);
    let dof = ws.step.len();
    let modes: Vec<usize> = (0..2).filter(|&m| ws.modes.active[m]).collect();
    let (ms, mm) = (ws.self_rows.len(), modes.len());
    let m = ms + mm;
    if m == 0 {
        return;
    }
    let dense = |c: usize| &ws.mode_cols[modes[c] * dof..(modes[c] + 1) * dof];
    // Row r of Cᵀ times the vector whose entry i is `v(i)`: a pair's row is sparse (four
    // nodes), a mode's dense.
    let c_dot = |r: usize, v: &dyn Fn(usize) -> f64| -> f64 {
        if r < ms {
            ws.self_rows[r]
                .iter()
                .filter_map(|(o, u)| o.map(|o| u.x * v(o) + u.y * v(o + 1) + u.z * v(o + 2)))
                .sum()
        } else {
            dense(r - ms)
                .iter()
                .enumerate()
                .map(|(i, a)| a * v(i))
                .sum()
        }
    };
    // W = A⁻¹C: the pairs' columns interleaved (`w_self[i * ms + c]`, one multi-column solve
    // from the first free node of any pair; a pair's column is zero before its own), the soft
    // modes' dense columns one by one (`w_modes`, column-major).
    let mut w_self = vec![0.0; dof * ms];
    let mut first = dof;
    for (c, row) in ws.self_rows.iter().enumerate() {
        for (o, u) in row {
            if let Some(o) = *o {
                w_self[o * ms + c] += u.x;
                w_self[(o + 1) * ms + c] += u.y;
                w_self[(o + 2) * ms + c] += u.z;
                first = first.min(o);
            }
        }
    }
    ws.factor.solve_many_in_place_from(&mut w_self, ms, first);
    let mut w_modes = vec![0.0; dof * mm];
    for c in 0..mm {
        let col = &mut w_modes[c * dof..(c + 1) * dof];
        col.copy_from_slice(dense(c));
        ws.factor.solve_in_place(col);
    }
    // Entry i of W's column c.
    let w_at = |c: usize, i: usize| -> f64 {
        if c < ms {
            w_self[i * ms + c]
        } else {
            w_modes[(c - ms) * dof + i]
        }
    };
    let k = nalgebra::DMatrix::from_fn(m, m, |r, c| {
        let e_inv = match (r < ms, c < ms) {
            (true, true) => (r == c) as u8 as f64,
            (false, false) => -ws.modes.stiffness[modes[r - ms]][modes[c - ms]],
            _ => 0.0,
        };
        c_dot(r, &|i| w_at(c, i)) + e_inv
    });
    let rhs = nalgebra::DVector::from_fn(m, |r, _| c_dot(r, &|i| ws.step[i]));
    // Positive definite with self-contact columns only; indefinite with soft modes.
    let y = if mm == 0 {
        k.cholesky().map(|ch| ch.solve(&rhs))
    } else {
        k.lu().solve(&rhs)
    };
    let Some(y) = y else {
        return;
    };
    if !y.iter().all(|v| v.is_finite()) {
        return;
    }
    // step −= W y: per entry the pairs' columns in order, then the modes'.
    if ms > 0 {
        for (v, w) in ws.step.iter_mut().zip(w_self.chunks_exact(ms)) {
            for (wc, yc) in w.iter().zip(&y.as_slice()[..ms]) {
                *v -= wc * yc;
            }
        }
    }
    for (col, yc) in w_modes.chunks_exact(dof).zip(&y.as_slice()[ms..]) {
        for (v, wc) in ws.step.iter_mut().zip(col) {
            *v -= wc * yc;
        }
    }
}

impl Rod {
    pub fn len(&self) -> usize {
        self.x.len()
    }

    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// Length of rod a node's curvature stands for (mm): half of each adjacent edge; at the
    /// clamp (the last prescribed node) only the free side's half, since the edge before the
    /// clamp is a rigid ghost edge that only fixes the tangent.
    pub(crate) fn voronoi(&self, j: usize) -> f64 {
        if self.fixed >= 2 && j == self.fixed - 1 {
            0.5 * self.rest_len[j]
        } else {
            0.5 * (self.rest_len[j - 1] + self.rest_len[j])
        }
    }

    /// Energy at positions `x` (N·mm), split into (elastic + contact + loads, friction with the
    /// lagged weights in `ws`). Wall queries made here are written to `tq` (the next iterate's
    /// queries if this trial is accepted).
    #[allow(clippy::too_many_arguments, clippy::needless_range_loop)]
    fn energy(
        &self,
        x: &[Vec3],
        rest_kappa: &[Vec3],
        loads: &Loads,
        contact: Option<&Contact>,
        slip_ref: &[Vec3],
        ws: &Workspace,
        params: &SolverParams,
        tq: &mut TrialQueries,
    ) -> (f64, f64) {
        let n = x.len();
        let mut e = 0.0;
        for j in 0..n - 1 {
            let d = (x[j + 1] - x[j]).norm() - self.rest_len[j];
            e += 0.5 * params.axial_stiffness / self.rest_len[j] * d * d;
        }
        for j in 1..n - 1 {
            let a = x[j] - x[j - 1];
            let b = x[j + 1] - x[j];
            let kb = a.cross(&b) * (2.0 / (a.norm() * b.norm() + a.dot(&b)));
            e += 0.5 * self.bend_stiffness[j] / self.voronoi(j)
                * (kb - rest_kappa[j]).norm_squared();
        }
        tq.clear();
        tq.resize(n, None);
        if let Some(c) = contact {
            for j in self.fixed..n {
                // Distances are 1-Lipschitz: a node that moved less than its clearance at the
                // last query cannot penetrate, so it needs no new query.
                let moved = (x[j] - ws.contact_at[j]).norm();
                if ws.contact_pen[j] + moved > c.onset() {
                    let b = c.wall(&x[j], self.radius[j]);
                    e += c.energy(b.contact.penetration);
                    tq[j] = Some(b);
                }
            }
        }
        if let Some(c) = contact.map(|c| c.self_law()) {
            for p in &ws.pairs {
                let (pen, _, _, _) = self.self_overlap(x, p);
                e += c.energy(pen);
            }
        }
        for (i, f) in &loads.forces {
            e -= f.dot(&x[*i]);
        }
        if let Some(m) = &loads.end_moment {
            e -= m.moment * end_angle(&(x[n - 1] - x[n - 2]), m).0;
        }
        (e, self.friction_energy(x, contact, slip_ref, ws))
    }

    /// Friction energy ½ w |P u|² at positions `x` with the lagged weights in `ws` (N·mm).
    #[allow(clippy::needless_range_loop)] // parallel per-node arrays
    fn friction_energy(
        &self,
        x: &[Vec3],
        contact: Option<&Contact>,
        slip_ref: &[Vec3],
        ws: &Workspace,
    ) -> f64 {
        let mut e = 0.0;
        if let Some(c) = contact {
            let eps = c.slip_epsilon;
            for j in self.fixed..x.len() {
                if ws.friction_w[j] > 0.0 {
                    let u = x[j] - slip_ref[j];
                    let nn = ws.friction_n[j];
                    let ut = u - nn * nn.dot(&u);
                    e += ws.friction_w[j] * slip_f0(ut.norm(), eps);
                }
            }
        }
        e
    }

    /// The deepest overlap of two self-contact segments at the current positions, as a
    /// fraction of their summed radii (≤ 0 when none touch). Penalty contact only resists
    /// overlap it sees: a solve that moved one strand a large part of its diameter into
    /// another (one too large a step) can settle with them crossed, which the caller must
    /// not accept as an equilibrium.
    pub fn max_self_overlap(&self, ws: &Workspace) -> f64 {
        ws.pairs
            .iter()
            .map(|p| self.self_overlap(&self.x, p).0 / self.pair_radius(p))
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// Summed outer radii of a self-contact pair's segments (mm).
    #[inline]
    fn pair_radius(&self, p: &SelfPair) -> f64 {
        let seg = |a: usize| self.radius[a].max(self.radius[a + 1]);
        seg(p.a) + seg(p.b)
    }

    /// Overlap (mm) of a self-contact pair at positions `x`, the closest points' parameters
    /// (s on segment a, t on segment b) and the unit direction from b's point to a's.
    #[inline]
    fn self_overlap(&self, x: &[Vec3], p: &SelfPair) -> (f64, f64, f64, Vec3) {
        let (a, b) = (p.a, p.b);
        let (s, t, v) = segment_segment(&x[a], &x[a + 1], &x[b], &x[b + 1]);
        let d = v.norm();
        let n = if d > 1e-12 { v / d } else { Vec3::zeros() };
        (self.pair_radius(p) - d, s, t, n)
    }

    /// Lists the self-contact candidates at the current positions into `ws.pairs`: segments
    /// within their radii plus [`SELF_MARGIN_MM`], more than a quarter turn around their
    /// contact radius apart along the rod, and closer in space than 0.7 × their distance
    /// along it (the rod between them turns by more than ~160°: a straight or gently bent
    /// rod lists none).
    fn list_pairs(&self, ws: &mut Workspace, smoothing: f64) {
        ws.pairs.clear();
        ws.pairs_at.clear();
        ws.pairs_at.extend_from_slice(&self.x);
        let n = self.x.len();
        if n < 4 {
            return;
        }
        let mut arc = std::mem::take(&mut ws.arc);
        arc.clear();
        arc.push(0.0);
        for h in &self.rest_len {
            arc.push(arc.last().copied().unwrap_or(0.0) + h);
        }
        let r_max = self.radius.iter().copied().fold(0.0, f64::max);
        let reach_max = 2.0 * r_max + SELF_MARGIN_MM + smoothing;
        // Broad phase: blocks of consecutive nodes in bounding spheres; block b holds nodes
        // b·B .. (b+1)·B and the segments starting there (so its sphere includes the node
        // after it).
        const B: usize = 8;
        let mut blocks = std::mem::take(&mut ws.blocks);
        blocks.clear();
        blocks.extend((0..n.div_ceil(B)).map(|b| {
            let (lo, hi) = (b * B, ((b + 1) * B).min(n));
            let pts = &self.x[lo..(hi + 1).min(n)];
            let c = pts.iter().sum::<Vec3>() / pts.len() as f64;
            let r = pts.iter().map(|p| (p - c).norm()).fold(0.0, f64::max);
            (lo, hi, c, r)
        }));
        let seg_radius = |k: usize| self.radius[k].max(self.radius[k + 1]);
        let mut seg_len = std::mem::take(&mut ws.seg_len);
        seg_len.clear();
        seg_len.extend(self.x.windows(2).map(|w| (w[1] - w[0]).norm()));
        for (bi, &(ilo, ihi, ic, ir)) in blocks.iter().enumerate() {
            for &(klo, khi, kc, kr) in &blocks[bi..] {
                if (ic - kc).norm() > ir + kr + reach_max {
                    continue;
                }
                // Segment 0 is the ghost edge outside the body.
                for a in ilo.max(1)..ihi.min(n - 1) {
                    for b in klo.max(a + 1)..khi.min(n - 1) {
                        let reach = seg_radius(a) + seg_radius(b);
                        // Arc length between the segments' nearest ends.
                        let along = arc[b] - arc[a + 1];
                        if along < std::f64::consts::FRAC_PI_2 * reach {
                            continue;
                        }
                        // Every point of a segment is within its length of its first node,
                        // so this bounds the segments' distance from below: a pair it puts
                        // beyond either listing limit is skipped without the exact distance.
                        let limit = (reach + SELF_MARGIN_MM + smoothing).min(0.7 * along);
                        let lower = (self.x[a] - self.x[b]).norm() - seg_len[a] - seg_len[b];
                        if lower > limit + 1e-9 {
                            continue;
                        }
                        let (_, _, v) =
                            segment_segment(&self.x[a], &self.x[a + 1], &self.x[b], &self.x[b + 1]);
                        let d = v.norm();
                        if d < reach + SELF_MARGIN_MM + smoothing && d < 0.7 * along {
                            ws.pairs.push(SelfPair { a, b });
                        }
                    }
                }
            }
        }
        ws.arc = arc;
        ws.seg_len = seg_len;
        ws.blocks = blocks;
    }

    /// Finds the static equilibrium from the current positions (warm start).
    ///
    /// `slip_ref` holds each node's material position at the previous substep (for friction);
    /// it is ignored without contact. Per-node normal forces end up in `ws.normal_force`.
    pub fn solve(
        &mut self,
        loads: &Loads,
        contact: Option<&Contact>,
        slip_ref: &[Vec3],
        params: &SolverParams,
        ws: &mut Workspace,
    ) -> Result<SolveReport, SolveError> {
        self.solve_with(loads, contact, slip_ref, params, ws, None)
    }

    /// [`Self::solve`] with a rest curvature that depends on hidden variables minimised at
    /// every iterate and trial ([`RestShape`]: the devices' twist). The positions' gradient
    /// at that minimum is the reduced energy's gradient (envelope theorem), the line search
    /// runs on the reduced energy and the Newton matrix carries the hidden soft modes
    /// ([`SoftModes`]), so the converged state balances forces and torques together. A solve
    /// whose hidden minimisation did not converge at the last iterate is not converged.
    #[allow(clippy::needless_range_loop)] // parallel per-node arrays
    pub fn solve_with(
        &mut self,
        loads: &Loads,
        contact: Option<&Contact>,
        slip_ref: &[Vec3],
        params: &SolverParams,
        ws: &mut Workspace,
        mut shape: Option<&mut dyn RestShape>,
    ) -> Result<SolveReport, SolveError> {
        let n = self.x.len();
        let nf = n.saturating_sub(self.fixed);
        ws.normal_force.clear();
        ws.normal_force.resize(n, 0.0);
        ws.friction_w.clear();
        ws.friction_w.resize(n, 0.0);
        ws.friction_n.clear();
        ws.friction_n.resize(n, Vec3::zeros());
        ws.contact_pen.clear();
        ws.contact_pen.resize(n, f64::NEG_INFINITY);
        ws.contact_wall.clear();
        ws.contact_wall.resize(n, None);
        ws.contact_at.clear();
        ws.contact_at.extend_from_slice(&self.x);
        if nf == 0 {
            return Ok(SolveReport {
                iterations: 0,
                residual_force: 0.0,
                converged: true,
            });
        }
        ws.pairs.clear();
        if let Some(c) = contact.filter(|c| c.self_contact) {
            self.list_pairs(ws, c.self_smoothing);
        }
        let dof = 3 * nf;
        let mut lambda = 1e-4;
        let mut residual = f64::INFINITY;
        // Elastic + contact energy of the current iterate if known from the accepted trial,
        // and whether that trial's wall queries hold for it.
        let mut base_prev: Option<f64> = None;
        let mut tq_valid = false;
        let mut rest_ok = true;
        // The hidden energy of the current iterate (0 without a RestShape).
        let mut hidden = 0.0;
        ws.modes.active = [false; 2];
        // Turned edges only for the position-only problem: with hidden variables (torsion)
        // 2–3 of the 342 substeps of `validate::bent_tube_turn` did not converge with them
        // (all do with added steps).
        let rotate = params.rotate_edges && shape.is_none();
        for it in 0..params.max_iterations {
            if let Some(c) = contact.filter(|c| c.self_contact) {
                let moved = self
                    .x
                    .iter()
                    .zip(&ws.pairs_at)
                    .map(|(a, b)| (a - b).norm_squared())
                    .fold(0.0, f64::max);
                if moved > (0.5 * SELF_MARGIN_MM).powi(2) {
                    self.list_pairs(ws, c.self_smoothing);
                    // The energy of the current iterate changes with the list.
                    base_prev = None;
                }
            }
            // Lagged friction weights and contact forces at the current iterate.
            if let Some(c) = contact {
                for j in self.fixed..n {
                    // A node that moved less than its clearance at its last query is still
                    // clear of the wall (distances are 1-Lipschitz): keep the cached bound.
                    if it > 0
                        && ws.contact_pen[j] + (self.x[j] - ws.contact_at[j]).norm() < c.onset()
                    {
                        ws.normal_force[j] = 0.0;
                        ws.friction_w[j] = 0.0;
                        continue;
                    }
                    // The accepted trial's energy may already have queried this point.
                    let cached = if tq_valid { ws.tq[j] } else { None };
                    let b = cached.unwrap_or_else(|| c.wall(&self.x[j], self.radius[j]));
                    let q = b.contact;
                    ws.contact_wall[j] = Some(b);
                    ws.contact_pen[j] = q.penetration;
                    ws.contact_at[j] = self.x[j];
                    let fn_ = c.force(q.penetration);
                    ws.normal_force[j] = fn_;
                    if fn_ > 0.0 && c.friction > 0.0 {
                        ws.friction_w[j] = c.friction * fn_;
                        ws.friction_n[j] = q.normal;
                    } else {
                        ws.friction_w[j] = 0.0;
                    }
                }
            }
            if let Some(sh) = shape.as_mut() {
                // Hidden variables at the start; later iterates keep those of their accepted
                // trial (relaxed with the previous iterate's wall forces, the same once the
                // positions have settled).
                if it == 0 {
                    let mut rk = std::mem::take(&mut ws.rest_trial);
                    (hidden, rest_ok) = sh.relax(self, &self.x, &ws.normal_force, &mut rk);
                    sh.accept();
                    std::mem::swap(&mut self.rest_kappa, &mut rk);
                    ws.rest_trial = rk;
                }
                let mut modes = std::mem::take(&mut ws.modes);
                sh.modes(self, &mut modes);
                ws.modes = modes;
                // The current iterate's energy changes with the rest curvature.
                base_prev = None;
            }
            self.assemble(loads, contact, slip_ref, params, ws);
            residual = (0..nf)
                .map(|k| {
                    (ws.g[3 * k].powi(2) + ws.g[3 * k + 1].powi(2) + ws.g[3 * k + 2].powi(2)).sqrt()
                })
                .fold(0.0, f64::max);
            if !residual.is_finite() {
                return Err(SolveError::NonFinite { iteration: it });
            }
            let force_met = residual < params.force_tolerance && rest_ok;
            if force_met && params.step_tolerance <= 0.0 {
                return Ok(SolveReport {
                    iterations: it,
                    residual_force: residual,
                    converged: true,
                });
            }
            if force_met {
                // The step test needs the undamped Newton step.
                lambda = 1e-9;
            }
            tq_valid = false;
            // The energy at the current iterate: the accepted trial's, with the new friction
            // weights.
            let e0 = hidden
                + match base_prev {
                    Some(b) => b + self.friction_energy(&self.x, contact, slip_ref, ws),
                    None => {
                        let mut tq = std::mem::take(&mut ws.tq);
                        let (b, f) = self.energy(
                            &self.x,
                            &self.rest_kappa,
                            loads,
                            contact,
                            slip_ref,
                            ws,
                            params,
                            &mut tq,
                        );
                        ws.tq = tq;
                        b + f
                    }
                };
            ws.diag.clear();
            ws.diag.extend((0..dof).map(|i| ws.h.diagonal(i)));
            let mut accepted = false;
            let mut predicted = false;
            for _attempt in 0..12 {
                ws.shift.clear();
                ws.shift
                    .extend(ws.diag.iter().map(|d| lambda * d.max(1e-9) + 1e-12));
                if !ws.factor.cholesky_shifted_from(&ws.h, &ws.shift) {
                    lambda *= 10.0;
                    continue;
                }
                ws.step.clear();
                ws.step.extend(ws.g.iter().map(|v| -v));
                newton_step(ws);
                if let Some(c) = contact.filter(|_| params.predict_contact && !predicted) {
                    predicted = true;
                    if self.predict_contact(c, nf, ws) {
                        // The predicted contacts stay in `ws.h` for the rest of this
                        // iteration's attempts; a later (more damped) attempt solves with
                        // the true gradient, so there they only stiffen those nodes.
                        if !ws.factor.cholesky_shifted_from(&ws.h, &ws.shift) {
                            lambda *= 10.0;
                            continue;
                        }
                        ws.step.clear();
                        ws.step
                            .extend(ws.g.iter().zip(&ws.predicted_g).map(|(g, e)| -g - e));
                        newton_step(ws);
                    }
                }
                // Limit the largest node displacement.
                let biggest = (0..nf)
                    .map(|k| {
                        (ws.step[3 * k].powi(2)
                            + ws.step[3 * k + 1].powi(2)
                            + ws.step[3 * k + 2].powi(2))
                        .sqrt()
                    })
                    .fold(0.0, f64::max);
                if !biggest.is_finite() {
                    return Err(SolveError::NonFinite { iteration: it });
                }
                if force_met && biggest <= params.step_tolerance {
                    return Ok(SolveReport {
                        iterations: it,
                        residual_force: residual,
                        converged: true,
                    });
                }
                let scale = if biggest > params.max_step {
                    params.max_step / biggest
                } else {
                    1.0
                };
                // Only a descent direction may be taken (the energy test below allows a
                // rounding-size increase).
                let slope: f64 = ws.g.iter().zip(&ws.step).map(|(g, d)| g * d).sum();
                if slope.is_nan() || slope >= 0.0 {
                    lambda *= 10.0;
                    continue;
                }
                self.fill_trial(ws, nf, scale, rotate);
                let mut tq = std::mem::take(&mut ws.tq);
                let mut rk = std::mem::take(&mut ws.rest_trial);
                // Without hidden variables the trial keeps the current rest curvature.
                let (hidden1, ok1) = match shape.as_mut() {
                    Some(sh) => sh.relax(self, &ws.trial, &ws.normal_force, &mut rk),
                    None => (0.0, true),
                };
                let trial_kappa = if shape.is_some() {
                    &rk
                } else {
                    &self.rest_kappa
                };
                let (b1, f1) = self.energy(
                    &ws.trial,
                    trial_kappa,
                    loads,
                    contact,
                    slip_ref,
                    ws,
                    params,
                    &mut tq,
                );
                ws.tq = tq;
                ws.rest_trial = rk;
                let e1 = b1 + f1 + hidden1;
                if e1.is_finite() && e1 <= e0 + 1e-12 * e0.abs() {
                    std::mem::swap(&mut self.x, &mut ws.trial);
                    if let Some(sh) = shape.as_mut() {
                        sh.accept();
                        std::mem::swap(&mut self.rest_kappa, &mut ws.rest_trial);
                        (hidden, rest_ok) = (hidden1, ok1);
                    }
                    base_prev = Some(b1);
                    tq_valid = true;
                    lambda = (lambda / 3.0).max(1e-9);
                    accepted = true;
                    break;
                }
                lambda *= 10.0;
            }
            if !accepted {
                // No decrease possible at this precision: we are at a (numerical) minimum.
                return Ok(SolveReport {
                    iterations: it,
                    residual_force: residual,
                    converged: residual < params.force_tolerance && rest_ok,
                });
            }
        }
        if let Some(c) = contact {
            for j in self.fixed..n {
                ws.normal_force[j] =
                    c.force(c.wall(&self.x[j], self.radius[j]).contact.penetration);
            }
        }
        Ok(SolveReport {
            iterations: params.max_iterations,
            residual_force: residual,
            converged: false,
        })
    }

    /// The contact predictor of [`SolverParams::predict_contact`]: adds k_c·n nᵀ to `ws.h`
    /// and k_c·(p − onset)·n to `ws.predicted_g` for each free node queried at the current
    /// iterate (penetration p below [`Contact::onset`], wall normal n) whose step `ws.step`
    /// reaches past the middle of the onset (p + n·step > offset); false if there is none.
    fn predict_contact(&self, c: &Contact, nf: usize, ws: &mut Workspace) -> bool {
        ws.predicted_g.clear();
        ws.predicted_g.resize(3 * nf, 0.0);
        let mut any = false;
        for k in 0..nf {
            let j = self.fixed + k;
            // Nodes not queried at this iterate are farther from the wall than they moved.
            if self.x[j] != ws.contact_at[j] {
                continue;
            }
            let Some(b) = &ws.contact_wall[j] else {
                continue;
            };
            let (p, n) = (b.contact.penetration, b.contact.normal);
            let step = Vec3::new(ws.step[3 * k], ws.step[3 * k + 1], ws.step[3 * k + 2]);
            if p >= c.onset() || p + n.dot(&step) <= c.offset {
                continue;
            }
            ws.h.add_block3(3 * k, 3 * k, &(n * n.transpose() * c.stiffness));
            let g = n * (c.stiffness * (p - c.onset()));
            ws.predicted_g[3 * k..3 * k + 3].copy_from_slice(g.as_slice());
            any = true;
        }
        any
    }

    /// `ws.trial` = current positions + `factor` × `ws.step` on the free nodes; with `rotate`
    /// each free edge then keeps that sum's direction and its current length plus the step's
    /// linearised change, placed from the clamp outwards ([`SolverParams::rotate_edges`]).
    fn fill_trial(&self, ws: &mut Workspace, nf: usize, factor: f64, rotate: bool) {
        ws.trial.clear();
        ws.trial.extend_from_slice(&self.x);
        for k in 0..nf {
            let j = self.fixed + k;
            ws.trial[j] +=
                Vec3::new(ws.step[3 * k], ws.step[3 * k + 1], ws.step[3 * k + 2]) * factor;
        }
        if !rotate || self.fixed == 0 {
            return;
        }
        // Edge j − 1 → j: `added` is its end in the added-step trial, `placed` its start as
        // already placed.
        let mut placed = self.x[self.fixed - 1];
        let mut added_prev = placed;
        for j in self.fixed..self.x.len() {
            let added = ws.trial[j];
            let edge = self.x[j] - self.x[j - 1];
            let len = edge.norm();
            let turned = added - added_prev;
            let new_len = len + edge.dot(&(turned - edge)) / len;
            let t = turned.norm();
            placed += if t > 0.0 && new_len > 0.0 {
                turned * (new_len / t)
            } else {
                turned
            };
            added_prev = added;
            ws.trial[j] = placed;
        }
    }

    /// Gradient `ws.g` and Gauss–Newton matrix `ws.h` over the free nodes.
    fn assemble(
        &self,
        loads: &Loads,
        contact: Option<&Contact>,
        slip_ref: &[Vec3],
        params: &SolverParams,
        ws: &mut Workspace,
    ) {
        let n = self.x.len();
        let f = self.fixed;
        let nf = n - f;
        ws.h.reset(3 * nf);
        ws.mode_cols.clear();
        if ws.modes.active.iter().any(|&a| a) {
            ws.mode_cols.resize(2 * 3 * nf, 0.0);
        }
        ws.self_rows.clear();
        ws.g.clear();
        ws.g.resize(3 * nf, 0.0);
        let x = &self.x;
        // Helpers over free nodes: node j → dof offset, None if fixed.
        let off = |j: usize| (j >= f).then(|| 3 * (j - f));
        let (h, g) = (&mut ws.h, &mut ws.g);
        let add_g = |g: &mut Vec<f64>, j: usize, v: &Vec3| {
            if let Some(o) = off(j) {
                g[o] += v.x;
                g[o + 1] += v.y;
                g[o + 2] += v.z;
            }
        };
        // Block (i, j), i ≥ j: only the lower part of the symmetric matrix is stored.
        let add_h = |h: &mut BandMatrix, i: usize, j: usize, m: &nalgebra::Matrix3<f64>| {
            debug_assert!(i >= j);
            if let (Some(oi), Some(oj)) = (off(i), off(j)) {
                h.add_block3(oi, oj, m);
            }
        };
        // Stretch.
        for j in 0..n - 1 {
            let e = x[j + 1] - x[j];
            let l = e.norm();
            let k = params.axial_stiffness / self.rest_len[j];
            let t = e / l;
            let force = t * (k * (l - self.rest_len[j]));
            add_g(g, j + 1, &force);
            add_g(g, j, &-force);
            let kk = t * t.transpose() * k;
            add_h(h, j, j, &kk);
            add_h(h, j + 1, j + 1, &kk);
            add_h(h, j + 1, j, &-kk);
        }
        // Bending.
        for j in 1..n - 1 {
            let a = x[j] - x[j - 1];
            let b = x[j + 1] - x[j];
            let (kb, da, db) = curvature_binormal(&a, &b);
            let w = self.bend_stiffness[j] / self.voronoi(j);
            let r = kb - self.rest_kappa[j];
            // Jacobians with respect to nodes j−1, j, j+1: −da, da − db, db.
            let ga = da.tr_mul(&r) * w;
            let gb = db.tr_mul(&r) * w;
            add_g(g, j - 1, &-ga);
            add_g(g, j, &(ga - gb));
            add_g(g, j + 1, &gb);
            // Blocks Jmᵀ Jq from three products: with A = daᵀda, B = daᵀdb, C = dbᵀdb,
            // J0ᵀJ0 = A, J1ᵀJ0 = Bᵀ − A, J2ᵀJ0 = −Bᵀ, J1ᵀJ1 = A − B − Bᵀ + C, J2ᵀJ1 = Bᵀ − C,
            // J2ᵀJ2 = C.
            let aa = da.tr_mul(&da) * w;
            let ab = da.tr_mul(&db) * w;
            let bb = db.tr_mul(&db) * w;
            let ba = ab.transpose();
            add_h(h, j - 1, j - 1, &aa);
            add_h(h, j, j - 1, &(ba - aa));
            add_h(h, j + 1, j - 1, &-ba);
            add_h(h, j, j, &(aa - ab - ba + bb));
            add_h(h, j + 1, j, &(ba - bb));
            add_h(h, j + 1, j + 1, &bb);
            for m in 0..2 {
                if !ws.modes.active[m] {
                    continue;
                }
                // B's column: Σ_j J_jᵀ y_j, J_j = (−da, da − db, db) over nodes j−1, j, j+1.
                let y = ws.modes.y[j][m];
                let (ya, yb) = (da.tr_mul(&y), db.tr_mul(&y));
                let col = &mut ws.mode_cols[m * 3 * nf..(m + 1) * 3 * nf];
                for (node, v) in [(j - 1, -ya), (j, ya - yb), (j + 1, yb)] {
                    if let Some(o) = off(node) {
                        col[o] += v.x;
                        col[o + 1] += v.y;
                        col[o + 2] += v.z;
                    }
                }
            }
        }
        // Contact and friction.
        if let Some(c) = contact {
            for j in f..n {
                let pen = ws.contact_pen[j];
                if let (true, Some(b)) = (pen > c.onset(), &ws.contact_wall[j]) {
                    let normal = b.contact.normal;
                    // Normal stiffness, plus the wall's curvature under a pressed node
                    // (F ∇²d, positive semi-definite): without it the Gauss–Newton matrix
                    // misses the restoring stiffness along a curved wall and steps overshoot.
                    let fc = c.force(pen);
                    add_g(g, j, &(normal * fc));
                    // The ramp's own stiffness (exact). Until 2026-12-21 the full k_c past
                    // p = 0: with the 0.3 mm ramp that over-stiffened the nodes pressed into
                    // its upper half (down to 1/6 of k_c at p = 0), and they left the wall
                    // by a fixed fraction per iteration (20.5 vs 18.2 it/substep along the
                    // navigation bench).
                    let kn = c.stiffness_at(pen);
                    let mut hc = normal * normal.transpose() * kn;
                    if fc > 0.0 {
                        hc += c.lumen.blended_hessian(&x[j], b) * fc;
                    }
                    add_h(h, j, j, &hc);
                }
                let w = ws.friction_w[j];
                if w > 0.0 {
                    let nn = ws.friction_n[j];
                    let p = nalgebra::Matrix3::identity() - nn * nn.transpose();
                    let u = x[j] - slip_ref[j];
                    let ut = p * u;
                    let y = ut.norm();
                    let eps = c.slip_epsilon;
                    let (f1_over_y, df1) = slip_f1(y, eps);
                    if y > 0.0 {
                        add_g(g, j, &(ut * (w * f1_over_y)));
                        let uh = ut / y;
                        let uu = uh * uh.transpose();
                        add_h(h, j, j, &((uu * df1 + (p - uu) * f1_over_y) * w));
                    } else {
                        add_h(h, j, j, &(p * (w * f1_over_y)));
                    }
                }
            }
        }
        if let Some(c) = contact.map(|c| c.self_law()) {
            for p in &ws.pairs {
                let (pen, s, t, nrm) = self.self_overlap(x, p);
                if pen <= c.onset() {
                    continue;
                }
                // E(p), p = r − |x_a(s) − x_b(t)| at the closest points (fixed s, t: the
                // envelope theorem): ∂p/∂x_a = −(1−s) n, ∂p/∂x_{a+1} = −s n,
                // ∂p/∂x_b = (1−t) n, ∂p/∂x_{b+1} = t n.
                let f = c.force(pen);
                let kn = if pen > 0.0 {
                    c.stiffness
                } else {
                    c.stiffness_at(pen)
                };
                let dp = [
                    (p.a, -(1.0 - s)),
                    (p.a + 1, -s),
                    (p.b, 1.0 - t),
                    (p.b + 1, t),
                ];
                for (j, w) in dp {
                    add_g(g, j, &(nrm * (f * w)));
                }
                let sk = kn.sqrt();
                ws.self_rows.push(dp.map(|(j, w)| (off(j), nrm * (w * sk))));
            }
        }
        for (i, fo) in &loads.forces {
            add_g(g, *i, &-fo);
        }
        if let Some(m) = &loads.end_moment {
            let (_, grad) = end_angle(&(x[n - 1] - x[n - 2]), m);
            add_g(g, n - 1, &(-grad * m.moment));
            add_g(g, n - 2, &(grad * m.moment));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tube_lumen() -> Lumen {
        let a = crate::sim::validate::straight_tube_anatomy(3.0);
        Lumen::new(&a)
    }

    /// A step that turns a straight rod about its clamp (first order: δ = θ ẑ × x) stretches
    /// every edge when added to the nodes, by l(√(1 + θ²) − 1); turned edges keep their length.
    #[test]
    fn rotated_trials_keep_edge_lengths_added_ones_stretch() {
        let rod = crate::sim::validate::straight_cantilever(10.0, 10, 1.0);
        let mut ws = Workspace::default();
        let nf = rod.len() - rod.fixed;
        let theta = 0.1;
        ws.step = (rod.fixed..rod.len())
            .flat_map(|j| {
                let d = Vec3::z().cross(&rod.x[j]) * theta;
                [d.x, d.y, d.z]
            })
            .collect();
        let lengths = |x: &[Vec3]| -> Vec<f64> {
            x.windows(2).skip(1).map(|w| (w[1] - w[0]).norm()).collect()
        };
        rod.fill_trial(&mut ws, nf, 1.0, false);
        let stretch = (1.0 + theta * theta).sqrt() - 1.0;
        for l in lengths(&ws.trial) {
            assert!((l - (1.0 + stretch)).abs() < 1e-12, "added: {l}");
        }
        rod.fill_trial(&mut ws, nf, 1.0, true);
        for l in lengths(&ws.trial) {
            assert!((l - 1.0).abs() < 1e-12, "turned: {l}");
        }
        // The tip turned by atan θ about the clamp, as the step intended.
        let tip = ws.trial[rod.len() - 1];
        assert!((tip.y.atan2(tip.x) - theta.atan()).abs() < 1e-12);
    }

    /// Both trial forms reach the same large-deflection cantilever (α = F L²/EI = 10): the
    /// equilibrium does not depend on how trial points are formed, only the iteration count
    /// (measured: 1,476 iterations over the 10 increments added, 395 turned).
    #[test]
    fn rotated_trials_reach_the_same_equilibrium_in_fewer_iterations() {
        let [(added, it_added), (turned, it_turned)] = [false, true].map(|rotate| {
            let params = SolverParams {
                max_iterations: 20_000,
                force_tolerance: 1e-7,
                max_step: 5.0,
                rotate_edges: rotate,
                ..SolverParams::default()
            };
            crate::sim::validate::cantilever_tip_with(100.0, 1.0, 1e-3, 50, &params)
                .unwrap_or_else(|| panic!("rotate {rotate}: a solve failed or did not converge"))
        });
        eprintln!("tips {added:?} / {turned:?}, iterations added {it_added} turned {it_turned}");
        // Within what the force tolerance leaves along the softest mode (EI/L³ = 1e-6 N/mm:
        // 1e-7 N ≈ 0.1 mm at worst); measured 2e-3 mm of an 81 mm deflection.
        assert!((added - turned).norm() < 1e-2, "{added:?} vs {turned:?}");
        assert!(it_turned < it_added, "{it_turned} vs {it_added}");
    }

    /// The contact predictor changes the path, not the equilibrium: a cantilever in a 3 mm
    /// tube, 0.5 mm off its axis (where the wall normal is defined), its tip pushed sideways
    /// (1e-3 N, ~50 mm of free deflection) into the wall, solved from straight with and
    /// without it (the first Newton step carries the tip far into the wall), ends within
    /// 1e-4 mm node by node; with the offset law the pressed tip sits `offset` deeper.
    #[test]
    fn contact_predictor_reaches_the_same_equilibrium() {
        let lumen = tube_lumen();
        let solve = |predict: bool, offset: f64| {
            let (segments, h) = (30, 2.0);
            let n = segments + 2;
            let mut rod = Rod {
                x: (0..n)
                    .map(|i| Vec3::new(0.5, 0.0, (i as f64 - 1.0) * h))
                    .collect(),
                rest_len: vec![h; n - 1],
                bend_stiffness: vec![1.32; n],
                rest_kappa: vec![Vec3::zeros(); n],
                radius: vec![0.445; n],
                fixed: 2,
            };
            let c = Contact {
                lumen: &lumen,
                stiffness: 50.0,
                friction: 0.0,
                slip_epsilon: 0.01,
                smoothing: 0.05,
                blend: 0.0,
                self_contact: false,
                self_smoothing: 0.05,
                offset,
            };
            let params = SolverParams {
                max_iterations: 2_000,
                force_tolerance: 1e-9,
                max_step: 4.0,
                rotate_edges: true,
                predict_contact: predict,
                ..SolverParams::default()
            };
            let loads = Loads {
                forces: vec![(n - 1, Vec3::new(1e-3, 0.0, 0.0))],
                end_moment: None,
            };
            let slip = rod.x.clone();
            let mut ws = Workspace::default();
            let r = rod
                .solve(&loads, Some(&c), &slip, &params, &mut ws)
                .unwrap();
            assert!(r.converged, "predict {predict}: {r:?}");
            let force: f64 = ws.normal_force.iter().sum();
            (rod.x, r.iterations, force)
        };
        let (off, it_off, f_off) = solve(false, 0.0);
        let (on, it_on, f_on) = solve(true, 0.0);
        let worst = off
            .iter()
            .zip(&on)
            .map(|(a, b)| (a - b).norm())
            .fold(0.0, f64::max);
        // Measured: 19 iterations either way, 1e-6 mm apart.
        eprintln!(
            "iterations without the predictor {it_off}, with it {it_on}; {worst:.1e} mm apart"
        );
        assert!(worst < 1e-4, "equilibria differ by {worst} mm");
        assert!(off.last().unwrap().x > 2.0, "the tip must reach the wall");
        assert!((f_off - f_on).abs() < 1e-6);
        // The offset law: nearly the same wall load (measured 0.4 % less: the rod's shape
        // changes with the contact 0.2 mm farther out), the contact 0.2 mm deeper.
        let (deep, _, f_deep) = solve(true, 0.2);
        assert!((f_deep - f_off).abs() < 2e-2 * f_off, "{f_deep} vs {f_off}");
        let dx = deep.last().unwrap().x - off.last().unwrap().x;
        assert!((dx - 0.2).abs() < 0.02, "tip {dx} mm deeper");
    }

    /// The smoothed penalty: force = dE/dp and stiffness = dF/dp (central differences), both
    /// continuous at ±δ, and the plain penalty ½ k max(0, p)² for δ = 0.
    #[test]
    fn contact_penalty_derivatives_and_continuity() {
        let lumen = tube_lumen();
        for d in [0.0, 0.05] {
            let c = Contact {
                lumen: &lumen,
                stiffness: 50.0,
                friction: 0.0,
                slip_epsilon: 0.01,
                smoothing: d,
                blend: 0.0,
                self_contact: false,
                self_smoothing: d,
                offset: 0.0,
            };
            let h = 1e-6;
            for p in [-0.2, -0.04, -0.01, 0.0, 0.02, 0.049, 0.3] {
                let fd = (c.energy(p + h) - c.energy(p - h)) / (2.0 * h);
                assert!(
                    (fd - c.force(p)).abs() < 1e-4,
                    "δ {d}, p {p}: {fd} vs {}",
                    c.force(p)
                );
                if p != 0.0 || d > 0.0 {
                    let kd = (c.force(p + h) - c.force(p - h)) / (2.0 * h);
                    assert!((kd - c.stiffness_at(p)).abs() < 1e-3, "δ {d}, p {p}");
                }
            }
            if d > 0.0 {
                for edge in [-d, d] {
                    let (a, b) = (edge - 1e-9, edge + 1e-9);
                    assert!((c.energy(a) - c.energy(b)).abs() < 1e-7);
                    assert!((c.force(a) - c.force(b)).abs() < 1e-6);
                    assert!((c.stiffness_at(a) - c.stiffness_at(b)).abs() < 1e-5);
                }
                assert!(c.force(-d) == 0.0 && c.force(0.0) > 0.0);
            } else {
                assert_eq!(c.energy(0.3), 0.5 * 50.0 * 0.09);
                assert_eq!(c.force(-0.01), 0.0);
            }
        }
    }
}
