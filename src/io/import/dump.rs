//! LAMMPS / LIGGGHTS text dumps: `dump custom` (atoms) and `dump local` (entries of `compute
//! pair/gran/local`). Frames are `ITEM: TIMESTEP`, `ITEM: NUMBER OF ATOMS|ENTRIES`, `ITEM: BOX BOUNDS`
//! (orthogonal, or triclinic with `xy xz yz`), then `ITEM: ATOMS|ENTRIES <columns>` and the rows.

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Vector3};

use super::{Digits, ImportError, Listed, Particles, error_of, read_text, words};
use crate::io::assembly::ExtraColumns;

/// One frame of a dump: its timestep, box, column names and rows (with their 1-based line numbers).
#[derive(Clone, Debug)]
pub struct Frame<'a> {
    pub timestep: i64,
    /// H (columns: a = (lx,0,0), b = (xy,ly,0), c = (xz,yz,lz)) and the origin (xlo, ylo, zlo).
    pub cell: Matrix3<f64>,
    pub origin: Vector3<f64>,
    /// Rounding error of the box lengths/tilts (LIGGGHTS writes the bounds with `%g`).
    pub cell_error: f64,
    pub columns: Vec<String>,
    pub rows: Vec<(usize, &'a str)>,
}

fn malformed(path: &Path, line: usize, message: impl Into<String>) -> ImportError {
    ImportError::Malformed {
        path: path.to_path_buf(),
        line,
        message: message.into(),
    }
}

/// Every frame of a dump text; `kind` is `ATOMS` or `ENTRIES`. Truncated frames are errors at the line
/// where the data stops.
pub fn frames<'a>(path: &Path, text: &'a str, kind: &str) -> Result<Vec<Frame<'a>>, ImportError> {
    let lines: Vec<&str> = text.lines().collect();
    let mut k = 0;
    let mut out = Vec::new();
    let end = lines.len();
    let expect = |k: usize, what: &str| -> Result<&'a str, ImportError> {
        match lines.get(k) {
            Some(l) if l.trim_start().starts_with(what) => Ok(lines[k]),
            Some(l) => Err(malformed(
                path,
                k + 1,
                format!("expected `{what}`, found `{}`", l.trim()),
            )),
            None => Err(malformed(
                path,
                k + 1,
                format!("the file ends where `{what}` was expected (truncated?)"),
            )),
        }
    };
    let value_line = |k: usize, what: &str| -> Result<&'a str, ImportError> {
        lines.get(k).copied().ok_or_else(|| {
            malformed(
                path,
                k + 1,
                format!("the file ends before the {what} (truncated?)"),
            )
        })
    };
    while k < end {
        if lines[k].trim().is_empty() {
            k += 1;
            continue;
        }
        expect(k, "ITEM: TIMESTEP")?;
        let timestep: i64 = value_line(k + 1, "timestep")?
            .trim()
            .parse()
            .map_err(|_| malformed(path, k + 2, "the timestep is not an integer"))?;
        expect(k + 2, "ITEM: NUMBER OF")?;
        let count: usize = value_line(k + 3, "count")?
            .trim()
            .parse()
            .map_err(|_| malformed(path, k + 4, "the number of rows is not an integer"))?;
        let header = expect(k + 4, "ITEM: BOX BOUNDS")?;
        let triclinic = header.contains("xy");
        let mut bounds = [[0.0f64; 3]; 3];
        let mut digits = Digits::default();
        let mut cell_error: f64 = 0.0;
        let mut box_written = Vec::new();
        for (d, row) in bounds.iter_mut().enumerate() {
            let line = value_line(k + 5 + d, "box bounds")?;
            let w = words(line);
            let need = if triclinic { 3 } else { 2 };
            if w.len() < need {
                return Err(malformed(
                    path,
                    k + 6 + d,
                    format!(
                        "expected {need} numbers of the box bounds, found `{}`",
                        line.trim()
                    ),
                ));
            }
            for (c, slot) in row.iter_mut().take(need).enumerate() {
                let (x, written) = digits.number(w[c]).ok_or_else(|| {
                    malformed(
                        path,
                        k + 6 + d,
                        format!("box bound `{}` is not a finite number", w[c]),
                    )
                })?;
                *slot = x;
                box_written.push(written);
            }
        }
        // The box's own precision (LIGGGHTS writes the bounds with %g): each length is a difference of
        // two rounded bounds, so it carries twice their rounding.
        if let Some(d) = digits.limited() {
            for w in &box_written {
                cell_error = cell_error.max(2.0 * error_of(*w, Some(d)));
            }
        }
        let (xy, xz, yz) = if triclinic {
            (bounds[0][2], bounds[1][2], bounds[2][2])
        } else {
            (0.0, 0.0, 0.0)
        };
        // LAMMPS writes the bounding box of a triclinic cell: undo the tilt extension.
        let (xlo, xhi) = (
            bounds[0][0] - 0.0f64.min(xy).min(xz).min(xy + xz),
            bounds[0][1] - 0.0f64.max(xy).max(xz).max(xy + xz),
        );
        let (ylo, yhi) = (bounds[1][0] - 0.0f64.min(yz), bounds[1][1] - 0.0f64.max(yz));
        let (zlo, zhi) = (bounds[2][0], bounds[2][1]);
        let cell = Matrix3::new(xhi - xlo, xy, xz, 0.0, yhi - ylo, yz, 0.0, 0.0, zhi - zlo);
        let columns_line = expect(k + 8, &format!("ITEM: {kind}"))?;
        let columns: Vec<String> = words(columns_line)
            .into_iter()
            .skip(2)
            .map(str::to_string)
            .collect();
        let first = k + 9;
        if first + count > end {
            return Err(malformed(
                path,
                end + 1,
                format!(
                    "frame of timestep {timestep} announces {count} rows but the file ends after {} (truncated?)",
                    end - first.min(end)
                ),
            ));
        }
        let rows = (first..first + count).map(|i| (i + 1, lines[i])).collect();
        out.push(Frame {
            timestep,
            cell,
            origin: Vector3::new(xlo, ylo, zlo),
            cell_error,
            columns,
            rows,
        });
        k = first + count;
    }
    if out.is_empty() {
        return Err(malformed(
            path,
            1,
            "no `ITEM: TIMESTEP` frame: not a LAMMPS/LIGGGHTS dump",
        ));
    }
    Ok(out)
}

/// The frame of timestep `step`, or the last frame.
pub fn select<'a, 'b>(
    path: &Path,
    frames: &'b [Frame<'a>],
    step: Option<i64>,
) -> Result<&'b Frame<'a>, ImportError> {
    match step {
        None => Ok(frames.last().expect("frames() returns at least one")),
        Some(s) => frames
            .iter()
            .find(|f| f.timestep == s)
            .ok_or_else(|| ImportError::Invalid {
                path: path.to_path_buf(),
                message: format!(
                    "no frame of timestep {s} (timesteps: {})",
                    frames
                        .iter()
                        .map(|f| f.timestep.to_string())
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            }),
    }
}

/// Particles of a `dump custom` frame: columns in any order, `id`, one of `x y z` / `xu yu zu` /
/// `xs ys zs`, `radius` or `diameter`; image flags `ix iy iz` are checked to be integers (contact images
/// come from the minimum image, checked against the radii); other columns are ignored.
pub fn atoms(path: &Path, frame: &Frame) -> Result<Particles, ImportError> {
    let col = |name: &str| frame.columns.iter().position(|c| c == name);
    let missing = |what: &str| {
        malformed(
            path,
            frame.rows.first().map_or(1, |r| r.0) - 1,
            format!(
                "the ATOMS columns ({}) have no {what}",
                frame.columns.join(" ")
            ),
        )
    };
    let id = col("id").ok_or_else(|| missing("`id`"))?;
    let (coords, scaled) = if let (Some(a), Some(b), Some(c)) = (col("x"), col("y"), col("z")) {
        ([a, b, c], false)
    } else if let (Some(a), Some(b), Some(c)) = (col("xu"), col("yu"), col("zu")) {
        ([a, b, c], false)
    } else if let (Some(a), Some(b), Some(c)) = (col("xs"), col("ys"), col("zs")) {
        ([a, b, c], true)
    } else {
        return Err(missing("positions (`x y z`, `xu yu zu` or `xs ys zs`)"));
    };
    let (size, diameter) = match (col("radius"), col("diameter")) {
        (Some(r), _) => (r, false),
        (None, Some(d)) => (d, true),
        _ => return Err(missing("`radius` or `diameter`")),
    };
    let images = [col("ix"), col("iy"), col("iz")];
    let mut digits = Digits::default();
    let mut ids = Vec::with_capacity(frame.rows.len());
    let mut raw = Vec::with_capacity(frame.rows.len());
    for &(line, text) in &frame.rows {
        let w = words(text);
        if w.len() != frame.columns.len() {
            return Err(malformed(
                path,
                line,
                format!("{} values for {} columns", w.len(), frame.columns.len()),
            ));
        }
        let atom: i64 = w[id]
            .parse()
            .map_err(|_| malformed(path, line, format!("id `{}` is not an integer", w[id])))?;
        for i in images.iter().flatten() {
            w[*i].parse::<i64>().map_err(|_| {
                malformed(
                    path,
                    line,
                    format!("atom {atom}: image flag `{}` is not an integer", w[*i]),
                )
            })?;
        }
        let mut v = [(0.0, None); 4];
        for (slot, &c) in v.iter_mut().zip(coords.iter().chain([size].iter())) {
            *slot = digits.number(w[c]).ok_or_else(|| {
                malformed(
                    path,
                    line,
                    format!(
                        "atom {atom}: `{}` ({}) is not a finite number",
                        w[c], frame.columns[c]
                    ),
                )
            })?;
        }
        ids.push(atom);
        raw.push(v);
    }
    let d = digits.limited();
    let h = frame.cell;
    let habs = h.abs();
    let mut particles = Particles {
        path: path.to_path_buf(),
        ids,
        position: Vec::new(),
        radius: Vec::new(),
        position_error: Vec::new(),
        radius_error: Vec::new(),
        cell: h,
        cell_error: frame.cell_error,
        digits: d,
        transformed: scaled || diameter || frame.cell_error > 0.0,
    };
    for v in &raw {
        let x = Vector3::new(v[0].0, v[1].0, v[2].0);
        let e = Vector3::new(
            error_of(v[0].1, d),
            error_of(v[1].1, d),
            error_of(v[2].1, d),
        );
        let (position, error) = if scaled {
            (frame.origin + h * x, habs * e + x.abs() * frame.cell_error)
        } else {
            (x, e)
        };
        let (r, er) = (v[3].0, error_of(v[3].1, d));
        let (r, er) = if diameter {
            (r / 2.0, er / 2.0)
        } else {
            (r, er)
        };
        particles.position.push(position);
        particles.position_error.push(error);
        particles.radius.push(r);
        particles.radius_error.push(er);
    }
    Ok(particles)
}

/// The columns of `compute pair/gran/local` for its keywords, in the order LIGGGHTS writes them (fixed
/// by the compute, whatever the keyword order): `pos` 6, `vel` 6, `id` 3, `force` 3, `force_normal` 3,
/// `force_tangential` 3, `torque` 3, `history` (3, or `history:N`), `contactArea` 1, `delta` 1,
/// `contactPoint` 3, `heatFlux` 1. Without keywords the compute writes pos vel id force torque history
/// contactArea delta. Returns the 1-based column of id1, id2, fx, delta (if present).
pub fn keyword_columns(keywords: &[String]) -> Result<KeywordColumns, String> {
    const ORDER: [(&str, usize); 12] = [
        ("pos", 6),
        ("vel", 6),
        ("id", 3),
        ("force", 3),
        ("force_normal", 3),
        ("force_tangential", 3),
        ("torque", 3),
        ("history", 3),
        ("contactArea", 1),
        ("delta", 1),
        ("contactPoint", 3),
        ("heatFlux", 1),
    ];
    let default = [
        "pos",
        "vel",
        "id",
        "force",
        "torque",
        "history",
        "contactArea",
        "delta",
    ];
    let given: Vec<(String, Option<usize>)> = if keywords.is_empty() {
        default.iter().map(|k| (k.to_string(), None)).collect()
    } else {
        keywords
            .iter()
            .map(|k| match k.split_once(':') {
                Some((name, n)) => n
                    .parse()
                    .map(|n| (name.to_string(), Some(n)))
                    .map_err(|_| format!("--contact-keywords `{k}`: expected NAME or history:N")),
                None => Ok((k.clone(), None)),
            })
            .collect::<Result<_, _>>()?
    };
    for (name, _) in &given {
        if !ORDER.iter().any(|(o, _)| o == name) {
            return Err(format!(
                "--contact-keywords: unknown keyword `{name}` (pair/gran/local knows {})",
                ORDER.map(|o| o.0).join(", ")
            ));
        }
    }
    let mut at = 1;
    let mut out = KeywordColumns::default();
    for (name, width) in ORDER {
        let Some((_, n)) = given.iter().find(|(g, _)| g == name) else {
            continue;
        };
        match name {
            "id" => out.id = Some(at),
            "force" => out.force = Some(at),
            "delta" => out.delta = Some(at),
            _ => {}
        }
        at += n.unwrap_or(width);
    }
    if out.id.is_none() {
        return Err(
            "--contact-keywords must include `id`: the pairs are identified by the atom ids".into(),
        );
    }
    out.total = at - 1;
    Ok(out)
}

/// Where the values of interest sit among the compute's columns (1-based, as in `c_X[k]`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct KeywordColumns {
    pub id: Option<usize>,
    pub force: Option<usize>,
    pub delta: Option<usize>,
    pub total: usize,
}

/// The contacts of a `dump local` frame of `compute pair/gran/local`. An ENTRIES column `c_X[k]` is the
/// compute's column k; forces (on i by j) and overlaps are kept as `fx,fy,fz` and `overlap`.
pub fn contacts(path: &Path, frame: &Frame, map: &KeywordColumns) -> Result<Listed, ImportError> {
    let header_line = frame.rows.first().map_or(1, |r| r.0 - 1);
    // Position in the row of compute column k: from `name[k]`, else the k-th column.
    let bracket =
        |c: &str| -> Option<usize> { c.rsplit_once('[')?.1.strip_suffix(']')?.parse().ok() };
    let indexed: Vec<Option<usize>> = frame.columns.iter().map(|c| bracket(c)).collect();
    let where_is = |k: usize| -> Result<usize, ImportError> {
        if indexed.iter().any(Option::is_some) {
            indexed.iter().position(|&i| i == Some(k))
        } else {
            (k <= frame.columns.len()).then(|| k - 1)
        }
        .ok_or_else(|| {
            malformed(path, header_line, format!(
                "no ENTRIES column for the compute's column {k} (columns: {}; check --contact-keywords)",
                frame.columns.join(" ")
            ))
        })
    };
    let id = map.id.expect("keyword_columns requires id");
    let (c1, c2) = (where_is(id)?, where_is(id + 1)?);
    let force = map.force.map(|f| [f, f + 1, f + 2].map(where_is));
    let force = match force {
        Some([a, b, c]) => Some([a?, b?, c?]),
        None => None,
    };
    let delta = map.delta.map(where_is).transpose()?;
    let mut names = Vec::new();
    if force.is_some() {
        names.extend(["fx", "fy", "fz"].map(String::from));
    }
    if delta.is_some() {
        names.push("overlap".into());
    }
    let mut listed = Listed {
        path: path.to_path_buf(),
        pairs: Vec::new(),
        extra: ExtraColumns {
            names,
            rows: Vec::new(),
        },
    };
    for &(line, text) in &frame.rows {
        let w = words(text);
        if w.len() != frame.columns.len() {
            return Err(malformed(
                path,
                line,
                format!("{} values for {} columns", w.len(), frame.columns.len()),
            ));
        }
        let id_of = |i: usize| -> Result<i64, ImportError> {
            let v: f64 = w[i].parse().map_err(|_| {
                malformed(path, line, format!("atom id `{}` is not a number", w[i]))
            })?;
            if v.fract() != 0.0 || !v.is_finite() {
                return Err(malformed(
                    path,
                    line,
                    format!("atom id `{}` is not an integer", w[i]),
                ));
            }
            Ok(v as i64)
        };
        let (a, b) = (id_of(c1)?, id_of(c2)?);
        let mut row = Vec::new();
        for i in force.iter().flatten().chain(delta.iter()) {
            w[*i]
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| {
                    malformed(
                        path,
                        line,
                        format!("contact {a}-{b}: `{}` is not a finite number", w[*i]),
                    )
                })?;
            row.push(w[*i].to_string());
        }
        listed.pairs.push((a, b, line));
        listed.extra.rows.push(row);
    }
    Ok(listed)
}

/// Reads `--atoms` (and `--contacts`) dumps at timestep `frame` (default: the last).
/// `box_from`: a `write_data` file whose box replaces the dump's (LIGGGHTS writes the dump's box with
/// only 6 digits; `write_data` keeps 17).
pub fn read(
    atoms_path: &Path,
    contacts_path: Option<&Path>,
    keywords: &[String],
    frame: Option<i64>,
    box_from: Option<&Path>,
) -> Result<(Particles, Option<Listed>, i64), ImportError> {
    let text = read_text(atoms_path)?;
    let all = frames(atoms_path, &text, "ATOMS")?;
    let f = select(atoms_path, &all, frame)?;
    let mut f = f.clone();
    if let Some(data) = box_from {
        let d = super::lammps_data::read(data)?;
        f.cell = d.cell;
        f.cell_error = d.cell_error;
    }
    let f = &f;
    let particles = atoms(atoms_path, f)?;
    let listed = match contacts_path {
        None => None,
        Some(cp) => {
            let map = keyword_columns(keywords).map_err(|message| ImportError::Invalid {
                path: PathBuf::from(cp),
                message,
            })?;
            let ctext = read_text(cp)?;
            let cframes = frames(cp, &ctext, "ENTRIES")?;
            let cf = select(cp, &cframes, Some(f.timestep)).or_else(|e| {
                // A single-frame contacts file (`write_dump`) belongs to whatever frame the atoms are.
                if cframes.len() == 1 {
                    Ok(&cframes[0])
                } else {
                    Err(e)
                }
            })?;
            Some(contacts(cp, cf, &map)?)
        }
    };
    Ok((particles, listed, f.timestep))
}
