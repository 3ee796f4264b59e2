//! Interrupted runs and full disks never lose data: a failed write leaves the old file and no temporary
//! file; a writing command killed at any moment leaves the old result or the complete new one.
//!
//! The full disk is simulated by an injected writer: /dev/full cannot serve, since the helper writes a
//! sibling and renames it, and a test run as root would replace the device node itself.

use std::fs;
use std::io::{self, Write};
use std::path::Path;
use std::process::Stdio;
use std::time::Instant;

use lafield::io::atomic;

use crate::common::{bin, copy_fixture, fixture, fixture_dir};

/// A writer that accepts `room` bytes, then fails like a full disk (ENOSPC).
struct FullDisk<'a> {
    inner: &'a mut dyn Write,
    room: usize,
}

impl Write for FullDisk<'_> {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        if self.room == 0 {
            return Err(io::Error::from_raw_os_error(libc::ENOSPC));
        }
        let n = buf.len().min(self.room);
        self.room -= n;
        self.inner.write(&buf[..n])
    }
    fn flush(&mut self) -> io::Result<()> {
        self.inner.flush()
    }
}

fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn a_full_disk_leaves_the_old_file_and_no_temporary() {
    let root = tempfile::tempdir().unwrap();
    let path = root.path().join("slice.json");
    atomic::write_atomic(&path, b"old complete content").unwrap();
    let new = vec![b'x'; 100_000];
    // Failing at the first byte, mid-buffer, and after the buffer's first flush.
    for room in [0, 10, 8192, 70_000] {
        let err = atomic::write_atomic_with(&path, |w| FullDisk { inner: w, room }.write_all(&new))
            .unwrap_err();
        assert_eq!(err.raw_os_error(), Some(libc::ENOSPC), "room {room}");
        assert_eq!(fs::read(&path).unwrap(), b"old complete content");
        assert_eq!(names(root.path()), ["slice.json"], "room {room}");
    }
    // And when the disk has room, the new content replaces the old whole.
    atomic::write_atomic_with(&path, |w| w.write_all(&new)).unwrap();
    assert_eq!(fs::read(&path).unwrap(), new);
}

/// Runs `args` to completion once (for its duration), then again, killed (SIGKILL) after each fraction of
/// that duration, calling `check` after every kill.
fn kill_at_several_points(args: &[&str], mut reset: impl FnMut(), mut check: impl FnMut(&str)) {
    reset();
    let start = Instant::now();
    let status = bin()
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .unwrap();
    assert!(status.success(), "{args:?}");
    let full = start.elapsed();
    check("complete run");
    for fraction in [0.0, 0.1, 0.3, 0.5, 0.7, 0.85, 0.95, 0.99] {
        reset();
        let mut child = bin()
            .args(args)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(full.mul_f64(fraction));
        let _ = child.kill();
        let _ = child.wait();
        check(&format!(
            "killed at {:.0} % of {:?}",
            100.0 * fraction,
            full
        ));
    }
}

/// Files in `dir` that are not leftovers of a killed writer (hidden `.NAME.tmp-…` names).
fn results(dir: &Path) -> Vec<String> {
    names(dir)
        .into_iter()
        .filter(|n| !atomic::is_temporary(n))
        // The entry locks (`.NAME.lock`, io::lock) stay beside their entries by design.
        .filter(|n| !(n.starts_with('.') && n.ends_with(".lock")))
        .collect()
}

#[test]
fn a_killed_partition_run_leaves_the_old_slice_or_the_new_one() {
    let root = tempfile::tempdir().unwrap();
    let out = root.path().join("slice.json");
    let assembly = fixture_dir("jammed-z6-500");
    let a = assembly.to_str().unwrap();
    let o = out.to_str().unwrap();
    // The old result: shells 1 only. The new one: shells 1..3.
    let old = |out: &Path| {
        let status = bin()
            .args([
                "predict",
                "--assembly",
                a,
                "--partition",
                "0/1",
                "--shells",
                "1",
            ])
            .args(["--out", out.to_str().unwrap(), "--json"])
            .stdout(Stdio::null())
            .status()
            .unwrap();
        assert!(status.success());
    };
    old(&out);
    let old_bytes = fs::read(&out).unwrap();
    kill_at_several_points(
        &[
            "predict",
            "--assembly",
            a,
            "--partition",
            "0/1",
            "--shells",
            "1..3",
            "--out",
            o,
            "--json",
        ],
        || fs::write(&out, &old_bytes).unwrap(),
        |when| {
            let slice = lafield::estimate::partition::read(&out)
                .unwrap_or_else(|e| panic!("{when}: the slice is unreadable: {e}"));
            let orders: Vec<usize> = slice.shells.iter().map(|s| s.m).collect();
            assert!(
                orders == [1] && fs::read(&out).unwrap() == old_bytes || orders == [1, 2, 3],
                "{when}: neither the old slice nor the new one ({orders:?})"
            );
            assert_eq!(results(root.path()), ["slice.json"], "{when}");
        },
    );
}

#[test]
fn a_killed_report_leaves_old_or_complete_files() {
    let root = tempfile::tempdir().unwrap();
    let fixtures = root.path().join("fixtures");
    for name in ["fcc-perturbed-3", "sc-3"] {
        copy_fixture(name, &fixtures.join(name), false);
    }
    let scene = root.path().join("scene.toml");
    fs::write(
        &scene,
        "[[assembly]]\nname = \"fcc-perturbed-3\"\npath = \"fixtures/fcc-perturbed-3\"\n\
         [[assembly]]\nname = \"sc-3\"\npath = \"fixtures/sc-3\"\n\
         [[run]]\nassemblies = [\"fcc-perturbed-3\", \"sc-3\"]\nkt_kn = [0.8]\nshells = [1, 2, 3]\n\
         estimators = [\"uniform\", \"exact\", \"laf\"]\ntruths = [\"exact\"]\n",
    )
    .unwrap();
    let out = root.path().join("report");
    fs::create_dir_all(&out).unwrap();
    let (old_md, old_json) = ("old report\n", "{\"old\": true}\n");
    let args = [
        "report",
        "--scene",
        scene.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--no-cache",
    ];
    kill_at_several_points(
        &args,
        || {
            fs::write(out.join("report.md"), old_md).unwrap();
            fs::write(out.join("results.json"), old_json).unwrap();
        },
        |when| {
            let md = fs::read_to_string(out.join("report.md")).unwrap();
            let json = fs::read_to_string(out.join("results.json")).unwrap();
            // A complete report names both fixtures; a complete JSON parses.
            assert!(
                md == old_md || md.contains("### fcc-perturbed-3") && md.contains("### sc-3"),
                "{when}: report.md is neither old nor complete"
            );
            assert!(
                json == old_json || serde_json::from_str::<serde_json::Value>(&json).is_ok(),
                "{when}: results.json is neither old nor complete"
            );
        },
    );
}

#[test]
fn a_killed_synth_leaves_the_old_assembly_or_the_new_one() {
    let root = tempfile::tempdir().unwrap();
    let out = root.path().join("packing");
    let old = lafield::io::assembly::Assembly::read(&fixture_dir("sc-3")).unwrap();
    let args = [
        "synth",
        "--kind",
        "jammed",
        "--particles",
        "300",
        "--phi",
        "0.66",
        "--seed",
        "3",
        "--force-tolerance",
        "1e-6",
        "--out",
        out.to_str().unwrap(),
    ];
    kill_at_several_points(
        &args,
        || old.write_atomic(&out).unwrap(),
        |when| {
            let a = lafield::io::assembly::Assembly::read(&out)
                .unwrap_or_else(|e| panic!("{when}: the assembly is unreadable: {e}"));
            assert!(
                a == old || a.particles.len() == 300,
                "{when}: neither the old assembly nor the new one"
            );
            assert_eq!(results(root.path()), ["packing"], "{when}");
        },
    );
}

#[test]
fn replacing_an_assembly_leaves_no_temporary_directory() {
    let root = tempfile::tempdir().unwrap();
    let out = root.path().join("a");
    for name in ["sc-3", "fcc-2"] {
        let a = fixture(name);
        a.write_atomic(&out).unwrap();
        assert_eq!(lafield::io::assembly::Assembly::read(&out).unwrap(), a);
        assert_eq!(names(root.path()), ["a"]);
    }
}
