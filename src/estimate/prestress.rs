//! The prestressed exact solution: the linear response of a compressed equilibrium state whose contacts
//! already carry forces `f⁰`, as a DEM probe at pressure p measures it.
//!
//! # Derivation (first order in the fluctuations and the strain)
//! Contact c = (p, q, s), `l = X_q + H s − X_p`, `r = |l|`, `n = l/r`, overlap `δ = R_p + R_q − r`, arms
//! `a_p = R_p − δ/2`, `a_q = R_q − δ/2` (contact point at mid-overlap; `a = R` for the paper's arms),
//! `P = I − n nᵀ`, reference force on p by q `f⁰ = f_n⁰ n + f_t⁰` with `f_t⁰ ⊥ n`. Unknowns as in the
//! frozen problem: `U_p = [u_p; R_p θ_p]`, plus the imposed strain ε.
//! - Branch change: `dl = ε l + u_q − u_p`; normal change `dn = P dl / r`; arm change `da = (n·dl)/2`.
//! - Relative displacement at the contact point: `Δ = dl + n × (a_p θ_p + a_q θ_q)`.
//! - Force change (on p by q): the springs add `S Δ`; the existing normal force `f_n⁰ n` turns with n,
//!   `f_n⁰ P dl / r` (with `f_n⁰ = −kn δ` this is `−(kn δ/r) P dl`); the tangential spring is kept in the
//!   tangent plane (LIGGGHTS projects it every step), which turns `f_t⁰` by `−n (f_t⁰·dn)`:
//!   `df = S Δ + (f_n⁰/r) P dl − (1/r) n (f_t⁰ · dl)`.
//! - Torque change on p, `T_p = a_p n × f`: `dT_p = a_p n × df + a_p dn × f⁰ + da n × f⁰`; the normal-force
//!   terms cancel (`n × P dl = n × dl`), leaving
//!   `dT_p = a_p kt n × Δ + (a_p/r)(P dl) × f_t⁰ + ½ (n·dl)(n × f_t⁰)`, and the same with `a_q` for q.
//! - Equilibrium: for every particle `Σ df = 0` (with `−df` on q) and `Σ dT = 0`: not symmetric.
//! - Stress `σ = (1/V) Σ f ⊗ l` with V and l changing: `dσ = (1/V) Σ (df ⊗ l + f⁰ ⊗ dl) − σ⁰ tr ε`.
//!
//! Assumptions: the reference state is in equilibrium (a residual out-of-balance force would add a term we
//! do not model), contacts neither open nor slide, no rolling resistance, tangential springs projected
//! (not rotated with the particles' spin). With `f⁰ = 0` and paper arms it reduces to Eq. 22.

use nalgebra::{Matrix3, Matrix3x6, Matrix6, Vector3};
use serde::Serialize;

use crate::estimate::PredictError;
use crate::estimate::exact::{self, ExactOptions, GeneralElement};
use crate::io::assembly::Assembly;
use crate::model::contact::{ContactLaw, Convention, kinematic_block, stiffness};
use crate::model::mandel::{self, Moduli};
use crate::model::network::Network;

/// Where the contact point sits, which sets the lever arms.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum LeverArm {
    /// `R` (the paper's Eq. 2).
    Radius,
    /// `R − δ/2` (LIGGGHTS `hooke/stiffness`, YADE's torque arm).
    MidOverlap,
}

/// How the tangential spring follows the contact's motion (see yade_scripts/CONVENTION.md).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Kinematics {
    /// LIGGGHTS `hooke/stiffness`: shear increments with the lever arms, the spring projected onto the
    /// tangent plane every step (turns with the normal, not with the particles' spin).
    Projected,
    /// YADE `ScGeom`: the stored shear force turns with the normal (`ScGeom::rotate`, orthonormal_axis)
    /// *and* with the mean spin of the two particles about it (twist_axis, `½ n·(ω_p + ω_q) dt`);
    /// increments from `getIncidentVel` — with `avoidGranularRatcheting`, tangential translation scaled
    /// by `α = (R_p + R_q)/|l|` and rotation arms `R` (torque arms stay `R − δ/2`); without it, the
    /// mid-overlap arms of the lever (as LIGGGHTS).
    Yade { agr: bool },
}

/// Whose tangential spring a prestressed solve models (`predict --spring`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Spring {
    /// LIGGGHTS `hooke/stiffness`: the spring projected onto the tangent plane.
    Liggghts,
    /// YADE `ScGeom`: the spring turned with the normal and the particles' mean spin.
    Yade,
}

impl Kinematics {
    /// The kinematics of `spring` under a contact convention: YADE's spring takes AGR's α-scaled
    /// translations and `R` arms under `Convention::Yade`, the lever's arms otherwise. Without a spring,
    /// YADE's under `Convention::Yade` (the engine whose convention it is) and LIGGGHTS's otherwise.
    pub fn of(spring: Option<Spring>, convention: Convention) -> Self {
        let yade = convention == Convention::Yade;
        match spring {
            Some(Spring::Yade) => Kinematics::Yade { agr: yade },
            Some(Spring::Liggghts) => Kinematics::Projected,
            None if yade => Kinematics::Yade { agr: true },
            None => Kinematics::Projected,
        }
    }
}

/// Where the reference forces come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum ReferenceForces {
    /// The assembly's `fx,fy,fz` columns (force on p by q).
    Columns,
    /// `f⁰ = −kn δ n` from the overlaps (no tangential prestress).
    Overlaps,
    /// None: the frozen, prestress-free problem (with the chosen arms).
    #[value(skip)]
    Zero,
}

/// The prestressed stiffness of a network.
#[derive(Clone, Debug)]
pub struct PrestressSolution {
    /// Stress-based Mandel stiffness `dσ̂ = M ε̂`, dimensional (divide by kn, multiply by R̄).
    pub stiffness: Matrix6<f64>,
    /// Dimensionless moduli `· R̄/kn`.
    pub moduli: Moduli,
    /// Reference pressure `−tr σ⁰ / 3`, as `p R̄ / kn`.
    pub pressure: f64,
    pub residual: f64,
}

/// One prestressed contact: the general element plus what the stress needs.
struct Element {
    general: GeneralElement,
    s: Matrix3<f64>,
    g: Matrix3<f64>,
    b: [Matrix3x6<f64>; 2],
    f0: Vector3<f64>,
    probe: Matrix3x6<f64>,
    /// The spring's mean-field displacement `A ε l` (`A = I` but under YADE's AGR).
    mean: Matrix3x6<f64>,
    /// Spin of the stored shear force per unit `U` of each end (YADE only): `½ (n × f_t⁰) nᵀ/R`.
    twist: Option<[Matrix3x6<f64>; 2]>,
}

fn element(
    network: &Network,
    c: usize,
    f0: Vector3<f64>,
    law: &ContactLaw,
    lever: LeverArm,
    kinematics: Kinematics,
) -> Element {
    let contact = &network.contacts[c];
    let radii = (network.radius[contact.p], network.radius[contact.q]);
    element_of(
        (contact.p, contact.q),
        contact.branch,
        radii,
        f0,
        law,
        lever,
        kinematics,
    )
}

/// The element of one contact `(p, q)` with branch vector `l` and radii `(R_p, R_q)`.
fn element_of(
    (p, q): (usize, usize),
    l: Vector3<f64>,
    (rp, rq): (f64, f64),
    f0: Vector3<f64>,
    law: &ContactLaw,
    lever: LeverArm,
    kinematics: Kinematics,
) -> Element {
    let r = l.norm();
    let n = l / r;
    let delta = rp + rq - r;
    let (ap, aq) = match lever {
        LeverArm::Radius => (rp, rq),
        LeverArm::MidOverlap => (rp - delta / 2.0, rq - delta / 2.0),
    };
    let eye = Matrix3::identity();
    let proj = eye - n * n.transpose();
    let nx = n.cross_matrix();
    let fn0 = f0.dot(&n);
    let ft0 = proj * f0;
    let s = stiffness(&n, law);
    // df = S Δ − G dl.
    let g = -(proj * (fn0 / r)) + n * ft0.transpose() / r;
    // Arm-turning and arm-length torques, per unit dl: H dl = (a/r)(P dl) × f_t⁰ + ½ (n·dl)(n × f_t⁰).
    let torque =
        |a: f64| -(ft0.cross_matrix() * proj) * (a / r) + n.cross(&ft0) * n.transpose() * 0.5;
    let (hp, hq) = (torque(ap), torque(aq));
    let (bp_, bq_) = (ap / rp, aq / rq);
    let kin = kinematic_block;
    // The spring's kinematics: Δ = A dl + N (κ_p R_p θ_p + κ_q R_q θ_q) (tangential part only matters
    // for kt; the normal part is exact: −dδ = n·dl).
    let (a_mat, kp, kq) = match kinematics {
        Kinematics::Projected | Kinematics::Yade { agr: false } => (eye, bp_, bq_),
        Kinematics::Yade { agr: true } => {
            // ScGeom::getIncidentVel: (v_q − v_p + shiftVel) α, ω × (∓R n).
            let alpha = (rp + rq) / r;
            (n * n.transpose() + proj * alpha, 1.0, 1.0)
        }
    };
    let b = [kin(-a_mat, nx * kp), kin(a_mat, nx * kq)];
    let d = [kin(-eye, Matrix3::zeros()), kin(eye, Matrix3::zeros())];
    // ScGeom::rotate: f_t turns by θ n × f_t, θ = ½ n·(θ_p + θ_q) (θ the rotation, U holds R θ).
    let twist = match kinematics {
        Kinematics::Projected => None,
        Kinematics::Yade { .. } => {
            let t = n.cross(&ft0) * n.transpose() * 0.5;
            Some([kin(Matrix3::zeros(), t / rp), kin(Matrix3::zeros(), t / rq)])
        }
    };
    // Generalised forces on [p; q] per unit Δ (M_Δ) and per unit dl (M_l), 6×3 each end.
    let stack = |top: Matrix3<f64>, bottom: Matrix3<f64>| {
        let mut m = nalgebra::Matrix6x3::zeros();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&top);
        m.fixed_view_mut::<3, 3>(3, 0).copy_from(&bottom);
        m
    };
    let m_delta = [stack(s, nx * s * bp_), stack(-s, nx * s * bq_)];
    let m_l = [stack(-g, hp / rp), stack(g, hq / rq)];
    // The spring force's generalised forces (force and torque arms R − δ/2), for the twist term.
    let m_f = [stack(eye, nx * bp_), stack(-eye, nx * bq_)];
    let probe = mandel::mean_relative_displacements(&l);
    let mean = a_mat * probe;
    // K = −∂F/∂U; blocks (end i rows, end j columns).
    let block = |i: usize, j: usize| {
        let k = -(m_delta[i] * b[j] + m_l[i] * d[j]);
        match &twist {
            Some(t) => k - m_f[i] * t[j],
            None => k,
        }
    };
    let load = |i: usize| match kinematics {
        Kinematics::Projected => (m_delta[i] + m_l[i]) * probe,
        Kinematics::Yade { .. } => m_delta[i] * mean + m_l[i] * probe,
    };
    Element {
        general: GeneralElement {
            p,
            q,
            blocks: [block(0, 0), block(0, 1), block(1, 0), block(1, 1)],
            load: (load(0), load(1)),
        },
        s,
        g,
        b,
        f0,
        probe,
        mean,
        twist,
    }
}

/// The reference forces of the network's contacts (network order), from the chosen source.
/// Why reference forces could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ReferenceForcesError {
    #[error("contacts.csv has no `{0}` column (reference forces)")]
    MissingColumn(&'static str),
    #[error("contacts.csv: contact {contact}: `{text}` is not a number")]
    NotANumber {
        contact: usize,
        text: String,
        #[source]
        source: std::num::ParseFloatError,
    },
}

/// The reference forces `f⁰` of the network's contacts, from `source` (force on p by q).
pub fn reference_forces(
    assembly: &Assembly,
    network: &Network,
    source: ReferenceForces,
    kn: f64,
) -> Result<Vec<Vector3<f64>>, ReferenceForcesError> {
    match source {
        ReferenceForces::Zero => Ok(vec![Vector3::zeros(); network.contacts.len()]),
        ReferenceForces::Overlaps => Ok(network
            .contacts
            .iter()
            .map(|c| {
                let r = c.branch.norm();
                let delta = network.radius[c.p] + network.radius[c.q] - r;
                -c.branch / r * (kn * delta)
            })
            .collect()),
        ReferenceForces::Columns => {
            let col = |name: &'static str| {
                assembly
                    .contact_extra
                    .names
                    .iter()
                    .position(|n| n == name)
                    .ok_or(ReferenceForcesError::MissingColumn(name))
            };
            let (ix, iy, iz) = (col("fx")?, col("fy")?, col("fz")?);
            let net_members: std::collections::HashSet<usize> =
                network.members.iter().copied().collect();
            let mut forces = Vec::with_capacity(network.contacts.len());
            for (k, c) in assembly.contacts.iter().enumerate() {
                if !(net_members.contains(&c.p) && net_members.contains(&c.q)) {
                    continue;
                }
                let row = &assembly.contact_extra.rows[k];
                let v = |i: usize| {
                    row[i]
                        .parse::<f64>()
                        .map_err(|source| ReferenceForcesError::NotANumber {
                            contact: k,
                            text: row[i].clone(),
                            source,
                        })
                };
                forces.push(Vector3::new(v(ix)?, v(iy)?, v(iz)?));
            }
            Ok(forces)
        }
    }
}

/// Solves the prestressed problem for the six probes; `forces[c]` is `f⁰` of network contact c, in the
/// units of `law` (the same kn as the springs).
pub fn solve(
    network: &Network,
    forces: &[Vector3<f64>],
    law: &ContactLaw,
    lever: LeverArm,
    options: &ExactOptions,
) -> Result<PrestressSolution, PredictError> {
    solve_with(network, forces, law, lever, Kinematics::Projected, options)
}

/// `solve` with the tangential spring's kinematics of an engine (`Kinematics::Yade` for YADE's
/// prestressed probes; `solve` is `Projected`, LIGGGHTS's).
pub fn solve_with(
    network: &Network,
    forces: &[Vector3<f64>],
    law: &ContactLaw,
    lever: LeverArm,
    kinematics: Kinematics,
    options: &ExactOptions,
) -> Result<PrestressSolution, PredictError> {
    let elements: Vec<Element> = (0..network.contacts.len())
        .map(|c| element(network, c, forces[c], law, lever, kinematics))
        .collect();
    let general: Vec<GeneralElement> = elements.iter().map(|e| e.general.clone()).collect();
    let (field, residual) = exact::solve_general(network.len(), &general, options)?;
    let v = network.volume;
    let mut sigma0 = Matrix3::zeros();
    for (k, e) in elements.iter().enumerate() {
        sigma0 += e.f0 * network.contacts[k].branch.transpose();
    }
    sigma0 /= v;
    let sigma0_mandel = mandel::to_mandel(&sigma0);
    let mut m = Matrix6::zeros();
    for e in &elements {
        let (up, uq) = (&field[e.general.p], &field[e.general.q]);
        let translation = |u: &Matrix6<f64>| u.fixed_view::<3, 6>(0, 0).into_owned();
        let dl: Matrix3x6<f64> = e.probe + translation(uq) - translation(up);
        let delta = e.mean + e.b[0] * up + e.b[1] * uq;
        let mut df = e.s * delta - e.g * dl;
        if let Some(t) = &e.twist {
            df += t[0] * up + t[1] * uq;
        }
        m += e.probe.transpose() * df;
        for a in 0..6 {
            let ea = mandel::basis(a);
            for b in 0..6 {
                m[(a, b)] += e.f0.dot(&(ea * dl.column(b)));
            }
        }
    }
    m /= v;
    for a in 0..6 {
        for b in 0..3 {
            m[(a, b)] -= sigma0_mandel[a];
        }
    }
    let factor = network.mean_radius() / law.kn;
    Ok(PrestressSolution {
        stiffness: m,
        moduli: Moduli::from_stiffness(&(m * factor)),
        pressure: -sigma0.trace() / 3.0 * factor,
        residual,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::contact::elements_with;
    use crate::model::field;
    use crate::model::synth::{Lattice, lattice, perturb};

    fn network() -> Network {
        let a = perturb(
            &lattice(Lattice::FaceCentredCubic, 2, 1.0).unwrap(),
            0.02,
            1.04,
            5,
        );
        Network::from_assembly(&a)
    }

    /// Without reference forces the prestressed problem is the frozen one, for both lever arms.
    #[test]
    fn zero_prestress_reduces_to_the_frozen_problem() {
        let net = network();
        let law = ContactLaw::with_ratio(0.6);
        let zero = vec![Vector3::zeros(); net.contacts.len()];
        for (lever, convention) in [
            (LeverArm::Radius, Convention::Paper),
            (LeverArm::MidOverlap, Convention::MidOverlap),
        ] {
            let pre = solve(&net, &zero, &law, lever, &ExactOptions::default()).unwrap();
            let elements = elements_with(&net, &law, convention);
            let frozen = exact::solve(&net, &elements, &ExactOptions::default()).unwrap();
            let m = field::evaluate(&elements, Some(&frozen.field), net.volume).stress;
            assert!((pre.stiffness - m).norm() < 1e-9 * m.norm(), "{lever:?}");
        }
    }

    /// A uniformly compressed lattice: every contact carries `−kn δ n`, the reference is in equilibrium by
    /// symmetry and its pressure is `(1/3V) Σ kn δ r`.
    #[test]
    fn reference_pressure_of_a_compressed_lattice() {
        let a = lattice(Lattice::FaceCentredCubic, 2, 1.0).unwrap();
        let mut a = a;
        for p in &mut a.particles {
            p.radius = 1.001;
        }
        let net = Network::from_assembly(&a);
        let law = ContactLaw::with_ratio(0.5);
        let forces = reference_forces(&a, &net, ReferenceForces::Overlaps, law.kn).unwrap();
        let pre = solve(
            &net,
            &forces,
            &law,
            LeverArm::MidOverlap,
            &ExactOptions::default(),
        )
        .unwrap();
        // 6 contacts per particle, δ = 0.002, r = 2, V = 4√2 per particle (R̄ = 1.001).
        let want = 6.0 * 0.002 * 2.0 / (3.0 * 4.0 * std::f64::consts::SQRT_2) * 1.001;
        assert!(
            (pre.pressure - want).abs() < 1e-12,
            "{} vs {want}",
            pre.pressure
        );
        assert!(pre.residual < 1e-10);
    }

    /// YADE's own update rules for one contact, step by step, read from its source (CONVENTION.md):
    /// `Ig2_Sphere_Sphere_ScGeom::go` (normal, penetration, contact point at mid-overlap),
    /// `ScGeom::precompute` (orthonormal_axis = n_old × n_new, twist_axis = ½ dt n_old·(ω_p + ω_q) n_old,
    /// shearInc = dt P v_rel), `ScGeom::getIncidentVel` (AGR: α (v_q − v_p) − ω_q × R_q n − ω_p × R_p n;
    /// else the contact-point arms), `ScGeom::rotate` (F_s −= F_s × axis, for both axes),
    /// `Law2_ScGeom6D_CohFrictPhys_CohesionMoment::go` (F_n = kn δ, F_s −= ks shearInc, force on p
    /// −F_n n − F_s at the contact point). Returns the generalised forces `[f; T_p/R_p; −f; T_q/R_q]`
    /// after moving the ends by `u` (`[u_p; R_p θ_p; u_q; R_q θ_q]`) in `steps` equal increments.
    fn yade_steps(
        l: Vector3<f64>,
        (rp, rq): (f64, f64),
        f0: Vector3<f64>,
        law: &ContactLaw,
        agr: bool,
        u: &nalgebra::SVector<f64, 12>,
        steps: usize,
    ) -> nalgebra::SVector<f64, 12> {
        let v3 = |k: usize| Vector3::new(u[k], u[k + 1], u[k + 2]) / steps as f64;
        let (dxp, dpp, dxq, dpq) = (v3(0), v3(3) / rp, v3(6), v3(9) / rq);
        let (mut xp, mut xq) = (Vector3::zeros(), l);
        let mut n = l.normalize();
        let mut fs = -(f0 - n * f0.dot(&n)); // shearForce = −f_t (force on id1 is −F_n n − F_s)
        for _ in 0..steps {
            xp += dxp;
            xq += dxq;
            let lv = xq - xp;
            let n_new = lv.normalize();
            let delta = rp + rq - lv.norm();
            let ortho = n.cross(&n_new);
            let twist = n * (0.5 * n.dot(&(dpp + dpq)));
            n = n_new;
            let vrel = if agr {
                let alpha = (rp + rq) / (rp + rq - delta);
                (dxq - dxp) * alpha + dpq.cross(&(-rq * n)) - dpp.cross(&(rp * n))
            } else {
                let c = xp + n * (rp - delta / 2.0);
                (dxq + dpq.cross(&(c - xq))) - (dxp + dpp.cross(&(c - xp)))
            };
            let inc = vrel - n * n.dot(&vrel);
            fs -= fs.cross(&ortho);
            fs -= fs.cross(&twist);
            fs -= inc * law.kt;
        }
        let lv = xq - xp;
        let delta = rp + rq - lv.norm();
        let f = -(n * (law.kn * delta)) - fs;
        let c = xp + n * (rp - delta / 2.0);
        let (tp, tq) = ((c - xp).cross(&f), -(c - xq).cross(&f));
        let mut g = nalgebra::SVector::<f64, 12>::zeros();
        g.fixed_rows_mut::<3>(0).copy_from(&f);
        g.fixed_rows_mut::<3>(3).copy_from(&(tp / rp));
        g.fixed_rows_mut::<3>(6).copy_from(&(-f));
        g.fixed_rows_mut::<3>(9).copy_from(&(tq / rq));
        g
    }

    /// Two particles with a prestressed contact: the YADE elements' stiffness is the derivative of YADE's
    /// step-by-step update (with and without AGR), and the LIGGGHTS element is not (it lacks the spin
    /// of the stored shear force and, with AGR, the α scaling).
    #[test]
    fn yade_elements_linearise_yade_updates() {
        let l = Vector3::new(1.3, -0.9, 0.7);
        let (rp, rq) = (0.9, 0.95);
        let delta = rp + rq - l.norm();
        assert!(
            delta > 0.05,
            "a deep overlap makes every term visible: {delta}"
        );
        let law = ContactLaw { kn: 1.0, kt: 0.6 };
        let n = l.normalize();
        // A compressive normal force kn δ and a tangential force of 30 % of it.
        let t = n.cross(&Vector3::new(0.2, 1.0, -0.4)).normalize();
        let f0 = -n * (law.kn * delta) + t * (0.3 * law.kn * delta);
        let u =
            nalgebra::SVector::<f64, 12>::from_fn(|i, _| ((i * 7 + 3) % 11) as f64 / 11.0 - 0.45)
                * 1e-7;
        for agr in [true, false] {
            let g0 = yade_steps(l, (rp, rq), f0, &law, agr, &(u * 0.0), 1);
            // Central differences: ±u removes the second-order terms.
            let gp = yade_steps(l, (rp, rq), f0, &law, agr, &u, 20);
            let gm = yade_steps(l, (rp, rq), f0, &law, agr, &(-u), 20);
            let measured = (gp - gm) * 0.5;
            assert!((g0 - measured).norm() > 0.0);
            let predicted = |kin: Kinematics| {
                let e = element_of((0, 1), l, (rp, rq), f0, &law, LeverArm::MidOverlap, kin);
                let b = &e.general.blocks;
                let mut k = nalgebra::SMatrix::<f64, 12, 12>::zeros();
                k.fixed_view_mut::<6, 6>(0, 0).copy_from(&b[0]);
                k.fixed_view_mut::<6, 6>(0, 6).copy_from(&b[1]);
                k.fixed_view_mut::<6, 6>(6, 0).copy_from(&b[2]);
                k.fixed_view_mut::<6, 6>(6, 6).copy_from(&b[3]);
                -(k * u) // K = −∂F/∂U
            };
            let yade = predicted(Kinematics::Yade { agr });
            let liggghts = predicted(Kinematics::Projected);
            let rel = |x: &nalgebra::SVector<f64, 12>| (x - measured).norm() / measured.norm();
            // Steps of 5e-9: the incremental rotations' error is O(step) relative, ~1e-8.
            eprintln!(
                "agr {agr}: YADE element {:e}, LIGGGHTS element {:e}",
                rel(&yade),
                rel(&liggghts)
            );
            assert!(
                rel(&yade) < 1e-6,
                "agr {agr}: YADE element off by {:e}",
                rel(&yade)
            );
            assert!(
                rel(&liggghts) > 1e-3,
                "agr {agr}: LIGGGHTS element too close ({:e})",
                rel(&liggghts)
            );
        }
    }
}
