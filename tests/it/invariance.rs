//! Invariances, each to 1e-9 relative: replication of the cell, translation, relabelling and contact
//! reversal, rotation (covariant tensor, invariant K_iso and G_iso), and scaling of lengths and stiffness.
//!
//! The exact solve runs to a 1e-12 residual here so that its error (≲ √κ · residual on the moduli) stays
//! well below the 1e-9 being tested; the LAF shells are identical node for node, so only rounding differs.

use crate::common::{assert_same_moduli, close, fixture, run};
use lafield::estimate::method::{Basis, Method};
use lafield::estimate::predict::{PredictOptions, predict};
use lafield::model::mandel;
use lafield::model::network::Network;
use lafield::model::transform;
use nalgebra::{Matrix6, Rotation3, Vector3};

const TOL: f64 = 1e-9;
const SHELLS: [usize; 3] = [1, 2, 3];

#[test]
fn replicating_the_cell_changes_no_estimate() {
    let a = fixture("jammed-z4.5-500");
    let base = run(&a, 0.6, &SHELLS, 1e-12);
    let big = run(&transform::replicate(&a, [2, 2, 2]), 0.6, &SHELLS, 1e-12);
    assert_same_moduli(&base, &big, TOL, "2×2×2 replication");
}

#[test]
fn replication_invariance_holds_when_shells_wrap_a_tiny_cell() {
    // The 3×3×3 FCC cell is 8.5 R wide: shells of order 3 and 4 reach around it, so they hold several
    // images of one particle (checked), which the unfolded graph keeps as distinct nodes.
    let a = fixture("fcc-perturbed-3");
    let shell = lafield::estimate::shell::Shell::build(&Network::from_assembly(&a), 0, 4);
    let distinct: std::collections::HashSet<usize> = shell.nodes.iter().map(|(p, _)| *p).collect();
    assert!(
        distinct.len() < shell.nodes.len(),
        "the order-4 shell should wrap the cell"
    );
    let base = run(&a, 0.4, &[1, 2, 3, 4], 1e-12);
    let big = run(
        &transform::replicate(&a, [2, 1, 2]),
        0.4,
        &[1, 2, 3, 4],
        1e-12,
    );
    assert_same_moduli(&base, &big, TOL, "2×1×2 replication");
}

#[test]
fn translation_changes_nothing_even_far_from_the_origin() {
    let a = fixture("jammed-z6-500");
    let base = run(&a, 0.8, &SHELLS, 1e-12);
    for offset in [Vector3::new(0.37, -1.2, 5.0), Vector3::new(1e6, -1e6, 1e6)] {
        let moved = run(&transform::translate(&a, offset), 0.8, &SHELLS, 1e-12);
        assert_same_moduli(&base, &moved, TOL, &format!("translation {offset:?}"));
    }
}

#[test]
fn relabelling_and_reversing_contacts_changes_nothing() {
    let a = fixture("jammed-z6-500");
    let n = a.particles.len();
    // A fixed permutation (multiplication by a unit mod n) and non-contiguous new ids.
    let order: Vec<usize> = (0..n).map(|i| (i * 7 + 3) % n).collect();
    let b = transform::relabel(&a, &order, |id| 1_000_003 - 17 * id, |k| k % 3 != 1);
    let base = run(&a, 0.8, &SHELLS, 1e-12);
    let other = run(&b, 0.8, &SHELLS, 1e-12);
    assert_same_moduli(&base, &other, TOL, "relabel + reverse");
}

#[test]
fn rotation_rotates_the_tensor_and_keeps_isotropic_moduli() {
    let a = fixture("jammed-z6-500");
    let q = Rotation3::from_euler_angles(0.7, -1.3, 2.9).into_inner();
    let base = run(&a, 0.8, &SHELLS, 1e-12);
    let turned = run(&transform::rotate(&a, &q), 0.8, &SHELLS, 1e-12);
    let r = mandel::rotation(&q);
    for (x, y) in base.estimates.iter().zip(&turned.estimates) {
        assert!(
            close(x.k_iso, y.k_iso, TOL) && close(x.g_iso, y.g_iso, TOL),
            "{} {:?}",
            x.method,
            x.m
        );
        if let (Some(sx), Some(sy)) = (x.stiffness, y.stiffness) {
            let mx = Matrix6::from_fn(|i, j| sx[i][j]);
            let my = Matrix6::from_fn(|i, j| sy[i][j]);
            let want = r * mx * r.transpose();
            assert!(
                (my - want).norm() <= TOL * mx.norm(),
                "{} m={:?} {}: not covariant",
                x.method,
                x.m,
                x.basis
            );
        }
    }
    // The two-probe G is a single-plane value: for a rotated disordered network it must differ.
    let g0 = base.get(Method::Exact, None, Basis::Stress).unwrap().g;
    let g1 = turned.get(Method::Exact, None, Basis::Stress).unwrap().g;
    assert!(
        !close(g0, g1, 1e-4),
        "the rotation should change the in-plane shear modulus"
    );
}

#[test]
fn scaling_lengths_and_stiffness_scales_moduli_as_mu_over_lambda() {
    let a = fixture("jammed-z4.5-500");
    let dimensional = |lambda: f64, mu: f64| {
        let net = Network::from_assembly(&transform::scale(&a, lambda));
        let mut options = PredictOptions::new(0.5, SHELLS.to_vec());
        options.kn = mu;
        options.exact_options.tolerance = 1e-12;
        let p = predict(&net, &options).unwrap();
        // Back to dimensional moduli: K = (K R̄/kn) kn / R̄.
        let factor = mu / net.mean_radius();
        p.estimates
            .iter()
            .map(|e| (e.k * factor, e.g * factor))
            .collect::<Vec<_>>()
    };
    let base = dimensional(1.0, 1.0);
    for (lambda, mu) in [(1e-3, 1e6), (37.0, 2.5e-4)] {
        let scaled = dimensional(lambda, mu);
        for (x, y) in base.iter().zip(&scaled) {
            assert!(close(x.0 * mu / lambda, y.0, TOL) && close(x.1 * mu / lambda, y.1, TOL));
        }
    }
}
