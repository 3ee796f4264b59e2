//! Private work directories (DEM scripts, logs, dumps) that a killed run cannot leave behind for good, and
//! DEM child processes that do not outlive the run.
//!
//! A work directory is `lafield-work-PID-N` in the system temporary directory (`TMPDIR`), owned through a
//! `flock` on its sibling `lafield-work-PID-N.lock`. The kernel releases that lock when the owner dies, however
//! it dies, so the next run recognises a stale directory by a lock it can take, and removes it: never a
//! live run's (its lock is held), and a reused pid does not matter (the lock, not the pid, decides).

use std::fs::{self, File, OpenOptions};
use std::io;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};

const PREFIX: &str = "lafield-work-";

static COUNTER: AtomicU64 = AtomicU64::new(0);

/// The work directories this process owns now, for the interrupt handler to remove.
static LIVE: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

/// A private work directory, removed on drop (or by the next run if this one is killed).
#[derive(Debug)]
pub struct WorkDir {
    path: PathBuf,
    lock_path: PathBuf,
    _owner: File,
}

impl WorkDir {
    /// Removes the stale work directories of dead runs, then makes a new one in the temporary directory.
    pub fn new() -> io::Result<Self> {
        Self::new_in(&std::env::temp_dir())
    }

    /// As [`WorkDir::new`], under `parent`.
    pub fn new_in(parent: &Path) -> io::Result<Self> {
        remove_stale(parent);
        loop {
            let n = COUNTER.fetch_add(1, Ordering::Relaxed);
            let name = format!("{PREFIX}{}-{n}", std::process::id());
            let lock_path = parent.join(format!("{name}.lock"));
            // `create_new`: never an existing lock file (a dead run with this pid may have left one, and a
            // cleaner may be about to delete it).
            let owner = match OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(&lock_path)
            {
                Ok(f) => f,
                Err(e) if e.kind() == io::ErrorKind::AlreadyExists => continue,
                Err(e) => return Err(e),
            };
            owner.lock()?;
            let path = parent.join(&name);
            if let Err(e) = fs::create_dir(&path) {
                let _ = fs::remove_file(&lock_path);
                if e.kind() == io::ErrorKind::AlreadyExists {
                    continue;
                }
                return Err(e);
            }
            LIVE.lock()
                .unwrap_or_else(|p| p.into_inner())
                .push(path.clone());
            return Ok(Self {
                path,
                lock_path,
                _owner: owner,
            });
        }
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for WorkDir {
    fn drop(&mut self) {
        let _ = fs::remove_dir_all(&self.path);
        let _ = fs::remove_file(&self.lock_path);
        LIVE.lock()
            .unwrap_or_else(|p| p.into_inner())
            .retain(|p| p != &self.path);
    }
}

/// Removes every work directory under `parent` whose owner is dead (its lock can be taken); returns how many.
pub fn remove_stale(parent: &Path) -> usize {
    let Ok(entries) = fs::read_dir(parent) else {
        return 0;
    };
    let mut removed = 0;
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(dir_name) = name
            .strip_prefix(PREFIX)
            .and_then(|rest| rest.strip_suffix(".lock"))
            .map(|rest| format!("{PREFIX}{rest}"))
        else {
            continue;
        };
        let Ok(file) = OpenOptions::new().write(true).open(e.path()) else {
            continue;
        };
        if file.try_lock().is_err() {
            continue; // a live owner
        }
        let dir = parent.join(dir_name);
        if !dir.exists() || fs::remove_dir_all(&dir).is_ok() {
            // Removed while holding the lock: the name is never reused (`create_new` above).
            let _ = fs::remove_file(e.path());
            removed += 1;
        }
    }
    removed
}

/// Removes this process's live work directories (the interrupt handler, just before exiting).
pub fn remove_own() {
    let live = LIVE.lock().unwrap_or_else(|p| p.into_inner());
    for path in live.iter() {
        let _ = fs::remove_dir_all(path);
        let _ = fs::remove_file(path.with_extension("lock"));
    }
}

/// Makes a child process die with this one: `PR_SET_PDEATHSIG` sends it SIGKILL when the thread that
/// spawned it ends, so a DEM run of a killed lafield does not go on writing into a removed directory.
pub fn die_with_parent(command: &mut std::process::Command) {
    #[cfg(target_os = "linux")]
    {
        use std::os::unix::process::CommandExt;
        // SAFETY: prctl is async-signal-safe and touches only the child's own state.
        unsafe {
            command.pre_exec(|| {
                if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) != 0 {
                    return Err(io::Error::last_os_error());
                }
                Ok(())
            });
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = command;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_work_dir_is_removed_on_drop_and_a_dead_owners_by_the_next_run() {
        let root = tempfile::tempdir().unwrap();
        let w = WorkDir::new_in(root.path()).unwrap();
        fs::write(w.path().join("f"), "x").unwrap();
        // A live owner's directory is kept by a cleaner.
        assert_eq!(remove_stale(root.path()), 0);
        let kept = w.path().to_path_buf();
        drop(w);
        assert!(!kept.exists());
        // A dead owner's leftovers: the directory and an unlocked lock file.
        let dead = root.path().join(format!("{PREFIX}4000000-0"));
        fs::create_dir(&dead).unwrap();
        fs::write(dead.join("dump"), "half").unwrap();
        fs::write(root.path().join(format!("{PREFIX}4000000-0.lock")), "").unwrap();
        let w = WorkDir::new_in(root.path()).unwrap();
        assert!(!dead.exists());
        let names: Vec<_> = fs::read_dir(root.path()).unwrap().flatten().collect();
        assert_eq!(
            names.len(),
            2,
            "only the new directory and its lock: {names:?}"
        );
        drop(w);
    }
}
