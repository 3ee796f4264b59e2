//! The reference forces a prestressed probe starts from: the recorded `fx,fy,fz` columns, checked against
//! `kn δ`, or, when none are recorded, `kn δ` along the normals.

use serde_json::Value;

use super::DemError;
use crate::io::assembly::Assembly;

/// Recorded normal forces may differ from `kn δ` by YADE's unprojected shear force (≈ 3e-4 of it on
/// generate.py's packings, ~1e-4 of the mean force, see probe.py's check_listed_forces); a wrong kn or a
/// wrong sign differs by O(1). 1e-3 of the mean force separates the two.
const NORMAL_FORCE_TOLERANCE: f64 = 1e-3;

/// The assembly with `fx,fy,fz,overlap` columns in units of `kn` and `kn` in its meta.json: the recorded
/// forces when they agree with `kn δ` (refused, naming the contact and the numbers, when they do not), or
/// `−kn δ n` when none are recorded (with a note saying so).
pub fn with_reference_forces(
    assembly: &Assembly,
    kn: f64,
) -> Result<(Assembly, Option<String>), DemError> {
    let mut out = assembly.clone();
    out.meta.insert("kn".into(), Value::from(kn));
    let names = &assembly.contact_extra.names;
    let col = |name: &str| names.iter().position(|n| n == name);
    let geometry = |k: usize| {
        let c = &assembly.contacts[k];
        let l = assembly.branch(c);
        let r = l.norm();
        let delta = assembly.particles[c.p].radius + assembly.particles[c.q].radius - r;
        (l / r, delta)
    };
    let (Some(ix), Some(iy), Some(iz)) = (col("fx"), col("fy"), col("fz")) else {
        // No forces: the normal springs' own, kn δ, without tangential prestress.
        let mut extra = assembly.contact_extra.clone();
        for name in ["fx", "fy", "fz", "overlap"] {
            if !extra.names.iter().any(|n| n == name) {
                extra.names.push(name.into());
            }
        }
        let pos: Vec<usize> = ["fx", "fy", "fz", "overlap"]
            .map(|name| extra.names.iter().position(|n| n == name).expect("added"))
            .to_vec();
        extra.rows.resize(assembly.contacts.len(), Vec::new());
        for (k, row) in extra.rows.iter_mut().enumerate() {
            row.resize(extra.names.len(), String::new());
            let (n, delta) = geometry(k);
            let f = -n * (kn * delta);
            for (i, v) in [f.x, f.y, f.z, delta].into_iter().enumerate() {
                row[pos[i]] = format!("{v:?}");
            }
        }
        out.contact_extra = extra;
        return Ok((
            out,
            Some("contacts.csv records no forces: the reference forces are kn δ along the normals (no tangential prestress)".into()),
        ));
    };
    let mut worst = (0.0, 0usize, 0.0, 0.0);
    let mut mean = 0.0;
    let mut ratios = Vec::new();
    for (k, row) in assembly.contact_extra.rows.iter().enumerate() {
        let v = |i: usize| {
            row[i].parse::<f64>().map_err(|_| {
                DemError::BadRequest(format!(
                    "contacts.csv line {}: `{}` is not a number",
                    k + 2,
                    row[i]
                ))
            })
        };
        let f = nalgebra::Vector3::new(v(ix)?, v(iy)?, v(iz)?);
        let (n, delta) = geometry(k);
        let fn_ = f.dot(&n);
        mean += f.norm();
        if delta > 0.0 {
            ratios.push(-fn_ / delta);
        }
        let miss = (fn_ + kn * delta).abs();
        if miss > worst.0 {
            worst = (miss, k, -fn_, kn * delta);
        }
    }
    mean /= assembly.contacts.len().max(1) as f64;
    if worst.0 > NORMAL_FORCE_TOLERANCE * mean {
        ratios.sort_by(f64::total_cmp);
        let fit = ratios.get(ratios.len() / 2).copied().unwrap_or(f64::NAN);
        let c = &assembly.contacts[worst.1];
        return Err(DemError::BadRequest(format!(
            "contacts.csv line {} (particles {}-{}): the recorded normal force {:e} contradicts kn δ = {:e} (kn = {kn:e}; mean |f| {mean:e}); the recorded forces fit kn ≈ {fit:e}: give --kn, or fix meta.json's kn",
            worst.1 + 2,
            assembly.particles[c.p].id,
            assembly.particles[c.q].id,
            worst.2,
            worst.3,
        )));
    }
    if col("overlap").is_none() {
        out.contact_extra.names.push("overlap".into());
        for (k, row) in out.contact_extra.rows.iter_mut().enumerate() {
            row.push(format!("{:?}", geometry(k).1));
        }
    }
    Ok((out, None))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::synth::{Lattice, lattice};

    fn compressed() -> Assembly {
        let mut a = lattice(Lattice::FaceCentredCubic, 2, 1.0).unwrap();
        for p in &mut a.particles {
            p.radius = 1.001;
        }
        a
    }

    #[test]
    fn forces_from_overlaps_when_none_are_recorded() {
        let a = compressed();
        let (b, note) = with_reference_forces(&a, 2.0).unwrap();
        assert!(note.unwrap().contains("no forces"));
        assert_eq!(b.meta["kn"], 2.0);
        // Every fcc contact: δ = 2.002 − 2 = 0.002, |f| = kn δ = 0.004, pointing from q to p.
        let ix = b
            .contact_extra
            .names
            .iter()
            .position(|n| n == "fx")
            .unwrap();
        for (k, row) in b.contact_extra.rows.iter().enumerate() {
            let f: Vec<f64> = row[ix..ix + 3].iter().map(|x| x.parse().unwrap()).collect();
            let f = nalgebra::Vector3::new(f[0], f[1], f[2]);
            assert!((f.norm() - 0.004).abs() < 1e-12);
            assert!(f.dot(&b.branch(&b.contacts[k])) < 0.0);
        }
        // Recorded now, and consistent: read back unchanged with the same kn, refused with another.
        let (c, note) = with_reference_forces(&b, 2.0).unwrap();
        assert!(note.is_none());
        assert_eq!(c.contact_extra.rows, b.contact_extra.rows);
        let err = with_reference_forces(&b, 1.0).unwrap_err().to_string();
        assert!(
            err.contains("contradicts") && err.contains("kn ≈ 2"),
            "{err}"
        );
    }
}
