//! The paper's numbers at its Z (report section 10) and its claims checked (section 11) on the bundled
//! default scene: snapshots of both tables beside assertions that recompute their numbers and verdicts
//! independently, from the `deviations.csv` the same run wrote, and the physics they must satisfy; and
//! the summary that opens the report, whose every link must reach a heading.

use std::collections::HashMap;

use lafield::report::claims::{self, Verdict};
use lafield::report::paper::{self, AGREEMENT_POINTS, PAPER_KT_KN, Z_TOLERANCE};
use lafield::report::reference::PAPER_Z;
use lafield::report::summary::anchor;

use crate::common::{DefaultReport, default_report, default_scene, section};

/// `deviations.csv` against the exact truth: (assembly, kt/kn, estimator, m, basis) → (Z, dK, dG).
type Key = (String, String, String, String, String);
fn exact_deviations(dir: &std::path::Path) -> HashMap<Key, (f64, f64, f64)> {
    let mut out = HashMap::new();
    let mut r = csv::Reader::from_path(dir.join("deviations.csv")).unwrap();
    let h = r.headers().unwrap().clone();
    let col = |n: &str| h.iter().position(|x| x == n).unwrap();
    let (a, z, kt, est, m, basis, truth, dk, dg) = (
        col("assembly"),
        col("z"),
        col("kt_kn"),
        col("estimator"),
        col("m"),
        col("basis"),
        col("truth"),
        col("dev_k"),
        col("dev_g"),
    );
    for rec in r.records() {
        let rec = rec.unwrap();
        if &rec[truth] != "exact" || rec[dk].is_empty() {
            continue;
        }
        let f = |i: usize| rec[i].parse::<f64>().unwrap();
        out.insert(
            (
                rec[a].to_string(),
                rec[kt].to_string(),
                rec[est].to_string(),
                rec[m].to_string(),
                rec[basis].to_string(),
            ),
            (f(z), 100.0 * f(dk), 100.0 * f(dg)),
        );
    }
    out
}

fn key(a: &str, kt: f64, est: &str, m: usize, basis: &str) -> Key {
    (
        a.into(),
        kt.to_string(),
        est.into(),
        m.to_string(),
        basis.into(),
    )
}

#[test]
fn equal_z_table_snapshot_beside_its_recomputation() {
    let DefaultReport { dir, results, md } = default_report();
    let scene = default_scene();
    insta::assert_snapshot!(
        "paper_at_equal_z",
        section(md, paper::HEADING, claims::HEADING)
    );
    let c = paper::compare(&scene, results).expect("the default scene has paper-like packings");
    let dev = exact_deviations(dir.path());
    let name = |a: usize| results.assemblies[a].name.clone();
    // The packing at the paper's Z is the bundled yade-p5.1e-3-2000 (network Z 5.5207, fixtures/README.md).
    let eq = c.equal.expect("a packing at the paper's Z");
    assert_eq!(name(eq), "yade-p5.1e-3-2000");
    assert!((paper::z_of(results, eq) - PAPER_Z).abs() <= Z_TOLERANCE);
    let (below, above) = (c.below.unwrap(), c.above.unwrap());
    let (zb, za) = (paper::z_of(results, below), paper::z_of(results, above));
    assert!(zb < PAPER_Z && za >= PAPER_Z);
    // The single numbers, recomputed from the CSV: (label, m, basis, G?).
    let singles = [
        ("K, m = 3, stress", 3, "stress", false),
        ("K, m = 3, energy", 3, "energy", false),
        ("G, m = 3, stress", 3, "stress", true),
        ("G, m = 3, energy", 3, "energy", true),
        ("G, m = 1, stress (Section 6.4)", 1, "stress", true),
        ("G, m = 2, stress (Section 6.4)", 2, "stress", true),
    ];
    let pick = |a: usize, m: usize, basis: &str, g: bool| {
        let (_, k, gg) = dev[&key(&name(a), PAPER_KT_KN, "laf", m, basis)];
        if g { gg.abs() } else { k.abs() }
    };
    for (label, m, basis, g) in singles {
        let l = c.lines.iter().find(|l| l.label == label).unwrap();
        // The CSV prints f64 in full (round trip): agreement to rounding of the ×100.
        let close = |x: f64, y: f64| (x - y).abs() <= 1e-9 * y.abs().max(1.0);
        let e = pick(eq, m, basis, g);
        assert!(close(l.equal_z.unwrap().0, e), "{label}");
        let i = pick(below, m, basis, g)
            + (pick(above, m, basis, g) - pick(below, m, basis, g)) * (PAPER_Z - zb) / (za - zb);
        assert!(close(l.interpolated.unwrap().0, i), "{label}");
        assert!(close(
            l.nearest.unwrap().0,
            pick(c.nearest.unwrap(), m, basis, g)
        ));
        assert_eq!(
            paper::difference(l.paper, l.equal_z),
            Some(e - l.paper.0),
            "{label}"
        );
        // Physics: the energy-based estimate is an upper bound, so its deviation is positive and, at the same
        // m, at least the stress-based one's (Eq. 15; stress-based is closer, Section 6.1, measured here).
        if basis == "energy" {
            assert!(e > 0.0 && e > pick(eq, m, "stress", g), "{label}");
        }
        // Accuracy improves with Z between the bracketing packings (Section 6.2, locally): the packing at
        // 5.52 lies between them, for every number of the table.
        let (lo, hi) = (pick(above, m, basis, g), pick(below, m, basis, g));
        assert!(lo <= e && e <= hi, "{label}: {lo} {e} {hi}");
    }
    // The m-series shrinks (Section 6.1): G at m = 1 > m = 2 > m = 3, as the paper's 29, 12, 4.
    assert!(pick(eq, 1, "stress", true) > pick(eq, 2, "stress", true));
    assert!(pick(eq, 2, "stress", true) > pick(eq, 3, "stress", true));
    // The Fig. 5 range at equal Z over the fixture's five ratios, recomputed.
    let l = c
        .lines
        .iter()
        .find(|l| l.label.contains("Fig. 5") && l.label.starts_with('G'))
        .unwrap();
    let v: Vec<f64> = [0.2, 0.4, 0.6, 0.8, 1.0]
        .iter()
        .map(|&k| dev[&key(&name(eq), k, "laf", 3, "stress")].2.abs())
        .collect();
    let (lo, hi) = (
        v.iter().copied().fold(f64::INFINITY, f64::min),
        v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
    );
    let (a, b) = l.equal_z.unwrap();
    assert!((a - lo).abs() < 1e-9 && (b - hi).abs() < 1e-9);
    // The count printed is the count of |Δ| within the aim.
    let within = c
        .lines
        .iter()
        .filter(|l| {
            paper::difference(l.paper, l.equal_z).is_some_and(|d| d.abs() <= AGREEMENT_POINTS)
        })
        .count();
    assert!(md.contains(&format!(
        "At equal Z, {within} of the paper's {} numbers are within",
        c.lines.len()
    )));
}

#[test]
fn claims_table_snapshot_beside_verdicts_recomputed_from_the_deviations() {
    let DefaultReport { dir, results, md } = default_report();
    let scene = default_scene();
    insta::assert_snapshot!("paper_claims", section(md, claims::HEADING, "\n## "));
    let all = claims::evaluate(&scene, results);
    let verdict = |starts: &str| {
        all.iter()
            .find(|c| c.claim.starts_with(starts))
            .unwrap_or_else(|| panic!("no claim {starts}"))
            .verdict
    };
    let of = |b: bool| {
        if b {
            Verdict::Held
        } else {
            Verdict::Contradicted
        }
    };
    let dev = exact_deviations(dir.path());
    // The paper-like packings: the coordination figure's.
    let set: Vec<String> = paper::candidates(&scene, results)
        .into_iter()
        .map(|a| results.assemblies[a].name.clone())
        .collect();
    assert_eq!(set.len(), 8);
    let laf =
        |a: &str, kt: f64, m: usize, basis: &str| dev.get(&key(a, kt, "laf", m, basis)).copied();

    // Energy-based above the truth: every energy row of the paper-like packings, at every kt/kn.
    let energy: Vec<f64> = dev
        .iter()
        .filter(|(k, _)| set.contains(&k.0) && k.2 == "laf" && k.4 == "energy")
        .flat_map(|(_, v)| [v.1, v.2])
        .collect();
    assert!(energy.len() >= 100);
    assert_eq!(
        verdict("The energy-based prediction"),
        of(energy.iter().all(|&d| d >= -claims::BOUND_SLACK_PERCENT))
    );

    // Closer with m, at kt/kn = 0.8, every packing, both bases, K and G.
    let mut shrink = true;
    for a in &set {
        for basis in ["stress", "energy"] {
            for g in [false, true] {
                let d: Vec<f64> = (1..=4)
                    .filter_map(|m| laf(a, 0.8, m, basis))
                    .map(|v| if g { v.2.abs() } else { v.1.abs() })
                    .collect();
                shrink &= d.windows(2).all(|w| w[1] < w[0]);
            }
        }
    }
    assert_eq!(
        verdict("The LAF predictions of K and G get closer"),
        of(shrink)
    );

    // Stress-based closer than energy-based in every case.
    let mut closer = true;
    for (k, v) in dev
        .iter()
        .filter(|(k, _)| set.contains(&k.0) && k.2 == "laf" && k.4 == "stress")
    {
        let e = dev[&(
            k.0.clone(),
            k.1.clone(),
            k.2.clone(),
            k.3.clone(),
            "energy".into(),
        )];
        closer &= v.1.abs() < e.1.abs() && v.2.abs() < e.2.abs();
    }
    assert_eq!(
        verdict("The stress-based estimate is generally closer"),
        of(closer)
    );

    // Denser is more accurate: the sign of the least-squares slope of |d| (m = 3, stress) against Z.
    let mut denser = true;
    for g in [false, true] {
        let pts: Vec<(f64, f64)> = set
            .iter()
            .map(|a| {
                let v = laf(a, 0.8, 3, "stress").unwrap();
                (v.0, if g { v.2.abs() } else { v.1.abs() })
            })
            .collect();
        let n = pts.len() as f64;
        let (mx, my) = (
            pts.iter().map(|p| p.0).sum::<f64>() / n,
            pts.iter().map(|p| p.1).sum::<f64>() / n,
        );
        let cov: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
        denser &= cov < 0.0;
    }
    assert_eq!(
        verdict("Predictions are more accurate for denser"),
        of(denser)
    );

    // At the paper's Z (the fixture with the sweep): lower kt/kn more accurate, slope sign per modulus.
    let eq = "yade-p5.1e-3-2000";
    let ratios = [0.2, 0.4, 0.6, 0.8, 1.0];
    let mut lower = true;
    for g in [false, true] {
        let ys: Vec<f64> = ratios
            .iter()
            .map(|&k| {
                let v = laf(eq, k, 3, "stress").unwrap();
                if g { v.2.abs() } else { v.1.abs() }
            })
            .collect();
        let (mx, my) = (0.6, ys.iter().sum::<f64>() / 5.0);
        let cov: f64 = ratios
            .iter()
            .zip(&ys)
            .map(|(x, y)| (x - mx) * (y - my))
            .sum();
        lower &= cov > 0.0;
    }
    assert_eq!(
        verdict("Slightly more accurate predictions at lower"),
        of(lower)
    );

    // G stress at m = 4 slightly below the truth on the packing at the paper's Z.
    let d4 = laf(eq, 0.8, 4, "stress").unwrap().2;
    assert_eq!(
        verdict("The stress-based prediction may fall"),
        of(d4 < 0.0 && d4 > -claims::SLIGHTLY_PERCENT)
    );

    // 3D against 2D at equal redundancy index, recomputed from the results' rows and truths: the 2D
    // packing nearest Z = 4.08 (kt/kn 0.75), the 3D one with LAF at 0.8 nearest its RI = Z/3 (Z/4 in 3D),
    // each against its YADE frozen probe; ratio |m = 3| / |m = 1| of G, stress-based.
    {
        use lafield::estimate::method::{Basis, Method};
        use lafield::io::assembly::Dimension;
        use lafield::report::scene::Truth;
        let results = &default_report().results;
        let of_dim = |d: Dimension, kt: f64| -> Vec<usize> {
            (0..results.assemblies.len())
                .filter(|&a| results.assemblies[a].statistics.dimension == d)
                .filter(|&a| {
                    let n = &results.assemblies[a].name;
                    results
                        .row(n, kt, Method::Laf, Some(3), Basis::Stress)
                        .is_some()
                        && results.truth(a, kt, Truth::YadeFrozen).is_some()
                })
                .collect()
        };
        let z = |a: usize| results.assemblies[a].statistics.z;
        let nearest = |pool: Vec<usize>, f: &dyn Fn(usize) -> f64| {
            pool.into_iter()
                .min_by(|&x, &y| f(x).abs().total_cmp(&f(y).abs()))
                .unwrap()
        };
        let two = nearest(of_dim(Dimension::Two, 0.75), &|a| z(a) - 4.08);
        let three = nearest(of_dim(Dimension::Three, 0.8), &|a| {
            z(a) / 4.0 - z(two) / 3.0
        });
        let ratio = |a: usize, kt: f64| {
            let t = results.truth(a, kt, Truth::YadeFrozen).unwrap();
            let n = &results.assemblies[a].name;
            let d = |m| {
                results
                    .row(n, kt, Method::Laf, Some(m), Basis::Stress)
                    .unwrap()
                    .g
                    / t.g
                    - 1.0
            };
            d(3).abs() / d(1).abs()
        };
        assert_eq!(
            verdict("The 3D field converges faster"),
            of(ratio(three, 0.8) < ratio(two, 0.75))
        );
    }

    // Every verdict is printed as computed, and the count in the heading's paragraph and the summary agree.
    let (h, c, n) = claims::counts(&all);
    assert_eq!(h + c + n, all.len());
    let table = section(md, claims::HEADING, "\n## ");
    assert_eq!(
        table.matches("**held**").count()
            + table.matches("**contradicted**").count()
            + table.matches("**not measurable here**").count(),
        all.len()
    );
    assert!(table.contains(&format!(
        "{h} held, {c} contradicted, {n} not measurable here"
    )));
    assert!(md.contains(&format!(
        "{h} held, {c} contradicted, {n} not measurable here — [section 11]"
    )));
}

#[test]
fn the_report_opens_with_a_summary_whose_links_reach_headings() {
    let md = &default_report().md;
    let s = md.find("## Summary").expect("a summary");
    assert!(
        s < md.find("## 1. Assemblies").unwrap(),
        "the summary comes first"
    );
    let summary = section(md, "## Summary", "## 1. ");
    let anchors: Vec<String> = md
        .lines()
        .filter(|l| l.starts_with("## "))
        .map(anchor)
        .collect();
    let links: Vec<&str> = summary
        .split("](#")
        .skip(1)
        .map(|r| &r[..r.find(')').unwrap()])
        .collect();
    assert_eq!(links.len(), 4, "{summary}");
    for l in links {
        assert!(
            anchors.iter().any(|a| a == l),
            "link #{l} reaches no heading"
        );
    }
}
