//! The ways an assembly comes in and goes out: the directory format (read, validated, written), the
//! precision of limited-precision files, importers of DEM users' files, VTK output for ParaView, and atomic writes.

pub mod assembly;
pub mod atomic;
pub mod digest;
pub mod import;
pub mod interrupt;
pub mod lock;
pub mod precision;
pub mod vtk;
pub mod workdir;
