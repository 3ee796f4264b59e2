//! Closed forms: on perfect lattices every estimator equals the uniform-strain value and the analytical
//! lattice moduli derived below.
//!
//! Why the uniform field is exact on a Bravais lattice: every particle is a centre of symmetry, so its
//! contacts come in pairs ±n with Δ̄ = ±ε l. The forces S ε l cancel pairwise, and the moments
//! R n × f add up to 2R kt Σ_pairs |l| n × (ε n), whose components e_ijk ε_kl Σ n_j n_l vanish because the
//! fabric Σ n n is ∝ I for both lattices (cubic symmetry). Hence the right-hand side of Eq. 22 (and of
//! every shell problem, whose inner particles keep all their contacts) is zero: U' = 0 everywhere.
//!
//! The uniform stiffness (before minor symmetrisation) is
//!   L_ijkl = (1/V) Σ_c |l|² [kt δ_ik n_j n_l + (kn − kt) n_i n_j n_k n_l].
//! Simple cubic, spacing a = 2R, per particle V = a³ and 3 contacts along e1, e2, e3:
//!   C11 = kn/a, C12 = 0, C44 = kt/(2a)  →  K = (C11 + 2 C12)/3 = kn/(6R),
//!   G(pure shear) = (C11 − C12)/2 = kn/(4R),  G_iso = (2kn + 3kt)/(20R).
//! FCC, touching spheres, per particle V = 4√2 R³ and 6 contacts along (±1, ±1, 0)/√2 and permutations,
//! with Σ n n = 2 I, Σ n1⁴ = 1, Σ n1² n2² = 1/2 over the 6, and 4R²/V = 1/(√2 R):
//!   C11 = (kn + kt)/(√2 R), C12 = (kn − kt)/(2√2 R), C44 = (kn + kt)/(2√2 R)
//!   → K = √2 kn/(3R), G(pure shear) = (kn + 3kt)/(4√2 R), G_iso = (√2/5)(kn + 3kt/2)/R.
//! G_iso = (L_ijij − L_iijj/3)/10 with L_iijj = 3C11 + 6C12 and L_ijij = 3C11 + 6C44.

use crate::common::{close, run};
use lafield::estimate::method::{Basis, Method};
use lafield::io::assembly::Assembly;
use lafield::model::synth::{Lattice, lattice};

struct Expected {
    k: f64,
    g: f64,
    g_iso: f64,
}

fn simple_cubic(kt: f64) -> Expected {
    Expected {
        k: 1.0 / 6.0,
        g: 0.25,
        g_iso: (2.0 + 3.0 * kt) / 20.0,
    }
}

fn fcc(kt: f64) -> Expected {
    let s2 = std::f64::consts::SQRT_2;
    Expected {
        k: s2 / 3.0,
        g: (1.0 + 3.0 * kt) / (4.0 * s2),
        g_iso: s2 / 5.0 * (1.0 + 1.5 * kt),
    }
}

/// Every estimator, both bases, against the closed form; 1e-12 relative: the only error is rounding in
/// sums of O(100) terms.
fn check(assembly: &Assembly, expected: impl Fn(f64) -> Expected, name: &str) {
    for kt in [0.0, 0.3, 1.0] {
        let p = run(assembly, kt, &[1, 2, 3], 1e-10);
        let want = expected(kt);
        for e in &p.estimates {
            let label = format!("{name} kt={kt} {} m={:?} {}", e.method, e.m, e.basis);
            assert!(
                close(e.k, want.k, 1e-12),
                "{label}: K {} vs {}",
                e.k,
                want.k
            );
            assert!(
                close(e.k_iso, want.k, 1e-12),
                "{label}: K_iso {} vs {}",
                e.k_iso,
                want.k
            );
            assert!(
                close(e.g_iso, want.g_iso, 1e-12),
                "{label}: G_iso {} vs {}",
                e.g_iso,
                want.g_iso
            );
            // The analytical form assumes isotropy: its single G is the projected one.
            if e.method != Method::UniformAnalytical {
                assert!(
                    close(e.g, want.g, 1e-12),
                    "{label}: G {} vs {}",
                    e.g,
                    want.g
                );
            }
        }
        let exact = p.exact.as_ref().expect("exact ran");
        assert!(exact.residual <= 1e-10);
    }
}

#[test]
fn simple_cubic_lattice_matches_closed_form() {
    check(
        &lattice(Lattice::SimpleCubic, 3, 1.0).unwrap(),
        simple_cubic,
        "sc",
    );
}

#[test]
fn fcc_lattice_matches_closed_form() {
    check(
        &lattice(Lattice::FaceCentredCubic, 2, 1.0).unwrap(),
        fcc,
        "fcc",
    );
}

#[test]
fn bundled_lattice_fixtures_match_closed_form() {
    check(
        &crate::common::fixture("sc-3"),
        simple_cubic,
        "fixture sc-3",
    );
    check(&crate::common::fixture("fcc-2"), fcc, "fixture fcc-2");
}

#[test]
fn closed_form_does_not_depend_on_lattice_size_or_radius() {
    // Moduli are dimensionless (K R/kn): a larger radius and more cells change nothing.
    let a = lattice(Lattice::FaceCentredCubic, 3, 2.5).unwrap();
    let p = run(&a, 0.5, &[2], 1e-10);
    let want = fcc(0.5);
    let e = p.get(Method::Laf, Some(2), Basis::Energy).unwrap();
    assert!(close(e.k, want.k, 1e-12) && close(e.g, want.g, 1e-12));
}
