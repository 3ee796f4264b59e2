//! The command line as a user runs it: JSON keys, tables, and clear errors on bad input.

use crate::common::{bin, copy_fixture, fixture_dir};

#[test]
fn predict_json_has_the_documented_keys() {
    let out = bin()
        .args([
            "predict",
            "--kt-kn",
            "0.8",
            "--shells",
            "1..2",
            "--json",
            "--assembly",
        ])
        .arg(fixture_dir("fcc-perturbed-3"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for key in ["particles", "rattlers", "contacts", "z"] {
        assert!(v["assembly"][key].is_number(), "assembly.{key}");
    }
    assert_eq!(v["kt_kn"], 0.8);
    let estimates = v["estimates"].as_array().unwrap();
    let methods: Vec<&str> = estimates
        .iter()
        .map(|e| e["method"].as_str().unwrap())
        .collect();
    for m in ["uniform-analytical", "uniform", "exact", "laf"] {
        assert!(methods.contains(&m), "method {m}");
    }
    for e in estimates {
        for key in ["k", "g", "k_iso", "g_iso", "seconds"] {
            assert!(e[key].is_number(), "{key} in {e}");
        }
        assert!(["stress", "energy"].contains(&e["basis"].as_str().unwrap()));
        assert_eq!(e["method"] == "laf", e["m"].is_number());
    }
}

#[test]
fn several_stiffness_ratios_in_one_call() {
    let out = bin()
        .args([
            "predict",
            "--kt-kn",
            "0.2,1.0",
            "--shells",
            "none",
            "--json",
            "--assembly",
        ])
        .arg(fixture_dir("sc-3"))
        .output()
        .unwrap();
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let p = v["predictions"].as_array().unwrap();
    assert_eq!(p.len(), 2);
    assert_eq!(p[1]["kt_kn"], 1.0);
}

/// `--preconditioner` overrides auto's choice: two-level on a fixture where auto takes block-Jacobi,
/// named in the JSON (absent for block-Jacobi, so the default JSON is unchanged), with the same exact
/// moduli to 1e-9 relative (both solves reach a residual of 1e-10 on K and G of order kn / R).
#[test]
fn the_preconditioner_can_be_chosen_and_is_named() {
    let run = |extra: &[&str]| -> serde_json::Value {
        let out = bin()
            .args(["predict", "--kt-kn", "0.8", "--shells", "none", "--json"])
            .args(extra)
            .arg("--assembly")
            .arg(fixture_dir("jammed-z6-2000"))
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        serde_json::from_slice(&out.stdout).unwrap()
    };
    let default = run(&[]);
    let two_level = run(&["--preconditioner", "two-level"]);
    assert!(
        default["exact"].get("preconditioner").is_none(),
        "{}",
        default["exact"]
    );
    assert_eq!(two_level["exact"]["preconditioner"], "two-level");
    assert!(
        two_level["exact"]["iterations"].as_u64() < default["exact"]["iterations"].as_u64(),
        "{} against {}",
        two_level["exact"],
        default["exact"]
    );
    let exact = |v: &serde_json::Value, key: &str| -> f64 {
        v["estimates"]
            .as_array()
            .unwrap()
            .iter()
            .find(|e| e["method"] == "exact" && e["basis"] == "stress")
            .unwrap()[key]
            .as_f64()
            .unwrap()
    };
    for key in ["k", "g"] {
        let (a, b) = (exact(&default, key), exact(&two_level, key));
        assert!((a - b).abs() <= 1e-9 * a.abs(), "{key}: {a} against {b}");
    }
    let out = bin()
        .args(["predict", "--preconditioner", "bogus", "--assembly"])
        .arg(fixture_dir("jammed-z6-2000"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("block-jacobi"));
}

#[test]
fn human_table_and_stats() {
    let out = bin()
        .args(["predict", "--shells", "1", "--assembly"])
        .arg(fixture_dir("fcc-2"))
        .output()
        .unwrap();
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("estimator") && text.contains("laf") && text.contains("residual"));
    let out = bin()
        .args(["stats", "--assembly"])
        .arg(fixture_dir("jammed-z4.5-500"))
        .output()
        .unwrap();
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("rattlers") && text.contains("fabric anisotropy"));
}

#[test]
fn bad_input_is_a_clear_error_not_a_panic() {
    let dir = tempfile::tempdir().unwrap();
    let out = bin()
        .args(["predict", "--assembly"])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(
        err.contains("meta.json") && !err.contains("panicked"),
        "{err}"
    );
    let out = bin()
        .args(["predict", "--shells", "0..2", "--assembly"])
        .arg(fixture_dir("fcc-2"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8(out.stderr).unwrap().contains("--shells"));
}

#[test]
fn report_runs_a_scene_file_and_shows_recorded_truths() {
    let root = tempfile::tempdir().unwrap();
    let fixtures = root.path().join("fixtures");
    for name in ["fcc-2", "yade-p14e-3-2000"] {
        copy_fixture(name, &fixtures.join(name), true);
    }
    let scene = root.path().join("scene.toml");
    std::fs::write(
        &scene,
        "dem = \"recorded\"\n[[assembly]]\nname = \"fcc\"\npath = \"fixtures/fcc-2\"\n\
         [[assembly]]\nname = \"y14\"\npath = \"fixtures/yade-p14e-3-2000\"\n\
         [[run]]\nassemblies = [\"fcc\", \"y14\"]\nkt_kn = [0.8]\nshells = [1]\n\
         estimators = [\"uniform\", \"exact\", \"laf\"]\ntruths = [\"exact\"]\n\
         [[run]]\nassemblies = [\"y14\"]\nkt_kn = [0.8]\nestimators = [\"exact\"]\n\
         truths = [\"yade-frozen\", \"liggghts\"]\n",
    )
    .unwrap();
    let out = root.path().join("out");
    let status = bin()
        .args(["report", "--scene"])
        .arg(&scene)
        .arg("--out")
        .arg(&out)
        .status()
        .unwrap();
    assert!(status.success());
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        md.contains("### fcc (Z = 12.000)") && md.contains("### y14 (Z = 6.154)"),
        "{md}"
    );
    // The YADE fixture carries recorded frozen and LIGGGHTS probes at kt/kn = 0.8: the report uses them.
    assert!(
        md.contains("dK vs yade-frozen")
            && md.contains("| y14 | 0.8 | liggghts | recorded | liggghts LIGGGHTS-PUBLIC 3.8.0"),
        "{md}"
    );
    let csv = std::fs::read_to_string(out.join("deviations.csv")).unwrap();
    // fcc: 2 uniform rows + 2 exact + 2 laf against 1 truth; y14: 6 rows against 3 truths.
    assert_eq!(csv.lines().count(), 1 + 6 + 6 * 3, "{csv}");
}

#[test]
fn prestressed_exact_row_from_the_force_columns() {
    let out = bin()
        .args([
            "predict",
            "--shells",
            "none",
            "--json",
            "--prestress",
            "columns",
            "--convention",
            "mid-overlap",
            "--assembly",
        ])
        .arg(fixture_dir("yade-p7e-3-500"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let rows = v["estimates"].as_array().unwrap();
    let find = |m: &str| {
        rows.iter()
            .find(|e| e["method"] == m && e["basis"] == "stress")
            .unwrap()
    };
    let (frozen, pre) = (find("exact"), find("exact-prestressed"));
    let dk = pre["k"].as_f64().unwrap() / frozen["k"].as_f64().unwrap() - 1.0;
    let dg = pre["g"].as_f64().unwrap() / frozen["g"].as_f64().unwrap() - 1.0;
    // At p R̄/kn = 7e-3 the prestress raises K and lowers G by a few percent (YADE and LIGGGHTS probes
    // measure +2.7 % and −4.9 % on the 2000-sphere packing): the sign and size, not the digits.
    assert!(
        dk > 0.01 && dk < 0.05 && dg < -0.02 && dg > -0.08,
        "{dk} {dg}"
    );
    // Without a kn in meta.json the forces have no scale: a clear error.
    let out = bin()
        .args([
            "predict",
            "--shells",
            "none",
            "--prestress",
            "columns",
            "--assembly",
        ])
        .arg(fixture_dir("jammed-z6-500"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("kn"));
}
