//! The local adjustment field (Section 4): equilibrium of each particle's shell with the outer particles
//! following the mean field; the centre's fluctuation, over all centres, is the field `U'*`.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use faer::{Mat, Par};
use nalgebra::Matrix6;
use rayon::prelude::*;
use serde::Serialize;

use crate::estimate::dense;
use crate::estimate::shell::{Shell, ShellBuilder, ShellGraph};
use crate::estimate::shell_factor::{BlockFactor, CompactElement, Element, Kernels, ShellSystem};
use crate::model::contact::{ContactElement, ContactLaw};
use crate::model::field::Field;
use crate::model::network::Network;
use crate::progress::Progress;

/// Relative eigenvalue threshold below which a shell mode counts as a zero (floppy) mode: far above the
/// ~1e-15 λ_max at which rounding leaves exact zero modes, far below the ~1e-9 λ_max of the softest genuine
/// modes of the stiffness ratios the harness supports (kt/kn ≥ 1e-9).
pub const ZERO_MODE_TOLERANCE: f64 = 1e-11;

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
    /// Largest, over the shells solved by Cholesky, of `1 / p_min`, where `p_min` is the smallest scalar
    /// pivot of the Cholesky factorisation of the block-Jacobi-scaled shell matrix `C⁻¹ A C⁻ᵀ` (`C_k`
    /// the Cholesky factor of the 6 × 6 diagonal block k, so the scaled diagonal blocks are identities).
    /// Every pivot of a positive definite matrix lies in `[λ_min, λ_max]` and here `λ_max ≥ 1`, so this is
    /// a guaranteed *lower* bound on each shell's 2-norm condition number, obtained for free from the
    /// factorisation; `condition_checks` says how far below the exact value it falls.
    #[serde(default)]
    pub condition_max: f64,
    /// The exact scaled condition number (dense eigenvalues) beside the pivot bound, on a deterministic
    /// sample: about 4 shells evenly spaced over the centres, those with at most 1,200 unknowns.
    #[serde(default)]
    pub condition_checks: Vec<ConditionCheck>,
}

/// One shell's condition checked exactly.
#[derive(Clone, Debug, Serialize, serde::Deserialize)]
pub struct ConditionCheck {
    pub centre: usize,
    pub unknowns: usize,
    /// The pivot bound of `ShellStats::condition_max` for this shell (none if solved by pseudo-inverse).
    pub pivot_bound: Option<f64>,
    /// `λ_max / λ_min` of the scaled matrix (none if singular).
    pub exact: Option<f64>,
}

/// What one shell solve returns: the centre's fluctuation and the zero modes it found.
struct CentreSolution {
    centre: Matrix6<f64>,
    inner: usize,
    zero_modes: Option<usize>,
    /// The pivot bound on the scaled condition number (NaN for a pseudo-inverse shell).
    condition: f64,
    check: Option<ConditionCheck>,
}

/// Per-thread memory of the shell solves, reused from shell to shell so that a solve allocates nothing
/// once the vectors have grown to the largest shell.
struct Workspace<'g> {
    graph: &'g ShellGraph,
    builder: ShellBuilder,
    shell: Shell,
    factor: BlockFactor,
}

impl<'g> Workspace<'g> {
    fn new(graph: &'g ShellGraph) -> Self {
        Self {
            graph,
            builder: ShellBuilder::new(graph.len()),
            shell: Shell::default(),
            factor: BlockFactor::default(),
        }
    }
}

/// Solves the shell of order `m` around `centre` and returns the centre's 6 × probe fluctuation.
fn solve_shell<E: Element>(
    system: &ShellSystem<E>,
    centre: usize,
    m: usize,
    sampled: bool,
    kernels: Kernels,
    work: &mut Workspace,
) -> CentreSolution {
    work.builder
        .build_into(work.graph, centre, m, &mut work.shell);
    let shell = &work.shell;
    let (nd, dofs) = (system.nd, system.dofs);
    let elements = &system.elements;
    let (centre_field, zero_modes, condition) =
        match work.factor.solve_centre(shell, system, kernels) {
            Some((x, condition)) => (x, None, condition),
            None => {
                // The factorisation met a pivot too small to trust (see `BlockFactor::solve_centre`): the
                // eigen-decomposition path drops the zero modes explicitly.
                let (a, rhs) = assemble_dense(shell, elements, dofs);
                let (x, zeros) = pseudo_inverse_solve(&a, &rhs);
                let mut c = Matrix6::zeros();
                for (r, &dof) in dofs.iter().enumerate() {
                    for col in 0..6 {
                        c[(dof, col)] = x[(r, col)];
                    }
                }
                (c, Some(zeros), f64::NAN)
            }
        };
    let check = (sampled && shell.inner * nd <= CONDITION_CHECK_LIMIT).then(|| {
        let (a, _) = assemble_dense(shell, elements, dofs);
        ConditionCheck {
            centre,
            unknowns: a.nrows(),
            pivot_bound: (!condition.is_nan()).then_some(condition),
            exact: scaled_condition(&a, nd),
        }
    });
    CentreSolution {
        centre: centre_field,
        inner: shell.inner,
        zero_modes,
        condition,
        check,
    }
}

/// Shells checked by dense eigenvalues per order, spread evenly over the centres.
const CONDITION_CHECKS: usize = 4;

/// Largest shell (unknowns) checked by dense eigenvalues (560 at m = 4; reports/bench/README.md, "Kernel
/// numbers", has the cost); one of m = 6 (2,300)
/// would cost as much as thousands of shell solves.
const CONDITION_CHECK_LIMIT: usize = 1200;

/// The exact 2-norm condition number `λ_max / λ_min` of the block-Jacobi-scaled matrix `C⁻¹ A C⁻ᵀ`
/// (`C_k` the Cholesky factor of the `nd × nd` diagonal block k), from all its eigenvalues; `None`
/// when a diagonal block or the matrix is singular.
fn scaled_condition(a: &Mat<f64>, nd: usize) -> Option<f64> {
    let n = a.nrows();
    let blocks = n / nd;
    let mut c_inv = Mat::<f64>::zeros(n, n);
    for k in 0..blocks {
        let block = a.submatrix(k * nd, k * nd, nd, nd);
        let l = dense::cholesky_lower(block, Par::Seq)?;
        let inv = dense::lower_inverse(l.as_ref(), Par::Seq);
        c_inv.submatrix_mut(k * nd, k * nd, nd, nd).copy_from(&inv);
    }
    let left = dense::mul(c_inv.as_ref(), a.as_ref(), Par::Seq);
    let scaled = dense::mul(left.as_ref(), c_inv.transpose(), Par::Seq);
    let (values, _) = dense::self_adjoint_eigen(scaled.as_ref(), false, Par::Seq)?;
    let (lo, hi) = values.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &v| {
        (lo.min(v), hi.max(v))
    });
    (lo > 0.0).then(|| hi / lo)
}

/// Visits the element blocks of a shell's system (Eq. 22 restricted to the inner nodes): `block(i, j, K)`
/// for every inner pair and `load(i, F)` for every inner node, outer nodes being prescribed zero.
fn for_each_block<E: Element>(
    shell: &Shell,
    elements: &[E],
    mut block: impl FnMut(usize, usize, &Matrix6<f64>),
    mut load: impl FnMut(usize, &Matrix6<f64>),
) {
    for &(c, i, j) in &shell.edges {
        let e = elements[c].blocks();
        let [kpp, kpq, kqq] = &e.blocks;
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
            block(j, i, &kpq.transpose());
        }
    }
}

/// The shell's system as a dense matrix and its six right-hand sides (the dofs `dofs` of each node).
fn assemble_dense<E: Element>(
    shell: &Shell,
    elements: &[E],
    dofs: &[usize],
) -> (Mat<f64>, Mat<f64>) {
    let nd = dofs.len();
    let n = shell.inner * nd;
    let mut a = Mat::<f64>::zeros(n, n);
    let mut b = Mat::<f64>::zeros(n, 6);
    for_each_block(
        shell,
        elements,
        |i, j, k| {
            for (r, &dr) in dofs.iter().enumerate() {
                for (c, &dc) in dofs.iter().enumerate() {
                    a[(i * nd + r, j * nd + c)] += k[(dr, dc)];
                }
            }
        },
        |i, f| {
            for (r, &dr) in dofs.iter().enumerate() {
                for c in 0..6 {
                    b[(i * nd + r, c)] += f[(dr, c)];
                }
            }
        },
    );
    (a, b)
}

/// Minimum-norm solution `A⁺ b` of a symmetric PSD system, and the number of eigenvalues dropped.
///
/// The right-hand side of a shell is always orthogonal to its zero modes (`zᵀ Bᵀ S Δ̄ = (S B z)ᵀ Δ̄ = 0`),
/// so this is an exact solution; of all of them it is the one with no floppy-mode component.
fn pseudo_inverse_solve(a: &Mat<f64>, b: &Mat<f64>) -> (Mat<f64>, usize) {
    let n = a.nrows();
    let Some((s, Some(u))) = dense::self_adjoint_eigen(a.as_ref(), true, Par::Seq) else {
        return (Mat::zeros(n, b.ncols()), n);
    };
    let lmax = (0..n).map(|k| s[k]).fold(0.0, f64::max);
    let mut utb = dense::mul(u.transpose(), b.as_ref(), Par::Seq);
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
    (dense::mul(u.as_ref(), utb.as_ref(), Par::Seq), zeros)
}

/// The particles of `centres` sorted along a Morton (Z-order) curve of their reduced cell coordinates.
fn morton_order(network: &Network, centres: std::ops::Range<usize>) -> Vec<usize> {
    const BITS: u32 = 10;
    let inverse = network
        .cell
        .try_inverse()
        .unwrap_or_else(nalgebra::Matrix3::identity);
    let spread = |mut v: u64| {
        // Interleave: bit b of v goes to bit 3b.
        let mut out = 0;
        for b in 0..BITS {
            out |= (v & 1) << (3 * b);
            v >>= 1;
        }
        out
    };
    let mut keyed: Vec<(u64, usize)> = centres
        .map(|p| {
            let s = inverse * network.position[p];
            let cell = |x: f64| {
                let f = x - x.floor();
                ((f * f64::from(1u32 << BITS)) as u64).min((1 << BITS) - 1)
            };
            let key = spread(cell(s.x)) | spread(cell(s.y)) << 1 | spread(cell(s.z)) << 2;
            (key, p)
        })
        .collect();
    keyed.sort_unstable();
    keyed.into_iter().map(|(_, p)| p).collect()
}

/// The local adjustment field of order `m` for every network particle, shells solved in parallel on
/// `par` (`Par::Seq`: one after another; `Par::rayon(0)`: every thread of rayon's pool).
pub fn solve(
    network: &Network,
    elements: &[ContactElement],
    law: &ContactLaw,
    m: usize,
    par: Par,
    progress: &dyn Progress,
) -> LafSolution {
    solve_centres(network, elements, law, m, 0..network.len(), par, progress)
}

/// The local adjustment field of order `m` for the centres in `centres` only (a slice of the work for
/// `predict --partition`): `field[k]` belongs to centre `centres.start + k`.
pub fn solve_centres(
    network: &Network,
    elements: &[ContactElement],
    law: &ContactLaw,
    m: usize,
    centres: std::ops::Range<usize>,
    par: Par,
    progress: &dyn Progress,
) -> LafSolution {
    solve_until(network, elements, law, m, centres, par, progress, None)
        .unwrap_or_else(|| unreachable!("without a cancel flag every shell is solved"))
}

/// [`solve`], abandoned (`None`) once `cancel` is set: it is read before every shell, so an interrupt
/// stops an order within one shell's time rather than at the order's end (m = 6 at 30k takes minutes).
pub fn solve_cancellable(
    network: &Network,
    elements: &[ContactElement],
    law: &ContactLaw,
    m: usize,
    par: Par,
    progress: &dyn Progress,
    cancel: &AtomicBool,
) -> Option<LafSolution> {
    let centres = 0..network.len();
    solve_until(
        network,
        elements,
        law,
        m,
        centres,
        par,
        progress,
        Some(cancel),
    )
}

#[allow(clippy::too_many_arguments)]
fn solve_until(
    network: &Network,
    elements: &[ContactElement],
    law: &ContactLaw,
    m: usize,
    centres: std::ops::Range<usize>,
    par: Par,
    progress: &dyn Progress,
    cancel: Option<&AtomicBool>,
) -> Option<LafSolution> {
    let start = Instant::now();
    progress.start(&format!("laf m={m} shells"), centres.len() as u64);
    let system = ShellSystem::new(
        elements.par_iter().map(CompactElement::new).collect(),
        elements.iter().map(|e| (e.p, e.q)),
        network.len(),
        law.active_dofs(network.dimension),
    );
    let graph = ShellGraph::new(network);
    // Neighbouring centres share most of their shells' contacts: visiting centres in space-filling-curve
    // order keeps those contacts' elements in the processor caches from one shell to the next,
    // whatever order the particles come in.
    let offset = centres.start;
    let stride = centres.len().div_ceil(CONDITION_CHECKS).max(1);
    let sampled = |p: usize| (p - offset).is_multiple_of(stride);
    let visit = morton_order(network, centres);
    // Once per solve, not per shell.
    let kernels = Kernels::detect();
    // Shells run in parallel (or not) as `par` says; inside a shell every faer call is sequential.
    let one = |work: &mut Workspace, p: usize| {
        if cancel.is_some_and(|c| c.load(Ordering::Relaxed)) {
            return None;
        }
        let s = solve_shell(&system, p, m, sampled(p), kernels, work);
        progress.step();
        Some((p, s))
    };
    // Collecting into `Option<Vec<_>>` stops at the first `None`.
    let parallel = || -> Option<Vec<(usize, CentreSolution)>> {
        visit
            .clone()
            .into_par_iter()
            .map_init(|| Workspace::new(&graph), one)
            .collect()
    };
    let mut solutions: Vec<(usize, CentreSolution)> = match par {
        Par::Seq => {
            let mut work = Workspace::new(&graph);
            visit.iter().map(|&p| one(&mut work, p)).collect()
        }
        Par::Rayon(n) if n.get() == rayon::current_num_threads() => parallel(),
        Par::Rayon(n) => rayon::ThreadPoolBuilder::new()
            .num_threads(n.get())
            .build()
            .map_or_else(|_| parallel(), |pool| pool.install(parallel)),
    }?;
    solutions.sort_unstable_by_key(|&(p, _)| p);
    debug_assert!(
        solutions
            .iter()
            .enumerate()
            .all(|(k, &(p, _))| p == offset + k)
    );
    let solutions: Vec<CentreSolution> = solutions.into_iter().map(|(_, s)| s).collect();
    progress.finish();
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
        condition_max: solutions
            .iter()
            .map(|s| s.condition)
            .filter(|c| !c.is_nan())
            .fold(0.0, f64::max),
        condition_checks: solutions.iter().filter_map(|s| s.check.clone()).collect(),
    };
    Some(LafSolution {
        m,
        field: solutions.into_iter().map(|s| s.centre).collect(),
        stats,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimate::shell_factor::ElementBlocks;
    use faer::Side;
    use faer::linalg::solvers::Solve;

    /// A two-node shell with `A = [[1, c], [c, 1]] ⊗ P`: block-Jacobi scaling turns it into
    /// `[[I, cI], [cI, I]]`, with eigenvalues `1 ± c` whatever the SPD block `P`, so `κ = (1 + c)/(1 − c)`;
    /// eliminating node 1 first leaves the scaled pivots 1 and `1 − c²` at the centre.
    fn two_node_shell(c: f64) -> (Shell, ShellSystem<ElementBlocks>) {
        let g = Matrix6::from_fn(|i, j| {
            ((i * 7 + j * 3) % 5) as f64 - 2.0 + if i == j { 1.0 } else { 0.0 }
        });
        let p = g * g.transpose() + Matrix6::identity() * 0.5;
        let shell = Shell {
            nodes: vec![(0, [0; 3]), (1, [0; 3])],
            depth: vec![0, 1],
            inner: 2,
            edges: vec![(0, 0, 1)],
        };
        let load = Matrix6::from_fn(|i, j| (i + 2 * j) as f64);
        let element = ElementBlocks {
            blocks: [p, p * c, p],
            load: (load, -load * 0.5),
        };
        (
            shell,
            ShellSystem::new(vec![element], [(0, 1)], 2, &[0, 1, 2, 3, 4, 5]),
        )
    }

    #[test]
    fn condition_of_a_matrix_with_known_spectrum() {
        let c = 0.8;
        let (shell, system) = two_node_shell(c);
        let (a, b) = assemble_dense(&shell, &system.elements, &[0, 1, 2, 3, 4, 5]);
        let exact = scaled_condition(&a, 6).unwrap();
        assert!(
            (exact / ((1.0 + c) / (1.0 - c)) - 1.0).abs() < 1e-10,
            "{exact}"
        );
        let (x, bound) = BlockFactor::default()
            .solve_centre(&shell, &system, Kernels::detect())
            .unwrap();
        assert!((bound * (1.0 - c * c) - 1.0).abs() < 1e-10, "{bound}");
        assert!(bound <= exact);
        // The centre's block of the dense solution.
        let dense = a.llt(Side::Lower).unwrap().solve(&b);
        for r in 0..6 {
            for col in 0..6 {
                let scale = dense[(r, col)].abs().max(1.0);
                assert!((x[(r, col)] - dense[(r, col)]).abs() < 1e-10 * scale);
            }
        }
    }

    /// The block factorisation, in either ordering, against a dense Cholesky solve of the same shell.
    #[test]
    fn a_set_cancel_flag_abandons_the_order_and_a_clear_one_changes_nothing() {
        let dir =
            std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fixtures/yade-p7e-3-500");
        let network = Network::from_assembly(&crate::io::assembly::Assembly::read(&dir).unwrap());
        let law = ContactLaw::with_ratio(0.8);
        let elements = crate::model::contact::elements(&network, &law);
        let quiet = crate::progress::Silent;
        let plain = solve(&network, &elements, &law, 2, Par::Seq, &quiet);
        let clear = AtomicBool::new(false);
        let kept =
            solve_cancellable(&network, &elements, &law, 2, Par::Seq, &quiet, &clear).unwrap();
        assert_eq!(plain.field, kept.field);
        let set = AtomicBool::new(true);
        for par in [Par::Seq, Par::rayon(2)] {
            assert!(solve_cancellable(&network, &elements, &law, 2, par, &quiet, &set).is_none());
        }
    }

    #[test]
    fn block_factor_matches_the_dense_solve() {
        // kt = 0 on a network above isostaticity (Z = 7.2 > 6), where its shells are regular.
        for (fixture, kt_kn) in [("yade-p7e-3-500", 0.8), ("jammed-poly10-600", 0.0)] {
            let network = crate::test_support::fixture(fixture);
            let law = ContactLaw::with_ratio(kt_kn);
            let dofs = law.active_dofs(network.dimension);
            let nd = dofs.len();
            let contacts = crate::model::contact::elements(&network, &law);
            let system = ShellSystem::new(
                contacts.iter().map(CompactElement::new).collect(),
                contacts.iter().map(|e| (e.p, e.q)),
                network.len(),
                dofs,
            );
            let elements = &system.elements;
            let graph = ShellGraph::new(&network);
            let mut builder = ShellBuilder::new(graph.len());
            let mut shell = Shell::default();
            let mut factor = BlockFactor::default();
            for centre in (0..network.len()).step_by(53) {
                for m in [1, 2, 3, 4] {
                    builder.build_into(&graph, centre, m, &mut shell);
                    let (a, b) = assemble_dense(&shell, elements, dofs);
                    let dense = a.llt(Side::Lower).unwrap().solve(&b);
                    let scale = (0..nd)
                        .flat_map(|r| (0..6).map(move |c| (r, c)))
                        .map(|(r, c)| dense[(r, c)].abs())
                        .fold(0.0, f64::max);
                    let orders = [true, false].into_iter();
                    for (min_degree, kernels) in orders.zip([Kernels::detect(), Kernels::plain()]) {
                        let (x, _) = factor
                            .solve_centre_ordered(&shell, &system, min_degree, kernels)
                            .unwrap();
                        for r in 0..6 {
                            for c in 0..6 {
                                // Rotations at kt = 0 are decoupled with zero solution.
                                let want = if r < nd { dense[(r, c)] } else { 0.0 };
                                // Shell condition numbers stay below 1e4 here: 1e-10 leaves a
                                // margin of 1e2 over rounding of 1e-16 κ.
                                assert!(
                                    (x[(r, c)] - want).abs() <= 1e-10 * scale,
                                    "centre {centre}, m = {m}, kt/kn = {kt_kn}"
                                );
                            }
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn a_singular_shell_is_refused_by_the_block_factor() {
        // c = 1: A = [[1, 1], [1, 1]] ⊗ P has a 6-dimensional null space.
        let (shell, system) = two_node_shell(1.0);
        assert!(
            BlockFactor::default()
                .solve_centre(&shell, &system, Kernels::detect())
                .is_none()
        );
        let (a, _) = assemble_dense(&shell, &system.elements, &[0, 1, 2, 3, 4, 5]);
        assert!(scaled_condition(&a, 6).is_none_or(|k| k > 1e12));
    }
}
