//! The report of the bundled default scene: a snapshot of its deviation tables beside the physics they
//! must satisfy, determinism (two fresh runs, byte-identical tables), the content-keyed cache, and the
//! refusal of a bad scene before any work.

use std::fs;
use std::path::Path;

use lafield::estimate::method::{Basis, Method};
use lafield::estimate::predict::{PredictOptions, predict};
use lafield::io::assembly::Assembly;
use lafield::model::contact::Convention;
use lafield::model::network::Network;
use lafield::report::scene::{Scene, Truth};
use lafield::report::{self, Results, sections};

use crate::common::{DefaultReport, bin, default_report, default_scene, root, section};

fn truth(results: &Results, a: usize, kt: f64, t: Truth) -> Option<(f64, f64)> {
    results.truth(a, kt, t).map(|t| (t.k, t.g))
}

#[test]
fn deviation_tables_snapshot_beside_the_physics() {
    let DefaultReport { results, md, .. } = default_report();
    let scene = default_scene();
    insta::assert_snapshot!(
        "default_scene_deviations",
        section(md, "## 5. Relative deviations", "## 6.")
    );

    for (a, info) in results.assemblies.iter().enumerate() {
        for kt in scene.ratios(a) {
            let name = &info.name;
            let row = |method: Method, m: Option<usize>, basis: Basis| {
                results
                    .row(name, kt, method, m, basis)
                    .unwrap_or_else(|| panic!("{name} {kt} {method} {m:?} {basis}"))
            };
            let u = row(Method::Uniform, None, Basis::Stress);
            // Tolerance relative to the problem's scale: the CG stops at 1e-10 relative residual.
            let tol = 1e-8 * u.k.max(u.g);
            let Some((ek, eg)) = truth(results, a, kt, Truth::Exact) else {
                continue;
            };
            // Eq. 15: the energy-based estimates are upper bounds of the exact moduli, for every m.
            for m in 1..=4 {
                if let Some(e) = results.row(name, kt, Method::Laf, Some(m), Basis::Energy) {
                    assert!(e.k >= ek - tol && e.g >= eg - tol, "{name} kt {kt} m {m}");
                }
            }
            assert!(
                u.k >= ek - tol && u.g >= eg - tol,
                "{name}: uniform ≥ exact"
            );
            // Deviations shrink with m up to 3 on the paper-like packings (YADE, Z ≥ 4.9); the thinned
            // Z = 4.5 network is near its floppy limit, where the shells' energy need not decrease.
            if name.starts_with("yade-") {
                for basis in Basis::BOTH {
                    for m in 1..3 {
                        let (x, y) = (
                            row(Method::Laf, Some(m), basis),
                            row(Method::Laf, Some(m + 1), basis),
                        );
                        assert!(
                            (y.k / ek - 1.0).abs() < (x.k / ek - 1.0).abs()
                                && (y.g / eg - 1.0).abs() < (x.g / eg - 1.0).abs(),
                            "{name} kt {kt} {basis}: m {} not better than m {m}",
                            m + 1
                        );
                    }
                }
            }
        }
        // The uniform-strain bulk modulus has no tangential part (an isotropic strain moves contacts
        // normally): independent of kt/kn to rounding.
        let ks: Vec<f64> = scene
            .ratios(a)
            .iter()
            .filter_map(|&kt| results.row(&info.name, kt, Method::Uniform, None, Basis::Stress))
            .map(|r| r.k)
            .collect();
        for k in &ks {
            assert!(
                (k / ks[0] - 1.0).abs() < 1e-12,
                "{}: uniform K varies",
                info.name
            );
        }
    }
}

#[test]
fn exact_agrees_with_the_recorded_frozen_dem_probes_like_with_like() {
    let results = &default_report().results;
    let scene = default_scene();
    let mut checked = 0;
    for t in results.truths.iter().filter(|t| t.truth.engine().is_some()) {
        // The default scene must not run a DEM program: every truth is recorded beside its fixture.
        assert_eq!(t.source, "recorded", "{:?}", t.truth);
        let convention = match t.truth {
            Truth::YadeFrozen => Convention::Yade,
            Truth::YadeNoAgr => Convention::MidOverlap,
            _ => continue,
        };
        let assembly = Assembly::read(&scene.assemblies[t.assembly].path).unwrap();
        let mut options = PredictOptions::new(t.kt_kn, Vec::new());
        options.convention = convention;
        let p = predict(&Network::from_assembly(&assembly), &options).unwrap();
        let e = p.get(Method::Exact, None, Basis::Stress).unwrap();
        // The report's model of the probe is this linear problem (solved by CG to 1e-10 relative
        // residual, twice: 1e-8 apart at most).
        let m = t
            .model
            .as_ref()
            .expect("a frozen probe always has its model");
        assert!(!m.solution.prestressed && m.solution.convention == convention);
        assert!(
            (m.solution.k / e.k - 1.0).abs() < 1e-8 && (m.solution.g / e.g - 1.0).abs() < 1e-8,
            "{:?} kt {}: model {} {} vs exact {} {}",
            t.truth,
            t.kt_kn,
            m.solution.k,
            m.solution.g,
            e.k,
            e.g
        );
        // 1e-4: the probes relax to a residual force of 1e-8 of the mean contact force; measured ≤ 2e-8.
        assert!(
            (t.k / e.k - 1.0).abs() < 1e-4 && (t.g / e.g - 1.0).abs() < 1e-4,
            "{} {:?} kt {}: DEM {} {} vs exact {} {}",
            scene.assemblies[t.assembly].name,
            t.truth,
            t.kt_kn,
            t.k,
            t.g,
            e.k,
            e.g
        );
        checked += 1;
    }
    assert!(checked >= 20, "only {checked} frozen probes checked");
}

/// The truth-agreement table: each DEM truth beside its engine's own model. Its physics, checked
/// independently of the report's code: every printed difference is recomputed from the printed moduli,
/// every difference above 1e-5 is flagged in words, and the table covers every DEM truth.
#[test]
fn truth_agreement_snapshot_beside_the_physics() {
    let DefaultReport { results, md, .. } = default_report();
    let table = section(md, "Each DEM truth beside", "## 9.");
    insta::assert_snapshot!("default_scene_truth_agreement", table);

    let rows: Vec<Vec<&str>> = table
        .lines()
        .filter(|l| l.starts_with("| yade-") || l.starts_with("| yade2d-"))
        .map(|l| l.trim_matches('|').split('|').map(str::trim).collect())
        .collect();
    let dem_truths = results.truths.iter().filter(|t| t.truth.engine().is_some());
    assert_eq!(
        rows.len(),
        dem_truths.clone().count(),
        "one row per DEM truth"
    );
    for row in &rows {
        let [_, _, _, model, _, k, mk, dk, g, mg, dg, verdict] = row[..] else {
            panic!("{row:?}");
        };
        // Every DEM truth of the bundled fixtures is recorded with (or solvable to) its engine's model
        // (issue 16: the LIGGGHTS probes were re-run on their own reference networks).
        assert!(
            model != "-" && !verdict.contains("**no model"),
            "{row:?} has no model"
        );
        let num = |x: &str| x.parse::<f64>().unwrap();
        // The printed moduli have 8 decimals (≥ 7 significant digits at R/kn ~ 0.05..0.2): the recomputed
        // difference matches the printed one to 2e-7 absolute, plus its own rounding to 2 digits.
        for (d, t, m) in [(dk, k, mk), (dg, g, mg)] {
            let recomputed = num(t) / num(m) - 1.0;
            assert!(
                (recomputed - num(d)).abs() <= 2e-7 + 0.051 * num(d).abs(),
                "{row:?}: {recomputed:e} vs {d}"
            );
        }
        let over = num(dk).abs() > 1e-5 || num(dg).abs() > 1e-5;
        assert_eq!(verdict.contains("**exceeds 1e-5**"), over, "{row:?}");
        assert_eq!(verdict == "within", !over, "{row:?}");
        // Issue 16's target: each engine's linear model reproduces its probe to 1e-5 relative.
        assert!(!over, "{row:?} exceeds the 1e-5 model agreement");
    }
    // The frozen models are solved again independently in
    // `exact_agrees_with_the_recorded_frozen_dem_probes_like_with_like`.
}

fn tables(dir: &Path) -> Vec<(String, String)> {
    let mut out = Vec::new();
    for name in ["assemblies.csv", "deviations.csv", "truths.csv"] {
        out.push((
            name.to_string(),
            fs::read_to_string(dir.join(name)).unwrap(),
        ));
    }
    let md = fs::read_to_string(dir.join("report.md")).unwrap();
    out.push(("report.md".into(), sections::without_timing(&md)));
    for f in [
        "fig3-shell-size.svg",
        "fig4-coordination.svg",
        "fig5-stiffness-ratio.svg",
    ] {
        out.push((
            f.into(),
            fs::read_to_string(dir.join("figures").join(f)).unwrap(),
        ));
    }
    out
}

#[test]
fn two_fresh_runs_give_byte_identical_tables() {
    let first = &default_report().dir;
    let second = tempfile::tempdir().unwrap();
    report::write(
        &default_scene(),
        second.path(),
        false,
        &lafield::progress::Silent,
        "test",
    )
    .unwrap();
    for ((name, a), (_, b)) in tables(first.path()).iter().zip(tables(second.path())) {
        assert!(*a == b, "{name} differs between two runs");
    }
}

fn small_scene(ratios: &str) -> Scene {
    let text = format!(
        "[[assembly]]\nname = \"fcc\"\npath = \"fcc-2\"\n[[assembly]]\nname = \"sc\"\npath = \"sc-3\"\n\
         [[run]]\nassemblies = [\"fcc\", \"sc\"]\nkt_kn = [{ratios}]\nshells = [1, 2]\n\
         estimators = [\"uniform\", \"exact\", \"laf\"]\ntruths = [\"exact\"]\n"
    );
    Scene::parse(&text, Path::new("small.toml"), &root().join("fixtures")).unwrap()
}

#[test]
fn the_cache_recomputes_only_what_changed() {
    let out = tempfile::tempdir().unwrap();
    let w = report::write(
        &small_scene("0.8"),
        out.path(),
        true,
        &lafield::progress::Silent,
        "t",
    )
    .unwrap();
    assert_eq!((w.computed, w.cached), (8, 0));
    let before = fs::read_to_string(out.path().join("deviations.csv")).unwrap();
    let w = report::write(
        &small_scene("0.8"),
        out.path(),
        true,
        &lafield::progress::Silent,
        "t",
    )
    .unwrap();
    assert_eq!((w.computed, w.cached), (0, 8));
    assert_eq!(
        before,
        fs::read_to_string(out.path().join("deviations.csv")).unwrap()
    );
    // One kt/kn more: only its 2 × 4 jobs are computed.
    let w = report::write(
        &small_scene("0.8, 0.3"),
        out.path(),
        true,
        &lafield::progress::Silent,
        "t",
    )
    .unwrap();
    assert_eq!((w.computed, w.cached), (8, 8));
    // A corrupt entry is recomputed, not used.
    let cache = out.path().join("cache");
    // The first entry (not an entry's `.NAME.lock` beside it).
    let entry = fs::read_dir(&cache)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .find(|p| p.extension().is_some_and(|x| x == "json"))
        .unwrap();
    let text = fs::read_to_string(&entry).unwrap();
    fs::write(&entry, text.replacen("\"k\": ", "\"k\": 1", 1)).unwrap();
    let w = report::write(
        &small_scene("0.8, 0.3"),
        out.path(),
        true,
        &lafield::progress::Silent,
        "t",
    )
    .unwrap();
    assert_eq!((w.computed, w.cached), (1, 15));
}

#[test]
fn a_bad_scene_is_refused_before_any_work_naming_the_line() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("bad.toml");
    let out = dir.path().join("out");
    let fixtures = root().join("fixtures");
    for (body, line, what) in [
        (
            "[[run]]\nassemblies = [\"fcc\", \"nope\"]\nkt_kn = [0.8]\nestimators = [\"uniform\"]\n",
            5,
            "unknown assembly `nope`",
        ),
        (
            "[[run]]\nassemblies = [\"fcc\"]\nkt_kn = [0.8]\nestimators = [\"uniform\", \"fem\"]\n",
            7,
            "fem",
        ),
        (
            "[[run]]\nassemblies = [\"fcc\"]\nkt_kn = [0.8]\nestimators = [\"uniform\"]\ntruths = [\"abaqus-frozen\"]\n",
            8,
            "abaqus-frozen",
        ),
        (
            "[[assembly]]\nname = \"g\"\npath = \"new\"\ngenerate = { engine = \"lammps\", particles = 10, pressure = 1e-3 }\n[[run]]\nassemblies = [\"fcc\"]\nkt_kn = [0.8]\nestimators = [\"uniform\"]\n",
            7,
            "lammps",
        ),
    ] {
        fs::write(
            &scene,
            format!(
                "[[assembly]]\nname = \"fcc\"\npath = \"{}\"\n{body}",
                fixtures.join("fcc-2").display()
            ),
        )
        .unwrap();
        let o = bin()
            .args(["report", "--scene"])
            .arg(&scene)
            .arg("--out")
            .arg(&out)
            .env("RUST_BACKTRACE", "0")
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success());
        assert!(err.contains(&format!("bad.toml:{line}:")), "{err}");
        assert!(err.contains(what), "{err}");
        assert!(!err.contains("panicked"), "{err}");
        assert!(!out.exists(), "work was done before the refusal");
    }
}

#[test]
fn fluctuations_snapshot_beside_the_physics() {
    use lafield::model::fluctuation::Probe;
    use lafield::report::fluctuations;
    let DefaultReport { results, md, .. } = default_report();
    let scene = default_scene();
    insta::assert_snapshot!(
        "default_scene_fluctuations",
        section(md, fluctuations::HEADING, "\n## ")
    );
    // One record per assembly at the coordination figure's kt/kn (the 2D packings have none there: they
    // run at the paper's 2D kt/kn), every order of the scene's LAF jobs.
    assert_eq!(
        results.fluctuations.len(),
        fluctuations::targets(&scene).len()
    );
    assert_eq!(
        fluctuations::targets(&scene).len(),
        results
            .assemblies
            .iter()
            .filter(|a| a.statistics.dimension == lafield::io::assembly::Dimension::Three)
            .count(),
        "every 3D assembly, no 2D one"
    );
    for r in &results.fluctuations {
        let lattice = r.assembly == "sc-3" || r.assembly == "fcc-2";
        for p in &r.probes {
            // A perfect lattice has no fluctuation under these probes (every particle is a centre of
            // symmetry); every disordered packing has some.
            if lattice {
                assert!(
                    p.rms_displacement < fluctuations::ZERO_FIELD,
                    "{} {:?}",
                    r.assembly,
                    p.probe
                );
                assert!(p.laf.iter().all(|c| c.displacement.is_none()));
            } else {
                assert!(
                    p.rms_displacement > 1e-4 && p.rms_rotation > 0.0,
                    "{}",
                    r.assembly
                );
            }
            for c in &p.laf {
                for x in [c.displacement, c.rotation].into_iter().flatten() {
                    assert!((-1.0..=1.0).contains(&x), "{} m {}: {x}", r.assembly, c.m);
                }
            }
            // On the paper-like packings the LAF field approaches the exact one as m grows.
            if r.assembly.starts_with("yade-") {
                let u: Vec<f64> = p.laf.iter().map(|c| c.displacement.unwrap()).collect();
                assert!(
                    u.windows(2).all(|w| w[1] > w[0]),
                    "{} {:?}: {u:?}",
                    r.assembly,
                    p.probe
                );
                assert!(u[0] > 0.0 && *u.last().unwrap() < 1.0);
            }
        }
    }
    // The section's trend statement is what the numbers say: recomputed here from the records.
    let (_, _, chosen) = scene.figures.coordination.as_ref().unwrap();
    let points = fluctuations::rms_points(
        &results.fluctuations,
        &results.assemblies,
        chosen,
        Probe::PureShear,
        lafield::model::fluctuation::Part::Displacement,
    );
    let decreasing = points.windows(2).all(|w| w[1].2 < w[0].2);
    let line = md
        .lines()
        .find(|l| l.starts_with("- rms |u′| / R̄, pure-shear"))
        .expect("the trend line");
    assert_eq!(
        line.contains("): strictly decreasing with Z"),
        decreasing,
        "{line}"
    );

    // The exact record of one packing equals a direct computation from predict's own field.
    let a = results
        .assemblies
        .iter()
        .position(|i| i.name == "jammed-z6-500")
        .unwrap();
    let net = Network::from_assembly(&Assembly::read(&scene.assemblies[a].path).unwrap());
    let (_, fields) = lafield::estimate::predict::predict_with_fields(
        &net,
        &PredictOptions::new(0.8, vec![1, 2, 3]),
        &lafield::progress::Silent,
    )
    .unwrap();
    let laf: Vec<(usize, &lafield::model::field::Field)> =
        fields.laf.iter().map(|(m, f)| (*m, f)).collect();
    let direct = fluctuations::record(
        "jammed-z6-500",
        0.8,
        net.mean_radius(),
        fields.exact.as_ref().unwrap(),
        &laf,
    );
    let got = results
        .fluctuations
        .iter()
        .find(|r| r.assembly == "jammed-z6-500")
        .unwrap();
    // 1e-9 relative: the same solves; only the CG's summation order could differ between two runs.
    let near = |a: f64, b: f64| (a - b).abs() <= 1e-9 * b.abs();
    for (g, d) in got.probes.iter().zip(&direct.probes) {
        assert!(
            near(g.rms_displacement, d.rms_displacement) && near(g.rms_rotation, d.rms_rotation)
        );
        for (x, y) in g.laf.iter().zip(&d.laf) {
            assert_eq!(x.m, y.m);
            assert!(near(x.displacement.unwrap(), y.displacement.unwrap()));
            assert!(near(x.rotation.unwrap(), y.rotation.unwrap()));
        }
    }
}

/// Section 6, two and three dimensions: a snapshot of its tables beside the physics. The 2D packings are
/// frictional YADE disks: their truths agree with the 2D exact solution (checked in
/// `exact_agrees_with_the_recorded_frozen_dem_probes_like_with_like`), LAF improves with every m on them,
/// the pair is the 2D packing nearest Z = 4.08 and the 3D one nearest its RI (recomputed here from the
/// statistics), and the claim's verdict is the comparison of the printed ratios.
#[test]
fn two_and_three_dimensions_snapshot_beside_the_physics() {
    use lafield::io::assembly::Dimension;
    use lafield::report::two_d;
    let DefaultReport { results, md, .. } = default_report();
    let text = section(md, "## 6. Two and three dimensions", "## 7.");
    insta::assert_snapshot!("default_scene_two_and_three_dimensions", text);
    let planar: Vec<usize> = (0..results.assemblies.len())
        .filter(|&a| results.assemblies[a].statistics.dimension == Dimension::Two)
        .collect();
    assert_eq!(planar.len(), 5);
    for &a in &planar {
        let info = &results.assemblies[a];
        results
            .truth(a, 0.75, Truth::YadeFrozen)
            .expect("every 2D fixture has its recorded frozen probe");
        let exact = results
            .truth(a, 0.75, Truth::Exact)
            .expect("every 2D fixture has its exact solution");
        let modulus = |r: &lafield::report::compute::Row, g: bool| if g { r.g } else { r.k };
        // The energy-based LAF field is kinematically admissible: its K and G are at or above the exact
        // solution's at every m (relative slack 1e-9: the CG residual is 1e-10).
        // It need not improve with m: on the loosest packing (Z = 3.34, near 2D isostaticity) energy K
        // goes +17.9, +19.4, +23.3, +19.8 % and energy G +154, +199, +173, +168 % at m = 1..4, while the
        // stress-based estimate converges (K +16.0 → +2.4 %, G +142 → +25 %). So the convergence asserted
        // is the stress-based one's: m = 4 closer to the exact solution than m = 1.
        for g in [false, true] {
            let lo = if g { exact.g } else { exact.k };
            let at = |m: usize, basis: Basis| {
                modulus(
                    results
                        .row(&info.name, 0.75, Method::Laf, Some(m), basis)
                        .unwrap(),
                    g,
                )
            };
            for m in 1..=4 {
                let x = at(m, Basis::Energy);
                assert!(
                    x >= lo * (1.0 - 1e-9),
                    "{} m {m} {}: {x} below the exact {lo}",
                    info.name,
                    if g { "G" } else { "K" }
                );
            }
            assert!(
                (at(4, Basis::Stress) - lo).abs() < (at(1, Basis::Stress) - lo).abs(),
                "{} {}: stress-based m = 4 not closer than m = 1",
                info.name,
                if g { "G" } else { "K" }
            );
        }
    }
    // The pair: 2D nearest 4.08, 3D nearest its RI = Z/3 (RI₃D = Z/4).
    let z = |a: usize| results.assemblies[a].statistics.z;
    let two = *planar
        .iter()
        .min_by(|&&x, &&y| (z(x) - 4.08).abs().total_cmp(&(z(y) - 4.08).abs()))
        .unwrap();
    let pair = two_d::pair(results).unwrap();
    assert_eq!(pair.two, two);
    assert_eq!(results.assemblies[two].name, "yade2d-p2.4e-2-2000");
    let three = pair.three.unwrap();
    assert_eq!(
        results.assemblies[three].statistics.dimension,
        Dimension::Three
    );
    let ri = z(two) / 3.0;
    for a in 0..results.assemblies.len() {
        if results.assemblies[a].statistics.dimension == Dimension::Three
            && results
                .row(
                    &results.assemblies[a].name,
                    0.8,
                    Method::Laf,
                    Some(3),
                    Basis::Stress,
                )
                .is_some()
            && results.truth(a, 0.8, Truth::Exact).is_some()
        {
            assert!((z(three) / 4.0 - ri).abs() <= (z(a) / 4.0 - ri).abs() + 1e-12);
        }
    }
    // The claim's verdict is the comparison of the two ratios |m = 3| / |m = 1| of G, stress-based.
    let ratio = |a: usize| {
        let d = two_d::g_deviations(results, a).unwrap();
        d[2].abs() / d[0].abs()
    };
    let faster = ratio(three) < ratio(two);
    let claim = md
        .lines()
        .find(|l| l.contains("The 3D field converges faster in m"))
        .expect("the claim's row");
    assert!(claim.contains("at equal redundancy index"), "{claim}");
    assert_eq!(claim.ends_with("| **held** |"), faster, "{claim}");
    // The figure against RI is drawn from both dimensions.
    assert!(text.contains("fig6-dimensions.svg"), "{text}");
}
