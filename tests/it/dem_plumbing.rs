//! The DEM plumbing without a DEM program: unreadable engine output and corrupt cache entries are errors,
//! never moduli. A stand-in program plays the engine (the real engines run under `external-dem`).

use std::fs;
use std::os::unix::fs::PermissionsExt;
use std::path::PathBuf;

use lafield::dem::yade::Yade;
use lafield::dem::{self, Paths, ProbeRequest};

use crate::common::copy_fixture;

fn request() -> ProbeRequest {
    ProbeRequest {
        kt_kn: 0.8,
        strain: 1e-6,
        paths: Paths::KG,
        tolerance: 1e-8,
        max_steps: 1000,
        central: true,
        options: Default::default(),
        auto_strain: None,
    }
}

/// A program that takes YADE's arguments (`-n -j1 -x script params.json`) and writes `text` as its result.
fn fake_engine(dir: &std::path::Path, text: &str) -> PathBuf {
    let path = dir.join("fake-yade");
    let script = format!(
        "#!/bin/sh\nout=$(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))[\"out\"])' \"$5\")\nprintf '%s' '{text}' > \"$out\"\n"
    );
    fs::write(&path, script).unwrap();
    fs::set_permissions(&path, fs::Permissions::from_mode(0o755)).unwrap();
    path
}

#[test]
fn unreadable_output_is_an_error_and_caches_nothing() {
    let root = tempfile::tempdir().unwrap();
    let dir = root.path().join("a");
    copy_fixture("sc-3", &dir, false);
    for text in ["not json", r#"{"engine_version": "x", "paths": []}"#] {
        let engine = Yade {
            program: fake_engine(root.path(), text),
        };
        let err = dem::probe(&engine, &dir, &request())
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("unreadable yade output") || err.contains("paths"),
            "{err}"
        );
        // The entry's lock file may exist (io::lock); no result may.
        let results: Vec<_> = fs::read_dir(dir.join("probes"))
            .map(|d| {
                d.filter_map(Result::ok)
                    .map(|e| e.file_name().to_string_lossy().into_owned())
                    .filter(|n| !n.starts_with('.'))
                    .collect()
            })
            .unwrap_or_default();
        assert!(results.is_empty(), "{results:?}");
    }
}

#[test]
fn a_corrupt_cache_entry_is_ignored_not_trusted() {
    let root = tempfile::tempdir().unwrap();
    let dir = root.path().join("a");
    copy_fixture("sc-3", &dir, false);
    let sha = dem::assembly_hash(&dir).unwrap();
    let path = dem::cache_path(&dir, "yade", &sha, &request());
    fs::create_dir_all(path.parent().unwrap()).unwrap();
    fs::write(
        &path,
        r#"{"assembly_sha256": "x", "result": {}, "checksum": "y"}"#,
    )
    .unwrap();
    assert!(dem::read_cache(&path, &sha).is_none());
    // A valid entry is read back; the same entry with one number changed is not.
    let result = dem::ProbeResult {
        engine: dem::EngineKind::Yade,
        engine_version: "test".into(),
        k: 0.25,
        g: 0.125,
        k_iso: None,
        g_iso: None,
        stiffness: None,
        prestress: false,
        strain: 1e-6,
        residual: 1e-9,
        steps: 10,
        seconds: 1.0,
        particles: 27,
        contacts: 81,
        request: request(),
        paths: Vec::new(),
        reference: None,
        strain_choice: None,
        notes: Vec::new(),
        model: None,
    };
    dem::write_cache(&path, &sha, &result).unwrap();
    assert_eq!(dem::read_cache(&path, &sha).unwrap().k, 0.25);
    let text = fs::read_to_string(&path).unwrap().replace("0.25", "0.26");
    fs::write(&path, text).unwrap();
    assert!(
        dem::read_cache(&path, &sha).is_none(),
        "a tampered entry must fail its checksum"
    );
}
