//! LIGGGHTS for real (feature `external-dem`): the contact model's stiffness on two particles, and a
//! prestressed probe of a ~500-sphere fixture against the prestressed exact solution.
#![cfg(feature = "external-dem")]

use std::fs;
use std::process::Command;

use lafield::dem::liggghts::Liggghts;
use lafield::dem::{self, Engine, Paths, ProbeRequest};

use crate::common::{copy_fixture, root};

/// `relerr` and the raw numbers of the `CHECK` lines of two_particles.in.
#[test]
fn two_particle_contact_is_a_linear_spring_with_mid_overlap_arms() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("two.log");
    let (kn, kt) = (1e5, 8e4);
    let status = Command::new("liggghts")
        .arg("-in")
        .arg(root().join("liggghts_inputs/two_particles.in"))
        .args(["-var", "kn", &kn.to_string(), "-var", "kt", &kt.to_string()])
        .arg("-log")
        .arg(&log)
        .args(["-echo", "none", "-screen", "none"])
        .status()
        .expect("liggghts runs (apt-get install -y liggghts)");
    assert!(status.success());
    let text = fs::read_to_string(&log).unwrap();
    let checks: Vec<Vec<&str>> = text
        .lines()
        .filter(|l| l.starts_with("CHECK"))
        .map(|l| l.split_whitespace().collect())
        .collect();
    assert_eq!(checks.len(), 7, "{text}");
    let value = |words: &[&str], key: &str| -> f64 {
        let i = words.iter().position(|w| *w == key).unwrap();
        words[i + 1].parse().unwrap()
    };
    // f_n = kn δ, computed here from the overlap LIGGGHTS reports, not from its own expectation.
    let first = &checks[0];
    let (delta, fnormal) = (value(first, "delta"), value(first, "fn"));
    assert!(
        (fnormal.abs() / (kn * delta) - 1.0).abs() < 1e-12,
        "f_n = {fnormal}, kn δ = {}",
        kn * delta
    );
    for c in &checks {
        assert!(value(c, "relerr").abs() < 1e-12, "{}", c.join(" "));
    }
}

fn request(strain: f64) -> ProbeRequest {
    ProbeRequest {
        kt_kn: 0.8,
        strain,
        paths: Paths::KG,
        tolerance: 1e-12,
        max_steps: 2_000_000,
        central: true,
        options: Default::default(),
    }
}

#[test]
fn prestressed_probe_matches_the_prestressed_exact_solution() {
    let root = tempfile::tempdir().unwrap();
    let dir = root.path().join("a");
    copy_fixture("yade-p7e-3-500", &dir, false);
    let engine = Liggghts::default();
    let req = request(1e-6);
    let (result, _) = dem::probe(&engine, &dir, &req).expect("LIGGGHTS probe");
    assert!(result.prestress);
    let cmp = dem::compare_with_exact(&dir, &result, engine.convention(&req)).unwrap();
    let pre = cmp
        .iter()
        .find(|c| c.prestressed)
        .expect("prestressed comparison");
    let frozen = cmp
        .iter()
        .find(|c| !c.prestressed && c.engine_network)
        .unwrap();
    let (dk, dg) = (result.k / pre.k - 1.0, result.g / pre.g - 1.0);
    assert!(
        dk.abs() < 1e-5 && dg.abs() < 1e-5,
        "LIGGGHTS vs prestressed exact: {dk:e}, {dg:e}"
    );
    // The prestress is a physical effect of order p R̄/kn (7e-3 here): far above the agreement.
    assert!((result.k / frozen.k - 1.0).abs() > 1e-3 && (result.g / frozen.g - 1.0).abs() > 1e-3);

    // A strain large enough to open contacts is refused, not turned into a modulus.
    let err = dem::probe(&engine, &dir, &request(5e-3))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("too large") || err.contains("contact set changed"),
        "{err}"
    );

    let missing = Liggghts {
        program: "liggghts-not-installed-here".into(),
        mpi: 1,
    };
    let err = dem::probe(&missing, &dir, &request(2e-6))
        .unwrap_err()
        .to_string();
    assert!(err.contains("apt-get install -y liggghts"), "{err}");
}
