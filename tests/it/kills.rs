//! Killed at any point: `report`, `predict --partition`, `import` (and, with `external-dem`, `probe` and
//! `generate`)
//! are SIGKILLed at random moments many times; afterwards every cache entry and output is the old one or
//! the complete new one, the next run cleans up what the killed ones left and succeeds. SIGINT stops a run
//! at once with the same guarantee.

use std::fs;
use std::path::Path;
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};

use lafield::io::assembly::Assembly;

use crate::common::faults::{
    FaultRow, Kills, interrupt, kill_after, leftovers, record, runs, stopped_in_time,
};
use crate::common::{copy_fixture, fixture, spawn, without_seconds};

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

    let mut kills = Kills::at_random(
        runs(24),
        1818,
        duration,
        || lafield::io::atomic::write_atomic(&slice, &old_bytes).unwrap(),
        || run("0.8"),
        || {
            let now = without_seconds(&fs::read(&slice).unwrap());
            now.as_ref() == Some(&old) || now.as_ref() == Some(&new)
        },
    );
    let next_ok = run("0.8").wait().unwrap().success();
    let left = leftovers(dir.path());
    let final_ok = next_ok
        && without_seconds(&fs::read(&slice).unwrap()).as_ref() == Some(&new)
        && left.is_empty();
    if !final_ok {
        kills.fail(format!("next run: success {next_ok}, leftovers {left:?}"));
    }
    kills.finish(
        "kill-partition",
        "SIGKILL of `predict --partition 0/2 --shells 1..4 --out FILE` over an existing FILE",
        "FILE is the old slice or the complete new one; next run succeeds and removes the killed runs' temporaries",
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
        let (status, stopped) = interrupt(&mut child);
        slowest = slowest.max(stopped);
        let ok = stopped_in_time(status, stopped);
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

/// An import's source and target: a LAMMPS data file of the 2,000-particle fixture replicated 2×2×2
/// (16,000 particles, contacts found geometrically: ≈ 1–2 s, long enough to be killed while reading,
/// finding contacts, writing or reading back), and `out` holding an older import (the fixture itself).
struct ImportCase {
    tmp: std::path::PathBuf,
    data: std::path::PathBuf,
    out: std::path::PathBuf,
    old: Assembly,
    new: Assembly,
    duration: Duration,
}

impl ImportCase {
    fn new(dir: &Path) -> Self {
        let tmp = dir.join("tmp");
        fs::create_dir_all(&tmp).unwrap();
        let big = lafield::model::transform::replicate(&fixture("yade-p7e-3-2000"), [2, 2, 2]);
        let data = dir.join("big.data");
        fs::write(&data, lafield::dem::liggghts::data_file(&big).unwrap()).unwrap();
        let small = dir.join("small.data");
        fs::write(
            &small,
            lafield::dem::liggghts::data_file(&fixture("yade-p7e-3-2000")).unwrap(),
        )
        .unwrap();
        let out = dir.join("imported");
        let mut case = ImportCase {
            tmp,
            data,
            out,
            old: fixture("sc-3"),
            new: fixture("sc-3"),
            duration: Duration::ZERO,
        };
        // The old content: an import of the fixture itself; the new one: of the replicated packing.
        assert!(case.run(&small).wait().unwrap().success());
        case.old = Assembly::read(&case.out).unwrap();
        let start = Instant::now();
        assert!(case.run(&case.data.clone()).wait().unwrap().success());
        case.duration = start.elapsed();
        case.new = Assembly::read(&case.out).unwrap();
        assert_ne!(case.old.particles.len(), case.new.particles.len());
        case
    }

    fn run(&self, source: &Path) -> std::process::Child {
        spawn(
            &self.tmp,
            &[
                "import",
                "--format",
                "lammps-data",
                "--atoms",
                source.to_str().unwrap(),
                "--out",
                self.out.to_str().unwrap(),
            ],
        )
    }

    /// Puts the old import back in place.
    fn reset(&self) {
        self.old.write_atomic(&self.out).unwrap();
    }

    /// Whether `out` is the old import or the complete new one (the whole assembly, provenance included).
    fn old_or_new(&self) -> bool {
        Assembly::read(&self.out).is_ok_and(|a| a == self.old || a == self.new)
    }
}

#[test]
fn import_killed_at_random_moments() {
    let dir = tempfile::tempdir().unwrap();
    let case = ImportCase::new(dir.path());
    let mut kills = Kills::at_random(
        runs(24),
        1812,
        case.duration,
        || case.reset(),
        || case.run(&case.data),
        || case.old_or_new(),
    );
    // The next run succeeds, writes the new import, and removes the killed runs' temporary directories.
    let next_ok = case.run(&case.data).wait().unwrap().success();
    let left = leftovers(dir.path());
    let final_ok =
        next_ok && Assembly::read(&case.out).is_ok_and(|a| a == case.new) && left.is_empty();
    if !final_ok {
        kills.fail(format!("next run: success {next_ok}, leftovers {left:?}"));
    }
    kills.finish(
        "kill-import",
        "SIGKILL of `import --format lammps-data` (16,000 particles) over an existing import",
        "the output is the old assembly or the complete new one; next run succeeds and removes the killed runs' temporary directories",
    );
}

#[test]
fn sigint_stops_an_import_at_once_with_the_same_guarantee() {
    let interrupts = runs(6);
    let dir = tempfile::tempdir().unwrap();
    let case = ImportCase::new(dir.path());
    let (mut failures, mut slowest) = (0, Duration::ZERO);
    let mut problems = Vec::new();
    for k in 0..interrupts {
        case.reset();
        let mut child = case.run(&case.data);
        // Spread over the run: reading, finding contacts, writing.
        std::thread::sleep(case.duration.mul_f64((k as f64 + 0.5) / interrupts as f64));
        let (status, stopped) = interrupt(&mut child);
        slowest = slowest.max(stopped);
        let ok = stopped_in_time(status, stopped) && case.old_or_new();
        if !ok {
            problems.push(format!("interrupt {k}: {status:?} after {stopped:?}"));
        }
        failures += usize::from(!ok);
    }
    let next_ok = case.run(&case.data).wait().unwrap().success();
    let left = leftovers(dir.path());
    if !(next_ok && left.is_empty()) {
        failures += 1;
        problems.push(format!("next run: success {next_ok}, leftovers {left:?}"));
    }
    record(
        "sigint-import",
        FaultRow {
            fault: "SIGINT (Ctrl-C) to `import` (16,000 particles) at spread moments of its run".into(),
            checked: "exit status 130 within 1 s of the signal; the output is the old assembly or the complete new one; next run succeeds, no temporaries".into(),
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
