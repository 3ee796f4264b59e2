//! Shared helpers of the integration tests: the repository's fixtures (read, or copied to a scratch
//! directory), the built binary, the default scene's report (computed once for every test that reads it),
//! and comparisons of predictions and networks.
#![allow(dead_code)]

pub mod faults;

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::OnceLock;

use lafield::estimate::predict::{PredictOptions, Prediction, predict};
use lafield::io::assembly::Assembly;
use lafield::io::import::{Format, Request};
use lafield::model::network::Network;
use lafield::report::scene::Scene;
use lafield::report::{self, Results, RunOptions};

/// The repository.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A bundled fixture's directory by name.
pub fn fixture_dir(name: &str) -> PathBuf {
    root().join("fixtures").join(name)
}

/// A bundled fixture by name.
pub fn fixture(name: &str) -> Assembly {
    Assembly::read(&fixture_dir(name)).unwrap_or_else(|e| panic!("fixture {name}: {e}"))
}

/// Copies a fixture's three files (and its recorded probes, if `probes`) to `to`.
pub fn copy_fixture(name: &str, to: &Path, probes: bool) {
    let from = fixture_dir(name);
    fs::create_dir_all(to).unwrap();
    for f in ["particles.csv", "contacts.csv", "meta.json"] {
        fs::copy(from.join(f), to.join(f)).unwrap();
    }
    if probes && from.join("probes").is_dir() {
        fs::create_dir_all(to.join("probes")).unwrap();
        for e in fs::read_dir(from.join("probes")).unwrap().flatten() {
            if e.path().is_file() {
                fs::copy(e.path(), to.join("probes").join(e.file_name())).unwrap();
            }
        }
    }
}

/// The built binary.
pub fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_lafield-validate"))
}

/// Starts the binary with `args`, output captured, with `TMPDIR` set to `tmp` so that work directories of
/// killed runs can be counted.
pub fn spawn(tmp: &Path, args: &[&str]) -> Child {
    bin()
        .env("TMPDIR", tmp)
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the built binary starts")
}

/// A JSON output without its timings (`seconds` differ between runs); `None` if it does not parse (a
/// partial file).
pub fn without_seconds(bytes: &[u8]) -> Option<serde_json::Value> {
    fn strip(v: &mut serde_json::Value) {
        match v {
            serde_json::Value::Object(m) => {
                m.remove("seconds");
                m.values_mut().for_each(strip);
            }
            serde_json::Value::Array(a) => a.iter_mut().for_each(strip),
            _ => {}
        }
    }
    let mut v: serde_json::Value = serde_json::from_slice(bytes).ok()?;
    strip(&mut v);
    Some(v)
}

/// An import of `source` (format `format`) into `out`, every option at its default.
pub fn import_request(format: Format, source: &Path, out: &Path) -> Request {
    Request {
        format,
        source: source.to_path_buf(),
        contacts: None,
        contact_keywords: Vec::new(),
        box_from: None,
        frame: None,
        max_gap: None,
        out: out.to_path_buf(),
        command: "test".into(),
    }
}

/// The bundled default scene.
pub fn default_scene() -> Scene {
    Scene::bundled_default(&root()).expect("the bundled scene is valid")
}

/// The default scene's report: its directory, results and `report.md`.
pub struct DefaultReport {
    pub dir: tempfile::TempDir,
    pub results: Results,
    pub md: String,
}

/// The default scene's report, written once (fresh, no cache) for every test that reads it.
pub fn default_report() -> &'static DefaultReport {
    static RUN: OnceLock<DefaultReport> = OnceLock::new();
    RUN.get_or_init(|| {
        let scene = default_scene();
        let dir = tempfile::tempdir().unwrap();
        let results = report::compute::run(
            &scene,
            &RunOptions {
                cache: None,
                progress: &lafield::progress::Silent,
            },
        )
        .expect("the default scene runs");
        report::render(&scene, &results, dir.path(), "test").expect("report");
        let md = fs::read_to_string(dir.path().join("report.md")).unwrap();
        DefaultReport { dir, results, md }
    })
}

/// The part of `md` from the heading `start` up to `end` (or the end).
pub fn section<'a>(md: &'a str, start: &str, end: &str) -> &'a str {
    let a = md
        .find(start)
        .unwrap_or_else(|| panic!("no section {start}"));
    let b = md[a..].find(end).map_or(md.len(), |b| a + b);
    &md[a..b]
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

/// Asserts that two networks of [`network`] have the same pairs and branch vectors, to `tol` absolute.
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
