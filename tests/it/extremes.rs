//! Extremes that must give correct, stable numbers: the stiffness ratio tending to zero, sheared cell
//! descriptions, and extreme units.

use crate::common::{assert_same_moduli, close, fixture, run};
use lafield::estimate::method::Method;
use lafield::estimate::predict::{PredictOptions, predict};
use lafield::model::network::Network;
use lafield::model::transform;

/// As kt/kn → 0 the moduli approach the kt = 0 values continuously: rotations drop out exactly at kt = 0
/// (3 dofs), and at kt = 1e-9 they are present but nearly free. Measured on jammed-z6-500 (Z = 6.44 > 6,
/// so rigid even frictionless): kt = 1e-9 equals kt = 0 to 6 digits; kt = 1e-6 moves G by 1.8e-4.
#[test]
fn moduli_are_continuous_as_the_stiffness_ratio_vanishes() {
    let a = fixture("jammed-z6-500");
    let zero = run(&a, 0.0, &[1, 2, 3], 1e-12);
    assert!(
        zero.exact.as_ref().unwrap().zero_block_modes > 0,
        "kt = 0 drops the rotations"
    );
    for (kt, tol) in [(1e-9, 1e-6), (1e-6, 1e-3)] {
        let small = run(&a, kt, &[1, 2, 3], 1e-12);
        for (x, y) in zero.estimates.iter().zip(&small.estimates) {
            if x.method == Method::UniformAnalytical {
                continue;
            }
            assert!(
                close(x.k, y.k, tol) && close(x.g, y.g, tol),
                "kt = {kt}: {} m={:?} {}: ({}, {}) vs kt = 0 ({}, {})",
                x.method,
                x.m,
                x.basis,
                y.k,
                y.g,
                x.k,
                x.g
            );
        }
    }
}

#[test]
fn a_sheared_description_of_the_cell_changes_nothing() {
    let a = fixture("jammed-z4.5-500");
    let base = run(&a, 0.5, &[1, 2, 3], 1e-12);
    for u in [
        [[1, 1, 0], [0, 1, 0], [0, 0, 1]],
        [[1, 0, 0], [2, 1, 0], [-1, 1, 1]],
    ] {
        let sheared = transform::rebase(&a, u).unwrap();
        assert!(
            sheared.cell[(1, 0)] != 0.0 || sheared.cell[(0, 1)] != 0.0,
            "the cell is triclinic"
        );
        let p = run(&sheared, 0.5, &[1, 2, 3], 1e-12);
        assert_same_moduli(&base, &p, 1e-9, &format!("cell basis {u:?}"));
    }
    assert!(
        transform::rebase(&a, [[2, 0, 0], [0, 1, 0], [0, 0, 1]]).is_none(),
        "not unimodular"
    );
}

/// Lengths from 1e-6 to 1e6 and kn from 1e-6 to 1e12: identical dimensionless moduli (1e-9).
#[test]
fn dimensionless_moduli_do_not_depend_on_units() {
    let a = fixture("fcc-perturbed-3");
    let dimensionless = |lambda: f64, kn: f64| {
        let net = Network::from_assembly(&transform::scale(&a, lambda));
        let mut options = PredictOptions::new(0.7, vec![1, 2]);
        options.kn = kn;
        options.exact_options.tolerance = 1e-12;
        predict(&net, &options).unwrap()
    };
    let base = dimensionless(1.0, 1.0);
    for (lambda, kn) in [(1e-6, 1e12), (1e6, 1e-6), (1e-6, 1e-6), (1e6, 1e12)] {
        assert_same_moduli(
            &base,
            &dimensionless(lambda, kn),
            1e-9,
            &format!("λ = {lambda}, kn = {kn}"),
        );
    }
}
