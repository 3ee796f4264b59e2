//! Shared by the fault tests (concurrency, kills, interrupts): scratch copies of fixtures, the built binary,
//! and the table of faults tried (`reports/faults/README.md`), written from what the tests actually ran.
#![allow(dead_code)]

use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

/// The repository.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The built binary, with `TMPDIR` set to `tmp` so that work directories of killed runs can be counted.
pub fn bin(tmp: &Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_lafield-validate"));
    c.env("TMPDIR", tmp);
    c
}

/// Starts the binary with `args`, output captured.
pub fn spawn(tmp: &Path, args: &[&str]) -> Child {
    bin(tmp)
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the built binary starts")
}

/// Copies a fixture's three files (and its recorded probes, if `probes`) to `to`.
pub fn copy_fixture(name: &str, to: &Path, probes: bool) {
    let from = root().join("fixtures").join(name);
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

/// How many runs of each fault: `LAFIELD_FAULT_RUNS` scales the default (e.g. 10 for a long soak).
pub fn runs(default: usize) -> usize {
    let scale: usize = std::env::var("LAFIELD_FAULT_RUNS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1);
    default * scale.max(1)
}

/// Every temporary name (`.X.tmp-…`) and every work directory (`lafield-work-…`) under `dir`, recursively.
pub fn leftovers(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let Ok(entries) = fs::read_dir(dir) else {
        return out;
    };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if lafield::io::atomic::is_temporary(&name) || name.starts_with("lafield-work-") {
            out.push(e.path());
        } else if e.path().is_dir() {
            out.extend(leftovers(&e.path()));
        }
    }
    out
}

/// Sends `signal` to a child.
pub fn signal(child: &Child, signal: i32) {
    // SAFETY: kill has no memory effects.
    unsafe {
        libc::kill(child.id() as libc::pid_t, signal);
    }
}

/// One row of the faults table.
#[derive(serde::Serialize, serde::Deserialize)]
pub struct FaultRow {
    /// What was done.
    pub fault: String,
    /// What was checked afterwards.
    pub checked: String,
    /// Distinct situations (commands, fixtures).
    pub cases: usize,
    /// Times it was done.
    pub runs: usize,
    /// Runs after which a check failed.
    pub failures: usize,
}

/// Records a row (`target/faults/<id>.json`) and rewrites `reports/faults/README.md` from every row recorded.
/// Call it before asserting, so a failing fault is in the table with its failures.
pub fn record(id: &str, row: FaultRow) {
    let rows_dir = root().join("target").join("faults");
    fs::create_dir_all(&rows_dir).unwrap();
    lafield::io::atomic::write_atomic(
        &rows_dir.join(format!("{id}.json")),
        serde_json::to_string_pretty(&row).unwrap().as_bytes(),
    )
    .unwrap();
    // Tests of several binaries record at once: one writes the table at a time.
    let table = root().join("reports").join("faults").join("README.md");
    fs::create_dir_all(table.parent().unwrap()).unwrap();
    let _lock = lafield::io::lock::EntryLock::acquire(&table, |_| {}).unwrap();
    let mut rows: Vec<(String, FaultRow)> = fs::read_dir(&rows_dir)
        .unwrap()
        .flatten()
        .filter(|e| e.path().extension().is_some_and(|x| x == "json"))
        .filter_map(|e| {
            let text = fs::read_to_string(e.path()).ok()?;
            let id = e.path().file_stem()?.to_string_lossy().into_owned();
            Some((id, serde_json::from_str(&text).ok()?))
        })
        .collect();
    rows.sort_by(|a, b| a.0.cmp(&b.0));
    let mut md = String::from(
        "# Faults tried\n\n\
         Written by the tests (`tests/concurrency.rs`, `tests/kills.rs`, through `tests/faults/mod.rs`) from what \
         they ran; not edited by hand. A row appears once its test has run on this checkout \
         (`cargo test --release --test concurrency --test kills`; the DEM rows need `--features external-dem`). \
         `LAFIELD_FAULT_RUNS=N` multiplies the runs.\n\n\
         | id | fault | checked afterwards | cases | runs | failures |\n|---|---|---|---|---|---|\n",
    );
    for (id, r) in &rows {
        md.push_str(&format!(
            "| {id} | {} | {} | {} | {} | {} |\n",
            r.fault, r.checked, r.cases, r.runs, r.failures
        ));
    }
    lafield::io::atomic::write_atomic(&table, md.as_bytes()).unwrap();
}
