//! Shared helpers of the integration tests.
#![allow(dead_code)]

use std::collections::BTreeMap;
use std::path::PathBuf;

use lafield::estimate::predict::{PredictOptions, Prediction, predict};
use lafield::io::assembly::Assembly;
use lafield::model::network::Network;

/// A bundled fixture by name.
pub fn fixture(name: &str) -> Assembly {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures")
        .join(name);
    Assembly::read(&dir).unwrap_or_else(|e| panic!("fixture {name}: {e}"))
}

/// Every estimator at `kt/kn` for the given shell orders, exact solve to `tolerance`.
pub fn run(a: &Assembly, kt_kn: f64, shells: &[usize], tolerance: f64) -> Prediction {
    let mut options = PredictOptions::new(kt_kn, shells.to_vec());
    options.exact_options.tolerance = tolerance;
    predict(&Network::from_assembly(a), &options).expect("prediction")
}

/// `|a − b| ≤ tol · max(|a|, |b|)`.
pub fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * a.abs().max(b.abs())
}

/// Asserts that two predictions agree row by row (method, m, basis) on every modulus and on the full
/// stiffness, to `tol` relative.
pub fn assert_same_moduli(a: &Prediction, b: &Prediction, tol: f64, what: &str) {
    assert_eq!(a.estimates.len(), b.estimates.len());
    for (x, y) in a.estimates.iter().zip(&b.estimates) {
        assert_eq!((x.method, x.m, x.basis), (y.method, y.m, y.basis));
        for (u, v, name) in [
            (x.k, y.k, "k"),
            (x.g, y.g, "g"),
            (x.k_iso, y.k_iso, "k_iso"),
            (x.g_iso, y.g_iso, "g_iso"),
        ] {
            assert!(
                close(u, v, tol),
                "{what}: {} m={:?} {} {name}: {u} vs {v} (rel {:.2e})",
                x.method,
                x.m,
                x.basis,
                (u - v).abs() / u.abs()
            );
        }
        if let (Some(sx), Some(sy)) = (&x.stiffness, &y.stiffness) {
            let norm = sx.iter().flatten().map(|v| v * v).sum::<f64>().sqrt();
            let diff = sx
                .iter()
                .flatten()
                .zip(sy.iter().flatten())
                .map(|(u, v)| (u - v) * (u - v))
                .sum::<f64>()
                .sqrt();
            assert!(
                diff <= tol * norm,
                "{what}: {} m={:?} {} stiffness differs by {:.2e} relative",
                x.method,
                x.m,
                x.basis,
                diff / norm
            );
        }
    }
}

/// Unordered id pair → branch vector from the lower id, for comparing networks whatever the numbering
/// of images (folded or unfolded positions give other shifts but the same branch vectors).
pub fn network(a: &Assembly, id_offset: i64) -> BTreeMap<(i64, i64), [f64; 3]> {
    a.contacts
        .iter()
        .map(|c| {
            let (p, q) = (
                a.particles[c.p].id - id_offset,
                a.particles[c.q].id - id_offset,
            );
            let l = a.branch(c);
            if p < q {
                ((p, q), [l.x, l.y, l.z])
            } else {
                ((q, p), [-l.x, -l.y, -l.z])
            }
        })
        .collect()
}

pub fn assert_same_network(
    a: &BTreeMap<(i64, i64), [f64; 3]>,
    b: &BTreeMap<(i64, i64), [f64; 3]>,
    tol: f64,
) {
    assert_eq!(a.len(), b.len(), "contact counts");
    for (k, la) in a {
        let lb = b.get(k).unwrap_or_else(|| panic!("pair {k:?} missing"));
        for i in 0..3 {
            assert!((la[i] - lb[i]).abs() <= tol, "pair {k:?}: {la:?} vs {lb:?}");
        }
    }
}
