//! lafield: elastic moduli of periodic sphere packings from their contact networks, by the local
//! adjustment field (Kruyt 2014, IJSS 51:2336), validated against the exact global solution and DEM.
//!
//! Conventions (binding, see docs/METHOD.md, Contact law and kinematics): generalised displacement `U_p = [u_p; R_p ω_p]`, branch vector
//! `l = X_q + H·s − X_p`, tension positive, moduli reported as `K R̄/kn`, `G R̄/kn`.

pub mod dem;
pub mod estimate;
pub mod huge_pages;
pub mod io;
pub mod model;
pub mod progress;
pub mod report;
pub mod studies;
#[cfg(test)]
pub(crate) mod test_support;
