//! Importers of the files DEM users already have: LAMMPS/LIGGGHTS `dump custom` (+ `dump local` of
//! `compute pair/gran/local`), LAMMPS `write_data` (`atom_style sphere`) and the directory written by
//! `yade_scripts/export.py`. Each yields particles, a cell and (listed or geometric) contacts; `build`
//! turns them into a validated assembly, and `write` stores it atomically with its provenance.

pub mod dump;
pub mod geometric;
pub mod lammps_data;
pub mod yade_export;

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Vector3};
use serde_json::{Value, json};

use crate::io::assembly::{Assembly, AssemblyError, Contact, ExtraColumns, Particle};
use crate::io::precision::{self, DigitCount, Written};

/// Why a file could not be imported; every variant names the file, and the line where there is one.
#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    #[error("{path}: cannot read: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}:{line}: {message}")]
    Malformed {
        path: PathBuf,
        line: usize,
        message: String,
    },
    #[error("{path}: {message}")]
    Invalid { path: PathBuf, message: String },
    #[error(
        "{path}: {count} particle pairs are within the file's precision of touching (largest bound {bound:.3e}; e.g. {example}): whether they touch cannot be told from the file. Decide with --max-gap G (pairs with gap ≤ G are contacts; --max-gap 0 takes only the pairs that overlap as written)"
    )]
    Ambiguous {
        path: PathBuf,
        count: usize,
        bound: f64,
        example: String,
    },
    #[error(transparent)]
    Assembly(#[from] AssemblyError),
}

/// Particles as read from a source file, with the rounding error of every value (zero at full
/// precision) and the cell.
#[derive(Clone, Debug)]
pub struct Particles {
    /// The file the particles came from (for messages).
    pub path: PathBuf,
    pub ids: Vec<i64>,
    pub position: Vec<Vector3<f64>>,
    pub radius: Vec<f64>,
    /// Rounding error of each coordinate, as computed from the digits and the transformation applied.
    pub position_error: Vec<Vector3<f64>>,
    pub radius_error: Vec<f64>,
    /// H, columns the cell vectors.
    pub cell: Matrix3<f64>,
    /// Rounding error of each entry of H (LIGGGHTS writes the dump's box with `%g`): it enters the gap of
    /// a pair through its image shift only.
    pub cell_error: f64,
    /// Significant digits when they limit the precision (`io::precision`).
    pub digits: Option<u32>,
    /// Whether positions were computed (scaled or triclinic coordinates), so that `particles.csv` no longer
    /// shows the source's digits and the bound must be recorded in meta.json.
    pub transformed: bool,
}

/// Contacts listed by a source file, by particle id, with kept columns.
#[derive(Clone, Debug, Default)]
pub struct Listed {
    pub path: PathBuf,
    /// (id_i, id_j, line of the file).
    pub pairs: Vec<(i64, i64, usize)>,
    pub extra: ExtraColumns,
}

/// Where the contacts come from.
#[derive(Clone, Debug)]
pub enum Contacts {
    Listed(Listed),
    /// Every overlapping pair (`geometric`).
    Geometric,
}

/// What `build` decided, for the user.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct ImportSummary {
    pub particles: usize,
    pub contacts: usize,
    pub significant_digits: Option<u32>,
    /// Listed contacts with a positive gap accepted as rounding, and the largest such gap.
    pub accepted_gaps: usize,
    pub largest_gap: f64,
    /// Geometric mode: pairs within the precision of touching (decided by --max-gap).
    pub ambiguous: usize,
}

/// Digit counting over a file's values: the precision the writer used.
#[derive(Default)]
pub(crate) struct Digits {
    count: DigitCount,
}

impl Digits {
    /// Parses a number and records how it was written.
    pub(crate) fn number(&mut self, text: &str) -> Option<(f64, Option<Written>)> {
        let x: f64 = text.parse().ok().filter(|x: &f64| x.is_finite())?;
        let w = precision::written(text);
        if let Some(w) = w {
            self.count.add(w);
        }
        Some((x, w))
    }

    /// `Some(d)` for limited precision.
    pub(crate) fn limited(&self) -> Option<u32> {
        self.count.limited()
    }
}

/// The rounding error of a value written `w` in a file of `d` digits (0 at full precision).
pub(crate) fn error_of(w: Option<Written>, d: Option<u32>) -> f64 {
    match (w, d) {
        (Some(w), Some(d)) => precision::rounding(w, d),
        _ => 0.0,
    }
}

/// The one periodic image of q touching p (gap ≤ `allowed`): the image shifts around the minimum image,
/// all checked, so that a cell too small to tell images apart is an error rather than a guess.
fn touching_image(
    xp: &Vector3<f64>,
    xq: &Vector3<f64>,
    reach: f64,
    allowed: f64,
    cell: &Matrix3<f64>,
    inverse: &Matrix3<f64>,
) -> Result<[i32; 3], Vec<([i32; 3], f64)>> {
    let f = inverse * (xq - xp);
    let base = [0, 1, 2].map(|k| -f[k].round() as i32);
    let mut touching = Vec::new();
    let mut nearest = (base, f64::INFINITY);
    for a in -1..=1 {
        for b in -1..=1 {
            for c in -1..=1 {
                let s = [base[0] + a, base[1] + b, base[2] + c];
                let l = crate::io::assembly::branch_vector(xp, xq, cell, s);
                let gap = l.norm() - reach;
                if gap < nearest.1 {
                    nearest = (s, gap);
                }
                if gap <= allowed {
                    touching.push((s, gap));
                }
            }
        }
    }
    match touching.len() {
        1 => Ok(touching[0].0),
        0 => Err(vec![nearest]),
        _ => Err(touching),
    }
}

/// Turns imported particles and contacts into an assembly. `max_gap`: the user's `--max-gap` (absolute).
pub fn build(
    p: &Particles,
    contacts: &Contacts,
    max_gap: Option<f64>,
) -> Result<(Assembly, ImportSummary), ImportError> {
    let invalid = |path: &Path, message: String| ImportError::Invalid {
        path: path.to_path_buf(),
        message,
    };
    if p.ids.is_empty() {
        return Err(invalid(&p.path, "no particles".into()));
    }
    let inverse = p
        .cell
        .try_inverse()
        .ok_or_else(|| invalid(&p.path, "the box is singular".into()))?;
    let mut index = HashMap::new();
    for (i, &id) in p.ids.iter().enumerate() {
        if index.insert(id, i).is_some() {
            return Err(invalid(&p.path, format!("atom id {id} appears twice")));
        }
        if p.radius[i].is_nan() || p.radius[i] <= 0.0 {
            return Err(invalid(
                &p.path,
                format!("atom {id}: radius {} is not positive", p.radius[i]),
            ));
        }
    }
    // |n·δ(H s)| ≤ e Σ_k |n_k| Σ_j |s_j| for entries of H off by at most e.
    let bound = |i: usize, j: usize, n: &Vector3<f64>, s: [i32; 3]| {
        let images: f64 = s.iter().map(|v| v.abs() as f64).sum();
        precision::gap_bound(
            n,
            &p.position_error[i],
            &p.position_error[j],
            p.radius_error[i],
            p.radius_error[j],
        ) + p.cell_error * images * n.abs().sum()
    };
    let mut summary = ImportSummary {
        particles: p.ids.len(),
        significant_digits: p.digits,
        ..ImportSummary::default()
    };
    let mut list = Vec::new();
    let mut extra = ExtraColumns::default();
    let mut recorded_gap = max_gap.filter(|&g| g > 0.0);
    match contacts {
        Contacts::Listed(listed) => {
            extra.names = listed.extra.names.clone();
            for (k, &(a, b, line)) in listed.pairs.iter().enumerate() {
                let lookup = |id: i64| {
                    index
                        .get(&id)
                        .copied()
                        .ok_or_else(|| ImportError::Malformed {
                            path: listed.path.clone(),
                            line,
                            message: format!(
                                "contact {a}-{b}: atom id {id} is not in {}",
                                p.path.display()
                            ),
                        })
                };
                let (i, j) = (lookup(a)?, lookup(b)?);
                let reach = p.radius[i] + p.radius[j];
                // The rounding bound depends on the normal: take the largest over directions first
                // (|n_k| ≤ 1), then check the image found with its own normal.
                let loose = bound(i, j, &Vector3::new(1.0, 1.0, 1.0), [2, 2, 2]);
                let allowed = max_gap.unwrap_or(loose).max(1e-9 * reach);
                let s = touching_image(&p.position[i], &p.position[j], reach, allowed, &p.cell, &inverse)
                    .map_err(|images| ImportError::Malformed {
                        path: listed.path.clone(),
                        line,
                        message: match images.len() {
                            1 => format!(
                                "contact {a}-{b}: no periodic image of {b} touches {a} (nearest image {:?} has gap {:.3e}, {allowed:.3e} allowed; --max-gap to allow more)",
                                images[0].0, images[0].1
                            ),
                            _ => format!(
                                "contact {a}-{b}: {} periodic images of {b} touch {a} ({:?}): the box is too small to tell which one is meant",
                                images.len(),
                                images.iter().map(|x| x.0).collect::<Vec<_>>()
                            ),
                        },
                    })?;
                let l =
                    crate::io::assembly::branch_vector(&p.position[i], &p.position[j], &p.cell, s);
                let gap = l.norm() - reach;
                let exact = max_gap
                    .unwrap_or_else(|| bound(i, j, &(l / l.norm()), s))
                    .max(1e-9 * reach);
                if gap > exact {
                    return Err(ImportError::Malformed {
                        path: listed.path.clone(),
                        line,
                        message: format!(
                            "contact {a}-{b}: the particles do not touch: gap {gap:.3e}, {exact:.3e} allowed by the file's precision; --max-gap to allow more"
                        ),
                    });
                }
                if gap > 1e-9 * reach {
                    summary.accepted_gaps += 1;
                    summary.largest_gap = summary.largest_gap.max(gap);
                }
                list.push(Contact {
                    p: i,
                    q: j,
                    shift: s,
                });
                if let Some(row) = listed.extra.rows.get(k) {
                    extra.rows.push(row.clone());
                }
            }
            // Positions were computed: the reader cannot see the source's digits, so record the bound.
            if p.transformed
                && p.digits.is_some()
                && recorded_gap.is_none()
                && summary.accepted_gaps > 0
            {
                recorded_gap = Some(summary.largest_gap);
            }
        }
        Contacts::Geometric => {
            let margin = max_gap.unwrap_or(0.0);
            let found =
                geometric::overlapping_pairs_within(&p.position, &p.radius, &p.cell, margin, bound);
            let mut ambiguous = Vec::new();
            for pair in &found {
                let reach = p.radius[pair.p] + p.radius[pair.q];
                let certain =
                    pair.gap < -pair.bound || pair.gap <= 1e-9 * reach && pair.bound == 0.0;
                let undecided = !certain && pair.gap <= pair.bound;
                let take = match max_gap {
                    Some(g) => pair.gap <= g.max(if g == 0.0 { 0.0 } else { 1e-9 * reach }),
                    None => certain,
                };
                if undecided {
                    summary.ambiguous += 1;
                    ambiguous.push(pair);
                }
                if take {
                    list.push(Contact {
                        p: pair.p,
                        q: pair.q,
                        shift: pair.shift,
                    });
                    if pair.gap > 1e-9 * reach {
                        summary.accepted_gaps += 1;
                        summary.largest_gap = summary.largest_gap.max(pair.gap);
                    }
                }
            }
            if max_gap.is_none() && !ambiguous.is_empty() {
                let worst = ambiguous
                    .iter()
                    .max_by(|a, b| a.bound.total_cmp(&b.bound))
                    .expect("not empty");
                return Err(ImportError::Ambiguous {
                    path: p.path.clone(),
                    count: ambiguous.len(),
                    bound: worst.bound,
                    example: format!(
                        "atoms {}-{} gap {:.3e}",
                        p.ids[ambiguous[0].p], p.ids[ambiguous[0].q], ambiguous[0].gap
                    ),
                });
            }
            if recorded_gap.is_none() && summary.accepted_gaps > 0 {
                recorded_gap = Some(summary.largest_gap);
            }
        }
    }
    summary.contacts = list.len();
    let particles = (0..p.ids.len())
        .map(|i| Particle {
            id: p.ids[i],
            position: p.position[i],
            radius: p.radius[i],
        })
        .collect();
    let mut meta = serde_json::Map::new();
    if let Some(g) = recorded_gap {
        meta.insert("max_gap".into(), json!(g));
    }
    let assembly = Assembly {
        particles,
        contacts: list,
        cell: p.cell,
        meta,
        particle_extra: ExtraColumns::default(),
        contact_extra: extra,
    };
    Ok((assembly, summary))
}

/// SHA-256 of a file, hex.
pub fn file_sha256(path: &Path) -> Result<String, ImportError> {
    let bytes = std::fs::read(path).map_err(|source| ImportError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(crate::io::digest::sha256_hex(&bytes))
}

/// Writes the assembly atomically into `out` with a `provenance` block (format, source files with their
/// SHA-256, the command), then reads it back: the reader's checks are the import's acceptance test. A
/// killed import leaves the old `out` or the complete new one; the next import removes its temporaries.
pub fn write(
    mut assembly: Assembly,
    out: &Path,
    format: &str,
    sources: &[PathBuf],
    command: &str,
    details: Value,
) -> Result<(Assembly, crate::io::assembly::GapReport), ImportError> {
    let files = sources
        .iter()
        .map(|s| Ok(json!({"path": s.display().to_string(), "sha256": file_sha256(s)?})))
        .collect::<Result<Vec<_>, ImportError>>()?;
    assembly.meta.insert(
        "provenance".into(),
        json!({"import": format, "sources": files, "command": command, "details": details}),
    );
    // One import into `out` at a time, and a killed one's temporary directory goes first: every writer of
    // `out` holds this lock, so none of those temporaries can be in progress.
    let lock = crate::io::lock::EntryLock::acquire(out, |_| {}).map_err(|source| {
        AssemblyError::Write {
            path: crate::io::lock::lock_path(out),
            source,
        }
    })?;
    lock.remove_stale_temporaries(out);
    assembly.write_atomic(out)?;
    Ok(Assembly::read_reporting(out, Default::default())?)
}

/// Reads a file into a string, naming it on failure (every text format).
pub(crate) fn read_text(path: &Path) -> Result<String, ImportError> {
    std::fs::read_to_string(path).map_err(|source| ImportError::Read {
        path: path.to_path_buf(),
        source,
    })
}

/// Splits a line into whitespace-separated words (the dump formats).
pub(crate) fn words(line: &str) -> Vec<&str> {
    line.split_whitespace().collect()
}

/// The source formats.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// LAMMPS/LIGGGHTS `dump custom` (+ optional `dump local` of `compute pair/gran/local`).
    LiggghtsDump,
    /// LAMMPS `write_data`, `atom_style sphere`.
    LammpsData,
    /// The directory of `yade_scripts/export.py`.
    YadeExport,
}

/// One import, as the command line gives it.
#[derive(Clone, Debug)]
pub struct Request {
    pub format: Format,
    /// `--atoms` (dump, data) or the export directory (YADE).
    pub source: PathBuf,
    pub contacts: Option<PathBuf>,
    pub contact_keywords: Vec<String>,
    /// A `write_data` file whose box replaces the dump's (`--box`).
    pub box_from: Option<PathBuf>,
    /// Timestep of the frame (default: the last).
    pub frame: Option<i64>,
    pub max_gap: Option<f64>,
    pub out: PathBuf,
    /// The command line, for the provenance.
    pub command: String,
}

/// What an import produced: the assembly as read back from `out`, and what was decided.
#[derive(Clone, Debug)]
pub struct Outcome {
    pub assembly: Assembly,
    pub summary: ImportSummary,
    pub read_back: crate::io::assembly::GapReport,
}

/// Runs an import: reads the source, builds and validates the assembly, writes it atomically to `out`.
pub fn run(r: &Request) -> Result<Outcome, ImportError> {
    let (assembly, summary, sources, details) = match r.format {
        Format::LiggghtsDump => {
            if r.contacts.is_none() && !r.contact_keywords.is_empty() {
                return Err(ImportError::Invalid {
                    path: r.source.clone(),
                    message: "--contact-keywords needs --contacts".into(),
                });
            }
            let (p, listed, step) = dump::read(
                &r.source,
                r.contacts.as_deref(),
                &r.contact_keywords,
                r.frame,
                r.box_from.as_deref(),
            )?;
            let contacts = listed.map_or(Contacts::Geometric, Contacts::Listed);
            let geometric = matches!(contacts, Contacts::Geometric);
            let (a, s) = build(&p, &contacts, r.max_gap)?;
            let mut sources = vec![r.source.clone()];
            sources.extend(r.contacts.clone());
            sources.extend(r.box_from.clone());
            let details = json!({"timestep": step, "contacts": if geometric { "geometric" } else { "listed" },
                                 "contact_keywords": r.contact_keywords, "significant_digits": p.digits});
            (a, s, sources, details)
        }
        Format::LammpsData => {
            let p = lammps_data::read(&r.source)?;
            let (a, s) = build(&p, &Contacts::Geometric, r.max_gap)?;
            let details = json!({"contacts": "geometric", "significant_digits": p.digits});
            (a, s, vec![r.source.clone()], details)
        }
        Format::YadeExport => {
            let (a, gaps, stiffness) = yade_export::read(&r.source, r.max_gap)?;
            let summary = ImportSummary {
                particles: a.particles.len(),
                contacts: a.contacts.len(),
                significant_digits: gaps.significant_digits,
                accepted_gaps: gaps.accepted,
                largest_gap: gaps.largest_gap,
                ambiguous: 0,
            };
            let sources = ["particles.csv", "contacts.csv", "meta.json"]
                .map(|f| r.source.join(f))
                .to_vec();
            (a, summary, sources, json!({"stiffness": stiffness}))
        }
    };
    let name = match r.format {
        Format::LiggghtsDump => "liggghts-dump",
        Format::LammpsData => "lammps-data",
        Format::YadeExport => "yade-export",
    };
    let (assembly, read_back) = write(assembly, &r.out, name, &sources, &r.command, details)?;
    Ok(Outcome {
        assembly,
        summary,
        read_back,
    })
}
