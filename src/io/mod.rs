//! The ways an assembly comes in and goes out: the directory format (read, validated, written) and atomic
//! writes.

pub mod assembly;
pub mod atomic;
