//! The integration tests, one crate (`autotests = false` in Cargo.toml): one binary to link, and the
//! helpers of `tests/common` compiled once. A module per concern; `cargo test --release --test it MODULE::`
//! runs one. Modules that run YADE or LIGGGHTS are behind the feature `external-dem`.

#[path = "../common/mod.rs"]
mod common;

mod assembly_rows;
mod atomic_writes;
mod bad_input;
mod bounds;
mod cache_keys;
mod cli;
mod cli_errors;
mod closed_forms;
mod concurrency;
mod dem_plumbing;
mod extremes;
#[cfg(feature = "external-dem")]
mod import_dem;
mod import_formats;
mod invariance;
mod kills;
#[cfg(feature = "external-dem")]
mod liggghts;
mod limited_precision;
mod paper_claims;
mod partition;
mod planar;
mod probe_keys;
mod reader_fuzz;
mod report;
mod scale;
mod snapshots;
mod stability;
#[cfg(feature = "external-dem")]
mod strain_auto;
mod vtk;
#[cfg(feature = "external-dem")]
mod yade;
#[cfg(feature = "external-dem")]
mod yade_prestress;
