//! The cost-over-N panel (issue 15, item 5) on small genuine packings that the scene makes with `synth`:
//! its rows, its figure and its section, with the physics of each row asserted.

use std::fs;
use std::path::Path;

use lafield::estimate::method::{Basis, Method};
use lafield::io::assembly::Assembly;
use lafield::report::scale;
use lafield::report::scene::{JobKind, Scene, Truth};
use lafield::report::{self, RunOptions, compute};

use crate::common::root;

/// The scale scene's recipe (FIRE, phi 0.645, seed 11, force tolerance 1e-3, 4,000 steps) at 500, 1,000
/// and 2,000 spheres, declared out of order so that the rows' ordering by N is tested.
fn scene_text() -> String {
    let mut text = String::from("title = \"scale test\"\ndem = \"recorded\"\n");
    for n in [1000, 500, 2000] {
        text.push_str(&format!(
            "[[assembly]]\nname = \"j{n}\"\npath = \"j{n}\"\n\
             synth = {{ particles = {n}, phi = 0.645, seed = 11, force_tolerance = 1e-3, max_steps = 4000 }}\n"
        ));
    }
    text.push_str(
        "[[run]]\nassemblies = [\"j1000\", \"j500\", \"j2000\"]\nkt_kn = [0.8]\nshells = [2, 3, 4]\n\
         estimators = [\"exact\", \"laf\"]\ntruths = [\"exact\"]\n\
         [figures.speed_scale]\nassemblies = [\"j1000\", \"j500\", \"j2000\"]\nkt_kn = 0.8\n",
    );
    text
}

#[test]
fn the_cost_over_n_panel_shows_exact_against_laf_at_each_size() {
    let dir = tempfile::tempdir().unwrap();
    let scene = Scene::parse(&scene_text(), Path::new("scale.toml"), dir.path()).unwrap();
    let (kt, chosen) = scene.figures.speed_scale.clone().unwrap();
    assert_eq!(kt, 0.8);
    let results = compute::run(
        &scene,
        &RunOptions {
            cache: None,
            progress: &lafield::progress::Silent,
        },
    )
    .unwrap();
    // The scene made its packings with synth, recording the command that remakes each.
    for n in [500, 1000, 2000] {
        let a = Assembly::read(&dir.path().join(format!("j{n}"))).unwrap();
        assert_eq!(a.particles.len(), n);
        let command = a.meta["provenance"]["command"].as_str().unwrap();
        assert!(
            command.starts_with(&format!(
                "lafield-validate synth --kind jammed --particles {n} --phi 0.645 --seed 11"
            )),
            "{command}"
        );
        let steps = a.meta["provenance"]["details"]["steps"].as_u64().unwrap();
        assert!((1..=4000).contains(&steps), "{steps}");
    }
    let rows = scale::rows(&results, kt, &chosen);
    // Three sizes × (exact, LAF m = 2, 3, 4), ascending N whatever the declared order.
    assert_eq!(rows.len(), 12, "{rows:#?}");
    let sizes: Vec<usize> = rows.iter().step_by(4).map(|r| r.particles).collect();
    assert!(sizes.windows(2).all(|w| w[0] < w[1]), "{sizes:?}");
    for (chunk, n) in rows.chunks(4).zip([500, 1000, 2000]) {
        // Rattlers out: a few percent of a FIRE packing at phi 0.645.
        assert!(
            chunk[0].particles <= n && chunk[0].particles * 100 >= 95 * n,
            "{chunk:#?}"
        );
        assert_eq!(
            chunk.iter().map(|r| r.job).collect::<Vec<_>>(),
            [
                JobKind::Exact,
                JobKind::Laf(2),
                JobKind::Laf(3),
                JobKind::Laf(4)
            ]
        );
        for r in chunk {
            // CPU time comes in clock ticks (10 ms): a fast LAF job may show 0.
            assert!(r.wall_seconds > 0.0 && r.cpu_seconds >= 0.0, "{r:?}");
            assert!(r.peak_rss_mib > 0.0, "{r:?}");
            // Frictionless FIRE packings above isostaticity.
            assert!(r.z > 6.0 && r.z < 7.5, "{r:?}");
        }
        // Exact is its own truth: deviation 0 (both are the one solve's moduli).
        let exact = &chunk[0];
        assert_eq!((exact.dk, exact.dg), (Some(0.0), Some(0.0)), "{exact:?}");
        assert!(exact.iterations.is_some_and(|i| i > 0), "{exact:?}");
        // The local field converges to the exact answer as its shells grow. The stress-based estimate may
        // cross it (at 500 spheres |dG| = 2.9, 0.36, 0.49 % for m = 2, 3, 4: m = 4 lies below exact, as at
        // 30k in reports/bench/README.md), so each order beyond 2 is asserted closer than m = 2, not
        // closer than the one before.
        let dg: Vec<f64> = chunk[1..].iter().map(|r| r.dg.unwrap().abs()).collect();
        assert!(dg[0] > 0.0, "{dg:?}");
        assert!(dg[1] < dg[0] && dg[2] < dg[0], "n {n}: |dG| = {dg:?}");
    }
    // The energy-based estimate bounds the exact moduli from above at every m (slack 1e-9: the CG
    // residual target 1e-10 relative, with margin).
    for j in results
        .jobs
        .iter()
        .filter(|j| matches!(j.kind, JobKind::Laf(_)))
    {
        let a = results
            .assemblies
            .iter()
            .position(|a| a.name == j.assembly)
            .unwrap();
        let t = results.truth(a, kt, Truth::Exact).unwrap();
        let e = j.rows.iter().find(|r| r.basis == Basis::Energy).unwrap();
        assert!(
            e.k >= t.k * (1.0 - 1e-9) && e.g >= t.g * (1.0 - 1e-9),
            "{} {}: energy-based ({}, {}) below exact ({}, {})",
            j.assembly,
            j.kind,
            e.k,
            e.g,
            t.k,
            t.g
        );
    }
    // The figure: one time line per estimator, each LAF line labelled with its deviation.
    let svg = scale::figure(&results, kt, &chosen).unwrap();
    for name in [
        "exact",
        "LAF m = 2 (|dG|",
        "LAF m = 4 (|dG|",
        "network particles N",
    ] {
        assert!(svg.contains(name), "{name} missing from the figure");
    }
    // The report draws it and gives its section, inside the timing block (its numbers are timings).
    let out = dir.path().join("report");
    let (markdown, files) = report::render(&scene, &results, &out, "test").unwrap();
    assert!(files.iter().any(|f| f.ends_with("figures/scale-cost.svg")));
    let text = fs::read_to_string(markdown).unwrap();
    let at = text.find(scale::HEADING).unwrap();
    assert!(text[at..].contains("![cost over N](figures/scale-cost.svg)"));
    assert!(text[at..].contains("| wall s | / exact |"));
    assert!(!report::sections::without_timing(&text).contains("| wall s | / exact |"));
    // No job of another method slipped in.
    assert!(results.jobs.iter().all(|j| {
        j.rows
            .iter()
            .all(|r| matches!(r.method, Method::Exact | Method::Laf))
    }));
}

#[test]
fn the_default_scene_has_no_scale_panel() {
    // So its outputs stay as they were: the panel appears only where a scene asks for it.
    let scene = Scene::bundled_default(&root()).unwrap();
    assert!(scene.figures.speed_scale.is_none());
    let scale = Scene::read(&root().join("scenes/scale.toml")).unwrap();
    let (_, chosen) = scale.figures.speed_scale.unwrap();
    assert_eq!(chosen.len(), 3);
    let thinned = Scene::read(&root().join("scenes/scale-z5.5.toml")).unwrap();
    assert!(
        thinned
            .assemblies
            .iter()
            .all(|a| a.synth.as_ref().is_some_and(|s| s.thin_z == Some(5.5)))
    );
}
