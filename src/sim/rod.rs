//! Quasi-static elastic rod: the equilibrium of a discrete elastic rod (Bergou et al. 2008)
//! under wall contact, Coulomb friction and external loads, found by Newton's method with
//! Levenberg–Marquardt damping on the total potential energy and a banded direct solve.
//!
//! Why this method: inertia is negligible at ≤ 40 mm/s, so each substep is a static
//! equilibrium, a minimum of the potential energy below. The gradient is exact (so the
//! converged state is a true equilibrium, which the beam-theory validation checks) and so is
//! the Hessian of the elastic terms: the stretch term's geometric stiffness
//! (T/|e|)(I − t tᵀ) (negative under compression, which is what makes a pushed rod buckle) and
//! the second-order bending terms Σ r·∇²κb are included, so the iteration converges
//! quadratically also at large deflection and near buckling. Contact keeps its Gauss–Newton
//! term k_c n nᵀ (the wall's curvature term is dropped) and friction its IRLS weight matrix.
//! The Hessian can be indefinite; the damping λ·diag is raised until the banded Cholesky
//! succeeds, adapted from the actual/predicted energy decrease, and carried over to the next
//! solve in the [`Workspace`]. The band (bending couples nodes two apart) is solved in O(n) —
//! the same structure BeamAdapter exploits with its block-tridiagonal solve, without XPBD's
//! iteration-count-dependent stiffness. Steps are accepted on a sufficient decrease of the
//! energy, evaluated as a sum of per-term differences (free of the cancellation that makes
//! a total-energy comparison meaningless near the solution), and capped in node displacement.
//! Convergence: see [`Rod::solve`].
//!
//! Energies (N·mm; positions in mm, forces in N):
//! - stretch, near-inextensible: ½ (EA/h) (|e| − h)² per edge, EA = `axial_stiffness`;
//! - bending: ½ (EI/ℓ) |κb − κ̄b|² per interior node, κb = 2 e₀×e₁ / (|e₀||e₁| + e₀·e₁) the
//!   discrete curvature binormal, ℓ the Voronoi length, κ̄b the rest curvature (world frame;
//!   the caller orients it with the device's rotation, see `sim`);
//! - wall contact, penalty: ½ k_c max(0, d + r)² per node (d: signed distance to the lumen
//!   wall, r: node outer radius), normal force k_c max(0, d + r);
//! - Coulomb friction, lagged and regularised (as in IPC, Li et al. 2020): ½ w |P u|² with u
//!   the node's displacement since the previous substep, P the tangent projector and
//!   w = μ F_n / max(|P u|, ε), updated every iteration, so the converged friction force is
//!   μ F_n against the slip (static below ε);
//! - loads: −F·x for point forces; −M φ for an end moment about an axis (φ: angle of the last
//!   edge about that axis).

use crate::anatomy::Vec3;
use crate::lumen::Lumen;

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
}

impl Default for SolverParams {
    fn default() -> Self {
        SolverParams {
            axial_stiffness: 1.0e4,
            max_iterations: 50,
            force_tolerance: 1e-6,
            max_step: 0.5,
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

/// Newton steps smaller than this fraction of the shortest free edge count as converged.
pub const STEP_TOLERANCE: f64 = 1e-4;
/// Smallest damping factor λ (relative to each node's diagonal stiffness): the "undamped"
/// Newton step of the convergence test and the floor of the adaptive damping.
const LAMBDA_MIN: f64 = 1e-12;
const LAMBDA_MAX: f64 = 1e12;
/// Damping of a fresh [`Workspace`].
const LAMBDA_INITIAL: f64 = 1e-6;
/// Sufficient decrease: accept a step if ΔE ≤ ARMIJO · (predicted ΔE).
const ARMIJO: f64 = 1e-4;
/// Factorisations (with trial energies) per iteration before giving up on a decrease.
const MAX_ATTEMPTS: usize = 24;

/// Buffers reused across solves (no allocation in the hot loop once warmed up), and the
/// damping carried from one solve to the next.
#[derive(Debug, Clone)]
pub struct Workspace {
    h: BandMatrix,
    factor: BandMatrix,
    g: Vec<f64>,
    step: Vec<f64>,
    /// Damping scale per dof: the mean diagonal of the node's 3×3 Hessian block.
    damp: Vec<f64>,
    /// Trial displacement per node (zero on prescribed nodes) and trial positions.
    dx: Vec<Vec3>,
    trial: Vec<Vec3>,
    /// Edge vectors, edge lengths and curvature binormals at the current iterate.
    edge: Vec<Vec3>,
    edge_len: Vec<f64>,
    kappa: Vec<Vec3>,
    friction_w: Vec<f64>,
    friction_n: Vec<Vec3>,
    /// Wall query per node: penetration (mm), normal, and where it was taken. Invariant:
    /// a node whose penetration is > 0 was queried at its current position; any other node's
    /// clearance bound (−penetration − distance moved since the query, distances being
    /// 1-Lipschitz) shows it out of contact.
    contact_pen: Vec<f64>,
    contact_normal: Vec<Vec3>,
    contact_at: Vec<Vec3>,
    trial_pen: Vec<f64>,
    trial_normal: Vec<Vec3>,
    trial_at: Vec<Vec3>,
    /// Estimated penetration at the current iterate (first order from the last query) and
    /// the nodes out of contact that the current step's model has put in contact.
    pen_est: Vec<f64>,
    activated: Vec<usize>,
    rhs: Vec<f64>,
    /// Levenberg–Marquardt damping factor, kept across solves (warm start).
    lambda: f64,
    /// Normal contact force per node at the solution (N).
    pub normal_force: Vec<f64>,
}

impl Default for Workspace {
    fn default() -> Self {
        Workspace {
            h: BandMatrix::new(0, 8),
            factor: BandMatrix::new(0, 8),
            g: Vec::new(),
            step: Vec::new(),
            damp: Vec::new(),
            dx: Vec::new(),
            trial: Vec::new(),
            edge: Vec::new(),
            edge_len: Vec::new(),
            kappa: Vec::new(),
            friction_w: Vec::new(),
            friction_n: Vec::new(),
            contact_pen: Vec::new(),
            contact_normal: Vec::new(),
            contact_at: Vec::new(),
            trial_pen: Vec::new(),
            trial_normal: Vec::new(),
            trial_at: Vec::new(),
            pen_est: Vec::new(),
            activated: Vec::new(),
            rhs: Vec::new(),
            lambda: LAMBDA_INITIAL,
            normal_force: Vec::new(),
        }
    }
}

type Mat3 = nalgebra::Matrix3<f64>;

/// Discrete curvature binormal at the node between edges `a` and `b` (lengths `la`, `lb`).
#[inline]
fn kappa_b(a: &Vec3, b: &Vec3, la: f64, lb: f64) -> Vec3 {
    a.cross(b) * (2.0 / (la * lb + a.dot(b)))
}

/// Bending of one node with edges `a` (incoming) and `b` (outgoing): the curvature binormal
/// κb, the gradient of E = ½ w |κb − κ̄b|² with respect to `a` and `b`, and its exact Hessian
/// blocks (aa, ab, bb), i.e. w (Jᵀ J + ∇²(r·κb)) with J = ∂κb/∂(a, b) and r = κb − κ̄b held
/// fixed in the second term.
///
/// With κb = 2N/D, N = r·(a×b) and D = |a||b| + a·b, f = r·κb has
/// ∇²f = (2/D) ∇²N − (∇f ∇Dᵀ + ∇D ∇fᵀ)/D − (f/D) ∇²D, where ∇²N has the off-diagonal blocks
/// ∂²N/∂a∂b = −[r]× (and its transpose), ∇D = (|b| â + b, |a| b̂ + a),
/// ∂²D/∂a² = (|b|/|a|)(I − â âᵀ), ∂²D/∂b² = (|a|/|b|)(I − b̂ b̂ᵀ), ∂²D/∂a∂b = â b̂ᵀ + I.
#[inline]
fn bending_terms(
    a: &Vec3,
    b: &Vec3,
    la: f64,
    lb: f64,
    rest: &Vec3,
    w: f64,
) -> (Vec3, Vec3, Vec3, Mat3, Mat3, Mat3) {
    let denom = la * lb + a.dot(b);
    let inv = 1.0 / denom;
    let kb = a.cross(b) * (2.0 * inv);
    let r = kb - rest;
    let (ah, bh) = (a / la, b / lb);
    let gda = a * (lb / la) + b;
    let gdb = b * (la / lb) + a;
    // ∂κb/∂a = (−2[b]× − κb ∇_a Dᵀ) / D ; ∂κb/∂b = (2[a]× − κb ∇_b Dᵀ) / D
    let da = (b.cross_matrix() * -2.0 - kb * gda.transpose()) * inv;
    let db = (a.cross_matrix() * 2.0 - kb * gdb.transpose()) * inv;
    let fa = da.tr_mul(&r);
    let fb = db.tr_mul(&r);
    let f = kb.dot(&r);
    let fd = f * inv;
    let id = Mat3::identity();
    let faa = -(fa * gda.transpose() + gda * fa.transpose()) * inv
        - (id - ah * ah.transpose()) * (fd * lb / la);
    let fbb = -(fb * gdb.transpose() + gdb * fb.transpose()) * inv
        - (id - bh * bh.transpose()) * (fd * la / lb);
    let fab = r.cross_matrix() * (-2.0 * inv)
        - (fa * gdb.transpose() + gda * fb.transpose()) * inv
        - (ah * bh.transpose() + id) * fd;
    let haa = (da.tr_mul(&da) + faa) * w;
    let hab = (da.tr_mul(&db) + fab) * w;
    let hbb = (db.tr_mul(&db) + fbb) * w;
    (kb, fa * w, fb * w, haa, hab, hbb)
}

/// Angle of edge `e` about `m.axis`, measured from `m.reference`, with its gradient and
/// Hessian with respect to `e`.
fn end_angle(e: &Vec3, m: &EndMoment) -> (f64, Vec3, Mat3) {
    let r0 = m.reference;
    let r1 = m.axis.cross(&r0);
    let (c, s) = (e.dot(&r0), e.dot(&r1));
    let phi = s.atan2(c);
    let q = c * c + s * s;
    if q > 0.0 {
        // ∂φ/∂e = (c r1 − s r0) / q ;
        // ∂²φ/∂e² = [2cs (r0 r0ᵀ − r1 r1ᵀ) + (s² − c²)(r0 r1ᵀ + r1 r0ᵀ)] / q²
        let grad = (r1 * c - r0 * s) / q;
        let hess = ((r0 * r0.transpose() - r1 * r1.transpose()) * (2.0 * c * s)
            + (r0 * r1.transpose() + r1 * r0.transpose()) * (s * s - c * c))
            / (q * q);
        (phi, grad, hess)
    } else {
        (phi, Vec3::zeros(), Mat3::zeros())
    }
}

/// Largest 3-vector norm over the node blocks of a dof vector.
fn max_node_norm(v: &[f64]) -> f64 {
    v.chunks_exact(3)
        .map(|c| (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt())
        .fold(0.0, f64::max)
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
    fn voronoi(&self, j: usize) -> f64 {
        if self.fixed >= 2 && j == self.fixed - 1 {
            0.5 * self.rest_len[j]
        } else {
            0.5 * (self.rest_len[j - 1] + self.rest_len[j])
        }
    }

    /// Total energy at positions `x` with the friction weights in `ws` (N·mm), querying the
    /// wall at every node. The solver only needs energy differences ([`Self::trial_change`]);
    /// this is their reference in the tests.
    #[cfg(test)]
    fn energy(
        &self,
        x: &[Vec3],
        loads: &Loads,
        contact: Option<&Contact>,
        slip_ref: &[Vec3],
        ws: &Workspace,
        params: &SolverParams,
    ) -> f64 {
        let n = x.len();
        let mut e = 0.0;
        for j in 0..n - 1 {
            let d = (x[j + 1] - x[j]).norm() - self.rest_len[j];
            e += 0.5 * params.axial_stiffness / self.rest_len[j] * d * d;
        }
        for j in 1..n - 1 {
            let a = x[j] - x[j - 1];
            let b = x[j + 1] - x[j];
            let kb = kappa_b(&a, &b, a.norm(), b.norm());
            e += 0.5 * self.bend_stiffness[j] / self.voronoi(j)
                * (kb - self.rest_kappa[j]).norm_squared();
        }
        if let Some(c) = contact {
            for j in self.fixed..n {
                let pen = c.lumen.query(&x[j], self.radius[j]).penetration;
                if pen > 0.0 {
                    e += 0.5 * c.stiffness * pen * pen;
                }
                if ws.friction_w[j] > 0.0 {
                    let u = x[j] - slip_ref[j];
                    let nn = ws.friction_n[j];
                    let ut = u - nn * nn.dot(&u);
                    e += 0.5 * ws.friction_w[j] * ut.norm_squared();
                }
            }
        }
        for (i, f) in &loads.forces {
            e -= f.dot(&x[*i]);
        }
        if let Some(m) = &loads.end_moment {
            e -= m.moment * end_angle(&(x[n - 1] - x[n - 2]), m).0;
        }
        e
    }

    /// Finds the static equilibrium from the current positions (warm start).
    ///
    /// `slip_ref` holds each node's material position at the previous substep (for friction);
    /// it is ignored without contact. Per-node normal forces end up in `ws.normal_force`.
    ///
    /// Converged means both: the largest net force on a free node is below
    /// `params.force_tolerance`, and the Newton step there — with the exact Hessian, which
    /// must factorise with the negligible damping 1e-12·diag (a stable equilibrium, not a
    /// saddle) — would move no node by more than [`STEP_TOLERANCE`] × the shortest free edge.
    /// The step test is what makes the criterion independent of the load scale: a soft mode
    /// (a long free tip, a cantilever under a tiny load) can have a net force far below any
    /// absolute tolerance while still far from equilibrium, but not a small Newton step.
    /// A solve that can find no energy decrease (at the rounding floor) or runs out of
    /// iterations reports `converged: false`.
    pub fn solve(
        &mut self,
        loads: &Loads,
        contact: Option<&Contact>,
        slip_ref: &[Vec3],
        params: &SolverParams,
        ws: &mut Workspace,
    ) -> Result<SolveReport, SolveError> {
        let n = self.x.len();
        let f = self.fixed.min(n);
        let nf = n - f;
        ws.normal_force.clear();
        ws.normal_force.resize(n, 0.0);
        ws.friction_w.clear();
        ws.friction_w.resize(n, 0.0);
        ws.friction_n.clear();
        ws.friction_n.resize(n, Vec3::zeros());
        ws.contact_pen.clear();
        ws.contact_pen.resize(n, f64::NEG_INFINITY);
        ws.contact_normal.clear();
        ws.contact_normal.resize(n, Vec3::zeros());
        ws.contact_at.clear();
        ws.contact_at.extend_from_slice(&self.x);
        if nf == 0 || n < 2 {
            return Ok(SolveReport {
                iterations: 0,
                residual_force: 0.0,
                converged: true,
            });
        }
        ws.trial_pen.clear();
        ws.trial_pen.resize(n, f64::NEG_INFINITY);
        ws.trial_normal.clear();
        ws.trial_normal.resize(n, Vec3::zeros());
        ws.trial_at.clear();
        ws.trial_at.extend_from_slice(&self.x);
        ws.trial.clear();
        ws.trial.extend_from_slice(&self.x);
        ws.dx.clear();
        ws.dx.resize(n, Vec3::zeros());
        if let Some(c) = contact {
            for j in f..n {
                let q = c.lumen.query(&self.x[j], self.radius[j]);
                ws.contact_pen[j] = q.penetration;
                ws.contact_normal[j] = q.normal;
            }
        }
        let step_tol = STEP_TOLERANCE
            * self.rest_len[f.saturating_sub(1)..]
                .iter()
                .copied()
                .fold(f64::INFINITY, f64::min);
        let mut lambda = ws.lambda.clamp(LAMBDA_MIN, LAMBDA_MAX);
        let mut nu = 2.0;
        let mut residual = f64::INFINITY;
        let mut report = None;
        for it in 0..params.max_iterations {
            // Lagged friction weights at the current iterate (contact is exact there).
            if let Some(c) = contact {
                for j in f..n {
                    let fn_ = c.stiffness * ws.contact_pen[j].max(0.0);
                    if fn_ > 0.0 && c.friction > 0.0 {
                        let nn = ws.contact_normal[j];
                        let u = self.x[j] - slip_ref[j];
                        let ut = u - nn * nn.dot(&u);
                        ws.friction_w[j] = c.friction * fn_ / ut.norm().max(c.slip_epsilon);
                        ws.friction_n[j] = nn;
                    } else {
                        ws.friction_w[j] = 0.0;
                    }
                }
            }
            self.assemble(loads, contact, slip_ref, params, ws);
            residual = max_node_norm(&ws.g);
            if !residual.is_finite() {
                return Err(SolveError::NonFinite { iteration: it });
            }
            ws.damp.clear();
            for k in 0..nf {
                let o = 3 * k;
                let d = ((ws.h.diagonal(o) + ws.h.diagonal(o + 1) + ws.h.diagonal(o + 2)) / 3.0)
                    .max(1e-12);
                ws.damp.extend_from_slice(&[d, d, d]);
            }
            if contact.is_some() {
                ws.pen_est.clear();
                ws.pen_est.resize(n, f64::NEG_INFINITY);
                for j in f..n {
                    ws.pen_est[j] = ws.contact_pen[j]
                        + ws.contact_normal[j].dot(&(self.x[j] - ws.contact_at[j]));
                }
            }
            // Convergence test with the (nearly) undamped Newton step; if it fails, that step
            // is the first one tried.
            let mut newton_ready = false;
            if residual < params.force_tolerance && self.newton_step(ws, LAMBDA_MIN, contact) {
                if max_node_norm(&ws.step) <= step_tol {
                    report = Some(SolveReport {
                        iterations: it,
                        residual_force: residual,
                        converged: true,
                    });
                    break;
                }
                newton_ready = true;
            }
            let mut accepted = false;
            for _attempt in 0..MAX_ATTEMPTS {
                let lam = if newton_ready {
                    newton_ready = false;
                    LAMBDA_MIN
                } else if self.newton_step(ws, lambda, contact) {
                    lambda
                } else {
                    lambda = (lambda * 10.0).clamp(1e-9, LAMBDA_MAX);
                    continue;
                };
                let biggest = max_node_norm(&ws.step);
                if !biggest.is_finite() {
                    return Err(SolveError::NonFinite { iteration: it });
                }
                let alpha = if biggest > params.max_step {
                    params.max_step / biggest
                } else {
                    1.0
                };
                let predicted = self.predicted_change(ws, alpha, contact);
                let de = self.trial_change(alpha, loads, contact, slip_ref, params, ws);
                if predicted < 0.0 && de.is_finite() && de <= ARMIJO * predicted {
                    std::mem::swap(&mut self.x, &mut ws.trial);
                    std::mem::swap(&mut ws.contact_pen, &mut ws.trial_pen);
                    std::mem::swap(&mut ws.contact_normal, &mut ws.trial_normal);
                    std::mem::swap(&mut ws.contact_at, &mut ws.trial_at);
                    let rho = de / predicted;
                    let shrink = (1.0 - (2.0 * rho - 1.0).powi(3)).max(0.1);
                    lambda = (lam * shrink).clamp(LAMBDA_MIN, LAMBDA_MAX);
                    nu = 2.0;
                    accepted = true;
                    break;
                }
                if lam >= lambda {
                    lambda = (lambda * nu).clamp(LAMBDA_MIN, LAMBDA_MAX);
                    nu *= 2.0;
                }
            }
            if !accepted {
                // No decrease possible at this precision.
                report = Some(SolveReport {
                    iterations: it,
                    residual_force: residual,
                    converged: false,
                });
                break;
            }
        }
        ws.lambda = lambda;
        if let Some(c) = contact {
            for j in f..n {
                ws.normal_force[j] = c.stiffness * ws.contact_pen[j].max(0.0);
            }
        }
        Ok(report.unwrap_or(SolveReport {
            iterations: params.max_iterations,
            residual_force: residual,
            converged: false,
        }))
    }

    /// Factorises H + λ·diag(damp) and solves for the step −(H + λD)⁻¹ g into `ws.step`;
    /// false if the damped matrix is not positive definite.
    ///
    /// With contact, the step minimises the piecewise-quadratic model in which every node's
    /// wall term is ½ k_c max(0, d + n·Δx)² (d its penetration, n its normal): a node out of
    /// contact that the step would push into the wall gets its contact stiffness k_c n nᵀ and
    /// the pull k_c d n (d < 0) and the step is solved again (a few active-set rounds). So
    /// Newton's step stops at the wall instead of passing through it, and at a node that just
    /// touches the wall (where the penalty's second derivative jumps) the step is that of the
    /// side the node is going to.
    fn newton_step(&self, ws: &mut Workspace, lambda: f64, contact: Option<&Contact>) -> bool {
        let f = self.fixed;
        ws.activated.clear();
        ws.rhs.clear();
        ws.rhs.extend(ws.g.iter().map(|v| -v));
        for _round in 0..4 {
            ws.factor.copy_from(&ws.h);
            ws.factor.add_scaled_diagonal(lambda, &ws.damp);
            if let Some(c) = contact {
                for &j in &ws.activated {
                    let nn = ws.contact_normal[j];
                    ws.factor.add_block3(
                        3 * (j - f),
                        3 * (j - f),
                        &(nn * nn.transpose() * c.stiffness),
                    );
                }
            }
            if !ws.factor.cholesky() {
                return false;
            }
            ws.step.clear();
            ws.step.extend_from_slice(&ws.rhs);
            ws.factor.solve_in_place(&mut ws.step);
            let Some(c) = contact else { break };
            let mut changed = false;
            for (k, s) in ws.step.chunks_exact(3).enumerate() {
                let j = f + k;
                let d = ws.pen_est[j];
                if d > 0.0 || ws.activated.contains(&j) {
                    continue;
                }
                let nn = ws.contact_normal[j];
                if d + nn.x * s[0] + nn.y * s[1] + nn.z * s[2] > 0.0 {
                    ws.activated.push(j);
                    let pull = nn * (c.stiffness * d);
                    ws.rhs[3 * k] -= pull.x;
                    ws.rhs[3 * k + 1] -= pull.y;
                    ws.rhs[3 * k + 2] -= pull.z;
                    changed = true;
                }
            }
            if !changed {
                break;
            }
        }
        true
    }

    /// The model's predicted energy change for the step α·`ws.step`: gᵀs + ½ sᵀHs plus the
    /// wall terms of the nodes [`Self::newton_step`] put in contact.
    fn predicted_change(&self, ws: &Workspace, alpha: f64, contact: Option<&Contact>) -> f64 {
        let gp: f64 = ws.g.iter().zip(&ws.step).map(|(g, p)| g * p).sum();
        let mut m = alpha * gp + 0.5 * alpha * alpha * ws.h.quad_form(&ws.step);
        if let Some(c) = contact {
            for &j in &ws.activated {
                let o = 3 * (j - self.fixed);
                let s = Vec3::new(ws.step[o], ws.step[o + 1], ws.step[o + 2]);
                // The quadratic piece the step minimises: ½k(d + n·Δx)² − ½k d².
                let ns = alpha * ws.contact_normal[j].dot(&s);
                m += c.stiffness * (ws.pen_est[j] * ns + 0.5 * ns * ns);
            }
        }
        m
    }

    /// Puts the trial positions x + α·step into `ws.trial` (with their wall queries in
    /// `ws.trial_*`) and returns the energy change E(trial) − E(x), summed term by term from
    /// differences that avoid cancellation (e.g. Δ|e| = Δe·(2e + Δe)/(|e| + |e′|), −F·Δx),
    /// so it stays accurate when the change is many orders below the energy itself.
    fn trial_change(
        &self,
        alpha: f64,
        loads: &Loads,
        contact: Option<&Contact>,
        slip_ref: &[Vec3],
        params: &SolverParams,
        ws: &mut Workspace,
    ) -> f64 {
        let n = self.x.len();
        let f = self.fixed;
        let x = &self.x;
        for (k, s) in ws.step.chunks_exact(3).enumerate() {
            ws.dx[f + k] = Vec3::new(s[0], s[1], s[2]) * alpha;
        }
        {
            // Length-preserving update: the linear step changes each edge's length by t·Δe to
            // first order, but rotating an edge by translating its nodes also stretches it by
            // |Δe_⊥|²/(2|e|), which the stiff stretch penalty turns into a large spurious
            // energy. Rescaling each displaced edge to the intended length |e| + t·Δe and
            // chaining the edges from the clamp turns the translation into a rotation; the
            // change is O(|Δx|²), so near the solution this is still Newton's step.
            let mut prev_raw = ws.dx[f.saturating_sub(1)];
            for j in f.saturating_sub(1)..n - 1 {
                let raw = ws.dx[j + 1];
                let de = raw - prev_raw;
                let (e0, l0) = (ws.edge[j], ws.edge_len[j]);
                let e1 = e0 + de;
                let l1 = e1.norm();
                let dl = de.dot(&(e0 * 2.0 + de)) / (l1 + l0); // |e1| − |e0|
                let intended = de.dot(&e0) / l0;
                let s1 = (intended - dl) / l1; // scale − 1
                ws.dx[j + 1] = ws.dx[j] + de + e1 * s1;
                prev_raw = raw;
            }
        }
        for j in f..n {
            ws.trial[j] = x[j] + ws.dx[j];
        }
        let dx = &ws.dx;
        let mut de = 0.0;
        let mut prev = (Vec3::zeros(), 0.0);
        for j in 0..n - 1 {
            let ds = dx[j + 1] - dx[j];
            let (e0, l0) = (ws.edge[j], ws.edge_len[j]);
            let e1 = e0 + ds;
            let l1 = e1.norm();
            let h = self.rest_len[j];
            let dl = ds.dot(&(e0 * 2.0 + ds)) / (l1 + l0);
            de += 0.5 * (params.axial_stiffness / h) * dl * (2.0 * (l0 - h) + dl);
            if j >= 1 {
                let kb1 = kappa_b(&prev.0, &e1, prev.1, l1);
                let kb0 = ws.kappa[j];
                let w = self.bend_stiffness[j] / self.voronoi(j);
                de += 0.5 * w * (kb1 - kb0).dot(&(kb1 + kb0 - self.rest_kappa[j] * 2.0));
            }
            prev = (e1, l1);
        }
        if let Some(c) = contact {
            for j in f..n {
                let t = ws.trial[j];
                if ws.contact_pen[j] + (t - ws.contact_at[j]).norm() > 0.0 {
                    let q = c.lumen.query(&t, self.radius[j]);
                    ws.trial_pen[j] = q.penetration;
                    ws.trial_normal[j] = q.normal;
                    ws.trial_at[j] = t;
                } else {
                    ws.trial_pen[j] = ws.contact_pen[j];
                    ws.trial_normal[j] = ws.contact_normal[j];
                    ws.trial_at[j] = ws.contact_at[j];
                }
                let (p0, p1) = (ws.contact_pen[j].max(0.0), ws.trial_pen[j].max(0.0));
                de += 0.5 * c.stiffness * (p1 - p0) * (p1 + p0);
                let w = ws.friction_w[j];
                if w > 0.0 {
                    let nn = ws.friction_n[j];
                    let s = dx[j];
                    let v = (x[j] - slip_ref[j]) * 2.0 + s;
                    de += 0.5 * w * (s - nn * nn.dot(&s)).dot(&(v - nn * nn.dot(&v)));
                }
            }
        }
        for (i, fo) in &loads.forces {
            de -= fo.dot(&dx[*i]);
        }
        if let Some(m) = &loads.end_moment {
            let r1 = m.axis.cross(&m.reference);
            let e0 = ws.edge[n - 2];
            let e1 = e0 + dx[n - 1] - dx[n - 2];
            let (c0, s0) = (e0.dot(&m.reference), e0.dot(&r1));
            let (c1, s1) = (e1.dot(&m.reference), e1.dot(&r1));
            de -= m.moment * (c0 * s1 - s0 * c1).atan2(c0 * c1 + s0 * s1);
        }
        de
    }

    /// Gradient `ws.g` and Hessian `ws.h` over the free nodes (exact for stretch, bending and
    /// loads; Gauss–Newton for contact; the IRLS weight matrix for friction), and the edge and
    /// curvature caches for [`Self::trial_change`].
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
        ws.g.clear();
        ws.g.resize(3 * nf, 0.0);
        ws.edge.clear();
        ws.edge_len.clear();
        ws.kappa.clear();
        ws.kappa.resize(n, Vec3::zeros());
        let x = &self.x;
        let (h, g) = (&mut ws.h, &mut ws.g);
        let add_g = |g: &mut [f64], j: usize, v: &Vec3| {
            if j >= f {
                let o = 3 * (j - f);
                g[o] += v.x;
                g[o + 1] += v.y;
                g[o + 2] += v.z;
            }
        };
        // Block (i, j) of the Hessian, i ≥ j (the lower part is stored).
        let add_h = |h: &mut BandMatrix, i: usize, j: usize, m: &Mat3| {
            if j >= f {
                h.add_block3(3 * (i - f), 3 * (j - f), m);
            }
        };
        // Stretch: ∇²(½k(|e| − h)²) = k [(h/|e|) t tᵀ + (1 − h/|e|) I].
        for j in 0..n - 1 {
            let e = x[j + 1] - x[j];
            let l = e.norm();
            ws.edge.push(e);
            ws.edge_len.push(l);
            let rest = self.rest_len[j];
            let k = params.axial_stiffness / rest;
            let t = e / l;
            let force = t * (k * (l - rest));
            add_g(g, j + 1, &force);
            add_g(g, j, &-force);
            let kk = t * t.transpose() * (k * rest / l) + Mat3::identity() * (k * (1.0 - rest / l));
            add_h(h, j, j, &kk);
            add_h(h, j + 1, j + 1, &kk);
            add_h(h, j + 1, j, &-kk);
        }
        // Bending, with a = x_j − x_{j−1}, b = x_{j+1} − x_j: node blocks from the edge blocks.
        for j in 1..n - 1 {
            let (a, b) = (ws.edge[j - 1], ws.edge[j]);
            let w = self.bend_stiffness[j] / self.voronoi(j);
            let (kb, ga, gb, haa, hab, hbb) = bending_terms(
                &a,
                &b,
                ws.edge_len[j - 1],
                ws.edge_len[j],
                &self.rest_kappa[j],
                w,
            );
            ws.kappa[j] = kb;
            add_g(g, j - 1, &-ga);
            add_g(g, j, &(ga - gb));
            add_g(g, j + 1, &gb);
            let hba = hab.transpose();
            add_h(h, j - 1, j - 1, &haa);
            add_h(h, j, j - 1, &(hba - haa));
            add_h(h, j + 1, j - 1, &-hba);
            add_h(h, j, j, &(haa - hab - hba + hbb));
            add_h(h, j + 1, j, &(hba - hbb));
            add_h(h, j + 1, j + 1, &hbb);
        }
        // Contact and friction.
        if let Some(c) = contact {
            for j in f..n {
                let (pen, normal) = (ws.contact_pen[j], ws.contact_normal[j]);
                if pen > 0.0 {
                    add_g(g, j, &(normal * (c.stiffness * pen)));
                    add_h(h, j, j, &(normal * normal.transpose() * c.stiffness));
                }
                let w = ws.friction_w[j];
                if w > 0.0 {
                    let nn = ws.friction_n[j];
                    let p = Mat3::identity() - nn * nn.transpose();
                    let u = x[j] - slip_ref[j];
                    add_g(g, j, &(p * u * w));
                    add_h(h, j, j, &(p * w));
                }
            }
        }
        for (i, fo) in &loads.forces {
            add_g(g, *i, &-fo);
        }
        if let Some(m) = &loads.end_moment {
            let (_, grad, hess) = end_angle(&ws.edge[n - 2], m);
            add_g(g, n - 1, &(-grad * m.moment));
            add_g(g, n - 2, &(grad * m.moment));
            let hm = hess * -m.moment;
            add_h(h, n - 1, n - 1, &hm);
            add_h(h, n - 2, n - 2, &hm);
            add_h(h, n - 1, n - 2, &-hm);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A bent, stretched 8-node rod with rest curvature, a point force and an end moment:
    /// every elastic and load term is active and far from its rest state.
    fn test_rod() -> (Rod, Loads, SolverParams) {
        let n = 8;
        let x: Vec<Vec3> = (0..n)
            .map(|i| {
                let t = i as f64;
                Vec3::new(
                    t * 1.05,
                    0.3 * (0.9 * t).sin(),
                    0.2 * t * t * 0.1 + 0.1 * (1.7 * t).cos(),
                )
            })
            .collect();
        let rod = Rod {
            rest_len: vec![1.0; n - 1],
            bend_stiffness: (0..n).map(|i| 1.0 + 0.1 * i as f64).collect(),
            rest_kappa: (0..n)
                .map(|i| Vec3::new(0.05 * i as f64, -0.2, 0.1 * (i as f64).cos()))
                .collect(),
            radius: vec![0.0; n],
            fixed: 2,
            x,
        };
        let loads = Loads {
            forces: vec![
                (n - 1, Vec3::new(0.1, -0.3, 0.2)),
                (4, Vec3::new(0.0, 0.5, 0.0)),
            ],
            end_moment: Some(EndMoment {
                axis: Vec3::y(),
                reference: Vec3::x(),
                moment: 0.7,
            }),
        };
        let params = SolverParams {
            axial_stiffness: 3.0, // soft, so the stretch term does not hide the bending terms
            ..SolverParams::default()
        };
        (rod, loads, params)
    }

    fn prepare(rod: &Rod, ws: &mut Workspace) {
        let n = rod.len();
        ws.friction_w = vec![0.0; n];
        ws.friction_n = vec![Vec3::zeros(); n];
        ws.contact_pen = vec![f64::NEG_INFINITY; n];
        ws.contact_normal = vec![Vec3::zeros(); n];
        ws.contact_at = rod.x.clone();
    }

    /// The assembled gradient matches central differences of the energy, and the assembled
    /// Hessian (exact: geometric stretch stiffness, second-order bending, end moment) matches
    /// central differences of the assembled gradient, to 1e-6 relative to the largest entry
    /// (the differences' truncation and rounding errors are ~1e-9 at δ = 1e-5 mm).
    #[test]
    fn gradient_and_hessian_match_finite_differences() {
        let (rod, loads, params) = test_rod();
        let mut ws = Workspace::default();
        prepare(&rod, &mut ws);
        rod.assemble(&loads, None, &[], &params, &mut ws);
        let dof = ws.g.len();
        let g0 = ws.g.clone();
        let dense: Vec<Vec<f64>> = (0..dof)
            .map(|i| (0..dof).map(|j| ws.h.get(i, j)).collect())
            .collect();
        let delta = 1e-5;
        let hmax = dense.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
        let gmax = g0.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let mut worst_g: f64 = 0.0;
        let mut worst_h: f64 = 0.0;
        for i in 0..dof {
            let mut grads = Vec::new();
            let mut energies = Vec::new();
            for sign in [1.0, -1.0] {
                let mut r = rod.clone();
                r.x[rod.fixed + i / 3][i % 3] += sign * delta;
                energies.push(r.energy(&r.x, &loads, None, &[], &ws, &params));
                let mut w2 = Workspace::default();
                prepare(&r, &mut w2);
                r.assemble(&loads, None, &[], &params, &mut w2);
                grads.push(w2.g);
            }
            let fd_g = (energies[0] - energies[1]) / (2.0 * delta);
            worst_g = worst_g.max((fd_g - g0[i]).abs() / gmax);
            for j in 0..dof {
                let fd_h = (grads[0][j] - grads[1][j]) / (2.0 * delta);
                worst_h = worst_h.max((fd_h - dense[j][i]).abs() / hmax);
            }
        }
        eprintln!("worst g {worst_g:e} h {worst_h:e}");
        assert!(worst_g < 1e-6, "gradient error {worst_g:e} (relative)");
        assert!(worst_h < 1e-6, "Hessian error {worst_h:e} (relative)");
    }

    /// The cancellation-free energy change equals the difference of total energies (to
    /// rounding of the totals, 1e-9 relative) for a large step, and stays exact for a tiny one.
    #[test]
    fn energy_change_matches_energy_difference() {
        let (rod, loads, params) = test_rod();
        let mut ws = Workspace::default();
        prepare(&rod, &mut ws);
        let n = rod.len();
        ws.dx = vec![Vec3::zeros(); n];
        ws.trial = rod.x.clone();
        rod.assemble(&loads, None, &[], &params, &mut ws);
        ws.step = (0..ws.g.len())
            .map(|i| 0.1 * ((i as f64) * 1.3).sin())
            .collect();
        let e0 = rod.energy(&rod.x, &loads, None, &[], &ws, &params);
        for alpha in [1.0, 1e-3] {
            let de = rod.trial_change(alpha, &loads, None, &[], &params, &mut ws);
            let e1 = rod.energy(&ws.trial, &loads, None, &[], &ws, &params);
            assert!(
                (de - (e1 - e0)).abs() < 1e-9 * e0.abs().max(1.0),
                "alpha {alpha}: {de:e} vs {:e}",
                e1 - e0
            );
        }
        // A step of 1e-9: the totals cannot resolve it, the direct change matches gᵀΔx.
        let de = rod.trial_change(1e-8, &loads, None, &[], &params, &mut ws);
        let lin: f64 = ws.g.iter().zip(&ws.step).map(|(g, s)| g * s * 1e-8).sum();
        assert!((de - lin).abs() < 1e-6 * lin.abs(), "{de:e} vs {lin:e}");
    }
}
