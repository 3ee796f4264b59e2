//! `K + ε diag(K)` by sparse Cholesky: the direct solve's factor and the two-level preconditioners'
//! coarse factor. The fill-reducing order is a nested dissection of the particle graph (METIS), each
//! particle's six dofs kept together so that faer's supernodes are whole particles; the symbolic
//! analysis gives the factor's size before any numeric work, which the auto rule reads.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::sparse::linalg::cholesky::{
    CholeskySymbolicParams, LltRef, SymbolicCholesky, SymmetricOrdering,
    factorize_symbolic_cholesky,
};
use faer::sparse::{SparseColMat, Triplet};
use nalgebra::Matrix6;

use crate::estimate::PredictError;
use crate::estimate::exact::ExactOptions;
use crate::estimate::metis::nested_dissection;
use crate::model::contact::ContactElement;

/// Relative shifts `ε` tried in turn for `K + ε diag(K)`: the smallest keeps the preconditioned spectrum
/// `λ/(λ + ε d)` within 1e-3 of 1 down to floppy-mode eigenvalues ~kt d at kt/kn = 1e-9 and makes the
/// semi-definite `K` (translations, floppy mechanisms at kt = 0) definite; the larger ones are for a
/// factorisation that meets a non-positive pivot by rounding.
const SHIFTS: [f64; 3] = [1e-12, 1e-9, 1e-6];

/// The fill-reducing order of the factor's rows.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum FillOrdering {
    /// Nested dissection of the particle graph (METIS `NodeND`), expanded to each particle's six dofs.
    #[default]
    NestedDissection,
    /// faer's approximate minimum degree on the scalar 6N × 6N pattern (the order before issue 15).
    Amd,
}

/// The pattern of `K + ε diag(K)` and its symbolic factorisation: the factor's size is known here,
/// before any numeric work.
pub(super) struct Analysis {
    diagonal: Vec<Matrix6<f64>>,
    /// The lower triangle's off-diagonal entries, dofs without stiffness left out.
    off: Vec<Triplet<usize, usize, f64>>,
    pinned: Vec<bool>,
    symbolic: SymbolicCholesky<usize>,
}

impl Analysis {
    /// Of the fine `K`, from its diagonal blocks and its contacts (solver order).
    pub(super) fn of_contacts(
        diag: &[Matrix6<f64>],
        elements: &[ContactElement],
        rank: &[usize],
        ordering: FillOrdering,
        options: &ExactOptions,
    ) -> Result<Self, PredictError> {
        let couplings = elements.iter().map(|e| {
            let [_, kpq, kqp, _] = e.blocks();
            (rank[e.p], rank[e.q], kpq, kqp)
        });
        Self::new(diag.to_vec(), couplings, ordering, options)
    }

    /// Of the block-sparse symmetric matrix with diagonal blocks `diagonal` and couplings
    /// `(p, q, A_pq, A_qp)` (several for one pair add up).
    pub(super) fn new(
        diagonal: Vec<Matrix6<f64>>,
        couplings: impl Iterator<Item = (usize, usize, Matrix6<f64>, Matrix6<f64>)>,
        ordering: FillOrdering,
        options: &ExactOptions,
    ) -> Result<Self, PredictError> {
        Self::ordered(diagonal, couplings, ordering, None, options)
    }

    /// [`Analysis::new`] with the particle order already made (by [`Screen`]) when `order` is given.
    fn ordered(
        mut diagonal: Vec<Matrix6<f64>>,
        couplings: impl Iterator<Item = (usize, usize, Matrix6<f64>, Matrix6<f64>)>,
        ordering: FillOrdering,
        order: Option<Vec<usize>>,
        options: &ExactOptions,
    ) -> Result<Self, PredictError> {
        let n = diagonal.len();
        // The lower triangle: diagonal blocks (with a contact's coupling to its own image), then each
        // coupling on the lower side.
        let mut off = Vec::new();
        let mut pairs = Vec::new();
        for (p, q, kpq, kqp) in couplings {
            if p == q {
                diagonal[p] += kpq + kqp;
                continue;
            }
            pairs.push((p, q));
            let (row, col, block) = if p > q { (p, q, kpq) } else { (q, p, kqp) };
            for r in 0..6 {
                for c in 0..6 {
                    if block[(r, c)] != 0.0 {
                        off.push(Triplet::new(6 * row + r, 6 * col + c, block[(r, c)]));
                    }
                }
            }
        }
        // A dof without stiffness (a rotation at kt = 0, its diagonal rounding noise against its block's
        // largest, the same 1e-12 as the block pseudo-inverse's) has a zero row of K: pinned, unit diagonal.
        let pinned: Vec<bool> = diagonal
            .iter()
            .flat_map(|d| {
                let largest = (0..6).map(|k| d[(k, k)]).fold(0.0, f64::max);
                (0..6).map(move |k| d[(k, k)] <= 1e-12 * largest)
            })
            .collect();
        off.retain(|t| !pinned[t.row] && !pinned[t.col]);
        let pattern = shifted(&diagonal, &off, &pinned, 0.0, options)?;
        let order = match ordering {
            FillOrdering::NestedDissection => order.or_else(|| nested_dissection(n, &pairs)),
            FillOrdering::Amd => None,
        };
        let (fwd, inv) = match &order {
            Some(order) => dof_permutation(order, &pinned),
            None => (Vec::new(), Vec::new()),
        };
        let ord = match &order {
            Some(_) => {
                SymmetricOrdering::Custom(faer::perm::PermRef::new_checked(&fwd, &inv, 6 * n))
            }
            None => SymmetricOrdering::Amd,
        };
        let symbolic = factorize_symbolic_cholesky(
            pattern.symbolic(),
            faer::Side::Lower,
            ord,
            CholeskySymbolicParams::default(),
        )
        .map_err(|_| not_factorised(options.tolerance))?;
        Ok(Self {
            diagonal,
            off,
            pinned,
            symbolic,
        })
    }

    /// The stored entries of the factor `L` (its values, supernodes' dense blocks included).
    pub(super) fn factor_entries(&self) -> usize {
        self.symbolic.len_val()
    }

    /// Floating-point operations of the numeric factorisation, counted from the symbolic structure: a
    /// column with `c` entries below its diagonal updates the `c(c + 1)/2` entries of the trailing lower
    /// triangle it touches, one multiply-add each, two flops per multiply-add (divisions and square
    /// roots, `O(n)`, left out). The stored zeros of relaxed supernodes are counted, as faer computes them.
    pub(super) fn factor_flops(&self) -> f64 {
        use faer::sparse::linalg::cholesky::SymbolicCholeskyRaw;
        // Multiply-adds of the columns with 0, 1, …, n − 1 entries below the diagonal.
        let triangle = |n: f64| (n - 1.0) * n * (n + 1.0) / 6.0;
        let fmas = match self.symbolic.raw() {
            SymbolicCholeskyRaw::Supernodal(s) => {
                let rows = s.col_ptr_for_row_idx();
                (0..s.n_supernodes())
                    .map(|k| {
                        // A supernode of `w` columns over `r` further rows: its columns have
                        // r + w − 1, …, r entries below the diagonal.
                        let w = (s.supernode_end()[k] - s.supernode_begin()[k]) as f64;
                        let r = (rows[k + 1] - rows[k]) as f64;
                        triangle(r + w) - triangle(r)
                    })
                    .sum::<f64>()
            }
            SymbolicCholeskyRaw::Simplicial(s) => {
                let col = s.col_ptr();
                (0..s.ncols())
                    .map(|j| {
                        let below = (col[j + 1] - col[j]).saturating_sub(1) as f64;
                        below * (below + 1.0) / 2.0
                    })
                    .sum::<f64>()
            }
        };
        2.0 * fmas
    }

    /// The bytes the numeric factorisation holds at its peak: `L`'s values, faer's workspace (the
    /// largest supernode's update), and the permuted copy of `K` it factorises.
    pub(super) fn factor_bytes(&self) -> usize {
        let par = FACTOR_PARALLELISM;
        let scratch = self
            .symbolic
            .factorize_numeric_llt_scratch::<f64>(par, Default::default())
            .size_bytes();
        8 * self.symbolic.len_val() + scratch
    }

    /// `Ok` unless the factor would take more than `available` bytes (unknown: accepted), then
    /// [`PredictError::FactorTooLarge`] naming both: refused rather than swapping.
    pub(super) fn fits(&self, available: Option<f64>) -> Result<(), PredictError> {
        let bytes = self.factor_bytes() as f64;
        match available {
            Some(available) if bytes > available => Err(PredictError::FactorTooLarge {
                particles: self.diagonal.len(),
                bytes,
                available,
            }),
            _ => Ok(()),
        }
    }

    /// The numeric factorisation with the first of `shifts` that gives positive pivots.
    pub(super) fn factorise(
        self,
        shifts: &[f64],
        options: &ExactOptions,
    ) -> Result<ShiftedCholesky, PredictError> {
        let par = FACTOR_PARALLELISM;
        let mut values = Vec::new();
        values
            .try_reserve_exact(self.symbolic.len_val())
            .map_err(|_| not_factorised(options.tolerance))?;
        values.resize(self.symbolic.len_val(), 0.0);
        let mut scratch = MemBuffer::try_new(
            self.symbolic
                .factorize_numeric_llt_scratch::<f64>(par, Default::default()),
        )
        .map_err(|_| not_factorised(options.tolerance))?;
        for &shift in shifts {
            let a = shifted(&self.diagonal, &self.off, &self.pinned, shift, options)?;
            let done = self.symbolic.factorize_numeric_llt::<f64>(
                &mut values,
                a.as_ref(),
                faer::Side::Lower,
                Default::default(),
                par,
                MemStack::new(&mut scratch),
                Default::default(),
            );
            if done.is_ok() {
                return Ok(ShiftedCholesky {
                    symbolic: self.symbolic,
                    values,
                });
            }
        }
        Err(not_factorised(options.tolerance))
    }
}

/// The factor's size from the particle graph alone (one vertex per particle), before the 36× larger
/// scalar pattern is built: nested dissection, then faer's symbolic pass on the particle pattern. With
/// whole particles as supernodes the scalar factor holds ~36 values per stored block entry.
pub(super) struct Screen {
    order: Option<Vec<usize>>,
    /// Estimated bytes of the scalar factor's values.
    pub(super) bytes: usize,
}

impl Screen {
    /// Of the particle graph of `n` vertices with the edges `pairs` (solver order).
    pub(super) fn new(n: usize, pairs: &[(usize, usize)]) -> Result<Self, faer::sparse::FaerError> {
        let order = nested_dissection(n, pairs);
        let mut triplets: Vec<Triplet<usize, usize, f64>> = pairs
            .iter()
            .filter(|(p, q)| p != q)
            .map(|&(p, q)| Triplet::new(p.max(q), p.min(q), 1.0))
            .collect();
        triplets.extend((0..n).map(|i| Triplet::new(i, i, 1.0)));
        let pattern = SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &triplets)
            .map_err(|_| faer::sparse::FaerError::OutOfMemory)?;
        let inv: Option<Vec<usize>> = order.as_ref().map(|order| {
            let mut inv = vec![0; n];
            for (k, &p) in order.iter().enumerate() {
                inv[p] = k;
            }
            inv
        });
        let ord = match (&order, &inv) {
            (Some(fwd), Some(inv)) => {
                SymmetricOrdering::Custom(faer::perm::PermRef::new_checked(fwd, inv, n))
            }
            _ => SymmetricOrdering::Amd,
        };
        let symbolic = factorize_symbolic_cholesky(
            pattern.symbolic(),
            faer::Side::Lower,
            ord,
            CholeskySymbolicParams::default(),
        )?;
        Ok(Self {
            order,
            bytes: 36 * 8 * symbolic.len_val(),
        })
    }

    /// The scalar analysis in the screen's order.
    pub(super) fn analyse(
        self,
        diagonal: Vec<Matrix6<f64>>,
        couplings: impl Iterator<Item = (usize, usize, Matrix6<f64>, Matrix6<f64>)>,
        options: &ExactOptions,
    ) -> Result<Analysis, PredictError> {
        Analysis::ordered(
            diagonal,
            couplings,
            FillOrdering::NestedDissection,
            self.order,
            options,
        )
    }
}

/// The size of the direct solve's factor of `K` (the symbolic analysis only, no numeric work).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FactorSize {
    /// Particles (rows of 6 dofs).
    pub particles: usize,
    /// Stored values of `L`.
    pub entries: usize,
    /// Peak bytes of the numeric factorisation ([`Analysis::factor_bytes`]).
    pub bytes: usize,
    /// Floating-point operations of the numeric factorisation ([`Analysis::factor_flops`]).
    pub flops: f64,
}

/// The direct solve's factor size for a network's contact elements in the given order.
pub fn factor_size(
    n: usize,
    elements: &[ContactElement],
    ordering: FillOrdering,
) -> Result<FactorSize, PredictError> {
    let mut diagonal = vec![Matrix6::<f64>::zeros(); n];
    for e in elements {
        let [kpp, _, _, kqq] = e.blocks();
        diagonal[e.p] += kpp;
        diagonal[e.q] += kqq;
    }
    let couplings = elements.iter().map(|e| {
        let [_, kpq, kqp, _] = e.blocks();
        (e.p, e.q, kpq, kqp)
    });
    let analysis = Analysis::new(diagonal, couplings, ordering, &ExactOptions::default())?;
    Ok(FactorSize {
        particles: n,
        entries: analysis.factor_entries(),
        bytes: analysis.factor_bytes(),
        flops: analysis.factor_flops(),
    })
}

/// A factorisation that failed (non-positive pivots at every shift, or no memory for it).
fn not_factorised(target: f64) -> PredictError {
    PredictError::NotConverged {
        residual: f64::INFINITY,
        iterations: 0,
        target,
    }
}

/// The lower triangle of `K + ε diag(K)` with pinned dofs on a unit diagonal; the pattern does not
/// depend on `ε`.
fn shifted(
    diagonal: &[Matrix6<f64>],
    off: &[Triplet<usize, usize, f64>],
    pinned: &[bool],
    shift: f64,
    options: &ExactOptions,
) -> Result<SparseColMat<usize, f64>, PredictError> {
    let dofs = 6 * diagonal.len();
    let mut triplets = off.to_vec();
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
    SparseColMat::<usize, f64>::try_new_from_triplets(dofs, dofs, &triplets)
        .map_err(|_| not_factorised(options.tolerance))
}

/// `K + ε diag(K)` factorised (faer's supernodal `L Lᵀ`); dofs without stiffness (rotations at kt = 0,
/// whose rows of `K` are zero) get a unit diagonal.
pub(super) struct ShiftedCholesky {
    symbolic: SymbolicCholesky<usize>,
    values: Vec<f64>,
}

impl ShiftedCholesky {
    /// Of the block-sparse symmetric matrix with diagonal blocks `diagonal` and couplings
    /// `(p, q, A_pq, A_qp)` (several for one pair add up).
    pub(super) fn new(
        diagonal: Vec<Matrix6<f64>>,
        couplings: impl Iterator<Item = (usize, usize, Matrix6<f64>, Matrix6<f64>)>,
        shifts: &[f64],
        options: &ExactOptions,
    ) -> Result<Self, PredictError> {
        Analysis::new(diagonal, couplings, FillOrdering::default(), options)?
            .factorise(shifts, options)
    }

    /// The direct solve's factor from an analysis already made (the auto rule's).
    pub(super) fn from_analysis(
        analysis: Analysis,
        options: &ExactOptions,
    ) -> Result<Self, PredictError> {
        analysis.factorise(&SHIFTS, options)
    }

    /// `z = (K + ε diag K)⁻¹ r`, the six probes as six right-hand sides.
    pub(super) fn apply(&self, r: &[Matrix6<f64>], z: &mut [Matrix6<f64>]) {
        let n = r.len();
        // Two fixed halves of the probes, each on one thread: the halves do not depend on the thread
        // count, so neither do the bits.
        let half = |first: usize| {
            let par = FACTOR_PARALLELISM;
            let mut rhs = faer::Mat::<f64>::from_fn(6 * n, 3, |d, c| r[d / 6][(d % 6, first + c)]);
            let mut scratch = MemBuffer::new(self.symbolic.solve_in_place_scratch::<f64>(3, par));
            LltRef::<'_, usize, f64>::new(&self.symbolic, &self.values).solve_in_place_with_conj(
                faer::Conj::No,
                rhs.as_mut(),
                par,
                MemStack::new(&mut scratch),
            );
            rhs
        };
        let (low, high) = rayon::join(|| half(0), || half(3));
        for (i, zi) in z.iter_mut().enumerate() {
            *zi = Matrix6::from_fn(|row, c| {
                if c < 3 {
                    low[(6 * i + row, c)]
                } else {
                    high[(6 * i + row, c - 3)]
                }
            });
        }
    }
}

/// The factorisation and each of its solves run on one thread: the direct solve's answer must be the
/// same bits on every run (the report's cache, `auto` against `--solver direct`), and faer does not
/// promise that of its parallel supernodal path; one thread keeps it certain.
const FACTOR_PARALLELISM: faer::Par = faer::Par::Seq;

/// The dof permutation (forward, inverse) of a particle order: the pinned dofs first (decoupled, they
/// add no fill), then each particle's other dofs together in `order`, so that the factor's supernodes
/// hold whole particles (interleaved pinned rotations at kt = 0 would split every one of them).
fn dof_permutation(order: &[usize], pinned: &[bool]) -> (Vec<usize>, Vec<usize>) {
    let pinned_dofs = (0..pinned.len()).filter(|&d| pinned[d]);
    let coupled = order
        .iter()
        .flat_map(|&p| (6 * p..6 * p + 6).filter(|&d| !pinned[d]));
    let fwd: Vec<usize> = pinned_dofs.chain(coupled).collect();
    let mut inv = vec![0; fwd.len()];
    for (k, &d) in fwd.iter().enumerate() {
        inv[d] = k;
    }
    (fwd, inv)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimate::exact::{self, Solver};
    use crate::model::contact::{self, ContactLaw};
    use crate::model::field;
    use crate::test_support::fixture;

    /// Two particles coupled by full blocks make a dense 12 × 12 matrix, whose Cholesky costs
    /// Σ_{c < 12} c(c + 1)/2 = 286 multiply-adds whatever the order, one particle alone 35. In the chain
    /// 0 – 1 – 2 no order but the middle first fills in, and minimum degree does not take it first: two
    /// particles' six columns each over the six rows of one neighbour, Σ_{6 ≤ c < 12} c(c + 1)/2 = 251,
    /// then the last particle's 35.
    #[test]
    fn the_flop_count_is_that_of_the_dense_cases() {
        let full = Matrix6::from_fn(|r, c| if r == c { 10.0 } else { 0.5 });
        let coupling = Matrix6::from_element(-0.25);
        let flops = |n: usize, pairs: &[(usize, usize)], ordering| {
            Analysis::new(
                vec![full; n],
                pairs.iter().map(|&(p, q)| (p, q, coupling, coupling)),
                ordering,
                &ExactOptions::default(),
            )
            .unwrap()
            .factor_flops()
        };
        for ordering in [FillOrdering::Amd, FillOrdering::NestedDissection] {
            assert_eq!(flops(2, &[(0, 1)], ordering), 2.0 * 286.0, "{ordering:?}");
            assert_eq!(flops(1, &[], ordering), 2.0 * 35.0, "{ordering:?}");
        }
        let chain = flops(3, &[(0, 1), (1, 2)], FillOrdering::Amd);
        assert_eq!(chain, 2.0 * (2.0 * 251.0 + 35.0));
    }

    #[test]
    fn pinned_dofs_go_first_and_each_particle_stays_together() {
        let (fwd, inv) = dof_permutation(
            &[1, 0],
            &[
                false, false, false, true, true, true, false, false, false, false, false, false,
            ],
        );
        assert_eq!(fwd, [3, 4, 5, 6, 7, 8, 9, 10, 11, 0, 1, 2]);
        assert!(fwd.iter().enumerate().all(|(k, &d)| inv[d] == k));
    }

    /// A factor larger than the memory available is refused with both sizes in the message, one that
    /// fits (or an unknown availability) is not.
    #[test]
    fn a_factor_larger_than_the_memory_available_is_refused() {
        let net = fixture("jammed-z4.5-500");
        let elements = contact::elements(&net, &ContactLaw::with_ratio(1e-6));
        let options = exact::ExactOptions::default();
        let mut diagonal = vec![Matrix6::<f64>::zeros(); net.len()];
        for e in &elements {
            let [kpp, _, _, kqq] = e.blocks();
            diagonal[e.p] += kpp;
            diagonal[e.q] += kqq;
        }
        let couplings = elements.iter().map(|e| {
            let [_, kpq, kqp, _] = e.blocks();
            (e.p, e.q, kpq, kqp)
        });
        let analysis =
            Analysis::new(diagonal, couplings, FillOrdering::default(), &options).unwrap();
        // faer's workspace depends on the parallelism of the moment: one reading for the whole test.
        let bytes = analysis.factor_bytes() as f64;
        assert!(bytes > 8.0 * analysis.factor_entries() as f64);
        assert!(analysis.fits(None).is_ok());
        assert!(analysis.fits(Some(2.0 * bytes)).is_ok());
        let err = analysis.fits(Some(bytes / 2.0)).unwrap_err();
        let PredictError::FactorTooLarge {
            particles,
            bytes: needed,
            available,
        } = &err
        else {
            panic!("{err}")
        };
        assert_eq!(*particles, net.len());
        assert_eq!(*available, bytes / 2.0);
        // The same size to faer's workspace wobble (a few tens of kB in a few MiB).
        assert!((needed / bytes - 1.0).abs() < 0.05, "{needed} {bytes}");
        let text = err.to_string();
        let mib = |b: f64| crate::estimate::budget::bytes_text(b);
        for part in [mib(*needed), mib(*available), "--solver cg".to_string()] {
            assert!(text.contains(&part), "{text} lacks {part}");
        }
    }

    /// The nested-dissection order puts every particle once, fills the factor less than faer's AMD on
    /// the loosest YADE fixture (measured: 5.06M values against 6.81M), and the direct solve in it gives
    /// CG's moduli to 1e-9 of the uniform-strain scale (at residual 1e-12 both are within ~κ 1e-12 of
    /// the exact answer) at the stability table's ends (kt/kn = 0 on the floppy fixture, its rotations
    /// pinned; 10 on the rigid one) and at 0.8.
    #[test]
    fn nested_dissection_is_a_permutation_and_its_direct_solve_equals_cg() {
        let net = fixture("yade-p0.9e-3-2000");
        let pairs: Vec<_> = net.contacts.iter().map(|c| (c.p, c.q)).collect();
        let order = nested_dissection(net.len(), &pairs).expect("METIS orders the fixture");
        assert_eq!(order.len(), net.len());
        assert!(crate::estimate::metis::is_permutation(&order));
        let elements = contact::elements(&net, &ContactLaw::with_ratio(0.8));
        let nd = factor_size(net.len(), &elements, FillOrdering::NestedDissection).unwrap();
        let amd = factor_size(net.len(), &elements, FillOrdering::Amd).unwrap();
        assert!(nd.entries < amd.entries, "{nd:?} {amd:?}");
        assert!(nd.bytes < amd.bytes, "{nd:?} {amd:?}");
        for (name, kt) in [
            ("yade-p0.9e-3-2000", 0.8),
            ("jammed-z4.5-500", 0.0),
            ("jammed-z6-500", 10.0),
        ] {
            let net = fixture(name);
            let elements = contact::elements(&net, &ContactLaw::with_ratio(kt));
            let scale = field::evaluate(&elements, None, net.volume).energy.norm();
            let run = |solver| {
                let options = exact::ExactOptions {
                    tolerance: 1e-12,
                    solver,
                    ..Default::default()
                };
                let s = exact::solve(&net, &elements, &options).expect("solved");
                assert_eq!(s.solver, solver);
                field::evaluate(&elements, Some(&s.field), net.volume)
            };
            let (cg, direct) = (run(Solver::Cg), run(Solver::Direct));
            for (a, b) in [(cg.stress, direct.stress), (cg.energy, direct.energy)] {
                let gap = (a - b).norm() / scale;
                assert!(gap < 1e-9, "{name} kt/kn {kt}: {gap:e}");
            }
        }
    }
}
