//! One advisory lock per cache entry, so that concurrent runs (two reports on one `OUT/cache`, a report
//! and a probe on one `fixtures/*/probes/`, job-array tasks) compute an expensive entry once: the first
//! takes the lock and computes, the others wait on it and then read the first's result.
//!
//! The lock is the kernel's `flock` on a hidden sibling `.NAME.lock` (`std::fs::File::lock`). Stale-lock
//! rule: there is none to apply, because the kernel releases a `flock` when its holder's last descriptor
//! closes, which includes a holder killed by SIGKILL or the OOM killer; a lock file left on disk by a dead
//! holder is unlocked and the next run simply takes it. (Lock files are never deleted: deleting one while
//! another process waits on it would let a third lock a fresh file and both would compute.) The holder's
//! pid is written into the file only to name it in the "waiting" message.
//!
//! Because every writer of an entry holds its lock, the holder may also remove the entry's leftover
//! temporary files (`.NAME.tmp-…`, `atomic`) of killed writers: nobody else can be writing them.

use std::fs::{self, File, OpenOptions};
use std::io::{self, Read, Seek, Write};
use std::path::{Path, PathBuf};

/// An exclusive lock on one entry, released on drop (or by the kernel if the process dies).
#[derive(Debug)]
pub struct EntryLock {
    file: File,
    path: PathBuf,
}

/// The lock file of `entry`: `.NAME.lock` beside it.
pub fn lock_path(entry: &Path) -> PathBuf {
    let name = entry
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "entry".into());
    entry.with_file_name(format!(".{name}.lock"))
}

impl EntryLock {
    /// Takes the lock of `entry`, waiting for another holder; `on_wait` is called once (with the holder's
    /// pid if it wrote one) before waiting, so the user learns why nothing happens.
    pub fn acquire(entry: &Path, on_wait: impl FnOnce(Option<u32>)) -> io::Result<Self> {
        let path = lock_path(entry);
        if let Some(dir) = path.parent() {
            fs::create_dir_all(dir)?;
        }
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)?;
        match file.try_lock() {
            Ok(()) => {}
            Err(fs::TryLockError::WouldBlock) => {
                let mut text = String::new();
                let _ = file.read_to_string(&mut text);
                on_wait(text.trim().parse().ok());
                file.lock()?;
            }
            Err(fs::TryLockError::Error(e)) => return Err(e),
        }
        // Best effort: the pid only names the holder in other runs' messages.
        let _ = file.set_len(0);
        let _ = file.rewind();
        let _ = write!(file, "{}", std::process::id());
        let _ = file.flush();
        Ok(Self { file, path })
    }

    /// Takes the lock only if it is free (`None` when another process holds it).
    pub fn try_acquire(entry: &Path) -> io::Result<Option<Self>> {
        let path = lock_path(entry);
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)?;
        match file.try_lock() {
            Ok(()) => Ok(Some(Self { file, path })),
            Err(fs::TryLockError::WouldBlock) => Ok(None),
            Err(fs::TryLockError::Error(e)) => Err(e),
        }
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Removes the leftover temporary files and directories of `entry` (`.NAME.tmp-…`), which only a
    /// killed writer leaves: every writer holds this lock, so none can be in progress. Returns how many.
    pub fn remove_stale_temporaries(&self, entry: &Path) -> usize {
        let Some(name) = entry.file_name().map(|n| n.to_string_lossy().into_owned()) else {
            return 0;
        };
        let prefix = format!(".{name}.tmp-");
        let dir = entry
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        let Ok(entries) = fs::read_dir(dir) else {
            return 0;
        };
        let mut removed = 0;
        for e in entries.flatten() {
            if !e.file_name().to_string_lossy().starts_with(&prefix) {
                continue;
            }
            let path = e.path();
            let gone = if path.is_dir() {
                fs::remove_dir_all(&path)
            } else {
                fs::remove_file(&path)
            };
            removed += usize::from(gone.is_ok());
        }
        removed
    }
}

impl EntryLock {
    /// Removes every temporary name (`atomic::is_temporary`) in `dir`: right only when every writer in
    /// `dir` holds this lock (a report's OUT). Returns how many.
    pub fn remove_temporaries_in(&self, dir: &Path) -> usize {
        let Ok(entries) = fs::read_dir(dir) else {
            return 0;
        };
        let mut removed = 0;
        for e in entries.flatten() {
            if !crate::io::atomic::is_temporary(&e.file_name().to_string_lossy()) {
                continue;
            }
            let path = e.path();
            let gone = if path.is_dir() {
                fs::remove_dir_all(&path)
            } else {
                fs::remove_file(&path)
            };
            removed += usize::from(gone.is_ok());
        }
        removed
    }
}

impl Drop for EntryLock {
    fn drop(&mut self) {
        // Closing the descriptor releases the lock anyway; unlocking first makes the intent explicit.
        let _ = self.file.unlock();
    }
}

/// The cached value of `entry`, or the one `compute` makes and `store` writes, computed by one process at
/// a time: a hit is read without locking (entries are replaced atomically, so a reader sees an old or a
/// complete new one); on a miss the lock is taken and the entry read again, because the run that held
/// the lock may just have written it. Returns the value and whether it came from the cache.
pub fn cached_or_compute<T, E>(
    entry: &Path,
    read: impl Fn() -> Option<T>,
    compute: impl FnOnce() -> Result<T, E>,
    store: impl FnOnce(&T) -> Result<(), E>,
    lock_error: impl FnOnce(io::Error) -> E,
) -> Result<(T, bool), E> {
    if let Some(hit) = read() {
        return Ok((hit, true));
    }
    let lock = EntryLock::acquire(entry, |pid| {
        eprintln!(
            "waiting for {} to finish {} (it holds {})",
            pid.map_or("another run".to_string(), |p| format!("process {p}")),
            entry.display(),
            lock_path(entry).display()
        );
    })
    .map_err(lock_error)?;
    if let Some(hit) = read() {
        return Ok((hit, true));
    }
    lock.remove_stale_temporaries(entry);
    let value = compute()?;
    store(&value)?;
    drop(lock);
    Ok((value, false))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};

    #[test]
    fn a_held_lock_is_not_taken_twice_and_is_free_after_drop() {
        let dir = tempfile::tempdir().unwrap();
        let entry = dir.path().join("a.json");
        let held = EntryLock::acquire(&entry, |_| panic!("free lock")).unwrap();
        // flock locks belong to the open file description: a second open in this process conflicts too.
        assert!(EntryLock::try_acquire(&entry).unwrap().is_none());
        drop(held);
        assert!(EntryLock::try_acquire(&entry).unwrap().is_some());
    }

    #[test]
    fn concurrent_threads_compute_an_entry_once() {
        let dir = tempfile::tempdir().unwrap();
        let entry = dir.path().join("e.json");
        let computed = AtomicUsize::new(0);
        std::thread::scope(|s| {
            for _ in 0..8 {
                s.spawn(|| {
                    let (v, _) = cached_or_compute(
                        &entry,
                        || fs::read_to_string(&entry).ok(),
                        || {
                            computed.fetch_add(1, Ordering::SeqCst);
                            std::thread::sleep(std::time::Duration::from_millis(50));
                            Ok::<_, io::Error>("value".to_string())
                        },
                        |v| crate::io::atomic::write_atomic(&entry, v.as_bytes()),
                        |e| e,
                    )
                    .unwrap();
                    assert_eq!(v, "value");
                });
            }
        });
        assert_eq!(computed.load(Ordering::SeqCst), 1);
    }

    #[test]
    fn the_holder_removes_temporaries_of_killed_writers() {
        let dir = tempfile::tempdir().unwrap();
        let entry = dir.path().join("e.json");
        fs::write(dir.path().join(".e.json.tmp-99999-0"), "half").unwrap();
        fs::create_dir(dir.path().join(".e.json.tmp-99999-1")).unwrap();
        fs::write(dir.path().join(".other.json.tmp-99999-0"), "not ours").unwrap();
        let lock = EntryLock::acquire(&entry, |_| {}).unwrap();
        assert_eq!(lock.remove_stale_temporaries(&entry), 2);
        assert!(dir.path().join(".other.json.tmp-99999-0").exists());
    }
}
