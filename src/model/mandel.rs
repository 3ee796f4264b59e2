//! Strain probes in the Mandel basis, the 6×6 stiffness, and the isotropic moduli taken from it (Eq. 26).
//!
//! Mandel basis of symmetric tensors: `E1 = e1e1, E2 = e2e2, E3 = e3e3, E4 = (e2e3 + e3e2)/√2,
//! E5 = (e1e3 + e3e1)/√2, E6 = (e1e2 + e2e1)/√2`. It is orthonormal under `A:B`, so the 6×6 matrix
//! `M_ab = E_a : L : E_b` is the stiffness tensor with its traces preserved.

use nalgebra::{Matrix3, Matrix3x6, Matrix6, Vector3, Vector6};
use serde::Serialize;

use crate::io::assembly::Dimension;

const R2: f64 = std::f64::consts::SQRT_2;

/// The a-th Mandel basis tensor (a = 0..6).
pub fn basis(a: usize) -> Matrix3<f64> {
    let mut e = Matrix3::zeros();
    let h = 1.0 / R2;
    match a {
        0..=2 => e[(a, a)] = 1.0,
        3 => (e[(1, 2)], e[(2, 1)]) = (h, h),
        4 => (e[(0, 2)], e[(2, 0)]) = (h, h),
        5 => (e[(0, 1)], e[(1, 0)]) = (h, h),
        _ => panic!("Mandel index {a} out of range"),
    }
    e
}

/// The Mandel vector of a symmetric tensor (its symmetric part, for a general one).
pub fn to_mandel(t: &Matrix3<f64>) -> Vector6<f64> {
    let s = (t + t.transpose()) * 0.5;
    Vector6::new(
        s[(0, 0)],
        s[(1, 1)],
        s[(2, 2)],
        R2 * s[(1, 2)],
        R2 * s[(0, 2)],
        R2 * s[(0, 1)],
    )
}

/// The symmetric tensor of a Mandel vector.
pub fn from_mandel(v: &Vector6<f64>) -> Matrix3<f64> {
    (0..6).map(|a| basis(a) * v[a]).sum()
}

/// Mean-field relative displacements `Δ̄ = E_a l` of the six unit probes (Eq. 18), as columns.
pub fn mean_relative_displacements(l: &Vector3<f64>) -> Matrix3x6<f64> {
    let h = 1.0 / R2;
    Matrix3x6::new(
        l.x,
        0.0,
        0.0,
        0.0,
        h * l.z,
        h * l.y, //
        0.0,
        l.y,
        0.0,
        h * l.z,
        0.0,
        h * l.x, //
        0.0,
        0.0,
        l.z,
        h * l.y,
        h * l.x,
        0.0,
    )
}

/// Mandel form of the isotropic strain `I` (the bulk probe of docs/METHOD.md, Stress, energy and moduli; unit amplitude).
pub fn isotropic_probe() -> Vector6<f64> {
    Vector6::new(1.0, 1.0, 1.0, 0.0, 0.0, 0.0)
}

/// Mandel form of the 2D isotropic strain `e1e1 + e2e2` (the 2D bulk probe; unit amplitude).
pub fn planar_isotropic_probe() -> Vector6<f64> {
    Vector6::new(1.0, 1.0, 0.0, 0.0, 0.0, 0.0)
}

/// Mandel indices of the in-plane components `E1, E2, E6` (`e1e1`, `e2e2`, `(e1e2 + e2e1)/√2`).
pub const IN_PLANE: [usize; 3] = [0, 1, 5];

/// Mandel form of the pure shear `e1e1 − e2e2` (the shear probe of docs/METHOD.md, Stress, energy and moduli; unit amplitude).
pub fn shear_probe() -> Vector6<f64> {
    Vector6::new(1.0, -1.0, 0.0, 0.0, 0.0, 0.0)
}

/// Bulk and shear moduli from one estimator and one basis: two-probe values and the isotropic projection.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Moduli {
    /// `K = tr σ / 9` (stress) or `2Π / 9` (energy) under `ε = I`.
    pub k: f64,
    /// `G = (σ11 − σ22) / 4` (stress) or `Π / 2` (energy) under `ε = e1e1 − e2e2`.
    pub g: f64,
    /// `K = L_iijj / 9` of the minor-symmetric tensor.
    pub k_iso: f64,
    /// `G = (L_ijij − L_iijj / 3) / 10`.
    pub g_iso: f64,
}

impl Moduli {
    /// The moduli of a Mandel stiffness matrix: `σ̂ = M ε̂` (stress) or `Π = ½ ε̂ᵀ M ε̂` (energy).
    ///
    /// Both readings give the same formulas: the probe value is `vᵀ M v` for the probe vector v. The bulk
    /// probe and the isotropic projection coincide (`K = ı̂ᵀ M ı̂ / 9` in both); they are reported both
    /// because they are defined independently in the paper and docs/METHOD.md (Stress, energy and moduli).
    pub fn from_stiffness(m: &Matrix6<f64>) -> Self {
        let i = isotropic_probe();
        let s = shear_probe();
        let iii = (i.transpose() * m * i)[0];
        Self {
            k: iii / 9.0,
            g: (s.transpose() * m * s)[0] / 4.0,
            k_iso: iii / 9.0,
            g_iso: (m.trace() - iii / 3.0) / 10.0,
        }
    }

    /// The moduli of a Mandel stiffness in a dimension: `from_stiffness` in 3D, `from_planar_stiffness`
    /// in 2D.
    pub fn from_stiffness_in(m: &Matrix6<f64>, dimension: Dimension) -> Self {
        match dimension {
            Dimension::Two => Self::from_planar_stiffness(m),
            Dimension::Three => Self::from_stiffness(m),
        }
    }

    /// 2D moduli from the in-plane 3×3 part (`IN_PLANE`) of a Mandel stiffness (docs/METHOD.md, *Two
    /// dimensions*): with `σ = K tr(ε) I₂ + 2G dev(ε)`, the probe `ı̂₂ = e1e1 + e2e2` gives
    /// `ı̂₂ᵀ M ı̂₂ = 4K` and `ŝ = e1e1 − e2e2` gives `ŝᵀ M ŝ = 4G`; the isotropic projection, in the
    /// 3-dimensional space of 2D symmetric tensors, is `K_iso = ı̂₂ᵀ M ı̂₂ / 4`,
    /// `G_iso = (tr M₂ − ı̂₂ᵀ M ı̂₂ / 2) / 4`.
    pub fn from_planar_stiffness(m: &Matrix6<f64>) -> Self {
        let i = planar_isotropic_probe();
        let s = shear_probe();
        let iii = (i.transpose() * m * i)[0];
        let trace: f64 = IN_PLANE.iter().map(|&a| m[(a, a)]).sum();
        Self {
            k: iii / 4.0,
            g: (s.transpose() * m * s)[0] / 4.0,
            k_iso: iii / 4.0,
            g_iso: (trace - iii / 2.0) / 4.0,
        }
    }

    /// Every modulus multiplied by `factor` (for the dimensionless `· R̄ / kn`).
    pub fn scaled(self, factor: f64) -> Self {
        Self {
            k: self.k * factor,
            g: self.g * factor,
            k_iso: self.k_iso * factor,
            g_iso: self.g_iso * factor,
        }
    }
}

/// The Mandel matrix `Q̂` with `to_mandel(Q T Qᵀ) = Q̂ · to_mandel(T)`: it rotates a stiffness as `Q̂ M Q̂ᵀ`.
pub fn rotation(q: &Matrix3<f64>) -> Matrix6<f64> {
    let mut r = Matrix6::zeros();
    for b in 0..6 {
        let rotated = q * basis(b) * q.transpose();
        r.set_column(b, &to_mandel(&rotated));
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn basis_is_orthonormal_and_round_trips() {
        for a in 0..6 {
            for b in 0..6 {
                let dot = basis(a).component_mul(&basis(b)).sum();
                assert!((dot - if a == b { 1.0 } else { 0.0 }).abs() < 1e-15);
            }
        }
        let t = Matrix3::new(1.0, 2.0, 3.0, 2.0, 5.0, 6.0, 3.0, 6.0, 9.0);
        assert!((from_mandel(&to_mandel(&t)) - t).norm() < 1e-14);
    }

    #[test]
    fn mean_displacement_columns_are_basis_times_branch() {
        let l = Vector3::new(0.3, -1.2, 2.0);
        let d = mean_relative_displacements(&l);
        for a in 0..6 {
            assert!((d.column(a) - basis(a) * l).norm() < 1e-15);
        }
    }

    #[test]
    fn isotropic_tensor_gives_back_its_moduli() {
        // L = 3K P_vol + 2G P_dev; in Mandel, P_vol = ı̂ı̂ᵀ/3.
        let (k, g) = (2.5, 0.7);
        let i = isotropic_probe();
        let pvol = i * i.transpose() / 3.0;
        let m = pvol * (3.0 * k) + (Matrix6::identity() - pvol) * (2.0 * g);
        let moduli = Moduli::from_stiffness(&m);
        for (got, want) in [
            (moduli.k, k),
            (moduli.g, g),
            (moduli.k_iso, k),
            (moduli.g_iso, g),
        ] {
            assert!((got - want).abs() < 1e-14, "{got} vs {want}");
        }
    }

    #[test]
    fn planar_isotropic_tensor_gives_back_its_moduli() {
        // 2D: L = 2K P_vol + 2G P_dev on the in-plane Mandel space, P_vol = ı̂₂ı̂₂ᵀ/2; the out-of-plane
        // entries are arbitrary and must not matter.
        let (k, g) = (1.5, 0.4);
        let i = planar_isotropic_probe();
        let pvol = i * i.transpose() / 2.0;
        let mut plane = Matrix6::zeros();
        for a in IN_PLANE {
            plane[(a, a)] = 1.0;
        }
        let mut m = pvol * (2.0 * k) + (plane - pvol) * (2.0 * g);
        for a in [2, 3, 4] {
            m[(a, a)] = 7.0;
            m[(a, 0)] = 3.0;
        }
        let moduli = Moduli::from_planar_stiffness(&m);
        for (got, want) in [
            (moduli.k, k),
            (moduli.g, g),
            (moduli.k_iso, k),
            (moduli.g_iso, g),
        ] {
            assert!((got - want).abs() < 1e-14, "{got} vs {want}");
        }
    }

    #[test]
    fn rotation_matrix_is_orthogonal_and_keeps_isotropic_moduli() {
        let q = nalgebra::Rotation3::from_euler_angles(0.3, -1.1, 2.2).into_inner();
        let r = rotation(&q);
        assert!((r * r.transpose() - Matrix6::identity()).norm() < 1e-14);
        let m = Matrix6::from_fn(|i, j| 1.0 / (1.0 + i as f64 + j as f64)) + Matrix6::identity();
        let a = Moduli::from_stiffness(&m);
        let b = Moduli::from_stiffness(&(r * m * r.transpose()));
        assert!((a.k_iso - b.k_iso).abs() < 1e-14 && (a.g_iso - b.g_iso).abs() < 1e-14);
    }
}
