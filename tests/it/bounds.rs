//! Bounds and convergence on disordered networks.
//!
//! Minimum potential energy (Eq. 15): among all periodic fluctuation fields the exact one minimises Π for
//! every imposed strain. So for each m the energy-based LAF stiffness minus the exact one is positive
//! semi-definite (not just K and G), and so is uniform minus exact (U' = 0 is one admissible field).

use crate::common::{fixture, run};
use lafield::estimate::method::{Basis, Method};
use lafield::estimate::predict::Prediction;
use nalgebra::{Matrix6, SymmetricEigen};

fn stiffness(p: &Prediction, method: Method, m: Option<usize>, basis: Basis) -> Matrix6<f64> {
    let s = p.get(method, m, basis).unwrap().stiffness.unwrap();
    Matrix6::from_fn(|i, j| s[i][j])
}

/// Smallest eigenvalue of `a − b`, relative to `scale`.
fn min_eig_rel(a: &Matrix6<f64>, b: &Matrix6<f64>, scale: f64) -> f64 {
    let d = a - b;
    let sym = (d + d.transpose()) * 0.5;
    SymmetricEigen::new(sym).eigenvalues.min() / scale
}

fn check_bounds(name: &str, kt: f64, shells: &[usize]) {
    let p = run(&fixture(name), kt, shells, 1e-12);
    let exact = stiffness(&p, Method::Exact, None, Basis::Stress);
    let exact_energy = stiffness(&p, Method::Exact, None, Basis::Energy);
    let uniform = stiffness(&p, Method::Uniform, None, Basis::Energy);
    // Errors are measured against the uniform stiffness, the natural scale of the problem: a floppy network
    // (kt = 0 below isostaticity) has an exact stiffness of zero.
    let scale = uniform.norm();
    // Stress and energy coincide for the exact field; 1e-9 leaves room for the 1e-12 residual amplified by
    // the condition of K (measured: 7e-13 on the loose network).
    assert!(
        (exact - exact_energy).norm() <= 1e-9 * scale,
        "{name} kt={kt}: exact stress ≠ energy"
    );
    // −1e-10: eigenvalues of a difference of matrices of norm ~1 carry ~1e-15 rounding, and the exact one
    // carries the solve's error.
    assert!(
        min_eig_rel(&uniform, &exact, scale) > -1e-10,
        "{name}: uniform below exact"
    );
    let ex = p.get(Method::Exact, None, Basis::Stress).unwrap();
    let un = p.get(Method::Uniform, None, Basis::Stress).unwrap();
    assert!(un.k >= ex.k && un.g >= ex.g && un.g_iso >= ex.g_iso);
    if kt == 0.0 && name.contains("z4.5") {
        // Frictionless and below the frictionless isostatic Z = 6: the network is floppy, moduli vanish.
        assert!(
            ex.k.abs() < 1e-9 * un.k && ex.g.abs() < 1e-9 * un.g,
            "floppy network: K, G = {}, {}",
            ex.k,
            ex.g
        );
    }
    for &m in shells {
        let laf = stiffness(&p, Method::Laf, Some(m), Basis::Energy);
        let lam = min_eig_rel(&laf, &exact, scale);
        assert!(
            lam > -1e-10,
            "{name} kt={kt} m={m}: energy-based LAF below exact (λmin {lam:e})"
        );
        let e = p.get(Method::Laf, Some(m), Basis::Energy).unwrap();
        let slack = 1e-10 * scale;
        assert!(e.k >= ex.k - slack && e.g >= ex.g - slack, "{name} m={m}");
        assert!(e.k_iso >= ex.k_iso - slack && e.g_iso >= ex.g_iso - slack);
    }
}

#[test]
fn energy_bounds_hold_on_the_dense_network() {
    for kt in [0.2, 0.8] {
        check_bounds("jammed-z6-500", kt, &[1, 2, 3]);
    }
}

#[test]
fn energy_bounds_hold_on_the_loose_network() {
    check_bounds("jammed-z4.5-500", 0.8, &[1, 2, 3]);
    check_bounds("jammed-z4.5-500", 0.0, &[1, 2]);
}

#[test]
fn energy_bounds_hold_on_the_perturbed_lattice() {
    check_bounds("fcc-perturbed-3", 0.5, &[1, 2, 3]);
}

/// Observed on jammed-z6-500 at kt/kn = 0.8, deviation from exact for m = 1..4: energy-based G +15.7 %,
/// +7.5 %, +3.3 %, +1.35 % (a factor 2.1–2.5 per shell order), energy-based K +4.1 %, +2.2 %, +1.1 %,
/// +0.55 % (a factor ≈ 2); stress-based G +12.6 %, +5.6 %, +1.5 %, −0.33 %.
#[test]
fn laf_converges_to_exact_as_shells_grow() {
    let p = run(&fixture("jammed-z6-500"), 0.8, &[1, 2, 3, 4], 1e-10);
    let dev = |m: usize, basis: Basis| {
        let e = p.get(Method::Laf, Some(m), basis).unwrap();
        (e.dev_k.unwrap(), e.dev_g.unwrap())
    };
    for m in 1..4 {
        let (k0, g0) = dev(m, Basis::Energy);
        let (k1, g1) = dev(m + 1, Basis::Energy);
        assert!(
            k1 < k0 && g1 < g0,
            "energy deviation must shrink from m={m} to m={}",
            m + 1
        );
        // At least a factor 1.5 per order: the observed rate with margin.
        assert!(g1 < g0 / 1.5, "G deviation shrank too slowly: {g0} → {g1}");
    }
    let (k1, g1) = dev(1, Basis::Stress);
    let (k4, g4) = dev(4, Basis::Stress);
    assert!(k4.abs() < k1.abs() && g4.abs() < g1.abs());
    assert!(
        g4.abs() < 0.01,
        "stress-based G within 1 % of exact at m = 4"
    );
}
