//! Ctrl-C (SIGINT, and SIGTERM): stop at once with the guarantee a SIGKILL has, and tidier.
//!
//! Every output is replaced atomically and every lock is the kernel's, so stopping at any instant leaves
//! each entry old or complete new (the SIGKILL tests show it). The handler therefore does not wait for a
//! work item to end (a LAF pass on a large assembly or a DEM relaxation can take minutes): it kills the
//! DEM child processes it knows, removes this run's work directories, and exits with status 130, within
//! milliseconds. Atomic temporaries it interrupts are removed by the next writer of the entry.

use std::io::Write;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};

static INTERRUPTED: AtomicBool = AtomicBool::new(false);
static CHILDREN: Mutex<Vec<u32>> = Mutex::new(Vec::new());

/// Installs the handler (the binary does, once).
pub fn install() -> Result<(), ctrlc::Error> {
    ctrlc::set_handler(|| {
        INTERRUPTED.store(true, Ordering::SeqCst);
        let children = CHILDREN.lock().unwrap_or_else(|p| p.into_inner());
        for &pid in children.iter() {
            // SAFETY: kill has no memory effects; a pid that has exited since is at worst ESRCH.
            unsafe {
                libc::kill(pid as libc::pid_t, libc::SIGKILL);
            }
        }
        drop(children);
        crate::io::workdir::remove_own();
        // Not eprintln!: it panics when stderr is a closed pipe (`| head`), which would end this thread
        // and leave the run going with no handler.
        let _ = writeln!(
            std::io::stderr(),
            "interrupted: stopped; every cache entry and output is the old or the complete new one"
        );
        // _exit: no atexit handlers or stdout flush that could wait on a lock the main thread holds.
        // SAFETY: terminates the process.
        unsafe { libc::_exit(130) }
    })
}

/// Whether Ctrl-C was pressed (for loops that want to stop between items before the handler exits).
pub fn interrupted() -> bool {
    INTERRUPTED.load(Ordering::SeqCst)
}

/// Registers a running child process to be killed on interrupt; unregistered when the guard drops.
pub struct ChildGuard(u32);

impl ChildGuard {
    /// Registers `pid`.
    pub fn new(pid: u32) -> Self {
        CHILDREN.lock().unwrap_or_else(|p| p.into_inner()).push(pid);
        Self(pid)
    }
}

impl Drop for ChildGuard {
    fn drop(&mut self) {
        CHILDREN
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .retain(|&p| p != self.0);
    }
}
