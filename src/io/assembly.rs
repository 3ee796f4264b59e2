//! The assembly directory: the project's interchange format (`particles.csv`, `contacts.csv`, `meta.json`).
//!
//! Reading validates everything a solver would otherwise trip over, and names file, line and particle id in
//! each rejection. Writing uses shortest round-trip float formatting, so read ∘ write is the identity.

use std::collections::HashMap;
use std::fs;
use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Vector3};
use serde_json::{Map, Value};

/// One sphere: its id in the files, centre `X_p` and radius `R_p`.
#[derive(Clone, Debug, PartialEq)]
pub struct Particle {
    pub id: i64,
    pub position: Vector3<f64>,
    pub radius: f64,
}

/// One contact (p, q, s): indices into `Assembly::particles`, and the image shift s of q.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Contact {
    pub p: usize,
    pub q: usize,
    pub shift: [i32; 3],
}

/// Columns of a CSV file beyond the required ones, kept verbatim so that a round trip loses nothing.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ExtraColumns {
    pub names: Vec<String>,
    pub rows: Vec<Vec<String>>,
}

/// A periodic assembly: particles, contacts, the cell `H` (columns are cell vectors) and free-form metadata.
#[derive(Clone, Debug, PartialEq)]
pub struct Assembly {
    pub particles: Vec<Particle>,
    pub contacts: Vec<Contact>,
    pub cell: Matrix3<f64>,
    /// Every key of `meta.json` except `cell`, in file order.
    pub meta: Map<String, Value>,
    pub particle_extra: ExtraColumns,
    pub contact_extra: ExtraColumns,
}

/// Options of the reader.
#[derive(Clone, Copy, Debug)]
pub struct ReadOptions {
    /// Largest accepted gap `|l| − (R_p + R_q)`, relative to `R_p + R_q`. Files written with exact floats
    /// reproduce touching lattices to ~1e-16; 1e-9 leaves room for data written with ~10 digits.
    pub touch_tolerance: f64,
}

impl Default for ReadOptions {
    fn default() -> Self {
        Self {
            touch_tolerance: 1e-9,
        }
    }
}

const PARTICLE_COLUMNS: [&str; 5] = ["id", "x", "y", "z", "radius"];
const CONTACT_COLUMNS: [&str; 5] = ["p", "q", "sx", "sy", "sz"];

impl Assembly {
    /// Reads and validates an assembly directory with default options.
    pub fn read(dir: &Path) -> Result<Self, AssemblyError> {
        Self::read_with(dir, ReadOptions::default())
    }

    /// Reads and validates an assembly directory.
    pub fn read_with(dir: &Path, options: ReadOptions) -> Result<Self, AssemblyError> {
        let meta_path = dir.join("meta.json");
        let (cell, meta) = read_meta(&meta_path)?;
        let particles_path = dir.join("particles.csv");
        let (particles, particle_extra) = read_particles(&particles_path)?;
        let contacts_path = dir.join("contacts.csv");
        let (contacts, contact_extra) = read_contacts(&contacts_path, &particles, &cell, options)?;
        Ok(Self {
            particles,
            contacts,
            cell,
            meta,
            particle_extra,
            contact_extra,
        })
    }

    /// Writes the three files into `dir` (created if missing) with shortest round-trip floats.
    pub fn write(&self, dir: &Path) -> Result<(), AssemblyError> {
        fs::create_dir_all(dir).map_err(|source| AssemblyError::Write {
            path: dir.to_path_buf(),
            source,
        })?;
        let mut out = String::new();
        out.push_str(&PARTICLE_COLUMNS.join(","));
        for name in &self.particle_extra.names {
            out.push(',');
            out.push_str(name);
        }
        out.push('\n');
        for (i, p) in self.particles.iter().enumerate() {
            out.push_str(&format!(
                "{},{:?},{:?},{:?},{:?}",
                p.id, p.position.x, p.position.y, p.position.z, p.radius
            ));
            push_extra(&mut out, &self.particle_extra, i);
        }
        write_file(&dir.join("particles.csv"), &out)?;

        let mut out = String::new();
        out.push_str(&CONTACT_COLUMNS.join(","));
        for name in &self.contact_extra.names {
            out.push(',');
            out.push_str(name);
        }
        out.push('\n');
        for (i, c) in self.contacts.iter().enumerate() {
            out.push_str(&format!(
                "{},{},{},{},{}",
                self.particles[c.p].id, self.particles[c.q].id, c.shift[0], c.shift[1], c.shift[2]
            ));
            push_extra(&mut out, &self.contact_extra, i);
        }
        write_file(&dir.join("contacts.csv"), &out)?;

        let mut meta = Map::new();
        let rows: Vec<Value> = (0..3)
            .map(|i| {
                Value::from(vec![
                    self.cell[(i, 0)],
                    self.cell[(i, 1)],
                    self.cell[(i, 2)],
                ])
            })
            .collect();
        meta.insert("cell".into(), Value::from(rows));
        for (k, v) in &self.meta {
            meta.insert(k.clone(), v.clone());
        }
        let text =
            serde_json::to_string_pretty(&Value::Object(meta)).expect("JSON values serialise");
        write_file(&dir.join("meta.json"), &(text + "\n"))
    }

    /// Cell volume `V = |det H|` (voids included).
    pub fn volume(&self) -> f64 {
        self.cell.determinant().abs()
    }

    /// Branch vector `l = X_q + H·s − X_p` of a contact (Eq. 2).
    pub fn branch(&self, c: &Contact) -> Vector3<f64> {
        branch_vector(
            &self.particles[c.p].position,
            &self.particles[c.q].position,
            &self.cell,
            c.shift,
        )
    }
}

/// `l = X_q + H·s − X_p`.
pub fn branch_vector(
    xp: &Vector3<f64>,
    xq: &Vector3<f64>,
    cell: &Matrix3<f64>,
    shift: [i32; 3],
) -> Vector3<f64> {
    let s = Vector3::new(shift[0] as f64, shift[1] as f64, shift[2] as f64);
    // Subtract positions first: far from the origin, X_q − X_p keeps the digits that X_q + H·s would lose.
    (xq - xp) + cell * s
}

fn push_extra(out: &mut String, extra: &ExtraColumns, row: usize) {
    if let Some(values) = extra.rows.get(row) {
        for v in values {
            out.push(',');
            out.push_str(v);
        }
    }
    out.push('\n');
}

/// Each file is replaced atomically, so even an in-place `write` never leaves a half-written file.
fn write_file(path: &Path, text: &str) -> Result<(), AssemblyError> {
    crate::io::atomic::write_atomic(path, text.as_bytes()).map_err(|source| AssemblyError::Write {
        path: path.to_path_buf(),
        source,
    })
}

fn read_meta(path: &Path) -> Result<(Matrix3<f64>, Map<String, Value>), AssemblyError> {
    let text = fs::read_to_string(path).map_err(|source| AssemblyError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let value: Value = serde_json::from_str(&text).map_err(|e| AssemblyError::Json {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    let Value::Object(mut meta) = value else {
        return Err(AssemblyError::Json {
            path: path.to_path_buf(),
            message: "the top level must be an object".into(),
        });
    };
    let bad = |message: &str| AssemblyError::BadCell {
        path: path.to_path_buf(),
        message: message.to_string(),
    };
    let cell_value = meta.remove("cell").ok_or_else(|| {
        bad("is missing: give the 3×3 cell matrix H, row-major, columns = cell vectors")
    })?;
    let rows = cell_value
        .as_array()
        .filter(|r| r.len() == 3)
        .ok_or_else(|| bad("must be an array of 3 rows"))?;
    let mut cell = Matrix3::zeros();
    for (i, row) in rows.iter().enumerate() {
        let row = row
            .as_array()
            .filter(|r| r.len() == 3)
            .ok_or_else(|| bad(&format!("row {i} must be an array of 3 numbers")))?;
        for (j, v) in row.iter().enumerate() {
            let x = v
                .as_f64()
                .filter(|x| x.is_finite())
                .ok_or_else(|| bad(&format!("entry [{i}][{j}] = {v} is not a finite number")))?;
            cell[(i, j)] = x;
        }
    }
    let det = cell.determinant();
    // Relative to the product of the column lengths, so the test does not depend on the unit of length.
    let scale: f64 = (0..3).map(|j| cell.column(j).norm()).product();
    if det.is_nan() || det.abs() <= 1e-12 * scale {
        return Err(AssemblyError::SingularCell {
            path: path.to_path_buf(),
            det,
        });
    }
    Ok((cell, meta))
}

/// A CSV file with its header resolved: column positions of the required names, the extra columns.
struct Table {
    path: PathBuf,
    required: Vec<usize>,
    extra: Vec<usize>,
    extra_names: Vec<String>,
    reader: csv::Reader<fs::File>,
}

fn open_table(path: &Path, columns: &'static [&'static str]) -> Result<Table, AssemblyError> {
    let file = fs::File::open(path).map_err(|source| AssemblyError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .flexible(false)
        .from_reader(file);
    let header = reader.headers().map_err(|e| csv_error(path, &e))?.clone();
    let names: Vec<&str> = header.iter().collect();
    let mut required = Vec::with_capacity(columns.len());
    for column in columns {
        let pos =
            names
                .iter()
                .position(|n| n == column)
                .ok_or_else(|| AssemblyError::MissingColumn {
                    path: path.to_path_buf(),
                    column,
                    header: names.join(","),
                })?;
        required.push(pos);
    }
    let extra: Vec<usize> = (0..names.len()).filter(|i| !required.contains(i)).collect();
    let extra_names = extra.iter().map(|&i| names[i].to_string()).collect();
    Ok(Table {
        path: path.to_path_buf(),
        required,
        extra,
        extra_names,
        reader,
    })
}

fn csv_error(path: &Path, e: &csv::Error) -> AssemblyError {
    let line = e.position().map(|p| p.line()).unwrap_or(1);
    AssemblyError::Csv {
        path: path.to_path_buf(),
        line,
        message: e.to_string(),
    }
}

fn parse_f64(path: &Path, line: u64, column: &str, value: &str) -> Result<f64, AssemblyError> {
    let x: f64 = value.parse().map_err(|_| AssemblyError::NotANumber {
        path: path.to_path_buf(),
        line,
        column: column.to_string(),
        value: value.to_string(),
    })?;
    if !x.is_finite() {
        return Err(AssemblyError::NotFinite {
            path: path.to_path_buf(),
            line,
            column: column.to_string(),
            value: value.to_string(),
        });
    }
    Ok(x)
}

fn parse_int<T: std::str::FromStr>(
    path: &Path,
    line: u64,
    column: &str,
    value: &str,
) -> Result<T, AssemblyError> {
    value.parse().map_err(|_| AssemblyError::NotAnInteger {
        path: path.to_path_buf(),
        line,
        column: column.to_string(),
        value: value.to_string(),
    })
}

fn read_particles(path: &Path) -> Result<(Vec<Particle>, ExtraColumns), AssemblyError> {
    let mut table = open_table(path, &PARTICLE_COLUMNS)?;
    let mut particles = Vec::new();
    let mut extra = ExtraColumns {
        names: table.extra_names.clone(),
        rows: Vec::new(),
    };
    let mut first_line: HashMap<i64, u64> = HashMap::new();
    for record in table.reader.records() {
        let record = record.map_err(|e| csv_error(&table.path, &e))?;
        let line = record.position().map(|p| p.line()).unwrap_or(0);
        let field = |k: usize| &record[table.required[k]];
        let id: i64 = parse_int(&table.path, line, "id", field(0))?;
        let mut v = [0.0; 4];
        for (k, slot) in v.iter_mut().enumerate() {
            *slot = parse_f64(&table.path, line, PARTICLE_COLUMNS[k + 1], field(k + 1))?;
        }
        if v[3] <= 0.0 {
            return Err(AssemblyError::NonPositiveRadius {
                path: table.path.clone(),
                line,
                id,
                radius: v[3],
            });
        }
        if let Some(&first) = first_line.get(&id) {
            return Err(AssemblyError::DuplicateParticle {
                path: table.path.clone(),
                line,
                id,
                first_line: first,
            });
        }
        first_line.insert(id, line);
        particles.push(Particle {
            id,
            position: Vector3::new(v[0], v[1], v[2]),
            radius: v[3],
        });
        extra
            .rows
            .push(table.extra.iter().map(|&i| record[i].to_string()).collect());
    }
    if particles.is_empty() {
        return Err(AssemblyError::NoParticles {
            path: table.path.clone(),
        });
    }
    Ok((particles, extra))
}

fn read_contacts(
    path: &Path,
    particles: &[Particle],
    cell: &Matrix3<f64>,
    options: ReadOptions,
) -> Result<(Vec<Contact>, ExtraColumns), AssemblyError> {
    let mut table = open_table(path, &CONTACT_COLUMNS)?;
    let index: HashMap<i64, usize> = particles
        .iter()
        .enumerate()
        .map(|(i, p)| (p.id, i))
        .collect();
    let mut contacts = Vec::new();
    let mut extra = ExtraColumns {
        names: table.extra_names.clone(),
        rows: Vec::new(),
    };
    let mut seen: HashMap<(usize, usize, [i32; 3]), u64> = HashMap::new();
    for record in table.reader.records() {
        let record = record.map_err(|e| csv_error(&table.path, &e))?;
        let line = record.position().map(|pos| pos.line()).unwrap_or(0);
        let field = |k: usize| &record[table.required[k]];
        let pid: i64 = parse_int(&table.path, line, "p", field(0))?;
        let qid: i64 = parse_int(&table.path, line, "q", field(1))?;
        let mut shift = [0i32; 3];
        for (k, s) in shift.iter_mut().enumerate() {
            *s = parse_int(&table.path, line, CONTACT_COLUMNS[k + 2], field(k + 2))?;
        }
        let lookup = |id: i64| {
            index
                .get(&id)
                .copied()
                .ok_or_else(|| AssemblyError::UnknownParticle {
                    path: table.path.clone(),
                    line,
                    p: pid,
                    q: qid,
                    id,
                })
        };
        let p = lookup(pid)?;
        let q = lookup(qid)?;
        if p == q {
            return Err(AssemblyError::SelfContact {
                path: table.path.clone(),
                line,
                id: pid,
                shift,
            });
        }
        // (p, q, s) and (q, p, −s) are the same contact.
        let key = if p < q {
            (p, q, shift)
        } else {
            (q, p, [-shift[0], -shift[1], -shift[2]])
        };
        if let Some(&first_line) = seen.get(&key) {
            return Err(AssemblyError::DuplicateContact {
                path: table.path.clone(),
                line,
                p: pid,
                q: qid,
                shift,
                first_line,
            });
        }
        seen.insert(key, line);
        let l = branch_vector(&particles[p].position, &particles[q].position, cell, shift);
        let length = l.norm();
        let reach = particles[p].radius + particles[q].radius;
        if length == 0.0 {
            return Err(AssemblyError::ZeroBranch {
                path: table.path.clone(),
                line,
                p: pid,
                q: qid,
            });
        }
        if length - reach > options.touch_tolerance * reach {
            return Err(AssemblyError::NotTouching {
                path: table.path.clone(),
                line,
                p: pid,
                q: qid,
                gap: length - reach,
                length,
                reach,
                tolerance: options.touch_tolerance,
            });
        }
        contacts.push(Contact { p, q, shift });
        extra
            .rows
            .push(table.extra.iter().map(|&i| record[i].to_string()).collect());
    }
    Ok((contacts, extra))
}

impl Assembly {
    /// Writes into a temporary sibling directory, then swaps it with `dir` (`atomic::replace_dir`): a
    /// reader sees the old assembly or the new one, never a half-written one.
    pub fn write_atomic(&self, dir: &Path) -> Result<(), AssemblyError> {
        crate::io::atomic::replace_dir(
            dir,
            |tmp| self.write(tmp),
            |path, source| AssemblyError::Write {
                path: path.to_path_buf(),
                source,
            },
        )
    }
}

/// Why an assembly directory could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum AssemblyError {
    #[error("{path}: cannot read: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: cannot write: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}:{line}: malformed CSV: {message}")]
    Csv {
        path: PathBuf,
        line: u64,
        message: String,
    },
    #[error("{path}:1: missing column `{column}` (header is `{header}`)")]
    MissingColumn {
        path: PathBuf,
        column: &'static str,
        header: String,
    },
    #[error("{path}:{line}: column `{column}`: `{value}` is not a number")]
    NotANumber {
        path: PathBuf,
        line: u64,
        column: String,
        value: String,
    },
    #[error("{path}:{line}: column `{column}` is `{value}`: only finite numbers are allowed")]
    NotFinite {
        path: PathBuf,
        line: u64,
        column: String,
        value: String,
    },
    #[error("{path}:{line}: column `{column}`: `{value}` is not an integer")]
    NotAnInteger {
        path: PathBuf,
        line: u64,
        column: String,
        value: String,
    },
    #[error("{path}:{line}: particle {id}: radius {radius:?} is not positive")]
    NonPositiveRadius {
        path: PathBuf,
        line: u64,
        id: i64,
        radius: f64,
    },
    #[error("{path}:{line}: particle id {id} is already defined on line {first_line}")]
    DuplicateParticle {
        path: PathBuf,
        line: u64,
        id: i64,
        first_line: u64,
    },
    #[error("{path}: no particles")]
    NoParticles { path: PathBuf },
    #[error("{path}:{line}: contact {p}-{q} refers to unknown particle id {id}")]
    UnknownParticle {
        path: PathBuf,
        line: u64,
        p: i64,
        q: i64,
        id: i64,
    },
    #[error("{path}:{line}: self-contact of particle {id} (shift {shift:?})")]
    SelfContact {
        path: PathBuf,
        line: u64,
        id: i64,
        shift: [i32; 3],
    },
    #[error(
        "{path}:{line}: duplicate contact {p}-{q} shift {shift:?} (the same pair and image as line {first_line})"
    )]
    DuplicateContact {
        path: PathBuf,
        line: u64,
        p: i64,
        q: i64,
        shift: [i32; 3],
        first_line: u64,
    },
    #[error("{path}:{line}: contact {p}-{q}: zero-length branch vector")]
    ZeroBranch {
        path: PathBuf,
        line: u64,
        p: i64,
        q: i64,
    },
    #[error(
        "{path}:{line}: contact {p}-{q}: particles do not touch: gap {gap:.6e} (|l| = {length:?}, R_p + R_q = {reach:?}, tolerance {tolerance:.1e} relative)"
    )]
    NotTouching {
        path: PathBuf,
        line: u64,
        p: i64,
        q: i64,
        gap: f64,
        length: f64,
        reach: f64,
        tolerance: f64,
    },
    #[error("{path}: invalid JSON: {message}")]
    Json { path: PathBuf, message: String },
    #[error("{path}: `cell` {message}")]
    BadCell { path: PathBuf, message: String },
    #[error(
        "{path}: the cell is singular (det H = {det:e}); its columns must be three independent cell vectors"
    )]
    SingularCell { path: PathBuf, det: f64 },
}
