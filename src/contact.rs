//! Contact mechanics of frozen linear contacts (Eqs. 5–14): kinematics `Δ = B U`, stiffness `f = S Δ`.

use nalgebra::{Matrix3, Matrix3x6, Matrix6, Vector3};

use crate::mandel;
use crate::network::Network;

/// Normal and tangential contact stiffness, identical at every contact.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactLaw {
    pub kn: f64,
    pub kt: f64,
}

impl ContactLaw {
    /// `kn = 1`, `kt = kt/kn`: the dimensionless law the moduli are reported in.
    pub fn with_ratio(kt_kn: f64) -> Self {
        Self { kn: 1.0, kt: kt_kn }
    }

    /// Degrees of freedom per particle that carry stiffness: 3 when `kt = 0` (rotations drop out exactly,
    /// since `nᵀ N = 0`), else 6.
    pub fn dofs(&self) -> usize {
        if self.kt == 0.0 { 3 } else { 6 }
    }
}

/// Contact stiffness `S = kt I + (kn − kt) n nᵀ` (Eq. 7).
pub fn stiffness(n: &Vector3<f64>, law: &ContactLaw) -> Matrix3<f64> {
    Matrix3::identity() * law.kt + n * n.transpose() * (law.kn - law.kt)
}

/// Cross-product matrix: `N v = n × v` (Eq. 13).
pub fn cross_matrix(n: &Vector3<f64>) -> Matrix3<f64> {
    n.cross_matrix()
}

/// One contact ready for assembly: the blocks of `B = [B_p B_q]`, `S`, and the mean-field relative
/// displacements of the six Mandel probes.
#[derive(Clone, Debug)]
pub struct ContactElement {
    pub p: usize,
    pub q: usize,
    pub branch: Vector3<f64>,
    /// `S` (Eq. 7).
    pub s: Matrix3<f64>,
    /// `B_p = [−I N]`: Δ's dependence on `U_p = [u_p; R_p ω_p]` (Eq. 13).
    pub bp: Matrix3x6<f64>,
    /// `B_q = [I N]` (Eq. 13).
    pub bq: Matrix3x6<f64>,
    /// Column a: `Δ̄ = E_a l` for the a-th Mandel unit strain (Eq. 18).
    pub mean: Matrix3x6<f64>,
}

impl ContactElement {
    /// The element for one network contact under the paper's convention (arms `R n`, Eqs. 2 and 13).
    pub fn new(p: usize, q: usize, branch: Vector3<f64>, law: &ContactLaw) -> Self {
        let n = branch.normalize();
        let nx = cross_matrix(&n);
        let mut bp = Matrix3x6::zeros();
        let mut bq = Matrix3x6::zeros();
        bp.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&-Matrix3::identity());
        bp.fixed_view_mut::<3, 3>(0, 3).copy_from(&nx);
        bq.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&Matrix3::identity());
        bq.fixed_view_mut::<3, 3>(0, 3).copy_from(&nx);
        Self {
            p,
            q,
            branch,
            s: stiffness(&n, law),
            bp,
            bq,
            mean: mandel::mean_relative_displacements(&branch),
        }
    }

    /// Element blocks `(B_pᵀ S B_p, B_pᵀ S B_q, B_qᵀ S B_q)` of `Bᵀ S B` (Eq. 14).
    pub fn blocks(&self) -> (Matrix6<f64>, Matrix6<f64>, Matrix6<f64>) {
        let sbp = self.s * self.bp;
        let sbq = self.s * self.bq;
        (
            self.bp.transpose() * sbp,
            self.bp.transpose() * sbq,
            self.bq.transpose() * sbq,
        )
    }

    /// Right-hand sides `(−B_pᵀ S Δ̄, −B_qᵀ S Δ̄)` of Eq. 22 for the six probes (columns).
    pub fn mean_forces(&self) -> (Matrix6<f64>, Matrix6<f64>) {
        let sm = self.s * self.mean;
        (-(self.bp.transpose() * sm), -(self.bq.transpose() * sm))
    }

    /// Relative displacement `Δ = Δ̄ + B U'` for the six probes, given the ends' fluctuations (6 × probe).
    pub fn relative_displacement(&self, up: &Matrix6<f64>, uq: &Matrix6<f64>) -> Matrix3x6<f64> {
        self.mean + self.bp * up + self.bq * uq
    }
}

/// The elements of every network contact for a contact law.
pub fn elements(network: &Network, law: &ContactLaw) -> Vec<ContactElement> {
    network
        .contacts
        .iter()
        .map(|c| ContactElement::new(c.p, c.q, c.branch, law))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector6;

    /// Δ from Eq. 5 directly, with contact points r_pq = R_p n and r_qp = −R_q n (Eq. 2).
    fn delta_eq5(
        n: Vector3<f64>,
        rp: f64,
        rq: f64,
        (up, wp): (Vector3<f64>, Vector3<f64>),
        (uq, wq): (Vector3<f64>, Vector3<f64>),
    ) -> Vector3<f64> {
        (uq + wq.cross(&(-rq * n))) - (up + wp.cross(&(rp * n)))
    }

    #[test]
    fn b_matrix_matches_eq5_with_radius_scaled_rotations() {
        let l = Vector3::new(0.3, -1.1, 1.7);
        let n = l.normalize();
        let (rp, rq) = (0.9, 1.2);
        let e = ContactElement::new(0, 1, l, &ContactLaw::with_ratio(0.5));
        let (up, wp) = (Vector3::new(0.1, 0.2, -0.3), Vector3::new(-0.4, 0.5, 0.25));
        let (uq, wq) = (Vector3::new(-0.2, 0.05, 0.6), Vector3::new(0.3, -0.1, 0.7));
        let gp = Vector6::new(up.x, up.y, up.z, rp * wp.x, rp * wp.y, rp * wp.z);
        let gq = Vector6::new(uq.x, uq.y, uq.z, rq * wq.x, rq * wq.y, rq * wq.z);
        let d = e.bp * gp + e.bq * gq;
        let want = delta_eq5(n, rp, rq, (up, wp), (uq, wq));
        assert!((d - want).norm() < 1e-14 * want.norm());
    }

    #[test]
    fn generalised_force_is_force_and_moment_over_radius() {
        // Eq. 8: the generalised force on p is [f; n × f], i.e. the moment R_p n × f divided by R_p; the
        // element's internal force −B_pᵀ f must equal it.
        let l = Vector3::new(1.0, 0.4, -0.2);
        let n = l.normalize();
        let e = ContactElement::new(0, 1, l, &ContactLaw::with_ratio(0.3));
        let f = Vector3::new(0.7, -0.2, 0.9);
        let g = -(e.bp.transpose() * f);
        let moment = n.cross(&f);
        let want = Vector6::new(f.x, f.y, f.z, moment.x, moment.y, moment.z);
        assert!((g - want).norm() < 1e-15);
    }

    #[test]
    fn stiffness_splits_normal_and_tangential() {
        let n = Vector3::new(1.0, 2.0, 2.0) / 3.0;
        let law = ContactLaw { kn: 5.0, kt: 2.0 };
        let s = stiffness(&n, &law);
        assert!((s * n - 5.0 * n).norm() < 1e-14);
        let t = Vector3::new(2.0, -1.0, 0.0).normalize();
        assert!(t.dot(&n).abs() < 1e-15);
        assert!((s * t - 2.0 * t).norm() < 1e-14);
    }

    #[test]
    fn rigid_translation_and_zero_kt_rotation_carry_no_force() {
        let e = ContactElement::new(
            0,
            1,
            Vector3::new(0.2, 1.9, 0.1),
            &ContactLaw::with_ratio(0.0),
        );
        let t = Vector6::new(0.3, -0.7, 1.1, 0.0, 0.0, 0.0);
        assert!((e.bp * t + e.bq * t).norm() < 1e-15);
        // With kt = 0 a particle's rotation only moves the contact point tangentially.
        let w = Vector6::new(0.0, 0.0, 0.0, 0.4, -1.0, 2.0);
        assert!((e.s * (e.bp * w)).norm() < 1e-15);
    }
}
