//! LAMMPS `write_data` files of `atom_style sphere`: the header's box (`xlo xhi`, …, optional
//! `xy xz yz`) and the `Atoms` section `id type diameter density x y z [ix iy iz]`; contacts from
//! geometry.

use std::path::Path;

use nalgebra::{Matrix3, Vector3};

use super::{Digits, ImportError, Particles, error_of, read_text, words};

fn malformed(path: &Path, line: usize, message: impl Into<String>) -> ImportError {
    ImportError::Malformed {
        path: path.to_path_buf(),
        line,
        message: message.into(),
    }
}

/// Reads a data file's particles and cell.
pub fn read(path: &Path) -> Result<Particles, ImportError> {
    let text = read_text(path)?;
    let lines: Vec<&str> = text.lines().collect();
    let mut atoms_count: Option<usize> = None;
    let mut lo_hi = [[f64::NAN; 2]; 3];
    let mut tilt = [0.0; 3];
    let mut digits = Digits::default();
    let mut box_digits = Digits::default();
    let mut box_written = Vec::new();
    let mut k = 1; // line 1 is a title
    let mut atoms_at = None;
    let mut style_ok = true;
    while k < lines.len() {
        let raw = lines[k];
        let line = raw.split('#').next().unwrap_or("").trim();
        let w = words(line);
        let num = |i: usize| -> Result<f64, ImportError> {
            w[i].parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| malformed(path, k + 1, format!("`{}` is not a finite number", w[i])))
        };
        if w.len() == 2 && w[1] == "atoms" {
            atoms_count =
                Some(w[0].parse().map_err(|_| {
                    malformed(path, k + 1, "the number of atoms is not an integer")
                })?);
        } else if w.len() == 4 && w[3].ends_with("hi") && w[2].ends_with("lo") {
            let d = match w[2] {
                "xlo" => 0,
                "ylo" => 1,
                "zlo" => 2,
                _ => return Err(malformed(path, k + 1, format!("unknown box line `{line}`"))),
            };
            lo_hi[d] = [num(0)?, num(1)?];
            box_digits.number(w[0]);
            box_digits.number(w[1]);
            box_written.extend([w[0], w[1]].map(crate::io::precision::written));
        } else if w.len() == 6 && w[3..] == ["xy", "xz", "yz"] {
            tilt = [num(0)?, num(1)?, num(2)?];
        } else if w.first() == Some(&"Atoms") {
            // `Atoms # sphere` names the style; refuse another one explicitly.
            if let Some(style) = raw.split('#').nth(1) {
                style_ok = style.trim() == "sphere";
            }
            atoms_at = Some(k);
            break;
        }
        k += 1;
    }
    let at = atoms_at
        .ok_or_else(|| malformed(path, lines.len() + 1, "no `Atoms` section (truncated?)"))?;
    if !style_ok {
        return Err(malformed(
            path,
            at + 1,
            "the Atoms section is not `atom_style sphere` (id type diameter density x y z)",
        ));
    }
    let n = atoms_count.ok_or_else(|| malformed(path, 2, "no `N atoms` line in the header"))?;
    if lo_hi.iter().flatten().any(|x| x.is_nan()) {
        return Err(malformed(
            path,
            at + 1,
            "the header lacks one of `xlo xhi`, `ylo yhi`, `zlo zhi`",
        ));
    }
    let cell = Matrix3::new(
        lo_hi[0][1] - lo_hi[0][0],
        tilt[0],
        tilt[1],
        0.0,
        lo_hi[1][1] - lo_hi[1][0],
        tilt[2],
        0.0,
        0.0,
        lo_hi[2][1] - lo_hi[2][0],
    );
    let mut rows = Vec::with_capacity(n);
    let mut k = at + 1;
    while rows.len() < n {
        let Some(raw) = lines.get(k) else {
            return Err(malformed(
                path,
                k + 1,
                format!(
                    "the Atoms section ends after {} of {n} atoms (truncated?)",
                    rows.len()
                ),
            ));
        };
        let line = raw.split('#').next().unwrap_or("").trim();
        k += 1;
        if line.is_empty() {
            continue;
        }
        let w = words(line);
        if w.len() != 7 && w.len() != 10 {
            return Err(malformed(
                path,
                k,
                format!(
                    "expected `id type diameter density x y z [ix iy iz]`, found {} values",
                    w.len()
                ),
            ));
        }
        let id: i64 = w[0]
            .parse()
            .map_err(|_| malformed(path, k, format!("id `{}` is not an integer", w[0])))?;
        let mut v = [(0.0, None); 4];
        for (slot, i) in v.iter_mut().zip([4, 5, 6, 2]) {
            *slot = digits.number(w[i]).ok_or_else(|| {
                malformed(
                    path,
                    k,
                    format!("atom {id}: `{}` is not a finite number", w[i]),
                )
            })?;
        }
        for flag in w.iter().skip(7) {
            flag.parse::<i64>().map_err(|_| {
                malformed(
                    path,
                    k,
                    format!("atom {id}: image flag `{flag}` is not an integer"),
                )
            })?;
        }
        rows.push((id, v));
    }
    let d = digits.limited();
    let mut p = Particles {
        path: path.to_path_buf(),
        ids: Vec::new(),
        position: Vec::new(),
        radius: Vec::new(),
        position_error: Vec::new(),
        radius_error: Vec::new(),
        cell,
        // Each length is hi − lo of two rounded bounds.
        cell_error: box_digits.limited().map_or(0.0, |bd| {
            2.0 * box_written
                .iter()
                .map(|w| error_of(*w, Some(bd)))
                .fold(0.0, f64::max)
        }),
        digits: d,
        // Radii are half the diameters: their digits are no longer the file's.
        transformed: true,
    };
    for (id, v) in rows {
        p.ids.push(id);
        p.position.push(Vector3::new(v[0].0, v[1].0, v[2].0));
        p.position_error.push(Vector3::new(
            error_of(v[0].1, d),
            error_of(v[1].1, d),
            error_of(v[2].1, d),
        ));
        p.radius.push(v[3].0 / 2.0);
        p.radius_error.push(error_of(v[3].1, d) / 2.0);
    }
    Ok(p)
}
