//! Beam-theory validation of the rod solver (`mtnav sim validate` runs the same cases):
//! each case kind must agree with theory within its stated tolerance, and deliberately wrong
//! setups must fail, so the checks can fail.

use mtnav::sim::validate::{self, Case};

fn row(c: &Case) -> String {
    format!(
        "{} [{}]: reference {:.6e}, simulated {:.6e}, error {:.3} % (tolerance {} %)",
        c.name,
        c.inputs,
        c.reference,
        c.simulated,
        c.error_pct(),
        c.tolerance_pct
    )
}

fn assert_passes(cases: &[Case]) {
    for c in cases {
        assert!(c.passed(), "outside tolerance: {}", row(c));
    }
}

fn assert_fails(c: &Case, min_error_pct: f64) {
    assert!(
        !c.passed() && c.error_pct() >= min_error_pct,
        "wrong setup was not caught: {}",
        row(c)
    );
}

#[test]
fn cantilever_small_load_matches_linear_theory() {
    assert_passes(&[validate::cantilever_small_case()]);
}

#[test]
fn cantilever_large_deflection_matches_elastica() {
    assert_passes(&validate::cantilever_large_cases());
}

#[test]
fn pure_end_moment_bends_into_an_arc_of_radius_ei_over_m() {
    assert_passes(&[validate::end_moment_case()]);
}

#[test]
fn unloaded_j_tip_recovers_its_rest_shape() {
    let cases = validate::j_tip_cases();
    assert_eq!(cases.len(), 2);
    assert_passes(&cases);
}

#[test]
fn euler_buckling_load_of_a_clamped_free_column() {
    assert_passes(&[validate::buckling_case()]);
}

#[test]
fn sim_validate_lists_every_kind_and_all_pass() {
    // The exact list `mtnav sim validate` prints (re-runs every case, ~1 s in release).
    let cases = validate::beam_cases();
    for kind in [
        "cantilever, small",
        "large deflection",
        "end moment",
        "J tip",
        "buckling",
    ] {
        assert!(
            cases.iter().any(|c| c.name.contains(kind)),
            "{kind} missing from sim validate"
        );
    }
    assert_passes(&cases);
}

#[test]
fn doubled_bending_stiffness_misses_the_small_load_case_by_half() {
    let c = validate::cantilever_small_case_with(2.0);
    assert_fails(&c, 45.0);
    assert!((c.error_pct() - 50.0).abs() < 2.0, "{}", row(&c));
}

#[test]
fn wrong_rest_curvature_magnitude_misses_the_j_tip() {
    // tan(φ/2) instead of 2·tan(φ/2): the tip turns about half as far and the arc is twice as
    // wide.
    for c in validate::j_tip_cases_with(0.5) {
        assert_fails(&c, 40.0);
    }
    // A 3 % error in κ̄b shows too (tolerance 1 %).
    for c in validate::j_tip_cases_with(1.03) {
        assert_fails(&c, 2.0);
    }
}

#[test]
fn stiffer_column_misses_the_buckling_load() {
    // P_cr ∝ EI: 1.5 × EI buckles at ≈ 1.5 × theory (still inside the bisection bracket).
    let c = validate::buckling_case_with(1.5);
    assert_fails(&c, 40.0);
    assert!(c.simulated.is_finite(), "{}", row(&c));
}
