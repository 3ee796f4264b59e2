//! Symmetric block Gauss–Seidel (block SSOR) as CG's preconditioner, over a multicolouring of the
//! particle graph: particles of one colour share no contact, so each colour's block updates are
//! independent (parallel, deterministic) and the sweep is Gauss–Seidel in the colour order.
//!
//! With `K = D + L + U` split by colour (`L` couples a particle to neighbours of lower colours), the
//! forward sweep solves `(D/ω + L) y = r` and the backward one `(D/ω + U) z = (D/ω) y`:
//! `M = (D/ω + U)⁻¹ (D/ω) (D/ω + L)⁻¹`, symmetric because `U = Lᵀ`, and each contact block is used once
//! per application (once in each sweep's direction), so `M` costs about one product with `K`. `D⁺`, the
//! blocks' pseudo-inverse, drops the rotations without stiffness at `kt = 0` as block-Jacobi does.

use nalgebra::Matrix6;
use rayon::prelude::*;

/// Per particle, its neighbours `(j, K_ij)` in compressed rows.
struct Rows {
    start: Vec<usize>,
    entries: Vec<(usize, Matrix6<f64>)>,
}

impl Rows {
    fn of(&self, i: usize) -> &[(usize, Matrix6<f64>)] {
        &self.entries[self.start[i]..self.start[i + 1]]
    }

    /// `Σ_j K_ij x_j` over the row of `i`.
    fn product(&self, i: usize, x: &[Matrix6<f64>]) -> Matrix6<f64> {
        let mut acc = Matrix6::zeros();
        for (j, k) in self.of(i) {
            acc += k * x[*j];
        }
        acc
    }
}

/// The block SSOR preconditioner of a block-sparse symmetric `K`.
pub(super) struct BlockSsor {
    /// `ω D⁺` per particle.
    scaled_inverse: Vec<Matrix6<f64>>,
    /// `D/ω` per particle.
    scaled_diagonal: Vec<Matrix6<f64>>,
    omega: f64,
    /// The particles of each colour, in increasing order.
    colours: Vec<Vec<usize>>,
    lower: Rows,
    upper: Rows,
}

impl BlockSsor {
    /// From the diagonal blocks of `K` (without the couplings of a particle with its own image, folded
    /// in here) and its couplings `(p, q, K_pq, K_qp)`, with the relaxation `omega` in (0, 2).
    pub(super) fn new(
        mut diagonal: Vec<Matrix6<f64>>,
        couplings: impl Iterator<Item = (usize, usize, Matrix6<f64>, Matrix6<f64>)>,
        omega: f64,
    ) -> Self {
        let n = diagonal.len();
        let mut pairs = Vec::new();
        for (p, q, kpq, kqp) in couplings {
            if p == q {
                diagonal[p] += kpq + kqp;
            } else {
                pairs.push((p, q, kpq, kqp));
            }
        }
        let ends: Vec<(usize, usize)> = pairs.iter().map(|&(p, q, _, _)| (p, q)).collect();
        let colour = greedy_colouring(n, &ends);
        let count = colour.iter().map(|&c| c + 1).max().unwrap_or(0);
        let mut colours = vec![Vec::new(); count];
        for (i, &c) in colour.iter().enumerate() {
            colours[c].push(i);
        }
        let mut lower = Vec::new();
        let mut upper = Vec::new();
        for &(p, q, kpq, kqp) in &pairs {
            // Row p holds K_pq (acting on x_q), row q holds K_qp.
            let (low, high) = if colour[p] < colour[q] {
                ((q, p, kqp), (p, q, kpq))
            } else {
                ((p, q, kpq), (q, p, kqp))
            };
            lower.push(low);
            upper.push(high);
        }
        let scaled_inverse = diagonal
            .iter()
            .map(|d| super::exact::block_pseudo_inverse(d).0 * omega)
            .collect();
        Self {
            scaled_inverse,
            scaled_diagonal: diagonal.iter().map(|d| d / omega).collect(),
            omega,
            colours,
            lower: rows(n, lower),
            upper: rows(n, upper),
        }
    }

    /// `z = M r`: the forward sweep in colour order, then the backward one in reverse, in place (CG
    /// applies `M` through [`Self::transformed_apply`] instead; this is its definition, for the tests).
    #[cfg(test)]
    fn apply(&self, r: &[Matrix6<f64>], z: &mut [Matrix6<f64>]) {
        for class in &self.colours {
            let z_ro: &[Matrix6<f64>] = z;
            let values: Vec<Matrix6<f64>> = class
                .par_iter()
                .with_min_len(256)
                .map(|&i| self.scaled_inverse[i] * (r[i] - self.lower.product(i, z_ro)))
                .collect();
            for (&i, v) in class.iter().zip(values) {
                z[i] = v;
            }
        }
        for class in self.colours.iter().rev() {
            let z_ro: &[Matrix6<f64>] = z;
            let values: Vec<Matrix6<f64>> = class
                .par_iter()
                .with_min_len(256)
                .map(|&i| z_ro[i] - self.scaled_inverse[i] * self.upper.product(i, z_ro))
                .collect();
            for (&i, v) in class.iter().zip(values) {
                z[i] = v;
            }
        }
    }
}

impl BlockSsor {
    /// `t = L̂⁻ᵀ v = (D/ω + U)⁻¹ v`, by the backward sweep over the colours.
    pub(super) fn upper_solve(&self, v: &[Matrix6<f64>], t: &mut [Matrix6<f64>]) {
        for class in self.colours.iter().rev() {
            let done: &[Matrix6<f64>] = t;
            let values: Vec<Matrix6<f64>> = class
                .par_iter()
                .with_min_len(256)
                .map(|&i| self.scaled_inverse[i] * (v[i] - self.upper.product(i, done)))
                .collect();
            for (&i, value) in class.iter().zip(values) {
                t[i] = value;
            }
        }
    }

    /// `u = L̂⁻¹ v = (D/ω + L)⁻¹ v`, by the forward sweep.
    pub(super) fn lower_solve(&self, v: &[Matrix6<f64>], u: &mut [Matrix6<f64>]) {
        for class in &self.colours {
            let done: &[Matrix6<f64>] = u;
            let values: Vec<Matrix6<f64>> = class
                .par_iter()
                .with_min_len(256)
                .map(|&i| self.scaled_inverse[i] * (v[i] - self.lower.product(i, done)))
                .collect();
            for (&i, value) in class.iter().zip(values) {
                u[i] = value;
            }
        }
    }

    /// `y = Â v` for `Â = L̂⁻¹ K L̂⁻ᵀ`, with `K = L̂ + L̂ᵀ − E`, `E = (2/ω − 1) D` (Eisenstat 1981):
    /// `Â v = t + u`, `t = L̂⁻ᵀ v`, `u = L̂⁻¹ (v − E t)`: the two sweeps, no product with `K`. As
    /// `ω D⁺ E t = (2 − ω) t` (`t` is in the range of `D⁺`), the forward sweep is
    /// `u_i = ω D_i⁺ (v_i − Σ_lower K_ij u_j) − (2 − ω) t_i`, `y_i = t_i + u_i` in the same pass. CG on
    /// `Â` with the preconditioner `D/ω` makes the iterates of CG on `K` preconditioned by SSOR's
    /// `M = L̂⁻ᵀ (D/ω) L̂⁻¹` (`x = L̂⁻ᵀ x̂`, `r = L̂ r̂`, the same `rᵀz` and `pᵀKp`). `t`, `u` are work.
    pub(super) fn transformed_apply(
        &self,
        v: &[Matrix6<f64>],
        y: &mut [Matrix6<f64>],
        t: &mut [Matrix6<f64>],
        u: &mut [Matrix6<f64>],
    ) {
        self.upper_solve(v, t);
        let t: &[Matrix6<f64>] = t;
        let excess = 2.0 - self.omega;
        for class in &self.colours {
            let done: &[Matrix6<f64>] = u;
            let values: Vec<(Matrix6<f64>, Matrix6<f64>)> = class
                .par_iter()
                .with_min_len(256)
                .map(|&i| {
                    let ui = self.scaled_inverse[i] * (v[i] - self.lower.product(i, done))
                        - t[i] * excess;
                    (ui, t[i] + ui)
                })
                .collect();
            for (&i, (ui, yi)) in class.iter().zip(values) {
                u[i] = ui;
                y[i] = yi;
            }
        }
    }

    /// `D/ω` of particle `i`: the transformed system's preconditioner.
    pub(super) fn scaled_diagonal(&self, i: usize) -> &Matrix6<f64> {
        &self.scaled_diagonal[i]
    }
}

/// Compressed rows from `(row, column, block)` triples.
fn rows(n: usize, triples: Vec<(usize, usize, Matrix6<f64>)>) -> Rows {
    let mut start = vec![0; n + 1];
    for &(i, _, _) in &triples {
        start[i + 1] += 1;
    }
    for i in 0..n {
        start[i + 1] += start[i];
    }
    let mut next = start.clone();
    let mut entries = vec![(0, Matrix6::zeros()); triples.len()];
    for (i, j, k) in triples {
        entries[next[i]] = (j, k);
        next[i] += 1;
    }
    Rows { start, entries }
}

/// Greedy colouring in index order: each vertex takes the smallest colour none of its earlier-coloured
/// neighbours has (at most the largest degree plus one colours).
fn greedy_colouring(n: usize, edges: &[(usize, usize)]) -> Vec<usize> {
    let (start, incident) = crate::model::network::incidence_lists(n, edges.iter().copied());
    let mut colour = vec![usize::MAX; n];
    let mut taken: Vec<usize> = Vec::new();
    for i in 0..n {
        taken.clear();
        taken.extend(
            incident[start[i]..start[i + 1]]
                .iter()
                .map(|&k| {
                    let (p, q) = edges[k];
                    colour[if p == i { q } else { p }]
                })
                .filter(|&c| c != usize::MAX),
        );
        taken.sort_unstable();
        taken.dedup();
        colour[i] = taken
            .iter()
            .enumerate()
            .find(|&(k, &c)| k != c)
            .map_or(taken.len(), |(k, _)| k);
    }
    colour
}

#[cfg(test)]
mod tests {
    use super::*;

    /// No two neighbours share a colour, on a ring of odd length (three colours needed) with a chord.
    #[test]
    fn colouring_is_proper() {
        let n = 7;
        let edges: Vec<(usize, usize)> = (0..n).map(|i| (i, (i + 1) % n)).chain([(0, 3)]).collect();
        let colour = greedy_colouring(n, &edges);
        for &(p, q) in &edges {
            assert_ne!(colour[p], colour[q], "{p}-{q}");
        }
        assert_eq!(colour.iter().max(), Some(&2));
    }

    /// On a dense SPD matrix (a tridiagonal one, blocks of 6), `M` is symmetric and the forward and
    /// backward sweeps invert `(D/ω + L)` and `(D/ω + U)`: `M⁻¹ = (D/ω + L) (ω/D) (D/ω + U)` applied to
    /// `M r` gives `r` back.
    #[test]
    fn the_sweeps_invert_their_triangles() {
        let n = 5;
        let d = Matrix6::from_fn(|r, c| if r == c { 4.0 + r as f64 } else { 0.3 });
        let k = |i: usize| Matrix6::from_fn(|r, c| -0.2 - 0.01 * (r + 2 * c + i) as f64);
        let couplings: Vec<_> = (0..n - 1)
            .map(|i| (i, i + 1, k(i), k(i).transpose()))
            .collect();
        let omega = 1.3;
        let ssor = BlockSsor::new(vec![d; n], couplings.iter().copied(), omega);
        let r: Vec<Matrix6<f64>> = (0..n)
            .map(|i| Matrix6::from_fn(|a, b| ((a + 3 * b + 5 * i) % 7) as f64 - 3.0))
            .collect();
        let mut z = vec![Matrix6::zeros(); n];
        ssor.apply(&r, &mut z);
        // Back through the three factors: w = (D/ω + U) z, w = ω D⁻¹ w, w = (D/ω + L) w.
        let dw = d / omega;
        let w: Vec<_> = (0..n)
            .map(|i| dw * z[i] + ssor.upper.product(i, &z))
            .collect();
        let w: Vec<_> = w
            .iter()
            .map(|wi| d.try_inverse().unwrap() * omega * wi)
            .collect();
        let back: Vec<_> = (0..n)
            .map(|i| dw * w[i] + ssor.lower.product(i, &w))
            .collect();
        for i in 0..n {
            assert!((back[i] - r[i]).norm() < 1e-12 * r[i].norm(), "{i}");
        }
        // Eisenstat's product: L̂ (Â v) = K L̂⁻ᵀ v, with K x = D x + L x + U x.
        let (mut y, mut t, mut u) = (
            vec![Matrix6::zeros(); n],
            vec![Matrix6::zeros(); n],
            vec![Matrix6::zeros(); n],
        );
        ssor.transformed_apply(&r, &mut y, &mut t, &mut u);
        let mut lt = vec![Matrix6::zeros(); n];
        ssor.upper_solve(&r, &mut lt);
        for i in 0..n {
            let lhs = dw * y[i] + ssor.lower.product(i, &y);
            let k = d * lt[i] + ssor.lower.product(i, &lt) + ssor.upper.product(i, &lt);
            assert!((lhs - k).norm() < 1e-12 * k.norm().max(1.0), "{i}");
        }
        // Symmetry: aᵀ M b = bᵀ M a on probe columns.
        let mut mb = vec![Matrix6::zeros(); n];
        ssor.apply(&z, &mut mb);
        let dot = |a: &[Matrix6<f64>], b: &[Matrix6<f64>]| -> f64 {
            a.iter().zip(b).map(|(x, y)| x.component_mul(y).sum()).sum()
        };
        assert!((dot(&r, &mb) - dot(&z, &z)).abs() < 1e-12 * dot(&z, &z).abs());
    }
}
