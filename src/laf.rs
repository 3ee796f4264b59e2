//! The local adjustment field (Section 4): equilibrium of each particle's shell with the outer particles
//! following the mean field; the centre's fluctuation, over all centres, is the field `U'*`.

use std::time::Instant;

use faer::linalg::solvers::Solve;
use faer::sparse::linalg::solvers::{Llt, SymbolicLlt};
use faer::sparse::{SparseColMat, Triplet};
use faer::{Mat, Par, Side};
use indicatif::{ProgressBar, ProgressStyle};
use nalgebra::Matrix6;
use rayon::prelude::*;
use serde::Serialize;

use crate::contact::{ContactElement, ContactLaw};
use crate::field::Field;
use crate::network::Network;
use crate::shell::Shell;

/// Relative eigenvalue threshold below which a shell mode counts as a zero (floppy) mode: far above the
/// ~1e-15 λ_max at which rounding leaves exact zero modes, far below the ~1e-9 λ_max of the softest genuine
/// modes of the stiffness ratios the harness supports (kt/kn ≥ 1e-9).
pub const ZERO_MODE_TOLERANCE: f64 = 1e-11;

/// Smallest Cholesky pivot, relative to the largest diagonal entry, trusted as a regular shell.
const PIVOT_TOLERANCE: f64 = 1e-10;

/// Shells with more unknowns than this are factorised sparse: their matrices are < 10 % full, and the
/// crossover measured on jammed-z6-2000 lies between m = 4 (≈ 550 unknowns: dense 3 s, sparse 5.9 s)
/// and m = 5 (≈ 1,200: sparse 11 s, dense ≈ 25 s).
pub const DENSE_LIMIT: usize = 900;

/// The local adjustment field of one shell order and what it cost.
#[derive(Clone, Debug)]
pub struct LafSolution {
    pub m: usize,
    pub field: Field,
    pub stats: ShellStats,
}

/// Shell sizes and solver events of one shell order.
#[derive(Clone, Debug, Serialize, serde::Deserialize)]
pub struct ShellStats {
    pub m: usize,
    /// Inner particles per shell (the free unknowns are 6 per inner particle, 3 at kt = 0).
    pub inner_mean: f64,
    pub inner_min: usize,
    pub inner_max: usize,
    /// Shells whose matrix was singular to rounding and were solved by pseudo-inverse.
    pub singular_shells: usize,
    /// Zero modes found, summed over those shells.
    pub zero_modes: usize,
    pub seconds: f64,
}

/// One contact's element blocks `[K_pp, K_pq, K_qp, K_qq]` (Eq. 14) and loads `(F_p, F_q)` (Eq. 22),
/// computed once per contact instead of once per shell that contains it (≈ 2 · inner of them).
struct CachedElement {
    blocks: [Matrix6<f64>; 4],
    load: (Matrix6<f64>, Matrix6<f64>),
}

/// What one shell solve returns: the centre's fluctuation and the zero modes it found.
struct CentreSolution {
    centre: Matrix6<f64>,
    inner: usize,
    zero_modes: Option<usize>,
}

/// Solves the shell of order `m` around `centre` and returns the centre's 6 × probe fluctuation.
fn solve_shell(
    network: &Network,
    elements: &[CachedElement],
    law: &ContactLaw,
    centre: usize,
    m: usize,
) -> CentreSolution {
    let shell = Shell::build(network, centre, m);
    let nd = law.dofs();
    let n = shell.inner * nd;
    let (x, zero_modes) = if n > DENSE_LIMIT {
        match solve_sparse(&shell, elements, nd) {
            Some(x) => (x, None),
            None => {
                let (a, rhs) = assemble_dense(&shell, elements, nd);
                let (x, zeros) = pseudo_inverse_solve(&a, &rhs);
                (x, Some(zeros))
            }
        }
    } else {
        let (a, mut rhs) = assemble_dense(&shell, elements, nd);
        // Cholesky succeeds on a singular PSD matrix whenever rounding keeps its pivots positive; a pivot
        // that small would turn rounding noise into a large spurious displacement, so such shells take the
        // eigen-decomposition path, which drops the zero modes explicitly.
        let max_diag = (0..n).map(|i| a[(i, i)]).fold(0.0, f64::max);
        match a.llt(Side::Lower) {
            Ok(llt) if (0..n).all(|i| llt.L()[(i, i)].powi(2) > PIVOT_TOLERANCE * max_diag) => {
                llt.solve_in_place(rhs.as_mut());
                (rhs, None)
            }
            _ => {
                let (x, zeros) = pseudo_inverse_solve(&a, &rhs);
                (x, Some(zeros))
            }
        }
    };
    let mut centre_field = Matrix6::zeros();
    for r in 0..nd {
        for c in 0..6 {
            centre_field[(r, c)] = x[(r, c)];
        }
    }
    CentreSolution {
        centre: centre_field,
        inner: shell.inner,
        zero_modes,
    }
}

/// Visits the element blocks of a shell's system (Eq. 22 restricted to the inner nodes): `block(i, j, K)`
/// for every inner pair and `load(i, F)` for every inner node, outer nodes being prescribed zero.
fn for_each_block(
    shell: &Shell,
    elements: &[CachedElement],
    mut block: impl FnMut(usize, usize, &Matrix6<f64>),
    mut load: impl FnMut(usize, &Matrix6<f64>),
) {
    for &(c, i, j) in &shell.edges {
        let e = &elements[c];
        let [kpp, kpq, kqp, kqq] = &e.blocks;
        let (fp, fq) = &e.load;
        let (i_in, j_in) = (i < shell.inner, j < shell.inner);
        if i_in {
            block(i, i, kpp);
            load(i, fp);
        }
        if j_in {
            block(j, j, kqq);
            load(j, fq);
        }
        if i_in && j_in {
            block(i, j, kpq);
            block(j, i, kqp);
        }
    }
}

/// The shell's system as a dense matrix and its six right-hand sides (first `nd` dofs of each node).
fn assemble_dense(shell: &Shell, elements: &[CachedElement], nd: usize) -> (Mat<f64>, Mat<f64>) {
    let n = shell.inner * nd;
    let mut a = Mat::<f64>::zeros(n, n);
    let mut b = Mat::<f64>::zeros(n, 6);
    for_each_block(
        shell,
        elements,
        |i, j, k| {
            for r in 0..nd {
                for c in 0..nd {
                    a[(i * nd + r, j * nd + c)] += k[(r, c)];
                }
            }
        },
        |i, f| {
            for r in 0..nd {
                for c in 0..6 {
                    b[(i * nd + r, c)] += f[(r, c)];
                }
            }
        },
    );
    (a, b)
}

/// Sparse Cholesky (faer, supernodal with AMD ordering) of a large shell; `None` if not positive definite.
fn solve_sparse(shell: &Shell, elements: &[CachedElement], nd: usize) -> Option<Mat<f64>> {
    let n = shell.inner * nd;
    let mut triplets = Vec::new();
    let mut rhs = Mat::<f64>::zeros(n, 6);
    for_each_block(
        shell,
        elements,
        |i, j, k| {
            // Lower triangle only: Side::Lower reads nothing else. Duplicates are summed by faer.
            for r in 0..nd {
                for c in 0..nd {
                    let (row, col) = (i * nd + r, j * nd + c);
                    if row >= col {
                        triplets.push(Triplet::new(row, col, k[(r, c)]));
                    }
                }
            }
        },
        |i, f| {
            for r in 0..nd {
                for c in 0..6 {
                    rhs[(i * nd + r, c)] += f[(r, c)];
                }
            }
        },
    );
    let a = SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &triplets).ok()?;
    let symbolic = SymbolicLlt::try_new(a.symbolic(), Side::Lower).ok()?;
    let llt = Llt::try_new_with_symbolic(symbolic, a.as_ref(), Side::Lower).ok()?;
    llt.solve_in_place(rhs.as_mut());
    Some(rhs)
}

/// Minimum-norm solution `A⁺ b` of a symmetric PSD system, and the number of eigenvalues dropped.
///
/// The right-hand side of a shell is always orthogonal to its zero modes (`zᵀ Bᵀ S Δ̄ = (S B z)ᵀ Δ̄ = 0`),
/// so this is an exact solution; of all of them it is the one with no floppy-mode component.
fn pseudo_inverse_solve(a: &Mat<f64>, b: &Mat<f64>) -> (Mat<f64>, usize) {
    let n = a.nrows();
    let eig = match a.self_adjoint_eigen(Side::Lower) {
        Ok(e) => e,
        Err(_) => return (Mat::zeros(n, b.ncols()), n),
    };
    let s = eig.S().column_vector();
    let u = eig.U();
    let lmax = (0..n).map(|k| s[k]).fold(0.0, f64::max);
    let mut utb = u.transpose() * b;
    let mut zeros = 0;
    for k in 0..n {
        let scale = if s[k] > ZERO_MODE_TOLERANCE * lmax {
            1.0 / s[k]
        } else {
            zeros += 1;
            0.0
        };
        for c in 0..b.ncols() {
            utb[(k, c)] *= scale;
        }
    }
    (u * utb, zeros)
}

/// The local adjustment field of order `m` for every network particle, shells solved in parallel.
pub fn solve(
    network: &Network,
    elements: &[ContactElement],
    law: &ContactLaw,
    m: usize,
    progress: bool,
) -> LafSolution {
    solve_centres(network, elements, law, m, 0..network.len(), progress)
}

/// The local adjustment field of order `m` for the centres in `centres` only (a slice of the work for
/// `predict --partition`): `field[k]` belongs to centre `centres.start + k`.
pub fn solve_centres(
    network: &Network,
    elements: &[ContactElement],
    law: &ContactLaw,
    m: usize,
    centres: std::ops::Range<usize>,
    progress: bool,
) -> LafSolution {
    let start = Instant::now();
    // Shells run in parallel: each factorisation stays on its own thread.
    faer::set_global_parallelism(Par::Seq);
    let bar = if progress {
        let bar = ProgressBar::new(centres.len() as u64);
        bar.set_style(
            ProgressStyle::with_template("  laf m={msg} [{bar:40}] {pos}/{len} shells, eta {eta}")
                .expect("valid template")
                .progress_chars("=> "),
        );
        bar.set_message(m.to_string());
        bar
    } else {
        ProgressBar::hidden()
    };
    let cached: Vec<CachedElement> = elements
        .par_iter()
        .map(|e| CachedElement {
            blocks: e.blocks(),
            load: e.mean_forces(),
        })
        .collect();
    let solutions: Vec<CentreSolution> = centres
        .into_par_iter()
        .map(|p| {
            let s = solve_shell(network, &cached, law, p, m);
            bar.inc(1);
            s
        })
        .collect();
    bar.finish_and_clear();
    let inner: Vec<usize> = solutions.iter().map(|s| s.inner).collect();
    let singular: Vec<usize> = solutions.iter().filter_map(|s| s.zero_modes).collect();
    let stats = ShellStats {
        m,
        inner_mean: inner.iter().sum::<usize>() as f64 / inner.len().max(1) as f64,
        inner_min: inner.iter().copied().min().unwrap_or(0),
        inner_max: inner.iter().copied().max().unwrap_or(0),
        singular_shells: singular.len(),
        zero_modes: singular.iter().sum(),
        seconds: start.elapsed().as_secs_f64(),
    };
    LafSolution {
        m,
        field: solutions.into_iter().map(|s| s.centre).collect(),
        stats,
    }
}
