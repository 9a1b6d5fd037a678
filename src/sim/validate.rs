//! Validation scenarios against beam theory, shared by the tests and `mtnav sim validate`.
//!
//! Every case builds a rod with [`straight_cantilever`] (or [`j_tip_rod`]), solves it with the
//! production solver [`Rod::solve`] and compares one scalar with a closed-form reference.
//! The `*_with` variants take a deliberately wrong setup (stiffness or rest-curvature factor)
//! so the tests can show that a case fails when the physics is wrong.

use std::f64::consts::PI;

use crate::anatomy::Vec3;

use super::rod::{EndMoment, Loads, Rod, SolverParams, Workspace};

/// One validation case: what was simulated, the theory's value and ours.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Case {
    pub name: String,
    /// Inputs in words (L, EI, load).
    pub inputs: String,
    pub reference: f64,
    pub simulated: f64,
    /// Allowed relative error (%), as the tests assert.
    pub tolerance_pct: f64,
}

impl Case {
    pub fn error_pct(&self) -> f64 {
        100.0 * (self.simulated - self.reference).abs() / self.reference.abs()
    }
    pub fn passed(&self) -> bool {
        self.error_pct() <= self.tolerance_pct
    }
}

/// Rod length (mm) and bending stiffness (N·mm²) of the beam cases.
const L: f64 = 100.0;
const EI: f64 = 1.32;
const SEGMENTS: usize = 100;

/// A straight rod along +x: a clamped ghost edge before the base (nodes 0, 1 fixed; the
/// clamp is node 1 at the origin) and `segments` free edges of `length / segments` mm.
pub fn straight_cantilever(length: f64, segments: usize, ei: f64) -> Rod {
    let h = length / segments as f64;
    let n = segments + 2;
    Rod {
        x: (0..n)
            .map(|i| Vec3::new((i as f64 - 1.0) * h, 0.0, 0.0))
            .collect(),
        rest_len: vec![h; n - 1],
        bend_stiffness: vec![ei; n],
        rest_kappa: vec![Vec3::zeros(); n],
        radius: vec![0.0; n],
        fixed: 2,
    }
}

/// Solver settings for the validation: many iterations (Gauss–Newton without geometric
/// stiffness converges linearly at large deflection, a few hundred iterations per increment)
/// and a force tolerance just above the round-off floor of the stretch penalty
/// (≈ EA/h · ε_mach · |x| ≈ 2e-10 N here; below it the solve can never report convergence).
fn tight() -> SolverParams {
    SolverParams {
        max_iterations: 5000,
        force_tolerance: 5e-10,
        max_step: 5.0,
        ..SolverParams::default()
    }
}

/// Solves to equilibrium; false if the solve failed or did not converge (the case then
/// reports NaN, which fails).
fn solve_ok(rod: &mut Rod, loads: &Loads, params: &SolverParams, ws: &mut Workspace) -> bool {
    matches!(rod.solve(loads, None, &[], params, ws), Ok(r) if r.converged)
}

/// Tip displacement (mm) of a cantilever under a dead transverse tip force F (N) along −z,
/// loaded in 10 equal steps (continuation, as an experiment would); NaN if a solve fails.
pub fn cantilever_tip(length: f64, ei: f64, force: f64, segments: usize) -> Vec3 {
    cantilever_tip_with(length, ei, force, segments, &tight())
        .map_or(Vec3::repeat(f64::NAN), |(tip, _)| tip)
}

/// [`cantilever_tip`] with these solver settings: the tip and the iterations of all 10
/// increments, None if a solve fails or does not converge.
pub fn cantilever_tip_with(
    length: f64,
    ei: f64,
    force: f64,
    segments: usize,
    params: &SolverParams,
) -> Option<(Vec3, usize)> {
    let mut rod = straight_cantilever(length, segments, ei);
    let mut ws = Workspace::default();
    let tip = rod.len() - 1;
    let increments = 10;
    let mut iterations = 0;
    for k in 1..=increments {
        let loads = Loads {
            forces: vec![(
                tip,
                Vec3::new(0.0, 0.0, -force * k as f64 / increments as f64),
            )],
            end_moment: None,
        };
        match rod.solve(&loads, None, &[], params, &mut ws) {
            Ok(r) if r.converged => iterations += r.iterations,
            _ => return None,
        }
    }
    Some((rod.x[tip], iterations))
}

/// All beam-theory cases (cantilever small and large deflection, end moment, J-tip recovery,
/// Euler buckling).
pub fn beam_cases() -> Vec<Case> {
    let mut cases = vec![cantilever_small_case()];
    cases.extend(cantilever_large_cases());
    cases.push(end_moment_case());
    cases.extend(j_tip_cases());
    cases.push(buckling_case());
    cases
}

/// Small load: δ = F L³ / (3 EI), at α = F L²/EI = 0.01 (the elastica's correction is
/// O(α²) ≈ 1e-5 relative).
///
/// The load must be well above the solver's absolute force tolerance: at α = 1e-4
/// (F ≈ 1e-8 N, ~20 × the tolerance) a solve can report convergence after a heavily
/// Marquardt-damped first step that covered only ~0.1 % of the soft bending mode, and the
/// deflection then depends on how many increments happened to run.
pub fn cantilever_small_case() -> Case {
    cantilever_small_case_with(1.0)
}

/// [`cantilever_small_case`] with the simulated EI multiplied by `ei_factor` (the reference
/// keeps the nominal EI): a factor of 2 must miss by ~50 %.
pub fn cantilever_small_case_with(ei_factor: f64) -> Case {
    let f = 1e-2 * EI / (L * L);
    let d = -cantilever_tip(L, EI * ei_factor, f, SEGMENTS).z;
    Case {
        name: "cantilever, small load".into(),
        inputs: format!("L={L} mm, EI={EI} N·mm², F={f:.3e} N"),
        reference: f * L.powi(3) / (3.0 * EI),
        simulated: d,
        tolerance_pct: 2.0,
    }
}

/// Large deflection: vertical tip deflection / L for α = F L² / EI (elastica; Bisshopp &
/// Drucker 1945).
pub fn cantilever_large_cases() -> Vec<Case> {
    [(1.0, 0.3017), (2.0, 0.4935), (5.0, 0.7138), (10.0, 0.8106)]
        .into_iter()
        .map(|(alpha, reference)| {
            let f = alpha * EI / (L * L);
            let d = -cantilever_tip(L, EI, f, SEGMENTS).z / L;
            Case {
                name: format!("cantilever, large deflection α={alpha}"),
                inputs: format!("L={L} mm, EI={EI} N·mm², F={f:.3e} N"),
                reference,
                simulated: d,
                tolerance_pct: 3.0,
            }
        })
        .collect()
}

/// Pure end moment M: the rod bends into an arc of radius EI/M.
pub fn end_moment_case() -> Case {
    let radius = 2.0 * L / PI; // a quarter circle
    let m = EI / radius;
    let mut rod = straight_cantilever(L, SEGMENTS, EI);
    let mut ws = Workspace::default();
    for k in 1..=10 {
        let loads = Loads {
            forces: vec![],
            end_moment: Some(EndMoment {
                axis: Vec3::y(),
                reference: Vec3::x(),
                moment: -m * k as f64 / 10.0,
            }),
        };
        if !solve_ok(&mut rod, &loads, &tight(), &mut ws) {
            rod.x.iter_mut().for_each(|x| *x = Vec3::repeat(f64::NAN));
            break;
        }
    }
    // Fit: the circle through the clamp tangent to +x has its centre at (0, 0, ±R); the radius
    // from the tip is (x² + z²) / (2|z|).
    let tip = rod.x[rod.len() - 1];
    let fitted = (tip.x * tip.x + tip.z * tip.z) / (2.0 * tip.z.abs());
    Case {
        name: "pure end moment: arc radius".into(),
        inputs: format!("L={L} mm, EI={EI} N·mm², M={m:.4} N·mm"),
        reference: radius,
        simulated: fitted,
        tolerance_pct: 1.0,
    }
}

// ---------------------------------------------------------------------------------------------
// J tip

/// stEVE's guidewire J tip: radius (mm) and angle (rad) of the distal arc.
pub const J_TIP_RADIUS: f64 = 12.1;
pub const J_TIP_ANGLE: f64 = 0.4 * PI;

/// Rest curvature binormals κ̄b for a rod whose last `arc_length` mm are a circular arc of
/// radius `radius` bending about the unit axis `binormal` (b̂, the bending plane's normal;
/// bending from +x towards +z is b̂ = −y, since κb ∝ e₀ × e₁).
///
/// `rest_len` are the edge lengths from the base (edge j joins nodes j and j+1). The rest
/// curvature binormal at interior node j is κ̄b_j = 2·tan(φ_j/2)·b̂, φ_j being the discrete
/// turning angle between edges j−1 and j, which must be the curvature 1/R integrated over the
/// node's Voronoi region [s_j − h_{j−1}/2, s_j + h_j/2]:
///
/// φ_j = |Voronoi(j) ∩ arc| / R,
///
/// i.e. φ = h/R at every node inside the arc (uniform edges h), φ = h/(2R) at the node where
/// the straight shaft meets the arc (half its Voronoi region is straight), 0 on the shaft. The
/// factor 2·tan(φ/2) (not φ) is what the discrete curvature binormal κb = 2 e₀×e₁/(|e₀||e₁| +
/// e₀·e₁) evaluates to for two edges turning by φ, so the rest shape has zero bending energy.
/// With this convention the last edge points along the arc's tangent at that edge's midpoint,
/// i.e. at angle (arc_length − h/2)/R; the tip tangent itself is recovered by adding half of the
/// last node's turning angle (see [`j_tip_cases`]).
pub fn arc_rest_kappa(rest_len: &[f64], arc_length: f64, radius: f64, binormal: Vec3) -> Vec<Vec3> {
    let n = rest_len.len() + 1;
    let total: f64 = rest_len.iter().sum();
    let arc_start = total - arc_length;
    let mut s = 0.0; // arc length of node j from the base node
    let mut kappa = vec![Vec3::zeros(); n];
    for j in 0..n {
        if j > 0 {
            s += rest_len[j - 1];
        }
        if j == 0 || j == n - 1 {
            continue; // end nodes carry no curvature
        }
        let lo = s - 0.5 * rest_len[j - 1];
        let hi = s + 0.5 * rest_len[j];
        let inside = (hi - lo.max(arc_start)).clamp(0.0, hi - lo);
        let phi = inside / radius;
        kappa[j] = binormal * (2.0 * (0.5 * phi).tan());
    }
    kappa
}

/// A straight rod of about `length` mm (edges of about `edge` mm, adjusted so the J-tip arc
/// spans a whole number of edges) whose distal `radius·angle` mm have a J-tip rest curvature
/// bending towards +z, scaled by `kappa_scale` (1 = correct; anything else is a wrong setup).
/// Nodes 0, 1 are clamped as in [`straight_cantilever`].
pub fn j_tip_rod(
    length: f64,
    edge: f64,
    radius: f64,
    angle: f64,
    ei: f64,
    kappa_scale: f64,
) -> (Rod, usize) {
    let arc = radius * angle;
    let arc_edges = (arc / edge).round().max(1.0) as usize;
    let h = arc / arc_edges as f64;
    let segments = ((length / h).round() as usize).max(arc_edges + 1);
    let mut rod = straight_cantilever(segments as f64 * h, segments, ei);
    let kappa = arc_rest_kappa(&rod.rest_len, arc, radius, -Vec3::y());
    rod.rest_kappa = kappa.into_iter().map(|k| k * kappa_scale).collect();
    (rod, arc_edges)
}

/// J tip recovers its rest shape when unloaded: a 60 mm rod with 0.5 mm edges, started
/// straight, solved without loads. Reports the tip's final tangent angle (reference 0.4π =
/// 72°) and the radius of the circle through the arc's first, middle and last nodes
/// (reference 12.1 mm).
///
/// What it catches: a wrong κ̄b magnitude (a 3 % error fails, `tests/sim_validation.rs`), a
/// flipped b̂, a wrong φ convention at the arc ends (φ instead of φ/2 at the junction moves the
/// tip angle by φ/2 ≈ 1.7 %), or a solver that stops short. What it cannot see: 2·tan(φ/2)
/// versus φ, which differ by φ²/12 ≈ 0.015 % at h/R = 0.042.
pub fn j_tip_cases() -> Vec<Case> {
    j_tip_cases_with(1.0)
}

/// [`j_tip_cases`] with the rest curvature's magnitude multiplied by `kappa_scale`.
pub fn j_tip_cases_with(kappa_scale: f64) -> Vec<Case> {
    let (length, edge) = (60.0, 0.5);
    let (mut rod, arc_edges) = j_tip_rod(length, edge, J_TIP_RADIUS, J_TIP_ANGLE, EI, kappa_scale);
    let mut ws = Workspace::default();
    if !solve_ok(&mut rod, &Loads::default(), &tight(), &mut ws) {
        rod.x.iter_mut().for_each(|x| *x = Vec3::repeat(f64::NAN));
    }
    let n = rod.len();
    let h = rod.rest_len[n - 2];
    // Tip tangent: the last edge's direction (the tangent at its midpoint) plus half the
    // turning angle at the last interior node, both as simulated.
    let angle_of = |e: Vec3| e.z.atan2(e.x);
    let last = angle_of(rod.x[n - 1] - rod.x[n - 2]);
    let before = angle_of(rod.x[n - 2] - rod.x[n - 3]);
    let tip_angle = last + 0.5 * (last - before);
    // Circumradius of the arc's first (shaft/arc junction), middle and last nodes.
    let (a, b, c) = (
        rod.x[n - 1 - arc_edges],
        rod.x[n - 1 - arc_edges / 2],
        rod.x[n - 1],
    );
    let area2 = (b - a).cross(&(c - a)).norm();
    let fitted = (b - a).norm() * (c - b).norm() * (c - a).norm() / (2.0 * area2);
    let inputs = format!(
        "L={:.1} mm, h={h:.3} mm, R={J_TIP_RADIUS} mm, 0.4π",
        h * (n - 2) as f64
    );
    vec![
        Case {
            name: "J tip unloaded: tip angle (deg)".into(),
            inputs: inputs.clone(),
            reference: J_TIP_ANGLE.to_degrees(),
            simulated: tip_angle.to_degrees(),
            tolerance_pct: 1.0,
        },
        Case {
            name: "J tip unloaded: fitted radius".into(),
            inputs,
            reference: J_TIP_RADIUS,
            simulated: fitted,
            tolerance_pct: 1.0,
        },
    ]
}

// ---------------------------------------------------------------------------------------------
// Euler buckling

/// Relative lateral perturbation ε: the tip load is P·(−1, 0, −ε).
pub const BUCKLING_PERTURBATION: f64 = 1e-4;
/// Buckled when the lateral tip deflection exceeds this fraction of L.
pub const BUCKLING_CRITERION: f64 = 0.05;

/// Lateral tip deflection / L of a clamped–free column under the axial dead tip load P (N)
/// with lateral component εP, solved from `rod`'s current (lower-load) state in `steps` load
/// increments from `from` to `p`.
fn column_deflection(rod: &mut Rod, ws: &mut Workspace, from: f64, p: f64, steps: usize) -> f64 {
    let params = SolverParams {
        max_iterations: 20_000,
        force_tolerance: 1e-9,
        max_step: 2.0,
        ..SolverParams::default()
    };
    let tip = rod.len() - 1;
    let length: f64 = rod.rest_len[1..].iter().sum();
    for k in 1..=steps {
        let load = from + (p - from) * k as f64 / steps as f64;
        let loads = Loads {
            forces: vec![(tip, Vec3::new(-load, 0.0, -BUCKLING_PERTURBATION * load))],
            end_moment: None,
        };
        if !solve_ok(rod, &loads, &params, ws) {
            return f64::NAN;
        }
    }
    rod.x[tip].z.abs() / length
}

/// Euler buckling of a clamped–free column: P_cr = π² EI / (4 L²).
pub fn buckling_case() -> Case {
    buckling_case_with(1.0)
}

/// [`buckling_case`] with the simulated EI multiplied by `ei_factor`.
///
/// Gauss–Newton drops the geometric stiffness, so P_cr is found from the nonlinear solution,
/// not from the Hessian: a dead tip load P (−x) with a lateral part εP (−z), ε = 1e-4, is
/// applied by continuation, and P_cr is the load at which the lateral tip deflection first
/// exceeds 0.05 L, bisected between 0.5 and 2 × theory (each trial continues from the last
/// load known to be below). Near the bifurcation, with a = δ/L and p = P/P_cr, the imperfect
/// elastica follows a(1 − p) + (π²/32) a³ ≈ (8/π²) ε (the cubic term from post-buckling,
/// a ≈ (4√2/π)√(p − 1); the right side from the linear amplification, a ≈ 8ε/(π²(1 − p))).
/// At a = 0.05 this gives 1 − p ≈ 0.0016 − 0.0008: the estimate sits ≈ 0.1 % below the ideal
/// column's bifurcation. Checked by changing ε: 1e-3 gives −1.53 % (predicted −1.5 %), 1e-5
/// gives +0.04 % (predicted +0.06 %), 1e-4 gives −0.10 % (predicted −0.09 %; the rest is the
/// 50-edge discretisation). Each trial near P_cr takes 1 000–2 000 iterations, since without
/// geometric stiffness Gauss–Newton contracts the buckling mode only by ≈ P/P_cr per step.
pub fn buckling_case_with(ei_factor: f64) -> Case {
    let segments = 50;
    let theory = PI * PI * EI / (4.0 * L * L);
    let mut lo_rod = straight_cantilever(L, segments, EI * ei_factor);
    let mut ws = Workspace::default();
    let (mut lo, mut hi) = (0.5 * theory, 2.0 * theory);
    // NaN (a failed solve) compares false both ways and ends the search with NaN.
    let buckled = |a: f64| (a.is_finite()).then_some(a > BUCKLING_CRITERION);
    let mut estimate = f64::NAN;
    let below = buckled(column_deflection(&mut lo_rod, &mut ws, 0.0, lo, 5));
    let mut top = lo_rod.clone();
    let above = buckled(column_deflection(&mut top, &mut ws, lo, hi, 10));
    if below == Some(false) && above == Some(true) {
        estimate = 'bisect: {
            for _ in 0..12 {
                let mid = 0.5 * (lo + hi);
                let mut trial = lo_rod.clone();
                match buckled(column_deflection(&mut trial, &mut ws, lo, mid, 2)) {
                    Some(true) => hi = mid,
                    Some(false) => {
                        lo = mid;
                        lo_rod = trial;
                    }
                    None => break 'bisect f64::NAN,
                }
            }
            0.5 * (lo + hi)
        };
    }
    Case {
        name: "Euler buckling, clamped–free: P_cr (N)".into(),
        inputs: format!("L={L} mm, EI={EI} N·mm², ε={BUCKLING_PERTURBATION:.0e}, δ>0.05L"),
        reference: theory,
        simulated: estimate,
        tolerance_pct: 5.0,
    }
}

// ---- the coaxial simulator in a straight tube (μ = 0, converged solves) ----

/// A straight tube along +z from the origin, `radius` mm, 300 mm long, inserted along +z.
pub fn straight_tube_anatomy(radius: f64) -> crate::anatomy::Anatomy {
    tube_anatomy(300, radius)
}

/// A straight tube along +z from the origin, `length_mm` long (closed at its far end, as every
/// vessel end is), `radius` mm, inserted along +z.
pub fn tube_anatomy(length_mm: usize, radius: f64) -> crate::anatomy::Anatomy {
    use crate::anatomy::{Anatomy, AnatomyConfig, Branch};
    let toml = "id = \"tube\"\ncenterlines = \".\"\n[frame]\nremap = [[1.0,0.0,0.0],[0.0,1.0,0.0],[0.0,0.0,1.0]]\n\
                [insertion]\npoint_mm = [0.0, 0.0, 0.0]\ndirection = [0.0, 0.0, 1.0]\n[fluoroscopy]\nrot_z_deg = 0.0\nrot_x_deg = 0.0\n";
    let path = std::path::Path::new("tube.toml");
    let cfg = AnatomyConfig::parse(path, toml).expect("built-in tube config parses");
    let pts: Vec<Vec3> = (0..=length_mm)
        .map(|k| Vec3::new(0.0, 0.0, k as f64))
        .collect();
    let b = Branch::new("tube".into(), pts.clone(), vec![radius; pts.len()]);
    Anatomy::from_branches(path, cfg, vec![b]).expect("built-in tube is a valid anatomy")
}

/// Simulator settings for validation: μ = 0 and solves run to convergence.
pub fn frictionless_converged() -> super::SimConfig {
    super::SimConfig {
        friction: 0.0,
        substeps: 5,
        iterations_per_substep: 60,
        ..super::SimConfig::default()
    }
}

fn tube_sim(radius: f64, gw: &super::DeviceConfig, cath: &super::DeviceConfig) -> super::Simulator {
    sim_in(
        &straight_tube_anatomy(radius),
        gw,
        cath,
        frictionless_converged(),
    )
}

fn sim_in(
    a: &crate::anatomy::Anatomy,
    gw: &super::DeviceConfig,
    cath: &super::DeviceConfig,
    cfg: super::SimConfig,
) -> super::Simulator {
    let lumen = std::sync::Arc::new(crate::lumen::Lumen::new(a));
    super::Simulator::new(a, lumen, gw.clone(), cath.clone(), cfg)
}

/// Straight 3 mm tube, μ = 0: guidewire tip advance over 80 mm of commanded insertion (after
/// the J tip has settled against the wall), reference = commanded.
pub fn tube_advance_case(gw: &super::DeviceConfig, cath: &super::DeviceConfig) -> Case {
    use super::{Actuation, DeviceId};
    let mut sim = tube_sim(3.0, gw, cath);
    let push = Actuation {
        translation_mm_s: 40.0,
        rotation_rad_s: 0.0,
    };
    let step = |sim: &mut super::Simulator, n: usize| {
        for _ in 0..n {
            if sim.step([push, Actuation::default()]).is_err() {
                return false;
            }
        }
        true
    };
    let settled = step(&mut sim, 12);
    let start = sim.tip(DeviceId::Guidewire).z;
    let ok = settled && step(&mut sim, 15);
    let commanded = 40.0 * 15.0 / sim.config().control_hz;
    Case {
        name: "straight tube μ=0: tip advance (mm)".into(),
        inputs: format!("r=3 mm tube, guidewire pushed {commanded:.0} mm at 40 mm/s"),
        reference: commanded,
        simulated: if ok {
            sim.tip(DeviceId::Guidewire).z - start
        } else {
            f64::NAN
        },
        tolerance_pct: 1.0,
    }
}

/// Snug 1.5 mm tube, μ = 0: azimuth of the J tip (leaning on the wall) after a 90° proximal
/// rotation. The catheter is straight here: its shaped tip would bias the wire's exit toward
/// the catheter's own bending plane by a few degrees (a real, 2θ-periodic effect).
pub fn tube_rotation_case(gw: &super::DeviceConfig, cath: &super::DeviceConfig) -> Case {
    tube_rotation_case_with(gw, cath, frictionless_converged(), 0)
}

/// [`tube_rotation_case`] with settings `cfg`, measured after `settle` more steps at rest.
pub fn tube_rotation_case_with(
    gw: &super::DeviceConfig,
    cath: &super::DeviceConfig,
    cfg: super::SimConfig,
    settle: usize,
) -> Case {
    use super::{Actuation, DeviceId};
    let mut straight = cath.clone();
    straight.tip_angle_rad = 0.0;
    let torsion = cfg.torsion;
    let mut sim = sim_in(&straight_tube_anatomy(1.5), gw, &straight, cfg);
    let push = Actuation {
        translation_mm_s: 40.0,
        rotation_rad_s: 0.0,
    };
    let mut ok = (0..8).all(|_| sim.step([push, Actuation::default()]).is_ok());
    let azimuth = |s: &super::Simulator| {
        let t = s.tip(DeviceId::Guidewire);
        t.y.atan2(t.x)
    };
    let before = azimuth(&sim);
    let turn = Actuation {
        translation_mm_s: 0.0,
        rotation_rad_s: std::f64::consts::FRAC_PI_2 * sim.config().control_hz / 5.0,
    };
    ok &= (0..5).all(|_| sim.step([turn, Actuation::default()]).is_ok());
    ok &= (0..settle).all(|_| sim.step([Actuation::default(); 2]).is_ok());
    let mut delta = (azimuth(&sim) - before).to_degrees();
    while delta > 180.0 {
        delta -= 360.0;
    }
    while delta < -180.0 {
        delta += 360.0;
    }
    Case {
        name: if torsion {
            "torsion, straight tube μ=0: tip rotation (deg)".into()
        } else {
            "straight tube μ=0: tip rotation (deg)".into()
        },
        inputs: if settle > 0 {
            format!("r=1.5 mm tube, proximal 90° over 5 steps, {settle} steps at rest")
        } else {
            "r=1.5 mm tube, proximal rotation 90° over 5 steps".into()
        },
        reference: 90.0,
        simulated: if ok { delta.abs() } else { f64::NAN },
        // The bound is 2° absolute: 2/90 of the reference.
        tolerance_pct: 100.0 * 2.0 / 90.0,
    }
}

/// The device-level cases (straight tube advance and rotation).
pub fn device_cases(gw: &super::DeviceConfig, cath: &super::DeviceConfig) -> Vec<Case> {
    vec![tube_advance_case(gw, cath), tube_rotation_case(gw, cath)]
}

// ---- torsion ([`super::torsion`]) ----

/// Simulator settings for the torsion cases: converged solves, torsion on, friction `mu`.
pub fn torsion_config(mu: f64) -> super::SimConfig {
    super::SimConfig {
        torsion: true,
        friction: mu,
        ..frictionless_converged()
    }
}

/// A 2 mm tube along +z for 100 mm, then a 90° bend of radius 30 mm toward +x, then 100 mm
/// straight along +x (closed at its end), inserted along +z.
pub fn bent_tube_anatomy() -> crate::anatomy::Anatomy {
    use crate::anatomy::{Anatomy, AnatomyConfig, Branch};
    let toml = "id = \"bent-tube\"\ncenterlines = \".\"\n[frame]\nremap = [[1.0,0.0,0.0],[0.0,1.0,0.0],[0.0,0.0,1.0]]\n\
                [insertion]\npoint_mm = [0.0, 0.0, 0.0]\ndirection = [0.0, 0.0, 1.0]\n[fluoroscopy]\nrot_z_deg = 0.0\nrot_x_deg = 0.0\n";
    let path = std::path::Path::new("bent-tube.toml");
    let cfg = AnatomyConfig::parse(path, toml).expect("built-in tube config parses");
    let r = 30.0;
    let mut pts: Vec<Vec3> = (0..100).map(|k| Vec3::new(0.0, 0.0, k as f64)).collect();
    for k in 0..=47 {
        let a = (k as f64 / 47.0) * 0.5 * PI;
        pts.push(Vec3::new(r * (1.0 - a.cos()), 0.0, 100.0 + r * a.sin()));
    }
    pts.extend((1..=100).map(|k| Vec3::new(r + k as f64, 0.0, 100.0 + r)));
    let b = Branch::new("tube".into(), pts.clone(), vec![2.0; pts.len()]);
    Anatomy::from_branches(path, cfg, vec![b]).expect("built-in bent tube is a valid anatomy")
}

/// What the guidewire's tip did while its proximal end turned in the bent tube.
#[derive(Debug, Clone, Copy)]
pub struct TurnResponse {
    /// Largest lag θ − φ_tip of the tip's material angle behind the proximal angle (deg).
    pub max_lag_deg: f64,
    /// The lag when the proximal rotation stops, and after `hold` steps at rest (deg).
    pub end_lag_deg: f64,
    pub rest_lag_deg: f64,
    /// Steps after the rotation started before the tip had turned 10°.
    pub delay_steps: usize,
    /// Largest turn of the tip in one control step (deg; the proximal end turns 24°): the
    /// whip when the wound-up twist releases.
    pub max_tip_step_deg: f64,
    /// The tip's turn over the last full proximal turn, over 360°.
    pub rate_ratio: f64,
    /// Substeps that met the force tolerance, of all.
    pub converged: (usize, usize),
}

/// The guidewire pushed 190 mm into [`bent_tube_anatomy`] (its J tip past the bend, the
/// catheter left at the insertion), then turned at π rad/s for 30 steps (4 s, two turns),
/// then left at rest for `hold` steps. None if a step failed.
pub fn bent_tube_turn(
    gw: &super::DeviceConfig,
    cath: &super::DeviceConfig,
    cfg: super::SimConfig,
    hold: usize,
) -> Option<TurnResponse> {
    use super::{Actuation, DeviceId};
    let mut sim = sim_in(&bent_tube_anatomy(), gw, cath, cfg);
    let hz = sim.config().control_hz;
    let push = Actuation {
        translation_mm_s: 40.0,
        rotation_rad_s: 0.0,
    };
    let steps = (190.0 / (40.0 / hz)).round() as usize;
    for _ in 0..steps {
        sim.step([push, Actuation::default()]).ok()?;
    }
    let turn = Actuation {
        translation_mm_s: 0.0,
        rotation_rad_s: PI,
    };
    let lag = |s: &super::Simulator| {
        (s.rotation(DeviceId::Guidewire) - s.tip_angle(DeviceId::Guidewire)).to_degrees()
    };
    let start = sim.tip_angle(DeviceId::Guidewire);
    let (mut out, mut tips) = (
        TurnResponse {
            max_lag_deg: 0.0,
            end_lag_deg: 0.0,
            rest_lag_deg: 0.0,
            delay_steps: usize::MAX,
            max_tip_step_deg: 0.0,
            rate_ratio: f64::NAN,
            converged: (0, 0),
        },
        Vec::new(),
    );
    let turning = 30;
    for k in 0..turning + hold {
        let a = if k < turning {
            turn
        } else {
            Actuation::default()
        };
        let st = sim.step([a, Actuation::default()]).ok()?;
        out.converged.0 += st.converged_substeps;
        out.converged.1 += st.substeps;
        let tip = sim.tip_angle(DeviceId::Guidewire);
        let before = tips.last().copied().unwrap_or(start);
        tips.push(tip);
        if k < turning {
            out.max_tip_step_deg = out.max_tip_step_deg.max((tip - before).to_degrees().abs());
            out.max_lag_deg = out.max_lag_deg.max(lag(&sim));
            if out.delay_steps == usize::MAX && (tip - start).to_degrees() >= 10.0 {
                out.delay_steps = k + 1;
            }
        }
        if k + 1 == turning {
            out.end_lag_deg = lag(&sim);
        }
    }
    out.rest_lag_deg = lag(&sim);
    // One full proximal turn at π rad/s: 2 s.
    let window = (2.0 * hz).round() as usize;
    let tip_turn = tips[turning - 1] - tips[turning - 1 - window];
    out.rate_ratio = tip_turn / (PI * window as f64 / hz);
    Some(out)
}

/// Torsion of a straight rod: the base held at 0, a torque T on the free end; the twist is
/// uniform and the end turns by θ = T·L/(GJ), GJ = G·J with G = E/(2(1 + ν)) and
/// J = π d⁴/32 (a solid round wire). Solved by the twist solver on uneven edges.
pub fn twisted_rod_case(gw: &super::DeviceConfig) -> Case {
    use super::torsion::{TwistNode, TwistParams, TwistProblem, TwistWorkspace};
    let d = gw.outer_diameter_mm;
    let g = gw.youngs_modulus_mpa / (2.0 * (1.0 + gw.poisson_ratio));
    let j_polar = PI * (d.powi(4) - gw.inner_diameter_mm.powi(4)) / 32.0;
    let gj = g * j_polar;
    let torque = 0.01;
    // 40 edges of 1.5–3.5 mm (the simulator's spacing varies along a device).
    let edges: Vec<f64> = (0..40)
        .map(|k| 1.5 + 2.0 * ((k * 7) % 11) as f64 / 10.0)
        .collect();
    let length: f64 = edges.iter().sum();
    let node = TwistNode {
        present: [true, false],
        t: Vec3::z(),
        u: Vec3::x(),
        v: Vec3::y(),
        ..TwistNode::default()
    };
    let nodes = vec![node; edges.len() + 1];
    let problem = TwistProblem {
        nodes: &nodes,
        edge_len: &edges,
        contacts: &[],
        torsional_stiffness: [gw.torsional_stiffness(), 1.0],
        proximal: [0.0; 2],
        friction: 0.0,
        slip_epsilon: 0.01,
        tip_torque: [torque, 0.0],
    };
    let mut phi = vec![[0.0; 2]; nodes.len()];
    let report = problem.solve(
        &mut phi,
        &TwistParams::default(),
        &mut TwistWorkspace::default(),
    );
    Case {
        name: "torsion, straight rod: end twist T·L/GJ (rad)".into(),
        inputs: format!(
            "L={length:.0} mm, d={d} mm, E={} MPa, ν={}, T={torque} N·mm",
            gw.youngs_modulus_mpa, gw.poisson_ratio
        ),
        reference: torque * length / gj,
        simulated: if report.converged {
            phi[nodes.len() - 1][0]
        } else {
            f64::NAN
        },
        tolerance_pct: 0.01,
    }
}

/// The torsion cases: the analytic twisted rod, the straight tube at μ = 0 (the tip settles
/// at the proximal angle within 2°), and the bent tube with friction (the tip lags, then
/// turns at the proximal rate; the lags are in the inputs column).
pub fn torsion_cases(gw: &super::DeviceConfig, cath: &super::DeviceConfig) -> Vec<Case> {
    let mut cases = vec![
        twisted_rod_case(gw),
        tube_rotation_case_with(gw, cath, torsion_config(0.0), 5),
    ];
    let r = bent_tube_turn(gw, cath, torsion_config(0.03), 10);
    cases.push(Case {
        name: "torsion, bent tube μ=0.03: tip turn per turn".into(),
        inputs: match r {
            Some(r) => format!(
                "lags ≤ {:.0}°, whips {:.0}°/step (24° commanded)",
                r.max_lag_deg, r.max_tip_step_deg
            ),
            None => "a step failed".into(),
        },
        reference: 1.0,
        simulated: r.map_or(f64::NAN, |r| r.rate_ratio),
        tolerance_pct: 10.0,
    });
    cases
}
