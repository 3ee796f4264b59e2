//! Shared by the fault tests (concurrency, kills, interrupts): their scene, signals, leftovers, and the
//! table of faults tried (`reports/faults/README.md`), written from what the tests actually ran.

use std::fs;
use std::path::{Path, PathBuf};
use std::process::Child;
use std::time::{Duration, Instant};

use super::{copy_fixture, root};

/// A scene of 10 jobs (2 kt/kn × (uniform, exact, laf 1..3)) on a scratch copy of `fixture` in `dir`.
pub fn scene(dir: &Path, fixture: &str) -> PathBuf {
    copy_fixture(fixture, &dir.join("a"), false);
    let scene = dir.join("s.toml");
    fs::write(
        &scene,
        "[[assembly]]\nname = \"a\"\npath = \"a\"\n[[run]]\nassemblies = [\"a\"]\nkt_kn = [0.2, 0.8]\n\
         shells = [1, 2, 3]\nestimators = [\"uniform\", \"exact\", \"laf\"]\ntruths = [\"exact\"]\n",
    )
    .unwrap();
    scene
}

/// Kills a child with `sig` after `delay` (or lets it finish first); whether it was killed.
pub fn kill_after(child: &mut Child, delay: Duration, sig: i32) -> bool {
    let start = Instant::now();
    while start.elapsed() < delay {
        if child.try_wait().unwrap().is_some() {
            return false;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    signal(child, sig);
    let _ = child.wait();
    true
}

/// Sends SIGINT to a child and waits up to 10 s for it to stop (then kills it: a run that ignores Ctrl-C
/// fails the check, it does not hang the suite); its exit status, if it stopped, and how long it took.
pub fn interrupt(child: &mut Child) -> (Option<std::process::ExitStatus>, Duration) {
    signal(child, libc::SIGINT);
    let sent = Instant::now();
    while sent.elapsed() < Duration::from_secs(10) {
        if let Some(s) = child.try_wait().unwrap() {
            return (Some(s), sent.elapsed());
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let _ = child.kill();
    let _ = child.wait();
    (None, sent.elapsed())
}

/// Whether an interrupted run stopped as Ctrl-C must: status 130 (or 0, had it finished before the signal
/// arrived) within 1 s.
pub fn stopped_in_time(status: Option<std::process::ExitStatus>, stopped: Duration) -> bool {
    status.is_some_and(|s| s.code() == Some(130) || s.success()) && stopped < Duration::from_secs(1)
}

/// What a series of random kills found.
pub struct Kills {
    /// Runs killed.
    pub runs: usize,
    /// Runs killed before they ended.
    pub killed: usize,
    pub failures: usize,
    pub problems: Vec<String>,
}

impl Kills {
    /// `runs` times: `reset`, `start` a run, SIGKILL it at a random fraction in `0..1.1` of `duration`
    /// (seeded by `seed`), and count a failure when `intact` (the outputs are the old or the complete new
    /// ones) is false.
    pub fn at_random(
        runs: usize,
        seed: u64,
        duration: Duration,
        mut reset: impl FnMut(),
        mut start: impl FnMut() -> Child,
        mut intact: impl FnMut() -> bool,
    ) -> Self {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let mut kills = Kills {
            runs,
            killed: 0,
            failures: 0,
            problems: Vec::new(),
        };
        for k in 0..runs {
            reset();
            let mut child = start();
            let delay = duration.mul_f64(rng.random_range(0.0..1.1));
            kills.killed += usize::from(kill_after(&mut child, delay, libc::SIGKILL));
            if !intact() {
                kills.fail(format!(
                    "kill {k}: the output is neither the old one nor the complete new one"
                ));
            }
        }
        kills
    }

    /// Counts a failure with its description.
    pub fn fail(&mut self, problem: String) {
        self.failures += 1;
        self.problems.push(problem);
    }

    /// Records the row `id` (the fault described with how many runs were killed before they ended), then
    /// asserts that nothing failed and that at least half of the runs were killed before they ended.
    pub fn finish(self, id: &str, fault: &str, checked: &str) {
        let (killed, runs) = (self.killed, self.runs);
        record(
            id,
            FaultRow {
                fault: format!("{fault} ({killed} of {runs} killed before they ended)"),
                checked: checked.into(),
                cases: 1,
                runs,
                failures: self.failures,
            },
        );
        assert_eq!(self.failures, 0, "{:#?}", self.problems);
        assert!(
            killed >= runs / 2,
            "only {killed} of {runs} runs were killed before ending"
        );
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
    // Tests running at once (threads of this binary, or another `cargo test`) record at once: one writes the table
    // at a time.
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
         Written by the tests (`tests/it/concurrency.rs`, `tests/it/kills.rs`, through `tests/common/faults.rs`) \
         from what they ran; not edited by hand. A row appears once its test has run on this checkout \
         (`cargo test --release --test it -- concurrency:: kills::`; the DEM rows need `--features external-dem`). \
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
