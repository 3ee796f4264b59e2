//! The uniform-strain estimator (Eq. 29): analytical form for isotropic, nearly monodisperse assemblies.
//!
//! The discrete form is `field::evaluate` with no fluctuation field.

use std::f64::consts::PI;

use crate::io::assembly::Dimension;
use crate::model::mandel::Moduli;
use crate::model::network::Network;

/// Eq. 29: `K R̄/kn = (1/6π)(⟨R²⟩R̄/⟨R³⟩) φ Z`, `G R̄/kn = (1/10π)(⟨R²⟩R̄/⟨R³⟩) φ Z (1 + 3/2 kt/kn)`,
/// dimensionless; φ and Z of the network (the particles whose contacts are summed).
///
/// It follows from the discrete form with `|l| = 2R` and an isotropic distribution of normals; the
/// isotropic projection of the discrete form needs no isotropy, so it equals this wherever `|l| = R_p + R_q`
/// and all radii are equal. Assumed isotropic, so the two-probe and projected values are the same.
///
/// In 2D (disks, docs/METHOD.md *Two dimensions*) it is `K/kn = φ Z / 2π`, `G/kn = φ Z (1 + kt/kn) / 4π`,
/// φ the area fraction: the radius moments cancel, as `Σ|l|²` and φ both go as `⟨R²⟩`.
pub fn analytical(network: &Network, kt_kn: f64) -> Moduli {
    if network.dimension == Dimension::Two {
        let base = network.solid_fraction() * network.coordination();
        let (k, g) = (base / (2.0 * PI), base / (4.0 * PI) * (1.0 + kt_kn));
        return Moduli {
            k,
            g,
            k_iso: k,
            g_iso: g,
        };
    }
    let np = network.len() as f64;
    let r1 = network.mean_radius();
    let r2 = network.radius.iter().map(|r| r * r).sum::<f64>() / np;
    let r3 = network.radius.iter().map(|r| r * r * r).sum::<f64>() / np;
    let base = r2 * r1 / r3 * network.solid_fraction() * network.coordination();
    let k = base / (6.0 * PI);
    let g = base / (10.0 * PI) * (1.0 + 1.5 * kt_kn);
    Moduli {
        k,
        g,
        k_iso: k,
        g_iso: g,
    }
}
