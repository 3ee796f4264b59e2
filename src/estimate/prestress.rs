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
use crate::model::contact::{ContactLaw, stiffness};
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
}

fn element(
    network: &Network,
    c: usize,
    f0: Vector3<f64>,
    law: &ContactLaw,
    lever: LeverArm,
) -> Element {
    let contact = &network.contacts[c];
    let (p, q) = (contact.p, contact.q);
    let (rp, rq) = (network.radius[p], network.radius[q]);
    let l = contact.branch;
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
    let kin = |t: Matrix3<f64>, rot: Matrix3<f64>| {
        let mut m = Matrix3x6::zeros();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&t);
        m.fixed_view_mut::<3, 3>(0, 3).copy_from(&rot);
        m
    };
    let b = [kin(-eye, nx * bp_), kin(eye, nx * bq_)];
    let d = [kin(-eye, Matrix3::zeros()), kin(eye, Matrix3::zeros())];
    // Generalised forces on [p; q] per unit Δ (M_Δ) and per unit dl (M_l), 6×3 each end.
    let stack = |top: Matrix3<f64>, bottom: Matrix3<f64>| {
        let mut m = nalgebra::Matrix6x3::zeros();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&top);
        m.fixed_view_mut::<3, 3>(3, 0).copy_from(&bottom);
        m
    };
    let m_delta = [stack(s, nx * s * bp_), stack(-s, nx * s * bq_)];
    let m_l = [stack(-g, hp / rp), stack(g, hq / rq)];
    let probe = mandel::mean_relative_displacements(&l);
    // K = −∂F/∂U; blocks (end i rows, end j columns).
    let block = |i: usize, j: usize| -(m_delta[i] * b[j] + m_l[i] * d[j]);
    let load = |i: usize| (m_delta[i] + m_l[i]) * probe;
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
    let elements: Vec<Element> = (0..network.contacts.len())
        .map(|c| element(network, c, forces[c], law, lever))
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
        let delta = e.probe + e.b[0] * up + e.b[1] * uq;
        let df = e.s * delta - e.g * dl;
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
    use crate::model::contact::{Convention, elements_with};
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
}
