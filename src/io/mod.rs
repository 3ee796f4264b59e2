//! The ways an assembly comes in and goes out: the directory format (read, validated, written), atomic
//! writes, and synthetic packings.

pub mod assembly;
pub mod atomic;
pub mod interrupt;
pub mod lock;
pub mod meaningful;
pub mod synth;
pub mod workdir;
