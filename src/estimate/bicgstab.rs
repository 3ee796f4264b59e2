//! The general (non-symmetric) Eq. 22 solved iteratively: block-Jacobi preconditioned BiCGStab.
//!
//! YADE's frozen convention makes `K` slightly non-symmetric (the tangential translation scaled by
//! α = (R_p + R_q)/|l|, docs/METHOD.md), so CG does not apply. The sparse LU used for it at fixture size
//! fills in badly with N: at 30,000 particles it passed 20 GB on this 24 GB machine. `K` differs from a
//! symmetric positive semi-definite matrix by O(δ/R), so BiCGStab (van der Vorst 1992) with the same
//! block-Jacobi preconditioner as CG converges in about as many iterations as CG, at two products with
//! `K` per iteration and O(N) memory. The six probes are six independent Krylov sequences carried side by
//! side (one scalar per probe), like the CG.

use nalgebra::{Matrix6, Vector6};
use rayon::prelude::*;

use super::PredictError;
use super::exact::{
    BlockOperator, ExactOptions, GeneralElement, block_pseudo_inverse, column_dots, loaded_probes,
    remove_mean_translation, rhs_from_loads, true_residual,
};
use crate::model::field::Field;

/// Solves the general Eq. 22 over `n` particles by BiCGStab; returns the field, its true relative
/// residual and the iterations.
pub fn solve(
    n: usize,
    elements: &[GeneralElement],
    options: &ExactOptions,
) -> Result<(Field, f64, usize), PredictError> {
    let op = BlockOperator::new(n, elements.iter().map(|e| (e.p, e.q, e.blocks)));
    let (b, scale) = rhs_from_loads(n, elements.iter().map(|e| (e.p, e.q, e.load)));
    // The preconditioner inverts the symmetric part of each diagonal block: K's departure from symmetry
    // is O(δ/R), and the pseudo-inverse drops the dofs without stiffness (rotations at kt = 0) exactly as
    // the CG does.
    let precond: Vec<Matrix6<f64>> = op
        .diag
        .iter()
        .map(|d| block_pseudo_inverse(&((d + d.transpose()) * 0.5)).0)
        .collect();
    let (active, reference) = loaded_probes(&b, &scale);
    let (mut x, iterations) = iterate(
        |x, y| op.apply(x, y),
        &precond,
        &b,
        active,
        &reference,
        options,
    );
    remove_mean_translation(&mut x);
    let residual = true_residual(|x, y| op.apply(x, y), &b, &x, &scale);
    if residual.is_nan() || residual > options.tolerance * 10.0 {
        return Err(PredictError::NotConverged {
            residual,
            iterations,
            target: options.tolerance,
        });
    }
    Ok((x, residual, iterations))
}

/// Preconditioned BiCGStab from x = 0, one Krylov sequence per probe column; a column stops when its
/// recurrence residual is below `tolerance · reference`. Returns the iterate and the iterations taken.
fn iterate(
    apply: impl Fn(&[Matrix6<f64>], &mut [Matrix6<f64>]),
    precond: &[Matrix6<f64>],
    b: &[Matrix6<f64>],
    active: [bool; 6],
    reference: &Vector6<f64>,
    options: &ExactOptions,
) -> (Field, usize) {
    let n = b.len();
    let mask = Matrix6::from_fn(|_, a| if active[a] { 1.0 } else { 0.0 });
    let mut x = vec![Matrix6::zeros(); n];
    let mut r: Field = b.iter().map(|bi| bi.component_mul(&mask)).collect();
    let shadow = r.clone();
    let mut p = vec![Matrix6::zeros(); n];
    let mut v = vec![Matrix6::zeros(); n];
    let (mut y, mut z, mut t) = (p.clone(), p.clone(), p.clone());
    let (mut rho, mut alpha, mut omega) = (
        Vector6::repeat(1.0),
        Vector6::repeat(1.0),
        Vector6::repeat(1.0),
    );
    let mut live: [bool; 6] = active;
    let converged = |rr: &Vector6<f64>, a: usize| rr[a].sqrt() <= options.tolerance * reference[a];
    let rr = column_dots(&r, &r);
    for (a, l) in live.iter_mut().enumerate() {
        *l &= !converged(&rr, a);
    }
    let mut iterations = 0;
    while live.iter().any(|&l| l) && iterations < options.max_iterations {
        iterations += 1;
        let rho_new = column_dots(&shadow, &r);
        // A column that broke down (ρ or ω vanished) or converged keeps zero coefficients: its x and r
        // stay where they are.
        let beta = Vector6::from_fn(|a, _| {
            if live[a] && rho[a] != 0.0 && omega[a] != 0.0 {
                (rho_new[a] / rho[a]) * (alpha[a] / omega[a])
            } else {
                0.0
            }
        });
        let (db, dw) = (
            Matrix6::from_diagonal(&beta),
            Matrix6::from_diagonal(&omega),
        );
        let lm = Matrix6::from_fn(|_, a| if live[a] { 1.0 } else { 0.0 });
        p.par_iter_mut()
            .zip(r.par_iter())
            .zip(v.par_iter())
            .for_each(
                |((pi, ri), vi): ((&mut Matrix6<f64>, &Matrix6<f64>), &Matrix6<f64>)| {
                    let next: Matrix6<f64> = ri + (*pi - vi * dw) * db;
                    *pi = next.component_mul(&lm);
                },
            );
        precondition(precond, &p, &mut y);
        apply(&y, &mut v);
        let sv = column_dots(&shadow, &v);
        alpha = Vector6::from_fn(|a, _| {
            if live[a] && sv[a] != 0.0 {
                rho_new[a] / sv[a]
            } else {
                0.0
            }
        });
        let da = Matrix6::from_diagonal(&alpha);
        // s = r − α v, kept in r.
        r.par_iter_mut()
            .zip(v.par_iter())
            .for_each(|(ri, vi)| *ri -= vi * da);
        x.par_iter_mut()
            .zip(y.par_iter())
            .for_each(|(xi, yi)| *xi += yi * da);
        let ss = column_dots(&r, &r);
        precondition(precond, &r, &mut z);
        apply(&z, &mut t);
        let ts = column_dots(&t, &r);
        let tt = column_dots(&t, &t);
        omega = Vector6::from_fn(|a, _| {
            if live[a] && !converged(&ss, a) && tt[a] > 0.0 {
                ts[a] / tt[a]
            } else {
                0.0
            }
        });
        let dw = Matrix6::from_diagonal(&omega);
        x.par_iter_mut()
            .zip(z.par_iter())
            .for_each(|(xi, zi)| *xi += zi * dw);
        r.par_iter_mut()
            .zip(t.par_iter())
            .for_each(|(ri, ti)| *ri -= ti * dw);
        let rr = column_dots(&r, &r);
        for (a, l) in live.iter_mut().enumerate() {
            // Breakdown (ρ, α or ω zero) ends a column; the caller's true residual judges it.
            if converged(&rr, a) || alpha[a] == 0.0 || omega[a] == 0.0 {
                *l = false;
            }
        }
        rho = rho_new;
    }
    (x, iterations)
}

fn precondition(m: &[Matrix6<f64>], x: &[Matrix6<f64>], y: &mut [Matrix6<f64>]) {
    y.par_iter_mut()
        .zip(m.par_iter().zip(x.par_iter()))
        .for_each(|(yi, (mi, xi))| *yi = mi * xi);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A non-symmetric, diagonally dominant block system with a known solution: BiCGStab recovers it
    /// to the tolerance (the true residual, not the recurrence).
    #[test]
    fn recovers_a_known_solution_of_a_nonsymmetric_system() {
        let n = 50;
        let diag: Vec<Matrix6<f64>> = (0..n)
            .map(|i| {
                Matrix6::from_fn(|r, c| {
                    if r == c {
                        10.0 + (i % 7) as f64
                    } else {
                        0.3 * ((r * 6 + c + i) % 5) as f64 - 0.5
                    }
                })
            })
            .collect();
        // Each block row couples to its neighbour with a non-symmetric block.
        let coupling = Matrix6::from_fn(|r, c| if r <= c { -1.0 } else { 0.5 });
        let apply = |x: &[Matrix6<f64>], y: &mut [Matrix6<f64>]| {
            for i in 0..n {
                y[i] = diag[i] * x[i] + coupling * x[(i + 1) % n];
            }
        };
        let truth: Field = (0..n)
            .map(|i| Matrix6::from_fn(|r, c| ((i + 2 * r + 3 * c) % 11) as f64 - 5.0))
            .collect();
        let mut b = vec![Matrix6::zeros(); n];
        apply(&truth, &mut b);
        let precond: Vec<Matrix6<f64>> = diag.iter().map(|d| d.try_inverse().unwrap()).collect();
        let reference = column_dots(&b, &b).map(f64::sqrt);
        let options = ExactOptions {
            tolerance: 1e-12,
            ..ExactOptions::default()
        };
        let (x, iterations) = iterate(apply, &precond, &b, [true; 6], &reference, &options);
        assert!(iterations < 100, "{iterations}");
        let err: f64 = x
            .iter()
            .zip(&truth)
            .map(|(a, t)| (a - t).norm_squared())
            .sum::<f64>()
            .sqrt();
        let norm: f64 = truth.iter().map(|t| t.norm_squared()).sum::<f64>().sqrt();
        // κ of this system is O(10), so a 1e-12 residual bounds the error at ~1e-11 relative.
        assert!(err / norm < 1e-10, "{}", err / norm);
    }

    /// On a YADE packing under YADE's (non-symmetric) convention, BiCGStab and the sparse LU give the
    /// same field: max entry difference ≤ 1e-8 of the field's largest entry, which a 1e-11 residual with
    /// κ ~ 1e3 (these packings' Lanczos estimates) bounds at ~1e-8. (Near-floppy cases, kt → 0 on a
    /// packing below Z = 6, are the sparse LU's: `Solver::Direct`.)
    #[test]
    fn agrees_with_the_sparse_lu_on_a_yade_packing() {
        use crate::io::assembly::Assembly;
        use crate::model::contact::{self, ContactLaw, Convention};
        use crate::model::network::Network;
        let dir =
            std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fixtures/yade-p7e-3-500");
        let network = Network::from_assembly(&Assembly::read(&dir).expect("fixture"));
        for kt_kn in [0.8, 0.2] {
            let law = ContactLaw::with_ratio(kt_kn);
            let elements: Vec<GeneralElement> =
                contact::elements_with(&network, &law, Convention::Yade)
                    .iter()
                    .map(GeneralElement::from)
                    .collect();
            let options = ExactOptions {
                tolerance: 1e-11,
                ..ExactOptions::default()
            };
            let (lu, lu_residual) =
                super::super::exact::solve_general(network.len(), &elements, &options).unwrap();
            let (it, residual, iterations) = solve(network.len(), &elements, &options).unwrap();
            assert!(residual <= 10.0 * options.tolerance && lu_residual <= 1e-9);
            let scale = lu.iter().map(|m| m.amax()).fold(0.0, f64::max);
            let gap = lu
                .iter()
                .zip(&it)
                .map(|(a, b)| (a - b).amax())
                .fold(0.0, f64::max);
            assert!(
                gap <= 1e-8 * scale,
                "kt/kn {kt_kn}: {gap:e} of {scale:e} ({iterations} its)"
            );
        }
    }
}
