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

impl Aggregates {
    /// `A_c = Pᵀ K P` as diagonal blocks and couplings `(a, b, A_ab, A_ba)` between aggregates, from the
    /// fine diagonal blocks and the contacts' blocks (solver order).
    pub fn coarse_operator(
        &self,
        diag: &[Matrix6<f64>],
        elements: &[ContactElement],
        rank: &[usize],
    ) -> (Vec<Matrix6<f64>>, Vec<CoarseCoupling>) {
        let p = &self.prolongation;
        let mut coarse = vec![Matrix6::zeros(); self.count];
        for (i, d) in diag.iter().enumerate() {
            coarse[self.of[i]] += p[i].transpose() * d * p[i];
        }
        let mut couplings = std::collections::BTreeMap::new();
        for e in elements {
            let [_, kpq, _, _] = e.blocks();
            let (i, j) = (rank[e.p], rank[e.q]);
            let (a, b) = (self.of[i], self.of[j]);
            let apq = p[i].transpose() * kpq * p[j];
            if a == b {
                coarse[a] += apq + apq.transpose();
            } else {
                // One entry per pair of aggregates, keyed with the smaller first.
                let (key, block) = if a < b {
                    ((a, b), apq)
                } else {
                    ((b, a), apq.transpose())
                };
                *couplings.entry(key).or_insert_with(Matrix6::zeros) += block;
            }
        }
        let couplings = couplings
            .into_iter()
            .map(|((a, b), m)| (a, b, m, m.transpose()))
            .collect();
        (coarse, couplings)
    }

    /// `Pᵀ r`: the residual's resultant force and moment on each aggregate, per probe.
    pub fn restrict(&self, r: &[Matrix6<f64>]) -> Vec<Matrix6<f64>> {
        let mut rc = vec![Matrix6::zeros(); self.count];
        for (i, ri) in r.iter().enumerate() {
            rc[self.of[i]] += self.prolongation[i].transpose() * ri;
        }
        rc
    }

    /// `z += P zc`.
    pub fn prolong_add(&self, zc: &[Matrix6<f64>], z: &mut [Matrix6<f64>]) {
        use rayon::prelude::*;
        z.par_iter_mut()
            .enumerate()
            .with_min_len(1024)
            .for_each(|(i, zi)| *zi += self.prolongation[i] * zc[self.of[i]]);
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
