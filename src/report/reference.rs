//! What the report measures against: the truths of an assembly, the relative deviation from one, and the
//! numbers Kruyt (2014) published (which the tables, figures, summary and claims compare with).

use super::compute::{Results, TruthRecord};

/// The paper's Z for its headline numbers.
pub const PAPER_Z: f64 = 5.52;
/// Kruyt (2014), m = 3, Z = 5.52, kt/kn = 0.8: K deviation (stress, energy), in %.
pub const PAPER_K_M3: (f64, f64) = (1.0, 4.0);
/// Kruyt (2014), m = 3, Z = 5.52, kt/kn = 0.8: G deviation (stress, energy), in %.
pub const PAPER_G_M3: (f64, f64) = (4.0, 14.0);
/// Shear-modulus deviation for m = 1, 2, 3 in 3D (Kruyt 2014), in %.
pub const PAPER_G_3D: [f64; 3] = [29.0, 12.0, 4.0];
/// Shear-modulus deviation for m = 1, 2, 3 in 2D (Kruyt et al. 2010, quoted by Kruyt 2014), in %.
pub const PAPER_G_2D: [f64; 3] = [23.0, 16.0, 11.0];

/// Relative deviation of `value` from `truth`; none when the truth is zero to the solve's accuracy
/// (a floppy network), measured against the uniform-strain scale.
pub fn deviation(value: f64, truth: f64, scale: f64) -> Option<f64> {
    (truth.abs() > 1e-9 * scale.abs().max(f64::MIN_POSITIVE)).then(|| value / truth - 1.0)
}

/// The truths of an assembly at kt/kn, in the fixed order of `Truth`.
pub fn truths_of(results: &Results, a: usize, kt_kn: f64) -> Vec<&TruthRecord> {
    let mut t: Vec<&TruthRecord> = results
        .truths
        .iter()
        .filter(|t| t.assembly == a && t.kt_kn == kt_kn)
        .collect();
    t.sort_by_key(|t| t.truth);
    t
}
