//! Torsion of the two devices: the twist of each device's material frame along its length,
//! in quasi-static equilibrium with the proximal rotation, the torsional stiffness GJ, the
//! bend–twist coupling of the shaped tips and Coulomb friction torque from the wall.
//!
//! Model (a reduced form of the discrete elastic rod's twist, Bergou et al. 2008, where the
//! twist is quasi-static and solved for a given centreline):
//! - **State.** Per device i and node j, the material angle φᵢⱼ (rad) of the device's
//!   bending plane about the centreline tangent, measured from the Bishop (parallel-
//!   transported) frame carried from the insertion point. A rigid device has φᵢⱼ = θᵢ, the
//!   proximal rotation, everywhere.
//! - **Proximal end.** φᵢ = θᵢ at the insertion point (node 0): the torque device sits at the
//!   sheath; the short part outside the body is taken as rigid.
//! - **Twist energy** ½ (GJᵢ/h) (φᵢ,ⱼ₊₁ − φᵢⱼ)² per edge where the device is present, GJ =
//!   G·J = E·2I / (2(1 + ν)) = EI/(1 + ν) for a round section (solid or annular; ν the
//!   device's Poisson ratio, [`super::DeviceConfig::torsional_stiffness`]).
//! - **Bend–twist coupling.** The position solve's bending energy ½ (EI/ℓ)|κb − κ̄b(φ)|² at
//!   each node depends on φ through the rest curvature: a shaped tip whose plane differs from
//!   the plane the wall bends it into feels a torque (the J tip turning into a vessel's bend,
//!   "whip" when it releases). κ̄b(φ) = (t × k) g(|k|), k = Σᵢ mᵢ (u cos φᵢ + v sin φᵢ),
//!   mᵢ = κᵢ EIᵢ / EI the stiffness-weighted rest curvature (1/mm), g(q) = 2 tan(ℓq/2)/q.
//! - **Friction torque**, lagged as in the position solve (IPC, Li et al. 2020): at a node
//!   pressed on the wall with normal force F (N), the outer device's surface slips by
//!   r (φ − φ_prev) (mm, r its outer radius, φ_prev the same material's angle at the
//!   previous substep) and the potential μ F f0(|slip|) gives a torque of at most μ F r
//!   (static below the slip ε). Axial and circumferential friction are separate (each
//!   bounded by μF, not their vector sum), and the guidewire inside the catheter turns
//!   without friction against it: both are simplifications.
//!
//! - **Discretisation.** The angle lives on twist nodes: every centreline node of a shaped
//!   tip and its neighbours, both devices' tips, and along the straight bodies one node per
//!   `twist_spacing_mm` (linear between them, which is exact for the twist of a uniform
//!   rod between loads).
//!
//! The twist problem is small (two unknowns per twist node, banded, half-bandwidth 3) and
//! solved by Levenberg–Marquardt with the Gauss–Newton matrix of the bending residual, like
//! [`super::rod`]. The position solve eliminates it: the angles are minimised at every
//! iterate and trial ([`super::rod::RestShape`]).

use crate::anatomy::Vec3;

use super::band::{BandMatrix, dot};
use super::rod::{SoftModes, slip_f0, slip_f1};

/// What the twist solve needs to know about one node of the shared centreline.
#[derive(Debug, Clone, Copy, Default)]
pub struct TwistNode {
    /// Which devices are present at the node (guidewire, catheter).
    pub present: [bool; 2],
    /// Unit tangent and the Bishop frame (u, v = t × u) at the node.
    pub t: Vec3,
    pub u: Vec3,
    pub v: Vec3,
    /// Curvature binormal κb of the current centreline at the node (dimensionless).
    pub kb: Vec3,
    /// Bending weight EI/ℓ (N·mm) and Voronoi length ℓ (mm) of the node.
    pub bend_weight: f64,
    pub voronoi: f64,
    /// Each device's rest curvature times its bending stiffness, κᵢ EIᵢ (N·mm), and the
    /// node's bending stiffness EI = Σ EIᵢ (N·mm²): the rest curvature is their ratio.
    pub kappa_ei: [f64; 2],
    pub stiffness: f64,
}

/// A node of the centreline pressed on the wall, where friction resists the outer device's
/// rotation. Its angle is interpolated between twist nodes `node` and `node + 1`.
#[derive(Debug, Clone, Copy, Default)]
pub struct FrictionContact {
    pub node: usize,
    /// Interpolation weight of `node + 1` (0 = at `node`).
    pub weight: f64,
    /// The outer device at the contact, its outer radius (mm) and the wall normal force (N).
    pub device: usize,
    pub radius: f64,
    pub force: f64,
    /// The outer device's angle here at the previous substep (rad; the friction reference).
    pub previous: f64,
}

/// Rest curvature binormal κ̄b(φ) at a node for material angles `phi` (rad) of the two
/// devices, and its derivatives ∂κ̄b/∂φᵢ.
pub fn rest_binormal(node: &TwistNode, phi: [f64; 2]) -> (Vec3, [Vec3; 2]) {
    let mut k = Vec3::zeros();
    let mut dk = [Vec3::zeros(); 2];
    for i in 0..2 {
        let m = node.kappa_ei[i];
        if node.present[i] && m != 0.0 {
            let (c, s) = (phi[i].cos(), phi[i].sin());
            k += (node.u * c + node.v * s) * m;
            dk[i] = (node.v * c - node.u * s) * m;
        }
    }
    let stiff = node.stiffness.max(1e-12);
    k /= stiff;
    let q = k.norm();
    let l = node.voronoi;
    let angle = l * q;
    if angle.is_nan() || angle <= 0.0 {
        return (Vec3::zeros(), [Vec3::zeros(); 2]);
    }
    let tn = (0.5 * angle).tan();
    let tk = node.t.cross(&k);
    let value = tk.normalize() * (2.0 * tn);
    if q < 1e-12 {
        return (value, [Vec3::zeros(); 2]);
    }
    let g = 2.0 * tn / q;
    // g′(q) = (ℓ q sec²(ℓq/2) − 2 tan(ℓq/2)) / q²
    let dg = (l * q * (1.0 + tn * tn) - 2.0 * tn) / (q * q);
    let d = dk.map(|dki| {
        let dki = dki / stiff;
        node.t.cross(&dki) * g + tk * (dg * k.dot(&dki) / q)
    });
    (value, d)
}

/// The twist problem of one solve. Node 0 is the insertion point (angles prescribed), nodes
/// 1.. lie inside the body in order along the centreline (the angle is linear between
/// them; every node with a rest curvature is a twist node).
#[derive(Debug, Clone, Copy)]
pub struct TwistProblem<'a> {
    pub nodes: &'a [TwistNode],
    /// Length of the edge from node j to node j + 1 (mm).
    pub edge_len: &'a [f64],
    /// Wall contacts along the centreline (friction torque).
    pub contacts: &'a [FrictionContact],
    /// GJ of each device (N·mm²).
    pub torsional_stiffness: [f64; 2],
    /// Proximal rotation θᵢ (rad), the angle at node 0.
    pub proximal: [f64; 2],
    /// Coulomb friction coefficient μ and static slip ε (mm).
    pub friction: f64,
    pub slip_epsilon: f64,
    /// An external torque (N·mm) on each device's distal end (validation; 0 in navigation).
    pub tip_torque: [f64; 2],
}

/// Twist solver settings.
#[derive(Debug, Clone, Copy)]
pub struct TwistParams {
    pub max_iterations: usize,
    /// Converged when no node's net torque exceeds this (N·mm).
    pub torque_tolerance: f64,
}

impl Default for TwistParams {
    fn default() -> Self {
        TwistParams {
            max_iterations: 100,
            torque_tolerance: 1e-8,
        }
    }
}

/// Relative energy decrease below which a twist Newton step is judged by the torque it leaves
/// rather than by the energy: 25–300× the rounding noise of the energy as evaluated (a sum
/// over the nodes of terms of mixed size; changes of 3e-13 to 4e-12 of it measured along the
/// navigation bench).
const ENERGY_TOLERANCE: f64 = 1e-10;

/// The largest net torque of a gradient (N·mm).
fn max_abs(g: &[f64]) -> f64 {
    g.iter().fold(0.0, |m, v| m.max(v.abs()))
}

/// Outcome of a twist solve.
#[derive(Debug, Clone, Copy, Default)]
pub struct TwistReport {
    pub iterations: usize,
    /// Largest net torque on a node at the end (N·mm).
    pub residual_torque: f64,
    pub converged: bool,
}

/// Reused buffers of the twist solve.
#[derive(Debug, Clone)]
pub struct TwistWorkspace {
    h: BandMatrix,
    factor: BandMatrix,
    g: Vec<f64>,
    step: Vec<f64>,
    shift: Vec<f64>,
    trial: Vec<[f64; 2]>,
    /// `factor` holds this solve's last factorisation (of H_φφ + λ diag at an iterate).
    factored: bool,
}

impl Default for TwistWorkspace {
    fn default() -> Self {
        TwistWorkspace {
            h: BandMatrix::new(0, 3),
            factor: BandMatrix::new(0, 3),
            g: Vec::new(),
            step: Vec::new(),
            shift: Vec::new(),
            trial: Vec::new(),
            factored: false,
        }
    }
}

impl TwistProblem<'_> {
    /// Whether device i is present at node j (node 0, the insertion, for every device).
    fn has(&self, j: usize, i: usize) -> bool {
        j == 0 || self.nodes[j].present[i]
    }

    /// Index of device i's distal node (the last node where it is present), if any beyond 0.
    fn distal(&self, i: usize) -> Option<usize> {
        (1..self.nodes.len())
            .rev()
            .find(|&j| self.nodes[j].present[i])
    }

    /// Total energy (N·mm) at angles `phi`: [`Self::twist_energy`] plus the bending energy
    /// of the nodes at the current centreline curvature.
    fn energy(&self, phi: &[[f64; 2]]) -> f64 {
        let mut e = self.twist_energy(phi);
        for (j, node) in self.nodes.iter().enumerate().skip(1) {
            let (kbar, _) = rest_binormal(node, phi[j]);
            e += 0.5 * node.bend_weight * (node.kb - kbar).norm_squared();
        }
        e
    }

    /// The energy (N·mm) the position solve does not hold: twist, friction torque potential
    /// and the external tip torques' work.
    #[allow(clippy::needless_range_loop)] // device i indexes the stiffness and every node's angle
    pub fn twist_energy(&self, phi: &[[f64; 2]]) -> f64 {
        let mut e = 0.0;
        for i in 0..2 {
            let gj = self.torsional_stiffness[i];
            for j in 0..self.nodes.len() - 1 {
                if self.has(j, i) && self.has(j + 1, i) {
                    let d = phi[j + 1][i] - phi[j][i];
                    e += 0.5 * gj / self.edge_len[j] * d * d;
                }
            }
            if let Some(j) = self.distal(i) {
                e -= self.tip_torque[i] * phi[j][i];
            }
        }
        if self.friction > 0.0 {
            for c in self.contacts {
                let slip = c.radius * (self.contact_angle(phi, c) - c.previous);
                e += self.friction * c.force * slip_f0(slip.abs(), self.slip_epsilon);
            }
        }
        e
    }

    /// The outer device's angle at a contact (rad), interpolated between its twist nodes.
    fn contact_angle(&self, phi: &[[f64; 2]], c: &FrictionContact) -> f64 {
        let a = phi[c.node][c.device];
        if c.weight > 0.0 {
            a + c.weight * (phi[c.node + 1][c.device] - a)
        } else {
            a
        }
    }

    /// Gradient (N·mm per rad) and Gauss–Newton matrix over the unknowns: 2(j − 1) + i for
    /// device i at node j ≥ 1; an absent device's unknown has the identity row and no force.
    /// Returns the energy at `phi` (as [`Self::energy`]).
    #[allow(clippy::needless_range_loop)] // device i indexes the stiffness and every node's angle
    fn assemble(&self, phi: &[[f64; 2]], ws: &mut TwistWorkspace) -> f64 {
        let mut e = self.twist_energy(phi);
        let n = self.nodes.len();
        let dof = 2 * (n - 1);
        ws.h.reset(dof);
        ws.g.clear();
        ws.g.resize(dof, 0.0);
        let idx = |j: usize, i: usize| (j >= 1).then(|| 2 * (j - 1) + i);
        for i in 0..2 {
            let gj = self.torsional_stiffness[i];
            for j in 0..n - 1 {
                if !(self.has(j, i) && self.has(j + 1, i)) {
                    continue;
                }
                let k = gj / self.edge_len[j];
                let torque = k * (phi[j + 1][i] - phi[j][i]);
                let (a, b) = (idx(j, i), idx(j + 1, i));
                if let Some(b) = b {
                    ws.g[b] += torque;
                    ws.h.add(b, b, k);
                }
                if let Some(a) = a {
                    ws.g[a] -= torque;
                    ws.h.add(a, a, k);
                    if let Some(b) = b {
                        ws.h.add(b, a, -k);
                    }
                }
            }
            if let Some(j) = self.distal(i) {
                ws.g[2 * (j - 1) + i] -= self.tip_torque[i];
            }
        }
        for (j, node) in self.nodes.iter().enumerate().skip(1) {
            let o = 2 * (j - 1);
            for i in 0..2 {
                if !node.present[i] {
                    ws.h.add(o + i, o + i, 1.0);
                }
            }
            let (kbar, d) = rest_binormal(node, phi[j]);
            let r = node.kb - kbar;
            let w = node.bend_weight;
            e += 0.5 * w * r.norm_squared();
            for a in 0..2 {
                ws.g[o + a] -= w * r.dot(&d[a]);
                for b in 0..=a {
                    ws.h.add(o + a, o + b, w * d[a].dot(&d[b]));
                }
            }
        }
        if self.friction > 0.0 {
            for c in self.contacts {
                let rad = c.radius;
                let slip = rad * (self.contact_angle(phi, c) - c.previous);
                let (f1_over_y, df1) = slip_f1(slip.abs(), self.slip_epsilon);
                let wf = self.friction * c.force;
                let (g, k) = (wf * f1_over_y * slip * rad, wf * rad * rad * df1.max(0.0));
                let ends = [(c.node, 1.0 - c.weight), (c.node + 1, c.weight)];
                for (p, &(jp, wp)) in ends.iter().enumerate() {
                    let Some(ip) = idx(jp, c.device).filter(|_| wp > 0.0) else {
                        continue;
                    };
                    ws.g[ip] += wp * g;
                    for &(jq, wq) in &ends[..=p] {
                        if let Some(iq) = idx(jq, c.device).filter(|_| wq > 0.0) {
                            ws.h.add(ip, iq, wp * wq * k);
                        }
                    }
                }
            }
        }
        e
    }

    /// Solves for the angles in equilibrium, starting from `phi` (one entry per node; entry 0
    /// is set to the proximal rotation).
    pub fn solve(
        &self,
        phi: &mut [[f64; 2]],
        params: &TwistParams,
        ws: &mut TwistWorkspace,
    ) -> TwistReport {
        let n = self.nodes.len();
        assert_eq!(phi.len(), n, "one angle pair per node");
        ws.factored = false;
        if n == 0 {
            return TwistReport {
                converged: true,
                ..TwistReport::default()
            };
        }
        phi[0] = self.proximal;
        if n < 2 {
            return TwistReport {
                converged: true,
                ..TwistReport::default()
            };
        }
        let mut lambda = 1e-6;
        let mut residual = f64::INFINITY;
        // The assembly at `phi` when the last accepted step made it (judged by the torque).
        let mut assembled: Option<f64> = None;
        for it in 0..params.max_iterations {
            let e0 = match assembled.take() {
                Some(e) => e,
                None => self.assemble(phi, ws),
            };
            residual = max_abs(&ws.g);
            if !residual.is_finite() {
                break;
            }
            if residual < params.torque_tolerance {
                return TwistReport {
                    iterations: it,
                    residual_torque: residual,
                    converged: true,
                };
            }
            let mut accepted = false;
            for _ in 0..12 {
                ws.shift.clear();
                let h = &ws.h;
                ws.shift
                    .extend((0..h.size()).map(|k| lambda * h.diagonal(k).max(1e-12) + 1e-15));
                if !ws.factor.cholesky_shifted_from(&ws.h, &ws.shift) {
                    ws.factored = false;
                    lambda *= 10.0;
                    continue;
                }
                ws.factored = true;
                ws.step.clear();
                ws.step.extend(ws.g.iter().map(|v| -v));
                ws.factor.solve_in_place(&mut ws.step);
                // At most a quarter turn per iteration (the coupling is periodic in φ).
                let biggest = ws.step.iter().fold(0.0, |m: f64, v| m.max(v.abs()));
                let scale = if biggest > 0.5 { 0.5 / biggest } else { 1.0 };
                ws.trial.clear();
                ws.trial.extend_from_slice(phi);
                for (j, t) in ws.trial.iter_mut().enumerate().skip(1) {
                    for (i, ti) in t.iter_mut().enumerate() {
                        *ti += scale * ws.step[2 * (j - 1) + i];
                    }
                }
                // Where the (nearly undamped) Newton step predicts a decrease below
                // ENERGY_TOLERANCE of the energy, the energy cannot tell a better iterate from
                // a worse one (measured: the iterates then wandered at 1e-8–1e-7 N·mm for the
                // rest of the 100 iterations, on the very soft twist of the long wire inside
                // the catheter): the step is judged by the torque it leaves instead.
                let decrease = -scale * dot(&ws.g, &ws.step);
                if lambda < 1e-2 && decrease <= ENERGY_TOLERANCE * e0.abs() {
                    let trial = std::mem::take(&mut ws.trial);
                    let e1 = self.assemble(&trial, ws);
                    let r1 = max_abs(&ws.g);
                    if e1.is_finite() && r1 < residual {
                        phi.copy_from_slice(&trial);
                        ws.trial = trial;
                        assembled = Some(e1);
                        accepted = true;
                        break;
                    }
                    // No better by either measure: the numerical equilibrium (the factor
                    // `soft_modes` reuses is still the one at `phi`).
                    ws.trial = trial;
                    return TwistReport {
                        iterations: it,
                        residual_torque: residual,
                        converged: residual < params.torque_tolerance,
                    };
                }
                let e1 = self.energy(&ws.trial);
                if e1.is_finite() && e1 <= e0 + 1e-13 * e0.abs() {
                    phi.copy_from_slice(&ws.trial);
                    lambda = (lambda / 3.0).max(1e-12);
                    accepted = true;
                    break;
                }
                lambda *= 10.0;
            }
            if !accepted {
                return TwistReport {
                    iterations: it,
                    residual_torque: residual,
                    converged: residual < params.torque_tolerance,
                };
            }
        }
        TwistReport {
            iterations: params.max_iterations,
            residual_torque: residual,
            converged: false,
        }
    }
}

impl TwistProblem<'_> {
    /// The soft modes of [`SoftModes`] at angles `phi` (after [`Self::solve`]): for each
    /// device with a shaped tip, v = H_φφ⁻¹ c (c = 1 on its curved nodes: the twist's
    /// response to a unit torque on the tip), S = Vᵀ H_φφ V = cᵀ v and, per node of the
    /// simulator (the insertion is node 1), y = w D v. No modes if H_φφ is not positive
    /// definite.
    #[allow(clippy::needless_range_loop)] // mode m indexes its column, activity and stiffness
    pub fn soft_modes(&self, phi: &[[f64; 2]], ws: &mut TwistWorkspace, out: &mut SoftModes) {
        let n = self.nodes.len();
        out.active = [false; 2];
        out.y.clear();
        out.y.resize(n + 1, [Vec3::zeros(); 2]);
        if n < 2 {
            return;
        }
        let dof = 2 * (n - 1);
        // The solve's last factorisation (at the previous iterate, λ small) is close enough
        // for a Newton matrix; else factor afresh.
        if !(ws.factored && ws.factor.size() == dof) {
            self.assemble(phi, ws);
            ws.shift.clear();
            ws.shift.resize(dof, 0.0);
            if !ws.factor.cholesky_shifted_from(&ws.h, &ws.shift) {
                return;
            }
        }
        let curved =
            |j: usize, m: usize| self.nodes[j].present[m] && self.nodes[j].kappa_ei[m] != 0.0;
        let mut v = [vec![0.0; dof], vec![0.0; dof]];
        for m in 0..2 {
            for j in 1..n {
                if curved(j, m) {
                    v[m][2 * (j - 1) + m] = 1.0;
                    out.active[m] = true;
                }
            }
            if out.active[m] {
                ws.factor.solve_in_place(&mut v[m]);
            }
        }
        for a in 0..2 {
            for b in 0..2 {
                out.stiffness[a][b] = (1..n)
                    .filter(|&j| curved(j, a))
                    .map(|j| v[b][2 * (j - 1) + a])
                    .sum();
            }
        }
        for m in 0..2 {
            let s = out.stiffness[m][m];
            if !out.active[m] || s.is_nan() || s <= 0.0 {
                out.active[m] = false;
                continue;
            }
            for j in 1..n {
                let node = &self.nodes[j];
                if node.bend_weight == 0.0 {
                    continue;
                }
                let (_, d) = rest_binormal(node, phi[j]);
                let dv = d[0] * v[m][2 * (j - 1)] + d[1] * v[m][2 * (j - 1) + 1];
                out.y[j + 1][m] = dv * node.bend_weight;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn node(kappa: f64, phi_frame: f64) -> TwistNode {
        let t = Vec3::z();
        let u = Vec3::x();
        let v = t.cross(&u);
        // A current curvature in the plane at `phi_frame`.
        let dir = u * phi_frame.cos() + v * phi_frame.sin();
        TwistNode {
            present: [true, true],
            t,
            u,
            v,
            kb: t.cross(&dir) * (2.0 * (0.5 * kappa).tan()),
            bend_weight: 1.3,
            voronoi: 1.0,
            kappa_ei: [kappa * 0.3, kappa * 0.7],
            stiffness: 1.0,
        }
    }

    /// The analytic derivative of the rest binormal matches central differences, also with
    /// both devices curved at the node (|k| then depends on the angle between them).
    #[test]
    fn rest_binormal_derivative() {
        let nd = node(0.08, 0.4);
        let phi = [0.3, 1.1];
        let (_, d) = rest_binormal(&nd, phi);
        let h = 1e-6;
        for i in 0..2 {
            let (mut p, mut m) = (phi, phi);
            p[i] += h;
            m[i] -= h;
            let fd = (rest_binormal(&nd, p).0 - rest_binormal(&nd, m).0) / (2.0 * h);
            assert!(
                (fd - d[i]).norm() < 1e-8,
                "device {i}: {fd:?} vs {:?}",
                d[i]
            );
        }
    }

    /// A node whose wall-bent curvature lies in a plane turned from its rest plane: the
    /// solved angle turns the rest plane into the bent one when the twist spring is soft, and
    /// stays near the proximal angle when it is stiff.
    #[test]
    fn coupling_turns_a_soft_tip_into_the_bend() {
        let kappa = 0.08;
        let mut nodes = vec![TwistNode::default(), node(kappa, 1.0)];
        nodes[1].present = [true, false];
        nodes[1].kappa_ei = [kappa, 0.0];
        for (gj, near) in [(1e-6, 1.0), (1e3, 0.0)] {
            let p = TwistProblem {
                nodes: &nodes,
                edge_len: &[1.0],
                torsional_stiffness: [gj, gj],
                contacts: &[],
                proximal: [0.0; 2],
                friction: 0.0,
                slip_epsilon: 0.01,
                tip_torque: [0.0; 2],
            };
            let mut phi = vec![[0.0; 2]; 2];
            let r = p.solve(
                &mut phi,
                &TwistParams::default(),
                &mut TwistWorkspace::default(),
            );
            assert!(r.converged, "{r:?}");
            assert!((phi[1][0] - near).abs() < 0.01, "GJ {gj}: {}", phi[1][0]);
        }
    }
}
