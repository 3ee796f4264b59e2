//! A fluctuation field under one strain probe, and what is measured on it: per particle the displacement
//! `u′` and rotation `R ω′` (the field times the probe's Mandel vector, docs/METHOD.md, Mean field and
//! fluctuations), their rms, the correlation of two fields, the deviation of one from another, and the
//! contact forces `f = S Δ` (Eq. 7) it gives.
//!
//! A rigid translation is a zero mode of the periodic problem, so a field is compared in the gauge of zero
//! mean translation (the exact solver's, `estimate::exact`); the LAF field has none of its own.

use nalgebra::{Matrix6, Vector3, Vector6};

use crate::model::contact::ContactElement;
use crate::model::mandel;

/// The two probes of the moduli (docs/METHOD.md, Stress, energy and moduli).
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "kebab-case")]
pub enum Probe {
    /// `ε = I`: the bulk probe.
    Isotropic,
    /// `ε = e1e1 − e2e2`: the shear probe.
    PureShear,
}

impl Probe {
    /// Both probes, bulk first.
    pub const BOTH: [Probe; 2] = [Probe::Isotropic, Probe::PureShear];

    /// The probe's strain as a Mandel vector (unit amplitude).
    pub fn strain(self) -> Vector6<f64> {
        match self {
            Probe::Isotropic => mandel::isotropic_probe(),
            Probe::PureShear => mandel::shear_probe(),
        }
    }

    /// `isotropic` or `pure-shear` (array names, tables).
    pub fn name(self) -> &'static str {
        match self {
            Probe::Isotropic => "isotropic",
            Probe::PureShear => "pure-shear",
        }
    }
}

/// Per particle, the generalised fluctuation `[u′; R ω′]` of a field under a probe.
pub fn response(field: &[Matrix6<f64>], probe: Probe) -> Vec<Vector6<f64>> {
    let e = probe.strain();
    field.iter().map(|u| u * e).collect()
}

/// The same response less its mean translation (rotations untouched: a uniform rotation is no zero mode).
pub fn without_mean_translation(values: &[Vector6<f64>]) -> Vec<Vector6<f64>> {
    if values.is_empty() {
        return Vec::new();
    }
    let mut mean = values.iter().sum::<Vector6<f64>>() / values.len() as f64;
    mean.fixed_rows_mut::<3>(3).fill(0.0);
    values.iter().map(|v| v - mean).collect()
}

/// The translational `u′` or rotational `R ω′` part of the generalised fluctuation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Part {
    Displacement,
    Rotation,
}

impl Part {
    /// The 3 components of this part of `v`.
    pub fn of(self, v: &Vector6<f64>) -> Vector3<f64> {
        match self {
            Part::Displacement => v.fixed_rows::<3>(0).into_owned(),
            Part::Rotation => v.fixed_rows::<3>(3).into_owned(),
        }
    }
}

/// `sqrt(mean over particles of |part|²)`; 0 for no particles.
pub fn rms(values: &[Vector6<f64>], part: Part) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    let sum: f64 = values.iter().map(|v| part.of(v).norm_squared()).sum();
    (sum / values.len() as f64).sqrt()
}

/// The correlation of two fields' parts, `Σ a·b / sqrt(Σ |a|² Σ |b|²)` over particles and components:
/// in [−1, 1] (Cauchy–Schwarz), 1 exactly when one is a positive multiple of the other; `None` when
/// either field is zero there.
pub fn correlation(a: &[Vector6<f64>], b: &[Vector6<f64>], part: Part) -> Option<f64> {
    assert_eq!(a.len(), b.len(), "two fields of one network");
    let (mut ab, mut aa, mut bb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        let (x, y) = (part.of(x), part.of(y));
        ab += x.dot(&y);
        aa += x.norm_squared();
        bb += y.norm_squared();
    }
    // Clamped: rounding may put a perfect correlation a few ulps above 1.
    (aa > 0.0 && bb > 0.0).then(|| (ab / (aa * bb).sqrt()).clamp(-1.0, 1.0))
}

/// Per particle `|u′_a − u′_b| / rms(u′_b)`: how far a field is from a reference, in units of the
/// reference's typical fluctuation; `None` when the reference has none.
pub fn deviation(a: &[Vector6<f64>], reference: &[Vector6<f64>]) -> Option<Vec<f64>> {
    assert_eq!(a.len(), reference.len(), "two fields of one network");
    let scale = rms(reference, Part::Displacement);
    (scale > 0.0).then(|| {
        a.iter()
            .zip(reference)
            .map(|(x, y)| Part::Displacement.of(&(x - y)).norm() / scale)
            .collect()
    })
}

/// The force `f = S Δ` (Eq. 7) of one contact under a probe, `Δ = Δ̄ + B U′` with the field's values at its
/// ends, split into its normal component `f·n` (n from p to q, so positive is tension: the contact pulls p
/// toward q) and its tangential vector `f − (f·n) n`.
pub fn contact_force(
    element: &ContactElement,
    up: &Matrix6<f64>,
    uq: &Matrix6<f64>,
    probe: Probe,
) -> (f64, Vector3<f64>) {
    let f = element.s * element.relative_displacement(up, uq) * probe.strain();
    let n = element.branch.normalize();
    let normal = f.dot(&n);
    (normal, f - n * normal)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::contact::ContactLaw;

    fn v(x: [f64; 6]) -> Vector6<f64> {
        Vector6::from_row_slice(&x)
    }

    #[test]
    fn response_is_the_field_times_the_probe_vector() {
        let u = Matrix6::from_fn(|i, j| (i * 6 + j) as f64);
        let r = response(&[u], Probe::PureShear);
        // Columns 0 and 1 (e1e1 and e2e2) with weights +1 and −1.
        for i in 0..6 {
            assert_eq!(r[0][i], u[(i, 0)] - u[(i, 1)]);
        }
        let r = response(&[u], Probe::Isotropic);
        assert_eq!(r[0][2], u[(2, 0)] + u[(2, 1)] + u[(2, 2)]);
    }

    #[test]
    fn the_gauge_removes_only_the_mean_translation() {
        let a = [
            v([1.0, 2.0, 3.0, 1.0, 0.0, 0.0]),
            v([3.0, 2.0, -1.0, 1.0, 0.0, 0.0]),
        ];
        let b = without_mean_translation(&a);
        assert_eq!(b[0], v([-1.0, 0.0, 2.0, 1.0, 0.0, 0.0]));
        assert_eq!(b[1], v([1.0, 0.0, -2.0, 1.0, 0.0, 0.0]));
    }

    #[test]
    fn rms_and_correlation_of_known_fields() {
        let a = [
            v([3.0, 4.0, 0.0, 0.0, 0.0, 1.0]),
            v([0.0, 0.0, 0.0, 0.0, 0.0, 1.0]),
        ];
        // |u|² = 25 and 0: rms = sqrt(12.5); |Rω|² = 1 and 1.
        assert!((rms(&a, Part::Displacement) - 12.5f64.sqrt()).abs() < 1e-15);
        assert_eq!(rms(&a, Part::Rotation), 1.0);
        let twice: Vec<_> = a.iter().map(|x| x * 2.0).collect();
        assert_eq!(correlation(&a, &twice, Part::Displacement), Some(1.0));
        let minus: Vec<_> = a.iter().map(|x| -x).collect();
        assert_eq!(correlation(&a, &minus, Part::Rotation), Some(-1.0));
        let orthogonal = [v([-4.0, 3.0, 0.0, 0.0, 0.0, 0.0]), v([0.0; 6])];
        assert_eq!(correlation(&a, &orthogonal, Part::Displacement), Some(0.0));
        assert_eq!(correlation(&a, &orthogonal, Part::Rotation), None);
    }

    #[test]
    fn deviation_is_in_units_of_the_reference_rms() {
        let reference = [
            v([1.0, 0.0, 0.0, 9.0, 9.0, 9.0]),
            v([-1.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
        ];
        let a = [
            v([1.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
            v([1.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
        ];
        // rms(u_ref) = 1; the rotations do not count.
        assert_eq!(deviation(&a, &reference), Some(vec![0.0, 2.0]));
        assert_eq!(deviation(&a, &[Vector6::zeros(); 2]), None);
    }

    #[test]
    fn the_uniform_force_of_an_isotropic_extension_is_normal_tension() {
        // Under ε = I with no fluctuation, Δ = l: the force is kn l, along n, tensile.
        let l = Vector3::new(0.3, -1.2, 0.8);
        let e = ContactElement::new(0, 1, l, &ContactLaw { kn: 2.0, kt: 0.5 });
        let zero = Matrix6::zeros();
        let (normal, tangential) = contact_force(&e, &zero, &zero, Probe::Isotropic);
        assert!((normal - 2.0 * l.norm()).abs() < 1e-14);
        assert!(tangential.norm() < 1e-14);
        // A pure shear has a tangential part wherever l is not along a principal axis.
        let (_, t) = contact_force(&e, &zero, &zero, Probe::PureShear);
        assert!(t.dot(&l).abs() < 1e-14 && t.norm() > 0.1);
    }
}
