//! Transformations of an assembly under which the moduli are invariant or covariant: replication of the
//! cell, rigid translation and rotation, scaling of lengths, relabelling and contact reversal.

use nalgebra::{Matrix3, Vector3};

use crate::io::assembly::{Assembly, Contact, ExtraColumns};

/// The assembly repeated `n[0] × n[1] × n[2]` times: cell `H' = H diag(n)`, every contact copied with
/// its image shift re-expressed in the larger cell. Extra columns are dropped (they describe the original).
pub fn replicate(a: &Assembly, n: [usize; 3]) -> Assembly {
    let np = a.particles.len();
    let copies: Vec<[i32; 3]> = (0..n[0])
        .flat_map(|i| {
            (0..n[1]).flat_map(move |j| (0..n[2]).map(move |k| [i as i32, j as i32, k as i32]))
        })
        .collect();
    let copy_index = |t: [i32; 3]| ((t[0] as usize * n[1]) + t[1] as usize) * n[2] + t[2] as usize;
    let max_id = a.particles.iter().map(|p| p.id).max().unwrap_or(0);
    let mut particles = Vec::with_capacity(np * copies.len());
    for (ci, t) in copies.iter().enumerate() {
        let offset = a.cell * Vector3::new(t[0] as f64, t[1] as f64, t[2] as f64);
        for p in &a.particles {
            let mut p = p.clone();
            p.position += offset;
            p.id += ci as i64 * (max_id + 1);
            particles.push(p);
        }
    }
    let mut contacts = Vec::with_capacity(a.contacts.len() * copies.len());
    let ni = n.map(|x| x as i32);
    for t in &copies {
        for c in &a.contacts {
            // q's image t + s lies in copy (t + s) mod n of the big cell shifted by floor((t + s) / n).
            let target: [i32; 3] = std::array::from_fn(|k| t[k] + c.shift[k]);
            let local: [i32; 3] = std::array::from_fn(|k| target[k].rem_euclid(ni[k]));
            let shift: [i32; 3] = std::array::from_fn(|k| target[k].div_euclid(ni[k]));
            contacts.push(Contact {
                p: copy_index(*t) * np + c.p,
                q: copy_index(local) * np + c.q,
                shift,
            });
        }
    }
    let scale = Matrix3::from_diagonal(&Vector3::new(n[0] as f64, n[1] as f64, n[2] as f64));
    Assembly {
        particles,
        contacts,
        cell: a.cell * scale,
        meta: a.meta.clone(),
        particle_extra: ExtraColumns::default(),
        contact_extra: ExtraColumns::default(),
    }
}

/// The same periodic network described with another cell basis `H' = H U` (U integer, det ±1): image
/// shifts become `U⁻¹ s`, so every branch vector is unchanged. A sheared (triclinic) description of an
/// orthogonal packing, for invariance checks.
pub fn rebase(a: &Assembly, u: [[i32; 3]; 3]) -> Option<Assembly> {
    let um = Matrix3::from_fn(|i, j| u[i][j] as f64);
    let det = um.determinant();
    if (det.abs() - 1.0).abs() > 1e-12 {
        return None;
    }
    let inv = um.try_inverse()?;
    let mut out = a.clone();
    out.cell = a.cell * um;
    for c in &mut out.contacts {
        let s = Vector3::new(c.shift[0] as f64, c.shift[1] as f64, c.shift[2] as f64);
        let t = inv * s;
        c.shift = [t.x.round() as i32, t.y.round() as i32, t.z.round() as i32];
    }
    Some(out)
}

/// Every position moved by `t`.
pub fn translate(a: &Assembly, t: Vector3<f64>) -> Assembly {
    let mut out = a.clone();
    for p in &mut out.particles {
        p.position += t;
    }
    out
}

/// Positions and cell rotated by the orthogonal matrix `q` (branch vectors become `q l`).
pub fn rotate(a: &Assembly, q: &Matrix3<f64>) -> Assembly {
    let mut out = a.clone();
    for p in &mut out.particles {
        p.position = q * p.position;
    }
    out.cell = q * a.cell;
    out
}

/// Every length (positions, radii, cell) multiplied by `lambda`.
pub fn scale(a: &Assembly, lambda: f64) -> Assembly {
    let mut out = a.clone();
    for p in &mut out.particles {
        p.position *= lambda;
        p.radius *= lambda;
    }
    out.cell *= lambda;
    out
}

/// Particles reordered by `order` (new index i holds old particle `order[i]`) with new ids `new_id(old)`,
/// and every contact for which `reverse(k)` holds written as (q, p, −s).
pub fn relabel(
    a: &Assembly,
    order: &[usize],
    new_id: impl Fn(i64) -> i64,
    reverse: impl Fn(usize) -> bool,
) -> Assembly {
    let mut position_of = vec![0; order.len()];
    for (i, &old) in order.iter().enumerate() {
        position_of[old] = i;
    }
    let particles = order
        .iter()
        .map(|&old| {
            let mut p = a.particles[old].clone();
            p.id = new_id(p.id);
            p
        })
        .collect();
    let contacts = a
        .contacts
        .iter()
        .enumerate()
        .map(|(k, c)| {
            let (p, q) = (position_of[c.p], position_of[c.q]);
            if reverse(k) {
                Contact {
                    p: q,
                    q: p,
                    shift: c.shift.map(|s| -s),
                }
            } else {
                Contact {
                    p,
                    q,
                    shift: c.shift,
                }
            }
        })
        .collect();
    Assembly {
        particles,
        contacts,
        cell: a.cell,
        meta: a.meta.clone(),
        particle_extra: ExtraColumns::default(),
        contact_extra: ExtraColumns::default(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::synth::{Lattice, lattice};

    #[test]
    fn replication_keeps_every_branch_vector() {
        let a = crate::model::synth::perturb(
            &lattice(Lattice::FaceCentredCubic, 2, 1.0).unwrap(),
            0.02,
            1.05,
            4,
        );
        let r = replicate(&a, [2, 1, 3]);
        assert_eq!(r.particles.len(), 6 * a.particles.len());
        assert_eq!(r.contacts.len(), 6 * a.contacts.len());
        for (k, c) in r.contacts.iter().enumerate() {
            let original = &a.contacts[k % a.contacts.len()];
            assert!((r.branch(c) - a.branch(original)).norm() < 1e-12);
        }
    }
}
