//! The estimators of the moduli: uniform strain (Eq. 29 and its discrete form), the exact global solution
//! (Eq. 22), the prestressed exact solution, and the local adjustment field (Section 4) with its shells and
//! their block factorisation; `predict` runs them together, `field_export` writes their fields for ParaView,
//! and `partition` splits the LAF work.

mod aggregation;
mod bicgstab;
pub mod budget;
pub mod cholesky;
mod coarse;
mod cpu;
mod dense;
pub mod exact;
pub mod field_export;
mod gauss_seidel;
pub mod laf;
mod lanes;
pub mod method;
pub mod metis;
pub mod partition;
pub mod predict;
pub mod prestress;
pub mod shell;
mod shell_factor;
pub mod shell_orders;
mod soft_clusters;
pub mod uniform;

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
    AsymmetricShells(crate::model::contact::Convention),
    /// A part of the harness not yet made dimension-aware, asked for on a 2D assembly: refused rather than
    /// answered with the 3D formulas.
    #[error("{0} is 3D only for now: this assembly is 2D (\"dimension\": 2 in meta.json)")]
    PlanarUnsupported(&'static str),
    #[error("cancelled (interrupted between solves)")]
    Cancelled,
    #[error(
        "the exact solve did not converge: relative residual {residual:.3e} after {iterations} iterations (target {target:.1e})"
    )]
    NotConverged {
        residual: f64,
        iterations: usize,
        target: f64,
    },
    #[error(
        "the exact solve ({solver}) reached its iteration limit: relative residual {residual:.3e} after {iterations} iterations (target {target:.1e}); the network is too ill-conditioned for CG: use --solver direct (in a scene, solver = \"direct\"), which does not depend on the conditioning, or raise --max-iterations"
    )]
    IterationLimit {
        solver: crate::estimate::exact::Solver,
        residual: f64,
        iterations: usize,
        target: f64,
    },
    #[error(
        "the exact solve (auto) stopped CG after {iterations} iterations at relative residual {residual:.3e} (target {target:.1e}): its Lanczos estimate predicts ~{predicted:.0} iterations, and auto does not fall back to the direct solve when its sparse factor would take {} (here), more than {} (its bound, or the memory available now); use --solver cg --max-iterations N to run CG on, or --solver direct to factorise anyway",
        crate::estimate::budget::bytes_text(*.bytes), crate::estimate::budget::bytes_text(*.limit)
    )]
    AutoGaveUp {
        residual: f64,
        iterations: usize,
        target: f64,
        predicted: f64,
        /// The direct solve's factor, bytes.
        bytes: f64,
        /// Auto's bound on it, bytes.
        limit: f64,
    },
    #[error(
        "the direct solve's sparse factor of {particles} particles would take {}, but only {} of memory is available now (MemAvailable in /proc/meminfo): refused rather than swapping; use --solver cg (with --max-iterations N if needed) or a larger machine",
        crate::estimate::budget::bytes_text(*.bytes), crate::estimate::budget::bytes_text(*.available)
    )]
    FactorTooLarge {
        particles: usize,
        bytes: f64,
        available: f64,
    },
}
