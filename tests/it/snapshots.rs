//! Snapshots of the `predict` table for the bundled fixtures, each beside the physics it must satisfy:
//! a snapshot only says "unchanged"; the assertions say "right".

use crate::common::{fixture, run};
use lafield::estimate::method::{Basis, Method};
use lafield::estimate::predict::{Prediction, table};

/// Bounds that hold for any network (Eq. 15): energy-based LAF ≥ exact, uniform ≥ exact, exact stress =
/// energy; and the solve converged. Tolerances relative to the uniform moduli (the problem's scale).
fn assert_physics(p: &Prediction, name: &str) {
    let ex = p.get(Method::Exact, None, Basis::Stress).unwrap();
    let ex_e = p.get(Method::Exact, None, Basis::Energy).unwrap();
    let un = p.get(Method::Uniform, None, Basis::Stress).unwrap();
    let tol = 1e-9 * un.k.max(un.g);
    assert!(
        (ex.k - ex_e.k).abs() < tol && (ex.g - ex_e.g).abs() < tol,
        "{name}: exact stress ≠ energy"
    );
    assert!(
        un.k >= ex.k - tol && un.g >= ex.g - tol,
        "{name}: uniform below exact"
    );
    for e in p
        .estimates
        .iter()
        .filter(|e| e.method == Method::Laf && e.basis == Basis::Energy)
    {
        assert!(
            e.k >= ex.k - tol && e.g >= ex.g - tol,
            "{name}: m={:?} energy below exact",
            e.m
        );
    }
    assert!(p.exact.as_ref().unwrap().residual <= 1e-10);
}

fn snapshot(name: &str) {
    let p = run(&fixture(name), 0.8, &[1, 2, 3], 1e-10);
    assert_physics(&p, name);
    insta::assert_snapshot!(name, table(&p, false));
}

#[test]
fn simple_cubic() {
    snapshot("sc-3");
}

#[test]
fn fcc() {
    snapshot("fcc-2");
}

#[test]
fn perturbed_fcc() {
    snapshot("fcc-perturbed-3");
}

#[test]
fn jammed_dense() {
    snapshot("jammed-z6-500");
}

#[test]
fn jammed_loose() {
    snapshot("jammed-z4.5-500");
}
