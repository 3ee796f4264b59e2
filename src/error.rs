//! Typed errors of the library: every message names the file, the line and the particle where it applies.

use std::path::PathBuf;

/// Why an assembly directory could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum AssemblyError {
    #[error("{path}: cannot read: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: cannot write: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}:{line}: malformed CSV: {message}")]
    Csv {
        path: PathBuf,
        line: u64,
        message: String,
    },
    #[error("{path}:1: missing column `{column}` (header is `{header}`)")]
    MissingColumn {
        path: PathBuf,
        column: &'static str,
        header: String,
    },
    #[error("{path}:{line}: column `{column}`: `{value}` is not a number")]
    NotANumber {
        path: PathBuf,
        line: u64,
        column: String,
        value: String,
    },
    #[error("{path}:{line}: column `{column}` is `{value}`: only finite numbers are allowed")]
    NotFinite {
        path: PathBuf,
        line: u64,
        column: String,
        value: String,
    },
    #[error("{path}:{line}: column `{column}`: `{value}` is not an integer")]
    NotAnInteger {
        path: PathBuf,
        line: u64,
        column: String,
        value: String,
    },
    #[error("{path}:{line}: particle {id}: radius {radius:?} is not positive")]
    NonPositiveRadius {
        path: PathBuf,
        line: u64,
        id: i64,
        radius: f64,
    },
    #[error("{path}:{line}: particle id {id} is already defined on line {first_line}")]
    DuplicateParticle {
        path: PathBuf,
        line: u64,
        id: i64,
        first_line: u64,
    },
    #[error("{path}: no particles")]
    NoParticles { path: PathBuf },
    #[error("{path}:{line}: contact {p}-{q} refers to unknown particle id {id}")]
    UnknownParticle {
        path: PathBuf,
        line: u64,
        p: i64,
        q: i64,
        id: i64,
    },
    #[error("{path}:{line}: self-contact of particle {id} (shift {shift:?})")]
    SelfContact {
        path: PathBuf,
        line: u64,
        id: i64,
        shift: [i32; 3],
    },
    #[error(
        "{path}:{line}: duplicate contact {p}-{q} shift {shift:?} (the same pair and image as line {first_line})"
    )]
    DuplicateContact {
        path: PathBuf,
        line: u64,
        p: i64,
        q: i64,
        shift: [i32; 3],
        first_line: u64,
    },
    #[error("{path}:{line}: contact {p}-{q}: zero-length branch vector")]
    ZeroBranch {
        path: PathBuf,
        line: u64,
        p: i64,
        q: i64,
    },
    #[error(
        "{path}:{line}: contact {p}-{q}: particles do not touch: gap {gap:.6e} (|l| = {length:?}, R_p + R_q = {reach:?}, tolerance {tolerance:.1e} relative)"
    )]
    NotTouching {
        path: PathBuf,
        line: u64,
        p: i64,
        q: i64,
        gap: f64,
        length: f64,
        reach: f64,
        tolerance: f64,
    },
    #[error("{path}: invalid JSON: {message}")]
    Json { path: PathBuf, message: String },
    #[error("{path}: `cell` {message}")]
    BadCell { path: PathBuf, message: String },
    #[error(
        "{path}: the cell is singular (det H = {det:e}); its columns must be three independent cell vectors"
    )]
    SingularCell { path: PathBuf, det: f64 },
}

/// Why a prediction could not be made.
#[derive(Debug, thiserror::Error)]
pub enum PredictError {
    #[error(
        "the network has no particles left after removing rattlers (particles with < 3 contacts)"
    )]
    EmptyNetwork,
    #[error("kt/kn = {0} is not allowed: it must be finite and >= 0")]
    BadStiffnessRatio(f64),
    #[error("kn = {0} is not allowed: it must be finite and > 0")]
    BadNormalStiffness(f64),
    #[error("shell order {0} is not allowed: it must be at least 1")]
    BadShellOrder(usize),
    #[error(
        "the {0:?} convention gives a non-symmetric stiffness: shells (and energy bounds) need a symmetric one; use --shells none"
    )]
    AsymmetricShells(crate::contact::Convention),
    #[error(
        "the exact solve did not converge: relative residual {residual:.3e} after {iterations} iterations (target {target:.1e})"
    )]
    NotConverged {
        residual: f64,
        iterations: usize,
        target: f64,
    },
}

/// Why a synthetic assembly could not be made.
#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    #[error(
        "a periodic cube of side {length} is too small for contacts of reach {reach}: it must exceed twice the reach (use more lattice cells)"
    )]
    CellTooSmall { length: f64, reach: f64 },
    #[error("{0}")]
    BadParameter(String),
}
