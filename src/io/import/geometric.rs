//! Contacts from geometry: every pair of spheres closer than `R_p + R_q + margin`, periodic images
//! included, found with a cell list on the fractional coordinates (O(N) for a box several diameters wide;
//! all pairs and 27 images when the box is narrower than three cutoffs).

use nalgebra::{Matrix3, Vector3};

use crate::io::assembly::branch_vector;

/// A pair found: particles p < q, q's image shift, gap `|l| − (R_p + R_q)` and its rounding bound.
#[derive(Clone, Debug, PartialEq)]
pub struct Pair {
    pub p: usize,
    pub q: usize,
    pub shift: [i32; 3],
    pub gap: f64,
    pub bound: f64,
}

/// Every pair with `gap ≤ max(margin, bound)`, with `bound(p, q, n)` the gap the file's rounding can hide
/// along the unit normal `n`; `margin` widens the search (the user's `--max-gap`).
pub fn overlapping_pairs(
    position: &[Vector3<f64>],
    radius: &[f64],
    cell: &Matrix3<f64>,
    bound: impl Fn(usize, usize, &Vector3<f64>, [i32; 3]) -> f64,
) -> Vec<Pair> {
    overlapping_pairs_within(position, radius, cell, 0.0, bound)
}

/// As `overlapping_pairs`, also keeping pairs with gap up to `margin`.
pub fn overlapping_pairs_within(
    position: &[Vector3<f64>],
    radius: &[f64],
    cell: &Matrix3<f64>,
    margin: f64,
    bound: impl Fn(usize, usize, &Vector3<f64>, [i32; 3]) -> f64,
) -> Vec<Pair> {
    let n = position.len();
    let inverse = cell.try_inverse().expect("the caller checked the cell");
    let rmax = radius.iter().cloned().fold(0.0, f64::max);
    // The largest bound any pair can have (|n_k| ≤ 1) widens the search so no ambiguous pair is missed.
    let widest = (0..n)
        .map(|i| bound(i, i, &Vector3::new(1.0, 1.0, 1.0), [1, 1, 1]) / 2.0)
        .fold(0.0, f64::max)
        * 2.0;
    let cutoff = 2.0 * rmax + margin.max(widest) + 1e-9 * 2.0 * rmax;
    // Distance between opposite faces along each lattice direction: V / |a_k × a_l|.
    let volume = cell.determinant().abs();
    let bins: [usize; 3] = [0, 1, 2].map(|j| {
        let (a, b) = (cell.column((j + 1) % 3), cell.column((j + 2) % 3));
        let width = volume / a.cross(&b).norm();
        (width / cutoff).floor() as usize
    });
    let mut out = Vec::new();
    let consider = |i: usize, j: usize, s: [i32; 3], out: &mut Vec<Pair>| {
        let l = branch_vector(&position[i], &position[j], cell, s);
        let length = l.norm();
        let gap = length - radius[i] - radius[j];
        if gap > cutoff - 2.0 * rmax || length == 0.0 {
            return;
        }
        let b = bound(i, j, &(l / length), s);
        if gap <= margin.max(b).max(1e-9 * (radius[i] + radius[j])) {
            out.push(Pair {
                p: i,
                q: j,
                shift: s,
                gap,
                bound: b,
            });
        }
    };
    if bins.iter().any(|&b| b < 3) {
        // Small box: every pair, every image within one cell (a cutoff below the face widths' third is
        // not guaranteed here, so search ±2 images).
        // (Self-contacts of a particle with its own image are not contacts of the model.)
        for i in 0..n {
            for j in i + 1..n {
                for a in -2..=2 {
                    for b in -2..=2 {
                        for c in -2..=2 {
                            consider(i, j, [a, b, c], &mut out);
                        }
                    }
                }
            }
        }
        return out;
    }
    // Wrap each position into the cell: f = H⁻¹ x = w + frac, w integer.
    let mut wrap = Vec::with_capacity(n);
    let mut bin_of = Vec::with_capacity(n);
    let total = bins[0] * bins[1] * bins[2];
    let mut heads: Vec<Vec<usize>> = vec![Vec::new(); total];
    for x in position {
        let f = inverse * x;
        let w = [0, 1, 2].map(|k| f[k].floor());
        let b = [0, 1, 2].map(|k| (((f[k] - w[k]) * bins[k] as f64) as usize).min(bins[k] - 1));
        wrap.push(w.map(|v| v as i32));
        bin_of.push(b);
    }
    for (i, b) in bin_of.iter().enumerate() {
        heads[(b[0] * bins[1] + b[1]) * bins[2] + b[2]].push(i);
    }
    for i in 0..n {
        let bi = bin_of[i];
        for d0 in -1i64..=1 {
            for d1 in -1i64..=1 {
                for d2 in -1i64..=1 {
                    let d = [d0, d1, d2];
                    let mut t = [0i32; 3];
                    let mut bj = [0usize; 3];
                    for k in 0..3 {
                        let raw = bi[k] as i64 + d[k];
                        let m = bins[k] as i64;
                        t[k] = raw.div_euclid(m) as i32;
                        bj[k] = raw.rem_euclid(m) as usize;
                    }
                    for &j in &heads[(bj[0] * bins[1] + bj[1]) * bins[2] + bj[2]] {
                        if j <= i {
                            continue;
                        }
                        // l = (x_j − H w_j + H t) − (x_i − H w_i) = x_j − x_i + H (t + w_i − w_j).
                        let s = [0, 1, 2].map(|k| t[k] + wrap[i][k] - wrap[j][k]);
                        consider(i, j, s, &mut out);
                    }
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The cell list finds exactly the pairs of the all-pairs search, on a box wide enough for it.
    #[test]
    fn cell_list_equals_all_pairs() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let cell = Matrix3::new(12.0, 1.5, 0.0, 0.0, 11.0, -1.0, 0.0, 0.0, 13.0);
        let n = 300;
        let position: Vec<Vector3<f64>> = (0..n)
            .map(|_| {
                // Some positions outside the cell, as unwrapped dumps have them.
                cell * Vector3::new(
                    rng.random_range(-1.0..2.0),
                    rng.random_range(0.0..1.0),
                    rng.random_range(0.0..1.0),
                )
            })
            .collect();
        let radius: Vec<f64> = (0..n).map(|_| rng.random_range(0.8..1.2)).collect();
        let mut fast = overlapping_pairs(&position, &radius, &cell, |_, _, _, _| 0.0);
        let mut slow = Vec::new();
        let inverse = cell.try_inverse().unwrap();
        for i in 0..n {
            for j in i + 1..n {
                let f = inverse * (position[j] - position[i]);
                let base = [0, 1, 2].map(|k| -f[k].round() as i32);
                for a in -1..=1 {
                    for b in -1..=1 {
                        for c in -1..=1 {
                            let s = [base[0] + a, base[1] + b, base[2] + c];
                            let l = branch_vector(&position[i], &position[j], &cell, s);
                            let gap = l.norm() - radius[i] - radius[j];
                            if gap <= 1e-9 * (radius[i] + radius[j]) {
                                slow.push((i, j, s));
                            }
                        }
                    }
                }
            }
        }
        fast.sort_by_key(|a| (a.p, a.q, a.shift));
        slow.sort();
        assert!(slow.len() > 50, "the test needs contacts: {}", slow.len());
        assert_eq!(
            fast.iter().map(|p| (p.p, p.q, p.shift)).collect::<Vec<_>>(),
            slow
        );
    }
}
