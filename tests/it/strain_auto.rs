//! `--strain auto` on a loose packing recorded without forces or kn, as a new user would probe it
//! (feature `external-dem`): both engines succeed without options, and a strain forced too large is
//! reduced and reported.
#![cfg(feature = "external-dem")]

use std::fs;
use std::path::Path;

use lafield::dem::liggghts::Liggghts;
use lafield::dem::strain::AutoStrain;
use lafield::dem::yade::{GenerateParams, Yade};
use lafield::dem::{self, EngineKind, ProbeMode, ProbeRequest};
use lafield::io::assembly::{Assembly, ExtraColumns};

/// A loose YADE packing (p R̄/kn = 0.9e-3, 1,000 spheres) with positions and contacts only.
fn loose(dir: &Path) {
    let params = GenerateParams {
        particles: 1000,
        pressure: 0.9e-3,
        friction: 0.3,
        kt_kn: 0.8,
        seed: 1,
        kn: 1e5,
        max_seconds: 900.0,
        dimension: lafield::io::assembly::Dimension::Three,
    };
    let full = dir.with_extension("full");
    let mut a = Yade::default()
        .generate(&params, &full, &lafield::progress::Silent)
        .unwrap();
    a.contact_extra = ExtraColumns::default();
    a.meta.remove("kn");
    a.write(dir).unwrap();
    fs::remove_dir_all(full).unwrap();
}

fn auto(engine: EngineKind) -> ProbeRequest {
    ProbeRequest::defaults(engine, 0.8, 1e-6).with_auto_strain(AutoStrain::default())
}

#[test]
fn both_engines_probe_a_loose_packing_without_options() {
    let root = tempfile::tempdir().unwrap();
    let dir = root.path().join("loose");
    loose(&dir);
    assert!(Assembly::read(&dir).unwrap().meta.get("kn").is_none());
    let (l, _) = dem::probe(&Liggghts::default(), &dir, &auto(EngineKind::Liggghts)).unwrap();
    let c = l.strain_choice.as_ref().expect("the choice is in the JSON");
    assert!(l.strain <= c.rule.cap && l.strain > 0.0);
    assert!(
        l.notes.iter().any(|n| n.contains("kn = 1")),
        "{:?}",
        l.notes
    );
    // Chosen on LIGGGHTS's relaxed reference: both its overlap and its gap bound it.
    assert_eq!(c.applies.len(), 2, "{:?}", c.applies);
    for (mode, overlap_binds) in [(None, false), (Some(ProbeMode::Prestress), true)] {
        let mut r = auto(EngineKind::Yade);
        r.options.mode = mode;
        let (y, _) = dem::probe(&Yade::default(), &dir, &r).unwrap();
        let c = y.strain_choice.as_ref().unwrap();
        assert_eq!(
            !c.applies.is_empty(),
            overlap_binds,
            "{mode:?}: {:?}",
            c.applies
        );
        assert!(y.k > 0.0 && y.g > 0.0 && y.residual < 1e-8);
        if overlap_binds {
            assert!(
                y.notes.iter().any(|n| n.contains("no forces")),
                "{:?}",
                y.notes
            );
        }
    }
}

/// A safety factor of 30 puts the first strain far beyond the smallest overlap of LIGGGHTS's reference:
/// the contact set changes, the probe retries ten times smaller, and says so in the result.
#[test]
fn a_strain_forced_too_large_is_reduced_and_reported() {
    let root = tempfile::tempdir().unwrap();
    let dir = root.path().join("loose");
    loose(&dir);
    let request =
        ProbeRequest::defaults(EngineKind::Liggghts, 0.8, 1e-3).with_auto_strain(AutoStrain {
            safety: 30.0,
            cap: 1e-3,
            retries: 4,
        });
    let (r, _) = dem::probe(&Liggghts::default(), &dir, &request).unwrap();
    let c = r.strain_choice.unwrap();
    assert!(!c.retried.is_empty(), "no retry at {:e}", c.chosen);
    assert!(
        c.retried[0].contains("contact set changed"),
        "{:?}",
        c.retried
    );
    let factor = 10f64.powi(c.retried.len() as i32);
    assert!((c.used * factor / c.chosen - 1.0).abs() < 1e-12);
    assert_eq!(r.strain, c.used);
    assert!(r.notes.iter().any(|n| n.contains("retry")));
}
