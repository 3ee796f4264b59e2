//! Atomic replacement of files and directories: write a temporary sibling, flush it to the disk, rename it
//! over the target. A reader (or a run after a crash, a kill or a full disk) sees the old content or the
//! complete new one, never a mixture; a failed write removes its temporary file.
//!
//! Temporary names start with `.` and contain `.tmp-`, so that directory scans for results (`*.json`,
//! assembly directories) never pick them up, and `.gitignore` keeps them out of the repository.

use std::fs::{self, File, OpenOptions};
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// Distinguishes the temporary files of concurrent writers in one process (threads writing siblings).
static COUNTER: AtomicU64 = AtomicU64::new(0);

/// Replaces `path` by `bytes` atomically (temporary sibling, fsync, rename, fsync of the directory).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> io::Result<()> {
    write_atomic_with(path, |w| w.write_all(bytes))
}

/// Replaces `path` by whatever `fill` writes, atomically; if `fill` or any later step fails, `path` is
/// untouched and the temporary file is removed. Tests pass a `fill` that fails like a full disk.
pub fn write_atomic_with(
    path: &Path,
    fill: impl FnOnce(&mut dyn Write) -> io::Result<()>,
) -> io::Result<()> {
    let (dir, tmp, mut file) = create_sibling(path)?;
    let result = (|| {
        {
            // Buffered so that a streaming `fill` costs few system calls; the flush reports a late ENOSPC.
            let mut writer = io::BufWriter::new(&mut file);
            fill(&mut writer)?;
            writer.flush()?;
        }
        // Without the fsync a crash after the rename can leave a renamed but empty file (ext4, xfs).
        file.sync_all()?;
        drop(file);
        fs::rename(&tmp, path)?;
        sync_dir(&dir);
        Ok(())
    })();
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result
}

/// Replaces the directory `dir` by the one `fill` populates (given an empty temporary sibling directory),
/// atomically where the file system can exchange two names (Linux `renameat2(RENAME_EXCHANGE)`), else by
/// two renames with the old directory kept under a hidden name until the new one is in place.
pub fn replace_dir<E>(
    dir: &Path,
    fill: impl FnOnce(&Path) -> Result<(), E>,
    io_error: impl Fn(&Path, io::Error) -> E,
) -> Result<(), E> {
    let parent = parent_of(dir);
    fs::create_dir_all(&parent).map_err(|e| io_error(&parent, e))?;
    let tmp = temporary_name(dir);
    fs::create_dir(&tmp).map_err(|e| io_error(&tmp, e))?;
    let result = fill(&tmp).and_then(|()| swap_in(&tmp, dir).map_err(|e| io_error(dir, e)));
    // After a successful swap `tmp` holds the old directory; after a failure, the partial new one.
    let _ = fs::remove_dir_all(&tmp);
    if result.is_ok() {
        sync_dir(&parent);
    }
    result
}

/// Puts the directory `tmp` at `dir`; afterwards `tmp` holds the old directory (or does not exist).
fn swap_in(tmp: &Path, dir: &Path) -> io::Result<()> {
    if !dir.exists() {
        return fs::rename(tmp, dir);
    }
    if exchange(tmp, dir).is_ok() {
        return Ok(());
    }
    // No atomic exchange here (an old kernel or a file system without it): the old directory moves to a
    // hidden sibling first, so a crash between the two renames leaves it recoverable, never destroyed.
    let old = temporary_name(dir);
    fs::rename(dir, &old)?;
    if let Err(e) = fs::rename(tmp, dir) {
        let _ = fs::rename(&old, dir);
        return Err(e);
    }
    fs::rename(&old, tmp)
}

#[cfg(target_os = "linux")]
fn exchange(a: &Path, b: &Path) -> io::Result<()> {
    use std::os::unix::ffi::OsStrExt;
    let c = |p: &Path| {
        std::ffi::CString::new(p.as_os_str().as_bytes())
            .map_err(|e| io::Error::new(io::ErrorKind::InvalidInput, e))
    };
    let (ca, cb) = (c(a)?, c(b)?);
    // SAFETY: both are valid NUL-terminated paths that live across the call.
    let rc = unsafe {
        libc::renameat2(
            libc::AT_FDCWD,
            ca.as_ptr(),
            libc::AT_FDCWD,
            cb.as_ptr(),
            libc::RENAME_EXCHANGE,
        )
    };
    if rc == 0 {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}

#[cfg(not(target_os = "linux"))]
fn exchange(_: &Path, _: &Path) -> io::Result<()> {
    Err(io::Error::from(io::ErrorKind::Unsupported))
}

/// Whether a file name is one of this module's temporary names (left behind only by a killed process).
pub fn is_temporary(name: &str) -> bool {
    name.starts_with('.') && name.contains(".tmp-")
}

fn parent_of(path: &Path) -> PathBuf {
    path.parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."))
        .to_path_buf()
}

/// A hidden sibling name unique to this process and call: `.NAME.tmp-PID-N`.
fn temporary_name(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".into());
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    parent_of(path).join(format!(".{name}.tmp-{}-{n}", std::process::id()))
}

/// Creates a new temporary sibling file of `path` (never an existing one: `create_new`).
fn create_sibling(path: &Path) -> io::Result<(PathBuf, PathBuf, File)> {
    let dir = parent_of(path);
    loop {
        let tmp = temporary_name(path);
        match OpenOptions::new().write(true).create_new(true).open(&tmp) {
            Ok(file) => return Ok((dir, tmp, file)),
            // A leftover of a killed process with the same pid: take the next number.
            Err(e) if e.kind() == io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(e),
        }
    }
}

/// Makes a rename durable; best effort (some file systems refuse to open or sync a directory).
fn sync_dir(dir: &Path) {
    if let Ok(d) = File::open(dir) {
        let _ = d.sync_all();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replaces_and_leaves_no_temporary() {
        let root = tempfile::tempdir().unwrap();
        let path = root.path().join("a.json");
        write_atomic(&path, b"old").unwrap();
        write_atomic(&path, b"new").unwrap();
        assert_eq!(fs::read(&path).unwrap(), b"new");
        assert_eq!(fs::read_dir(root.path()).unwrap().count(), 1);
    }

    #[test]
    fn a_directory_is_swapped_whole() {
        let root = tempfile::tempdir().unwrap();
        let dir = root.path().join("d");
        let io = |_: &Path, e: io::Error| e;
        for text in ["one", "two"] {
            replace_dir(&dir, |tmp| fs::write(tmp.join("f"), text), io).unwrap();
            assert_eq!(fs::read_to_string(dir.join("f")).unwrap(), text);
        }
        let failed = replace_dir(
            &dir,
            |tmp| {
                fs::write(tmp.join("f"), "half")?;
                Err(io::Error::other("disk full"))
            },
            io,
        );
        assert!(failed.is_err());
        assert_eq!(fs::read_to_string(dir.join("f")).unwrap(), "two");
        assert_eq!(fs::read_dir(root.path()).unwrap().count(), 1);
    }
}
