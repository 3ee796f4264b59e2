//! The block sparse Cholesky factorisation of one shell's system (Eq. 22 restricted to the shell),
//! eliminating the centre last so that its fluctuation needs only the forward substitution.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::sparse::SymbolicSparseColMatRef;
use faer::sparse::linalg::amd;
use nalgebra::{Matrix3, Matrix3x6, Matrix6};

use crate::estimate::cpu::Avx2Fma;
use crate::estimate::shell::Shell;
use crate::model::contact::ContactElement;

/// Smallest Cholesky pivot, relative to the largest diagonal entry, trusted as a regular shell.
pub(crate) const PIVOT_TOLERANCE: f64 = 1e-10;

/// One contact's element blocks `[K_pp, K_pq, K_qq]` (Eq. 14) and loads `(F_p, F_q)` (Eq. 22).
/// `K_qp = K_pqᵀ` is not kept: the symmetric conventions LAF accepts have `W = B`.
#[derive(Clone)]
pub(crate) struct ElementBlocks {
    pub(crate) blocks: [Matrix6<f64>; 3],
    pub(crate) load: (Matrix6<f64>, Matrix6<f64>),
}

/// One contact's blocks as their distinct 3 × 3 parts: with `B_p = [−I N_p]`, `B_q = [I N_q]`
/// (Eq. 13), `S` symmetric (Eq. 7) and `T = S N`, the blocks are `K_pp = [S −T_p; −T_pᵀ N_pᵀT_p]`,
/// `K_pq = [−S −T_q; T_pᵀ N_pᵀT_q]`, `K_qq = [S T_q; T_qᵀ N_qᵀT_q]` and the loads `F_p = [SΔ̄; −N_pᵀSΔ̄]`,
/// `F_q = [−SΔ̄; −N_qᵀSΔ̄]`: 864 bytes instead of 1,440. Every shell reads ≈ 3.5 · inner contacts
/// (≈ 1,100 at m = 6) from a table far larger than the caches, so its size is the assembly's cost.
pub(crate) struct CompactElement {
    // The coupling's parts first: they are all the shell assembly reads (see `ShellSystem`).
    s: Matrix3<f64>,
    tp: Matrix3<f64>,
    tq: Matrix3<f64>,
    upq: Matrix3<f64>,
    upp: Matrix3<f64>,
    uqq: Matrix3<f64>,
    s_mean: Matrix3x6<f64>,
    lp: Matrix3x6<f64>,
    lq: Matrix3x6<f64>,
}

impl CompactElement {
    /// The compact form of a symmetric-convention element (`W = B`, translation parts `∓I`): the
    /// only ones LAF is run with (`predict` refuses YADE's convention for shells).
    pub(crate) fn new(e: &ContactElement) -> Self {
        debug_assert!(e.is_symmetric());
        let (np, nq) = e
            .rotation_parts()
            .expect("shells are solved under a symmetric convention");
        let (tp, tq) = (e.s * np, e.s * nq);
        let s_mean = e.s * e.mean();
        Self {
            s: e.s,
            tp,
            tq,
            upq: np.transpose() * tq,
            upp: np.transpose() * tp,
            uqq: nq.transpose() * tq,
            s_mean,
            lp: -(np.transpose() * s_mean),
            lq: -(nq.transpose() * s_mean),
        }
    }
}

/// A contact's contribution to a shell's system, however it is stored.
pub(crate) trait Element: Sync {
    /// The element's blocks and loads written out.
    fn blocks(&self) -> ElementBlocks;

    /// Adds the diagonal block and the load of end p (`q_end` false) or q into `k` and `f`.
    #[inline(always)]
    fn add_end(&self, q_end: bool, k: &mut Matrix6<f64>, f: &mut Matrix6<f64>) {
        let e = self.blocks();
        let (block, load) = if q_end {
            (&e.blocks[2], &e.load.1)
        } else {
            (&e.blocks[0], &e.load.0)
        };
        *k += block;
        *f += load;
    }

    /// Adds `K_pq` (or `K_pqᵀ = K_qp` when `transposed`) into `k`.
    #[inline(always)]
    fn add_coupling(&self, transposed: bool, k: &mut Matrix6<f64>) {
        let e = self.blocks();
        if transposed {
            *k += e.blocks[1].transpose();
        } else {
            *k += e.blocks[1];
        }
    }
}

impl Element for ElementBlocks {
    #[inline(always)]
    fn blocks(&self) -> ElementBlocks {
        self.clone()
    }
}

impl Element for CompactElement {
    fn blocks(&self) -> ElementBlocks {
        let mut e = ElementBlocks {
            blocks: [Matrix6::zeros(); 3],
            load: (Matrix6::zeros(), Matrix6::zeros()),
        };
        let [kpp, kpq, kqq] = &mut e.blocks;
        self.add_end(false, kpp, &mut e.load.0);
        self.add_end(true, kqq, &mut e.load.1);
        self.add_coupling(false, kpq);
        e
    }

    /// Straight from the 3 × 3 parts into the factor's blocks: writing the 6 × 6 blocks out first
    /// would cost a second pass over 1,440 bytes per contact.
    #[inline(always)]
    fn add_end(&self, q_end: bool, k: &mut Matrix6<f64>, f: &mut Matrix6<f64>) {
        if q_end {
            add_quadrants(k, self.s, self.tq, self.tq.transpose(), self.uqq);
            add_halves(f, -self.s_mean, self.lq);
        } else {
            add_quadrants(k, self.s, -self.tp, -self.tp.transpose(), self.upp);
            add_halves(f, self.s_mean, self.lp);
        }
    }

    #[inline(always)]
    fn add_coupling(&self, transposed: bool, k: &mut Matrix6<f64>) {
        if transposed {
            add_quadrants(
                k,
                -self.s,
                self.tp,
                -self.tq.transpose(),
                self.upq.transpose(),
            );
        } else {
            add_quadrants(k, -self.s, -self.tq, self.tp.transpose(), self.upq);
        }
    }
}

/// `k += [tl tr; bl br]` for a 6 × 6 block of 3 × 3 quadrants.
#[inline(always)]
fn add_quadrants(
    k: &mut Matrix6<f64>,
    tl: Matrix3<f64>,
    tr: Matrix3<f64>,
    bl: Matrix3<f64>,
    br: Matrix3<f64>,
) {
    let k = &mut k.data.0;
    for j in 0..3 {
        for i in 0..3 {
            k[j][i] += tl.data.0[j][i];
            k[j][i + 3] += bl.data.0[j][i];
            k[j + 3][i] += tr.data.0[j][i];
            k[j + 3][i + 3] += br.data.0[j][i];
        }
    }
}

/// `f += [top; bottom]` for a 6 × 6 block of 3 × 6 halves.
#[inline(always)]
fn add_halves(f: &mut Matrix6<f64>, top: Matrix3x6<f64>, bottom: Matrix3x6<f64>) {
    let columns = top.data.0.iter().zip(&bottom.data.0);
    for (column, (t, b)) in f.data.0.iter_mut().zip(columns) {
        for i in 0..3 {
            column[i] += t[i];
            column[i + 3] += b[i];
        }
    }
}

/// What a shell's system is assembled from: per contact its element, and per particle the sum of its
/// contacts' diagonal blocks and loads. That sum is the same in every shell in which the particle is inner
/// (an inner node's neighbours are at most one layer further out, so all its contacts are in the shell),
/// so it is made once here rather than once per shell (≈ 320 shells at m = 6); a shell then reads only
/// the couplings of its inner–inner contacts.
pub(crate) struct ShellSystem<E> {
    pub(crate) elements: Vec<E>,
    /// Free unknowns per node: 6, or 3 at kt = 0, 3 or 2 in 2D (see `new`).
    pub(crate) nd: usize,
    /// Which of the six generalised dofs they are (`ContactLaw::active_dofs`).
    pub(crate) dofs: &'static [usize],
    /// The other dofs: they carry no stiffness and are decoupled.
    inactive: [bool; 6],
    diag: Vec<Matrix6<f64>>,
    load: Vec<Matrix6<f64>>,
    /// The diagonal of the Cholesky factor of each particle's diagonal block, the block-Jacobi scaling of
    /// `ShellStats::condition_max` (`None` if that block is singular).
    scale: Vec<Option<[f64; 6]>>,
}

impl<E: Element> ShellSystem<E> {
    /// The system of `elements`, contact k joining particles `ends[k] = (p, q)` of `particles`, with
    /// the free unknowns `dofs` per node.
    pub(crate) fn new(
        elements: Vec<E>,
        ends: impl IntoIterator<Item = (usize, usize)>,
        particles: usize,
        dofs: &'static [usize],
    ) -> Self {
        let inactive: [bool; 6] = std::array::from_fn(|k| !dofs.contains(&k));
        let mut diag = vec![Matrix6::zeros(); particles];
        let mut load = vec![Matrix6::zeros(); particles];
        for (e, (p, q)) in elements.iter().zip(ends) {
            e.add_end(false, &mut diag[p], &mut load[p]);
            e.add_end(true, &mut diag[q], &mut load[q]);
        }
        if inactive.contains(&true) {
            // kt = 0: the rotations carry no stiffness and no load (nᵀN = 0); in 2D neither do the
            // out-of-plane dofs (`ContactElement::planar`). An identity on their diagonal decouples them
            // with zero solution, exactly as dropping them would.
            for d in diag.iter_mut() {
                decouple(d, &inactive);
                for k in (0..6).filter(|&k| inactive[k]) {
                    d[(k, k)] = 1.0;
                }
            }
            for f in load.iter_mut() {
                for k in (0..6).filter(|&k| inactive[k]) {
                    f.row_mut(k).fill(0.0);
                }
            }
        }
        let scale = diag
            .iter()
            .map(|d| cholesky6(d).map(|c| std::array::from_fn(|r| c[(r, r)])))
            .collect();
        Self {
            elements,
            nd: dofs.len(),
            dofs,
            inactive,
            diag,
            load,
            scale,
        }
    }
}

/// Zeroes the rows and columns of a block's inactive dofs (their coupling to the others).
fn decouple(m: &mut Matrix6<f64>, inactive: &[bool; 6]) {
    for k in (0..6).filter(|&k| inactive[k]) {
        m.row_mut(k).fill(0.0);
        m.column_mut(k).fill(0.0);
    }
}

/// A block (6 × 6 per node) sparse Cholesky factorisation `A = L Lᵀ` of a shell's system, in a
/// fill-reducing node order with the centre eliminated last.
///
/// Only the centre's unknowns are wanted, so the forward elimination suffices: with the centre last,
/// `x_c = L_ccᵀ⁻¹ y_c` where `L y = b`, and no back substitution through the rest of the shell is needed.
/// Working on 6 × 6 blocks of the node graph (≈ 100 nodes at m = 4) instead of scalar dofs keeps the
/// symbolic work (ordering, structure) 36 times smaller than the numeric one.
///
/// Shells of up to `MIN_DEGREE_WORDS` · 64 nodes are ordered by an exact minimum degree on bit sets,
/// which also yields the structure of `L`: at m = 6 (≈ 320 nodes) it takes half the time of faer's AMD
/// plus the symbolic pass, for 4 % more block products (88.2 against 84.6 million over the 1,963 shells
/// of `yade-p7e-3-2000`).
/// Larger shells use AMD, whose quotient graph does not grow as the square of the shell.
#[derive(Default)]
pub(crate) struct BlockFactor {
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
    /// Minimum degree: the elimination graph's bit sets and the current degrees.
    bits: Vec<u64>,
    degree: Vec<usize>,
    bucket_head: Vec<usize>,
    bucket_next: Vec<usize>,
    bucket_prev: Vec<usize>,
}

/// Largest shell (in 64-node words, so 1,024 nodes) ordered by the bit-set minimum degree.
const MIN_DEGREE_WORDS: usize = 16;

const NONE: usize = usize::MAX;

impl BlockFactor {
    /// Exact minimum degree on the node graph with the centre (node 0) held back to be last, the
    /// elimination graph kept as one bit set per node; also yields the structure of `L` (a node's
    /// neighbours when it is eliminated are its column's rows), so `symbolic` is not needed.
    fn order_min_degree(&mut self, shell: &Shell) {
        // The word count as a constant lets every bit-set loop unroll; a few sizes cover the shells.
        match shell.inner.div_ceil(64) {
            0..=1 => self.order_min_degree_in::<1>(shell),
            2 => self.order_min_degree_in::<2>(shell),
            3 => self.order_min_degree_in::<3>(shell),
            4 => self.order_min_degree_in::<4>(shell),
            5 => self.order_min_degree_in::<5>(shell),
            6 => self.order_min_degree_in::<6>(shell),
            7..=8 => self.order_min_degree_in::<8>(shell),
            9..=12 => self.order_min_degree_in::<12>(shell),
            _ => self.order_min_degree_in::<MIN_DEGREE_WORDS>(shell),
        }
    }

    /// `order_min_degree` with bit sets of `W` ≥ ⌈inner / 64⌉ words.
    fn order_min_degree_in<const W: usize>(&mut self, shell: &Shell) {
        let n = shell.inner;
        let words = W;
        debug_assert!(n.div_ceil(64) <= W);
        let bits = &mut self.bits;
        bits.clear();
        bits.resize(n * words, 0);
        for &(_, i, j) in &shell.edges {
            if i < n && j < n && i != j {
                bits[i * words + j / 64] |= 1 << (j % 64);
                bits[j * words + i / 64] |= 1 << (i % 64);
            }
        }
        self.degree.clear();
        self.degree.extend((0..n).map(|v| {
            bits[v * words..(v + 1) * words]
                .iter()
                .map(|w| w.count_ones() as usize)
                .sum::<usize>()
        }));
        self.order.clear();
        self.position.clear();
        self.position.resize(n, NONE);
        // Column structure by node id until the positions are known.
        self.ptr.clear();
        self.rows.clear();
        self.ptr.push(0);
        let mut row_v = [0u64; W];
        // Nodes bucketed by degree in doubly linked lists, the centre left out.
        let (head, next, prev) = (
            &mut self.bucket_head,
            &mut self.bucket_next,
            &mut self.bucket_prev,
        );
        head.clear();
        head.resize(n, NONE);
        next.clear();
        next.resize(n, NONE);
        prev.clear();
        prev.resize(n, NONE);
        let insert =
            |head: &mut [usize], next: &mut [usize], prev: &mut [usize], u: usize, d: usize| {
                next[u] = head[d];
                prev[u] = NONE;
                if head[d] != NONE {
                    prev[head[d]] = u;
                }
                head[d] = u;
            };
        let remove =
            |head: &mut [usize], next: &mut [usize], prev: &mut [usize], u: usize, d: usize| {
                if prev[u] == NONE {
                    head[d] = next[u];
                } else {
                    next[prev[u]] = next[u];
                }
                if next[u] != NONE {
                    prev[next[u]] = prev[u];
                }
            };
        for u in 1..n {
            insert(head, next, prev, u, self.degree[u]);
        }
        let mut min_d = 0;
        for _ in 1..n {
            while head[min_d] == NONE {
                min_d += 1;
            }
            let v = head[min_d];
            remove(head, next, prev, v, min_d);
            self.position[v] = self.order.len();
            self.order.push(v);
            row_v[..words].copy_from_slice(&bits[v * words..(v + 1) * words]);
            for (w, &word) in row_v[..words].iter().enumerate() {
                let mut word = word;
                while word != 0 {
                    let u = w * 64 + word.trailing_zeros() as usize;
                    word &= word - 1;
                    self.rows.push(u);
                    let row_u = &mut bits[u * words..(u + 1) * words];
                    for (a, b) in row_u.iter_mut().zip(&row_v[..words]) {
                        *a |= b;
                    }
                    row_u[u / 64] &= !(1 << (u % 64));
                    row_u[v / 64] &= !(1 << (v % 64));
                    let d = row_u.iter().map(|w| w.count_ones() as usize).sum();
                    if u != 0 {
                        remove(head, next, prev, u, self.degree[u]);
                        insert(head, next, prev, u, d);
                        min_d = min_d.min(d);
                    }
                    self.degree[u] = d;
                }
            }
            self.ptr.push(self.rows.len());
        }
        self.position[0] = self.order.len();
        self.order.push(0);
        self.ptr.push(self.rows.len());
        for k in 0..n {
            let column = &mut self.rows[self.ptr[k]..self.ptr[k + 1]];
            for r in column.iter_mut() {
                *r = self.position[*r];
            }
            column.sort_unstable();
        }
    }

    /// Orders the inner nodes for `symbolic`: approximate minimum degree on the node graph, then the
    /// centre (node 0) moved last. Moving one node last only removes fill among the others and adds at most one block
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
    fn assemble<E: Element>(&mut self, shell: &Shell, system: &ShellSystem<E>) -> Option<()> {
        let n = shell.inner;
        self.diag.clear();
        self.diag.resize(n, Matrix6::zeros());
        self.rhs.clear();
        self.rhs.resize(n, Matrix6::zeros());
        self.lower.clear();
        self.lower.resize(self.rows.len(), Matrix6::zeros());
        self.scale.clear();
        self.scale.resize(n, [0.0; 6]);
        for (k, &(particle, _)) in shell.nodes[..n].iter().enumerate() {
            let a = self.position[k];
            self.diag[a] = system.diag[particle];
            self.rhs[a] = system.load[particle];
            self.scale[a] = system.scale[particle]?;
        }
        let slot = |row: usize, col: usize| {
            let c = &self.rows[self.ptr[col]..self.ptr[col + 1]];
            self.ptr[col] + c.binary_search(&row).expect("edge in the structure")
        };
        for &(c, i, j) in &shell.edges {
            if i < n && j < n {
                let e = &system.elements[c];
                let (a, b) = (self.position[i], self.position[j]);
                // Block (i, j) is K_pq and block (j, i) is K_qp = K_pqᵀ: keep the one below the diagonal.
                if a > b {
                    let s = slot(a, b);
                    e.add_coupling(false, &mut self.lower[s]);
                } else {
                    let s = slot(b, a);
                    e.add_coupling(true, &mut self.lower[s]);
                }
            }
        }
        if system.inactive.contains(&true) {
            self.lower
                .iter_mut()
                .for_each(|b| decouple(b, &system.inactive));
        }
        Some(())
    }

    /// The centre's fluctuation (6 dofs × 6 probes) and the shell's condition bound (see
    /// `ShellStats::condition_max`), or `None` when a pivot falls below
    /// `PIVOT_TOLERANCE` of the largest diagonal entry: Cholesky succeeds on a singular PSD matrix whenever
    /// rounding keeps its pivots positive, and a pivot that small would turn rounding noise into a large
    /// spurious displacement.
    pub(crate) fn solve_centre<E: Element>(
        &mut self,
        shell: &Shell,
        system: &ShellSystem<E>,
        kernels: Kernels,
    ) -> Option<(Matrix6<f64>, f64)> {
        let min_degree = shell.inner > 16 && shell.inner.div_ceil(64) <= MIN_DEGREE_WORDS;
        self.solve_centre_ordered(shell, system, min_degree, kernels)
    }

    /// `solve_centre` with the ordering chosen: bit-set minimum degree, or AMD then the symbolic pass.
    pub(crate) fn solve_centre_ordered<E: Element>(
        &mut self,
        shell: &Shell,
        system: &ShellSystem<E>,
        min_degree: bool,
        kernels: Kernels,
    ) -> Option<(Matrix6<f64>, f64)> {
        if min_degree {
            self.order_min_degree(shell);
        } else {
            self.order(shell);
            self.symbolic(shell);
        }
        // The numeric work is tens of thousands of 6 × 6 block products per shell: compiled for AVX2
        // and FMA when the processor has them (the default target has only SSE2), it runs faster
        // (measured: reports/bench/README.md, "Kernel numbers").
        #[cfg(target_arch = "x86_64")]
        if let Some(token) = kernels.avx2 {
            // SAFETY: `numeric_avx2` needs AVX2 and FMA; the token exists only where runtime detection
            // found both (`Avx2Fma::detect`).
            return unsafe { self.numeric_avx2(shell, system, token) };
        }
        self.numeric(shell, system, Plain)
    }

    /// `numeric` compiled for AVX2 and FMA, with the hand-scheduled block update.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn numeric_avx2<E: Element>(
        &mut self,
        shell: &Shell,
        system: &ShellSystem<E>,
        token: Avx2Fma,
    ) -> Option<(Matrix6<f64>, f64)> {
        self.numeric(shell, system, token)
    }

    /// Assembly, factorisation and the centre's solution with the block kernels of `K`.
    #[inline(always)]
    fn numeric<K: Kernel, E: Element>(
        &mut self,
        shell: &Shell,
        system: &ShellSystem<E>,
        kernel: K,
    ) -> Option<(Matrix6<f64>, f64)> {
        self.assemble(shell, system)?;
        self.factor_forward(kernel)
    }

    /// The smallest pivot accepted: [`PIVOT_TOLERANCE`] of the largest diagonal entry.
    fn pivot_tolerance(&self) -> f64 {
        let max_diag = self
            .diag
            .iter()
            .flat_map(|d| (0..6).map(move |r| d[(r, r)]))
            .fold(0.0, f64::max);
        PIVOT_TOLERANCE * max_diag
    }

    /// Block Cholesky with the forward substitution alongside, then the centre's block of the back
    /// substitution (the centre is last, so that block needs nothing else).
    ///
    /// The columns are taken a supernode at a time: a run `f..=l` of columns in which each column's rows
    /// are the next column and that column's rows. Inside it the elimination is left-looking (a block
    /// gathers the updates of the run's earlier columns), and the run's updates of the rest of the matrix
    /// are applied together, so a target block is read and written once per run instead of once per
    /// column; at m = 6 that is 3.4 times fewer (15 against 50 thousand per shell on `yade-p7e-3-2000`),
    /// and the last run alone (≈ 45 columns, a dense clique) carries ≈ 40 % of the products. Every target
    /// entry still receives the same fused multiply-adds in the same order (column by column, ascending,
    /// as in `factor_forward_by_columns`), so the results are the same bit for bit.
    #[inline(always)]
    fn factor_forward<K: Kernel>(&mut self, kernel: K) -> Option<(Matrix6<f64>, f64)> {
        let n = self.diag.len();
        let tolerance = self.pivot_tolerance();
        // With C_k the Cholesky factor of the unreduced block A_kk (`scale` holds its diagonal), C⁻¹ L is
        // the Cholesky factor of the block-Jacobi-scaled matrix C⁻¹ A C⁻ᵀ, so its pivots are
        // (L_kk[r, r] / C_k[r, r])².
        let mut min_scaled_pivot = f64::INFINITY;
        let mut f = 0;
        while f < n {
            let mut l = f;
            while l + 1 < n && self.continues(l) {
                l += 1;
            }
            for i in f..=l {
                self.gather(f, i, kernel);
                let pivot = self.eliminate(i, tolerance, kernel)?;
                min_scaled_pivot = min_scaled_pivot.min(pivot);
            }
            self.scatter(f, l, kernel);
            f = l + 1;
        }
        let c = n - 1;
        let x = self.diag[c]
            .transpose()
            .solve_upper_triangular(&self.rhs[c])?;
        Some((x, 1.0 / min_scaled_pivot))
    }

    /// Whether column `k + 1` joins column `k`'s supernode: `k`'s rows are `k + 1` and `k + 1`'s rows.
    #[inline(always)]
    fn continues(&self, k: usize) -> bool {
        let a = &self.rows[self.ptr[k]..self.ptr[k + 1]];
        let b = &self.rows[self.ptr[k + 1]..self.ptr[k + 2]];
        a.len() == b.len() + 1 && a[0] == k + 1 && a[1..] == *b
    }

    /// Applies to column `i` (its diagonal block, right-hand side and blocks) the updates of the columns
    /// `f..i` of its supernode. In column `s` of the supernode, row `i` is at index `i − s − 1` and the
    /// `q`-th row of column `i` at `i − s + q` (column `s`'s rows are `s + 1..=i` and then column `i`'s).
    #[inline(always)]
    fn gather<K: Kernel>(&mut self, f: usize, i: usize, kernel: K) {
        if i == f {
            return;
        }
        let ptr = &self.ptr;
        let (done, rest) = self.lower.split_at_mut(ptr[i]);
        let at = |s: usize, index: usize| &done[ptr[s] + index];
        let row_i = |s: usize| at(s, i - s - 1);
        kernel.block_fma_sum::<true, true>(&mut self.diag[i], (f..i).map(|s| (row_i(s), row_i(s))));
        let (y, rhs) = self.rhs.split_at_mut(i);
        kernel.block_fma_sum::<true, false>(&mut rhs[0], (f..i).map(|s| (row_i(s), &y[s])));
        for (q, target) in rest[..ptr[i + 1] - ptr[i]].iter_mut().enumerate() {
            kernel
                .block_fma_sum::<true, true>(target, (f..i).map(|s| (at(s, i - s + q), row_i(s))));
        }
    }

    /// Factors column `i` once all its updates are in: `L_ii`, `y_i = L_ii⁻¹ b_i` and `L_ri = A_ri L_ii⁻ᵀ`.
    /// Returns the column's smallest scaled pivot, or `None` below the pivot tolerance.
    #[inline(always)]
    fn eliminate<K: Kernel>(&mut self, i: usize, tolerance: f64, kernel: K) -> Option<f64> {
        let l = cholesky6(&self.diag[i])?;
        if (0..6).any(|r| l[(r, r)].powi(2) <= tolerance) {
            return None;
        }
        let pivot = (0..6)
            .map(|r| (l[(r, r)] / self.scale[i][r]).powi(2))
            .fold(f64::INFINITY, f64::min);
        let l_inv = inverse_lower6(&l);
        let l_inv_t = l_inv.transpose();
        self.diag[i] = l;
        let mut y = Matrix6::zeros();
        kernel.block_fma::<false, false>(&mut y, &l_inv, &self.rhs[i]);
        self.rhs[i] = y;
        for l_ri in &mut self.lower[self.ptr[i]..self.ptr[i + 1]] {
            let a = *l_ri;
            *l_ri = Matrix6::zeros();
            kernel.block_fma::<false, false>(l_ri, &a, &l_inv_t);
        }
        Some(pivot)
    }

    /// Applies the updates of the factored supernode `f..=l` to the rows below it (the rows `R` of column
    /// `l`, which every column `s` of the supernode holds from index `l − s` on), each target block once.
    #[inline(always)]
    fn scatter<K: Kernel>(&mut self, f: usize, l: usize, kernel: K) {
        let ptr = &self.ptr;
        let end = ptr[l + 1];
        let below = &self.rows[ptr[l]..end];
        // Every source is in a column ≤ l, every target in a later one.
        let (head, tail) = self.lower.split_at_mut(end);
        let at = |s: usize, a: usize| &head[ptr[s] + (l - s) + a];
        let (y, rhs) = self.rhs.split_at_mut(l + 1);
        for (a, &i) in below.iter().enumerate() {
            let i_rhs = &mut rhs[i - l - 1];
            kernel.block_fma_sum::<true, false>(i_rhs, (f..=l).map(|s| (at(s, a), &y[s])));
            kernel.block_fma_sum::<true, true>(
                &mut self.diag[i],
                (f..=l).map(|s| (at(s, a), at(s, a))),
            );
            // Rows below i in column l are rows of column i too (the fill property): walk both.
            let mut t = ptr[i];
            for (b, &r) in below.iter().enumerate().skip(a + 1) {
                while self.rows[t] != r {
                    t += 1;
                }
                let target = &mut tail[t - end];
                kernel.block_fma_sum::<true, true>(target, (f..=l).map(|s| (at(s, b), at(s, a))));
            }
        }
    }

    /// The column-by-column right-looking elimination that `factor_forward` regroups: the reference its
    /// results are compared with bit for bit.
    #[cfg(test)]
    fn factor_forward_by_columns<K: Kernel>(&mut self, kernel: K) -> Option<(Matrix6<f64>, f64)> {
        let n = self.diag.len();
        let tolerance = self.pivot_tolerance();
        // With C_k the Cholesky factor of the unreduced block A_kk (`scale` holds its diagonal), C⁻¹ L is
        // the Cholesky factor of the block-Jacobi-scaled matrix C⁻¹ A C⁻ᵀ, so its pivots are
        // (L_kk[r, r] / C_k[r, r])².
        let mut min_scaled_pivot = f64::INFINITY;
        for k in 0..n {
            let l = cholesky6(&self.diag[k])?;
            if (0..6).any(|r| l[(r, r)].powi(2) <= tolerance) {
                return None;
            }
            for r in 0..6 {
                min_scaled_pivot = min_scaled_pivot.min((l[(r, r)] / self.scale[k][r]).powi(2));
            }
            let l_inv = inverse_lower6(&l);
            let l_inv_t = l_inv.transpose();
            self.diag[k] = l;
            let (start, end) = (self.ptr[k], self.ptr[k + 1]);
            // y_k = L_kk⁻¹ b_k, and b_i −= L_ik y_k below.
            let mut y = Matrix6::zeros();
            kernel.block_fma::<false, false>(&mut y, &l_inv, &self.rhs[k]);
            self.rhs[k] = y;
            // Column k's blocks lie before every later column's, so one split gives both borrows.
            let (head, tail) = self.lower.split_at_mut(end);
            let column = &mut head[start..];
            for l_ik in column.iter_mut() {
                let a = *l_ik;
                *l_ik = Matrix6::zeros();
                kernel.block_fma::<false, false>(l_ik, &a, &l_inv_t);
            }
            for (a, l_ik) in column.iter().enumerate() {
                let i = self.rows[start + a];
                kernel.block_fma::<true, false>(&mut self.rhs[i], l_ik, &y);
                kernel.block_fma::<true, true>(&mut self.diag[i], l_ik, l_ik);
                // Rows below i in column k are rows of column i too (the fill property): walk both.
                let mut t = self.ptr[i];
                let below = self.rows[start + a + 1..end].iter();
                for (&r, l_rk) in below.zip(&column[a + 1..]) {
                    while self.rows[t] != r {
                        t += 1;
                    }
                    kernel.block_fma::<true, true>(&mut tail[t - end], l_rk, l_ik);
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

/// The block kernels a shell solve may use: the AVX2/FMA ones when their token was found. Detected once
/// per LAF solve and passed to every shell.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Kernels {
    avx2: Option<Avx2Fma>,
}

impl Kernels {
    /// The fastest kernels this processor runs.
    pub(crate) fn detect() -> Self {
        Self {
            avx2: Avx2Fma::detect(),
        }
    }

    /// The plain kernels only (same results bit for bit).
    #[cfg(test)]
    pub(crate) fn plain() -> Self {
        Self { avx2: None }
    }
}

/// `c ∓= a op(b)` for 6 × 6 blocks (`−` when `NEGATE`, `op(b) = bᵀ` when `TRANSPOSE`): the products
/// that are all of a shell's numeric work. Entry by entry, the fused multiply-adds run over `k` in order
/// from `c`'s value, whichever kernel does them, so every kernel gives the same bits.
pub(crate) trait Kernel: Copy {
    /// `c ∓= a op(b)`.
    fn block_fma<const NEGATE: bool, const TRANSPOSE: bool>(
        self,
        c: &mut Matrix6<f64>,
        a: &Matrix6<f64>,
        b: &Matrix6<f64>,
    );

    /// `c ∓= Σ a_t op(b_t)` over the `terms` in order: `block_fma` term after term, which a kernel may do
    /// with `c` held in registers throughout (the same operations, so the same bits).
    #[inline(always)]
    fn block_fma_sum<'a, const NEGATE: bool, const TRANSPOSE: bool>(
        self,
        c: &mut Matrix6<f64>,
        terms: impl Iterator<Item = (&'a Matrix6<f64>, &'a Matrix6<f64>)>,
    ) {
        for (a, b) in terms {
            self.block_fma::<NEGATE, TRANSPOSE>(c, a, b);
        }
    }
}

/// The portable kernel (whatever the compiler makes of the loop for the target).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Plain;

impl Kernel for Plain {
    #[inline(always)]
    fn block_fma<const NEGATE: bool, const TRANSPOSE: bool>(
        self,
        c: &mut Matrix6<f64>,
        a: &Matrix6<f64>,
        b: &Matrix6<f64>,
    ) {
        block_fma_plain::<NEGATE, TRANSPOSE>(c, a, b);
    }
}

#[cfg(target_arch = "x86_64")]
impl Kernel for Avx2Fma {
    #[inline(always)]
    fn block_fma<const NEGATE: bool, const TRANSPOSE: bool>(
        self,
        c: &mut Matrix6<f64>,
        a: &Matrix6<f64>,
        b: &Matrix6<f64>,
    ) {
        // SAFETY: `block_fma_avx2` needs AVX2 and FMA; `self` exists only where detection found both.
        unsafe { block_fma_avx2::<NEGATE, TRANSPOSE>(c, std::iter::once((a, b))) };
    }

    #[inline(always)]
    fn block_fma_sum<'a, const NEGATE: bool, const TRANSPOSE: bool>(
        self,
        c: &mut Matrix6<f64>,
        terms: impl Iterator<Item = (&'a Matrix6<f64>, &'a Matrix6<f64>)>,
    ) {
        // SAFETY: as in `block_fma`.
        unsafe { block_fma_avx2::<NEGATE, TRANSPOSE>(c, terms) };
    }
}

/// The plain loop of `Kernel::block_fma`.
#[inline(always)]
fn block_fma_plain<const NEGATE: bool, const TRANSPOSE: bool>(
    c: &mut Matrix6<f64>,
    a: &Matrix6<f64>,
    b: &Matrix6<f64>,
) {
    let (c, a, b) = (&mut c.data.0, &a.data.0, &b.data.0);
    for j in 0..6 {
        for k in 0..6 {
            let b_kj = if TRANSPOSE { b[k][j] } else { b[j][k] };
            let b_kj = if NEGATE { -b_kj } else { b_kj };
            for i in 0..6 {
                c[j][i] = a[k][i].mul_add(b_kj, c[j][i]);
            }
        }
    }
}

/// `c ∓= Σ a_t op(b_t)` for 6 × 6 blocks (`−` when `NEGATE`, `op(b) = bᵀ` when `TRANSPOSE`) over the
/// terms in order, `c` kept in registers from the first term to the last, scheduled by
/// hand: the compiler splits each 6-row column into 4 + 2 lanes and chains the products of a column;
/// here the rows 4..6 of two columns share one 4-lane register and nine independent accumulators hide
/// the multiply-add latency (measured gain: reports/bench/README.md, "Kernel numbers"). Each entry sees the same
/// fused operations in the same order as `block_fma`'s plain loop, so the results are identical bit
/// for bit.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
fn block_fma_avx2<'a, const NEGATE: bool, const TRANSPOSE: bool>(
    c: &mut Matrix6<f64>,
    terms: impl Iterator<Item = (&'a Matrix6<f64>, &'a Matrix6<f64>)>,
) {
    use std::arch::x86_64::{
        __m256d, _mm_loadu_pd, _mm_storeu_pd, _mm256_blend_pd, _mm256_broadcast_sd,
        _mm256_castpd256_pd128, _mm256_extractf128_pd, _mm256_fmadd_pd, _mm256_fnmadd_pd,
        _mm256_loadu_pd, _mm256_set_m128d, _mm256_setzero_pd, _mm256_storeu_pd,
    };
    let c = &mut c.data.0;
    // Columns are `[f64; 6]`: lanes 0..4 and 4..6 of each are in bounds.
    // SAFETY: lanes 0..4 of a `[f64; 6]` are in bounds; unaligned loads need no alignment.
    let load4 = |v: &[f64; 6]| -> __m256d { unsafe { _mm256_loadu_pd(v.as_ptr()) } };
    // SAFETY: lanes 4..6 of a `[f64; 6]` are in bounds.
    let load2 = |v: &[f64; 6]| unsafe { _mm_loadu_pd(v.as_ptr().add(4)) };
    let fma = |x, y, z| {
        if NEGATE {
            _mm256_fnmadd_pd(x, y, z)
        } else {
            _mm256_fmadd_pd(x, y, z)
        }
    };
    let mut low: [__m256d; 6] = [_mm256_setzero_pd(); 6];
    for (acc, column) in low.iter_mut().zip(c.iter()) {
        *acc = load4(column);
    }
    let mut high: [__m256d; 3] =
        std::array::from_fn(|p| _mm256_set_m128d(load2(&c[2 * p + 1]), load2(&c[2 * p])));
    for (a, b) in terms {
        let (a, b) = (&a.data.0, &b.data.0);
        // Entry (k, j) of op(b).
        let op_b = |k: usize, j: usize| if TRANSPOSE { &b[k][j] } else { &b[j][k] };
        for (k, a_k) in a.iter().enumerate() {
            let a_low = load4(a_k);
            let a_high = _mm256_set_m128d(load2(a_k), load2(a_k));
            for (p, pair) in high.iter_mut().enumerate() {
                let (j0, j1) = (2 * p, 2 * p + 1);
                let b0 = _mm256_broadcast_sd(op_b(k, j0));
                let b1 = _mm256_broadcast_sd(op_b(k, j1));
                low[j0] = fma(a_low, b0, low[j0]);
                low[j1] = fma(a_low, b1, low[j1]);
                *pair = fma(a_high, _mm256_blend_pd::<0b1100>(b0, b1), *pair);
            }
        }
    }
    for (column, acc) in c.iter_mut().zip(&low) {
        // SAFETY: lanes 0..4 of a `[f64; 6]` column are in bounds and exclusively borrowed.
        unsafe { _mm256_storeu_pd(column.as_mut_ptr(), *acc) };
    }
    for (p, acc) in high.iter().enumerate() {
        // SAFETY: lanes 4..6 of columns 2p and 2p + 1 (< 6) are in bounds and exclusively borrowed.
        unsafe {
            _mm_storeu_pd(c[2 * p].as_mut_ptr().add(4), _mm256_castpd256_pd128(*acc));
            _mm_storeu_pd(
                c[2 * p + 1].as_mut_ptr().add(4),
                _mm256_extractf128_pd::<1>(*acc),
            );
        }
    }
}

/// The lower Cholesky factor of a symmetric 6 × 6 block (its lower triangle is read), or `None` if a
/// pivot is not positive.
#[inline(always)]
fn cholesky6(a: &Matrix6<f64>) -> Option<Matrix6<f64>> {
    let a = &a.data.0;
    let mut l = [[0.0f64; 6]; 6];
    for j in 0..6 {
        let (done, rest) = l.split_at_mut(j);
        let mut d = a[j][j];
        for column in done.iter() {
            d = (-column[j]).mul_add(column[j], d);
        }
        // Also refuses NaN.
        if d.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
            return None;
        }
        let d = d.sqrt();
        let inv = 1.0 / d;
        let lj = &mut rest[0];
        lj[j] = d;
        for i in j + 1..6 {
            let mut v = a[j][i];
            for column in done.iter() {
                v = (-column[i]).mul_add(column[j], v);
            }
            lj[i] = v * inv;
        }
    }
    Some(Matrix6::from_data(nalgebra::ArrayStorage(l)))
}

/// The inverse of a lower triangular 6 × 6 block with positive diagonal (itself lower triangular).
#[inline(always)]
fn inverse_lower6(l: &Matrix6<f64>) -> Matrix6<f64> {
    let l = &l.data.0;
    // The six divisions up front and independent: on the elimination's critical path, a division per
    // entry would serialise 21 of them.
    let inv: [f64; 6] = std::array::from_fn(|i| 1.0 / l[i][i]);
    let mut x = [[0.0f64; 6]; 6];
    // Column j of L⁻¹ by forward substitution of e_j.
    for j in 0..6 {
        x[j][j] = inv[j];
        for i in j + 1..6 {
            let mut v = 0.0;
            for k in j..i {
                v = l[k][i].mul_add(x[j][k], v);
            }
            x[j][i] = -v * inv[i];
        }
    }
    Matrix6::from_data(nalgebra::ArrayStorage(x))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimate::shell::{ShellBuilder, ShellGraph};
    use crate::model::contact::{ContactLaw, Convention, elements_with};
    use crate::test_support::fixture;

    fn relative_gap(a: &Matrix6<f64>, b: &Matrix6<f64>) -> f64 {
        (a - b).norm() / a.norm().max(b.norm()).max(f64::MIN_POSITIVE)
    }

    #[test]
    fn compact_elements_rebuild_the_contact_blocks() {
        let network = fixture("jammed-poly10-600");
        let law = ContactLaw::with_ratio(0.8);
        for convention in [Convention::Paper, Convention::MidOverlap] {
            for e in elements_with(&network, &law, convention).iter().step_by(37) {
                let [kpp, kpq, _, kqq] = e.blocks();
                let (fp, fq) = e.mean_forces();
                let c = CompactElement::new(e).blocks();
                // Both sides are a few products of O(1) numbers: rounding only.
                for (x, y) in [(kpp, c.blocks[0]), (kpq, c.blocks[1]), (kqq, c.blocks[2])] {
                    assert!(relative_gap(&x, &y) < 1e-14, "{convention:?}");
                }
                assert!(relative_gap(&fp, &c.load.0) < 1e-14);
                assert!(relative_gap(&fq, &c.load.1) < 1e-14);
            }
        }
    }

    #[test]
    fn block_cholesky_kernels() {
        let g = Matrix6::from_fn(|i, j| ((i * 5 + j * 7) % 11) as f64 / 11.0 - 0.4);
        let a = g * g.transpose() + Matrix6::identity() * 0.3;
        let l = cholesky6(&a).expect("SPD");
        assert!(l.upper_triangle() == Matrix6::from_diagonal(&l.diagonal()));
        assert!(relative_gap(&(l * l.transpose()), &a) < 1e-15 * 36.0);
        assert!(relative_gap(&(inverse_lower6(&l) * l), &Matrix6::identity()) < 1e-14);
        let mut c = Matrix6::zeros();
        let u = inverse_lower6(&l).transpose();
        Plain.block_fma::<false, false>(&mut c, &g, &u);
        assert!(relative_gap(&c, &(g * u)) < 1e-15 * 36.0);
        let mut indefinite = a;
        indefinite[(4, 4)] = -1.0;
        assert!(cholesky6(&indefinite).is_none());
        indefinite[(4, 4)] = f64::NAN;
        assert!(cholesky6(&indefinite).is_none());
    }

    /// The hand-scheduled AVX2 kernels do the same fused operations in the same order as the plain ones.
    #[test]
    #[cfg(target_arch = "x86_64")]
    fn avx2_kernels_equal_the_plain_ones_bit_for_bit() {
        let Some(fast) = Avx2Fma::detect() else {
            eprintln!("no AVX2 and FMA here: only the plain kernels run");
            return;
        };
        let m = |s: usize| Matrix6::from_fn(|i, j| ((i * 7 + j * 3 + s) % 13) as f64 / 7.0 - 0.9);
        let (a, b, c0) = (m(1), m(5), m(9));
        // Each (NEGATE, TRANSPOSE) pair through both kernels.
        fn both<const N: bool, const T: bool>(
            fast: Avx2Fma,
            c0: Matrix6<f64>,
            a: &Matrix6<f64>,
            b: &Matrix6<f64>,
        ) {
            let (mut x, mut y) = (c0, c0);
            fast.block_fma::<N, T>(&mut x, a, b);
            Plain.block_fma::<N, T>(&mut y, a, b);
            assert!(
                x.iter()
                    .zip(y.iter())
                    .all(|(p, q)| p.to_bits() == q.to_bits())
            );
            assert!(x != c0);
        }
        both::<true, true>(fast, c0, &a, &b);
        both::<true, false>(fast, c0, &a, &b);
        both::<false, false>(fast, c0, &a, &b);
        both::<false, true>(fast, c0, &a, &b);
    }

    /// The supernodal elimination gives the column-by-column one's results bit for bit, with either
    /// kernel, in either ordering, at shell orders whose last supernode is a dense clique (m = 5, 6) and
    /// at kt = 0 (3 unknowns per node, the rest decoupled).
    #[test]
    fn supernodes_equal_the_column_elimination_bit_for_bit() {
        for (name, kt_kn) in [("yade-p7e-3-500", 0.8), ("jammed-poly10-600", 0.0)] {
            let network = fixture(name);
            let law = ContactLaw::with_ratio(kt_kn);
            let contacts = crate::model::contact::elements(&network, &law);
            let system = ShellSystem::new(
                contacts.iter().map(CompactElement::new).collect(),
                contacts.iter().map(|e| (e.p, e.q)),
                network.len(),
                law.active_dofs(network.dimension),
            );
            let graph = ShellGraph::new(&network);
            let mut builder = ShellBuilder::new(graph.len());
            let mut shell = Shell::default();
            let mut factor = BlockFactor::default();
            let mut widest = 0;
            for centre in (0..network.len()).step_by(131) {
                for m in [2, 4, 6] {
                    builder.build_into(&graph, centre, m, &mut shell);
                    // As `solve_centre` chooses: the bit sets hold up to `MIN_DEGREE_WORDS` · 64 nodes.
                    let fits = shell.inner.div_ceil(64) <= MIN_DEGREE_WORDS;
                    for min_degree in [fits, false] {
                        if min_degree {
                            factor.order_min_degree(&shell);
                        } else {
                            factor.order(&shell);
                            factor.symbolic(&shell);
                        }
                        let n = shell.inner;
                        let run = (0..n.saturating_sub(1))
                            .filter(|&k| factor.continues(k))
                            .count();
                        widest = widest.max(run);
                        for kernels in [Kernels::detect(), Kernels::plain()] {
                            let mut by_columns = BlockFactor::default();
                            factor.assemble(&shell, &system).expect("regular blocks");
                            by_columns.ptr.clone_from(&factor.ptr);
                            by_columns.rows.clone_from(&factor.rows);
                            by_columns.diag.clone_from(&factor.diag);
                            by_columns.lower.clone_from(&factor.lower);
                            by_columns.rhs.clone_from(&factor.rhs);
                            by_columns.scale.clone_from(&factor.scale);
                            let (new, old) = match kernels.avx2 {
                                #[cfg(target_arch = "x86_64")]
                                Some(token) => (
                                    factor.factor_forward(token),
                                    by_columns.factor_forward_by_columns(token),
                                ),
                                _ => (
                                    factor.factor_forward(Plain),
                                    by_columns.factor_forward_by_columns(Plain),
                                ),
                            };
                            let ((x, bound), (y, old_bound)) = (new.unwrap(), old.unwrap());
                            let bits = |m: &Matrix6<f64>| {
                                m.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
                            };
                            assert_eq!(bits(&x), bits(&y), "{name}, centre {centre}, m = {m}");
                            assert_eq!(bound.to_bits(), old_bound.to_bits());
                            // The whole factor, not only the centre's block.
                            assert!(
                                factor
                                    .lower
                                    .iter()
                                    .zip(&by_columns.lower)
                                    .all(|(a, b)| bits(a) == bits(b))
                            );
                        }
                    }
                }
            }
            // Supernodes of more than one column were met (the test is not all width-1 runs).
            assert!(widest > 20, "{name}: {widest}");
        }
    }

    /// The bit-set minimum degree returns the structure of `L` for its own order; the elimination-tree
    /// symbolic factorisation of that order is the independent reference.
    #[test]
    fn minimum_degree_structure_is_the_elimination_structure() {
        let network = fixture("yade-p7e-3-500");
        let graph = ShellGraph::new(&network);
        let mut builder = ShellBuilder::new(graph.len());
        let mut shell = Shell::default();
        let mut factor = BlockFactor::default();
        for centre in (0..network.len()).step_by(41) {
            for m in [2, 3, 4, 5] {
                builder.build_into(&graph, centre, m, &mut shell);
                let n = shell.inner;
                factor.order_min_degree(&shell);
                let (ptr, rows) = (factor.ptr.clone(), factor.rows.clone());
                assert_eq!(factor.order.len(), n);
                assert_eq!(factor.order[n - 1], 0, "the centre last");
                let mut seen = factor.order.clone();
                seen.sort_unstable();
                assert!(seen.iter().copied().eq(0..n), "a permutation");
                factor.symbolic(&shell);
                assert_eq!(ptr, factor.ptr, "centre {centre}, m = {m}");
                assert_eq!(rows, factor.rows, "centre {centre}, m = {m}");
            }
        }
    }
}
