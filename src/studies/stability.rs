//! The extreme-value table (`lafield-validate stability`): every estimator at the extremes a user can
//! reach — stiffness ratios from 0 to 10, floppy and near-isostatic networks, radius ratio 1:10, units,
//! far offsets, sheared cells, shells wrapping a tiny cell — each row checked against an expectation that
//! is derived independently of the solver: a variational bound, an exact invariance, or a limit.
//!
//! Notation: `M` is a dimensionless 6×6 Mandel stiffness (`· R̄/kn`), `s = ‖M_uniform‖` (Frobenius) the
//! scale of a network (never zero, even when the exact stiffness is), `A ⪰ B` means `A − B` is positive
//! semi-definite up to `tol · s` on its smallest eigenvalue.

use crate::estimate::method::{Basis, Method};
use std::fmt::Write as _;
use std::path::Path;

use nalgebra::{Matrix6, SymmetricEigen, Vector3};
use serde::Serialize;

use crate::estimate::PredictError;
use crate::estimate::exact::{self, ExactOptions};
use crate::estimate::laf;
use crate::estimate::predict;
use crate::estimate::shell::Shell;
use crate::io::assembly::Assembly;
use crate::io::assembly::AssemblyError;
use crate::model::contact::{self, ContactLaw};
use crate::model::field::{self, Field};
use crate::model::mandel::Moduli;
use crate::model::network::Network;
use crate::model::transform;

/// Residual of the exact solves here: the moduli's error from it is ≤ κ · 1e-12 (stress-based, linear in
/// the error) and ≤ κ · 1e-24 (energy-based, quadratic), far below the 1e-9 checked for κ ≲ 1e3.
const RESIDUAL: f64 = 1e-12;

/// Exact identities (stress = energy for the exact field; invariances): 1e-9 of `s`, leaving room for the
/// solve's κ · 1e-12 and for rounding in sums over ~10³ contacts (~1e-13).
const TOL_EQUAL: f64 = 1e-9;

/// Variational bounds (`A ⪰ B`): eigenvalues of a difference of matrices of norm ~s carry ~1e-15 s of
/// rounding plus the exact solve's energy error (≤ κ · 1e-24 s); 1e-10 is far above both and far below any
/// genuine violation.
const TOL_BOUND: f64 = 1e-10;

/// The stiffness ratios of the sweep (issue 7).
pub const STIFFNESS_RATIOS: [f64; 8] = [0.0, 1e-9, 1e-6, 1e-3, 0.2, 1.0, 2.0, 10.0];

/// One expectation of one row: `measured ≤ tolerance` passes.
#[derive(Clone, Debug, Serialize)]
pub struct Check {
    /// What is expected, in words and symbols.
    pub expectation: String,
    /// The discrepancy found (relative to the row's scale), 0 when exactly met.
    pub measured: f64,
    pub tolerance: f64,
    pub pass: bool,
}

/// One row of the table: a case, an estimator, its moduli and diagnostics, and its checks.
#[derive(Clone, Debug, Serialize)]
pub struct Row {
    pub case: String,
    pub estimator: String,
    /// `K R̄/kn` and `G R̄/kn` (the two probes of docs/METHOD.md, Stress, energy and moduli).
    pub k: f64,
    pub g: f64,
    /// Relative residual of the global equilibrium (Eq. 22) of the row's field: the solve's target for
    /// the exact field; for LAF, how far the assembled field is from equilibrium (not zero by design).
    pub residual: Option<f64>,
    /// Lanczos estimate of the preconditioned condition number (exact solve only).
    pub condition: Option<f64>,
    /// Zero modes found: the exact solve's dropped block modes, or the LAF shells' (summed over shells).
    pub zero_modes: Option<usize>,
    /// `predict`'s warning for a meaningless LAF row.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub warning: Option<String>,
    pub checks: Vec<Check>,
    pub pass: bool,
}

/// The whole table.
#[derive(Clone, Debug, Serialize)]
pub struct Table {
    pub rows: Vec<Row>,
    pub seconds: f64,
}

impl Table {
    /// Whether every row passes.
    pub fn pass(&self) -> bool {
        self.rows.iter().all(|r| r.pass)
    }
}

/// Why the table could not be made.
#[derive(Debug, thiserror::Error)]
pub enum StabilityError {
    #[error(transparent)]
    Assembly(#[from] AssemblyError),
    #[error("{case}: {source}")]
    Predict { case: String, source: PredictError },
    #[error("{0}")]
    Setup(String),
}

/// One LAF order's result.
struct LafRun {
    m: usize,
    energy: Matrix6<f64>,
    stress: Matrix6<f64>,
    residual: f64,
    zero_modes: usize,
    warning: Option<String>,
}

/// Everything computed on one network at one law, dimensionless.
struct Solved {
    uniform: Matrix6<f64>,
    exact: Matrix6<f64>,
    exact_energy: Matrix6<f64>,
    field: Field,
    residual: f64,
    condition: Option<f64>,
    zero_block_modes: usize,
    laf: Vec<LafRun>,
    scale: f64,
}

/// Relative Frobenius norm of the out-of-balance forces of a field, over all particles and probes.
fn equilibrium_residual(elements: &[contact::ContactElement], field: &Field, n: usize) -> f64 {
    let norm = |r: Vec<Matrix6<f64>>| r.iter().map(|m| m.norm_squared()).sum::<f64>().sqrt();
    let b = norm(field::residual_forces(elements, None, n));
    let r = norm(field::residual_forces(elements, Some(field), n));
    if b > 0.0 { r / b } else { r }
}

fn solve(
    case: &str,
    network: &Network,
    kt_kn: f64,
    kn: f64,
    shells: &[usize],
) -> Result<Solved, StabilityError> {
    solve_with(case, network, kt_kn, kn, shells, false)
}

fn solve_with(
    case: &str,
    network: &Network,
    kt_kn: f64,
    kn: f64,
    shells: &[usize],
    direct: bool,
) -> Result<Solved, StabilityError> {
    let err = |source| StabilityError::Predict {
        case: case.to_string(),
        source,
    };
    if network.is_empty() {
        return Err(err(PredictError::EmptyNetwork));
    }
    let law = ContactLaw { kn, kt: kt_kn * kn };
    let factor = network.mean_radius() / kn;
    let elements = contact::elements(network, &law);
    let uniform = field::evaluate(&elements, None, network.volume).energy * factor;
    let options = ExactOptions {
        tolerance: RESIDUAL,
        solver: if direct {
            exact::Solver::Direct
        } else {
            exact::Solver::Cg
        },
        ..ExactOptions::default()
    };
    let solution = exact::solve(network, &elements, &options).map_err(err)?;
    let pair = field::evaluate(&elements, Some(&solution.field), network.volume);
    let warning = predict::laf_warning(network, kt_kn);
    let mut runs = Vec::new();
    for &m in shells {
        let s = laf::solve(
            network,
            &elements,
            &law,
            m,
            faer::Par::rayon(0),
            &crate::progress::Silent,
        );
        let p = field::evaluate(&elements, Some(&s.field), network.volume);
        runs.push(LafRun {
            m,
            energy: p.energy * factor,
            stress: p.stress * factor,
            residual: equilibrium_residual(&elements, &s.field, network.len()),
            zero_modes: s.stats.zero_modes,
            warning: warning.clone(),
        });
    }
    // The same second flag as `predict` (an energy-based LAF above the uniform bound).
    for r in &mut runs {
        let (l, u) = (
            Moduli::from_stiffness(&r.energy),
            Moduli::from_stiffness(&uniform),
        );
        if r.warning.is_none() && (l.k > u.k * (1.0 + 1e-9) || l.g > u.g * (1.0 + 1e-9)) {
            r.warning = Some("the energy-based LAF exceeds the uniform-strain bound".into());
        }
    }
    Ok(Solved {
        scale: uniform.norm(),
        uniform,
        exact: pair.stress * factor,
        exact_energy: pair.energy * factor,
        field: solution.field,
        residual: solution.residual,
        condition: solution.condition_estimate,
        zero_block_modes: solution.zero_block_modes,
        laf: runs,
    })
}

/// `max(0, −λmin(sym(a − b))) / scale`: how far `a ⪰ b` is violated.
fn violation(a: &Matrix6<f64>, b: &Matrix6<f64>, scale: f64) -> f64 {
    let d = a - b;
    let sym = (d + d.transpose()) * 0.5;
    (-SymmetricEigen::new(sym).eigenvalues.min()).max(0.0) / scale
}

fn check(expectation: impl Into<String>, measured: f64, tolerance: f64) -> Check {
    Check {
        expectation: expectation.into(),
        measured,
        tolerance,
        // NaN never passes.
        pass: measured <= tolerance,
    }
}

fn bound(name: &str, a: &Matrix6<f64>, b: &Matrix6<f64>, scale: f64) -> Check {
    check(name, violation(a, b, scale), TOL_BOUND)
}

fn equal(name: &str, a: &Matrix6<f64>, b: &Matrix6<f64>, scale: f64) -> Check {
    check(name, (a - b).norm() / scale, TOL_EQUAL)
}

fn row(case: &str, estimator: String, m: &Matrix6<f64>, checks: Vec<Check>) -> Row {
    let moduli = Moduli::from_stiffness(m);
    Row {
        case: case.to_string(),
        estimator,
        k: moduli.k,
        g: moduli.g,
        residual: None,
        condition: None,
        zero_modes: None,
        warning: None,
        pass: checks.iter().all(|c| c.pass),
        checks,
    }
}

/// The exact row of a solve with the checks every exact solution must pass, plus `extra`.
fn exact_row(case: &str, s: &Solved, mut extra: Vec<Check>) -> Row {
    let mut checks = vec![
        // The exact field is the energy minimiser: its stress- and energy-based stiffnesses coincide.
        equal("exact σ = E", &s.exact, &s.exact_energy, s.scale),
        // U' = 0 is admissible: the uniform (Voigt) stiffness bounds the exact one (Eq. 15).
        bound("uniform ⪰ exact", &s.uniform, &s.exact_energy, s.scale),
        // The solve must have met its target. CG stops on its recursively updated residual; the one
        // recomputed from the field drifts from it by rounding (~ε κ ‖b‖ per restart-free run: 4e-10 at
        // κ = 2e6 in the worst case, measured 1.04e-12 at Z = 4.2), so 2 × target is the refusal line.
        check("residual ≤ 2e-12", s.residual, 2.0 * RESIDUAL),
    ];
    checks.append(&mut extra);
    let mut r = row(case, Method::Exact.to_string(), &s.exact, checks);
    r.residual = Some(s.residual);
    r.condition = s.condition;
    r.zero_modes = Some(s.zero_block_modes);
    r
}

/// The energy-based LAF row of order index `i`, with the bound every LAF field must pass, plus `extra`.
fn laf_row(case: &str, s: &Solved, i: usize, mut extra: Vec<Check>) -> Row {
    let l = &s.laf[i];
    // Any periodic field is admissible, so its energy bounds the exact one, at every m (Eq. 15).
    let mut checks = vec![bound("LAF_E ⪰ exact", &l.energy, &s.exact_energy, s.scale)];
    checks.append(&mut extra);
    let mut r = row(
        case,
        format!("{} m={} {}", Method::Laf, l.m, Basis::Energy),
        &l.energy,
        checks,
    );
    r.residual = Some(l.residual);
    r.zero_modes = Some(l.zero_modes);
    r.warning.clone_from(&l.warning);
    r
}

/// Rows comparing every estimator of `b` with the same estimator of `base` (an exact invariance).
fn invariance_rows(case: &str, base: &Solved, b: &Solved, what: &str) -> Vec<Row> {
    let name = format!("= {what}");
    let mut rows = vec![exact_row(
        case,
        b,
        vec![equal(&name, &b.exact, &base.exact, base.scale)],
    )];
    for (i, (x, y)) in base.laf.iter().zip(&b.laf).enumerate() {
        let mut checks = vec![equal(&name, &y.energy, &x.energy, base.scale)];
        // Stress-based too: the same field gives both.
        checks.push(equal(
            &format!("σ {name}"),
            &y.stress,
            &x.stress,
            base.scale,
        ));
        rows.push(laf_row(case, b, i, checks));
    }
    rows
}

/// The kt/kn sweep on a network rigid at kt = 0 (Z > 6): bounds at every ratio, and continuity as kt → 0.
///
/// Continuity of the exact moduli is a sandwich, both sides variational: `M(kt)` is non-decreasing in kt
/// (the energy of every field grows with kt, so does its minimum), and `M(kt) ⪯ Π_kt(U'(0))`, the energy
/// at kt of the kt = 0 solution (an admissible field), whose excess over `M(0)` is `kt · T`, T the
/// tangential energy of that field. So `M(0) ⪯ M(kt) ⪯ M(0) + kt T`: no jump, and the curve is the table.
///
/// LAF is no minimiser of a global energy, so for it the limit is used: a shell rigid at kt = 0 has a
/// translation solution analytic in kt (the rotations enter through a Schur complement ∝ kt), so
/// `LAF(kt) − LAF(0)` is linear for small kt: the change at 1e-9 is 1e-3 of that at 1e-6 (and that at
/// 1e-6 of that at 1e-3), up to second-order terms of relative size 1e-3; the tolerance is twice the
/// linear value plus a rounding floor of 1e-12 s.
fn sweep(
    rows: &mut Vec<Row>,
    name: &str,
    network: &Network,
    shells: &[usize],
) -> Result<(), StabilityError> {
    let mut solved = Vec::new();
    for &kt in &STIFFNESS_RATIOS {
        solved.push(solve(
            &format!("{name} kt/kn={kt}"),
            network,
            kt,
            1.0,
            shells,
        )?);
    }
    let zero = &solved[0];
    // The kt = 0 field has no rotations; at kt > 0 it is evaluated with the kt law's elements.
    for (k, &kt) in STIFFNESS_RATIOS.iter().enumerate() {
        let s = &solved[k];
        let case = format!("{name} kt/kn={kt}");
        let law = ContactLaw::with_ratio(kt);
        let elements = contact::elements(network, &law);
        let factor = network.mean_radius();
        let trial = field::evaluate(&elements, Some(&zero.field), network.volume).energy * factor;
        let mut extra = vec![bound(
            "Π_kt(U'(0)) ⪰ exact",
            &trial,
            &s.exact_energy,
            s.scale,
        )];
        if k > 0 {
            extra.push(bound(
                &format!("exact ⪰ exact(kt={})", STIFFNESS_RATIOS[k - 1]),
                &s.exact_energy,
                &solved[k - 1].exact_energy,
                s.scale,
            ));
        }
        rows.push(exact_row(&case, s, extra));
        for i in 0..s.laf.len() {
            let mut extra = Vec::new();
            if (1..=2).contains(&k) {
                // k = 1 (1e-9) against k = 2 (1e-6); k = 2 (1e-6) against k = 3 (1e-3).
                let change = |j: usize| (solved[j].laf[i].energy - zero.laf[i].energy).norm();
                let ratio = STIFFNESS_RATIOS[k] / STIFFNESS_RATIOS[k + 1];
                let allowed = 2.0 * ratio * change(k + 1) + 1e-12 * s.scale;
                extra.push(check(
                    format!(
                        "|LAF−LAF(0)| linear in kt (≤ 2·{ratio:.0e}·that at {})",
                        STIFFNESS_RATIOS[k + 1]
                    ),
                    change(k) / s.scale,
                    allowed / s.scale,
                ));
            }
            rows.push(laf_row(&case, s, i, extra));
        }
    }
    Ok(())
}

/// Reads a bundled fixture.
fn fixture(dir: &Path, name: &str) -> Result<Assembly, StabilityError> {
    Ok(Assembly::read(&dir.join(name))?)
}

/// Runs every case on the fixtures under `fixtures` and returns the table.
pub fn run(fixtures: &Path) -> Result<Table, StabilityError> {
    let start = std::time::Instant::now();
    let mut rows = Vec::new();
    stiffness_ratios(&mut rows, fixtures)?;
    let loose = Network::from_assembly(&fixture(fixtures, "jammed-z4.5-500")?);
    floppy(&mut rows, &loose)?;
    floppy_small_kt(&mut rows, &loose)?;
    near_isostatic(&mut rows, fixtures)?;
    polydisperse(&mut rows, fixtures)?;
    let fcc = fixture(fixtures, "fcc-perturbed-3")?;
    units(&mut rows, &fcc)?;
    sheared_and_wrapping(&mut rows, &fcc)?;
    Ok(Table {
        rows,
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// Case 1: the stiffness-ratio sweep on the dense network.
fn stiffness_ratios(rows: &mut Vec<Row>, fixtures: &Path) -> Result<(), StabilityError> {
    // 1. Stiffness ratios 0 … 10 on a network rigid even frictionless (Z = 6.44 > 6).
    let dense = Network::from_assembly(&fixture(fixtures, "jammed-z6-500")?);
    sweep(rows, "z6.44", &dense, &[1, 2, 3])?;
    Ok(())
}

/// Case 2: the floppy network at kt = 0.
fn floppy(rows: &mut Vec<Row>, loose: &Network) -> Result<(), StabilityError> {
    // 2. Floppy: Z = 4.50 < 6 at kt = 0. The Maxwell count (3 dofs per particle, 1 constraint per
    // contact) leaves 3N − Nc − 3 > 0 mechanisms, generically coupled to every strain: exact moduli 0.
    let case = "floppy z4.50 kt/kn=0";
    let s = solve(case, loose, 0.0, 1.0, &[1, 2, 3])?;
    let zero = Matrix6::zeros();
    let mut r = exact_row(
        case,
        &s,
        vec![
            equal("exact = 0 (floppy)", &s.exact_energy, &zero, s.scale),
            // kt = 0 drops every rotation exactly: 3 block modes per particle.
            check(
                format!("zero block modes = 3N = {}", 3 * loose.len()),
                (s.zero_block_modes as f64 - 3.0 * loose.len() as f64).abs(),
                0.0,
            ),
        ],
    );
    r.estimator = Method::Exact.to_string();
    rows.push(r);
    for i in 0..s.laf.len() {
        let flagged = s.laf[i].warning.is_some();
        rows.push(laf_row(
            case,
            &s,
            i,
            vec![check(
                "flagged meaningless (Z < 6 at kt = 0)",
                if flagged { 0.0 } else { 1.0 },
                0.0,
            )],
        ));
    }
    Ok(())
}

/// Case 2b: the floppy network at small kt > 0, by sparse LU and CG.
fn floppy_small_kt(rows: &mut Vec<Row>, loose: &Network) -> Result<(), StabilityError> {
    // 2b. The same floppy network at small kt > 0: rigid again, but only through the tangential springs, so
    // the exact moduli vanish linearly with kt (the mechanisms are resisted by energy ∝ kt). CG needs
    // ~√κ ∝ kt^(-1/2) iterations here; the sparse LU does not care. Expectations: each modulus below
    // its kt = 1e-3 value times (1e-6/1e-3) × 2 and above 0 (linear decay, not a blow-up), and the kt = 1e-3
    // moduli match CG's.
    let mut small = Vec::new();
    for kt in [1e-6, 1e-3] {
        let case = format!("floppy z4.50 kt/kn={kt:e} (LU)");
        let s = solve_with(&case, loose, kt, 1.0, &[], true)?;
        small.push((case, s));
    }
    let (lo, hi) = (&small[0].1, &small[1].1);
    let (m_lo, m_hi) = (
        Moduli::from_stiffness(&lo.exact),
        Moduli::from_stiffness(&hi.exact),
    );
    let linear = |a: f64, b: f64| {
        // 0 when 0 < a ≤ 2 · 1e-3 · b, else how far outside.
        if a > 0.0 && a <= 2e-3 * b {
            0.0
        } else {
            (a / (1e-3 * b)).abs()
        }
    };
    rows.push(exact_row(
        &small[0].0,
        lo,
        vec![
            check(
                "0 < K ≤ 2e-3 K(kt=1e-3) (linear in kt)",
                linear(m_lo.k, m_hi.k),
                0.0,
            ),
            check(
                "0 < G ≤ 2e-3 G(kt=1e-3) (linear in kt)",
                linear(m_lo.g, m_hi.g),
                0.0,
            ),
        ],
    ));
    let cg = solve("floppy z4.50 kt/kn=1e-3 (CG)", loose, 1e-3, 1.0, &[])?;
    rows.push(exact_row(
        &small[1].0,
        hi,
        vec![equal(
            "LU = CG at kt/kn = 1e-3",
            &hi.exact,
            &cg.exact,
            hi.exact.norm(),
        )],
    ));
    Ok(())
}

/// Case 3: the dense network thinned to near the frictional isostatic limit.
fn near_isostatic(rows: &mut Vec<Row>, fixtures: &Path) -> Result<(), StabilityError> {
    // 3. Near the frictional isostatic limit: contacts of the dense network removed at random to Z ≈ 4.2
    // (Z_iso = 4 with tangential stiffness).
    let thin = Network::from_assembly(&crate::model::synth::thin(
        &fixture(fixtures, "jammed-z6-500")?,
        4.2,
        1,
    ));
    let case = format!("near-isostatic z{:.2} kt/kn=0.8", thin.coordination());
    let s = solve(&case, &thin, 0.8, 1.0, &[1, 2])?;
    rows.push(exact_row(&case, &s, Vec::new()));
    for i in 0..s.laf.len() {
        rows.push(laf_row(&case, &s, i, Vec::new()));
    }
    Ok(())
}

/// Case 4: polydispersity 1:10, its conditioning, and its invariance under translation and replication.
fn polydisperse(rows: &mut Vec<Row>, fixtures: &Path) -> Result<(), StabilityError> {
    // 4. Polydispersity 1:10 (network radius ratio 9.8). Conditioning: with `U = [u; Rω]` and the
    // block-Jacobi preconditioner the radii enter the preconditioned operator only through the ratios
    // R_p/(R_p + R_q) ∈ (0, 1) of the contact arms, so the spread should not degrade κ: it must stay within
    // 10 × κ of the same network with every radius set to R̄ (same branch vectors, equal arms).
    let poly_assembly = fixture(fixtures, "jammed-poly10-600")?;
    let poly = Network::from_assembly(&poly_assembly);
    let mut equal_arms = poly.clone();
    let rbar = poly.mean_radius();
    equal_arms.radius.iter_mut().for_each(|r| *r = rbar);
    let ratio = poly.radius.iter().copied().fold(0.0, f64::max)
        / poly.radius.iter().copied().fold(f64::MAX, f64::min);
    for kt in [0.0, 0.8] {
        let case = format!("poly 1:{ratio:.1} kt/kn={kt}");
        let s = solve(&case, &poly, kt, 1.0, &[1, 2, 3])?;
        let reference = solve(&case, &equal_arms, kt, 1.0, &[])?;
        let kappa = |x: &Solved| x.condition.unwrap_or(f64::NAN);
        let allowed = 10.0 * kappa(&reference);
        rows.push(exact_row(
            &case,
            &s,
            vec![check("κ ≤ 10 κ(equal arms)", kappa(&s), allowed)],
        ));
        for i in 0..s.laf.len() {
            rows.push(laf_row(&case, &s, i, Vec::new()));
        }
    }
    let base = solve("poly", &poly, 0.8, 1.0, &[1, 2, 3])?;
    // Far from the origin: coordinates of 1e6 R̄ keep ~1e-10 R̄ absolute precision, so branch vectors
    // (differences) change by ~1e-10 relative, and the moduli by about as much (well within 1e-9).
    let offset = Vector3::new(1.0, -1.0, 1.0) * 1e6 * rbar;
    let far = Network::from_assembly(&transform::translate(&poly_assembly, offset));
    let case = "poly offset 1e6 R";
    rows.extend(invariance_rows(
        case,
        &base,
        &solve(case, &far, 0.8, 1.0, &[1, 2, 3])?,
        "unshifted",
    ));
    // Replication: the unfolded-graph shells and the periodic exact solution do not see the cell size.
    let big = Network::from_assembly(&transform::replicate(&poly_assembly, [2, 1, 1]));
    let case = "poly replicated 2x1x1";
    rows.extend(invariance_rows(
        case,
        &base,
        &solve(case, &big, 0.8, 1.0, &[1, 2, 3])?,
        "1x1x1",
    ));
    Ok(())
}

/// Case 5: units (lengths and kn scaled) leave the dimensionless moduli unchanged.
fn units(rows: &mut Vec<Row>, fcc: &Assembly) -> Result<(), StabilityError> {
    // 5. Units: lengths × λ and kn × μ leave every dimensionless modulus unchanged (the problem is the
    // same after scaling U by λ and forces by μλ).
    let fcc_net = Network::from_assembly(fcc);
    let base = solve("units", &fcc_net, 0.7, 1.0, &[1, 2])?;
    for (lambda, kn) in [(1e-6, 1e12), (1e6, 1e-6), (1e-6, 1e-6), (1e6, 1e12)] {
        let case = format!("units L×{lambda:e} kn={kn:e}");
        let net = Network::from_assembly(&transform::scale(fcc, lambda));
        rows.extend(invariance_rows(
            &case,
            &base,
            &solve(&case, &net, 0.7, kn, &[1, 2])?,
            "L×1 kn=1",
        ));
    }
    Ok(())
}

/// Cases 6 and 7: a sheared description of the cell, and shells that wrap it (against one base solution).
fn sheared_and_wrapping(rows: &mut Vec<Row>, fcc: &Assembly) -> Result<(), StabilityError> {
    let fcc_net = Network::from_assembly(fcc);
    // 6. A sheared (triclinic) description of the same periodic cell: the same infinite packing.
    let base = solve("sheared", &fcc_net, 0.4, 1.0, &[1, 2, 3, 4])?;
    let u = [[1, 0, 0], [2, 1, 0], [-1, 1, 1]];
    let sheared = transform::rebase(fcc, u)
        .ok_or_else(|| StabilityError::Setup(format!("{u:?} is not unimodular")))?;
    let case = "sheared cell [[1,0,0],[2,1,0],[-1,1,1]]";
    let net = Network::from_assembly(&sheared);
    rows.extend(invariance_rows(
        case,
        &base,
        &solve(case, &net, 0.4, 1.0, &[1, 2, 3, 4])?,
        "cubic cell",
    ));

    // 7. Shells that wrap the 8.5 R cell several times (m = 4 holds several images of one particle), and
    // replication 2×1×2: the unfolded graph makes them identical node for node.
    let shell = Shell::build(&fcc_net, 0, 4);
    let distinct: std::collections::HashSet<usize> = shell.nodes.iter().map(|(p, _)| *p).collect();
    let images = shell.nodes.len() as f64 / distinct.len() as f64;
    let big = Network::from_assembly(&transform::replicate(fcc, [2, 1, 2]));
    let case = format!("wrapping m≤4 ({images:.1} img/particle) 2x1x2");
    let mut wrap = invariance_rows(
        &case,
        &base,
        &solve(&case, &big, 0.4, 1.0, &[1, 2, 3, 4])?,
        "1x1x1",
    );
    if let Some(last) = wrap.last_mut() {
        last.checks.push(check(
            "the m=4 shell wraps the cell (images > 1)",
            if images > 1.0 { 0.0 } else { 1.0 },
            0.0,
        ));
        last.pass = last.checks.iter().all(|c| c.pass);
    }
    rows.extend(wrap);
    Ok(())
}

/// The human table: one line per row, its checks (worst measured/tolerance), pass or FAIL.
pub fn table(t: &Table) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{:<44} {:<16} {:>12} {:>12} {:>9} {:>9} {:>6} {:<4} expectations (measured ≤ tolerance)",
        "case", "estimator", "K R/kn", "G R/kn", "residual", "cond", "zeros", "pass"
    );
    let opt = |x: Option<f64>| x.map_or("-".to_string(), |v| format!("{v:.2e}"));
    for r in &t.rows {
        let checks: Vec<String> = r
            .checks
            .iter()
            .map(|c| {
                format!(
                    "{} [{:.1e} ≤ {:.0e}]{}",
                    c.expectation,
                    c.measured,
                    c.tolerance,
                    if c.pass { "" } else { " FAILED" }
                )
            })
            .collect();
        let _ = writeln!(
            out,
            "{:<44} {:<16} {:>12.6e} {:>12.6e} {:>9} {:>9} {:>6} {:<4} {}{}",
            r.case,
            r.estimator,
            r.k,
            r.g,
            opt(r.residual),
            opt(r.condition),
            r.zero_modes.map_or("-".to_string(), |z| z.to_string()),
            if r.pass { "pass" } else { "FAIL" },
            if r.warning.is_some() {
                "[flagged: meaningless] "
            } else {
                ""
            },
            checks.join("; ")
        );
    }
    let failed = t.rows.iter().filter(|r| !r.pass).count();
    let _ = writeln!(
        out,
        "{} rows, {} failed, {:.1} s",
        t.rows.len(),
        failed,
        t.seconds
    );
    out
}
