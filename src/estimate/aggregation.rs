//! The coarse space of the two-level preconditioner of the exact solve: particles grouped into aggregates
//! (every particle within two contacts of a seed, greedily in the solver's order), and for each aggregate
//! its six rigid-body motions as coarse unknowns.
//!
//! A rigid motion `[t; ω]` of an aggregate with centre `c` moves its particle `i` (unwrapped position
//! `d_i` relative to `c`, radius `R_i`) by `u_i = t + ω × d_i` and turns it by `ω`; in the unknowns
//! `U_i = [u_i; R_i ω_i]` of Eq. 22 that is `U_i = P_i [t; ω]` with `P_i = [[I, −[d_i]×], [0, R_i I]]`.
//! Between touching particles (`l = (R_p + R_q) n`) such a motion leaves the relative displacement
//! `Δ = u_q − u_p + n × (R_p ω_p + R_q ω_q)` at zero, so the coarse space holds the long, soft waves that
//! block-Jacobi CG resolves slowly; the coarse operator is `A_c = Pᵀ K P`, block by block.

use nalgebra::{Matrix3, Matrix6, Vector3};
use rayon::prelude::*;

use crate::model::contact::ContactElement;

/// The coupling of two coarse aggregates: `(a, b, A_ab, A_ba)`.
type CoarseCoupling = (usize, usize, Matrix6<f64>, Matrix6<f64>);

/// Aggregates and the prolongation of their rigid motions.
pub(crate) struct Aggregates {
    /// Aggregate of each particle (solver order).
    pub of: Vec<usize>,
    pub count: usize,
    /// `P_i` of each particle.
    pub prolongation: Vec<Matrix6<f64>>,
}

/// Greedy aggregation to distance `radius` (in contacts) over particles `0..n` of the solver order, with
/// the contacts' ends `rank`-mapped and their branch vectors (p to q, periodic image included).
pub(crate) fn aggregate(
    n: usize,
    elements: &[ContactElement],
    rank: &[usize],
    radii: &[f64],
    radius: usize,
) -> Aggregates {
    let (ends, start, edges) = contact_graph(n, elements, rank);
    let unassigned = usize::MAX;
    let mut of = vec![unassigned; n];
    // Positions relative to the aggregate's seed, unwrapped along the contacts that reached them.
    let mut offset = vec![Vector3::zeros(); n];
    let mut count = 0;
    let mut frontier = Vec::new();
    let mut members: Vec<Vec<usize>> = Vec::new();
    for seed in 0..n {
        if of[seed] != unassigned {
            continue;
        }
        of[seed] = count;
        offset[seed] = Vector3::zeros();
        let mut group = vec![seed];
        frontier.clear();
        frontier.push(seed);
        for _ in 0..radius {
            let mut next = Vec::new();
            for &i in &frontier {
                for &k in &edges[start[i]..start[i + 1]] {
                    let (j, step) = across(ends[k], elements[k].branch, i);
                    if of[j] == unassigned {
                        of[j] = count;
                        offset[j] = offset[i] + step;
                        group.push(j);
                        next.push(j);
                    }
                }
            }
            frontier = next;
        }
        members.push(group);
        count += 1;
    }
    rigid_maps(of, count, &members, &offset, radii)
}

/// The contacts' ends in the solver order (`rank`-mapped).
fn ranked_ends(elements: &[ContactElement], rank: &[usize]) -> Vec<(usize, usize)> {
    elements.iter().map(|e| (rank[e.p], rank[e.q])).collect()
}

/// The contacts' ends in the solver order and the incidence lists over particles `0..n`.
fn contact_graph(
    n: usize,
    elements: &[ContactElement],
    rank: &[usize],
) -> (Vec<(usize, usize)>, Vec<usize>, Vec<usize>) {
    let ends = ranked_ends(elements, rank);
    let (start, edges) = crate::model::network::incidence_lists(n, ends.iter().copied());
    (ends, start, edges)
}

/// The particle across contact `(p, q)` (branch vector p to q) from its end `i`, and the step to it.
fn across((p, q): (usize, usize), branch: Vector3<f64>, i: usize) -> (usize, Vector3<f64>) {
    if p == i { (q, branch) } else { (p, -branch) }
}

/// The aggregates with each particle's rigid-motion map `P_i`, `d_i` taken from the centre of its
/// aggregate's unwrapped positions `offset`.
fn rigid_maps(
    of: Vec<usize>,
    count: usize,
    members: &[Vec<usize>],
    offset: &[Vector3<f64>],
    radii: &[f64],
) -> Aggregates {
    let mut prolongation = vec![Matrix6::zeros(); of.len()];
    for group in members {
        let centre: Vector3<f64> =
            group.iter().map(|&i| offset[i]).sum::<Vector3<f64>>() / group.len() as f64;
        for &i in group {
            let d = offset[i] - centre;
            let mut p = Matrix6::identity();
            p.fixed_view_mut::<3, 3>(0, 3)
                .copy_from(&(-d.cross_matrix()));
            p.fixed_view_mut::<3, 3>(3, 3)
                .copy_from(&(Matrix3::identity() * radii[i]));
            prolongation[i] = p;
        }
    }
    Aggregates {
        of,
        count,
        prolongation,
    }
}

/// Aggregates from a METIS k-way partition of the contact graph into `parts` parts of about equal size
/// (compact, few contacts cut), as [`labelled`] splits them. `None` when METIS cannot partition the
/// graph.
pub(crate) fn partitioned(
    n: usize,
    elements: &[ContactElement],
    rank: &[usize],
    radii: &[f64],
    parts: usize,
) -> Option<Aggregates> {
    let ends = ranked_ends(elements, rank);
    let part = crate::estimate::metis::partition(n, &ends, parts)?;
    Some(labelled(n, elements, rank, radii, &part))
}

/// The label of each particle's box in a grid of about `parts` equal boxes of the periodic cell
/// `cell` (columns are cell vectors; `planar`: one layer, the 2D cell's third vector is a unit
/// placeholder), from the particles' `positions` wrapped into the cell. `None` for a singular cell.
pub(crate) fn boxes(
    positions: &[Vector3<f64>],
    cell: &nalgebra::Matrix3<f64>,
    planar: bool,
    parts: usize,
) -> Option<Vec<usize>> {
    let inverse = cell.try_inverse()?;
    let lengths = [0, 1, 2].map(|k| cell.column(k).norm());
    let dims = if planar { 2 } else { 3 };
    let measure: f64 = lengths[..dims].iter().product();
    let side = (measure / parts.max(1) as f64).powf(1.0 / dims as f64);
    let counts: [usize; 3] = std::array::from_fn(|k| {
        if k < dims && side > 0.0 {
            ((lengths[k] / side).round() as usize).max(1)
        } else {
            1
        }
    });
    Some(
        positions
            .iter()
            .map(|x| {
                let s = inverse * x;
                let index = |k: usize| {
                    let f = s[k].rem_euclid(1.0);
                    ((f * counts[k] as f64) as usize).min(counts[k] - 1)
                };
                index(0) + counts[0] * (index(1) + counts[1] * index(2))
            })
            .collect(),
    )
}

/// Aggregates from a label per particle (solver order): each label's connected components over the
/// contacts an aggregate of their own (a rigid motion of two pieces that do not touch is not a soft
/// mode), numbered in order of their first particle; positions unwrapped along the contacts from each
/// component's first particle.
pub(crate) fn labelled(
    n: usize,
    elements: &[ContactElement],
    rank: &[usize],
    radii: &[f64],
    part: &[usize],
) -> Aggregates {
    let (ends, start, edges) = contact_graph(n, elements, rank);
    let unassigned = usize::MAX;
    let mut of = vec![unassigned; n];
    let mut offset = vec![Vector3::zeros(); n];
    let mut members: Vec<Vec<usize>> = Vec::new();
    let mut queue = std::collections::VecDeque::new();
    for seed in 0..n {
        if of[seed] != unassigned {
            continue;
        }
        let count = members.len();
        of[seed] = count;
        let mut group = vec![seed];
        queue.push_back(seed);
        while let Some(i) = queue.pop_front() {
            for &k in &edges[start[i]..start[i + 1]] {
                let (j, step) = across(ends[k], elements[k].branch, i);
                if of[j] == unassigned && part[j] == part[seed] {
                    of[j] = count;
                    offset[j] = offset[i] + step;
                    group.push(j);
                    queue.push_back(j);
                }
            }
        }
        members.push(group);
    }
    let count = members.len();
    rigid_maps(of, count, &members, &offset, radii)
}

/// `A_c = P₀ᵀ K P₀` of the tentative prolongation, contact by contact for a symmetric `K = Σ_c Bᵀ S B`
/// (`W = B`): with `G_p = B_p P_p` and `G_q = B_q P_q` (3 × 6, the contact's relative displacement under
/// its aggregates' rigid motions), a contact inside one aggregate adds `(G_p + G_q)ᵀ S (G_p + G_q)` (zero
/// but for rounding and a loop through the periodic boundary) and one between aggregates `a`, `b` adds
/// `G_pᵀ S G_p`, `G_qᵀ S G_q` and the coupling `G_pᵀ S G_q`. Diagonal blocks and couplings `(a, b, A_ab,
/// A_ba)` with `a < b`, in a fixed order.
pub(crate) fn rigid_coarse_operator(
    aggregates: &Aggregates,
    elements: &[ContactElement],
    rank: &[usize],
) -> (Vec<Matrix6<f64>>, Vec<CoarseCoupling>) {
    // Each aggregate's contacts in contact order (a contact between two aggregates in both lists), so
    // the aggregates run in parallel with the bits of a serial loop over the contacts.
    let mut contacts: Vec<Vec<usize>> = vec![Vec::new(); aggregates.count];
    for (k, e) in elements.iter().enumerate() {
        let (a, b) = (aggregates.of[rank[e.p]], aggregates.of[rank[e.q]]);
        contacts[a].push(k);
        if b != a {
            contacts[b].push(k);
        }
    }
    let per_aggregate: Vec<(Matrix6<f64>, Row)> = contacts
        .par_iter()
        .enumerate()
        .map(|(own, list)| {
            let mut diag = Matrix6::zeros();
            // The couplings `A_ab` with `b > a = own`, summed in contact order.
            let mut couplings = Row::new();
            for &k in list {
                let e = &elements[k];
                let (p, q) = (rank[e.p], rank[e.q]);
                let (a, b) = (aggregates.of[p], aggregates.of[q]);
                let gp = e.bp() * aggregates.prolongation[p];
                let gq = e.bq() * aggregates.prolongation[q];
                if a == b {
                    let g = gp + gq;
                    diag += g.transpose() * e.s * g;
                    continue;
                }
                if own == a {
                    diag += gp.transpose() * e.s * gp;
                } else {
                    diag += gq.transpose() * e.s * gq;
                }
                if own == a.min(b) {
                    let coupling = gp.transpose() * e.s * gq;
                    let (other, block) = if a < b {
                        (b, coupling)
                    } else {
                        (a, coupling.transpose())
                    };
                    add_to_row(&mut couplings, other, block);
                }
            }
            couplings.sort_by_key(|&(b, _)| b);
            (diag, couplings)
        })
        .collect();
    let mut diag = Vec::with_capacity(aggregates.count);
    let mut couplings: Vec<CoarseCoupling> = Vec::new();
    for (a, (d, row)) in per_aggregate.into_iter().enumerate() {
        diag.push(d);
        couplings.extend(row.into_iter().map(|(b, m)| (a, b, m, m.transpose())));
    }
    (diag, couplings)
}

/// A block-sparse prolongation `P` from the aggregates' rigid motions to the particles: row `i` (a
/// particle, solver order) holds blocks `P(i, a)` for a few aggregates `a`. The tentative `P₀` has one
/// block per row, the particle's rigid-motion map `P_i`; the smoothed one (smoothed aggregation, Vaněk,
/// Mandel & Brezina 1996) is `P = (I − ω D⁺ K) P₀`, whose columns have lower energy than the
/// aggregates' sharp-edged rigid motions, so that the coarse correction removes the long waves without
/// leaving high energy at the aggregates' borders.
pub(crate) struct Prolongation {
    /// Row `i` is `cols[start[i]..start[i + 1]]`, `blocks[..]` alike.
    start: Vec<usize>,
    cols: Vec<usize>,
    blocks: Vec<Matrix6<f64>>,
    /// The transpose, for a parallel restriction: per aggregate, its `(row, entry)` pairs.
    t_start: Vec<usize>,
    t_entries: Vec<(usize, usize)>,
    /// Number of aggregates (columns, in 6×6 blocks).
    pub count: usize,
}

/// Per row, `(aggregate, block)` pairs, several for one aggregate adding up.
type Rows = Vec<Row>;

/// One row's `(aggregate, block)` pairs.
type Row = Vec<(usize, Matrix6<f64>)>;

/// Adds `block` at column `a` of a row kept short (a handful of aggregates).
fn add_to_row(row: &mut Vec<(usize, Matrix6<f64>)>, a: usize, block: Matrix6<f64>) {
    match row.iter_mut().find(|(b, _)| *b == a) {
        Some((_, m)) => *m += block,
        None => row.push((a, block)),
    }
}

/// `K Y` for a block-sparse `Y` given by rows: `(K Y)(i, ·) = D_i Y(i, ·) + Σ_c K_ij Y(j, ·)`.
fn times_k(
    rows: &Rows,
    diag: &[Matrix6<f64>],
    elements: &[ContactElement],
    rank: &[usize],
) -> Rows {
    let mut out: Rows = rows
        .iter()
        .zip(diag)
        .map(|(row, d)| row.iter().map(|(a, m)| (*a, d * m)).collect())
        .collect();
    for e in elements {
        let [_, kpq, kqp, _] = e.blocks();
        let (p, q) = (rank[e.p], rank[e.q]);
        for &(a, m) in &rows[q] {
            add_to_row(&mut out[p], a, kpq * m);
        }
        for &(a, m) in &rows[p] {
            add_to_row(&mut out[q], a, kqp * m);
        }
    }
    out
}

/// The rows of `P₀`.
fn tentative_rows(aggregates: &Aggregates) -> Rows {
    (0..aggregates.of.len())
        .map(|i| vec![(aggregates.of[i], aggregates.prolongation[i])])
        .collect()
}

impl Prolongation {
    fn from_rows(rows: Rows, count: usize) -> Self {
        let mut start = vec![0];
        let (mut cols, mut blocks) = (Vec::new(), Vec::new());
        for row in rows {
            for (a, m) in row {
                cols.push(a);
                blocks.push(m);
            }
            start.push(cols.len());
        }
        let mut t_start = vec![0; count + 1];
        for &a in &cols {
            t_start[a + 1] += 1;
        }
        for a in 0..count {
            t_start[a + 1] += t_start[a];
        }
        let mut fill = t_start.clone();
        let mut t_entries = vec![(0, 0); cols.len()];
        for i in 0..start.len() - 1 {
            for k in start[i]..start[i + 1] {
                t_entries[fill[cols[k]]] = (i, k);
                fill[cols[k]] += 1;
            }
        }
        Self {
            start,
            cols,
            blocks,
            t_start,
            t_entries,
            count,
        }
    }

    /// The tentative `P₀`: each particle's rigid-motion map of its own aggregate.
    pub fn tentative(aggregates: &Aggregates) -> Self {
        Self::from_rows(tentative_rows(aggregates), aggregates.count)
    }

    /// `P = (I − ω D⁺ K) P₀`, with `D⁺` the block-Jacobi pseudo-inverse and `K` from its diagonal blocks
    /// and the contacts (solver order).
    pub fn smoothed(
        aggregates: &Aggregates,
        diag: &[Matrix6<f64>],
        jacobi: &[Matrix6<f64>],
        elements: &[ContactElement],
        rank: &[usize],
        omega: f64,
    ) -> Self {
        let tentative = tentative_rows(aggregates);
        let kp = times_k(&tentative, diag, elements, rank);
        let rows = kp
            .into_iter()
            .zip(tentative)
            .zip(jacobi)
            .map(|((row, own), dinv)| {
                let mut out: Vec<_> = row
                    .into_iter()
                    .map(|(a, m)| (a, -omega * dinv * m))
                    .collect();
                for (a, m) in own {
                    add_to_row(&mut out, a, m);
                }
                out
            })
            .collect();
        Self::from_rows(rows, aggregates.count)
    }

    fn rows(&self) -> Rows {
        (0..self.start.len() - 1)
            .map(|i| {
                (self.start[i]..self.start[i + 1])
                    .map(|k| (self.cols[k], self.blocks[k]))
                    .collect()
            })
            .collect()
    }

    /// `A_c = Pᵀ K P` as diagonal blocks and couplings `(a, b, A_ab, A_ba)` with `a < b`, symmetrised
    /// (its two triangles differ by rounding only).
    pub fn coarse_operator(
        &self,
        diag: &[Matrix6<f64>],
        elements: &[ContactElement],
        rank: &[usize],
    ) -> (Vec<Matrix6<f64>>, Vec<CoarseCoupling>) {
        let rows = self.rows();
        let kp = times_k(&rows, diag, elements, rank);
        let mut full: std::collections::HashMap<(usize, usize), Matrix6<f64>> =
            std::collections::HashMap::new();
        for (row, krow) in rows.iter().zip(&kp) {
            for (a, pa) in row {
                let pat = pa.transpose();
                for (b, kb) in krow {
                    *full.entry((*a, *b)).or_insert_with(Matrix6::zeros) += pat * kb;
                }
            }
        }
        let mut coarse = vec![Matrix6::zeros(); self.count];
        let mut couplings = Vec::new();
        for (&(a, b), m) in &full {
            if a == b {
                coarse[a] = (m + m.transpose()) * 0.5;
            } else if a < b {
                let mba = full.get(&(b, a)).copied().unwrap_or_else(Matrix6::zeros);
                let upper = (m + mba.transpose()) * 0.5;
                couplings.push((a, b, upper, upper.transpose()));
            }
        }
        // A fixed order, so that the factorisation (and every solve after it) is reproducible.
        couplings.sort_by_key(|&(a, b, _, _)| (a, b));
        (coarse, couplings)
    }

    /// `Pᵀ r`, per aggregate in parallel.
    pub fn restrict(&self, r: &[Matrix6<f64>]) -> Vec<Matrix6<f64>> {
        (0..self.count)
            .into_par_iter()
            .with_min_len(64)
            .map(|a| {
                self.t_entries[self.t_start[a]..self.t_start[a + 1]]
                    .iter()
                    .fold(Matrix6::zeros(), |s, &(i, k)| {
                        s + self.blocks[k].transpose() * r[i]
                    })
            })
            .collect()
    }

    /// `z += P zc`.
    pub fn prolong_add(&self, zc: &[Matrix6<f64>], z: &mut [Matrix6<f64>]) {
        z.par_iter_mut()
            .enumerate()
            .with_min_len(1024)
            .for_each(|(i, zi)| {
                for k in self.start[i]..self.start[i + 1] {
                    *zi += self.blocks[k] * zc[self.cols[k]];
                }
            });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::contact::{self, ContactLaw};

    /// The grid boxes cover the cell evenly (27 boxes of a 500-particle packing: none empty, none holding
    /// more than three times its share), a 2D cell gets one layer, and the aggregates are each box's
    /// connected pieces: one label per aggregate, and two touching particles of one box always share
    /// an aggregate.
    #[test]
    fn boxes_are_even_and_aggregates_are_their_connected_pieces() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/jammed-z6-500");
        let net = crate::model::network::Network::from_assembly(
            &crate::io::assembly::Assembly::read(&dir).unwrap(),
        );
        let label = boxes(&net.position, &net.cell, false, 27).expect("a regular cell");
        let mut sizes = vec![0usize; 27];
        for &l in &label {
            sizes[l] += 1;
        }
        let share = net.len() / 27;
        assert!(sizes.iter().all(|&k| k > 0 && k < 3 * share), "{sizes:?}");
        let planar = boxes(&net.position, &net.cell, true, 9).unwrap();
        assert!(planar.iter().all(|&l| l < 9), "one layer of 3 × 3");
        assert!(boxes(&net.position, &nalgebra::Matrix3::zeros(), false, 8).is_none());

        let elements = contact::elements(&net, &ContactLaw::with_ratio(0.5));
        let rank: Vec<usize> = (0..net.len()).collect();
        let agg = labelled(net.len(), &elements, &rank, &net.radius, &label);
        assert!(
            agg.count >= 27 && agg.count < net.len() / 4,
            "{}",
            agg.count
        );
        let mut label_of = vec![usize::MAX; agg.count];
        for (i, &a) in agg.of.iter().enumerate() {
            assert!(label_of[a] == usize::MAX || label_of[a] == label[i]);
            label_of[a] = label[i];
        }
        for e in &elements {
            if label[e.p] == label[e.q] {
                assert_eq!(agg.of[e.p], agg.of[e.q]);
            }
        }
    }

    /// A rigid motion of an aggregate whose contacts all touch (no overlap) strains none of them: `K P`
    /// vanishes on it up to rounding. A simple cubic lattice touches exactly.
    #[test]
    fn rigid_motions_of_a_touching_aggregate_cost_no_energy() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/sc-3");
        let net = crate::model::network::Network::from_assembly(
            &crate::io::assembly::Assembly::read(&dir).unwrap(),
        );
        let elements = contact::elements(&net, &ContactLaw::with_ratio(0.5));
        let rank: Vec<usize> = (0..net.len()).collect();
        let agg = aggregate(net.len(), &elements, &rank, &net.radius, 1);
        assert!(agg.count > 1 && agg.count < net.len());
        // d_i from P_i's block −[d_i]× = [[0, d_z, −d_y], [−d_z, 0, d_x], [d_y, −d_x, 0]].
        let d = |i: usize| {
            let m = agg.prolongation[i];
            Vector3::new(m[(1, 5)], m[(2, 3)], m[(0, 4)])
        };
        let mut rigid = 0;
        for e in &elements {
            let (i, j) = (e.p, e.q);
            // Inside one aggregate and unwrapped along this contact (a contact closing a loop through the
            // periodic boundary of this tiny cell joins images that are not neighbours in the aggregate).
            if agg.of[i] != agg.of[j] || (d(j) - d(i) - e.branch).norm() > 1e-12 {
                continue;
            }
            // Δ = B_p P_p + B_q P_q applied to each of the six rigid motions.
            let delta = e.bp() * agg.prolongation[i] + e.bq() * agg.prolongation[j];
            assert!(delta.norm() < 1e-12, "{delta}");
            rigid += 1;
        }
        // At least the contacts that reached each non-seed member.
        assert!(rigid >= net.len() - agg.count, "{rigid}");
    }
}
