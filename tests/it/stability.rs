//! The extreme-value table of `lafield-validate stability`: every row must pass its expectation.

#[test]
fn every_row_of_the_stability_table_passes() {
    let fixtures = crate::common::root().join("fixtures");
    let t = lafield::studies::stability::run(&fixtures).expect("stability table");
    let text = lafield::studies::stability::table(&t);
    assert!(t.pass(), "{text}");
    // Every case of issue 7 is present.
    for case in [
        "kt/kn=0.000000001",
        "kt/kn=10",
        "floppy",
        "near-isostatic",
        "poly 1:9.8",
        "offset 1e6",
        "units",
        "sheared",
        "wrapping",
    ] {
        assert!(
            t.rows.iter().any(|r| r.case.contains(case)),
            "no {case} row"
        );
    }
    // The floppy network's LAF rows are flagged, the rigid network's are not.
    let laf = |case: &'static str| {
        t.rows
            .iter()
            .filter(move |r| r.case.starts_with(case) && r.estimator.starts_with("laf"))
    };
    assert!(laf("floppy").all(|r| r.warning.is_some()));
    assert!(laf("z6.44").all(|r| r.warning.is_none()));
}
