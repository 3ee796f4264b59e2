//! Soft clusters of the two-level preconditioner: a few particles that block-Jacobi sees one by one but
//! that move softly together, each given its own exact block in the smoother.
//!
//! For a contact between `p` and `q`, the pair's block of `K` relative to block-Jacobi's is
//! `[[I, C], [Cᵀ, I]]` with `C = L_p⁻¹ K_pq L_q⁻ᵀ` (`D = L Lᵀ`), so its softest motion has the Rayleigh
//! quotient `s = 1 − σ_max(C)` in `D⁺ K`, and no other motion of the two is slower under block-Jacobi.
//! In a jammed packing `s` is of order one, but a large sample holds a few pairs of touching particles
//! that lean on each other (the two deepest of a 1M FIRE packing: three contacts each, `s` ~1e-3), and a
//! network below Z = 6 many: each is an eigenvalue of the preconditioned operator below the rest, which a
//! box's rigid motions do not hold (reports/bench/README.md). Since `K_pq = B_pᵀ S B_q` has rank 3,
//! `σ_max(C)² = λ_max(S F_p S F_q)` with the 3 × 3 `F = B D⁻¹ Bᵀ`: cheap enough to take for every
//! contact. Contacts with `s` below [`SOFT_PAIR`] join their particles into clusters (softest first, up
//! to [`MAX_CLUSTER`] particles), and the smoother takes each cluster's principal block `K_c` inverted
//! in place of its particles' `D⁺` blocks: `M = D⁺ + Σ_c E_c (K_c⁻¹ − D_c⁺) E_cᵀ + P A_c⁻¹ Pᵀ`, still
//! symmetric positive definite.

use nalgebra::{DMatrix, Matrix3, Matrix6, SymmetricEigen};
use rayon::prelude::*;

use crate::estimate::lanes::Lanes;
use crate::model::contact::ContactElement;

/// Pairs softer than this under block-Jacobi (`s = 1 − σ_max(C)`) are joined. A pair leaves an
/// eigenvalue of about its `s` in the preconditioned operator, whose top is at most 3 (`ρ(D⁺K) ≤ 2` and
/// the coarse projection's 1); the bulk starts at 4.5e-3–1.2e-2 of the top on FIRE packings of 30k–1M
/// (Z = 6.6), lower on networks below Z = 6. Measured (reports/bench/README.md): on FIRE 1M, 0.03 and 0.1
/// give the same iterations (9 and 25 pairs); on the FIRE 30k and 300k networks thinned to Z = 5.5,
/// 0.1 takes 266 and 473 iterations where 0.03 takes 353 and 595, with 0.5 % of the particles in clusters.
pub(super) const SOFT_PAIR: f64 = 0.1;

/// Largest cluster, in particles: its dense block (6 dofs a particle) is applied every CG step.
pub(super) const MAX_CLUSTER: usize = 8;

/// The clusters and the correction `K_c⁻¹ − D_c⁺` of each.
#[derive(Default)]
pub(super) struct SoftClusters {
    /// The particles of cluster `k` (solver order) are `members[start[k]..start[k + 1]]`.
    members: Vec<usize>,
    start: Vec<usize>,
    /// Per cluster, `K_c⁻¹ − D_c⁺` (6 k × 6 k, its particles in `members` order).
    corrections: Vec<DMatrix<f64>>,
}

/// `s = 1 − σ_max(C)` of one contact from `F_p = B_p D_p⁺ B_pᵀ`, `F_q` and `S`, where it is below
/// `threshold`; `None` where it is not.
fn softness(
    f_p: &Matrix3<f64>,
    f_q: &Matrix3<f64>,
    s: &Matrix3<f64>,
    threshold: f64,
) -> Option<f64> {
    // `S F_p S F_q = S L Lᵀ S F_q` has the eigenvalues of the symmetric `Lᵀ S F_q S L`.
    let l = f_p.cholesky()?.l();
    let z = l.transpose() * s * f_q * s * l;
    // Its eigenvalues are ≥ 0, so the trace bounds the largest: most contacts stop here.
    let bound = (1.0 - threshold).max(0.0);
    if z.trace() < bound * bound {
        return None;
    }
    let sigma2 = SymmetricEigen::new(0.5 * (z + z.transpose()))
        .eigenvalues
        .max()
        .max(0.0);
    let soft = 1.0 - sigma2.sqrt();
    (soft < threshold).then_some(soft)
}

/// The root of `i` in the union–find `parent`, halving the path on the way.
fn root(parent: &mut [usize], mut i: usize) -> usize {
    while parent[i] != i {
        parent[i] = parent[parent[i]];
        i = parent[i];
    }
    i
}

impl SoftClusters {
    /// The soft clusters of `K = Σ_c Bᵀ S B` over `elements` (ends `rank`-mapped), with `diag` the
    /// diagonal blocks of `K` and `jacobi` their pseudo-inverses, both in solver order.
    pub(super) fn new(
        elements: &[ContactElement],
        rank: &[usize],
        diag: &[Matrix6<f64>],
        jacobi: &[Matrix6<f64>],
    ) -> Self {
        let n = diag.len();
        let threshold = threshold();
        let compliance = |b: &nalgebra::Matrix3x6<f64>, i: usize| b * jacobi[i] * b.transpose();
        let mut soft: Vec<(f64, usize)> = elements
            .par_iter()
            .enumerate()
            .filter_map(|(c, e)| {
                let (p, q) = (rank[e.p], rank[e.q]);
                if p == q {
                    return None;
                }
                softness(
                    &compliance(&e.bp(), p),
                    &compliance(&e.bq(), q),
                    &e.s,
                    threshold,
                )
                .map(|s| (s, c))
            })
            .collect();
        if soft.is_empty() {
            return Self::default();
        }
        soft.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        // Union–find over the soft contacts, softest first, no cluster above MAX_CLUSTER.
        let mut parent: Vec<usize> = (0..n).collect();
        let mut size = vec![1usize; n];
        for &(_, c) in &soft {
            let (a, b) = (
                root(&mut parent, rank[elements[c].p]),
                root(&mut parent, rank[elements[c].q]),
            );
            if a != b && size[a] + size[b] <= MAX_CLUSTER {
                let (big, small) = if size[a] >= size[b] { (a, b) } else { (b, a) };
                parent[small] = big;
                size[big] += size[small];
            }
        }
        // Clusters numbered by their smallest particle, members in particle order.
        let mut touched: Vec<usize> = soft
            .iter()
            .flat_map(|&(_, c)| [rank[elements[c].p], rank[elements[c].q]])
            .collect();
        touched.sort_unstable();
        touched.dedup();
        let mut by_root: std::collections::BTreeMap<usize, Vec<usize>> = Default::default();
        for &i in &touched {
            let r = root(&mut parent, i);
            if size[r] > 1 {
                by_root.entry(r).or_default().push(i);
            }
        }
        let mut groups: Vec<Vec<usize>> = by_root.into_values().collect();
        groups.sort_by_key(|g| g[0]);
        // Each particle's cluster and its position there.
        let mut slot: Vec<Option<(usize, usize)>> = vec![None; n];
        for (k, g) in groups.iter().enumerate() {
            for (j, &i) in g.iter().enumerate() {
                slot[i] = Some((k, j));
            }
        }
        // Each cluster's principal block of K: its diagonal blocks, plus the couplings of the
        // contacts inside it.
        let mut blocks: Vec<DMatrix<f64>> = groups
            .iter()
            .map(|g| {
                let mut k = DMatrix::zeros(6 * g.len(), 6 * g.len());
                for (j, &i) in g.iter().enumerate() {
                    k.fixed_view_mut::<6, 6>(6 * j, 6 * j).copy_from(&diag[i]);
                }
                k
            })
            .collect();
        for e in elements {
            let (p, q) = (rank[e.p], rank[e.q]);
            let (Some((k, jp)), Some((kq, jq))) = (slot[p], slot[q]) else {
                continue;
            };
            if p == q || k != kq {
                continue;
            }
            let kpq = e.bp().transpose() * e.s * e.bq();
            let mut view = blocks[k].fixed_view_mut::<6, 6>(6 * jp, 6 * jq);
            view += kpq;
            let mut view = blocks[k].fixed_view_mut::<6, 6>(6 * jq, 6 * jp);
            view += kpq.transpose();
        }
        let mut clusters = Self::default();
        clusters.start.push(0);
        for (g, block) in groups.iter().zip(blocks) {
            // A cluster whose block is not positive definite keeps block-Jacobi.
            let Some(inverse) = block.cholesky().map(|c| c.inverse()) else {
                continue;
            };
            let mut correction = inverse;
            for (j, &i) in g.iter().enumerate() {
                let mut view = correction.fixed_view_mut::<6, 6>(6 * j, 6 * j);
                view -= jacobi[i];
            }
            clusters.members.extend_from_slice(g);
            clusters.start.push(clusters.members.len());
            clusters.corrections.push(correction);
        }
        clusters
    }

    /// Number of clusters.
    pub(super) fn len(&self) -> usize {
        self.corrections.len()
    }

    /// `w = (K_c⁻¹ − D_c⁺) r_c` for every cluster (in `members` order) and `rᵀ w` per probe: the
    /// clusters' share of `z = M r` and of `rᵀ z`.
    pub(super) fn correct(&self, r: &[Lanes]) -> (Vec<Lanes>, [f64; 6]) {
        let parts: Vec<(Vec<Lanes>, [f64; 6])> = self
            .corrections
            .par_iter()
            .enumerate()
            .map(|(k, correction)| {
                let members = &self.members[self.start[k]..self.start[k + 1]];
                let mut out = vec![[[0.0; 6]; 6]; members.len()];
                for (a, wa) in out.iter_mut().enumerate() {
                    for (b, &j) in members.iter().enumerate() {
                        let rj = &r[j];
                        for d in 0..6 {
                            for e in 0..6 {
                                let m = correction[(6 * a + d, 6 * b + e)];
                                for c in 0..6 {
                                    wa[d][c] += m * rj[e][c];
                                }
                            }
                        }
                    }
                }
                let mut dots = [0.0; 6];
                for (wa, &i) in out.iter().zip(members) {
                    for d in 0..6 {
                        for (c, dot) in dots.iter_mut().enumerate() {
                            *dot += r[i][d][c] * wa[d][c];
                        }
                    }
                }
                (out, dots)
            })
            .collect();
        // Summed in cluster order: the same bits on any thread count.
        let mut dots = [0.0; 6];
        let mut w = Vec::with_capacity(self.members.len());
        for (out, part) in parts {
            w.extend(out);
            for c in 0..6 {
                dots[c] += part[c];
            }
        }
        (w, dots)
    }

    /// `p += w` on the clusters' particles.
    pub(super) fn add(&self, w: &[Lanes], p: &mut [Lanes]) {
        for (wa, &i) in w.iter().zip(&self.members) {
            for d in 0..6 {
                for c in 0..6 {
                    p[i][d][c] += wa[d][c];
                }
            }
        }
    }
}

#[cfg(test)]
thread_local! {
    /// The tests' [`SOFT_PAIR`], to exercise clusters on fixtures that have no soft pair.
    pub(super) static TEST_THRESHOLD: std::cell::Cell<f64> = const { std::cell::Cell::new(SOFT_PAIR) };
}

/// [`SOFT_PAIR`] (in tests, [`TEST_THRESHOLD`] of the calling thread).
fn threshold() -> f64 {
    #[cfg(test)]
    return TEST_THRESHOLD.with(|t| t.get());
    #[cfg(not(test))]
    SOFT_PAIR
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::contact::{self, ContactLaw};
    use crate::model::network::Network;
    use crate::test_support::fixture;

    /// Diagonal blocks of `K` summed from the elements' blocks, and their inverses.
    fn blocks(
        net: &Network,
        elements: &[ContactElement],
    ) -> (Vec<Matrix6<f64>>, Vec<Matrix6<f64>>) {
        let mut diag = vec![Matrix6::zeros(); net.len()];
        for e in elements {
            let [kpp, kpq, kqp, kqq] = e.blocks();
            diag[e.p] += kpp;
            diag[e.q] += kqq;
            if e.p == e.q {
                diag[e.p] += kpq + kqp;
            }
        }
        let jacobi = diag.iter().map(|d| d.try_inverse().unwrap()).collect();
        (diag, jacobi)
    }

    /// The 3 × 3 shortcut is `1 − σ_max(L_p⁻¹ K_pq L_q⁻ᵀ)` of the full 6 × 6 coupling, by SVD, on every
    /// contact of a fixture at two stiffness ratios; and `0 ≤ s ≤ 1`, since the pair's block is positive
    /// semi-definite.
    #[test]
    fn softness_is_one_less_the_largest_singular_value_of_the_scaled_coupling() {
        let net = fixture("jammed-z6-500");
        for kt in [0.8, 0.1] {
            let elements = contact::elements(&net, &ContactLaw::with_ratio(kt));
            let (diag, jacobi) = blocks(&net, &elements);
            let mut lowest: f64 = 1.0;
            for e in elements.iter().filter(|e| e.p != e.q) {
                let [_, kpq, _, _] = e.blocks();
                let lp = diag[e.p].cholesky().unwrap().l();
                let lq = diag[e.q].cholesky().unwrap().l();
                let c = lp.try_inverse().unwrap() * kpq * lq.try_inverse().unwrap().transpose();
                let sigma = c.singular_values().max();
                let f = |b: nalgebra::Matrix3x6<f64>, i: usize| b * jacobi[i] * b.transpose();
                // Threshold 1 (above any s) takes every contact to the eigenvalues.
                let s = softness(&f(e.bp(), e.p), &f(e.bq(), e.q), &e.s, 1.0 + 1e-9).unwrap();
                let below = softness(&f(e.bp(), e.p), &f(e.bq(), e.q), &e.s, SOFT_PAIR);
                assert_eq!(below.is_some(), s < SOFT_PAIR);
                assert!((s - (1.0 - sigma)).abs() <= 1e-12, "{s} {sigma}");
                assert!((-1e-12..=1.0).contains(&s), "{s}");
                lowest = lowest.min(s);
            }
            // The fixture's pairs are stiff: no cluster at the code's threshold.
            assert!(lowest > SOFT_PAIR, "kt/kn {kt}: {lowest}");
        }
    }

    /// With every contact taken as soft, clusters are disjoint, of at most [`MAX_CLUSTER`] particles,
    /// and `D⁺ + correction` applied to a residual on a cluster solves the cluster's principal block of
    /// `K`, assembled here from the elements' blocks.
    #[test]
    fn a_cluster_is_smoothed_by_the_inverse_of_its_block() {
        let net = fixture("jammed-z6-500");
        let elements = contact::elements(&net, &ContactLaw::with_ratio(0.5));
        let (diag, jacobi) = blocks(&net, &elements);
        let rank: Vec<usize> = (0..net.len()).collect();
        TEST_THRESHOLD.with(|t| t.set(1.0));
        let clusters = SoftClusters::new(&elements, &rank, &diag, &jacobi);
        TEST_THRESHOLD.with(|t| t.set(SOFT_PAIR));
        assert!(
            clusters.len() > net.len() / (2 * MAX_CLUSTER),
            "{}",
            clusters.len()
        );
        let mut seen = vec![false; net.len()];
        for k in 0..clusters.len() {
            let members = &clusters.members[clusters.start[k]..clusters.start[k + 1]];
            assert!((2..=MAX_CLUSTER).contains(&members.len()));
            let at = |i: usize| members.iter().position(|&m| m == i);
            for &i in members {
                assert!(!std::mem::replace(&mut seen[i], true), "particle {i} twice");
            }
            let dim = 6 * members.len();
            let mut kc = DMatrix::<f64>::zeros(dim, dim);
            for e in &elements {
                let [kpp, kpq, kqp, kqq] = e.blocks();
                for (a, b, block) in [
                    (e.p, e.p, kpp),
                    (e.p, e.q, kpq),
                    (e.q, e.p, kqp),
                    (e.q, e.q, kqq),
                ] {
                    if let (Some(a), Some(b)) = (at(a), at(b)) {
                        let mut view = kc.fixed_view_mut::<6, 6>(6 * a, 6 * b);
                        view += block;
                    }
                }
            }
            // A residual on the cluster only, different in each probe.
            let mut r = vec![[[0.0; 6]; 6]; net.len()];
            for (j, &i) in members.iter().enumerate() {
                r[i] = std::array::from_fn(|d| {
                    std::array::from_fn(|c| ((7 * j + 3 * d + 5 * c) % 11) as f64 - 5.0)
                });
            }
            let (w, dots) = clusters.correct(&r);
            for c in 0..6 {
                let rc = nalgebra::DVector::from_fn(dim, |row, _| r[members[row / 6]][row % 6][c]);
                let zc = nalgebra::DVector::from_fn(dim, |row, _| {
                    let (j, d) = (row / 6, row % 6);
                    let i = members[j];
                    let jr: f64 = (0..6).map(|e| jacobi[i][(d, e)] * r[i][e][c]).sum();
                    jr + w[clusters.start[k] + j][d][c]
                });
                let residual = (&kc * &zc - &rc).norm();
                assert!(
                    residual <= 1e-10 * rc.norm(),
                    "cluster {k} probe {c}: {residual:e}"
                );
                let jr: f64 = members
                    .iter()
                    .map(|&i| {
                        (0..6)
                            .map(|d| {
                                r[i][d][c]
                                    * (0..6).map(|e| jacobi[i][(d, e)] * r[i][e][c]).sum::<f64>()
                            })
                            .sum::<f64>()
                    })
                    .sum();
                let rz = rc.dot(&zc);
                assert!(
                    (jr + dots[c] - rz).abs() <= 1e-10 * rz.abs(),
                    "{} {rz}",
                    jr + dots[c]
                );
            }
        }
    }
}
