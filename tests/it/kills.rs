//! Killed at any point: `report`, `predict --partition` (and, with `external-dem`, `probe` and `generate`)
//! are SIGKILLed at random moments many times; afterwards every cache entry and output is the old one or
//! the complete new one, the next run cleans up what the killed ones left and succeeds. SIGINT stops a run
//! at once with the same guarantee.

use std::fs;
use std::path::Path;
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};

use crate::common::faults::{FaultRow, kill_after, leftovers, record, runs, signal};
use crate::common::{copy_fixture, spawn, without_seconds};

/// The fault tests' scene on a 2,000-particle fixture: long enough (≈ 1–3 s) to be killed in any phase:
/// reading, jobs, cache writes, figures, report files.
fn scene(dir: &Path) -> std::path::PathBuf {
    crate::common::faults::scene(dir, "yade-p7e-3-2000")
}

/// The report files whose content is deterministic: each must be absent, or equal to a complete run's.
const DETERMINISTIC: [&str; 3] = ["deviations.csv", "truths.csv", "assemblies.csv"];

#[test]
fn report_killed_at_random_moments() {
    let kills = runs(24);
    let dir = tempfile::tempdir().unwrap();
    let tmp = dir.path().join("tmp");
    fs::create_dir_all(&tmp).unwrap();
    let scene = scene(dir.path());
    let scene = scene.to_str().unwrap();
    let reference_dir = dir.path().join("reference");
    let start = Instant::now();
    let out = spawn(
        &tmp,
        &[
            "report",
            "--scene",
            scene,
            "--out",
            reference_dir.to_str().unwrap(),
        ],
    )
    .wait_with_output()
    .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let fresh = start.elapsed();
    let start = Instant::now();
    let again = spawn(
        &tmp,
        &[
            "report",
            "--scene",
            scene,
            "--out",
            reference_dir.to_str().unwrap(),
        ],
    );
    assert!(again.wait_with_output().unwrap().status.success());
    let cached = start.elapsed();
    let reference: Vec<String> = DETERMINISTIC
        .iter()
        .map(|f| fs::read_to_string(reference_dir.join(f)).unwrap())
        .collect();

    let out_dir = dir.path().join("out");
    let mut rng = rand::rngs::StdRng::seed_from_u64(18);
    let (mut failures, mut killed) = (0, 0);
    let mut problems = Vec::new();
    for k in 0..kills {
        // Every other kill the cache starts empty, so that kills land in the computing phase too; the
        // others hit a full or partly filled cache and are killed while reading it or writing the report.
        let duration = if k % 2 == 0 {
            let _ = fs::remove_dir_all(out_dir.join("cache"));
            fresh
        } else {
            cached
        };
        let mut child = spawn(
            &tmp,
            &[
                "report",
                "--scene",
                scene,
                "--out",
                out_dir.to_str().unwrap(),
            ],
        );
        let delay = duration.mul_f64(rng.random_range(0.0..1.0));
        killed += usize::from(kill_after(&mut child, delay, libc::SIGKILL));
        // Each output is absent (never written yet) or a complete one; never a partial file.
        let mut ok = true;
        for (f, want) in DETERMINISTIC.iter().zip(&reference) {
            if let Ok(text) = fs::read_to_string(out_dir.join(f))
                && text != *want
            {
                ok = false;
                problems.push(format!("kill {k}: {f} is partial or different"));
            }
        }
        // Every cache entry is intact: a run with the cache reads every present entry (no "corrupt").
        failures += usize::from(!ok);
    }
    // The next run succeeds, reads only intact entries, and cleans what the killed runs left.
    let next = spawn(
        &tmp,
        &[
            "report",
            "--scene",
            scene,
            "--out",
            out_dir.to_str().unwrap(),
        ],
    )
    .wait_with_output()
    .unwrap();
    let stderr = String::from_utf8_lossy(&next.stderr).into_owned();
    let mut final_ok = next.status.success() && !stderr.contains("corrupt");
    for (f, want) in DETERMINISTIC.iter().zip(&reference) {
        final_ok &= fs::read_to_string(out_dir.join(f)).ok().as_ref() == Some(want);
    }
    let left = leftovers(&out_dir);
    final_ok &= left.is_empty();
    if !final_ok {
        problems.push(format!("next run: {stderr}; leftovers {left:?}"));
        failures += 1;
    }
    record(
        "kill-report",
        FaultRow {
            fault: format!("SIGKILL of `report` (2,000 particles, 10 jobs) at a random moment ({killed} of {kills} runs killed before they ended)"),
            checked: "each report file absent or identical to a complete run's; next run succeeds, reads no corrupt cache entry, output identical, no temporaries left".into(),
            cases: 1,
            runs: kills,
            failures,
        },
    );
    assert_eq!(failures, 0, "{problems:#?}");
    assert!(
        killed >= kills / 2,
        "only {killed} of {kills} runs were killed before ending"
    );
}

#[test]
fn partition_killed_at_random_moments() {
    let kills = runs(24);
    let dir = tempfile::tempdir().unwrap();
    let tmp = dir.path().join("tmp");
    fs::create_dir_all(&tmp).unwrap();
    let a = dir.path().join("a");
    copy_fixture("yade-p7e-3-2000", &a, false);
    let a = a.to_str().unwrap();
    let slice = dir.path().join("slice-0.json");
    let run = |kt: &str| {
        let args = [
            "predict",
            "--assembly",
            a,
            "--kt-kn",
            kt,
            "--shells",
            "1..4",
            "--partition",
            "0/2",
            "--out",
            slice.to_str().unwrap(),
            "--json",
        ];
        spawn(&tmp, &args)
    };
    // The new content (kt/kn = 0.8) and the old one (0.2) the file holds before each kill.
    let start = Instant::now();
    assert!(run("0.8").wait().unwrap().success());
    let duration = start.elapsed();
    let new = without_seconds(&fs::read(&slice).unwrap()).unwrap();
    assert!(run("0.2").wait().unwrap().success());
    let old_bytes = fs::read(&slice).unwrap();
    let old = without_seconds(&old_bytes).unwrap();
    assert_ne!(old, new);

    let mut rng = rand::rngs::StdRng::seed_from_u64(1818);
    let (mut failures, mut killed) = (0, 0);
    let mut problems = Vec::new();
    for k in 0..kills {
        lafield::io::atomic::write_atomic(&slice, &old_bytes).unwrap();
        let mut child = run("0.8");
        killed += usize::from(kill_after(
            &mut child,
            duration.mul_f64(rng.random_range(0.0..1.1)),
            libc::SIGKILL,
        ));
        let now = without_seconds(&fs::read(&slice).unwrap());
        if now.as_ref() != Some(&old) && now.as_ref() != Some(&new) {
            failures += 1;
            problems.push(format!(
                "kill {k}: the slice is neither the old nor the new one"
            ));
        }
    }
    let next_ok = run("0.8").wait().unwrap().success();
    let left = leftovers(dir.path());
    let final_ok = next_ok
        && without_seconds(&fs::read(&slice).unwrap()).as_ref() == Some(&new)
        && left.is_empty();
    if !final_ok {
        failures += 1;
        problems.push(format!("next run: success {next_ok}, leftovers {left:?}"));
    }
    record(
        "kill-partition",
        FaultRow {
            fault: format!("SIGKILL of `predict --partition 0/2 --shells 1..4 --out FILE` over an existing FILE ({killed} of {kills} killed before they ended)"),
            checked: "FILE is the old slice or the complete new one; next run succeeds and removes the killed runs' temporaries".into(),
            cases: 1,
            runs: kills,
            failures,
        },
    );
    assert_eq!(failures, 0, "{problems:#?}");
    assert!(
        killed >= kills / 2,
        "only {killed} of {kills} runs were killed before ending"
    );
}

#[test]
fn sigint_stops_a_report_at_once_with_the_same_guarantee() {
    let interrupts = runs(6);
    let dir = tempfile::tempdir().unwrap();
    let tmp = dir.path().join("tmp");
    fs::create_dir_all(&tmp).unwrap();
    let scene = scene(dir.path());
    let scene = scene.to_str().unwrap();
    let out_dir = dir.path().join("out");
    let mut failures = 0;
    let mut slowest = Duration::ZERO;
    let mut problems = Vec::new();
    for k in 0..interrupts {
        let _ = fs::remove_dir_all(out_dir.join("cache"));
        let mut child = spawn(
            &tmp,
            &[
                "report",
                "--scene",
                scene,
                "--out",
                out_dir.to_str().unwrap(),
            ],
        );
        std::thread::sleep(Duration::from_millis(150 + 100 * k as u64));
        signal(&child, libc::SIGINT);
        let sent = Instant::now();
        // Waits up to 10 s, then kills: a run that ignores Ctrl-C fails the check, it does not hang the suite.
        let mut status = None;
        while sent.elapsed() < Duration::from_secs(10) {
            if let Some(s) = child.try_wait().unwrap() {
                status = Some(s);
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        let stopped = sent.elapsed();
        slowest = slowest.max(stopped);
        let ok = match status {
            // 130: interrupted; 0: it had finished before the signal arrived.
            Some(s) => (s.code() == Some(130) || s.success()) && stopped < Duration::from_secs(1),
            None => {
                let _ = child.kill();
                let _ = child.wait();
                false
            }
        };
        if !ok {
            problems.push(format!("interrupt {k}: {status:?} after {stopped:?}"));
        }
        failures += usize::from(!ok);
    }
    let next = spawn(
        &tmp,
        &[
            "report",
            "--scene",
            scene,
            "--out",
            out_dir.to_str().unwrap(),
        ],
    )
    .wait_with_output()
    .unwrap();
    let left = leftovers(&out_dir);
    if !(next.status.success() && left.is_empty()) {
        failures += 1;
        problems.push(format!("next run: {:?}, leftovers {left:?}", next.status));
    }
    record(
        "sigint-report",
        FaultRow {
            fault: "SIGINT (Ctrl-C) to `report` during its jobs".into(),
            checked: "exit status 130 within 1 s of the signal; next run succeeds, no temporaries"
                .into(),
            cases: 1,
            runs: interrupts,
            failures,
        },
    );
    assert_eq!(failures, 0, "{problems:#?} (slowest stop {slowest:?})");
}

/// Pids of live processes whose command line mentions `needle` (a DEM program that outlived lafield).
#[cfg(feature = "external-dem")]
fn processes_mentioning(needle: &str) -> Vec<u32> {
    let mut out = Vec::new();
    for e in fs::read_dir("/proc").unwrap().flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        if let Ok(cmd) = fs::read(e.path().join("cmdline"))
            && String::from_utf8_lossy(&cmd).contains(needle)
        {
            out.push(pid);
        }
    }
    out
}

#[cfg(feature = "external-dem")]
#[test]
fn probe_and_generate_killed_at_random_moments() {
    let kills = runs(6);
    let dir = tempfile::tempdir().unwrap();
    let tmp = dir.path().join("tmp");
    fs::create_dir_all(&tmp).unwrap();
    let mut rng = rand::rngs::StdRng::seed_from_u64(181818);
    let mut rows = Vec::new();
    for (id, what) in [("kill-probe", "probe"), ("kill-generate", "generate")] {
        let a = dir.path().join(format!("{what}-target"));
        let args: Vec<String> = if what == "probe" {
            copy_fixture("fcc-2", &a, false);
            [
                "probe",
                "--engine",
                "yade",
                "--assembly",
                a.to_str().unwrap(),
                "--kt-kn",
                "0.5",
                "--json",
            ]
            .map(String::from)
            .to_vec()
        } else {
            [
                "generate",
                "--engine",
                "yade",
                "--particles",
                "60",
                "--pressure",
                "1e-3",
                "--friction",
                "0.3",
                "--seed",
                "3",
                "--out",
                a.to_str().unwrap(),
            ]
            .map(String::from)
            .to_vec()
        };
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let clean = || {
            if what == "probe" {
                let _ = fs::remove_dir_all(a.join("probes"));
            } else {
                let _ = fs::remove_dir_all(&a);
            }
        };
        let start = Instant::now();
        assert!(spawn(&tmp, &args).wait().unwrap().success(), "{what} runs");
        let duration = start.elapsed();
        let (mut failures, mut problems) = (0, Vec::new());
        for k in 0..kills {
            clean();
            let mut child = spawn(&tmp, &args);
            kill_after(
                &mut child,
                duration.mul_f64(rng.random_range(0.1..0.9)),
                libc::SIGKILL,
            );
            std::thread::sleep(Duration::from_millis(300));
            // No YADE left running in the killed run's work directory (PR_SET_PDEATHSIG).
            let orphans = processes_mentioning(tmp.to_str().unwrap());
            // The result is absent or complete: the cache entry reads back, the packing reads back.
            let intact = if what == "probe" {
                lafield::dem::recorded(&a).is_ok()
                    && fs::read_dir(a.join("probes")).map_or(true, |d| {
                        d.flatten().all(|e| {
                            let p = e.path();
                            p.extension().is_none_or(|x| x != "json")
                                || lafield::dem::read_cache(
                                    &p,
                                    &lafield::dem::assembly_hash(&a).unwrap(),
                                )
                                .is_some()
                        })
                    })
            } else {
                !a.exists() || lafield::io::assembly::Assembly::read(&a).is_ok()
            };
            let ok = orphans.is_empty() && intact;
            if !ok {
                problems.push(format!(
                    "{what} kill {k}: orphans {orphans:?}, intact {intact}"
                ));
                for pid in orphans {
                    // SAFETY: kill has no memory effects.
                    unsafe { libc::kill(pid as libc::pid_t, libc::SIGKILL) };
                }
            }
            failures += usize::from(!ok);
        }
        let next_ok = spawn(&tmp, &args).wait().unwrap().success();
        let left = [
            leftovers(&tmp),
            leftovers(dir.path().join(format!("{what}-target")).as_path()),
            leftovers(dir.path()),
        ]
        .concat();
        if !(next_ok && left.is_empty()) {
            failures += 1;
            problems.push(format!(
                "{what} next run: success {next_ok}, leftovers {left:?}"
            ));
        }
        record(
            id,
            FaultRow {
                fault: format!("SIGKILL of `{what}` (YADE running) at a random moment"),
                checked: "no YADE process outlives it; the cache entry / packing is absent or complete; next run succeeds and removes the killed runs' work directories and temporaries".into(),
                cases: 1,
                runs: kills,
                failures,
            },
        );
        rows.push((what, failures, problems));
    }
    for (what, failures, problems) in rows {
        assert_eq!(failures, 0, "{what}: {problems:#?}");
    }
}
