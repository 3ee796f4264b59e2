//! Slices of the centres (`predict --partition I/N`) merge into exactly the single-run LAF moduli, and
//! slices that do not fit together are refused.

use crate::common::{fixture, run};
use lafield::estimate::method::Method;
use lafield::estimate::partition;
use lafield::model::network::Network;

#[test]
fn merged_slices_equal_a_single_run() {
    let a = fixture("jammed-z6-500");
    let net = Network::from_assembly(&a);
    let single = run(&a, 0.8, &[1, 2, 3], 1e-10);
    for parts in [1, 3, 7] {
        let slices: Vec<_> = (0..parts)
            .map(|i| {
                partition::compute(
                    &net,
                    "sha",
                    0.8,
                    &[1, 2, 3],
                    (i, parts),
                    &lafield::progress::Silent,
                )
            })
            .collect();
        let (rows, stats) = partition::merge(&net, "sha", &slices).unwrap();
        for r in &rows {
            let s = single.get(Method::Laf, r.m, r.basis).unwrap();
            // The same shells, the same per-centre solves and the same summation order: bit-identical.
            assert_eq!(
                (r.k, r.g, r.k_iso, r.g_iso),
                (s.k, s.g, s.k_iso, s.g_iso),
                "{parts} parts, m={:?}",
                r.m
            );
        }
        for (merged, one) in stats.iter().zip(&single.shells) {
            assert_eq!(
                (merged.inner_min, merged.inner_max),
                (one.inner_min, one.inner_max)
            );
            assert!((merged.inner_mean - one.inner_mean).abs() < 1e-12);
        }
    }
}

#[test]
fn slices_that_do_not_fit_are_refused() {
    let a = fixture("jammed-z4.5-500");
    let net = Network::from_assembly(&a);
    let s: Vec<_> = (0..3)
        .map(|i| partition::compute(&net, "sha", 0.5, &[1], (i, 3), &lafield::progress::Silent))
        .collect();
    let err = |slices: &[partition::Slice], sha: &str| {
        partition::merge(&net, sha, slices).unwrap_err().to_string()
    };
    assert!(err(&[s[0].clone(), s[2].clone()], "sha").contains("in no slice"));
    assert!(
        err(
            &[s[0].clone(), s[1].clone(), s[1].clone(), s[2].clone()],
            "sha"
        )
        .contains("two slices")
    );
    assert!(err(&s, "other").contains("another assembly"));
    let mut wrong = s.clone();
    wrong[1].kt_kn = 0.6;
    assert!(err(&wrong, "sha").contains("kt/kn"));
    assert!(partition::parse("3/3").is_err() && partition::parse("x").is_err());
    assert_eq!(partition::parse("2/5").unwrap(), (2, 5));
    // The ranges cover every centre once.
    let mut all: Vec<usize> = (0..7).flat_map(|i| partition::range(500, i, 7)).collect();
    all.dedup();
    assert_eq!(all, (0..500).collect::<Vec<_>>());
}
