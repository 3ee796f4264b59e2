//! The recorded probes beside the fixtures stay found: a request with an explicit strain hashes as it did
//! before `--strain auto` existed, and an automatic strain hashes to a key of its own.

use std::path::PathBuf;

use lafield::dem::{self, EngineKind, ProbeRequest, strain::AutoStrain};

fn fixtures() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fixtures")
}

/// Every recorded probe's file name is the key of the request stored in it, under today's code.
#[test]
fn recorded_probes_keep_their_cache_keys() {
    let mut checked = 0;
    for entry in std::fs::read_dir(fixtures()).unwrap() {
        let dir = entry.unwrap().path();
        if !dir.join("probes").is_dir() {
            continue;
        }
        let sha = dem::assembly_hash(&dir).unwrap();
        for r in dem::recorded(&dir).unwrap() {
            assert!(r.request.auto_strain.is_none());
            let path = dem::cache_path(&dir, r.engine.name(), &sha, &r.request);
            assert!(
                path.is_file(),
                "{}: the request of a recorded {} probe no longer hashes to its file",
                dir.display(),
                r.engine
            );
            checked += 1;
        }
    }
    // 4 fixtures × (8 YADE + ≥ 4 LIGGGHTS) recorded probes.
    assert!(checked >= 40, "only {checked} recorded probes found");
}

#[test]
fn an_automatic_strain_has_a_key_of_its_own() {
    let dir = fixtures().join("yade-p7e-3-2000");
    let sha = dem::assembly_hash(&dir).unwrap();
    let explicit = ProbeRequest::defaults(EngineKind::Liggghts, 0.8, 1e-6);
    let auto = explicit.clone().with_auto_strain(AutoStrain::default());
    assert_eq!(auto.strain, explicit.strain);
    let a = dem::cache_path(&dir, "liggghts", &sha, &explicit);
    let b = dem::cache_path(&dir, "liggghts", &sha, &auto);
    assert_ne!(a, b);
    let safer = explicit.with_auto_strain(AutoStrain {
        safety: 0.01,
        ..Default::default()
    });
    assert_ne!(b, dem::cache_path(&dir, "liggghts", &sha, &safer));
}
