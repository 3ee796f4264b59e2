//! lafield: elastic moduli of periodic sphere packings from their contact networks, by the local
//! adjustment field (Kruyt 2014, IJSS 51:2336), validated against the exact global solution and DEM.
//!
//! Conventions (binding, see METHOD.md): generalised displacement `U_p = [u_p; R_p ω_p]`, branch vector
//! `l = X_q + H·s − X_p`, tension positive, moduli reported as `K R̄/kn`, `G R̄/kn`.

pub mod assembly;
pub mod atomic;
pub mod bench;
pub mod contact;
pub mod dem;
pub mod error;
pub mod exact;
pub mod field;
pub mod figures;
pub mod laf;
pub mod mandel;
pub mod network;
pub mod partition;
pub mod predict;
pub mod prestress;
pub mod report;
pub mod scene;
pub mod shell;
mod shell_factor;
pub mod stability;
pub mod synth;
pub mod transform;
pub mod uniform;
