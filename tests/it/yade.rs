//! YADE for real (feature `external-dem`): packings generated end to end, frozen probes against the exact
//! solution under YADE's own kinematics, the cache, and every failure a clear error with nothing left
//! half-written.
#![cfg(feature = "external-dem")]

use std::path::Path;

use lafield::dem::yade::{GenerateParams, Yade};
use lafield::dem::{self, DemError, Engine, Paths, ProbeRequest};
use lafield::estimate::method::{Basis, Method};
use lafield::io::assembly::{Assembly, Dimension};
use lafield::model::contact::Convention;
use lafield::model::network;

use crate::common::{fixture_dir, root};

fn generate(dir: &Path, pressure: f64, seed: u64) -> Assembly {
    let params = GenerateParams {
        particles: 500,
        pressure,
        friction: 0.3,
        kt_kn: 0.8,
        seed,
        kn: 1e5,
        max_seconds: 600.0,
        dimension: Dimension::Three,
    };
    Yade::default()
        .generate(&params, dir, &lafield::progress::Silent)
        .expect("YADE generation")
}

fn request(kt_kn: f64, strain: f64, agr: bool) -> ProbeRequest {
    let options = dem::EngineOptions {
        avoid_granular_ratcheting: Some(agr),
        ..Default::default()
    };
    ProbeRequest {
        kt_kn,
        strain,
        paths: Paths::KG,
        tolerance: 1e-8,
        max_steps: 200_000,
        central: true,
        options,
        auto_strain: None,
    }
}

/// Probe vs exact under the engine's convention: both solve the same linear problem, so they must agree
/// to the probe's precision (relaxation to 1e-8, central differences): 1e-4 is the harness's demand.
fn assert_agrees(dir: &Path, kt_kn: f64, agr: bool) -> (f64, f64) {
    let engine = Yade::default();
    let req = request(kt_kn, 1e-6, agr);
    let (result, _) = dem::probe(&engine, dir, &req).expect("probe");
    let exact = dem::compare_with_exact(dir, &result, engine.convention(&req)).unwrap();
    let matched = exact.last().unwrap();
    assert_eq!(
        matched.convention,
        if agr {
            Convention::Yade
        } else {
            Convention::MidOverlap
        }
    );
    let (dk, dg) = (result.k / matched.k - 1.0, result.g / matched.g - 1.0);
    assert!(
        dk.abs() < 1e-4 && dg.abs() < 1e-4,
        "kt/kn {kt_kn}: YADE vs exact {dk:e}, {dg:e}"
    );
    // The paper's convention differs by O(δ/R): measurable, and larger for G.
    let paper = &exact[0];
    (result.k / paper.k - 1.0, result.g / paper.g - 1.0)
}

#[test]
fn generated_packings_are_sane_and_probes_match_the_exact_solution() {
    let root = tempfile::tempdir().unwrap();
    let mut effects = Vec::new();
    for (pressure, seed) in [(0.9e-3, 3), (14e-3, 4)] {
        let dir = root.path().join(format!("p{pressure}"));
        let a = generate(&dir, pressure, seed);
        let s = network::statistics(&a);
        assert!(s.z > 4.0 && s.z < 7.0, "Z = {}", s.z);
        assert!(
            s.solid_fraction_all > 0.5 && s.solid_fraction_all < 0.7,
            "phi = {}",
            s.solid_fraction_all
        );
        assert!(
            a.contact_extra.names.iter().any(|n| n == "fx"),
            "equilibrium forces are exported"
        );
        let prov = &a.meta["provenance"];
        let measured = prov["pressure_measured"].as_f64().unwrap();
        assert!(
            (measured / pressure - 1.0).abs() < 1e-2,
            "pressure {measured} for {pressure}"
        );
        for kt in [0.2, 0.8] {
            effects.push((pressure, assert_agrees(&dir, kt, true)));
        }
    }
    // The AGR convention effect grows with the overlaps, i.e. with the pressure.
    let g_low = effects[1].1.1;
    let g_high = effects[3].1.1;
    assert!(
        g_high > g_low && g_high > 1e-3,
        "G convention effect {g_low:e} → {g_high:e}"
    );

    let dir = root.path().join("p0.014");
    assert_agrees(&dir, 0.8, false);

    // Strain independence from 1e-7 to 1e-4 (central differences leave O(e²)).
    let engine = Yade::default();
    let (small, _) = dem::probe(&engine, &dir, &request(0.8, 1e-7, true)).unwrap();
    let (large, _) = dem::probe(&engine, &dir, &request(0.8, 1e-4, true)).unwrap();
    assert!((small.k / large.k - 1.0).abs() < 1e-5 && (small.g / large.g - 1.0).abs() < 1e-5);

    // The cache answers the second time, with YADE's version recorded.
    let (again, cached) = dem::probe(&engine, &dir, &request(0.8, 1e-7, true)).unwrap();
    assert!(cached && again.k == small.k && again.engine_version.contains("20"));
}

#[test]
fn failures_are_clear_and_leave_nothing_behind() {
    let root = tempfile::tempdir().unwrap();
    // A generation that cannot finish in its budget leaves no assembly directory.
    let out = root.path().join("never");
    let params = GenerateParams {
        particles: 500,
        pressure: 7e-3,
        friction: 0.3,
        kt_kn: 0.8,
        seed: 1,
        kn: 1e5,
        max_seconds: 0.5,
        dimension: Dimension::Three,
    };
    let err = Yade::default()
        .generate(&params, &out, &lafield::progress::Silent)
        .unwrap_err();
    assert!(matches!(err, DemError::Failed { .. }), "{err}");
    assert!(err.to_string().contains("generate.py: error"), "{err}");
    assert!(!out.exists());

    let dir = root.path().join("a");
    generate(&dir, 7e-3, 9);
    let engine = Yade::default();
    // No equilibrium within the step budget: an error, and no cache entry.
    let mut req = request(0.8, 1e-6, true);
    req.max_steps = 20;
    let err = dem::probe(&engine, &dir, &req).unwrap_err().to_string();
    assert!(
        err.contains("yade failed") && err.contains("probe.py: error"),
        "{err}"
    );
    // The entry's lock file (io::lock, hidden) may exist; no result may.
    assert!(
        !dir.join("probes").exists()
            || std::fs::read_dir(dir.join("probes"))
                .unwrap()
                .filter_map(Result::ok)
                .all(|e| e.file_name().to_string_lossy().starts_with('.'))
    );
    // A crash of the script (a parameter it rejects) shows the tail of its log.
    let mut req = request(0.8, 1e-6, true);
    req.options.set("no_such_option", 1.0).unwrap();
    let err = dem::probe(&engine, &dir, &req).unwrap_err().to_string();
    assert!(err.contains("no_such_option"), "{err}");
    // YADE missing: the message names the package.
    let missing = Yade {
        program: "yade-not-installed-here".into(),
    };
    let err = dem::probe(&missing, &dir, &request(0.8, 1e-6, true))
        .unwrap_err()
        .to_string();
    assert!(err.contains("apt-get install -y yade"), "{err}");
}

#[test]
fn bench_measures_exact_against_a_live_yade_probe_in_one_run() {
    let dir = fixture_dir("yade-p7e-3-500");
    let rows = lafield::studies::bench::against_yade(&dir, 0.8).expect("exact and probe");
    let (exact, probe) = (&rows[0], &rows[1]);
    assert_eq!(
        (exact.estimator.to_string(), probe.estimator.to_string()),
        ("exact-yade".to_string(), "yade-probe".to_string())
    );
    // Same linear problem (YADE's convention): the probe agrees to its relaxation tolerance.
    assert!(
        probe.dev_k.unwrap().abs() < 1e-4 && probe.dev_g.unwrap().abs() < 1e-4,
        "{rows:?}"
    );
    // A live run (private copy, empty cache): it took YADE steps and time.
    assert!(probe.work.ends_with("steps") && probe.wall_seconds > 0.0 && probe.cpu_seconds > 0.0);
}

#[test]
fn a_live_scene_runs_yade_now_and_leaves_the_recorded_probes_alone() {
    use lafield::report::scene::{Scene, Truth};
    use lafield::report::{RunOptions, compute};
    let fixtures = root().join("fixtures");
    let text = "dem = \"live\"\n[[assembly]]\nname = \"y\"\npath = \"yade-p7e-3-500\"\n\
                [[run]]\nassemblies = [\"y\"]\nkt_kn = [0.8]\nestimators = [\"exact\"]\n\
                truths = [\"exact\", \"yade-frozen\"]\n";
    let scene = Scene::parse(text, Path::new("live.toml"), &fixtures).unwrap();
    let before = fixtures.join("yade-p7e-3-500/probes").exists();
    let results = compute::run(
        &scene,
        &RunOptions {
            cache: None,
            progress: &lafield::progress::Silent,
        },
    )
    .unwrap();
    let t = results.truth(0, 0.8, Truth::YadeFrozen).unwrap();
    assert_eq!(t.source, "live");
    assert!(t.producer.starts_with("yade"));
    // Exact under YADE's convention answers the probe's problem (1e-4: the relaxation tolerance).
    let a = Assembly::read(&fixtures.join("yade-p7e-3-500")).unwrap();
    let mut options = lafield::estimate::predict::PredictOptions::new(0.8, Vec::new());
    options.convention = Convention::Yade;
    let p = lafield::estimate::predict::predict(
        &lafield::model::network::Network::from_assembly(&a),
        &options,
    )
    .unwrap();
    let e = p.get(Method::Exact, None, Basis::Stress).unwrap();
    assert!((t.k / e.k - 1.0).abs() < 1e-4 && (t.g / e.g - 1.0).abs() < 1e-4);
    assert_eq!(fixtures.join("yade-p7e-3-500/probes").exists(), before);
}

/// 2D end to end: YADE compresses frictional bidisperse disks (spheres held in the plane by blockedDOFs
/// 'zXY'), writes the 2D format, and its frozen probe of them (the same blocked dofs) answers the 2D exact
/// solution under YADE's convention: both solve one linear problem, so they agree to the relaxation's
/// precision (residual 1e-8, central differences): the 1e-5.
#[test]
fn planar_packings_are_generated_and_probed_against_the_2d_exact_solution() {
    let root = tempfile::tempdir().unwrap();
    let dir = root.path().join("disks");
    let pressure = 2e-2;
    let params = GenerateParams {
        particles: 300,
        pressure,
        friction: 0.3,
        kt_kn: 0.75,
        seed: 5,
        kn: 1e5,
        max_seconds: 900.0,
        dimension: Dimension::Two,
    };
    let a = Yade::default()
        .generate(&params, &dir, &lafield::progress::Silent)
        .expect("YADE 2D generation");
    assert_eq!(a.dimension(), Dimension::Two);
    let text = std::fs::read_to_string(dir.join("particles.csv")).unwrap();
    assert!(text.starts_with("id,x,y,radius\n"), "{}", &text[..40]);
    let contacts = std::fs::read_to_string(dir.join("contacts.csv")).unwrap();
    assert!(contacts.starts_with("p,q,sx,sy,fx,fy,overlap\n"));
    // the script checks its own pressure to 10 × its tolerance 1e-3; a 2D stress read as 3D would be
    // off by the z period (≈ 7)
    let measured = a.meta["provenance"]["pressure_measured"].as_f64().unwrap();
    assert!((measured / pressure - 1.0).abs() < 1e-2, "{measured}");
    let radii: std::collections::BTreeSet<u64> =
        a.particles.iter().map(|p| p.radius.to_bits()).collect();
    assert_eq!(radii.len(), 2, "bidisperse");
    let s = network::statistics(&a);
    // frictional disks at p/kn = 2e-2: between isostatic (3) and the frictionless 4; 500-disk runs at
    // 1e-2 and 3e-2 gave 3.85 and 4.16
    assert!(s.z > 3.5 && s.z < 4.5, "Z {}", s.z);
    assert!(
        s.rattlers < a.particles.len() / 5,
        "{} rattlers",
        s.rattlers
    );

    let engine = Yade::default();
    let req = request(0.75, 1e-6, true);
    let (result, cached) = dem::probe(&engine, &dir, &req).expect("2D probe");
    assert!(!cached);
    let exact = dem::compare_with_exact(&dir, &result, engine.convention(&req)).unwrap();
    let matched = exact.last().unwrap();
    assert_eq!(matched.convention, Convention::Yade);
    let (dk, dg) = (result.k / matched.k - 1.0, result.g / matched.g - 1.0);
    assert!(
        dk.abs() < 1e-5 && dg.abs() < 1e-5,
        "YADE 2D vs exact {dk:e}, {dg:e}"
    );
    // Without AGR YADE's frozen kinematics are the mid-overlap convention's, in 2D too.
    let no_agr = request(0.75, 1e-6, false);
    let (plain, _) = dem::probe(&engine, &dir, &no_agr).expect("2D probe without AGR");
    let exact = dem::compare_with_exact(&dir, &plain, engine.convention(&no_agr)).unwrap();
    let mid = exact.last().unwrap();
    assert_eq!(mid.convention, Convention::MidOverlap);
    let (dk, dg) = (plain.k / mid.k - 1.0, plain.g / mid.g - 1.0);
    assert!(dk.abs() < 1e-5 && dg.abs() < 1e-5, "no AGR: {dk:e}, {dg:e}");
    let model = result
        .model
        .as_ref()
        .expect("the engine's model is solved with the probe");
    assert!((model.k / result.k - 1.0).abs() < 1e-5 && (model.g / result.g - 1.0).abs() < 1e-5);
    // Dimensionless by 1/kn (not R̄/kn): the 2D uniform bound K/kn = φZ/2π holds above the truth.
    let p = lafield::estimate::predict::predict(
        &network::Network::from_assembly(&a),
        &lafield::estimate::predict::PredictOptions::new(0.75, vec![]),
    )
    .unwrap();
    let uniform = p.get(Method::Uniform, None, Basis::Stress).unwrap();
    assert!(
        uniform.k > result.k && uniform.g > result.g,
        "uniform above DEM"
    );
    assert!(
        result.k > 0.5 * uniform.k,
        "same scale: {} vs {}",
        result.k,
        uniform.k
    );
}
