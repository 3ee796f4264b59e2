//! `K + ε diag(K)` by sparse Cholesky: the direct solve's factor and the two-level preconditioners'
//! coarse factor.

use nalgebra::Matrix6;

use crate::estimate::PredictError;
use crate::estimate::exact::ExactOptions;
use crate::model::contact::ContactElement;

/// Relative shifts `ε` tried in turn for `K + ε diag(K)`: the smallest keeps the preconditioned spectrum
/// `λ/(λ + ε d)` within 1e-3 of 1 down to floppy-mode eigenvalues ~kt d at kt/kn = 1e-9 and makes the
/// semi-definite `K` (translations, floppy mechanisms at kt = 0) definite; the larger ones are for a
/// factorisation that meets a non-positive pivot by rounding.
const SHIFTS: [f64; 3] = [1e-12, 1e-9, 1e-6];

/// `K + ε diag(K)` by sparse Cholesky (faer, supernodal with an AMD ordering), over the solver's order;
/// dofs without stiffness (rotations at kt = 0, whose rows of `K` are zero) get a unit diagonal.
pub(super) struct ShiftedCholesky {
    llt: faer::sparse::linalg::solvers::Llt<usize, f64>,
}

impl ShiftedCholesky {
    /// Of the fine `K`, from its diagonal blocks and its contacts (solver order).
    pub(super) fn of_contacts(
        diag: &[Matrix6<f64>],
        elements: &[ContactElement],
        rank: &[usize],
        options: &ExactOptions,
    ) -> Result<Self, PredictError> {
        let couplings = elements.iter().map(|e| {
            let [_, kpq, kqp, _] = e.blocks();
            (rank[e.p], rank[e.q], kpq, kqp)
        });
        Self::new(diag.to_vec(), couplings, &SHIFTS, options)
    }

    /// Of the block-sparse symmetric matrix with diagonal blocks `diagonal` and couplings
    /// `(p, q, A_pq, A_qp)` (several for one pair add up).
    pub(super) fn new(
        mut diagonal: Vec<Matrix6<f64>>,
        couplings: impl Iterator<Item = (usize, usize, Matrix6<f64>, Matrix6<f64>)>,
        shifts: &[f64],
        options: &ExactOptions,
    ) -> Result<Self, PredictError> {
        use faer::sparse::linalg::solvers::{Llt, SymbolicLlt};
        use faer::sparse::{SparseColMat, Triplet};
        let dofs = 6 * diagonal.len();
        // The lower triangle: diagonal blocks (with a contact's coupling to its own image), then each
        // coupling on the lower side.
        let mut off = Vec::new();
        for (p, q, kpq, kqp) in couplings {
            if p == q {
                diagonal[p] += kpq + kqp;
                continue;
            }
            let (row, col, block) = if p > q { (p, q, kpq) } else { (q, p, kqp) };
            for r in 0..6 {
                for c in 0..6 {
                    if block[(r, c)] != 0.0 {
                        off.push(Triplet::new(6 * row + r, 6 * col + c, block[(r, c)]));
                    }
                }
            }
        }
        let failed = |residual: f64| PredictError::NotConverged {
            residual,
            iterations: 0,
            target: options.tolerance,
        };
        // A dof without stiffness (a rotation at kt = 0, its diagonal rounding noise against its block's
        // largest, the same 1e-12 as the block pseudo-inverse's) has a zero row of K: pinned, unit diagonal.
        let pinned: Vec<bool> = diagonal
            .iter()
            .flat_map(|d| {
                let largest = (0..6).map(|k| d[(k, k)]).fold(0.0, f64::max);
                (0..6).map(move |k| d[(k, k)] <= 1e-12 * largest)
            })
            .collect();
        for &shift in shifts {
            let mut triplets: Vec<_> = off
                .iter()
                .filter(|t| !pinned[t.row] && !pinned[t.col])
                .copied()
                .collect();
            for (i, d) in diagonal.iter().enumerate() {
                for c in 0..6 {
                    for r in c..6 {
                        let (row, col) = (6 * i + r, 6 * i + c);
                        let v = if pinned[row] || pinned[col] {
                            if r == c { 1.0 } else { 0.0 }
                        } else if r == c {
                            d[(r, r)] * (1.0 + shift)
                        } else {
                            d[(r, c)]
                        };
                        if v != 0.0 {
                            triplets.push(Triplet::new(row, col, v));
                        }
                    }
                }
            }
            let a = SparseColMat::<usize, f64>::try_new_from_triplets(dofs, dofs, &triplets)
                .map_err(|_| failed(f64::INFINITY))?;
            let symbolic = SymbolicLlt::try_new(a.symbolic(), faer::Side::Lower)
                .map_err(|_| failed(f64::INFINITY))?;
            if let Ok(llt) = Llt::try_new_with_symbolic(symbolic, a.as_ref(), faer::Side::Lower) {
                return Ok(Self { llt });
            }
        }
        Err(failed(f64::INFINITY))
    }

    /// `z = (K + ε diag K)⁻¹ r`, the six probes as six right-hand sides.
    pub(super) fn apply(&self, r: &[Matrix6<f64>], z: &mut [Matrix6<f64>]) {
        use faer::linalg::solvers::Solve;
        let n = r.len();
        let mut rhs = faer::Mat::<f64>::from_fn(6 * n, 6, |d, c| r[d / 6][(d % 6, c)]);
        self.llt.solve_in_place(rhs.as_mut());
        for (i, zi) in z.iter_mut().enumerate() {
            *zi = Matrix6::from_fn(|row, c| rhs[(6 * i + row, c)]);
        }
    }
}
