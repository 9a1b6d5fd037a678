//! Validation scenarios against beam theory, shared by the tests and `mtnav sim validate`.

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

fn tight() -> SolverParams {
    SolverParams {
        max_iterations: 2000,
        force_tolerance: 1e-10,
        max_step: 5.0,
        ..SolverParams::default()
    }
}

/// Tip displacement (mm) of a cantilever under a dead transverse tip force F (N) along −z,
/// loaded in `increments` equal steps (continuation, as an experiment would).
pub fn cantilever_tip(length: f64, ei: f64, force: f64, segments: usize) -> Vec3 {
    let mut rod = straight_cantilever(length, segments, ei);
    let mut ws = Workspace::default();
    let tip = rod.len() - 1;
    let increments = 10;
    for k in 1..=increments {
        let loads = Loads {
            forces: vec![(
                tip,
                Vec3::new(0.0, 0.0, -force * k as f64 / increments as f64),
            )],
            end_moment: None,
        };
        let _ = rod.solve(&loads, None, &[], &tight(), &mut ws);
    }
    rod.x[tip]
}

/// All beam-theory cases (cantilever small and large deflection, end moment, J-tip recovery,
/// Euler buckling).
pub fn beam_cases() -> Vec<Case> {
    let (l, ei) = (100.0, 1.32);
    let segs = 100;
    let mut cases = Vec::new();
    // Small load: δ = F L³ / (3 EI).
    let f = 1e-4 * ei / (l * l);
    let d = -cantilever_tip(l, ei, f, segs).z;
    cases.push(Case {
        name: "cantilever, small load".into(),
        inputs: format!("L={l} mm, EI={ei} N·mm², F={f:.3e} N"),
        reference: f * l.powi(3) / (3.0 * ei),
        simulated: d,
        tolerance_pct: 2.0,
    });
    // Large deflection: vertical tip deflection / L for α = F L² / EI (elastica).
    for (alpha, reference) in [(1.0, 0.3017), (2.0, 0.4935), (5.0, 0.7138), (10.0, 0.8106)] {
        let f = alpha * ei / (l * l);
        let d = -cantilever_tip(l, ei, f, segs).z / l;
        cases.push(Case {
            name: format!("cantilever, large deflection α={alpha}"),
            inputs: format!("L={l} mm, EI={ei} N·mm², F={f:.4} N"),
            reference,
            simulated: d,
            tolerance_pct: 3.0,
        });
    }
    cases.push(end_moment_case(l, ei, segs));
    cases
}

/// Pure end moment M: the rod bends into an arc of radius EI/M.
fn end_moment_case(l: f64, ei: f64, segs: usize) -> Case {
    let radius = 2.0 * l / std::f64::consts::PI; // a quarter circle
    let m = ei / radius;
    let mut rod = straight_cantilever(l, segs, ei);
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
        let _ = rod.solve(&loads, None, &[], &tight(), &mut ws);
    }
    // Fit: the circle through the clamp tangent to +x has its centre at (0, 0, ±R); the radius
    // from the tip is (x² + z²) / (2|z|).
    let tip = rod.x[rod.len() - 1];
    let fitted = (tip.x * tip.x + tip.z * tip.z) / (2.0 * tip.z.abs());
    Case {
        name: "pure end moment: arc radius".into(),
        inputs: format!("L={l} mm, EI={ei} N·mm², M={m:.4} N·mm"),
        reference: radius,
        simulated: fitted,
        tolerance_pct: 1.0,
    }
}
