//! The exact estimator: global equilibrium of the periodic fluctuations (Eq. 22), solved by block-Jacobi
//! preconditioned conjugate gradients for the six Mandel probes at once (or, as bench options, other
//! preconditioners: two-level, block SSOR), or by a sparse Cholesky direct solve.
//!
//! `K` is positive semi-definite: three rigid translations always, every rotation when `kt = 0`, and floppy
//! clusters in loose networks. The right-hand side is always in the range of `K`, and CG started from zero
//! on a consistent semi-definite system with an SPD preconditioner converges to a solution (Kaasschieter
//! 1988); every solution gives the same contact forces. The block pseudo-inverse drops the exact zero modes
//! of the diagonal blocks (the rotations at `kt = 0`).

use nalgebra::{Matrix3, Matrix6, SymmetricEigen, Vector6};
use rayon::prelude::*;

use crate::estimate::PredictError;
use crate::estimate::aggregation::{self, Aggregates, Prolongation};
use crate::estimate::budget;
use crate::estimate::cholesky::{Analysis, Screen, ShiftedCholesky};
use crate::estimate::coarse::{COARSE_SHIFTS, RigidCoarse};
use crate::estimate::gauss_seidel::BlockSsor;
use crate::estimate::soft_clusters::SoftClusters;
use crate::model::contact::ContactElement;
use crate::model::field::Field;
use crate::model::network::{Network, incidence_lists};

/// Which solver the exact estimator uses (`--solver`, a scene's `solver`).
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    Eq,
    Hash,
    serde::Serialize,
    serde::Deserialize,
    clap::ValueEnum,
)]
#[serde(rename_all = "kebab-case")]
pub enum Solver {
    /// The direct solve at once on a network below Z = 6 at 0 < kt/kn < [`AUTO_DIRECT_KT`] when its
    /// factorisation is cheap ([`AUTO_DIRECT_AT_ONCE_FLOPS`]) or kt/kn < [`AUTO_CG_FIRST_KT`]; otherwise CG
    /// (preconditioned by [`PreconditionerKind::Auto`]), abandoned for the direct solve when the Lanczos
    /// estimate from its first iterations predicts more than [`AUTO_PREDICTED_LIMIT`] iterations, or when
    /// it reaches [`AUTO_ITERATION_LIMIT`]; when the direct solve's factor would pass
    /// [`AUTO_DIRECT_BYTES`] (or the memory available) the abandoned run is an error naming `--solver`
    /// and `--max-iterations` instead.
    #[default]
    Auto,
    /// Block-Jacobi CG only; reaching the iteration limit is an error.
    Cg,
    /// Iterative refinement with a sparse Cholesky factorisation of `K` (plus a relative shift of 1e-12
    /// on its diagonal): a few iterations at any kt, at the cost of the factorisation.
    Direct,
}

impl Solver {
    /// The name in options, scenes and JSON.
    pub fn name(self) -> &'static str {
        match self {
            Solver::Auto => "auto",
            Solver::Cg => "cg",
            Solver::Direct => "direct",
        }
    }
}

impl std::fmt::Display for Solver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.name())
    }
}

/// Under [`Solver::Auto`], CG gives way to the direct solve when the bound on its iterations from the
/// Ritz values at a checkpoint ([`predicted_iterations`]: the classical `½ √κ ln(2/tol)`, or less when a
/// few of them lie far below the rest) exceeds this. The bound overestimates CG on these networks by 2–3×
/// (see reports/bench/README.md), so well-conditioned solves (a few hundred iterations) stay on CG, and
/// the direct solve costs less than this many iterations up to ~10⁵ particles.
pub const AUTO_PREDICTED_LIMIT: f64 = 5000.0;

/// Under [`Solver::Auto`], CG gives way to the direct solve at this many iterations whatever the estimate.
pub const AUTO_ITERATION_LIMIT: usize = 5000;

/// Iterations at which [`Solver::Auto`] checks the Lanczos estimate (the tridiagonal eigenproblem costs
/// O(k³), negligible up to a few hundred).
const AUTO_CHECKPOINTS: [usize; 4] = [32, 64, 128, 256];

/// The final Lanczos estimate uses at most this many CG coefficients (a dense eigenproblem of that size).
const LANCZOS_MAX: usize = 1000;

/// Options of the exact solve.
#[derive(Clone, Copy, Debug)]
pub struct ExactOptions {
    /// Target relative residual `‖b − K U'‖ / ‖b‖`, per probe.
    pub tolerance: f64,
    /// CG's iteration limit; reaching it is an error ([`PredictError::IterationLimit`]).
    pub max_iterations: usize,
    pub solver: Solver,
    /// CG's preconditioner (the direct solve has its own).
    pub preconditioner: PreconditionerKind,
    /// [`Solver::Auto`] uses the direct solve only when its factor, sized by the symbolic analysis
    /// before any numeric work, takes at most this many bytes ([`AUTO_DIRECT_BYTES`]) and fits in the
    /// memory available; beyond, a CG run it predicts slow is an error.
    pub auto_direct_bytes: usize,
    /// [`Solver::Auto`] factorises at once, without trying CG, a network it expects ill-conditioned
    /// only when the factorisation takes at most this many flops ([`AUTO_DIRECT_AT_ONCE_FLOPS`]);
    /// a larger factor waits for CG's checkpoints to call CG slow.
    pub auto_direct_at_once_flops: f64,
}

impl Default for ExactOptions {
    fn default() -> Self {
        Self {
            tolerance: 1e-10,
            max_iterations: 50_000,
            solver: Solver::Auto,
            preconditioner: PreconditionerKind::Auto,
            auto_direct_bytes: AUTO_DIRECT_BYTES,
            auto_direct_at_once_flops: AUTO_DIRECT_AT_ONCE_FLOPS,
        }
    }
}

/// CG's preconditioner.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum PreconditionerKind {
    /// Two-level on a large, well-connected 3D network in the contact form (at least
    /// [`TWO_LEVEL_FROM`] particles, Z ≥ [`TWO_LEVEL_Z`], kt/kn ≥ [`TWO_LEVEL_KT`]), where it is measured faster;
    /// block-Jacobi otherwise.
    #[default]
    Auto,
    /// The pseudo-inverse of each particle's diagonal block.
    BlockJacobi,
    /// Block-Jacobi plus a coarse correction on the six rigid motions of aggregates: boxes of a grid of
    /// about 1.5 √N cells of the periodic cell, split into their connected pieces (additive two-level
    /// Schwarz with unsmoothed aggregation).
    TwoLevel,
    /// Block-Jacobi plus the coarse correction on the smoothed rigid motions `(I − ω D⁺ K) P₀` of the
    /// same aggregates, added (additive two-level with smoothed aggregation).
    Smoothed,
    /// A symmetric two-grid cycle: a damped block-Jacobi sweep, the coarse correction on the smoothed
    /// rigid motions, and the same sweep again (multiplicative, two extra products with `K` per step).
    VCycle,
    /// Symmetric block Gauss–Seidel over a multicolouring of the particles (block SSOR with
    /// [`SSOR_OMEGA`]), CG run on Eisenstat's transformed system: the two sweeps per step replace the
    /// product with `K`.
    Ssor,
    /// Block-Jacobi with block CG: one Krylov space shared by the six probes, the search block's
    /// dependent directions deflated (`lanes::block_cg`; the contact form of `K` only, else plain CG).
    BlockCg,
}

/// The relaxation of [`PreconditionerKind::Ssor`]: 1 is symmetric block Gauss–Seidel (on the Z = 4.95
/// fixture of 1,859 particles: 105 iterations at ω = 1, 108 at 1.2, 121 at 1.4, 145 at 1.6).
pub const SSOR_OMEGA: f64 = 1.0;

/// CG with SSOR checks its true residual this often once near the target (each check costs a sweep and
/// a product with `K`, about one step).
const EISENSTAT_CHECK_EVERY: usize = 4;

/// The exact field and how it was reached.
#[derive(Clone, Debug)]
pub struct ExactSolution {
    pub field: Field,
    /// Largest relative residual over the six probes, recomputed from the final field.
    pub residual: f64,
    pub iterations: usize,
    /// Eigen-directions of the diagonal blocks dropped as exact zero modes (3 per particle at `kt = 0`).
    pub zero_block_modes: usize,
    /// Condition number of the preconditioned operator on the Krylov space (zero modes excluded),
    /// estimated from the CG coefficients of the first loaded probe (Lanczos); none for direct solves.
    pub condition_estimate: Option<f64>,
    /// The solver that produced the field: [`Solver::Cg`] (the Krylov iteration: CG, or BiCGStab for a
    /// non-symmetric `K`) or [`Solver::Direct`] (never `Auto`).
    pub solver: Solver,
    /// CG's preconditioner as applied (never `Auto`); none for the direct solve.
    pub preconditioner: Option<PreconditionerKind>,
}

/// The Lanczos tridiagonal built from CG's `α_j`, `β_j` (Saad, Iterative Methods, §6.7.3:
/// `T_jj = 1/α_j + β_{j−1}/α_{j−1}`, `T_{j,j+1} = √β_j / α_j`), of at most [`LANCZOS_MAX`] steps;
/// none from fewer than two.
fn lanczos_tridiagonal(alpha: &[f64], beta: &[f64]) -> Option<nalgebra::DMatrix<f64>> {
    let k = alpha.len().min(LANCZOS_MAX);
    if k < 2 {
        return None;
    }
    let mut t = nalgebra::DMatrix::<f64>::zeros(k, k);
    for j in 0..k {
        t[(j, j)] = 1.0 / alpha[j]
            + if j > 0 {
                beta[j - 1] / alpha[j - 1]
            } else {
                0.0
            };
        if j + 1 < k {
            let off = beta[j].sqrt() / alpha[j];
            t[(j, j + 1)] = off;
            t[(j + 1, j)] = off;
        }
    }
    Some(t)
}

/// The Ritz values of [`lanczos_tridiagonal`], ascending, each with its residual `|T_{k,k+1}| |y_k|`
/// (`y` its eigenvector of `T`, `k` the last step): how far the Ritz pair is from an eigenpair of the
/// preconditioned operator. None when rounding leaves a Ritz value not positive.
fn ritz_values(alpha: &[f64], beta: &[f64]) -> Option<Vec<Ritz>> {
    let t = lanczos_tridiagonal(alpha, beta)?;
    let k = t.nrows();
    let next = beta[k - 1].sqrt() / alpha[k - 1];
    let eig = nalgebra::SymmetricEigen::new(t);
    let mut ritz: Vec<Ritz> = (0..k)
        .map(|i| Ritz {
            value: eig.eigenvalues[i],
            residual: next * eig.eigenvectors[(k - 1, i)].abs(),
        })
        .collect();
    ritz.sort_by(|a, b| a.value.total_cmp(&b.value));
    (ritz[0].value > 0.0).then_some(ritz)
}

/// A Ritz value of the Lanczos tridiagonal and its residual.
#[derive(Clone, Copy, Debug)]
struct Ritz {
    value: f64,
    residual: f64,
}

/// The Lanczos estimate of the condition number, `λmax/λmin` of [`lanczos_tridiagonal`], from its
/// eigenvalues alone (without the eigenvectors, a fraction of the cost at 1,000 steps).
fn lanczos_condition(alpha: &[f64], beta: &[f64]) -> Option<f64> {
    let eig = lanczos_tridiagonal(alpha, beta)?.symmetric_eigenvalues();
    let (lo, hi) = (eig.min(), eig.max());
    (lo > 0.0).then(|| hi / lo)
}

/// One contact's share of Eq. 22 in general (possibly non-symmetric) form: the blocks
/// `[K_pp, K_pq, K_qp, K_qq]` and the generalised forces on p and q of the six unit probes.
#[derive(Clone, Debug)]
pub struct GeneralElement {
    pub p: usize,
    pub q: usize,
    pub blocks: [Matrix6<f64>; 4],
    pub load: (Matrix6<f64>, Matrix6<f64>),
}

impl From<&ContactElement> for GeneralElement {
    fn from(e: &ContactElement) -> Self {
        Self {
            p: e.p,
            q: e.q,
            blocks: e.blocks(),
            load: e.mean_forces(),
        }
    }
}

/// `K` in block form: per-particle diagonal blocks and the two off-diagonal blocks of each contact.
pub(super) struct BlockOperator {
    pub(super) diag: Vec<Matrix6<f64>>,
    /// `(p, q, K_pq, K_qp)` of each contact.
    off: Vec<(usize, usize, Matrix6<f64>, Matrix6<f64>)>,
    incidence_start: Vec<usize>,
    incidence: Vec<usize>,
}

impl BlockOperator {
    pub(super) fn new(
        n: usize,
        elements: impl Iterator<Item = (usize, usize, [Matrix6<f64>; 4])>,
    ) -> Self {
        let mut diag = vec![Matrix6::zeros(); n];
        let mut off = Vec::new();
        for (p, q, [kpp, kpq, kqp, kqq]) in elements {
            diag[p] += kpp;
            diag[q] += kqq;
            off.push((p, q, kpq, kqp));
        }
        let (start, incidence) =
            crate::model::network::incidence_lists(n, off.iter().map(|&(p, q, _, _)| (p, q)));
        Self {
            diag,
            off,
            incidence_start: start,
            incidence,
        }
    }

    /// `y = K x`, gathered per particle so that particles are independent (parallel, deterministic).
    pub(super) fn apply(&self, x: &[Matrix6<f64>], y: &mut [Matrix6<f64>]) {
        y.par_iter_mut().enumerate().for_each(|(i, yi)| {
            let mut acc = self.diag[i] * x[i];
            for &k in &self.incidence[self.incidence_start[i]..self.incidence_start[i + 1]] {
                let (p, q, kpq, kqp) = &self.off[k];
                if *p == i {
                    acc += kpq * x[*q];
                } else {
                    acc += kqp * x[*p];
                }
            }
            *yi = acc;
        });
    }
}

/// `K = Σ_c Bᵀ S B` applied contact by contact when every `B_p = [−I R_p]`, `B_q = [I R_q]` (the paper's
/// and the mid-overlap conventions): `f = S (u_q − u_p + R_p w_p + R_q w_q)` costs a third of the two
/// 6×6 block products it replaces, and `S`, `R_p`, `R_q` are a quarter of their storage.
pub(super) struct ContactOperator {
    pub(super) ends: Vec<(usize, usize)>,
    /// `S`, `R_p`, `R_q` of each contact, row-major.
    pub(super) mats: Vec<[[f64; 9]; 3]>,
    /// Per particle, its contacts (index times two) with its end in the low bit (0 for p, 1 for q).
    pub(super) incidence_start: Vec<usize>,
    pub(super) incidence: Vec<usize>,
}

/// Row-major copy of a 3×3 matrix.
fn row_major(m: &Matrix3<f64>) -> [f64; 9] {
    std::array::from_fn(|k| m[(k / 3, k % 3)])
}

/// Per probe column, `f = S (u_q − u_p + R_p w_p + R_q w_q)`, stored as 6 columns of 3.
#[inline(always)]
fn contact_force(m: &[[f64; 9]; 3], xp: &[f64], xq: &[f64], f: &mut [f64; 18]) {
    let [s, rp, rq] = m;
    for c in 0..6 {
        let (xp, xq) = (&xp[6 * c..6 * c + 6], &xq[6 * c..6 * c + 6]);
        let mut d = [0.0; 3];
        for r in 0..3 {
            d[r] = xq[r] - xp[r]
                + rp[3 * r] * xp[3]
                + rp[3 * r + 1] * xp[4]
                + rp[3 * r + 2] * xp[5]
                + rq[3 * r] * xq[3]
                + rq[3 * r + 1] * xq[4]
                + rq[3 * r + 2] * xq[5];
        }
        for r in 0..3 {
            f[3 * c + r] = s[3 * r] * d[0] + s[3 * r + 1] * d[1] + s[3 * r + 2] * d[2];
        }
    }
}

impl ContactOperator {
    /// `None` when some contact's translation blocks are not exactly `∓I`. Particle `i` is `rank[i]` here.
    pub(super) fn new(n: usize, elements: &[ContactElement], rank: &[usize]) -> Option<Self> {
        // Contacts in the order of their first end, so that the force pass sweeps x almost in order.
        // The keys are read once: a sort reading them from the elements would scatter over ~1 kB each.
        // Ties in contact order, as a stable sort leaves them.
        let first: Vec<usize> = elements
            .par_iter()
            .map(|e| rank[e.p].min(rank[e.q]))
            .collect();
        let mut order: Vec<usize> = (0..elements.len()).collect();
        order.par_sort_unstable_by_key(|&c| (first[c], c));
        if !elements.par_iter().all(|e| e.rotation_parts().is_some()) {
            return None;
        }
        let (ends, mats): (Vec<_>, Vec<_>) = order
            .par_iter()
            .map(|&c| {
                let e = &elements[c];
                let (rp, rq) = e.rotation_parts().unwrap_or_default();
                (
                    (rank[e.p], rank[e.q]),
                    [row_major(&e.s), row_major(&rp), row_major(&rq)],
                )
            })
            .unzip();
        // The shared incidence lists, with each contact's end in the low bit. A contact of a particle with
        // its own image is listed twice in a row, its p end first.
        let (start, edges) = incidence_lists(n, ends.iter().copied());
        let incidence = (0..n)
            .flat_map(|i| (start[i]..start[i + 1]).map(move |slot| (i, slot)))
            .map(|(i, slot)| {
                let k = edges[slot];
                let second = slot > start[i] && edges[slot - 1] == k;
                2 * k + usize::from(ends[k].0 != i || second)
            })
            .collect();
        Some(Self {
            ends,
            mats,
            incidence_start: start,
            incidence,
        })
    }

    /// `y = K x` in two passes: contact forces `f_c` (independent per contact), then per particle the
    /// gathered `B_iᵀ f_c` (independent per particle), both parallel and deterministic. Returns the
    /// column dots `xᵀ K x` too, which CG needs right after.
    pub(super) fn apply(
        &self,
        x: &[Matrix6<f64>],
        y: &mut [Matrix6<f64>],
        forces: &mut Vec<[f64; 18]>,
    ) -> Vector6<f64> {
        forces.resize(self.ends.len(), [0.0; 18]);
        forces
            .par_iter_mut()
            .zip(self.ends.par_iter().zip(self.mats.par_iter()))
            .with_min_len(1024)
            .for_each(|(f, (&(p, q), m))| contact_force(m, x[p].as_slice(), x[q].as_slice(), f));
        let forces = &forces[..];
        y.par_iter_mut()
            .zip(x.par_iter())
            .enumerate()
            .with_min_len(512)
            .map(|(i, (yi, xi))| {
                let mut acc = [0.0; 36];
                for &k in &self.incidence[self.incidence_start[i]..self.incidence_start[i + 1]] {
                    let f = &forces[k >> 1];
                    let at_q = k & 1 == 1;
                    let rot = &self.mats[k >> 1][1 + (k & 1)];
                    let sign = if at_q { 1.0 } else { -1.0 };
                    for c in 0..6 {
                        let f = &f[3 * c..3 * c + 3];
                        let a = &mut acc[6 * c..6 * c + 6];
                        a[0] += sign * f[0];
                        a[1] += sign * f[1];
                        a[2] += sign * f[2];
                        // Rᵀ f: the generalised moment of the contact force.
                        for r in 0..3 {
                            a[3 + r] += rot[r] * f[0] + rot[3 + r] * f[1] + rot[6 + r] * f[2];
                        }
                    }
                }
                *yi = Matrix6::from_column_slice(&acc);
                let (xs, mut dots) = (xi.as_slice(), Vector6::zeros());
                for c in 0..6 {
                    dots[c] = (0..6).map(|r| xs[6 * c + r] * acc[6 * c + r]).sum::<f64>();
                }
                dots
            })
            .collect::<Vec<_>>()
            .into_iter()
            .fold(Vector6::zeros(), |s, v| s + v)
    }
}

/// Moore–Penrose inverse of a symmetric PSD 6×6 block, dropping eigenvalues below `1e-12 · λ_max`.
pub(super) fn block_pseudo_inverse(d: &Matrix6<f64>) -> (Matrix6<f64>, usize) {
    // A block with `‖D‖_F ‖D⁻¹‖_F < 1e12` has `κ₂ < 1e12`, so no eigenvalue to drop: its inverse is the
    // pseudo-inverse, and Cholesky gives it at a fraction of the eigendecomposition's cost.
    if let Some(cholesky) = d.cholesky() {
        let inverse = cholesky.inverse();
        if d.norm() * inverse.norm() < 1e12 {
            return (inverse, 0);
        }
    }
    let eig = SymmetricEigen::new(*d);
    let lmax = eig.eigenvalues.iter().copied().fold(0.0, f64::max);
    let mut inv = Vector6::zeros();
    let mut dropped = 0;
    for k in 0..6 {
        let l = eig.eigenvalues[k];
        if l > 1e-12 * lmax {
            inv[k] = 1.0 / l;
        } else {
            dropped += 1;
        }
    }
    let v = eig.eigenvectors;
    (v * Matrix6::from_diagonal(&inv) * v.transpose(), dropped)
}

/// Which probes carry a load above rounding noise (a probe whose load is noise, as on perfect lattices
/// where every particle is a centre of symmetry, has U' = 0 as its exact answer), and the norm each
/// probe's residual is measured against: ‖b‖, or the force scale where b is noise.
pub(super) fn loaded_probes(b: &[Matrix6<f64>], scale: &Vector6<f64>) -> ([bool; 6], Vector6<f64>) {
    let bnorm = column_dots(b, b).map(f64::sqrt);
    let active: [bool; 6] = std::array::from_fn(|a| bnorm[a] > 1e-12 * scale[a]);
    let reference = Vector6::from_fn(|a, _| {
        if active[a] {
            bnorm[a]
        } else {
            scale[a].max(f64::MIN_POSITIVE)
        }
    });
    (active, reference)
}

/// Column-wise dot products `Σ_i a_i ∘ b_i` summed over rows: one value per probe.
pub(super) fn column_dots(a: &[Matrix6<f64>], b: &[Matrix6<f64>]) -> Vector6<f64> {
    a.par_iter()
        .zip(b.par_iter())
        .with_min_len(1024)
        .map(|(x, y)| x.component_mul(y).row_sum().transpose())
        .collect::<Vec<_>>()
        .into_iter()
        .fold(Vector6::zeros(), |s, v| s + v)
}

/// Right-hand side `b = −Σ_c Bᵀ S Δ̄` of Eq. 22 for the six probes, and the per-contact force scale
/// `√Σ_c ‖Bᵀ S Δ̄‖²` used to recognise a right-hand side that is zero up to rounding.
pub fn right_hand_side(network: &Network, elements: &[ContactElement]) -> (Field, Vector6<f64>) {
    let particles: Vec<usize> = (0..network.len()).collect();
    let loads = per_particle(
        &particles,
        elements,
        (Matrix6::zeros(), Vector6::zeros()),
        add_mean_force,
    )
    .collect::<Vec<_>>();
    loads_and_scale(loads.into_iter())
}

/// Adds one contact end's mean-field load to a particle's `(b, Σ squares)`.
fn add_mean_force((b, squares): &mut (Matrix6<f64>, Vector6<f64>), e: &ContactElement, at_q: bool) {
    let f = e.mean_force(at_q);
    *b += f;
    *squares += f.component_mul(&f).row_sum().transpose();
}

/// The loads `b` and the force scale `√Σ squares` from each particle's `(b, Σ squares)`, in particle
/// order.
fn loads_and_scale(
    loads: impl Iterator<Item = (Matrix6<f64>, Vector6<f64>)>,
) -> (Field, Vector6<f64>) {
    let mut scale = Vector6::zeros();
    let b = loads
        .map(|(b, squares)| {
            scale += squares;
            b
        })
        .collect();
    (b, scale.map(f64::sqrt))
}

/// For each of `particles` (a permutation of all of them) in turn, `add(sum, c, at_q)` from `zero` over
/// its contacts `c` in contact order (`at_q`: which end it is): the bits of a serial loop over the
/// contacts adding to both ends, the particles in parallel.
fn per_particle<'a, T: Clone + Send + Sync + 'a>(
    particles: &'a [usize],
    elements: &'a [ContactElement],
    zero: T,
    add: impl Fn(&mut T, &ContactElement, bool) + Sync + Send + 'a,
) -> impl IndexedParallelIterator<Item = T> + 'a {
    let (start, edges) = incidence_lists(particles.len(), elements.iter().map(|e| (e.p, e.q)));
    particles.par_iter().map(move |&i| {
        let list = &edges[start[i]..start[i + 1]];
        let mut sum = zero.clone();
        for (slot, &k) in list.iter().enumerate() {
            // A contact of a particle with its own image is listed twice in a row, its p end first.
            let at_q = elements[k].p != i || (slot > 0 && list[slot - 1] == k);
            add(&mut sum, &elements[k], at_q);
        }
        sum
    })
}

pub(super) fn rhs_from_loads(
    n: usize,
    loads: impl Iterator<Item = (usize, usize, (Matrix6<f64>, Matrix6<f64>))>,
) -> (Field, Vector6<f64>) {
    let mut b = vec![Matrix6::zeros(); n];
    let mut scale = Vector6::zeros();
    for (p, q, (fp, fq)) in loads {
        b[p] += fp;
        b[q] += fq;
        scale += fp.component_mul(&fp).row_sum().transpose()
            + fq.component_mul(&fq).row_sum().transpose();
    }
    (b, scale.map(f64::sqrt))
}

/// CG's step length per probe, `α = rᵀz / pᵀKp`; zero for a probe whose `rᵀz` or `pᵀKp` is not
/// positive (converged or inactive: its search direction may vanish).
pub(super) fn step_length(rz: &[f64], pkp: &[f64]) -> [f64; 6] {
    std::array::from_fn(|a| {
        if pkp[a] > 0.0 && rz[a] > 0.0 {
            rz[a] / pkp[a]
        } else {
            0.0
        }
    })
}

/// CG's direction update per probe, `β = r_newᵀz_new / rᵀz`; zero where `rᵀz` is not positive.
pub(super) fn direction_ratio(rz_new: &[f64], rz: &[f64]) -> [f64; 6] {
    std::array::from_fn(|a| if rz[a] > 0.0 { rz_new[a] / rz[a] } else { 0.0 })
}

/// Watches CG's Lanczos coefficients (alphas, betas) and says when the run is too slow to go on.
pub(super) type CgMonitor<'a> = dyn FnMut(&[f64], &[f64]) -> bool + 'a;

/// Whether CG stops before its next step: at `limit` iterations, or abandoned when `too_slow` (asked
/// at [`AUTO_CHECKPOINTS`] with the Lanczos coefficients so far) says so.
pub(super) fn limit_reached(
    iterations: usize,
    limit: usize,
    too_slow: &mut Option<&mut CgMonitor>,
    alphas: &[f64],
    betas: &[f64],
) -> Option<Stop> {
    if iterations >= limit {
        return Some(Stop::Limit);
    }
    let abandoned = AUTO_CHECKPOINTS.contains(&iterations)
        && too_slow.as_mut().is_some_and(|f| f(alphas, betas));
    abandoned.then_some(Stop::Abandoned)
}

/// Networks from this size on solve a non-symmetric `K` by BiCGStab rather than sparse LU under
/// `Solver::Auto`: the LU's fill-in grows faster than N (at 30,000 particles it passed 20 GB); below it
/// the LU is cheap and exact.
pub const ITERATIVE_GENERAL_FROM: usize = 10_000;

/// Solves Eq. 22 for all non-rattlers and the six unit probes. A symmetric `K` is solved as
/// `options.solver` says (CG, the Cholesky-refined direct solve, or CG giving way to it); a
/// non-symmetric one (the yade convention) by sparse LU (`Direct`, or `Auto` below
/// `ITERATIVE_GENERAL_FROM` particles) or block-Jacobi BiCGStab (`Cg`, or `Auto` from there on).
pub fn solve(
    network: &Network,
    elements: &[ContactElement],
    options: &ExactOptions,
) -> Result<ExactSolution, PredictError> {
    if !elements.par_iter().all(ContactElement::is_symmetric) {
        let general: Vec<GeneralElement> = elements.iter().map(GeneralElement::from).collect();
        let n = network.len();
        let iterative = match options.solver {
            Solver::Direct => false,
            Solver::Cg => true,
            Solver::Auto => n >= ITERATIVE_GENERAL_FROM,
        };
        let (field, residual, iterations, solver) = if iterative {
            let (field, residual, iterations) = super::bicgstab::solve(n, &general, options)?;
            (field, residual, iterations, Solver::Cg)
        } else {
            let (field, residual) = solve_general(n, &general, options)?;
            (field, residual, 0, Solver::Direct)
        };
        return Ok(ExactSolution {
            field,
            residual,
            iterations,
            zero_block_modes: 0,
            condition_estimate: None,
            solver,
            preconditioner: (solver == Solver::Cg).then_some(PreconditionerKind::BlockJacobi),
        });
    }
    let mut system = SymmetricSystem::new(network, elements);
    let jacobi = system.block_jacobi();
    let asked = options.preconditioner;
    let options = &ExactOptions {
        preconditioner: system.preconditioner(asked, network, elements, jacobi.1),
        ..*options
    };
    let auto = options.solver == Solver::Auto;
    if options.solver == Solver::Direct {
        let analysis = system.analyse(elements, options)?;
        analysis.fits(budget::available_memory())?;
        return system.direct(
            ShiftedCholesky::from_analysis(analysis, options)?,
            &jacobi,
            options,
        );
    }
    // Auto sizes the factor only when it considers the direct solve, and keeps the answer.
    let mut direct_bound: Option<Result<Analysis, f64>> = None;
    let kt_kn = stiffness_ratio(elements);
    if auto && ill_conditioned(network, kt_kn) {
        match system.analyse_within(elements, options)? {
            Ok(analysis) if direct_at_once(&analysis, kt_kn, options) => {
                let cholesky = ShiftedCholesky::from_analysis(analysis, options)?;
                return system.direct(cholesky, &jacobi, options);
            }
            // A factor too costly to take unseen: CG first, and the factorisation, if its checkpoints
            // call CG slow, from this analysis.
            known => direct_bound = Some(known),
        }
    }
    // The additive two-level preconditioner on the contact form runs in the lane CG; the others, and
    // every one on the block form, in the general CG below.
    let (options, lane_coarse) = match (options.preconditioner, &system.op) {
        (PreconditionerKind::TwoLevel, SymmetricOperator::Contacts(..)) => {
            let aggregates = system.aggregates(network, elements);
            let soft = SoftClusters::new(elements, &system.rank, &system.diag, &jacobi.0);
            match RigidCoarse::new(&aggregates, elements, &system.rank, soft, options) {
                Ok(coarse) => (*options, Some(coarse)),
                // Auto's choice is a speed-up only: without a coarse factor, block-Jacobi answers.
                Err(_) if asked == PreconditionerKind::Auto => (
                    ExactOptions {
                        preconditioner: PreconditionerKind::BlockJacobi,
                        ..*options
                    },
                    None,
                ),
                Err(e) => return Err(e),
            }
        }
        _ => (*options, None),
    };
    let options = &options;
    let two_level = match options.preconditioner {
        PreconditionerKind::Auto
        | PreconditionerKind::BlockJacobi
        | PreconditionerKind::Ssor
        | PreconditionerKind::BlockCg => None,
        PreconditionerKind::TwoLevel if lane_coarse.is_some() => None,
        kind => Some(TwoLevel::new(
            &system, &jacobi.0, network, elements, kind, options,
        )?),
    };
    let ssor = (options.preconditioner == PreconditionerKind::Ssor).then(|| {
        BlockSsor::new(
            system.diag.clone(),
            elements.iter().map(|e| {
                let [_, kpq, kqp, _] = e.blocks();
                (system.rank[e.p], system.rank[e.q], kpq, kqp)
            }),
            SSOR_OMEGA,
        )
    });
    let precond = match &two_level {
        Some(two) => Preconditioner::TwoLevel(&jacobi.0, two),
        None => Preconditioner::BlockJacobi(&jacobi.0),
    };
    let limit = if auto {
        options.max_iterations.min(AUTO_ITERATION_LIMIT)
    } else {
        options.max_iterations
    };
    let mut too_slow = |alphas: &[f64], betas: &[f64]| {
        // The classical bound first, from the eigenvalues alone; the Ritz residuals, which need the
        // eigenvectors, only when it calls CG slow (the refined bound is never above it).
        let classical = lanczos_condition(alphas, betas)
            .map(|kappa| classical_iterations(kappa, options.tolerance));
        classical.is_some_and(|c| c > AUTO_PREDICTED_LIMIT)
            && ritz_values(alphas, betas).is_some_and(|ritz| {
                predicted_iterations(&ritz, options.tolerance) > AUTO_PREDICTED_LIMIT
            })
    };
    let monitor: Option<&mut CgMonitor> = if auto { Some(&mut too_slow) } else { None };
    let run = match &ssor {
        Some(ssor) => system.cg_eisenstat(ssor, limit, options.tolerance, monitor),
        None if options.preconditioner == PreconditionerKind::BlockCg => {
            system.block_cg(&jacobi.0, limit, options.tolerance, monitor)
        }
        None => system.cg(
            &precond,
            lane_coarse.as_ref(),
            limit,
            options.tolerance,
            monitor,
        ),
    };
    if run.stop == Stop::Converged || !auto {
        return system.finish(run, jacobi.1, Solver::Cg, options);
    }
    let direct_bound = match direct_bound {
        Some(known) => known,
        None => system.analyse_within(elements, options)?,
    };
    match direct_bound {
        Ok(analysis) => {
            let cholesky = ShiftedCholesky::from_analysis(analysis, options)?;
            system.direct(cholesky, &jacobi, options)
        }
        Err(bytes) => {
            // Beyond the direct solve's size the slow CG run is an error at once (at the first checkpoint
            // that predicts it slow), never a fallback that outgrows memory or a run of hours.
            let predicted = ritz_values(&run.alphas, &run.betas).map_or(f64::INFINITY, |ritz| {
                predicted_iterations(&ritz, options.tolerance)
            });
            match system.finish(run, jacobi.1, Solver::Cg, options) {
                Err(PredictError::IterationLimit {
                    residual,
                    iterations,
                    target,
                    ..
                }) => Err(PredictError::AutoGaveUp {
                    residual,
                    iterations,
                    target,
                    predicted,
                    bytes,
                    limit: options.auto_direct_bytes as f64,
                }),
                other => other,
            }
        }
    }
}

/// Whether [`Solver::Auto`] expects the network ill-conditioned at `kt_kn` (read back from the contacts by
/// `stiffness_ratio`), and considers the direct solve before CG: a network below the frictionless
/// isostatic Z = 6 has mechanisms that only the tangential springs resist, so κ ∝ kn/kt (measured on the
/// Z = 4.95 YADE fixture: 215 CG iterations at kt/kn = 0.8, 1,133 at 1e-3, > 5,000 at 1e-6), while the
/// direct solve's cost does not depend on kt. At kt = 0 exactly the mechanisms are zero modes, which CG
/// on the consistent system never enters (136 iterations on the same fixture): CG stays. Taken only when
/// the factor fits [`ExactOptions::auto_direct_bytes`] (and, at once, [`direct_at_once`]); beyond, CG and
/// its Lanczos checkpoints decide, and a run they predict slow is an error.
fn ill_conditioned(network: &Network, kt_kn: f64) -> bool {
    // kt/kn read back from S carries rounding of ~1e-16 (tr S at kt = 0); 1e-12 is far above it and far
    // below any kt a user sets.
    network.coordination() < 6.0 && kt_kn > 1e-12 && kt_kn < AUTO_DIRECT_KT
}

/// Whether [`Solver::Auto`] factorises a network it expects ill-conditioned without trying CG: a factor
/// of at most [`ExactOptions::auto_direct_at_once_flops`], or kt/kn below [`AUTO_CG_FIRST_KT`].
fn direct_at_once(analysis: &Analysis, kt_kn: f64, options: &ExactOptions) -> bool {
    kt_kn < AUTO_CG_FIRST_KT || analysis.factor_flops() <= options.auto_direct_at_once_flops
}

/// [`PreconditionerKind::Auto`] takes the two-level preconditioner from this many particles on (3D,
/// Z ≥ [`TWO_LEVEL_Z`]): on the FIRE packings of Z = 6.6 it took 0.65–0.84× block-Jacobi's wall time at
/// 30k, 0.65× at 300k and 0.50× at 1M (99 against 231, 168 against 428, 232 against 604 iterations; with
/// the soft clusters of `estimate::soft_clusters`, 133 at 300k and 155 at 1M) (reports/bench/README.md).
/// The bound is where the gain was measured, not where it starts: on 2,000
/// particles it already saved iterations (90 against 133), and every bundled fixture stays below it.
pub const TWO_LEVEL_FROM: usize = 20_000;

/// [`PreconditionerKind::Auto`] takes the two-level preconditioner from this kt/kn on: below, the slow
/// modes are the spins that only the tangential springs resist, local, which the coarse rigid motions
/// do not hold (FIRE 30k: 276 against 452 iterations at kt/kn = 1e-3, 742 against 716 at 1e-6).
pub const TWO_LEVEL_KT: f64 = 1e-3;

/// [`PreconditionerKind::Auto`] takes the two-level preconditioner from this coordination number on.
/// Below Z = 6 the slow modes are local (pairs of particles that lean on each other, and larger), which
/// the rigid coarse space alone did not hold (slower than block-Jacobi on the FIRE networks thinned to
/// Z = 5.5, and on the loosest 30k YADE packing, Z = 4.99); with the soft clusters of
/// `estimate::soft_clusters` in its smoother it took fewer iterations and less time than block-Jacobi on
/// the FIRE networks thinned to Z = 5.5 and 5.0 at 30k and 300k (reports/bench/README.md). Below 5 it was
/// not measured with them, and block-Jacobi stays.
pub const TWO_LEVEL_Z: f64 = 5.0;

/// [`Solver::Auto`] solves a network below Z = 6 directly when kt/kn is below this: there CG needs more
/// than ~5× its iterations at kt/kn = 0.8 (1,133 against 215 at 1e-3 on the Z = 4.95 fixture).
pub const AUTO_DIRECT_KT: f64 = 1e-2;

/// [`Solver::Auto`] uses the direct solve (at once, or when CG is predicted slow) only when its factor
/// takes at most this many bytes at its peak (`L`'s values and faer's workspace, from the symbolic
/// analysis); beyond, a CG run predicted slow is [`PredictError::AutoGaveUp`]. 4 GiB: a sixth of this
/// 24 GiB machine, so the factor plus the rest of a job stays well inside it with other jobs beside,
/// and the loosest 30k YADE packing's factor (Z = 4.99: 1.98 GiB in the nested-dissection order, 53 CPU s
/// at kt/kn = 1e-6, 6.5× its CG run at 0.8; reports/bench/README.md) fits it, with room for ~1.5× N.
pub const AUTO_DIRECT_BYTES: usize = 4 << 30;

/// [`Solver::Auto`] factorises an ill-conditioned network at once up to this many flops of the
/// factorisation (about 2 s on one core of the benchmark machine, which factorises at 23–29 GFLOP/s);
/// beyond, from kt/kn = [`AUTO_CG_FIRST_KT`], CG first. There CG takes a fraction of the factorisation:
/// on the 30k FIRE packing thinned to Z = 5.5, 1,059 two-level iterations (10.0 s) at kt/kn = 1e-3
/// against a factor of 1.29 TFLOP (55 s); thinned to Z = 5.0, 1,674 (17.0 s) against 0.85 TFLOP (≈ 36 s).
/// Every bundled fixture factorises in less (≤ 5 GFLOP) and keeps the direct solve at once.
pub const AUTO_DIRECT_AT_ONCE_FLOPS: f64 = 5e10;

/// Below this kt/kn [`Solver::Auto`] factorises an ill-conditioned network at once whatever the factor's
/// cost: CG's iterations grow past its checkpoints' sight there. On the thinned 30k network at kt/kn =
/// 1e-4 and 1e-6, CG first ran to the 5,000-iteration limit before the factorisation (75–78 s in all,
/// against 57 s at once): the Lanczos estimate from 256 steps had not reached the band of floppy modes.
pub const AUTO_CG_FIRST_KT: f64 = 1e-3;

/// The largest `kt/kn` over the contacts, read from `S = kn n nᵀ + kt (I − n nᵀ)`:
/// `kn = nᵀ S n`, `kt = (tr S − kn) / 2`.
fn stiffness_ratio(elements: &[ContactElement]) -> f64 {
    elements
        .iter()
        .map(|e| {
            let n = e.branch.normalize();
            let kn = n.dot(&(e.s * n));
            (e.s.trace() - kn) / (2.0 * kn)
        })
        .fold(0.0, f64::max)
}

/// The classical bound on the CG iterations that reduce the error by `tolerance` at condition number
/// `kappa`, `½ √κ ln(2/tol)` (Saad, Iterative Methods, §6.11.3): [`predicted_iterations`] without outliers.
fn classical_iterations(kappa: f64, tolerance: f64) -> f64 {
    0.5 * kappa.sqrt() * (2.0 / tolerance).ln()
}

/// The CG iterations that reduce the error by `tolerance`, bounded from the Ritz values `θ_1 ≤ … ≤ θ_n`
/// of a checkpoint: the least, over `k`, of the bound with `θ_1 … θ_k` taken as isolated eigenvalues
/// below a bulk `[θ_{k+1}, θ_n]`, `k + ½ √(θ_n/θ_{k+1}) (ln(2/tol) + Σ_{i ≤ k} ln(θ_n/θ_i))`: the
/// polynomial that vanishes at the outliers amplifies the bulk's Chebyshev bound by at most
/// `∏ θ_n/θ_i` (Axelsson & Lindskog, Numer. Math. 48, 1986). `k = 0` is the classical
/// `½ √κ ln(2/tol)` (Saad, Iterative Methods, §6.11.3). Only Ritz values certified as eigenvalues count
/// as outliers: from the bottom, each with a residual below [`RITZ_CERTIFIED`] of its value, at most
/// [`OUTLIERS_MAX`]. So a soft mode far below the rest (a near-mechanism of a thinned network) costs
/// the bound what it costs CG, a few iterations, once Lanczos has resolved it; the first Ritz values of
/// a band of soft modes (small kt below Z = 6) are not yet resolved, and the bound stays the classical one.
fn predicted_iterations(ritz: &[Ritz], tolerance: f64) -> f64 {
    let top = ritz[ritz.len() - 1].value;
    let base = (2.0 / tolerance).ln();
    let mut outliers = 0.0;
    let mut best = f64::INFINITY;
    for (k, r) in ritz[..ritz.len() - 1].iter().enumerate() {
        best = best.min(k as f64 + 0.5 * (top / r.value).sqrt() * (base + outliers));
        if k == OUTLIERS_MAX || r.residual > RITZ_CERTIFIED * r.value {
            break;
        }
        outliers += (top / r.value).ln();
    }
    best
}

/// The most Ritz values [`predicted_iterations`] takes as isolated outliers below the bulk.
const OUTLIERS_MAX: usize = 16;

/// A Ritz value whose residual is below this fraction of it lies within that fraction of an eigenvalue
/// (`|λ − θ| ≤ ρ` for a symmetric operator): resolved, and [`predicted_iterations`] may discount it. On
/// the thinned 30k network of reports/bench/README.md the isolated soft mode reaches 2e-5 by step 256,
/// while the first Ritz values in a band stay above 1.
const RITZ_CERTIFIED: f64 = 1e-2;

/// Sparse LU of a general (non-symmetric) `K` over `n` particles, with particle 0's translation pinned
/// (the periodic problem's only null space, left and right, once dofs without stiffness are pinned too).
/// Returns the field and its relative residual.
pub fn solve_general(
    n: usize,
    elements: &[GeneralElement],
    options: &ExactOptions,
) -> Result<(Field, f64), PredictError> {
    use faer::linalg::solvers::Solve;
    use faer::sparse::linalg::solvers::{Lu, SymbolicLu};
    use faer::sparse::{SparseColMat, Triplet};

    let op = BlockOperator::new(n, elements.iter().map(|e| (e.p, e.q, e.blocks)));
    let (b, scale) = rhs_from_loads(n, elements.iter().map(|e| (e.p, e.q, e.load)));
    let dofs = 6 * n;
    // A dof is pinned when it carries no stiffness (rotations at kt = 0) or fixes the rigid translation.
    let pinned: Vec<bool> = (0..dofs)
        .map(|d| d < 3 || op.diag[d / 6][(d % 6, d % 6)] == 0.0)
        .collect();
    let mut triplets = Vec::new();
    let mut push_block = |i: usize, j: usize, k: &Matrix6<f64>| {
        for r in 0..6 {
            for c in 0..6 {
                let (row, col) = (6 * i + r, 6 * j + c);
                if !pinned[row] && !pinned[col] && k[(r, c)] != 0.0 {
                    triplets.push(Triplet::new(row, col, k[(r, c)]));
                }
            }
        }
    };
    for (i, d) in op.diag.iter().enumerate() {
        push_block(i, i, d);
    }
    for (p, q, kpq, kqp) in &op.off {
        push_block(*p, *q, kpq);
        push_block(*q, *p, kqp);
    }
    for (d, _) in pinned.iter().enumerate().filter(|(_, p)| **p) {
        triplets.push(Triplet::new(d, d, 1.0));
    }
    let failed = || PredictError::NotConverged {
        residual: f64::INFINITY,
        iterations: 0,
        target: options.tolerance,
    };
    let a = SparseColMat::<usize, f64>::try_new_from_triplets(dofs, dofs, &triplets)
        .map_err(|_| failed())?;
    let symbolic = SymbolicLu::try_new(a.symbolic()).map_err(|_| failed())?;
    let lu = Lu::try_new_with_symbolic(symbolic, a.as_ref()).map_err(|_| failed())?;
    let mut rhs = faer::Mat::<f64>::zeros(dofs, 6);
    for d in (0..dofs).filter(|&d| !pinned[d]) {
        for c in 0..6 {
            rhs[(d, c)] = b[d / 6][(d % 6, c)];
        }
    }
    lu.solve_in_place(rhs.as_mut());
    let mut x: Field = (0..n)
        .map(|i| Matrix6::from_fn(|r, c| rhs[(6 * i + r, c)]))
        .collect();
    remove_mean_translation(&mut x);
    let residual = true_residual(|x, y| op.apply(x, y), &b, &x, &scale);
    if residual.is_nan() || residual > options.tolerance * 10.0 {
        return Err(PredictError::NotConverged {
            residual,
            iterations: 0,
            target: options.tolerance,
        });
    }
    Ok((x, residual))
}

/// `max_a ‖b − K x‖_a / ‖b‖_a` over the probes with `K` applied by `apply`, against the force scale where
/// `b` is rounding noise: the true residual, recomputed from the field (CG's recurrence drifts from it).
pub(super) fn true_residual(
    apply: impl FnOnce(&[Matrix6<f64>], &mut [Matrix6<f64>]),
    b: &[Matrix6<f64>],
    x: &[Matrix6<f64>],
    scale: &Vector6<f64>,
) -> f64 {
    let mut kx = vec![Matrix6::zeros(); x.len()];
    apply(x, &mut kx);
    let r: Field = b.iter().zip(&kx).map(|(bi, ki)| bi - ki).collect();
    relative_residual(b, &r, scale)
}

/// `max_a ‖r‖_a / ‖b‖_a`, against the force scale where `b` is rounding noise.
fn relative_residual(b: &[Matrix6<f64>], r: &[Matrix6<f64>], scale: &Vector6<f64>) -> f64 {
    let rn = column_dots(r, r).map(f64::sqrt);
    let bn = column_dots(b, b).map(f64::sqrt);
    (0..6)
        .map(|a| {
            let reference = if bn[a] > 1e-12 * scale[a] {
                bn[a]
            } else {
                scale[a].max(f64::MIN_POSITIVE)
            };
            rn[a] / reference
        })
        .fold(0.0, f64::max)
}

/// The symmetric `K` as CG applies it: contact by contact where the kinematics allow, else by blocks.
enum SymmetricOperator {
    Contacts(ContactOperator, Vec<[f64; 18]>),
    Blocks(BlockOperator),
}

impl SymmetricOperator {
    /// `y = K x` and the column dots `xᵀ K x`.
    fn apply(&mut self, x: &[Matrix6<f64>], y: &mut [Matrix6<f64>]) -> Vector6<f64> {
        match self {
            Self::Contacts(op, forces) => op.apply(x, y, forces),
            Self::Blocks(op) => {
                op.apply(x, y);
                column_dots(x, y)
            }
        }
    }
}

/// CG's preconditioner `M ≈ K⁻¹`.
enum Preconditioner<'a> {
    /// Per particle, the pseudo-inverse of its diagonal block.
    BlockJacobi(&'a [Matrix6<f64>]),
    /// Block-Jacobi and the coarse correction on the aggregates' (smoothed or tentative) rigid motions:
    /// added, `M = D⁺ + P A_c⁻¹ Pᵀ`, or as a symmetric two-grid cycle.
    TwoLevel(&'a [Matrix6<f64>], &'a TwoLevel),
}

/// The coarse level of [`Preconditioner::TwoLevel`]: the prolongation and the factorised `A_c = Pᵀ K P`.
struct TwoLevel {
    prolongation: Prolongation,
    coarse: ShiftedCholesky,
    /// The two-grid cycle (else additive).
    multiplicative: bool,
    /// The cycle's two work vectors.
    work: std::cell::RefCell<(Field, Field)>,
}

/// The damping `ω` of the prolongation smoother `I − ω D⁺ K` and of the two-grid cycle's sweeps:
/// `K = Σ_c K_c` with every contact element `[[A, B], [Bᵀ, C]] ⪰ 0`, hence also `[[A, −B], [−Bᵀ, C]] ⪰ 0`
/// and `K_c ⪯ 2 diag(A, C)`: `ρ(D⁺ K) ≤ 2`, and `ω = 4 / (3 ρ)`, the usual choice of smoothed
/// aggregation, is 2/3 with that bound (the sweep `I − ω D⁺ K` then contracts: its spectrum is in
/// [−1/3, 1]).
const SMOOTHING_OMEGA: f64 = 2.0 / 3.0;

/// Aggregates of the two-level preconditioner reach this many contacts from their seed (~40 particles
/// at Z ≈ 6, so the coarse problem is ~1/7 of the particles' count in unknowns and cheap to factorise).
const AGGREGATE_RADIUS: usize = 2;

impl TwoLevel {
    fn new(
        system: &SymmetricSystem,
        jacobi: &[Matrix6<f64>],
        network: &Network,
        elements: &[ContactElement],
        kind: PreconditionerKind,
        options: &ExactOptions,
    ) -> Result<Self, PredictError> {
        let aggregates = match kind {
            PreconditionerKind::TwoLevel => system.aggregates(network, elements),
            _ => {
                let radii: Vec<f64> = system.order.iter().map(|&i| network.radius[i]).collect();
                aggregation::aggregate(
                    system.b.len(),
                    elements,
                    &system.rank,
                    &radii,
                    AGGREGATE_RADIUS,
                )
            }
        };
        let prolongation = match kind {
            PreconditionerKind::TwoLevel => Prolongation::tentative(&aggregates),
            _ => Prolongation::smoothed(
                &aggregates,
                &system.diag,
                jacobi,
                elements,
                &system.rank,
                SMOOTHING_OMEGA,
            ),
        };
        let (diag, couplings) = prolongation.coarse_operator(&system.diag, elements, &system.rank);
        let coarse = ShiftedCholesky::new(diag, couplings.into_iter(), &COARSE_SHIFTS, options)?;
        let n = system.b.len();
        Ok(Self {
            prolongation,
            coarse,
            multiplicative: kind == PreconditionerKind::VCycle,
            work: std::cell::RefCell::new((vec![Matrix6::zeros(); n], vec![Matrix6::zeros(); n])),
        })
    }

    /// `z += P A_c⁻¹ Pᵀ r`. The coarse translations (every aggregate moving alike) are an exact zero mode
    /// of `A_c`, and `Pᵀ r`'s share in them is rounding of the order of 1e-16 ‖b‖ that the shifted factor
    /// would amplify by 1/ε: removed first, as the fine solves remove the mean translation.
    fn correct(&self, r: &[Matrix6<f64>], z: &mut [Matrix6<f64>]) {
        let mut rc = self.prolongation.restrict(r);
        remove_mean_translation(&mut rc);
        let mut zc = vec![Matrix6::zeros(); rc.len()];
        self.coarse.apply(&rc, &mut zc);
        self.prolongation.prolong_add(&zc, z);
    }
}

/// Why CG stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Stop {
    Converged,
    /// The iteration limit it was given.
    Limit,
    /// The monitor predicted too many iterations.
    Abandoned,
}

/// The end state of a CG run (in the solver's particle order).
pub(super) struct CgRun {
    pub(super) x: Field,
    pub(super) iterations: usize,
    /// CG coefficients of the first loaded probe (for the Lanczos estimate).
    pub(super) alphas: Vec<f64>,
    pub(super) betas: Vec<f64>,
    pub(super) stop: Stop,
}

/// Eq. 22 set up for CG on the symmetric `K`: particles renumbered breadth-first, the operator, and the
/// right-hand side with the probes that carry a load.
struct SymmetricSystem {
    /// `order[k]` is the network particle at position k; `rank` its inverse.
    order: Vec<usize>,
    rank: Vec<usize>,
    op: SymmetricOperator,
    /// Diagonal blocks of `K`, in solver order.
    diag: Vec<Matrix6<f64>>,
    b: Field,
    scale: Vector6<f64>,
    /// A probe whose load is rounding noise (perfect lattices: every particle is a centre of symmetry)
    /// has U' = 0 as its exact answer; CG on noise would only chase it.
    active: [bool; 6],
    /// `‖b_a‖`, or the force scale for an inactive probe.
    reference: Vector6<f64>,
}

impl SymmetricSystem {
    fn new(network: &Network, elements: &[ContactElement]) -> Self {
        let n = network.len();
        // CG runs on particles renumbered breadth-first: neighbours get nearby numbers, so the operator's
        // gathers hit cache (a generated network's numbering is spatially random). Every vector is
        // permuted alike, so nothing but the order of floating-point sums changes.
        let order = breadth_first_order(network, elements);
        let mut rank = vec![0; n];
        for (k, &i) in order.iter().enumerate() {
            rank[i] = k;
        }
        // One sweep over each particle's contacts for its diagonal block and its load, in solver order.
        let zero = (Matrix6::zeros(), (Matrix6::zeros(), Vector6::zeros()));
        let (diag, loads): (Vec<_>, Vec<_>) =
            per_particle(&order, elements, zero, |(d, load), e, at_q| {
                *d += e.diagonal_block(at_q);
                add_mean_force(load, e, at_q);
            })
            .unzip();
        let op = match ContactOperator::new(n, elements, &rank) {
            Some(op) => SymmetricOperator::Contacts(op, Vec::new()),
            None => SymmetricOperator::Blocks(BlockOperator::new(
                n,
                elements.iter().map(|e| (rank[e.p], rank[e.q], e.blocks())),
            )),
        };
        // The force scale summed in particle order, as `right_hand_side` sums it.
        let squares = rank
            .iter()
            .fold(Vector6::zeros(), |sum, &k| sum + loads[k].1);
        let scale = squares.map(f64::sqrt);
        let b: Field = loads.into_iter().map(|(b, _)| b).collect();
        let (active, reference) = loaded_probes(&b, &scale);
        Self {
            order,
            rank,
            op,
            diag,
            b,
            scale,
            active,
            reference,
        }
    }

    /// `kind`, or for [`PreconditionerKind::Auto`] its choice: two-level on a network of at least
    /// [`TWO_LEVEL_FROM`] particles in 3D, Z ≥ [`TWO_LEVEL_Z`], kt/kn ≥ [`TWO_LEVEL_KT`], with `K` in the contact form
    /// and no zero modes dropped from the diagonal blocks (at kt = 0 the spins are zero modes, which the
    /// coarse rigid motions would stir), else block-Jacobi.
    fn preconditioner(
        &self,
        kind: PreconditionerKind,
        network: &Network,
        elements: &[ContactElement],
        zero_block_modes: usize,
    ) -> PreconditionerKind {
        if kind != PreconditionerKind::Auto {
            return kind;
        }
        let two_level = self.b.len() >= TWO_LEVEL_FROM
            && network.dimension == crate::io::assembly::Dimension::Three
            && network.coordination() >= TWO_LEVEL_Z
            && zero_block_modes == 0
            && stiffness_ratio(elements) >= TWO_LEVEL_KT
            && matches!(self.op, SymmetricOperator::Contacts(..));
        if two_level {
            PreconditionerKind::TwoLevel
        } else {
            PreconditionerKind::BlockJacobi
        }
    }

    /// The aggregates of the additive two-level preconditioner ([`coarse::aggregates`]).
    fn aggregates(&self, network: &Network, elements: &[ContactElement]) -> Aggregates {
        let radii: Vec<f64> = self.order.iter().map(|&i| network.radius[i]).collect();
        let positions: Vec<_> = self.order.iter().map(|&i| network.position[i]).collect();
        super::coarse::aggregates(
            elements,
            &self.rank,
            &positions,
            &radii,
            &network.cell,
            network.dimension == crate::io::assembly::Dimension::Two,
        )
    }

    /// The block-Jacobi preconditioner and the number of zero modes it dropped.
    fn block_jacobi(&self) -> (Vec<Matrix6<f64>>, usize) {
        let (precond, zeros): (Vec<Matrix6<f64>>, Vec<usize>) =
            self.diag.par_iter().map(block_pseudo_inverse).unzip();
        (precond, zeros.iter().sum())
    }

    /// Preconditioned CG from zero for the six probes at once, until every loaded probe meets
    /// `tolerance`, `limit` iterations, or `too_slow` (asked at [`AUTO_CHECKPOINTS`] with the Lanczos
    /// coefficients so far) says stop.
    fn cg(
        &mut self,
        precond: &Preconditioner,
        coarse: Option<&RigidCoarse>,
        limit: usize,
        tolerance: f64,
        mut too_slow: Option<&mut CgMonitor>,
    ) -> CgRun {
        let n = self.b.len();
        let active = self.active;
        let mask = Matrix6::from_fn(|_, a| if active[a] { 1.0 } else { 0.0 });
        if let (SymmetricOperator::Contacts(op, _), Preconditioner::BlockJacobi(blocks)) =
            (&self.op, precond)
        {
            let b: Field = self.b.iter().map(|bi| bi.component_mul(&mask)).collect();
            return super::lanes::block_jacobi_cg(
                op,
                &b,
                blocks,
                active,
                self.reference,
                limit,
                tolerance,
                too_slow,
                coarse,
            );
        }
        let mut x = vec![Matrix6::zeros(); n];
        let mut r: Field = self.b.iter().map(|bi| bi.component_mul(&mask)).collect();
        let mut z = vec![Matrix6::zeros(); n];
        precond.apply(&r, &mut z, &mut self.op);
        let mut p = z.clone();
        let mut kp = vec![Matrix6::zeros(); n];
        let mut rz = column_dots(&r, &z);
        let mut rr = column_dots(&r, &r);
        let mut iterations = 0;
        let watched = active.iter().position(|&a| a);
        let (mut alphas, mut betas) = (Vec::new(), Vec::new());
        let reference = self.reference;
        let converged = |rr: &Vector6<f64>| {
            (0..6).all(|a| !active[a] || rr[a].sqrt() <= tolerance * reference[a])
        };
        let stop = loop {
            if converged(&rr) {
                break Stop::Converged;
            }
            if let Some(stop) = limit_reached(iterations, limit, &mut too_slow, &alphas, &betas) {
                break stop;
            }
            iterations += 1;
            let pkp = self.op.apply(&p, &mut kp);
            let alpha = Vector6::from(step_length(rz.as_slice(), pkp.as_slice()));
            let (rz_new, rr_new) = step(
                &mut x,
                &mut r,
                &mut z,
                &p,
                &kp,
                &alpha,
                precond,
                &mut self.op,
            );
            let beta = Vector6::from(direction_ratio(rz_new.as_slice(), rz.as_slice()));
            if let Some(w) = watched.filter(|&w| alpha[w] > 0.0) {
                alphas.push(alpha[w]);
                betas.push(beta[w]);
            }
            let db = Matrix6::from_diagonal(&beta);
            p.par_iter_mut()
                .zip(z.par_iter())
                .for_each(|(pi, zi)| *pi = zi + *pi * db);
            rz = rz_new;
            rr = rr_new;
        };
        CgRun {
            x,
            iterations,
            alphas,
            betas,
            stop,
        }
    }

    /// Block CG over the six probes with block-Jacobi (`lanes::block_cg`) on the contact form of `K`;
    /// plain block-Jacobi CG on the block form, or under a monitor (which needs CG's Lanczos
    /// coefficients).
    fn block_cg(
        &mut self,
        jacobi: &[Matrix6<f64>],
        limit: usize,
        tolerance: f64,
        too_slow: Option<&mut CgMonitor>,
    ) -> CgRun {
        match (&self.op, &too_slow) {
            (SymmetricOperator::Contacts(op, _), None) => {
                let active = self.active;
                let mask = Matrix6::from_fn(|_, a| if active[a] { 1.0 } else { 0.0 });
                let b: Field = self.b.iter().map(|bi| bi.component_mul(&mask)).collect();
                super::lanes::block_cg(op, &b, jacobi, active, self.reference, limit, tolerance)
            }
            _ => self.cg(
                &Preconditioner::BlockJacobi(jacobi),
                None,
                limit,
                tolerance,
                too_slow,
            ),
        }
    }

    /// CG preconditioned by block SSOR, run as CG on `Â = L̂⁻¹ K L̂⁻ᵀ` preconditioned by `D/ω`
    /// (Eisenstat's trick, [`BlockSsor::transformed_apply`]): the iterates and coefficients of SSOR-PCG
    /// at the cost of the two sweeps per step. CG's residual is then `r̂ = L̂⁻¹ r`, not `r`: the stop
    /// is decided on the true residual `b − K x`, `x = L̂⁻ᵀ x̂`, checked (one sweep and one product)
    /// once `r̂ᵀ(D/ω)r̂ = rᵀMr` has fallen to `(10 tol)²` of its start, and every
    /// [`EISENSTAT_CHECK_EVERY`] steps from there.
    fn cg_eisenstat(
        &mut self,
        ssor: &BlockSsor,
        limit: usize,
        tolerance: f64,
        mut too_slow: Option<&mut CgMonitor>,
    ) -> CgRun {
        let n = self.b.len();
        let active = self.active;
        let mask = Matrix6::from_fn(|_, a| if active[a] { 1.0 } else { 0.0 });
        let b: Field = self.b.iter().map(|bi| bi.component_mul(&mask)).collect();
        let zeros = || vec![Matrix6::<f64>::zeros(); n];
        let mut xh = zeros();
        let mut r = zeros();
        ssor.lower_solve(&b, &mut r);
        let mut z: Field = (0..n).map(|i| ssor.scaled_diagonal(i) * r[i]).collect();
        let mut p = z.clone();
        let (mut ap, mut t, mut u) = (zeros(), zeros(), zeros());
        let mut rz = column_dots(&r, &z);
        let rz0 = rz;
        let mut iterations = 0;
        let watched = active.iter().position(|&a| a);
        let (mut alphas, mut betas) = (Vec::new(), Vec::new());
        let reference = self.reference;
        let mut last_check: Option<usize> = None;
        let stop = loop {
            let near = (0..6).all(|a| !active[a] || rz[a] <= (10.0 * tolerance).powi(2) * rz0[a]);
            let due = match last_check {
                None => near,
                Some(k) => iterations >= k + EISENSTAT_CHECK_EVERY,
            };
            if due {
                last_check = Some(iterations);
                let mut x = zeros();
                ssor.upper_solve(&xh, &mut x);
                let mut kx = zeros();
                self.op.apply(&x, &mut kx);
                let res: Field = b.iter().zip(&kx).map(|(bi, ki)| bi - ki).collect();
                let rr = column_dots(&res, &res);
                if (0..6).all(|a| !active[a] || rr[a].sqrt() <= tolerance * reference[a]) {
                    break Stop::Converged;
                }
            }
            if let Some(stop) = limit_reached(iterations, limit, &mut too_slow, &alphas, &betas) {
                break stop;
            }
            iterations += 1;
            ssor.transformed_apply(&p, &mut ap, &mut t, &mut u);
            let pap = column_dots(&p, &ap);
            let alpha = Vector6::from(step_length(rz.as_slice(), pap.as_slice()));
            let da = Matrix6::from_diagonal(&alpha);
            let rz_new = xh
                .par_iter_mut()
                .zip(r.par_iter_mut())
                .zip(z.par_iter_mut())
                .zip(p.par_iter().zip(ap.par_iter()))
                .enumerate()
                .with_min_len(1024)
                .map(|(i, (((xi, ri), zi), (pi, api)))| {
                    *xi += pi * da;
                    *ri -= api * da;
                    *zi = ssor.scaled_diagonal(i) * *ri;
                    ri.component_mul(zi).row_sum().transpose()
                })
                .collect::<Vec<_>>()
                .into_iter()
                .fold(Vector6::zeros(), |s, v| s + v);
            let beta = Vector6::from(direction_ratio(rz_new.as_slice(), rz.as_slice()));
            if let Some(w) = watched.filter(|&w| alpha[w] > 0.0) {
                alphas.push(alpha[w]);
                betas.push(beta[w]);
            }
            let db = Matrix6::from_diagonal(&beta);
            p.par_iter_mut()
                .zip(z.par_iter())
                .for_each(|(pi, zi)| *pi = zi + *pi * db);
            rz = rz_new;
        };
        let mut x = zeros();
        ssor.upper_solve(&xh, &mut x);
        CgRun {
            x,
            iterations,
            alphas,
            betas,
            stop,
        }
    }

    /// The solution of a finished CG run in network order, its true residual checked: an unconverged run
    /// is an error naming `--solver`, never a result.
    fn finish(
        &mut self,
        run: CgRun,
        zero_block_modes: usize,
        solver: Solver,
        options: &ExactOptions,
    ) -> Result<ExactSolution, PredictError> {
        let CgRun {
            mut x,
            iterations,
            alphas,
            betas,
            stop,
        } = run;
        remove_mean_translation(&mut x);
        let op = &mut self.op;
        let residual = true_residual(
            |x, y| {
                op.apply(x, y);
            },
            &self.b,
            &x,
            &self.scale,
        );
        if stop != Stop::Converged {
            return Err(PredictError::IterationLimit {
                solver,
                iterations,
                residual,
                target: options.tolerance,
            });
        }
        if residual.is_nan() || residual > options.tolerance * 10.0 {
            return Err(PredictError::NotConverged {
                residual,
                iterations,
                target: options.tolerance,
            });
        }
        let mut field = vec![Matrix6::zeros(); x.len()];
        for (k, &i) in self.order.iter().enumerate() {
            field[i] = x[k];
        }
        Ok(ExactSolution {
            field,
            residual,
            iterations,
            zero_block_modes,
            condition_estimate: match solver {
                Solver::Direct => None,
                _ => lanczos_condition(&alphas, &betas),
            },
            solver,
            preconditioner: (solver != Solver::Direct).then_some(options.preconditioner),
        })
    }

    /// The direct solve's symbolic analysis of `K` (nested-dissection order, the factor's size).
    fn analyse(
        &self,
        elements: &[ContactElement],
        options: &ExactOptions,
    ) -> Result<Analysis, PredictError> {
        Analysis::of_contacts(
            &self.diag,
            elements,
            &self.rank,
            Default::default(),
            options,
        )
    }

    /// The analysis when the factor fits [`ExactOptions::auto_direct_bytes`] and the memory available,
    /// else the bytes it would take. The particle graph screens first, so that a factor far too large
    /// is refused without building the 36× larger scalar pattern (it may overestimate by faer's
    /// supernode relaxation: twice the budget passes to the exact count).
    fn analyse_within(
        &self,
        elements: &[ContactElement],
        options: &ExactOptions,
    ) -> Result<Result<Analysis, f64>, PredictError> {
        let limit = budget::available_memory().map_or(options.auto_direct_bytes as f64, |a| {
            a.min(options.auto_direct_bytes as f64)
        });
        let pairs: Vec<(usize, usize)> = elements
            .iter()
            .map(|e| (self.rank[e.p], self.rank[e.q]))
            .collect();
        let failed = |_| PredictError::NotConverged {
            residual: f64::INFINITY,
            iterations: 0,
            target: options.tolerance,
        };
        let screen = Screen::new(self.diag.len(), &pairs).map_err(failed)?;
        if screen.bytes as f64 > 2.0 * limit {
            return Ok(Err(screen.bytes as f64));
        }
        let couplings = elements.iter().map(|e| {
            let [_, kpq, kqp, _] = e.blocks();
            (self.rank[e.p], self.rank[e.q], kpq, kqp)
        });
        let analysis = screen.analyse(self.diag.clone(), couplings, options)?;
        let bytes = analysis.factor_bytes() as f64;
        Ok(if bytes > limit {
            Err(bytes)
        } else {
            Ok(analysis)
        })
    }

    /// The direct solve: iterative refinement `x += M (b − K x)` with `M` the Cholesky factor of the
    /// shifted `K`, which contracts the error by ≳ 1e2 per step at any conditioning. Not CG: with `M`
    /// this close to `K⁻¹`, CG's directions degenerate after the first step, and `M`'s large eigenvalues
    /// on the null space (translations, mechanisms) blow rounding up through its coefficients.
    fn direct(
        &mut self,
        cholesky: ShiftedCholesky,
        jacobi: &(Vec<Matrix6<f64>>, usize),
        options: &ExactOptions,
    ) -> Result<ExactSolution, PredictError> {
        let limit = options.max_iterations.min(DIRECT_ITERATION_LIMIT);
        let n = self.b.len();
        let active = self.active;
        let mask = Matrix6::from_fn(|_, a| if active[a] { 1.0 } else { 0.0 });
        let b: Field = self.b.iter().map(|bi| bi.component_mul(&mask)).collect();
        let mut x = vec![Matrix6::zeros(); n];
        let (mut kx, mut z) = (vec![Matrix6::zeros(); n], vec![Matrix6::zeros(); n]);
        let mut iterations = 0;
        let stop = loop {
            self.op.apply(&x, &mut kx);
            let r: Field = b.iter().zip(&kx).map(|(bi, ki)| bi - ki).collect();
            let rr = column_dots(&r, &r);
            if (0..6).all(|a| !active[a] || rr[a].sqrt() <= options.tolerance * self.reference[a]) {
                break Stop::Converged;
            }
            if iterations >= limit {
                break Stop::Limit;
            }
            iterations += 1;
            cholesky.apply(&r, &mut z);
            // The null space's share of z is rounding amplified by 1/ε; its translations go at once.
            remove_mean_translation(&mut z);
            for (xi, zi) in x.iter_mut().zip(&z) {
                *xi += zi;
            }
        };
        let run = CgRun {
            x,
            iterations,
            alphas: Vec::new(),
            betas: Vec::new(),
            stop,
        };
        self.finish(run, jacobi.1, Solver::Direct, options)
    }
}

/// One CG update: `x += p α`, `r −= K p α`, `z = M r`, and the column dots `rᵀz`, `rᵀr` the next step
/// needs. Block-Jacobi does it in one pass over memory.
#[allow(clippy::too_many_arguments)]
fn step(
    x: &mut [Matrix6<f64>],
    r: &mut [Matrix6<f64>],
    z: &mut [Matrix6<f64>],
    p: &[Matrix6<f64>],
    kp: &[Matrix6<f64>],
    alpha: &Vector6<f64>,
    precond: &Preconditioner,
    op: &mut SymmetricOperator,
) -> (Vector6<f64>, Vector6<f64>) {
    let da = Matrix6::from_diagonal(alpha);
    match precond {
        Preconditioner::BlockJacobi(blocks) => x
            .par_iter_mut()
            .zip(r.par_iter_mut())
            .zip(z.par_iter_mut())
            .zip(p.par_iter().zip(kp.par_iter()).zip(blocks.par_iter()))
            .with_min_len(1024)
            .map(|(((xi, ri), zi), ((pi, kpi), mi))| {
                *xi += pi * da;
                *ri -= kpi * da;
                *zi = mi * *ri;
                (
                    ri.component_mul(zi).row_sum().transpose(),
                    ri.component_mul(ri).row_sum().transpose(),
                )
            })
            .collect::<Vec<_>>()
            .into_iter()
            .fold((Vector6::zeros(), Vector6::zeros()), |(a, b), (c, d)| {
                (a + c, b + d)
            }),
        Preconditioner::TwoLevel(..) => {
            x.par_iter_mut()
                .zip(r.par_iter_mut())
                .zip(p.par_iter().zip(kp.par_iter()))
                .with_min_len(1024)
                .for_each(|((xi, ri), (pi, kpi))| {
                    *xi += pi * da;
                    *ri -= kpi * da;
                });
            precond.apply(r, z, op);
            (column_dots(r, z), column_dots(r, r))
        }
    }
}

impl Preconditioner<'_> {
    /// `z = M r` (the two-grid cycle applies `K` through `op`).
    fn apply(&self, r: &[Matrix6<f64>], z: &mut [Matrix6<f64>], op: &mut SymmetricOperator) {
        match self {
            Preconditioner::BlockJacobi(blocks) => z
                .par_iter_mut()
                .zip(r.par_iter().zip(blocks.par_iter()))
                .for_each(|(zi, (ri, mi))| *zi = mi * ri),
            Preconditioner::TwoLevel(blocks, two) if !two.multiplicative => {
                Preconditioner::BlockJacobi(blocks).apply(r, z, op);
                two.correct(r, z);
            }
            Preconditioner::TwoLevel(blocks, two) => {
                // z = ω D⁺ r; z += P A_c⁻¹ Pᵀ (r − K z); z += ω D⁺ (r − K z): symmetric because the two
                // sweeps are the same symmetric operator.
                let omega = SMOOTHING_OMEGA;
                let mut work = two.work.borrow_mut();
                let (kz, res) = &mut *work;
                z.par_iter_mut()
                    .zip(r.par_iter().zip(blocks.par_iter()))
                    .for_each(|(zi, (ri, mi))| *zi = (mi * ri) * omega);
                let residual = |op: &mut SymmetricOperator,
                                z: &[Matrix6<f64>],
                                kz: &mut Field,
                                res: &mut Field| {
                    op.apply(z, kz);
                    res.par_iter_mut()
                        .zip(r.par_iter().zip(kz.par_iter()))
                        .for_each(|(si, (ri, ki))| *si = ri - ki);
                };
                residual(op, z, kz, res);
                two.correct(res, z);
                residual(op, z, kz, res);
                z.par_iter_mut()
                    .zip(res.par_iter().zip(blocks.par_iter()))
                    .for_each(|(zi, (si, mi))| *zi += (mi * si) * omega);
            }
        }
    }
}

/// The direct solve's refinement iterations: with the 1e-12 shift each reduces the error by ≳ 1e2 even at
/// kt/kn = 1e-9, so a tolerance of 1e-12 needs a handful; more means the factorisation failed.
const DIRECT_ITERATION_LIMIT: usize = 200;

/// Particles in breadth-first order over the contacts (Cuthill–McKee without the degree sort), every
/// connected component in turn. Uses the network's incidence lists when `elements` are its contacts.
fn breadth_first_order(network: &Network, elements: &[ContactElement]) -> Vec<usize> {
    let n = network.len();
    let own = elements.len() == network.contacts.len()
        && elements
            .iter()
            .zip(&network.contacts)
            .all(|(e, c)| e.p == c.p && e.q == c.q);
    let built = (!own).then(|| incidence_lists(n, elements.iter().map(|e| (e.p, e.q))));
    let incident = |i: usize| -> &[usize] {
        match &built {
            None => network.incident(i),
            Some((start, edges)) => &edges[start[i]..start[i + 1]],
        }
    };
    let other = |i: usize, k: usize| {
        if elements[k].p == i {
            elements[k].q
        } else {
            elements[k].p
        }
    };
    let mut seen = vec![false; n];
    let mut order = Vec::with_capacity(n);
    for root in 0..n {
        if seen[root] {
            continue;
        }
        seen[root] = true;
        let mut head = order.len();
        order.push(root);
        while head < order.len() {
            let i = order[head];
            head += 1;
            for &k in incident(i) {
                let j = other(i, k);
                if !seen[j] {
                    seen[j] = true;
                    order.push(j);
                }
            }
        }
    }
    order
}

/// Removes the mean translation: a rigid translation is a zero mode of the periodic problem.
pub(super) fn remove_mean_translation(x: &mut [Matrix6<f64>]) {
    if x.is_empty() {
        return;
    }
    let mut mean: Matrix6<f64> = x.iter().sum::<Matrix6<f64>>() / x.len() as f64;
    // Only the translation rows: a uniform rotation is not a zero mode.
    mean.fixed_view_mut::<3, 6>(3, 0).fill(0.0);
    for xi in x.iter_mut() {
        *xi -= mean;
    }
}

#[cfg(test)]
mod tests {
    /// Plain CG on `diag(d)` with `b = 1` until the relative residual is below `tolerance` (or
    /// `limit` steps): its coefficients `α_j`, `β_j`, the solution and the steps taken.
    fn cg_on_diagonal(
        d: &[f64],
        tolerance: f64,
        limit: usize,
    ) -> (Vec<f64>, Vec<f64>, Vec<f64>, usize) {
        let n = d.len();
        let (mut x, mut r) = (vec![0.0; n], vec![1.0; n]);
        let mut p = r.clone();
        let mut rr: f64 = r.iter().map(|v| v * v).sum();
        let rr0 = rr;
        let (mut alphas, mut betas) = (Vec::new(), Vec::new());
        while alphas.len() < limit && rr > tolerance * tolerance * rr0 {
            let kp: Vec<f64> = p.iter().zip(d).map(|(pi, di)| pi * di).collect();
            let alpha = rr / p.iter().zip(&kp).map(|(a, b)| a * b).sum::<f64>();
            for k in 0..n {
                x[k] += alpha * p[k];
                r[k] -= alpha * kp[k];
            }
            let rr_new: f64 = r.iter().map(|v| v * v).sum();
            let beta = rr_new / rr;
            alphas.push(alpha);
            betas.push(beta);
            for k in 0..n {
                p[k] = r[k] + beta * p[k];
            }
            rr = rr_new;
        }
        let steps = alphas.len();
        (alphas, betas, x, steps)
    }

    /// Plain CG on diag(1..=40) with b = 1: after 40 steps the Lanczos tridiagonal has exactly the
    /// matrix's eigenvalues, so the estimate is the true condition number 40.
    #[test]
    fn lanczos_estimate_recovers_a_known_condition_number() {
        let d: Vec<f64> = (1..=40).map(|k| k as f64).collect();
        let (alphas, betas, x, _) = cg_on_diagonal(&d, 0.0, 40);
        let kappa = lanczos_condition(&alphas, &betas).unwrap();
        assert!((kappa / 40.0 - 1.0).abs() < 1e-6, "{kappa}");
        assert!((x[9] - 0.1).abs() < 1e-9);
    }

    /// One eigenvalue 1e-5 below a bulk spread over [1, 1000] (κ = 1e8): CG needs about what the bulk
    /// alone needs. Once the soft mode is resolved (256 steps), the bound says so, where the classical
    /// `½ √κ ln(2/tol)` predicts ~10⁵ iterations and would send auto to the direct solve; at 128 steps,
    /// before it is resolved, the bound is the classical one. A band of 400 soft eigenvalues over
    /// [1e-5, 1e-2] keeps the bound above auto's limit at both checkpoints, and CG does take thousands
    /// of steps there. With the isolated mode resolved the bound is not below the steps CG takes (in the
    /// band, whose bottom Lanczos has not reached by step 256, neither bound is a bound yet).
    #[test]
    fn the_iteration_bound_discounts_a_resolved_soft_mode_but_not_a_band() {
        let bulk = (0..1000).map(|k| 1.0 + 999.0 * k as f64 / 999.0);
        let tolerance = 1e-10;
        let isolated: Vec<f64> = std::iter::once(1e-5).chain(bulk.clone()).collect();
        let band: Vec<f64> = (0..400)
            .map(|k| 1e-5 + 1e-2 * k as f64 / 399.0)
            .chain(bulk)
            .collect();
        let bound_at = |d: &[f64], steps: usize| {
            let (alphas, betas, _, _) = cg_on_diagonal(d, tolerance, steps);
            let ritz = ritz_values(&alphas, &betas).unwrap();
            let classical =
                classical_iterations(ritz[ritz.len() - 1].value / ritz[0].value, tolerance);
            (predicted_iterations(&ritz, tolerance), classical)
        };
        let (_, _, _, taken) = cg_on_diagonal(&isolated, tolerance, 20_000);
        let (bound, classical) = bound_at(&isolated, 256);
        assert!(classical > 20.0 * AUTO_PREDICTED_LIMIT, "{classical}");
        assert!(bound < AUTO_PREDICTED_LIMIT / 5.0, "{bound}");
        assert!(bound >= taken as f64, "bound {bound} < {taken} steps taken");
        let (bound, classical) = bound_at(&isolated, 128);
        assert_eq!(bound, classical);
        let (_, _, _, taken) = cg_on_diagonal(&band, tolerance, 20_000);
        assert!(taken > 1000, "{taken}");
        for steps in [128, 256] {
            let (bound, _) = bound_at(&band, steps);
            assert!(bound > AUTO_PREDICTED_LIMIT, "{steps}: {bound}");
        }
    }

    use super::*;
    use crate::io::assembly::Assembly;
    use crate::model::contact::{self, ContactLaw};
    use crate::model::field;
    use crate::test_support::fixture;

    /// CG under `preconditioner` to a residual of 1e-12 (checked on the final field): the stress- and
    /// energy-based stiffness and the solution; `case` names the run in a failure.
    fn tight_cg(
        network: &Network,
        elements: &[ContactElement],
        preconditioner: PreconditionerKind,
        case: &str,
    ) -> (Matrix6<f64>, Matrix6<f64>, ExactSolution) {
        let options = ExactOptions {
            tolerance: 1e-12,
            solver: Solver::Cg,
            preconditioner,
            ..ExactOptions::default()
        };
        let s = solve(network, elements, &options)
            .unwrap_or_else(|e| panic!("{case} {preconditioner:?}: {e}"));
        assert!(
            s.residual <= 1e-11,
            "{case} {preconditioner:?}: {}",
            s.residual
        );
        let pair = field::evaluate(elements, Some(&s.field), network.volume);
        (pair.stress, pair.energy, s)
    }

    /// The stress- and energy-based stiffness of the exact field under `solver`, and how it was solved.
    fn stiffness(
        network: &Network,
        kt_kn: f64,
        solver: Solver,
        tolerance: f64,
    ) -> (Matrix6<f64>, Matrix6<f64>, ExactSolution) {
        let law = ContactLaw::with_ratio(kt_kn);
        let elements = contact::elements(network, &law);
        let options = ExactOptions {
            tolerance,
            solver,
            ..ExactOptions::default()
        };
        let s = solve(network, &elements, &options).expect("solved");
        let pair = field::evaluate(&elements, Some(&s.field), network.volume);
        (pair.stress, pair.energy, s)
    }

    /// `‖a − b‖ / s` with `s` the uniform-strain stiffness's norm: the scale of a network even where the
    /// exact stiffness vanishes (floppy at kt = 0).
    fn gap(a: &Matrix6<f64>, b: &Matrix6<f64>, network: &Network, kt_kn: f64) -> f64 {
        let elements = contact::elements(network, &ContactLaw::with_ratio(kt_kn));
        let s = field::evaluate(&elements, None, network.volume)
            .energy
            .norm();
        (a - b).norm() / s
    }

    /// `fewer` gives `more`'s answer (stress moduli within 1e-9 of the uniform scale, as [`gap`]) in fewer
    /// CG iterations.
    fn same_answer_in_fewer_iterations(
        network: &Network,
        elements: &[ContactElement],
        kt_kn: f64,
        fewer: &ExactSolution,
        more: &ExactSolution,
    ) {
        let stress =
            |s: &ExactSolution| field::evaluate(elements, Some(&s.field), network.volume).stress;
        let g = gap(&stress(fewer), &stress(more), network, kt_kn);
        assert!(g < 1e-9, "{g:e}");
        assert!(
            fewer.iterations < more.iterations,
            "{} {}",
            fewer.iterations,
            more.iterations
        );
    }

    /// CG and the direct solve answer the same linear problem: at a residual of 1e-12 their moduli differ
    /// by ≲ κ · 1e-12 (stress) relative, far below the 1e-9 asked, on every kind of fixture (lattices with
    /// unloaded probes, frictionless jammed, thinned near-floppy, polydisperse, YADE frictional).
    #[test]
    fn cg_and_direct_agree_on_the_fixtures() {
        for name in [
            "sc-3",
            "fcc-2",
            "fcc-perturbed-3",
            "jammed-z6-500",
            "jammed-z4.5-500",
            "jammed-poly10-600",
            "yade-p7e-3-500",
            "yade-p0.9e-3-2000",
        ] {
            let net = fixture(name);
            let (cs, ce, c) = stiffness(&net, 0.8, Solver::Cg, 1e-12);
            let (ds, de, d) = stiffness(&net, 0.8, Solver::Direct, 1e-12);
            assert_eq!((c.solver, d.solver), (Solver::Cg, Solver::Direct));
            assert!(d.residual <= 1e-11, "{name}: {}", d.residual);
            // A direct solve needs a handful of refinement steps, CG tens to hundreds.
            assert!(d.iterations <= 10, "{name}: {} iterations", d.iterations);
            for (a, b) in [(cs, ds), (ce, de)] {
                let g = gap(&a, &b, &net, 0.8);
                assert!(g < 1e-9, "{name}: {g:e}");
            }
            // At kt/kn = 0.8 auto keeps block-Jacobi CG: the same iterations, the same numbers.
            let (auto, _, a) = stiffness(&net, 0.8, Solver::Auto, 1e-12);
            assert_eq!(
                (a.solver, a.iterations),
                (Solver::Cg, c.iterations),
                "{name}"
            );
            assert_eq!(auto, cs, "{name}");
        }
    }

    /// Every preconditioner of CG solves the same problem: at a residual of 1e-12 the moduli equal
    /// block-Jacobi's to 1e-9 of the uniform scale (as CG against the direct solve, above), on lattices
    /// (unloaded probes, aggregates wrapping the tiny periodic cell), frictionless jammed, thinned
    /// near-floppy, polydisperse and YADE frictional fixtures at kt/kn = 0.8. Not at kt = 0: there the
    /// smoothed additive preconditioner stalls (jammed-z6-500: residual 7.7e-4 after 50,000 iterations,
    /// an `IterationLimit` error, not a result); a bench option only, see docs/METHOD.md.
    #[test]
    fn every_preconditioner_agrees_with_block_jacobi() {
        for (name, kt) in [
            ("sc-3", 0.8),
            ("fcc-perturbed-3", 0.8),
            ("jammed-z6-500", 0.8),
            ("jammed-z4.5-500", 0.8),
            ("jammed-poly10-600", 0.8),
            ("yade-p7e-3-500", 0.8),
            ("yade-p0.9e-3-2000", 0.8),
        ] {
            let net = fixture(name);
            let law = ContactLaw::with_ratio(kt);
            let elements = contact::elements(&net, &law);
            let case = format!("{name} kt/kn {kt}");
            let run = |preconditioner| {
                let (stress, energy, _) = tight_cg(&net, &elements, preconditioner, &case);
                (stress, energy)
            };
            let (js, je) = run(PreconditionerKind::BlockJacobi);
            for kind in [
                PreconditionerKind::TwoLevel,
                PreconditionerKind::Smoothed,
                PreconditionerKind::VCycle,
                PreconditionerKind::Ssor,
                PreconditionerKind::BlockCg,
            ] {
                let (s, e) = run(kind);
                for (a, b) in [(js, s), (je, e)] {
                    let g = gap(&a, &b, &net, kt);
                    assert!(g < 1e-9, "{name} kt/kn {kt} {kind:?}: {g:e}");
                }
            }
        }
    }

    /// Block SSOR (CG on Eisenstat's transformed system, stopped on the true residual) and block CG solve the same
    /// problem as block-Jacobi CG at the extremes of the stability table's stiffness sweep (kt/kn from 0
    /// to 10, the network rigid even frictionless) and at kt = 0 on a floppy network (Z = 4.5, the
    /// rotations' blocks singular): moduli within 1e-9 of the uniform scale
    /// at a residual of 1e-12 (as CG against the direct solve), in fewer iterations (about half on the
    /// YADE fixture: 105 against 215 at kt/kn = 0.8, tolerance 1e-10).
    #[test]
    fn ssor_agrees_with_block_jacobi_at_the_extremes() {
        let cases = crate::studies::stability::STIFFNESS_RATIOS
            .iter()
            .map(|&kt| ("jammed-z6-500", kt))
            .chain([("jammed-z4.5-500", 0.0)]);
        for (name, kt) in cases {
            let net = fixture(name);
            let elements = contact::elements(&net, &ContactLaw::with_ratio(kt));
            let case = format!("{name} kt/kn {kt}");
            let run = |preconditioner| {
                let (stress, energy, s) = tight_cg(&net, &elements, preconditioner, &case);
                (stress, energy, s.iterations)
            };
            let (js, je, ji) = run(PreconditionerKind::BlockJacobi);
            let (ss, se, si) = run(PreconditionerKind::Ssor);
            // Block CG too: its deflation meets the singular rotation blocks at kt = 0 here.
            let (bs, be, bi) = run(PreconditionerKind::BlockCg);
            for (a, b) in [(js, ss), (je, se), (js, bs), (je, be)] {
                let g = gap(&a, &b, &net, kt);
                assert!(g < 1e-9, "{name} kt/kn {kt}: {g:e}");
            }
            assert!(si < ji, "{name} kt/kn {kt}: SSOR {si}, block-Jacobi {ji}");
            // Its Krylov space holds each probe's own: never more iterations than CG, up to rounding.
            assert!(
                bi <= ji + 2,
                "{name} kt/kn {kt}: block CG {bi}, block-Jacobi {ji}"
            );
        }
    }

    /// The lane two-level preconditioner solves the same problem as block-Jacobi at the extremes of the
    /// stability table's sweep (kt/kn 0 to 10 on the rigid Z = 6 fixture) and at kt = 0 on the floppy
    /// one (its rotation blocks singular): moduli within 1e-9 of the uniform scale at a residual of
    /// 1e-12. On the larger rigid fixture (2,000 particles) its coarse rigid motions take the long
    /// waves: fewer iterations than block-Jacobi (90 against 133 when measured; on 500 particles there
    /// are too few long waves for a gain: 79–357 against 93–354 over the sweep).
    #[test]
    fn two_level_agrees_with_block_jacobi_at_the_extremes() {
        let cases = crate::studies::stability::STIFFNESS_RATIOS
            .iter()
            .map(|&kt| ("jammed-z6-500", kt))
            .chain([("jammed-z4.5-500", 0.0), ("jammed-z6-2000", 0.8)]);
        for (name, kt) in cases {
            let net = fixture(name);
            let elements = contact::elements(&net, &ContactLaw::with_ratio(kt));
            let case = format!("{name} kt/kn {kt}");
            let run = |preconditioner| {
                let (stress, energy, s) = tight_cg(&net, &elements, preconditioner, &case);
                assert_eq!(s.preconditioner, Some(preconditioner));
                (stress, energy, s.iterations)
            };
            let (js, je, ji) = run(PreconditionerKind::BlockJacobi);
            let (ts, te, ti) = run(PreconditionerKind::TwoLevel);
            for (a, b) in [(js, ts), (je, te)] {
                let g = gap(&a, &b, &net, kt);
                assert!(g < 1e-9, "{name} kt/kn {kt}: {g:e}");
            }
            if name == "jammed-z6-2000" {
                assert!(
                    ti < ji,
                    "{name} kt/kn {kt}: two-level {ti}, block-Jacobi {ji}"
                );
            }
        }
    }

    /// Soft clusters forced onto the contacts softer than 0.5 (the fixtures hold no pair below the
    /// code's threshold): the lane CG with them in its smoother gives block-Jacobi's answer to 1e-9, in
    /// fewer iterations than without them.
    #[test]
    fn two_level_with_soft_clusters_gives_block_jacobis_answer() {
        let net = fixture("jammed-z6-2000");
        let elements = contact::elements(&net, &ContactLaw::with_ratio(0.8));
        let options = |preconditioner| ExactOptions {
            solver: Solver::Cg,
            preconditioner,
            ..ExactOptions::default()
        };
        let jacobi = solve(&net, &elements, &options(PreconditionerKind::BlockJacobi)).unwrap();
        let plain = solve(&net, &elements, &options(PreconditionerKind::TwoLevel)).unwrap();
        use crate::estimate::soft_clusters::{SOFT_PAIR, TEST_THRESHOLD};
        TEST_THRESHOLD.with(|t| t.set(0.5));
        let soft = solve(&net, &elements, &options(PreconditionerKind::TwoLevel));
        TEST_THRESHOLD.with(|t| t.set(SOFT_PAIR));
        let soft = soft.unwrap();
        same_answer_in_fewer_iterations(&net, &elements, 0.8, &soft, &plain);
        same_answer_in_fewer_iterations(&net, &elements, 0.8, &soft, &jacobi);
    }

    /// Auto's preconditioner: block-Jacobi on the fixtures (fewer than [`TWO_LEVEL_FROM`] particles),
    /// the same answer bit for bit as asking for it; two-level on a rigid (Z ≥ 6) network of more, a
    /// replica of the Z = 6 fixture, whose answer equals block-Jacobi's to 1e-9 in fewer iterations, and
    /// on that replica thinned to Z = 5.5; block-Jacobi again on the replica at kt = 0 and 1e-6 (its
    /// spins zero or nearly zero modes) and on a large network below [`TWO_LEVEL_Z`].
    #[test]
    fn auto_takes_two_level_on_large_networks_within_its_bounds_only() {
        let small = fixture("jammed-z6-2000");
        let elements = contact::elements(&small, &ContactLaw::with_ratio(0.8));
        let options = ExactOptions::default();
        assert_eq!(options.preconditioner, PreconditionerKind::Auto);
        let auto = solve(&small, &elements, &options).unwrap();
        let jacobi = solve(
            &small,
            &elements,
            &ExactOptions {
                preconditioner: PreconditionerKind::BlockJacobi,
                ..options
            },
        )
        .unwrap();
        assert_eq!(auto.preconditioner, Some(PreconditionerKind::BlockJacobi));
        assert_eq!(auto.field, jacobi.field);

        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/jammed-z6-2000");
        let assembly =
            crate::model::transform::replicate(&Assembly::read(&dir).unwrap(), [3, 3, 2]);
        let large = Network::from_assembly(&assembly);
        assert!(large.len() >= TWO_LEVEL_FROM && large.coordination() >= 6.0);
        // Auto takes two-level on `net` at kt/kn = 0.8: block-Jacobi's answer to 1e-9, in fewer
        // iterations.
        let two_level_by_auto = |net: &Network| {
            let elements = contact::elements(net, &ContactLaw::with_ratio(0.8));
            let auto = solve(net, &elements, &options).unwrap();
            assert_eq!(auto.preconditioner, Some(PreconditionerKind::TwoLevel));
            let jacobi = solve(
                net,
                &elements,
                &ExactOptions {
                    preconditioner: PreconditionerKind::BlockJacobi,
                    ..options
                },
            )
            .unwrap();
            same_answer_in_fewer_iterations(net, &elements, 0.8, &auto, &jacobi);
        };
        two_level_by_auto(&large);

        // At kt = 0 (spins are zero modes) and at kt/kn = 1e-6 (spins nearly so), block-Jacobi.
        for kt in [0.0, 1e-6] {
            let elements = contact::elements(&large, &ContactLaw::with_ratio(kt));
            let system = SymmetricSystem::new(&large, &elements);
            let jacobi = system.block_jacobi().1;
            let kind = system.preconditioner(PreconditionerKind::Auto, &large, &elements, jacobi);
            assert_eq!(kind, PreconditionerKind::BlockJacobi, "kt/kn {kt}");
        }

        // The replica thinned to Z = 5.5 (a network below isostaticity): two-level too, with its soft
        // clusters.
        let thinned = Network::from_assembly(&crate::model::synth::thin(&assembly, 5.5, 11));
        assert!(thinned.len() >= TWO_LEVEL_FROM);
        assert!((TWO_LEVEL_Z..6.0).contains(&thinned.coordination()));
        two_level_by_auto(&thinned);

        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/jammed-z4.5-500");
        let floppy = Network::from_assembly(&crate::model::transform::replicate(
            &Assembly::read(&dir).unwrap(),
            [4, 4, 4],
        ));
        assert!(floppy.len() >= TWO_LEVEL_FROM && floppy.coordination() < 6.0);
        let elements = contact::elements(&floppy, &ContactLaw::with_ratio(0.8));
        let system = SymmetricSystem::new(&floppy, &elements);
        let jacobi = system.block_jacobi().1;
        let kind = system.preconditioner(PreconditionerKind::Auto, &floppy, &elements, jacobi);
        assert_eq!(kind, PreconditionerKind::BlockJacobi);
    }

    /// Beyond the particles up to which auto may factorise, a CG run its Lanczos estimate predicts slow is
    /// an error at the checkpoint, naming the two ways on, never a fallback to the direct solve (whose
    /// factor outgrows memory there) nor a run of hours: the floppy fixture at kt/kn = 1e-6 with the
    /// bound set below its 500 particles.
    #[test]
    fn auto_beyond_its_direct_bound_stops_naming_the_options() {
        let net = fixture("jammed-z4.5-500");
        let elements = contact::elements(&net, &ContactLaw::with_ratio(1e-6));
        let options = ExactOptions {
            auto_direct_bytes: 1000,
            ..ExactOptions::default()
        };
        let err = solve(&net, &elements, &options).unwrap_err();
        let PredictError::AutoGaveUp {
            iterations,
            predicted,
            ..
        } = &err
        else {
            panic!("{err}")
        };
        assert!(AUTO_CHECKPOINTS.contains(iterations), "{iterations}");
        assert!(*predicted > AUTO_PREDICTED_LIMIT, "{predicted}");
        let text = err.to_string();
        for option in ["--solver cg --max-iterations", "--solver direct"] {
            assert!(text.contains(option), "{text}");
        }
        // Within the bound the same run falls back to the direct solve and succeeds.
        let within = ExactOptions {
            auto_direct_bytes: AUTO_DIRECT_BYTES,
            ..options
        };
        assert_eq!(
            solve(&net, &elements, &within).unwrap().solver,
            Solver::Direct
        );
    }

    /// The extremes of the stability table's stiffness sweep (kt/kn from 0 to 10) on the network rigid even
    /// frictionless: CG and direct agree to 1e-9 of the uniform scale (κ ≲ 1e4 here, so CG copes).
    #[test]
    fn cg_and_direct_agree_at_the_stiffness_extremes() {
        let net = fixture("jammed-z6-500");
        for kt in crate::studies::stability::STIFFNESS_RATIOS {
            let (cs, ce, _) = stiffness(&net, kt, Solver::Cg, 1e-12);
            let (ds, de, _) = stiffness(&net, kt, Solver::Direct, 1e-12);
            for (a, b) in [(cs, ds), (ce, de)] {
                let g = gap(&a, &b, &net, kt);
                assert!(g < 1e-9, "kt/kn = {kt}: {g:e}");
            }
        }
    }

    /// Below Z = 6 at small kt the mechanisms of the frictionless network are resisted only by the
    /// tangential springs, κ ∝ kn/kt: auto recognises it from the first CG iterations and solves directly,
    /// in the direct solve's handful of iterations; at kt = 0 the floppy network's exact moduli vanish, and
    /// the direct solve (its `K` semi-definite, made definite by the shift) finds them too.
    #[test]
    fn auto_solves_the_floppy_network_at_small_kt_directly() {
        let net = fixture("jammed-z4.5-500");
        for kt in [1e-9, 1e-6] {
            let (a, _, s) = stiffness(&net, kt, Solver::Auto, 1e-10);
            let (d, _, _) = stiffness(&net, kt, Solver::Direct, 1e-10);
            assert_eq!(s.solver, Solver::Direct, "kt/kn = {kt}");
            assert!(s.iterations <= 10, "{}", s.iterations);
            // The same solve, bit for bit (the factorisation is sequential, so deterministic).
            assert_eq!(a, d, "kt/kn = {kt}");
        }
        let (cs, _, _) = stiffness(&net, 0.0, Solver::Cg, 1e-12);
        let (ds, de, d) = stiffness(&net, 0.0, Solver::Direct, 1e-12);
        assert!(d.residual <= 1e-11);
        assert!(gap(&ds, &Matrix6::zeros(), &net, 0.0) < 1e-9);
        assert!(gap(&de, &Matrix6::zeros(), &net, 0.0) < 1e-9);
        assert!(gap(&cs, &ds, &net, 0.0) < 1e-9);
        // The kt = 0 field is admissible at kt, so 0 ⪯ M(kt) ⪯ M(0) + kt T = kt T, T its tangential energy
        // (the energy is linear in kt at a fixed field): the direct solve at 1e-9 and 1e-6 inside the bound.
        let energy = |kt: f64| {
            let elements = contact::elements(&net, &ContactLaw::with_ratio(kt));
            field::evaluate(&elements, Some(&d.field), net.volume).energy
        };
        let tangential = energy(1.0) - energy(0.0);
        for kt in [1e-9, 1e-6] {
            let (_, m, _) = stiffness(&net, kt, Solver::Direct, 1e-12);
            let scale = (tangential * kt).norm();
            let lowest = |a: Matrix6<f64>| {
                SymmetricEigen::new((a + a.transpose()) * 0.5)
                    .eigenvalues
                    .min()
            };
            assert!(lowest(m) > -1e-9 * scale, "kt/kn = {kt}: M(kt) ⪰ 0");
            assert!(
                lowest(tangential * kt - m) > -1e-9 * scale,
                "kt/kn = {kt}: M(kt) ⪯ kt T"
            );
            assert!(
                m.norm() > 1e-3 * scale,
                "kt/kn = {kt}: rigid again ({:e})",
                m.norm() / scale
            );
        }
    }

    /// A factor too costly to take unseen waits for CG from kt/kn = 1e-3 on: with the flop bound at zero,
    /// auto on the Z = 4.95 YADE fixture at kt/kn = 3e-3 answers by CG, with the direct solve's stiffness
    /// to 1e-9; at the default bound the fixture's small factor is taken at once, bit for bit the direct
    /// solve. Below 1e-3 the factorisation comes at once whatever its cost.
    #[test]
    fn auto_tries_cg_before_a_costly_factor_from_moderate_kt_only() {
        let net = fixture("yade-p0.9e-3-2000");
        let run = |kt: f64, solver, flops| {
            let elements = contact::elements(&net, &ContactLaw::with_ratio(kt));
            let options = ExactOptions {
                solver,
                auto_direct_at_once_flops: flops,
                ..ExactOptions::default()
            };
            let s = solve(&net, &elements, &options).expect("solved");
            (
                field::evaluate(&elements, Some(&s.field), net.volume).energy,
                s,
            )
        };
        let (direct, _) = run(3e-3, Solver::Direct, AUTO_DIRECT_AT_ONCE_FLOPS);
        let (cg_first, s) = run(3e-3, Solver::Auto, 0.0);
        assert_eq!(s.solver, Solver::Cg);
        assert!(s.iterations > 10, "{}", s.iterations);
        assert!(gap(&cg_first, &direct, &net, 3e-3) < 1e-9);
        let (at_once, s) = run(3e-3, Solver::Auto, AUTO_DIRECT_AT_ONCE_FLOPS);
        assert_eq!(s.solver, Solver::Direct);
        assert_eq!(at_once, direct);
        let (_, s) = run(1e-4, Solver::Auto, 0.0);
        assert_eq!(s.solver, Solver::Direct);
        assert!(s.iterations <= 10, "{}", s.iterations);
    }

    /// CG that runs out of iterations is an error naming the way out, never a result.
    #[test]
    fn the_iteration_limit_is_an_error_naming_the_option() {
        let net = fixture("jammed-z6-500");
        let elements = contact::elements(&net, &ContactLaw::with_ratio(0.8));
        let options = ExactOptions {
            max_iterations: 5,
            solver: Solver::Cg,
            ..ExactOptions::default()
        };
        let err = solve(&net, &elements, &options).unwrap_err();
        assert!(
            matches!(err, PredictError::IterationLimit { iterations: 5, .. }),
            "{err}"
        );
        assert!(err.to_string().contains("--solver direct"), "{err}");
    }

    /// The breadth-first order from the network's incidence lists is the one from lists built afresh.
    #[test]
    fn breadth_first_order_is_a_permutation_from_either_list() {
        let net = fixture("yade-p7e-3-500");
        let elements = contact::elements(&net, &ContactLaw::with_ratio(0.8));
        let own = breadth_first_order(&net, &elements);
        let reversed: Vec<ContactElement> = elements.iter().rev().cloned().collect();
        let other = breadth_first_order(&net, &reversed);
        for order in [&own, &other] {
            let mut sorted = order.to_vec();
            sorted.sort_unstable();
            assert_eq!(sorted, (0..net.len()).collect::<Vec<_>>());
        }
        assert_eq!(own[0], 0);
    }

    /// The exact solve's bits do not depend on the thread count (docs/METHOD.md, Kernels): the lane CG
    /// with block-Jacobi and with the two-level coarse level, and the direct solve, on one thread and on
    /// three.
    #[test]
    fn the_answer_does_not_depend_on_the_thread_count() {
        let net = fixture("jammed-z6-2000");
        let elements = contact::elements(&net, &ContactLaw::with_ratio(0.5));
        let kinds = [
            (Solver::Cg, PreconditionerKind::BlockJacobi),
            (Solver::Cg, PreconditionerKind::TwoLevel),
            (Solver::Direct, PreconditionerKind::Auto),
        ];
        for (solver, preconditioner) in kinds {
            let options = ExactOptions {
                solver,
                preconditioner,
                ..ExactOptions::default()
            };
            let on = |threads| {
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .expect("a thread pool");
                pool.install(|| solve(&net, &elements, &options).expect("solved"))
            };
            let (one, three) = (on(1), on(3));
            assert!(
                one.residual <= options.tolerance,
                "{solver:?} {preconditioner:?}"
            );
            assert_eq!(
                one.iterations, three.iterations,
                "{solver:?} {preconditioner:?}"
            );
            assert_eq!(one.field, three.field, "{solver:?} {preconditioner:?}");
        }
    }

    /// The parallel per-particle sums of the diagonal blocks and loads have the bits of the serial loop
    /// over the contacts, a contact of a particle with its own periodic image included.
    #[test]
    fn per_particle_sums_are_the_serial_loops_bits() {
        let net = fixture("jammed-z6-500");
        let law = ContactLaw::with_ratio(0.5);
        let mut elements = contact::elements(&net, &law);
        let cell_x = net.cell.column(0).into_owned();
        elements.push(ContactElement::with_convention(
            7,
            7,
            cell_x,
            (net.radius[7], net.radius[7]),
            &law,
            contact::Convention::Paper,
        ));
        let n = net.len();
        let (mut diag, mut loads) = (vec![Matrix6::zeros(); n], vec![Matrix6::zeros(); n]);
        for e in &elements {
            let [kpp, _, _, kqq] = e.blocks();
            diag[e.p] += kpp;
            diag[e.q] += kqq;
            let (fp, fq) = e.mean_forces();
            loads[e.p] += fp;
            loads[e.q] += fq;
        }
        let block = |d: &mut Matrix6<f64>, e: &ContactElement, at_q| *d += e.diagonal_block(at_q);
        let particles: Vec<usize> = (0..n).collect();
        let parallel: Vec<_> =
            per_particle(&particles, &elements, Matrix6::zeros(), block).collect();
        assert_eq!(parallel, diag);
        // In another order, each particle's sum is the same bits.
        let reversed: Vec<usize> = particles.iter().rev().copied().collect();
        let permuted: Vec<_> =
            per_particle(&reversed, &elements, Matrix6::zeros(), block).collect();
        assert!(reversed.iter().zip(&permuted).all(|(&i, d)| *d == diag[i]));
        assert_eq!(right_hand_side(&net, &elements).0, loads);
        // The image contact's ends differ (its loads are not zero), so the test sees their order.
        let (fp, fq) = elements.last().map(|e| e.mean_forces()).unwrap();
        assert!(fp.norm() > 0.0 && (fp - fq).norm() > 0.0);
    }

    /// The Cholesky shortcut of a well-conditioned block is the eigendecomposition's pseudo-inverse, and
    /// a block beyond its condition bound still loses its small eigenvalue.
    #[test]
    fn pseudo_inverse_takes_the_inverse_of_well_conditioned_blocks_only() {
        let v = SymmetricEigen::new(
            Matrix6::from_fn(|r, c| ((r * 7 + c * 3) % 5) as f64 + (r == c) as u8 as f64 * 4.0)
                + Matrix6::from_fn(|r, c| ((c * 7 + r * 3) % 5) as f64),
        )
        .eigenvectors;
        let block = |spectrum: [f64; 6]| {
            let d = v * Matrix6::from_diagonal(&Vector6::from(spectrum)) * v.transpose();
            (d + d.transpose()) * 0.5
        };
        let d = block([1.0, 2.0, 5.0, 1e3, 1e4, 3e4]);
        let (inv, dropped) = block_pseudo_inverse(&d);
        assert_eq!(dropped, 0);
        let exact = v
            * Matrix6::from_diagonal(&Vector6::from([1.0, 0.5, 0.2, 1e-3, 1e-4, 1.0 / 3e4]))
            * v.transpose();
        // The inverse of a block with κ = 3e4 is good to ~κ ε relative; ten times that.
        assert!((inv - exact).norm() <= 10.0 * 3e4 * f64::EPSILON * exact.norm());
        let (inv, dropped) = block_pseudo_inverse(&block([1e-9, 2.0, 5.0, 1e3, 1e4, 3e4]));
        assert_eq!(dropped, 1);
        assert!(
            inv.norm() < 1.0,
            "the 1e-9 eigenvalue is dropped: ‖D⁺‖ = {}",
            inv.norm()
        );
    }

    #[test]
    fn pseudo_inverse_drops_exact_zero_modes() {
        let mut d = Matrix6::zeros();
        d.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&nalgebra::Matrix3::new(
                2.0, 1.0, 0.0, 1.0, 3.0, 0.0, 0.0, 0.0, 1.0,
            ));
        let (inv, dropped) = block_pseudo_inverse(&d);
        assert_eq!(dropped, 3);
        // Penrose conditions A A⁺ A = A and A⁺ A A⁺ = A⁺.
        assert!((d * inv * d - d).norm() < 1e-14);
        assert!((inv * d * inv - inv).norm() < 1e-14);
    }
}
