//! The exact estimator: global equilibrium of the periodic fluctuations (Eq. 22), solved by block-Jacobi
//! preconditioned conjugate gradients for the six Mandel probes at once.
//!
//! `K` is positive semi-definite: three rigid translations always, every rotation when `kt = 0`, and floppy
//! clusters in loose networks. The right-hand side is always in the range of `K`, and CG started from zero
//! on a consistent semi-definite system with an SPD preconditioner converges to a solution (Kaasschieter
//! 1988); every solution gives the same contact forces. The block pseudo-inverse drops the exact zero modes
//! of the diagonal blocks (the rotations at `kt = 0`).

use nalgebra::{Matrix6, SymmetricEigen, Vector6};
use rayon::prelude::*;

use crate::contact::ContactElement;
use crate::error::PredictError;
use crate::field::Field;
use crate::network::Network;

/// Options of the exact solve.
#[derive(Clone, Copy, Debug)]
pub struct ExactOptions {
    /// Target relative residual `‖b − K U'‖ / ‖b‖`, per probe.
    pub tolerance: f64,
    pub max_iterations: usize,
}

impl Default for ExactOptions {
    fn default() -> Self {
        Self {
            tolerance: 1e-10,
            max_iterations: 50_000,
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
struct BlockOperator {
    diag: Vec<Matrix6<f64>>,
    /// `(p, q, K_pq, K_qp)` of each contact.
    off: Vec<(usize, usize, Matrix6<f64>, Matrix6<f64>)>,
    incidence_start: Vec<usize>,
    incidence: Vec<usize>,
}

impl BlockOperator {
    fn new(n: usize, elements: impl Iterator<Item = (usize, usize, [Matrix6<f64>; 4])>) -> Self {
        let mut diag = vec![Matrix6::zeros(); n];
        let mut off = Vec::new();
        for (p, q, [kpp, kpq, kqp, kqq]) in elements {
            diag[p] += kpp;
            diag[q] += kqq;
            off.push((p, q, kpq, kqp));
        }
        let mut start = vec![0usize; n + 1];
        for &(p, q, _, _) in &off {
            start[p + 1] += 1;
            start[q + 1] += 1;
        }
        for i in 0..n {
            start[i + 1] += start[i];
        }
        let mut fill = start.clone();
        let mut incidence = vec![0; start[n]];
        for (k, &(p, q, _, _)) in off.iter().enumerate() {
            for end in [p, q] {
                incidence[fill[end]] = k;
                fill[end] += 1;
            }
        }
        Self {
            diag,
            off,
            incidence_start: start,
            incidence,
        }
    }

    /// `y = K x`, gathered per particle so that particles are independent (parallel, deterministic).
    fn apply(&self, x: &[Matrix6<f64>], y: &mut [Matrix6<f64>]) {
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

/// Moore–Penrose inverse of a symmetric PSD 6×6 block, dropping eigenvalues below `1e-12 · λ_max`.
fn block_pseudo_inverse(d: &Matrix6<f64>) -> (Matrix6<f64>, usize) {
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
fn column_dots(a: &[Matrix6<f64>], b: &[Matrix6<f64>]) -> Vector6<f64> {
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

fn rhs_from_loads(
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

/// Solves Eq. 22 for all non-rattlers and the six unit probes: CG when `K` is symmetric, else a sparse LU.
pub fn solve(
    network: &Network,
    elements: &[ContactElement],
    options: &ExactOptions,
) -> Result<ExactSolution, PredictError> {
    if elements.iter().all(|e| e.wp == e.bp && e.wq == e.bq) {
        solve_cg(network, elements, options)
    } else {
        let general: Vec<GeneralElement> = elements.iter().map(GeneralElement::from).collect();
        let (field, residual) = solve_general(network.len(), &general, options)?;
        let zero_block_modes = 0;
        Ok(ExactSolution {
            field,
            residual,
            iterations: 0,
            zero_block_modes,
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
fn true_residual(
    op: &BlockOperator,
    b: &[Matrix6<f64>],
    x: &[Matrix6<f64>],
    scale: &Vector6<f64>,
) -> f64 {
    let mut kx = vec![Matrix6::zeros(); x.len()];
    op.apply(x, &mut kx);
    let r: Field = b.iter().zip(&kx).map(|(bi, ki)| bi - ki).collect();
    let rn = column_dots(&r, &r).map(f64::sqrt);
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

/// Block-Jacobi preconditioned CG for symmetric `K`.
fn solve_cg(
    network: &Network,
    elements: &[ContactElement],
    options: &ExactOptions,
) -> Result<ExactSolution, PredictError> {
    let n = network.len();
    let op = BlockOperator::new(n, elements.iter().map(|e| (e.p, e.q, e.blocks())));
    let mut zero_block_modes = 0;
    let precond: Vec<Matrix6<f64>> = op
        .diag
        .iter()
        .map(|d| {
            let (inv, dropped) = block_pseudo_inverse(d);
            zero_block_modes += dropped;
            inv
        })
        .collect();
    let (b, scale) = right_hand_side(network, elements);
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
    let mut iterations = 0;
    let converged = |r: &Field| {
        let rn = column_dots(r, r).map(f64::sqrt);
        (0..6).all(|a| !active[a] || rn[a] <= options.tolerance * reference[a])
    };
    while !converged(&r) {
        if iterations >= options.max_iterations {
            break;
        }
        iterations += 1;
        op.apply(&p, &mut kp);
        let pkp = column_dots(&p, &kp);
        // Probes already converged (or inactive) keep alpha = 0: their search directions may vanish.
        let alpha = Vector6::from_fn(|a, _| {
            if pkp[a] > 0.0 && rz[a] > 0.0 {
                rz[a] / pkp[a]
            } else {
                0.0
            }
        });
        let da = Matrix6::from_diagonal(&alpha);
        x.par_iter_mut()
            .zip(p.par_iter())
            .for_each(|(xi, pi)| *xi += pi * da);
        r.par_iter_mut()
            .zip(kp.par_iter())
            .for_each(|(ri, kpi)| *ri -= kpi * da);
        z.par_iter_mut()
            .zip(r.par_iter().zip(precond.par_iter()))
            .for_each(|(zi, (ri, mi))| *zi = mi * ri);
        let rz_new = column_dots(&r, &z);
        let beta = Vector6::from_fn(|a, _| if rz[a] > 0.0 { rz_new[a] / rz[a] } else { 0.0 });
        let db = Matrix6::from_diagonal(&beta);
        p.par_iter_mut()
            .zip(z.par_iter())
            .for_each(|(pi, zi)| *pi = zi + *pi * db);
        rz = rz_new;
    }
    remove_mean_translation(&mut x);
    // The recurrence residual drifts from the true one; report the true one.
    let residual = true_residual(&op, &b, &x, &scale);
    if residual.is_nan() || residual > options.tolerance * 10.0 {
        return Err(PredictError::NotConverged {
            residual,
            iterations,
            target: options.tolerance,
        });
    }
    Ok(ExactSolution {
        field: x,
        residual,
        iterations,
        zero_block_modes,
    })
}

/// Removes the mean translation: a rigid translation is a zero mode of the periodic problem.
fn remove_mean_translation(x: &mut [Matrix6<f64>]) {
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
