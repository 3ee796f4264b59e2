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
    let ends: Vec<(usize, usize)> = elements.iter().map(|e| (rank[e.p], rank[e.q])).collect();
    let (start, edges) = crate::model::network::incidence_lists(n, ends.iter().copied());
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
                    let (p, q) = ends[k];
                    let (j, step) = if p == i {
                        (q, elements[k].branch)
                    } else {
                        (p, -elements[k].branch)
                    };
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
    let mut prolongation = vec![Matrix6::zeros(); n];
    for group in &members {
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
type Rows = Vec<Vec<(usize, Matrix6<f64>)>>;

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
        use rayon::prelude::*;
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
        use rayon::prelude::*;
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
            let delta = e.bp * agg.prolongation[i] + e.bq * agg.prolongation[j];
            assert!(delta.norm() < 1e-12, "{delta}");
            rigid += 1;
        }
        // At least the contacts that reached each non-seed member.
        assert!(rigid >= net.len() - agg.count, "{rigid}");
    }
}
