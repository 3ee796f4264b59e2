//! Concurrent runs with real processes started together, many times: reports sharing one cache compute
//! each job once and agree byte for byte; job-array slices written into one directory merge like one
//! run; (with `external-dem`) probes of one request run the DEM program once.

use std::fs;
use std::path::Path;

use crate::common::faults::{FaultRow, leftovers, record, runs};
use crate::common::{copy_fixture, spawn, without_seconds};

/// The fault tests' scene on a 500-particle fixture: 2 kt/kn × (uniform, exact, laf 1..3) = 10 jobs.
fn scene(dir: &Path) -> std::path::PathBuf {
    crate::common::faults::scene(dir, "yade-p7e-3-500")
}

/// `(computed, cached)` from the report's last line.
fn counts(stdout: &str) -> Option<(usize, usize)> {
    let line = stdout.lines().find(|l| l.starts_with("report written"))?;
    let n = |tag: &str| -> Option<usize> {
        let before = line.split(tag).next()?;
        before
            .split_whitespace()
            .last()?
            .trim_start_matches('(')
            .parse()
            .ok()
    };
    Some((n(" jobs computed")?, n(" from the cache")?))
}

#[test]
fn concurrent_reports_on_one_cache_compute_each_job_once() {
    const JOBS: usize = 10;
    const PROCESSES: usize = 4;
    let rounds = runs(4);
    let dir = tempfile::tempdir().unwrap();
    let tmp = dir.path().join("tmp");
    fs::create_dir_all(&tmp).unwrap();
    let scene = scene(dir.path());
    let scene = scene.to_str().unwrap();
    // The reference: one run alone.
    let alone = dir.path().join("alone");
    let out = spawn(
        &tmp,
        &["report", "--scene", scene, "--out", alone.to_str().unwrap()],
    )
    .wait_with_output()
    .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let reference = fs::read_to_string(alone.join("deviations.csv")).unwrap();

    let mut failures = 0;
    let mut problems = Vec::new();
    for round in 0..rounds {
        let out_dir = dir.path().join(format!("shared-{round}"));
        let children: Vec<_> = (0..PROCESSES)
            .map(|_| {
                spawn(
                    &tmp,
                    &[
                        "report",
                        "--scene",
                        scene,
                        "--out",
                        out_dir.to_str().unwrap(),
                    ],
                )
            })
            .collect();
        let outputs: Vec<_> = children
            .into_iter()
            .map(|c| c.wait_with_output().unwrap())
            .collect();
        let mut computed = 0;
        let mut ok = true;
        for o in &outputs {
            let stdout = String::from_utf8_lossy(&o.stdout);
            let stderr = String::from_utf8_lossy(&o.stderr);
            match counts(&stdout) {
                Some((c, k)) if o.status.success() && c + k == JOBS => computed += c,
                _ => {
                    ok = false;
                    problems.push(format!("round {round}: {stdout} {stderr}"));
                }
            }
            if stderr.contains("corrupt") {
                ok = false;
                problems.push(format!("round {round}: read a corrupt entry: {stderr}"));
            }
        }
        // Each job computed by exactly one of the processes; the others waited and read it.
        if computed != JOBS {
            ok = false;
            problems.push(format!(
                "round {round}: {computed} jobs computed in all, not {JOBS}"
            ));
        }
        let csv = fs::read_to_string(out_dir.join("deviations.csv")).unwrap_or_default();
        if csv != reference {
            ok = false;
            problems.push(format!(
                "round {round}: deviations.csv differs from a lone run"
            ));
        }
        if !leftovers(&out_dir).is_empty() {
            ok = false;
            problems.push(format!(
                "round {round}: leftovers {:?}",
                leftovers(&out_dir)
            ));
        }
        failures += usize::from(!ok);
    }
    record(
        "concurrent-reports",
        FaultRow {
            fault: format!("{PROCESSES} `report` processes started together on one OUT/cache"),
            checked: "each of the 10 jobs computed once in all (the others waited and read it); no corrupt read; deviations.csv identical to a lone run; no temporaries".into(),
            cases: 1,
            runs: rounds,
            failures,
        },
    );
    assert_eq!(failures, 0, "{problems:#?}");
}

#[test]
fn job_array_slices_written_into_one_directory_merge_like_one_run() {
    const SLICES: usize = 4;
    let rounds = runs(3);
    let dir = tempfile::tempdir().unwrap();
    let tmp = dir.path().join("tmp");
    fs::create_dir_all(&tmp).unwrap();
    let a = dir.path().join("a");
    copy_fixture("yade-p7e-3-500", &a, false);
    let a = a.to_str().unwrap();
    let merge = |slices: &Path| {
        let mut files: Vec<String> = (0..SLICES)
            .map(|i| slices.join(format!("slice-{i}.json")).display().to_string())
            .collect();
        files.insert(0, a.to_string());
        files.insert(0, "--assembly".into());
        files.insert(0, "merge".into());
        files.push("--json".into());
        let args: Vec<&str> = files.iter().map(String::as_str).collect();
        spawn(&tmp, &args).wait_with_output().unwrap()
    };
    // The reference: the slices one after the other.
    let seq = dir.path().join("seq");
    fs::create_dir_all(&seq).unwrap();
    for i in 0..SLICES {
        let out = seq.join(format!("slice-{i}.json"));
        let part = format!("{i}/{SLICES}");
        let args = [
            "predict",
            "--assembly",
            a,
            "--kt-kn",
            "0.8",
            "--shells",
            "1..3",
            "--partition",
            &part,
            "--out",
            out.to_str().unwrap(),
            "--json",
        ];
        assert!(spawn(&tmp, &args).wait().unwrap().success());
    }
    let reference = merge(&seq);
    assert!(reference.status.success());
    let reference = without_seconds(&reference.stdout).unwrap_or_default();

    let mut failures = 0;
    let mut problems = Vec::new();
    for round in 0..rounds {
        let shared = dir.path().join(format!("shared-{round}"));
        fs::create_dir_all(&shared).unwrap();
        // Every slice twice (a re-submitted task): two writers of each file, all at once.
        let children: Vec<_> = (0..2 * SLICES)
            .map(|k| {
                let i = k % SLICES;
                let out = shared.join(format!("slice-{i}.json"));
                let part = format!("{i}/{SLICES}");
                let args = [
                    "predict",
                    "--assembly",
                    a,
                    "--kt-kn",
                    "0.8",
                    "--shells",
                    "1..3",
                    "--partition",
                    &part,
                    "--out",
                    out.to_str().unwrap(),
                    "--json",
                ];
                spawn(&tmp, &args)
            })
            .collect();
        let all_ok = children
            .into_iter()
            .all(|c| c.wait_with_output().unwrap().status.success());
        let merged = merge(&shared);
        let ok = all_ok
            && merged.status.success()
            && without_seconds(&merged.stdout).unwrap_or_default() == reference
            && leftovers(&shared).is_empty();
        if !ok {
            problems.push(format!(
                "round {round}: {} {}",
                String::from_utf8_lossy(&merged.stdout),
                String::from_utf8_lossy(&merged.stderr)
            ));
        }
        failures += usize::from(!ok);
    }
    record(
        "concurrent-slices",
        FaultRow {
            fault: format!("{} `predict --partition` tasks (each of {SLICES} slices twice) writing into one directory at once", 2 * SLICES),
            checked: "`merge` output identical to the merge of slices computed one after the other; no temporaries".into(),
            cases: 1,
            runs: rounds,
            failures,
        },
    );
    assert_eq!(failures, 0, "{problems:#?}");
}

#[cfg(feature = "external-dem")]
#[test]
fn concurrent_probes_of_one_request_run_yade_once() {
    const PROCESSES: usize = 3;
    let rounds = runs(2);
    let dir = tempfile::tempdir().unwrap();
    let tmp = dir.path().join("tmp");
    fs::create_dir_all(&tmp).unwrap();
    let mut failures = 0;
    let mut problems = Vec::new();
    for round in 0..rounds {
        let a = dir.path().join(format!("a-{round}"));
        copy_fixture("fcc-2", &a, false);
        let args = [
            "probe",
            "--engine",
            "yade",
            "--assembly",
            a.to_str().unwrap(),
            "--kt-kn",
            "0.5",
            "--json",
        ];
        let children: Vec<_> = (0..PROCESSES).map(|_| spawn(&tmp, &args)).collect();
        let outputs: Vec<_> = children
            .into_iter()
            .map(|c| c.wait_with_output().unwrap())
            .collect();
        let mut live = 0;
        let mut ks = Vec::new();
        let mut ok = true;
        for o in &outputs {
            match serde_json::from_slice::<serde_json::Value>(&o.stdout) {
                Ok(v) if o.status.success() => {
                    live += usize::from(v["cached"] == serde_json::Value::Bool(false));
                    ks.push(v["k"].as_f64().unwrap_or(f64::NAN));
                }
                _ => {
                    ok = false;
                    problems.push(String::from_utf8_lossy(&o.stderr).into_owned());
                }
            }
        }
        // One YADE run; the waiting processes read its result (the same numbers, bit for bit).
        ok &= live == 1 && ks.windows(2).all(|w| w[0] == w[1]);
        ok &= leftovers(&a).is_empty() && leftovers(&tmp).is_empty();
        if !ok {
            problems.push(format!("round {round}: {live} live runs, K = {ks:?}"));
        }
        failures += usize::from(!ok);
    }
    record(
        "concurrent-probes",
        FaultRow {
            fault: format!("{PROCESSES} `probe --engine yade` of one request started together (fcc-2)"),
            checked: "YADE ran once (one result live, the others cached), identical K; no temporaries, no work directories".into(),
            cases: 1,
            runs: rounds,
            failures,
        },
    );
    assert_eq!(failures, 0, "{problems:#?}");
}
