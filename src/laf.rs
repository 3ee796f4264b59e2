//! The local adjustment field (Section 4): equilibrium of each particle's shell with the outer particles
//! following the mean field; the centre's fluctuation, over all centres, is the field `U'*`.

use std::time::Instant;

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::triangular_solve::solve_lower_triangular_in_place;
use faer::sparse::SymbolicSparseColMatRef;
use faer::sparse::linalg::amd;
use faer::{Mat, Par, Side};
use indicatif::{ProgressBar, ProgressStyle};
use nalgebra::{Cholesky, Matrix6};
use rayon::prelude::*;
use serde::Serialize;

use crate::contact::{ContactElement, ContactLaw};
use crate::field::Field;
use crate::network::Network;
use crate::shell::{Shell, ShellBuilder, ShellGraph};

/// Relative eigenvalue threshold below which a shell mode counts as a zero (floppy) mode: far above the
/// ~1e-15 λ_max at which rounding leaves exact zero modes, far below the ~1e-9 λ_max of the softest genuine
/// modes of the stiffness ratios the harness supports (kt/kn ≥ 1e-9).
pub const ZERO_MODE_TOLERANCE: f64 = 1e-11;

/// Smallest Cholesky pivot, relative to the largest diagonal entry, trusted as a regular shell.
const PIVOT_TOLERANCE: f64 = 1e-10;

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

/// One contact's element blocks `[K_pp, K_pq, K_qq]` (Eq. 14) and loads `(F_p, F_q)` (Eq. 22),
/// computed once per contact instead of once per shell that contains it (≈ 2 · inner of them).
/// `K_qp = K_pqᵀ` is not stored: the symmetric conventions LAF accepts have `W = B`, and every shell
/// reads ≈ 7 · inner of these from memory, so their size is the assembly's cost.
struct CachedElement {
    blocks: [Matrix6<f64>; 3],
    load: (Matrix6<f64>, Matrix6<f64>),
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
fn solve_shell(
    elements: &[CachedElement],
    law: &ContactLaw,
    centre: usize,
    m: usize,
    sampled: bool,
    work: &mut Workspace,
) -> CentreSolution {
    work.builder
        .build_into(work.graph, centre, m, &mut work.shell);
    let shell = &work.shell;
    let nd = law.dofs();
    let (centre_field, zero_modes, condition) = match work.factor.solve_centre(shell, elements, nd)
    {
        Some((x, condition)) => (x, None, condition),
        None => {
            // The factorisation met a pivot too small to trust (see `BlockFactor::solve_centre`): the
            // eigen-decomposition path drops the zero modes explicitly.
            let (a, rhs) = assemble_dense(shell, elements, nd);
            let (x, zeros) = pseudo_inverse_solve(&a, &rhs);
            let mut c = Matrix6::zeros();
            for r in 0..nd {
                for col in 0..6 {
                    c[(r, col)] = x[(r, col)];
                }
            }
            (c, Some(zeros), f64::NAN)
        }
    };
    let check = (sampled && shell.inner * nd <= CONDITION_CHECK_LIMIT).then(|| {
        let (a, _) = assemble_dense(shell, elements, nd);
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

/// Largest shell (unknowns) checked by dense eigenvalues: ≈ 20 ms at m = 4 (560); one of m = 6 (2,300)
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
        let block = a.submatrix(k * nd, k * nd, nd, nd).to_owned();
        let llt = block.llt(Side::Lower).ok()?;
        let mut inv = Mat::<f64>::identity(nd, nd);
        solve_lower_triangular_in_place(llt.L(), inv.as_mut(), Par::Seq);
        c_inv.submatrix_mut(k * nd, k * nd, nd, nd).copy_from(&inv);
    }
    let scaled = &c_inv * a * c_inv.transpose();
    let values = scaled.self_adjoint_eigenvalues(Side::Lower).ok()?;
    let (lo, hi) = values.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &v| {
        (lo.min(v), hi.max(v))
    });
    (lo > 0.0).then(|| hi / lo)
}

/// A block (6 × 6 per node) sparse Cholesky factorisation `A = L Lᵀ` of a shell's system, in a
/// fill-reducing node order with the centre eliminated last.
///
/// Only the centre's unknowns are wanted, so the forward elimination suffices: with the centre last,
/// `x_c = L_ccᵀ⁻¹ y_c` where `L y = b`, and no back substitution through the rest of the shell is needed.
/// Working on 6 × 6 blocks of the node graph (≈ 100 nodes at m = 4) instead of scalar dofs keeps the
/// symbolic work (ordering, structure) 36 times smaller than the numeric one.
#[derive(Default)]
struct BlockFactor {
    /// Elimination position → shell node, and its inverse.
    order: Vec<usize>,
    position: Vec<usize>,
    /// Node graph of the inner nodes (both triangles, no diagonal), compressed by column, for AMD.
    graph_ptr: Vec<usize>,
    graph: Vec<usize>,
    /// Column structure of `L` by elimination position: rows `rows[ptr[k]..ptr[k + 1]]`, ascending, all > k.
    ptr: Vec<usize>,
    rows: Vec<usize>,
    /// Symbolic scratch: elimination-tree children lists and a marker.
    child_head: Vec<usize>,
    sibling: Vec<usize>,
    mark: Vec<usize>,
    /// Numeric values: diagonal blocks (then `L_kk`), sub-diagonal blocks, right-hand sides (then `y`).
    diag: Vec<Matrix6<f64>>,
    lower: Vec<Matrix6<f64>>,
    rhs: Vec<Matrix6<f64>>,
    /// Diagonal of the Cholesky factor of each unreduced diagonal block (the block-Jacobi scaling).
    scale: Vec<[f64; 6]>,
    amd_perm: Vec<usize>,
    amd_perm_inv: Vec<usize>,
    /// AMD's workspace and the byte size it was made for.
    amd_stack: Option<(usize, MemBuffer)>,
}

const NONE: usize = usize::MAX;

impl BlockFactor {
    /// Orders the inner nodes: approximate minimum degree on the node graph, then the centre (node 0)
    /// moved last. Moving one node last only removes fill among the others and adds at most one block
    /// row, so the order keeps AMD's quality.
    fn order(&mut self, shell: &Shell) {
        let n = shell.inner;
        self.order.clear();
        self.position.clear();
        self.position.resize(n, NONE);
        // Tiny shells (m ≤ 2) are near-cliques around the centre: ordering them costs more than it saves.
        if n <= 16 {
            self.order.extend((1..n).rev());
            self.order.push(0);
        } else {
            self.build_graph(shell);
            let nnz = self.graph.len();
            let req = amd::order_scratch::<usize>(n, nnz);
            let bytes = req.unaligned_bytes_required();
            if self
                .amd_stack
                .as_ref()
                .is_none_or(|(have, _)| *have < bytes)
            {
                self.amd_stack = Some((bytes, MemBuffer::new(req)));
            }
            let (_, stack) = self.amd_stack.as_mut().expect("allocated above");
            self.amd_perm.resize(n, 0);
            self.amd_perm_inv.resize(n, 0);
            let symbolic =
                SymbolicSparseColMatRef::new_checked(n, n, &self.graph_ptr, None, &self.graph);
            let ok = amd::order(
                &mut self.amd_perm,
                &mut self.amd_perm_inv,
                symbolic,
                amd::Control::default(),
                MemStack::new(stack),
            )
            .is_ok();
            if ok {
                self.order
                    .extend(self.amd_perm.iter().copied().filter(|&v| v != 0));
            } else {
                self.order.extend((1..n).rev());
            }
            self.order.push(0);
        }
        for (k, &v) in self.order.iter().enumerate() {
            self.position[v] = k;
        }
    }

    /// The inner nodes' adjacency, both triangles, sorted and without duplicates (as AMD requires).
    fn build_graph(&mut self, shell: &Shell) {
        let n = shell.inner;
        self.graph_ptr.clear();
        self.graph_ptr.resize(n + 1, 0);
        for &(_, i, j) in &shell.edges {
            if i < n && j < n {
                self.graph_ptr[i + 1] += 1;
                self.graph_ptr[j + 1] += 1;
            }
        }
        for k in 0..n {
            self.graph_ptr[k + 1] += self.graph_ptr[k];
        }
        self.graph.clear();
        self.graph.resize(self.graph_ptr[n], 0);
        self.mark.clear();
        self.mark.extend_from_slice(&self.graph_ptr[..n]);
        for &(_, i, j) in &shell.edges {
            if i < n && j < n {
                self.graph[self.mark[i]] = j;
                self.mark[i] += 1;
                self.graph[self.mark[j]] = i;
                self.mark[j] += 1;
            }
        }
        // Sort and deduplicate each column in place, compacting the storage.
        let mut write = 0;
        let mut start = 0;
        for k in 0..n {
            let end = self.graph_ptr[k + 1];
            self.graph[start..end].sort_unstable();
            let col_start = write;
            for r in start..end {
                let v = self.graph[r];
                if write == col_start || self.graph[write - 1] != v {
                    self.graph[write] = v;
                    write += 1;
                }
            }
            self.graph_ptr[k] = col_start;
            start = end;
        }
        self.graph_ptr[n] = write;
        self.graph.truncate(write);
    }

    /// The structure of `L` in elimination order: the rows of column k are its later neighbours plus the
    /// rows of its elimination-tree children (the fill), found in one pass.
    fn symbolic(&mut self, shell: &Shell) {
        let n = shell.inner;
        self.child_head.clear();
        self.child_head.resize(n, NONE);
        self.sibling.clear();
        self.sibling.resize(n, NONE);
        self.mark.clear();
        self.mark.resize(n, NONE);
        self.ptr.clear();
        self.rows.clear();
        self.ptr.push(0);
        // Later neighbours of each position, from the shell's edges (duplicates removed by the marker).
        self.graph_ptr.clear();
        self.graph_ptr.resize(n + 1, 0);
        for &(_, i, j) in &shell.edges {
            if i < n && j < n {
                let (a, b) = (self.position[i], self.position[j]);
                self.graph_ptr[a.min(b) + 1] += 1;
            }
        }
        for k in 0..n {
            self.graph_ptr[k + 1] += self.graph_ptr[k];
        }
        self.graph.clear();
        self.graph.resize(self.graph_ptr[n], 0);
        self.amd_perm.clear();
        self.amd_perm.extend_from_slice(&self.graph_ptr[..n]);
        for &(_, i, j) in &shell.edges {
            if i < n && j < n {
                let (a, b) = (self.position[i], self.position[j]);
                let (lo, hi) = (a.min(b), a.max(b));
                self.graph[self.amd_perm[lo]] = hi;
                self.amd_perm[lo] += 1;
            }
        }
        for k in 0..n {
            let start = self.rows.len();
            self.mark[k] = k;
            for &r in &self.graph[self.graph_ptr[k]..self.graph_ptr[k + 1]] {
                if self.mark[r] != k {
                    self.mark[r] = k;
                    self.rows.push(r);
                }
            }
            let mut c = self.child_head[k];
            while c != NONE {
                for t in self.ptr[c]..self.ptr[c + 1] {
                    let r = self.rows[t];
                    if self.mark[r] != k {
                        self.mark[r] = k;
                        self.rows.push(r);
                    }
                }
                c = self.sibling[c];
            }
            self.rows[start..].sort_unstable();
            self.ptr.push(self.rows.len());
            // The elimination-tree parent is the first row below the diagonal.
            if let Some(&parent) = self.rows.get(start) {
                self.sibling[k] = self.child_head[parent];
                self.child_head[parent] = k;
            }
        }
    }

    /// Scatters the shell's element blocks and loads into the factor's storage (rows > columns only).
    #[inline(always)]
    fn assemble(&mut self, shell: &Shell, elements: &[CachedElement], nd: usize) {
        let n = shell.inner;
        self.diag.clear();
        self.diag.resize(n, Matrix6::zeros());
        self.rhs.clear();
        self.rhs.resize(n, Matrix6::zeros());
        self.lower.clear();
        self.lower.resize(self.rows.len(), Matrix6::zeros());
        let slot = |row: usize, col: usize| {
            let c = &self.rows[self.ptr[col]..self.ptr[col + 1]];
            self.ptr[col] + c.binary_search(&row).expect("edge in the structure")
        };
        for &(c, i, j) in &shell.edges {
            let e = &elements[c];
            let [kpp, kpq, kqq] = &e.blocks;
            let (fp, fq) = &e.load;
            let (i_in, j_in) = (i < n, j < n);
            if i_in {
                let a = self.position[i];
                add(&mut self.diag[a], kpp);
                add(&mut self.rhs[a], fp);
            }
            if j_in {
                let b = self.position[j];
                add(&mut self.diag[b], kqq);
                add(&mut self.rhs[b], fq);
            }
            if i_in && j_in {
                let (a, b) = (self.position[i], self.position[j]);
                // Block (i, j) is K_pq and block (j, i) is K_qp = K_pqᵀ: keep the one below the diagonal.
                if a > b {
                    let s = slot(a, b);
                    add(&mut self.lower[s], kpq);
                } else {
                    let s = slot(b, a);
                    add_transposed(&mut self.lower[s], kpq);
                }
            }
        }
        if nd == 3 {
            // kt = 0: the rotations carry no stiffness and no load (nᵀN = 0). An identity on their
            // diagonal decouples them with zero solution, exactly as dropping them would.
            let keep = |m: &mut Matrix6<f64>| {
                m.fixed_view_mut::<3, 6>(3, 0).fill(0.0);
                m.fixed_view_mut::<3, 3>(0, 3).fill(0.0);
            };
            for d in self.diag.iter_mut() {
                keep(d);
                d.fixed_view_mut::<3, 3>(3, 3).fill_with_identity();
            }
            self.lower.iter_mut().for_each(keep);
            for b in self.rhs.iter_mut() {
                b.fixed_view_mut::<3, 6>(3, 0).fill(0.0);
            }
        }
    }

    /// The centre's fluctuation (6 dofs × 6 probes) and the shell's condition bound (see
    /// `ShellStats::condition_max`), or `None` when a pivot falls below
    /// `PIVOT_TOLERANCE` of the largest diagonal entry: Cholesky succeeds on a singular PSD matrix whenever
    /// rounding keeps its pivots positive, and a pivot that small would turn rounding noise into a large
    /// spurious displacement.
    fn solve_centre(
        &mut self,
        shell: &Shell,
        elements: &[CachedElement],
        nd: usize,
    ) -> Option<(Matrix6<f64>, f64)> {
        self.order(shell);
        self.symbolic(shell);
        // The numeric work is a few thousand 6 × 6 block products per shell: compiled for the processor's
        // widest vector unit at run time (the default target has only SSE2), it runs ≈ 3× faster.
        pulp::Arch::new().dispatch(Numeric {
            factor: self,
            shell,
            elements,
            nd,
        })
    }

    /// Right-looking block Cholesky with the forward substitution alongside, then the centre's block of
    /// the back substitution (the centre is last, so that block needs nothing else).
    #[inline(always)]
    fn factor_forward(&mut self) -> Option<(Matrix6<f64>, f64)> {
        let n = self.diag.len();
        let max_diag = self
            .diag
            .iter()
            .flat_map(|d| (0..6).map(move |r| d[(r, r)]))
            .fold(0.0, f64::max);
        let tolerance = PIVOT_TOLERANCE * max_diag;
        // With C_k the Cholesky factor of the unreduced block A_kk, C⁻¹ L is the Cholesky factor of the
        // block-Jacobi-scaled matrix C⁻¹ A C⁻ᵀ, so its pivots are (L_kk[r, r] / C_k[r, r])².
        self.scale.clear();
        for d in &self.diag {
            let c = Cholesky::new(*d)?.unpack();
            self.scale.push(std::array::from_fn(|r| c[(r, r)]));
        }
        let mut min_scaled_pivot = f64::INFINITY;
        for k in 0..n {
            let l = Cholesky::new(self.diag[k])?.unpack();
            if (0..6).any(|r| l[(r, r)].powi(2) <= tolerance) {
                return None;
            }
            for r in 0..6 {
                min_scaled_pivot = min_scaled_pivot.min((l[(r, r)] / self.scale[k][r]).powi(2));
            }
            let l_inv_t = l.solve_lower_triangular(&Matrix6::identity())?.transpose();
            self.diag[k] = l;
            let (start, end) = (self.ptr[k], self.ptr[k + 1]);
            // y_k = L_kk⁻¹ b_k, and b_i −= L_ik y_k below.
            let y = l_inv_t.transpose() * self.rhs[k];
            self.rhs[k] = y;
            // Column k's blocks lie before every later column's, so one split gives both borrows.
            let (head, tail) = self.lower.split_at_mut(end);
            let column = &mut head[start..];
            for l_ik in column.iter_mut() {
                let a = *l_ik;
                mul(l_ik, &a, &l_inv_t);
            }
            for (a, l_ik) in column.iter().enumerate() {
                let i = self.rows[start + a];
                sub_mul(&mut self.rhs[i], l_ik, &y);
                sub_mul_transposed(&mut self.diag[i], l_ik, l_ik);
                // Rows below i in column k are rows of column i too (the fill property): walk both.
                let mut t = self.ptr[i];
                let below = self.rows[start + a + 1..end].iter();
                for (&r, l_rk) in below.zip(&column[a + 1..]) {
                    while self.rows[t] != r {
                        t += 1;
                    }
                    sub_mul_transposed(&mut tail[t - end], l_rk, l_ik);
                }
            }
        }
        let c = n - 1;
        let x = self.diag[c]
            .transpose()
            .solve_upper_triangular(&self.rhs[c])?;
        Some((x, 1.0 / min_scaled_pivot))
    }
}

/// The numeric part of a shell solve, as a `pulp` operation: `with_simd` is instantiated and inlined
/// once per instruction set, so the block kernels below are compiled for each.
struct Numeric<'a> {
    factor: &'a mut BlockFactor,
    shell: &'a Shell,
    elements: &'a [CachedElement],
    nd: usize,
}

impl pulp::WithSimd for Numeric<'_> {
    type Output = Option<(Matrix6<f64>, f64)>;

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) -> Self::Output {
        self.factor.assemble(self.shell, self.elements, self.nd);
        self.factor.factor_forward()
    }
}

/// `c += a` for 6 × 6 blocks (inlined into the vectorised caller).
#[inline(always)]
fn add(c: &mut Matrix6<f64>, a: &Matrix6<f64>) {
    let (c, a) = (&mut c.data.0, &a.data.0);
    for j in 0..6 {
        for i in 0..6 {
            c[j][i] += a[j][i];
        }
    }
}

/// `c += aᵀ` for 6 × 6 blocks.
#[inline(always)]
fn add_transposed(c: &mut Matrix6<f64>, a: &Matrix6<f64>) {
    let (c, a) = (&mut c.data.0, &a.data.0);
    for j in 0..6 {
        for i in 0..6 {
            c[j][i] += a[i][j];
        }
    }
}

/// `c = a b` for 6 × 6 blocks (column-major: `x[j][i]` is entry (i, j)).
#[inline(always)]
fn mul(c: &mut Matrix6<f64>, a: &Matrix6<f64>, b: &Matrix6<f64>) {
    let (c, a, b) = (&mut c.data.0, &a.data.0, &b.data.0);
    for j in 0..6 {
        let mut col = [0.0; 6];
        for k in 0..6 {
            for i in 0..6 {
                col[i] += a[k][i] * b[j][k];
            }
        }
        c[j] = col;
    }
}

/// `c −= a b` for 6 × 6 blocks.
#[inline(always)]
fn sub_mul(c: &mut Matrix6<f64>, a: &Matrix6<f64>, b: &Matrix6<f64>) {
    let (c, a, b) = (&mut c.data.0, &a.data.0, &b.data.0);
    for j in 0..6 {
        for k in 0..6 {
            for i in 0..6 {
                c[j][i] -= a[k][i] * b[j][k];
            }
        }
    }
}

/// `c −= a bᵀ` for 6 × 6 blocks.
#[inline(always)]
fn sub_mul_transposed(c: &mut Matrix6<f64>, a: &Matrix6<f64>, b: &Matrix6<f64>) {
    let (c, a, b) = (&mut c.data.0, &a.data.0, &b.data.0);
    for j in 0..6 {
        for k in 0..6 {
            for i in 0..6 {
                c[j][i] -= a[k][i] * b[k][j];
            }
        }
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
        .map(|e| {
            let [kpp, kpq, _, kqq] = e.blocks();
            CachedElement {
                blocks: [kpp, kpq, kqq],
                load: e.mean_forces(),
            }
        })
        .collect();
    let graph = ShellGraph::new(network);
    // Neighbouring centres share most of their shells' contacts: visiting centres in space-filling-curve
    // order keeps those contacts' cached elements in the processor caches from one shell to the next,
    // whatever order the particles come in.
    let offset = centres.start;
    let stride = centres.len().div_ceil(CONDITION_CHECKS).max(1);
    let sampled = |p: usize| (p - offset).is_multiple_of(stride);
    let visit = morton_order(network, centres);
    let mut solutions: Vec<(usize, CentreSolution)> = visit
        .into_par_iter()
        .map_init(
            || Workspace::new(&graph),
            |work, p| {
                let s = solve_shell(&cached, law, p, m, sampled(p), work);
                bar.inc(1);
                (p, s)
            },
        )
        .collect();
    solutions.sort_unstable_by_key(|&(p, _)| p);
    debug_assert!(
        solutions
            .iter()
            .enumerate()
            .all(|(k, &(p, _))| p == offset + k)
    );
    let solutions: Vec<CentreSolution> = solutions.into_iter().map(|(_, s)| s).collect();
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
        condition_max: solutions
            .iter()
            .map(|s| s.condition)
            .filter(|c| !c.is_nan())
            .fold(0.0, f64::max),
        condition_checks: solutions.iter().filter_map(|s| s.check.clone()).collect(),
    };
    LafSolution {
        m,
        field: solutions.into_iter().map(|s| s.centre).collect(),
        stats,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::linalg::solvers::Solve;

    /// A two-node shell with `A = [[1, c], [c, 1]] ⊗ P`: block-Jacobi scaling turns it into
    /// `[[I, cI], [cI, I]]`, with eigenvalues `1 ± c` whatever the SPD block `P`, so `κ = (1 + c)/(1 − c)`;
    /// eliminating node 1 first leaves the scaled pivots 1 and `1 − c²` at the centre.
    fn two_node_shell(c: f64) -> (Shell, Vec<CachedElement>) {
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
        let element = CachedElement {
            blocks: [p, p * c, p],
            load: (load, -load * 0.5),
        };
        (shell, vec![element])
    }

    #[test]
    fn condition_of_a_matrix_with_known_spectrum() {
        let c = 0.8;
        let (shell, elements) = two_node_shell(c);
        let (a, b) = assemble_dense(&shell, &elements, 6);
        let exact = scaled_condition(&a, 6).unwrap();
        assert!(
            (exact / ((1.0 + c) / (1.0 - c)) - 1.0).abs() < 1e-10,
            "{exact}"
        );
        let (x, bound) = BlockFactor::default()
            .solve_centre(&shell, &elements, 6)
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

    #[test]
    fn a_singular_shell_is_refused_by_the_block_factor() {
        // c = 1: A = [[1, 1], [1, 1]] ⊗ P has a 6-dimensional null space.
        let (shell, elements) = two_node_shell(1.0);
        assert!(
            BlockFactor::default()
                .solve_centre(&shell, &elements, 6)
                .is_none()
        );
        let (a, _) = assemble_dense(&shell, &elements, 6);
        assert!(scaled_condition(&a, 6).is_none_or(|k| k > 1e12));
    }
}
