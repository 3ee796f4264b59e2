//! The coarse level of the two-level preconditioner on lanes: the six rigid motions of each aggregate as
//! coarse unknowns, `M = D⁺ + P Π A_c⁻¹ Π Pᵀ` with `A_c = Pᵀ K P` factorised once. The restriction
//! `Pᵀ r` and the prolongation `P z_c` are written out from each particle's arm `d_i` (from its
//! aggregate's centre) and radius, so the lane CG pays per step a few multiply-adds in its particle pass
//! (the restriction of each chunk while it is in cache), a small sparse solve, and a few in its last
//! pass; `rᵀ M r` needs no extra pass, since `rᵀ P z_c = (Pᵀ r)ᵀ z_c`.
//!
//! `Π` removes the coarse mean translation on both sides: every aggregate translating alike is the
//! periodic problem's zero mode, which `A_c`'s shifted factor would amplify from rounding.

use nalgebra::{Matrix3, Matrix6, Vector3};
use rayon::prelude::*;

use crate::estimate::PredictError;
use crate::estimate::aggregation::{self, Aggregates};
use crate::estimate::cholesky::ShiftedCholesky;
use crate::estimate::exact::{ExactOptions, remove_mean_translation};
use crate::estimate::lanes::{Lanes, from_lanes, to_lanes};
use crate::estimate::soft_clusters::SoftClusters;
use crate::model::contact::ContactElement;

/// The shifts of the coarse factor (`A_c + ε diag A_c`): a preconditioner needs no 1e-12, and zero modes
/// of `A_c` other than the translations (a small aggregate spinning at kt = 0) would bring rounding of
/// ~1e-16 ‖b‖ amplified by 1/ε into `rᵀz`: with 1e-6 that stays ~1e-26 ‖b‖², below the ~1e-24 ‖b‖² of a
/// residual at the tolerance 1e-12.
pub(super) const COARSE_SHIFTS: [f64; 2] = [1e-6, 1e-3];

/// The coarse level: aggregates, arms and the factorised `A_c`.
pub(super) struct RigidCoarse {
    /// Aggregate of each particle (solver order).
    of: Vec<usize>,
    /// `[d_x, d_y, d_z, R]` of each particle: its arm from its aggregate's centre and its radius.
    arm: Vec<[f64; 4]>,
    count: usize,
    factor: ShiftedCholesky,
    /// The smoother's soft clusters.
    pub(super) soft: SoftClusters,
}

impl RigidCoarse {
    /// Of `aggregates` on the symmetric `K = Σ_c Bᵀ S B` of `elements` (particles `rank`-mapped), with
    /// the smoother's `soft` clusters.
    pub(super) fn new(
        aggregates: &Aggregates,
        elements: &[ContactElement],
        rank: &[usize],
        soft: SoftClusters,
        options: &ExactOptions,
    ) -> Result<Self, PredictError> {
        let (diag, couplings) = aggregation::rigid_coarse_operator(aggregates, elements, rank);
        let factor = ShiftedCholesky::new(diag, couplings.into_iter(), &COARSE_SHIFTS, options)?;
        // `P_i = [[I, −[d]×], [0, R I]]`, so `d = (P_15, P_23, P_04)` and `R = P_33`.
        let arm = aggregates
            .prolongation
            .iter()
            .map(|m| [m[(1, 5)], m[(2, 3)], m[(0, 4)], m[(3, 3)]])
            .collect();
        Ok(Self {
            of: aggregates.of.clone(),
            arm,
            count: aggregates.count,
            factor,
            soft,
        })
    }

    /// `Pᵀ r` per aggregate: `Σ r_u` and `Σ (d × r_u + R r_θ)` over its members. `r` is read by chunks
    /// in parallel; each chunk's partial sums per aggregate are added in chunk order, so the result does
    /// not depend on the thread count.
    fn restrict(&self, r: &[Lanes]) -> Vec<Lanes> {
        let parts: Vec<Vec<(usize, Lanes)>> = r
            .par_chunks(RESTRICT_CHUNK)
            .enumerate()
            .map(|(chunk, r)| self.chunk_sums(chunk * RESTRICT_CHUNK, r))
            .collect();
        self.merge(parts)
    }

    /// The partial sums of `Pᵀ r` over the chunk `r` of particles `first..`, per aggregate it meets.
    pub(super) fn chunk_sums(&self, first: usize, r: &[Lanes]) -> Vec<(usize, Lanes)> {
        let mut sums: Vec<(usize, Lanes)> = Vec::new();
        let mut last = usize::MAX;
        for (j, ri) in r.iter().enumerate() {
            let i = first + j;
            let a = self.of[i];
            if last >= sums.len() || sums[last].0 != a {
                last = match sums.iter().position(|(b, _)| *b == a) {
                    Some(k) => k,
                    None => {
                        sums.push((a, [[0.0; 6]; 6]));
                        sums.len() - 1
                    }
                };
            }
            let s = &mut sums[last].1;
            let [dx, dy, dz, radius] = self.arm[i];
            for c in 0..6 {
                let (ux, uy, uz) = (ri[0][c], ri[1][c], ri[2][c]);
                s[0][c] += ux;
                s[1][c] += uy;
                s[2][c] += uz;
                s[3][c] += (dy * uz - dz * uy) + radius * ri[3][c];
                s[4][c] += (dz * ux - dx * uz) + radius * ri[4][c];
                s[5][c] += (dx * uy - dy * ux) + radius * ri[5][c];
            }
        }
        sums
    }

    /// `Pᵀ r` from the chunks' partial sums, added in chunk order.
    pub(super) fn merge(&self, parts: impl IntoIterator<Item = Vec<(usize, Lanes)>>) -> Vec<Lanes> {
        let mut rc = vec![[[0.0; 6]; 6]; self.count];
        for (a, s) in parts.into_iter().flatten() {
            for d in 0..6 {
                for c in 0..6 {
                    rc[a][d][c] += s[d][c];
                }
            }
        }
        rc
    }

    /// The coarse correction of `r`: `z_c = Π A_c⁻¹ Π Pᵀ r` and, per probe, `rᵀ P z_c`.
    pub(super) fn solve(&self, r: &[Lanes]) -> (Vec<Lanes>, [f64; 6]) {
        self.solve_restricted(self.restrict(r))
    }

    /// [`RigidCoarse::solve`] from `Pᵀ r`.
    pub(super) fn solve_restricted(&self, rc: Vec<Lanes>) -> (Vec<Lanes>, [f64; 6]) {
        let rc: Vec<Matrix6<f64>> = rc.iter().map(from_lanes).collect();
        let mut projected = rc.clone();
        remove_mean_translation(&mut projected);
        let mut zc = vec![Matrix6::zeros(); rc.len()];
        self.factor.apply(&projected, &mut zc);
        remove_mean_translation(&mut zc);
        let mut dots = [0.0; 6];
        for (ra, za) in rc.iter().zip(&zc) {
            for (c, dot) in dots.iter_mut().enumerate() {
                *dot += ra.column(c).dot(&za.column(c));
            }
        }
        (zc.iter().map(to_lanes).collect(), dots)
    }

    /// `(P z_c)_i`: particle `i` moved by its aggregate's rigid motion `[t; ω]`, `u = t + ω × d`,
    /// `R ω` in its rotation rows.
    #[inline(always)]
    pub(super) fn at(&self, i: usize, zc: &[Lanes]) -> Lanes {
        let [dx, dy, dz, radius] = self.arm[i];
        let m = &zc[self.of[i]];
        let mut out = [[0.0; 6]; 6];
        for c in 0..6 {
            let (wx, wy, wz) = (m[3][c], m[4][c], m[5][c]);
            out[0][c] = m[0][c] + (wy * dz - wz * dy);
            out[1][c] = m[1][c] + (wz * dx - wx * dz);
            out[2][c] = m[2][c] + (wx * dy - wy * dx);
            out[3][c] = radius * wx;
            out[4][c] = radius * wy;
            out[5][c] = radius * wz;
        }
        out
    }
}

/// The aggregates of the two-level preconditioner: the particles (solver order: `positions`, `radii`)
/// in a grid of about [`aggregate_count`] equal boxes of the cell, each box's connected pieces apart
/// (a METIS partition of the contact graph if the cell is singular).
pub(super) fn aggregates(
    elements: &[ContactElement],
    rank: &[usize],
    positions: &[Vector3<f64>],
    radii: &[f64],
    cell: &Matrix3<f64>,
    planar: bool,
) -> Aggregates {
    let n = positions.len();
    let parts = aggregate_count(n);
    match aggregation::boxes(positions, cell, planar, parts) {
        Some(label) => aggregation::labelled(n, elements, rank, radii, &label),
        None => aggregation::partitioned(n, elements, rank, radii, parts)
            .unwrap_or_else(|| aggregation::aggregate(n, elements, rank, radii, 2)),
    }
}

/// The number of aggregates for `n` particles, `c √n` with `c` = [`AGGREGATES_PER_SQRT_N`].
pub(super) fn aggregate_count(n: usize) -> usize {
    ((AGGREGATES_PER_SQRT_N * (n as f64).sqrt()).round() as usize).clamp(1, n.max(1))
}

/// `c` of [`aggregate_count`]. The coarse factor of `6 c √n` unknowns is nearly dense (the aggregates'
/// graph is a 3D mesh of a few hundred to a few thousand nodes), so its solve costs ~`n_c²` per step
/// against the fine step's ~`n`: with `c √n` aggregates both grow alike, and at c = 1.5 the coarse solve
/// measured ~10 % of a step (FIRE packings, 30k–1M) while cutting block-Jacobi's iterations 2.3–2.6×;
/// more aggregates cut the iterations less than they add to the coarse solve (reports/bench/README.md).
const AGGREGATES_PER_SQRT_N: f64 = 1.5;

/// Particles per chunk of the restriction.
const RESTRICT_CHUNK: usize = 1024;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::contact::{self, ContactLaw};

    /// The written-out restriction and prolongation are `P_iᵀ` and `P_i` of the aggregation, and the
    /// coarse operator is `Pᵀ K P` of the fine blocks.
    #[test]
    fn restriction_and_prolongation_are_the_aggregation_maps() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/jammed-z6-500");
        let net = crate::model::network::Network::from_assembly(
            &crate::io::assembly::Assembly::read(&dir).unwrap(),
        );
        let elements = contact::elements(&net, &ContactLaw::with_ratio(0.5));
        let rank: Vec<usize> = (0..net.len()).collect();
        let agg = aggregation::partitioned(net.len(), &elements, &rank, &net.radius, 8)
            .expect("METIS partitions the fixture");
        assert!(agg.count >= 8 && agg.count < net.len() / 4, "{}", agg.count);
        let coarse = RigidCoarse::new(
            &agg,
            &elements,
            &rank,
            SoftClusters::default(),
            &ExactOptions::default(),
        )
        .unwrap();
        let r: Vec<Lanes> = (0..net.len())
            .map(|i| {
                std::array::from_fn(|d| {
                    std::array::from_fn(|c| ((i * 7 + d * 3 + c) % 11) as f64 - 5.0)
                })
            })
            .collect();
        let rc = coarse.restrict(&r);
        let mut expected = vec![Matrix6::zeros(); agg.count];
        for (i, ri) in r.iter().enumerate() {
            expected[agg.of[i]] += agg.prolongation[i].transpose() * from_lanes(ri);
        }
        for (a, e) in rc.iter().zip(&expected) {
            assert!((from_lanes(a) - e).norm() <= 1e-12 * e.norm().max(1.0));
        }
        let zc: Vec<Lanes> = (0..agg.count)
            .map(|a| {
                std::array::from_fn(|d| {
                    std::array::from_fn(|c| ((a + 2 * d + 5 * c) % 7) as f64 - 3.0)
                })
            })
            .collect();
        for i in 0..net.len() {
            let e = agg.prolongation[i] * from_lanes(&zc[agg.of[i]]);
            assert!((from_lanes(&coarse.at(i, &zc)) - e).norm() <= 1e-12 * e.norm().max(1.0));
        }
        // Pᵀ K P from the contacts against the blocks of K.
        let (diag, couplings) = aggregation::rigid_coarse_operator(&agg, &elements, &rank);
        let mut full = vec![vec![Matrix6::<f64>::zeros(); agg.count]; agg.count];
        for e in &elements {
            let [kpp, kpq, kqp, kqq] = e.blocks();
            let (pp, pq) = (agg.prolongation[e.p], agg.prolongation[e.q]);
            let (a, b) = (agg.of[e.p], agg.of[e.q]);
            full[a][a] += pp.transpose() * kpp * pp;
            full[a][b] += pp.transpose() * kpq * pq;
            full[b][a] += pq.transpose() * kqp * pp;
            full[b][b] += pq.transpose() * kqq * pq;
        }
        let scale = diag.iter().map(|d| d.norm()).fold(0.0, f64::max);
        for (a, d) in diag.iter().enumerate() {
            assert!((d - full[a][a]).norm() <= 1e-10 * scale);
        }
        for (a, b, ab, ba) in &couplings {
            assert!(a < b);
            assert!((ab - full[*a][*b]).norm() <= 1e-10 * scale);
            assert!((ba - full[*b][*a]).norm() <= 1e-10 * scale);
        }
        let coupled = couplings.len();
        let nonzero = (0..agg.count)
            .flat_map(|a| (a + 1..agg.count).map(move |b| (a, b)))
            .filter(|&(a, b)| full[a][b].norm() > 0.0)
            .count();
        assert_eq!(coupled, nonzero);
    }
}
