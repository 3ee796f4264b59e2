//! Progress of long computations, reported to whoever runs them: the library only reports through this
//! trait, the binary draws it (indicatif), tests and other callers pass [`Silent`].

/// Receives the progress of a long computation; every method does nothing unless overridden. `Sync`:
/// the LAF shells report from many threads at once.
pub trait Progress: Sync {
    /// A task of `len` steps begins (`len = 0`: of unknown length), described by `label`.
    fn start(&self, _label: &str, _len: u64) {}
    /// One more step of the current task is done.
    fn step(&self) {}
    /// What the current task is doing now.
    fn message(&self, _text: &str) {}
    /// The current task is over.
    fn finish(&self) {}
    /// A line worth telling the user between tasks (what is being generated or probed live).
    fn note(&self, _text: &str) {}
}

/// Reports nothing.
#[derive(Clone, Copy, Debug, Default)]
pub struct Silent;

impl Progress for Silent {}
