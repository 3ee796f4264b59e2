//! The exact estimator: global equilibrium of the periodic fluctuations (Eq. 22), solved by block-Jacobi
//! preconditioned conjugate gradients for the six Mandel probes at once.
//!
//! `K` is positive semi-definite: three rigid translations always, every rotation when `kt = 0`, and floppy
//! clusters in loose networks. The right-hand side is always in the range of `K`, and CG started from zero
//! on a consistent semi-definite system with an SPD preconditioner converges to a solution (Kaasschieter
//! 1988); every solution gives the same contact forces. The block pseudo-inverse drops the exact zero modes
//! of the diagonal blocks (the rotations at `kt = 0`).

use nalgebra::{Matrix3, Matrix6, SymmetricEigen, Vector6};
use rayon::prelude::*;

use crate::estimate::PredictError;
use crate::model::contact::ContactElement;
use crate::model::field::Field;
use crate::model::network::Network;

/// Options of the exact solve.
#[derive(Clone, Copy, Debug)]
pub struct ExactOptions {
    /// Target relative residual `‖b − K U'‖ / ‖b‖`, per probe.
    pub tolerance: f64,
    pub max_iterations: usize,
    /// Solve by sparse LU instead of CG: for nearly floppy networks at tiny kt (κ ≳ 1e9), where CG
    /// needs ~√κ iterations but a direct factorisation costs the same as at any kt.
    pub direct: bool,
}

impl Default for ExactOptions {
    fn default() -> Self {
        Self {
            tolerance: 1e-10,
            max_iterations: 50_000,
            direct: false,
        }
    }
}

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
}

/// Extreme eigenvalues of the Lanczos tridiagonal built from CG's `α_j`, `β_j` (Saad, Iterative
/// Methods, §6.7.3): `T_jj = 1/α_j + β_{j−1}/α_{j−1}`, `T_{j,j+1} = √β_j / α_j`. Returns λmax/λmin.
fn lanczos_condition(alpha: &[f64], beta: &[f64]) -> Option<f64> {
    let k = alpha.len();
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
    let eig = nalgebra::SymmetricEigen::new(t).eigenvalues;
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
struct ContactOperator {
    ends: Vec<(usize, usize)>,
    /// `S`, `R_p`, `R_q` of each contact, row-major.
    mats: Vec<[[f64; 9]; 3]>,
    /// Per particle, its contacts (index times two) with its end in the low bit (0 for p, 1 for q).
    incidence_start: Vec<usize>,
    incidence: Vec<usize>,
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
    fn new(n: usize, elements: &[ContactElement], rank: &[usize]) -> Option<Self> {
        let mut ends = Vec::with_capacity(elements.len());
        let mut mats = Vec::with_capacity(elements.len());
        // Contacts in the order of their first end, so that the force pass sweeps x almost in order.
        let mut order: Vec<usize> = (0..elements.len()).collect();
        order.sort_by_key(|&c| rank[elements[c].p].min(rank[elements[c].q]));
        for e in order.iter().map(|&c| &elements[c]) {
            let (rp, rq) = e.rotation_parts()?;
            ends.push((rank[e.p], rank[e.q]));
            mats.push([row_major(&e.s), row_major(&rp), row_major(&rq)]);
        }
        let mut start = vec![0usize; n + 1];
        for &(p, q) in &ends {
            start[p + 1] += 1;
            start[q + 1] += 1;
        }
        for i in 0..n {
            start[i + 1] += start[i];
        }
        let mut fill = start.clone();
        let mut incidence = vec![0; start[n]];
        for (k, &(p, q)) in ends.iter().enumerate() {
            incidence[fill[p]] = 2 * k;
            fill[p] += 1;
            incidence[fill[q]] = 2 * k + 1;
            fill[q] += 1;
        }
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
    fn apply(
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
    rhs_from_loads(
        network.len(),
        elements.iter().map(|e| (e.p, e.q, e.mean_forces())),
    )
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

/// Networks from this size on solve a non-symmetric `K` by BiCGStab rather than sparse LU, whose fill-in
/// grows faster than N (at 30,000 particles it passed 20 GB); below it the LU is cheap and exact.
pub const ITERATIVE_GENERAL_FROM: usize = 10_000;

/// Solves Eq. 22 for all non-rattlers and the six unit probes: CG when `K` is symmetric, else a sparse
/// LU (BiCGStab from `ITERATIVE_GENERAL_FROM` particles on, unless `direct`).
pub fn solve(
    network: &Network,
    elements: &[ContactElement],
    options: &ExactOptions,
) -> Result<ExactSolution, PredictError> {
    if !options.direct && elements.iter().all(|e| e.wp == e.bp && e.wq == e.bq) {
        solve_cg(network, elements, options)
    } else {
        let general: Vec<GeneralElement> = elements.iter().map(GeneralElement::from).collect();
        let n = network.len();
        let (field, residual, iterations) = if options.direct || n < ITERATIVE_GENERAL_FROM {
            let (field, residual) = solve_general(n, &general, options)?;
            (field, residual, 0)
        } else {
            super::bicgstab::solve(n, &general, options)?
        };
        Ok(ExactSolution {
            field,
            residual,
            iterations,
            zero_block_modes: 0,
            condition_estimate: None,
        })
    }
}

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
    let residual = true_residual(&op, &b, &x, &scale);
    if residual.is_nan() || residual > options.tolerance * 10.0 {
        return Err(PredictError::NotConverged {
            residual,
            iterations: 0,
            target: options.tolerance,
        });
    }
    Ok((x, residual))
}

/// `max_a ‖b − K x‖_a / ‖b‖_a` over the probes, against the force scale where `b` is rounding noise.
pub(super) fn true_residual(
    op: &BlockOperator,
    b: &[Matrix6<f64>],
    x: &[Matrix6<f64>],
    scale: &Vector6<f64>,
) -> f64 {
    let mut kx = vec![Matrix6::zeros(); x.len()];
    op.apply(x, &mut kx);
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

    fn residual(&mut self, b: &[Matrix6<f64>], x: &[Matrix6<f64>], scale: &Vector6<f64>) -> f64 {
        let mut kx = vec![Matrix6::zeros(); x.len()];
        self.apply(x, &mut kx);
        let r: Field = b.iter().zip(&kx).map(|(bi, ki)| bi - ki).collect();
        relative_residual(b, &r, scale)
    }
}

/// Block-Jacobi preconditioned CG for symmetric `K`.
fn solve_cg(
    network: &Network,
    elements: &[ContactElement],
    options: &ExactOptions,
) -> Result<ExactSolution, PredictError> {
    let n = network.len();
    // CG runs on particles renumbered breadth-first: neighbours get nearby numbers, so the operator's
    // gathers hit cache (a generated network's numbering is spatially random). Every vector is permuted
    // alike, so nothing but the order of floating-point sums changes.
    let order = breadth_first_order(n, elements);
    let mut rank = vec![0; n];
    for (k, &i) in order.iter().enumerate() {
        rank[i] = k;
    }
    let mut diag = vec![Matrix6::<f64>::zeros(); n];
    for e in elements {
        let [kpp, _, _, kqq] = e.blocks();
        diag[rank[e.p]] += kpp;
        diag[rank[e.q]] += kqq;
    }
    let mut op = match ContactOperator::new(n, elements, &rank) {
        Some(op) => SymmetricOperator::Contacts(op, Vec::new()),
        None => SymmetricOperator::Blocks(BlockOperator::new(
            n,
            elements.iter().map(|e| (rank[e.p], rank[e.q], e.blocks())),
        )),
    };
    let mut zero_block_modes = 0;
    let precond: Vec<Matrix6<f64>> = diag
        .iter()
        .map(|d| {
            let (inv, dropped) = block_pseudo_inverse(d);
            zero_block_modes += dropped;
            inv
        })
        .collect();
    drop(diag);
    let (b, scale) = right_hand_side(network, elements);
    let b: Field = order.iter().map(|&i| b[i]).collect();
    let bnorm = column_dots(&b, &b).map(f64::sqrt);
    // A probe whose load is rounding noise (perfect lattices: every particle is a centre of symmetry) has
    // U' = 0 as its exact answer; CG on noise would only chase it.
    let active: Vec<bool> = (0..6).map(|a| bnorm[a] > 1e-12 * scale[a]).collect();
    let reference: Vector6<f64> = Vector6::from_fn(|a, _| {
        if active[a] {
            bnorm[a]
        } else {
            scale[a].max(f64::MIN_POSITIVE)
        }
    });

    let mask = Matrix6::from_fn(|_, a| if active[a] { 1.0 } else { 0.0 });
    let mut x = vec![Matrix6::zeros(); n];
    let mut r: Field = b.iter().map(|bi| bi.component_mul(&mask)).collect();
    let mut z: Field = r
        .par_iter()
        .zip(precond.par_iter())
        .map(|(ri, mi)| mi * ri)
        .collect();
    let mut p = z.clone();
    let mut kp = vec![Matrix6::zeros(); n];
    let mut rz = column_dots(&r, &z);
    let mut rr = column_dots(&r, &r);
    let mut iterations = 0;
    let watched = active.iter().position(|&a| a);
    let (mut alphas, mut betas) = (Vec::new(), Vec::new());
    let converged = |rr: &Vector6<f64>| {
        (0..6).all(|a| !active[a] || rr[a].sqrt() <= options.tolerance * reference[a])
    };
    while !converged(&rr) {
        if iterations >= options.max_iterations {
            break;
        }
        iterations += 1;
        let pkp = op.apply(&p, &mut kp);
        // Probes already converged (or inactive) keep alpha = 0: their search directions may vanish.
        let alpha = Vector6::from_fn(|a, _| {
            if pkp[a] > 0.0 && rz[a] > 0.0 {
                rz[a] / pkp[a]
            } else {
                0.0
            }
        });
        let da = Matrix6::from_diagonal(&alpha);
        // One pass over memory for the x, r, z updates and both dots the next step needs.
        let (rz_new, rr_new) = x
            .par_iter_mut()
            .zip(r.par_iter_mut())
            .zip(z.par_iter_mut())
            .zip(p.par_iter().zip(kp.par_iter()).zip(precond.par_iter()))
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
            });
        let beta = Vector6::from_fn(|a, _| if rz[a] > 0.0 { rz_new[a] / rz[a] } else { 0.0 });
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
    }
    remove_mean_translation(&mut x);
    // The recurrence residual drifts from the true one; report the true one.
    let residual = op.residual(&b, &x, &scale);
    let mut field = vec![Matrix6::zeros(); n];
    for (k, &i) in order.iter().enumerate() {
        field[i] = x[k];
    }
    if residual.is_nan() || residual > options.tolerance * 10.0 {
        return Err(PredictError::NotConverged {
            residual,
            iterations,
            target: options.tolerance,
        });
    }
    Ok(ExactSolution {
        field,
        residual,
        iterations,
        zero_block_modes,
        condition_estimate: lanczos_condition(&alphas, &betas),
    })
}

/// Particles in breadth-first order over the contacts (Cuthill–McKee without the degree sort), every
/// connected component in turn.
fn breadth_first_order(n: usize, elements: &[ContactElement]) -> Vec<usize> {
    let mut start = vec![0usize; n + 1];
    for e in elements {
        start[e.p + 1] += 1;
        start[e.q + 1] += 1;
    }
    for i in 0..n {
        start[i + 1] += start[i];
    }
    let mut fill = start.clone();
    let mut adjacent = vec![0; start[n]];
    for e in elements {
        adjacent[fill[e.p]] = e.q;
        fill[e.p] += 1;
        adjacent[fill[e.q]] = e.p;
        fill[e.q] += 1;
    }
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
            for &j in &adjacent[start[i]..start[i + 1]] {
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
    /// Plain CG on diag(1..=40) with b = 1: after 40 steps the Lanczos tridiagonal has exactly the
    /// matrix's eigenvalues, so the estimate is the true condition number 40.
    #[test]
    fn lanczos_estimate_recovers_a_known_condition_number() {
        let d: Vec<f64> = (1..=40).map(|k| k as f64).collect();
        let (mut x, mut r) = (vec![0.0; 40], vec![1.0; 40]);
        let mut p = r.clone();
        let mut rr: f64 = r.iter().map(|v| v * v).sum();
        let (mut alphas, mut betas) = (Vec::new(), Vec::new());
        for _ in 0..40 {
            let kp: Vec<f64> = p.iter().zip(&d).map(|(pi, di)| pi * di).collect();
            let alpha = rr / p.iter().zip(&kp).map(|(a, b)| a * b).sum::<f64>();
            for k in 0..40 {
                x[k] += alpha * p[k];
                r[k] -= alpha * kp[k];
            }
            let rr_new: f64 = r.iter().map(|v| v * v).sum();
            let beta = rr_new / rr;
            alphas.push(alpha);
            betas.push(beta);
            for k in 0..40 {
                p[k] = r[k] + beta * p[k];
            }
            rr = rr_new;
        }
        let kappa = lanczos_condition(&alphas, &betas).unwrap();
        assert!((kappa / 40.0 - 1.0).abs() < 1e-6, "{kappa}");
        assert!((x[9] - 0.1).abs() < 1e-9);
    }

    use super::*;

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
