//! Contact mechanics of frozen linear contacts (Eqs. 5–14): kinematics `Δ = B U`, stiffness `f = S Δ`.

use nalgebra::{Matrix3, Matrix3x6, Matrix6, Vector3};
use rayon::prelude::*;

use crate::io::assembly::Dimension;
use crate::model::mandel;
use crate::model::network::Network;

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

    /// The generalised dofs (indices into `[u; R ω]`) that carry stiffness: all six, or the translations
    /// at `kt = 0`; in 2D `u_x, u_y, R ω_z`, or `u_x, u_y` at `kt = 0`. The others have exactly zero
    /// stiffness and load (`ContactElement::planar` for 2D), and solvers decouple them.
    pub fn active_dofs(&self, dimension: Dimension) -> &'static [usize] {
        match (dimension, self.kt == 0.0) {
            (Dimension::Three, false) => &[0, 1, 2, 3, 4, 5],
            (Dimension::Three, true) => &[0, 1, 2],
            (Dimension::Two, false) => &[0, 1, 5],
            (Dimension::Two, true) => &[0, 1],
        }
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

/// The contact kinematics a linear problem uses: the paper's, or a DEM engine's (see
/// `yade_scripts/CONVENTION.md`). Each changes only the per-contact 3×12 operators.
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    Eq,
    serde::Serialize,
    serde::Deserialize,
    clap::ValueEnum,
)]
#[serde(rename_all = "kebab-case")]
pub enum Convention {
    /// The paper's (docs/METHOD.md, Contact law and kinematics): contact points `R n` in both kinematics and torques (Eqs. 2, 13).
    #[default]
    Paper,
    /// Contact point at mid-overlap, arms `(R − δ/2) n` in kinematics and torques: YADE with
    /// `avoidGranularRatcheting = False`, and LIGGGHTS `hooke/stiffness`. Symmetric.
    MidOverlap,
    /// YADE's default (`avoidGranularRatcheting = True`): the tangential part of the translational relative
    /// displacement, mean field included, scaled by `α = (R_p + R_q)/|l|`; rotation arms `R n`; torque arms
    /// `(R − δ/2) n`. Not symmetric, so its energy has no meaning: compare stresses.
    Yade,
}

impl Convention {
    /// Whether `K = Σ B_Fᵀ S B_Δ` is symmetric (`B_F = B_Δ`).
    pub fn is_symmetric(self) -> bool {
        !matches!(self, Convention::Yade)
    }
}

/// One contact ready for assembly: `S` and the parts of the kinematic operator `B_Δ = [B_p B_q]` and the
/// static one `B_F = [W_p W_q]` (equal under the symmetric conventions) that differ between contacts.
/// The 3×6 blocks and the six probes' mean field are made on demand from them, with the bits they had
/// when they were stored: ~270 bytes per contact where the stored blocks took ~1 kB, which every pass
/// of an assembly over its contacts reads.
#[derive(Clone, Debug)]
pub struct ContactElement {
    pub p: usize,
    pub q: usize,
    pub branch: Vector3<f64>,
    /// `S` (Eq. 7).
    pub s: Matrix3<f64>,
    /// The rotation parts `N_p`, `N_q` of `B_p = [−T N_p]`, `B_q = [T N_q]` (Eq. 13; `T = I` but under
    /// YADE's convention).
    rotation: [Matrix3<f64>; 2],
    /// What YADE's convention adds; `None` for a symmetric one (`T = I`, `W = B`, `Δ̄ = E l`).
    yade: Option<Box<YadeParts>>,
}

/// The parts of an element under YADE's convention that the symmetric ones do not have.
#[derive(Clone, Debug)]
struct YadeParts {
    /// `T = n nᵀ + α (I − n nᵀ)`, the translation part of `B_p = [−T N_p]` and `B_q = [T N_q]`.
    translation: Matrix3<f64>,
    /// The rotation parts of `W_p = [−I M_p]`, `W_q = [I M_q]` (torque arms `(R − δ/2) n`).
    torque: [Matrix3<f64>; 2],
}

/// The 3×6 block `[translation | rotation]` that maps one end's `U = [u; R θ]` to a displacement.
pub(crate) fn kinematic_block(translation: Matrix3<f64>, rotation: Matrix3<f64>) -> Matrix3x6<f64> {
    let mut b = Matrix3x6::zeros();
    b.fixed_view_mut::<3, 3>(0, 0).copy_from(&translation);
    b.fixed_view_mut::<3, 3>(0, 3).copy_from(&rotation);
    b
}

impl ContactElement {
    /// The element for one network contact under the paper's convention (arms `R n`, Eqs. 2 and 13).
    pub fn new(p: usize, q: usize, branch: Vector3<f64>, law: &ContactLaw) -> Self {
        Self::with_convention(p, q, branch, (1.0, 1.0), law, Convention::Paper)
    }

    /// The element under a convention; `radii = (R_p, R_q)` give the overlap `δ = R_p + R_q − |l|`.
    pub fn with_convention(
        p: usize,
        q: usize,
        branch: Vector3<f64>,
        radii: (f64, f64),
        law: &ContactLaw,
        convention: Convention,
    ) -> Self {
        let length = branch.norm();
        let n = branch / length;
        let nx = cross_matrix(&n);
        let eye = Matrix3::identity();
        let overlap = radii.0 + radii.1 - length;
        // β = (R − δ/2)/R: the mid-overlap arm over the radius that scales the rotation unknowns.
        let beta = (
            1.0 - overlap / (2.0 * radii.0),
            1.0 - overlap / (2.0 * radii.1),
        );
        let (rotation, yade) = match convention {
            Convention::Paper => ([nx, nx], None),
            Convention::MidOverlap => ([nx * beta.0, nx * beta.1], None),
            Convention::Yade => {
                let alpha = (radii.0 + radii.1) / length;
                let nn = n * n.transpose();
                let translation = nn + (eye - nn) * alpha;
                let torque = [nx * beta.0, nx * beta.1];
                let parts = YadeParts {
                    translation,
                    torque,
                };
                ([nx, nx], Some(Box::new(parts)))
            }
        };
        Self {
            p,
            q,
            branch,
            s: stiffness(&n, law),
            rotation,
            yade,
        }
    }

    /// The translation part `T` of `B_q = [T N_q]`: `I` but under YADE's convention.
    fn translation(&self) -> Matrix3<f64> {
        self.yade
            .as_ref()
            .map_or_else(Matrix3::identity, |y| y.translation)
    }

    /// `B_p = [−T N_p]`: Δ's dependence on `U_p = [u_p; R_p ω_p]` (Eq. 13).
    pub fn bp(&self) -> Matrix3x6<f64> {
        kinematic_block(-self.translation(), self.rotation[0])
    }

    /// `B_q = [T N_q]` (Eq. 13).
    pub fn bq(&self) -> Matrix3x6<f64> {
        kinematic_block(self.translation(), self.rotation[1])
    }

    /// `W_p`: the generalised force on p is `−W_pᵀ f` (Eq. 8: `W_p = B_p` under the paper's convention).
    pub fn wp(&self) -> Matrix3x6<f64> {
        match &self.yade {
            None => self.bp(),
            Some(y) => kinematic_block(-Matrix3::identity(), y.torque[0]),
        }
    }

    /// `W_q`: the generalised force on q is `−W_qᵀ f`.
    pub fn wq(&self) -> Matrix3x6<f64> {
        match &self.yade {
            None => self.bq(),
            Some(y) => kinematic_block(Matrix3::identity(), y.torque[1]),
        }
    }

    /// Column a: `E_a l`, which projects `f ⊗ l` onto the a-th probe in the stress (Eq. 4).
    pub fn probe(&self) -> Matrix3x6<f64> {
        mandel::mean_relative_displacements(&self.branch)
    }

    /// Column a: the mean-field relative displacement `Δ̄` of the a-th Mandel unit strain (Eq. 18: `E_a l`;
    /// `T E_a l` under YADE's convention).
    pub fn mean(&self) -> Matrix3x6<f64> {
        match &self.yade {
            None => self.probe(),
            Some(y) => y.translation * self.probe(),
        }
    }

    /// Whether `W = B` (`K = Σ B_Fᵀ S B_Δ` symmetric): always under the symmetric conventions.
    pub fn is_symmetric(&self) -> bool {
        self.yade.is_none() || (self.wp() == self.bp() && self.wq() == self.bq())
    }

    /// The rotation parts `(R_p, R_q)` of `B_p = [−I R_p]` and `B_q = [I R_q]` (Eq. 13), or `None` when
    /// the translation parts are not exactly `∓I` (YADE's convention).
    pub fn rotation_parts(&self) -> Option<(Matrix3<f64>, Matrix3<f64>)> {
        (self.translation() == Matrix3::identity()).then_some((self.rotation[0], self.rotation[1]))
    }

    /// Element blocks `(W_pᵀ S B_p, W_pᵀ S B_q, W_qᵀ S B_p, W_qᵀ S B_q)` of `B_Fᵀ S B_Δ` (Eq. 14).
    pub fn blocks(&self) -> [Matrix6<f64>; 4] {
        let (wp, wq) = (self.wp(), self.wq());
        let sbp = self.s * self.bp();
        let sbq = self.s * self.bq();
        [
            wp.transpose() * sbp,
            wp.transpose() * sbq,
            wq.transpose() * sbp,
            wq.transpose() * sbq,
        ]
    }

    /// The diagonal block `W_pᵀ S B_p` (or at `q`, `W_qᵀ S B_q`) of [`ContactElement::blocks`], with the
    /// same bits.
    pub fn diagonal_block(&self, at_q: bool) -> Matrix6<f64> {
        if at_q {
            self.wq().transpose() * (self.s * self.bq())
        } else {
            self.wp().transpose() * (self.s * self.bp())
        }
    }

    /// The element of a 2D (planar) network: `S` projected onto the plane, `P S P` with `P = diag(1, 1, 0)`.
    ///
    /// With `n_z = 0` exactly the operators already decouple, entry by entry, into in-plane dofs
    /// `(u_x, u_y, R ω_z)` and out-of-plane ones `(u_z, R ω_x, R ω_y)`; disks transmit no out-of-plane
    /// force, so the out-of-plane block is removed (zero stiffness, zero load), not regularised: the
    /// in-plane problem is the 2D one of docs/METHOD.md, *Two dimensions*.
    pub fn planar(mut self) -> Self {
        self.s.row_mut(2).fill(0.0);
        self.s.column_mut(2).fill(0.0);
        self
    }

    /// Right-hand sides `(−W_pᵀ S Δ̄, −W_qᵀ S Δ̄)` of Eq. 22 for the six probes (columns).
    pub fn mean_forces(&self) -> (Matrix6<f64>, Matrix6<f64>) {
        let sm = self.s * self.mean();
        (-(self.wp().transpose() * sm), -(self.wq().transpose() * sm))
    }

    /// One end's right-hand side of [`ContactElement::mean_forces`] (`at_q`: the `q` end's), with the same
    /// bits.
    pub fn mean_force(&self, at_q: bool) -> Matrix6<f64> {
        let sm = self.s * self.mean();
        let w = if at_q { self.wq() } else { self.wp() };
        -(w.transpose() * sm)
    }

    /// Relative displacement `Δ = Δ̄ + B U'` for the six probes, given the ends' fluctuations (6 × probe).
    pub fn relative_displacement(&self, up: &Matrix6<f64>, uq: &Matrix6<f64>) -> Matrix3x6<f64> {
        self.mean() + self.bp() * up + self.bq() * uq
    }
}

/// The elements of every network contact for a contact law, under the paper's convention.
pub fn elements(network: &Network, law: &ContactLaw) -> Vec<ContactElement> {
    elements_with(network, law, Convention::Paper)
}

/// The elements of every network contact under a convention (planar ones for a 2D network).
pub fn elements_with(
    network: &Network,
    law: &ContactLaw,
    convention: Convention,
) -> Vec<ContactElement> {
    let planar = network.dimension == Dimension::Two;
    network
        .contacts
        .par_iter()
        .map(|c| {
            let radii = (network.radius[c.p], network.radius[c.q]);
            let e = ContactElement::with_convention(c.p, c.q, c.branch, radii, law, convention);
            if planar { e.planar() } else { e }
        })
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
        let d = e.bp() * gp + e.bq() * gq;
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
        let g = -(e.bp().transpose() * f);
        let moment = n.cross(&f);
        let want = Vector6::new(f.x, f.y, f.z, moment.x, moment.y, moment.z);
        assert!((g - want).norm() < 1e-15);
    }

    /// The blocks made on demand are those of the formulas (Eq. 13 with each convention's arms), bit for
    /// bit, and the element stays lean: it is read by every pass over the contacts.
    #[test]
    fn blocks_on_demand_are_the_formulas_bits_under_every_convention() {
        let l = Vector3::new(0.31, -1.07, 1.66);
        let radii = (1.02, 0.97);
        let law = ContactLaw::with_ratio(0.4);
        let (length, eye) = (l.norm(), Matrix3::identity());
        let n = l / length;
        let nx = cross_matrix(&n);
        let overlap = radii.0 + radii.1 - length;
        let beta = [
            1.0 - overlap / (2.0 * radii.0),
            1.0 - overlap / (2.0 * radii.1),
        ];
        let block = kinematic_block;
        let probe = mandel::mean_relative_displacements(&l);
        let nn = n * n.transpose();
        let a = nn + (eye - nn) * ((radii.0 + radii.1) / length);
        let torque = (block(-eye, nx * beta[0]), block(eye, nx * beta[1]));
        let cases = [
            (
                Convention::Paper,
                (block(-eye, nx), block(eye, nx)),
                None,
                probe,
            ),
            (Convention::MidOverlap, torque, None, probe),
            (
                Convention::Yade,
                (block(-a, nx), block(a, nx)),
                Some(torque),
                a * probe,
            ),
        ];
        for (convention, (bp, bq), w, mean) in cases {
            let e = ContactElement::with_convention(0, 1, l, radii, &law, convention);
            let (wp, wq) = w.unwrap_or((bp, bq));
            assert_eq!((e.bp(), e.bq()), (bp, bq), "{convention:?}");
            assert_eq!((e.wp(), e.wq()), (wp, wq), "{convention:?}");
            assert_eq!((e.mean(), e.probe()), (mean, probe), "{convention:?}");
            assert_eq!(e.is_symmetric(), w.is_none(), "{convention:?}");
            assert_eq!(e.rotation_parts().is_some(), w.is_none(), "{convention:?}");
        }
        assert!(std::mem::size_of::<ContactElement>() <= 280);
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
        assert!((e.bp() * t + e.bq() * t).norm() < 1e-15);
        // With kt = 0 a particle's rotation only moves the contact point tangentially.
        let w = Vector6::new(0.0, 0.0, 0.0, 0.4, -1.0, 2.0);
        assert!((e.s * (e.bp() * w)).norm() < 1e-15);
    }
}
