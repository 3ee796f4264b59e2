//! The assembly directory: the project's interchange format (`particles.csv`, `contacts.csv`, `meta.json`).
//!
//! Reading validates everything a solver would otherwise trip over, and names file, line and particle id in
//! each rejection. Writing uses shortest round-trip float formatting, so read ∘ write is the identity.
//!
//! A 2D assembly (disks, `"dimension": 2` in `meta.json`) has a 2×2 cell, particles `id,x,y,radius` and
//! contacts `p,q,sx,sy`. In memory it is the planar case of a 3D one: positions `(x, y, 0)`, shifts
//! `(sx, sy, 0)` and the cell `[[H₂, 0], [0, 1]]`, so that `|det H|` is the cell's area and every 3D
//! operation (branch vectors, images, shells) applies unchanged.

use std::collections::HashMap;
use std::fs;
use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Vector3};
use serde_json::{Map, Value};

use crate::io::precision;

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
    /// Largest gap a listed contact may show beyond that, for files written with limited precision.
    pub max_gap: MaxGap,
}

impl Default for ReadOptions {
    fn default() -> Self {
        Self {
            touch_tolerance: 1e-9,
            max_gap: MaxGap::Detect,
        }
    }
}

/// Where the largest accepted gap of a listed contact comes from (`io::precision`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum MaxGap {
    /// `meta.json`'s `"max_gap"` if present (importers that transform coordinates record it), else the
    /// precision of `particles.csv` detected from its digits, else none (full precision).
    Detect,
    /// Given by the user, absolute (the file's unit of length); 0 keeps only the relative tolerance.
    Absolute(f64),
}

/// How the largest accepted gap was decided, and what it let through.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct GapReport {
    /// `"full-precision"`, `"digits"` (detected), `"meta"` (meta.json `max_gap`) or `"given"`.
    pub source: &'static str,
    /// Significant digits of `particles.csv` when they limit the precision.
    pub significant_digits: Option<u32>,
    /// The absolute bound when one number applies to every contact (`meta`, `given`).
    pub max_gap: Option<f64>,
    /// Listed contacts whose gap exceeds the relative tolerance but was accepted as rounding.
    pub accepted: usize,
    /// The largest such gap (0 when none).
    pub largest_gap: f64,
}

const PARTICLE_COLUMNS: [&str; 5] = ["id", "x", "y", "z", "radius"];
const CONTACT_COLUMNS: [&str; 5] = ["p", "q", "sx", "sy", "sz"];
const PARTICLE_COLUMNS_2D: [&str; 4] = ["id", "x", "y", "radius"];
const CONTACT_COLUMNS_2D: [&str; 4] = ["p", "q", "sx", "sy"];

/// The space an assembly lives in: spheres in a 3D cell, or disks in a 2D cell (`"dimension": 2`).
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize,
)]
#[serde(into = "u8", try_from = "u8")]
pub enum Dimension {
    Two,
    #[default]
    Three,
}

impl Dimension {
    /// 2 or 3.
    pub fn count(self) -> usize {
        match self {
            Dimension::Two => 2,
            Dimension::Three => 3,
        }
    }

    /// The column labels of the dimensionless moduli: 2D moduli are forces per length like kn, so they are
    /// dimensionless without the mean radius R̄.
    pub fn moduli_labels(self) -> (&'static str, &'static str) {
        match self {
            Dimension::Two => ("K/kn", "G/kn"),
            Dimension::Three => ("K R/kn", "G R/kn"),
        }
    }

    /// True for 3D (serde uses it to leave the key out of 3D outputs, which predate dimensions).
    pub fn is_three(&self) -> bool {
        *self == Dimension::Three
    }

    fn particle_columns(self) -> &'static [&'static str] {
        match self {
            Dimension::Two => &PARTICLE_COLUMNS_2D,
            Dimension::Three => &PARTICLE_COLUMNS,
        }
    }

    fn contact_columns(self) -> &'static [&'static str] {
        match self {
            Dimension::Two => &CONTACT_COLUMNS_2D,
            Dimension::Three => &CONTACT_COLUMNS,
        }
    }
}

impl From<Dimension> for u8 {
    fn from(d: Dimension) -> u8 {
        d.count() as u8
    }
}

impl TryFrom<u8> for Dimension {
    type Error = String;
    fn try_from(n: u8) -> Result<Self, String> {
        match n {
            2 => Ok(Dimension::Two),
            3 => Ok(Dimension::Three),
            _ => Err(format!("dimension {n}: only 2 and 3 exist")),
        }
    }
}

impl Assembly {
    /// Reads and validates an assembly directory with default options.
    pub fn read(dir: &Path) -> Result<Self, AssemblyError> {
        Self::read_with(dir, ReadOptions::default())
    }

    /// Reads and validates an assembly directory.
    pub fn read_with(dir: &Path, options: ReadOptions) -> Result<Self, AssemblyError> {
        Self::read_reporting(dir, options).map(|(a, _)| a)
    }

    /// Reads and validates an assembly directory, and says which gaps it accepted as rounding.
    pub fn read_reporting(
        dir: &Path,
        options: ReadOptions,
    ) -> Result<(Self, GapReport), AssemblyError> {
        let meta_path = dir.join("meta.json");
        let (cell, meta, dimension) = read_meta(&meta_path)?;
        let particles_path = dir.join("particles.csv");
        let (particles, particle_extra, written) = read_particles(&particles_path, dimension)?;
        let allowance = Allowance::decide(options.max_gap, &meta, &written, &meta_path)?;
        let contacts_path = dir.join("contacts.csv");
        let (contacts, contact_extra, report) = read_contacts(
            &contacts_path,
            &particles,
            &cell,
            options,
            &allowance,
            dimension,
        )?;
        Ok((
            Self {
                particles,
                contacts,
                cell,
                meta,
                particle_extra,
                contact_extra,
            },
            report,
        ))
    }

    /// Writes the three files into `dir` (created if missing) with shortest round-trip floats.
    pub fn write(&self, dir: &Path) -> Result<(), AssemblyError> {
        fs::create_dir_all(dir).map_err(|source| AssemblyError::Write {
            path: dir.to_path_buf(),
            source,
        })?;
        let dimension = self.dimension();
        let planar = dimension == Dimension::Two;
        let mut out = String::new();
        out.push_str(&dimension.particle_columns().join(","));
        for name in &self.particle_extra.names {
            out.push(',');
            out.push_str(name);
        }
        out.push('\n');
        for (i, p) in self.particles.iter().enumerate() {
            if planar {
                out.push_str(&format!(
                    "{},{:?},{:?},{:?}",
                    p.id, p.position.x, p.position.y, p.radius
                ));
            } else {
                out.push_str(&format!(
                    "{},{:?},{:?},{:?},{:?}",
                    p.id, p.position.x, p.position.y, p.position.z, p.radius
                ));
            }
            push_extra(&mut out, &self.particle_extra, i);
        }
        write_file(&dir.join("particles.csv"), &out)?;

        let mut out = String::new();
        out.push_str(&dimension.contact_columns().join(","));
        for name in &self.contact_extra.names {
            out.push(',');
            out.push_str(name);
        }
        out.push('\n');
        for (i, c) in self.contacts.iter().enumerate() {
            let (p, q) = (self.particles[c.p].id, self.particles[c.q].id);
            if planar {
                out.push_str(&format!("{p},{q},{},{}", c.shift[0], c.shift[1]));
            } else {
                out.push_str(&format!(
                    "{p},{q},{},{},{}",
                    c.shift[0], c.shift[1], c.shift[2]
                ));
            }
            push_extra(&mut out, &self.contact_extra, i);
        }
        write_file(&dir.join("contacts.csv"), &out)?;

        let mut meta = Map::new();
        let d = dimension.count();
        let rows: Vec<Value> = (0..d)
            .map(|i| Value::from((0..d).map(|j| self.cell[(i, j)]).collect::<Vec<_>>()))
            .collect();
        meta.insert("cell".into(), Value::from(rows));
        for (k, v) in &self.meta {
            meta.insert(k.clone(), v.clone());
        }
        let text =
            serde_json::to_string_pretty(&Value::Object(meta)).expect("JSON values serialise");
        write_file(&dir.join("meta.json"), &(text + "\n"))
    }

    /// Cell volume `V = |det H|` (voids included); a 2D cell's area `|det H₂|`.
    pub fn volume(&self) -> f64 {
        cell_measure(&self.cell, self.dimension())
    }

    /// 2D when `meta.json` says `"dimension": 2` (the reader has checked every row against it), else 3D.
    pub fn dimension(&self) -> Dimension {
        match self.meta.get("dimension").and_then(Value::as_u64) {
            Some(2) => Dimension::Two,
            _ => Dimension::Three,
        }
    }

    /// Marks an in-memory assembly as 2D (`"dimension": 2`); its particles, shifts and cell must already
    /// be planar (z = 0, sz = 0, cell `[[H₂, 0], [0, 1]]`), as `planar_cell` and the 2D reader make them.
    pub fn set_planar(&mut self) {
        self.meta.insert("dimension".into(), Value::from(2));
    }
}

/// `|det H|`, or in 2D the area `|det H₂|` of the in-plane block (whatever a transformation did to the
/// embedding's third column).
pub fn cell_measure(cell: &Matrix3<f64>, dimension: Dimension) -> f64 {
    match dimension {
        Dimension::Two => (cell[(0, 0)] * cell[(1, 1)] - cell[(0, 1)] * cell[(1, 0)]).abs(),
        Dimension::Three => cell.determinant().abs(),
    }
}

/// The 3D embedding `[[H₂, 0], [0, 1]]` of a 2D cell (columns are cell vectors).
pub fn planar_cell(h: &nalgebra::Matrix2<f64>) -> Matrix3<f64> {
    Matrix3::new(
        h[(0, 0)],
        h[(0, 1)],
        0.0,
        h[(1, 0)],
        h[(1, 1)],
        0.0,
        0.0,
        0.0,
        1.0,
    )
}

impl Assembly {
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

/// What `meta.json` gives: the (embedded) cell, the other keys, the dimension.
type Meta = (Matrix3<f64>, Map<String, Value>, Dimension);

fn read_meta(path: &Path) -> Result<Meta, AssemblyError> {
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
    // The key stays in `meta` (so that a write keeps it); only 2 and 3 are dimensions.
    let dimension = match meta.get("dimension") {
        None => Dimension::Three,
        Some(v) => match v.as_u64() {
            Some(2) => Dimension::Two,
            Some(3) => Dimension::Three,
            _ => {
                return Err(AssemblyError::BadDimension {
                    path: path.to_path_buf(),
                    value: v.to_string(),
                });
            }
        },
    };
    let d = dimension.count();
    let shape = match dimension {
        Dimension::Two => "2×2 (the assembly is 2D: `\"dimension\": 2`)",
        Dimension::Three => "3×3 (or set `\"dimension\": 2` for a 2D assembly with a 2×2 cell)",
    };
    // shift_remove keeps the order of the other keys (remove would swap the last one into its place).
    let cell_value = meta.shift_remove("cell").ok_or_else(|| {
        bad(&format!(
            "is missing: give the {d}×{d} cell matrix H, row-major, columns = cell vectors"
        ))
    })?;
    let rows = cell_value
        .as_array()
        .filter(|r| r.len() == d)
        .ok_or_else(|| {
            bad(&format!(
                "must be an array of {d} rows: the cell is {shape}"
            ))
        })?;
    // Entries outside the plane stay those of the embedding [[H₂, 0], [0, 1]].
    let mut cell = Matrix3::identity();
    for (i, row) in rows.iter().enumerate() {
        let row = row.as_array().filter(|r| r.len() == d).ok_or_else(|| {
            bad(&format!(
                "row {i} must be an array of {d} numbers: the cell is {shape}"
            ))
        })?;
        for (j, v) in row.iter().enumerate() {
            let x = v
                .as_f64()
                .filter(|x| x.is_finite())
                .ok_or_else(|| bad(&format!("entry [{i}][{j}] = {v} is not a finite number")))?;
            cell[(i, j)] = x;
        }
    }
    check_cell(path, &cell)?;
    Ok((cell, meta, dimension))
}

/// Refuses a singular cell.
fn check_cell(path: &Path, cell: &Matrix3<f64>) -> Result<(), AssemblyError> {
    let det = cell.determinant();
    // Relative to the product of the column lengths, so the test does not depend on the unit of length.
    let scale: f64 = (0..3).map(|j| cell.column(j).norm()).product();
    if det.is_nan() || det.abs() <= 1e-12 * scale {
        return Err(AssemblyError::SingularCell {
            path: path.to_path_buf(),
            det,
        });
    }
    Ok(())
}

/// A CSV file with its header resolved: column positions of the required names, the extra columns.
struct Table {
    path: PathBuf,
    required: Vec<usize>,
    extra: Vec<usize>,
    extra_names: Vec<String>,
    reader: csv::Reader<fs::File>,
}

/// Opens a CSV file and finds its required `columns`; a column named in `forbidden` is refused (a 3D
/// coordinate in a 2D file: reading past it would silently flatten the assembly).
fn open_table(
    path: &Path,
    columns: &'static [&'static str],
    forbidden: Option<&'static str>,
) -> Result<Table, AssemblyError> {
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
    if let Some(column) = forbidden.filter(|f| names.contains(f)) {
        return Err(AssemblyError::PlanarColumn {
            path: path.to_path_buf(),
            column,
            header: names.join(","),
        });
    }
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

/// The extra gap a listed contact may show, beyond the relative tolerance.
enum Allowance {
    None,
    Absolute(f64, &'static str),
    /// Per particle: rounding error of each coordinate and of the radius, from the file's digits.
    Rounding(u32, Vec<(Vector3<f64>, f64)>),
}

impl Allowance {
    fn decide(
        max_gap: MaxGap,
        meta: &Map<String, Value>,
        written: &[[Option<precision::Written>; 4]],
        meta_path: &Path,
    ) -> Result<Self, AssemblyError> {
        let checked = |g: f64, what: &str| {
            if g.is_finite() && g >= 0.0 {
                Ok(g)
            } else {
                Err(AssemblyError::Json {
                    path: meta_path.to_path_buf(),
                    message: format!("{what} = {g} must be a finite number ≥ 0"),
                })
            }
        };
        if let MaxGap::Absolute(g) = max_gap {
            return Ok(Allowance::Absolute(checked(g, "--max-gap")?, "given"));
        }
        if let Some(v) = meta.get("max_gap") {
            let g = v.as_f64().unwrap_or(f64::NAN);
            return Ok(Allowance::Absolute(checked(g, "`max_gap`")?, "meta"));
        }
        let mut count = precision::DigitCount::default();
        for w in written.iter().flatten().flatten() {
            count.add(*w);
        }
        let Some(d) = count.limited() else {
            return Ok(Allowance::None);
        };
        let e = |w: Option<precision::Written>| w.map_or(0.0, |w| precision::rounding(w, d));
        let errors = written
            .iter()
            .map(|w| (Vector3::new(e(w[0]), e(w[1]), e(w[2])), e(w[3])))
            .collect();
        Ok(Allowance::Rounding(d, errors))
    }

    fn gap(&self, p: usize, q: usize, normal: &Vector3<f64>) -> f64 {
        match self {
            Allowance::None => 0.0,
            Allowance::Absolute(g, _) => *g,
            Allowance::Rounding(_, e) => {
                precision::gap_bound(normal, &e[p].0, &e[q].0, e[p].1, e[q].1)
            }
        }
    }

    fn report(&self) -> GapReport {
        match self {
            Allowance::None => GapReport {
                source: "full-precision",
                ..GapReport::default()
            },
            Allowance::Absolute(g, source) => GapReport {
                source,
                max_gap: Some(*g),
                ..GapReport::default()
            },
            Allowance::Rounding(d, _) => GapReport {
                source: "digits",
                significant_digits: Some(*d),
                ..GapReport::default()
            },
        }
    }
}

/// The particles, their extra columns, and how each of x, y, z, radius was written (its digits).
type ParticleRows = (
    Vec<Particle>,
    ExtraColumns,
    Vec<[Option<precision::Written>; 4]>,
);

fn read_particles(path: &Path, dimension: Dimension) -> Result<ParticleRows, AssemblyError> {
    let planar = dimension == Dimension::Two;
    let columns = dimension.particle_columns();
    let mut table = open_table(path, columns, planar.then_some("z"))?;
    // Where each required value column goes in (x, y, z, radius): a 2D file has no z, which stays 0.
    let slots: &[usize] = if planar { &[0, 1, 3] } else { &[0, 1, 2, 3] };
    let mut particles = Vec::new();
    let mut extra = ExtraColumns {
        names: table.extra_names.clone(),
        rows: Vec::new(),
    };
    let mut first_line: HashMap<i64, u64> = HashMap::new();
    let mut written = Vec::new();
    for record in table.reader.records() {
        let record = record.map_err(|e| csv_error(&table.path, &e))?;
        let line = record.position().map(|p| p.line()).unwrap_or(0);
        let field = |k: usize| &record[table.required[k]];
        let id: i64 = parse_int(&table.path, line, "id", field(0))?;
        let mut v = [0.0; 4];
        let mut w = [None; 4];
        for (k, &slot) in slots.iter().enumerate() {
            v[slot] = parse_f64(&table.path, line, columns[k + 1], field(k + 1))?;
            w[slot] = precision::written(field(k + 1));
        }
        written.push(w);
        particles.push(check_particle(&table.path, line, id, v, &mut first_line)?);
        extra
            .rows
            .push(table.extra.iter().map(|&i| record[i].to_string()).collect());
    }
    if particles.is_empty() {
        return Err(AssemblyError::NoParticles {
            path: table.path.clone(),
        });
    }
    Ok((particles, extra, written))
}

/// The checks of one particle row (`v` = x, y, z, radius, already finite).
fn check_particle(
    path: &Path,
    line: u64,
    id: i64,
    v: [f64; 4],
    first_line: &mut HashMap<i64, u64>,
) -> Result<Particle, AssemblyError> {
    if v[3] <= 0.0 {
        return Err(AssemblyError::NonPositiveRadius {
            path: path.to_path_buf(),
            line,
            id,
            radius: v[3],
        });
    }
    if let Some(&first) = first_line.get(&id) {
        return Err(AssemblyError::DuplicateParticle {
            path: path.to_path_buf(),
            line,
            id,
            first_line: first,
        });
    }
    first_line.insert(id, line);
    Ok(Particle {
        id,
        position: Vector3::new(v[0], v[1], v[2]),
        radius: v[3],
    })
}

fn read_contacts(
    path: &Path,
    particles: &[Particle],
    cell: &Matrix3<f64>,
    options: ReadOptions,
    allowance: &Allowance,
    dimension: Dimension,
) -> Result<(Vec<Contact>, ExtraColumns, GapReport), AssemblyError> {
    let mut report = allowance.report();
    let columns = dimension.contact_columns();
    let planar = dimension == Dimension::Two;
    let mut table = open_table(path, columns, planar.then_some("sz"))?;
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
        // A 2D file has no sz: its images lie in the plane.
        let mut shift = [0i32; 3];
        for (k, s) in shift.iter_mut().enumerate().take(columns.len() - 2) {
            *s = parse_int(&table.path, line, columns[k + 2], field(k + 2))?;
        }
        let contact = check_contact(
            &table.path,
            line,
            (pid, qid, shift),
            &index,
            particles,
            cell,
            options,
            allowance,
            &mut report,
            &mut seen,
        )?;
        contacts.push(contact);
        extra
            .rows
            .push(table.extra.iter().map(|&i| record[i].to_string()).collect());
    }
    Ok((contacts, extra, report))
}

/// The checks of one contact row `(p id, q id, shift)`: known ids, no self-contact, no duplicate (either
/// orientation, `seen` maps each to its first line), a non-zero branch vector, touching particles.
#[allow(clippy::too_many_arguments)]
fn check_contact(
    path: &Path,
    line: u64,
    (pid, qid, shift): (i64, i64, [i32; 3]),
    index: &HashMap<i64, usize>,
    particles: &[Particle],
    cell: &Matrix3<f64>,
    options: ReadOptions,
    allowance: &Allowance,
    report: &mut GapReport,
    seen: &mut HashMap<(usize, usize, [i32; 3]), u64>,
) -> Result<Contact, AssemblyError> {
    let lookup = |id: i64| {
        index
            .get(&id)
            .copied()
            .ok_or_else(|| AssemblyError::UnknownParticle {
                path: path.to_path_buf(),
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
            path: path.to_path_buf(),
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
            path: path.to_path_buf(),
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
            path: path.to_path_buf(),
            line,
            p: pid,
            q: qid,
        });
    }
    let gap = length - reach;
    let strict = options.touch_tolerance * reach;
    let allowed = allowance.gap(p, q, &(l / length));
    if gap > strict && gap <= allowed {
        report.accepted += 1;
        report.largest_gap = report.largest_gap.max(gap);
    }
    if gap > strict.max(allowed) {
        return Err(AssemblyError::NotTouching {
            path: path.to_path_buf(),
            line,
            p: pid,
            q: qid,
            gap,
            length,
            reach,
            tolerance: options.touch_tolerance,
            allowed,
        });
    }
    Ok(Contact { p, q, shift })
}

/// In-memory rows of an assembly, for `Assembly::from_rows` (the Python bindings build these from arrays).
#[derive(Clone, Copy, Debug)]
pub struct Rows<'a> {
    /// `(id, [x, y, z, radius])` per particle.
    pub particles: &'a [(i64, [f64; 4])],
    /// `(p id, q id, shift of q)` per contact.
    pub contacts: &'a [(i64, i64, [i32; 3])],
    pub cell: Matrix3<f64>,
}

impl Assembly {
    /// Builds an assembly from in-memory rows with the reader's checks and messages. A rejection names the
    /// array (`particles`, `contacts`, `cell`) in place of the file and the 0-based row in place of the line.
    pub fn from_rows(rows: Rows<'_>, options: ReadOptions) -> Result<Self, AssemblyError> {
        let cell_path = Path::new("cell");
        for (i, row) in rows.cell.row_iter().enumerate() {
            for (j, x) in row.iter().enumerate() {
                if !x.is_finite() {
                    return Err(AssemblyError::BadCell {
                        path: cell_path.to_path_buf(),
                        message: format!("entry [{i}][{j}] = {x:?} is not a finite number"),
                    });
                }
            }
        }
        check_cell(cell_path, &rows.cell)?;
        let path = Path::new("particles");
        let mut first_line = HashMap::new();
        let mut particles = Vec::with_capacity(rows.particles.len());
        for (i, &(id, v)) in rows.particles.iter().enumerate() {
            let line = i as u64;
            for (k, value) in v.iter().enumerate() {
                if !value.is_finite() {
                    return Err(AssemblyError::NotFinite {
                        path: path.to_path_buf(),
                        line,
                        column: PARTICLE_COLUMNS[k + 1].to_string(),
                        value: format!("{value:?}"),
                    });
                }
            }
            particles.push(check_particle(path, line, id, v, &mut first_line)?);
        }
        if particles.is_empty() {
            return Err(AssemblyError::NoParticles {
                path: path.to_path_buf(),
            });
        }
        let path = Path::new("contacts");
        let index: HashMap<i64, usize> = particles
            .iter()
            .enumerate()
            .map(|(i, p)| (p.id, i))
            .collect();
        // Arrays carry no digits to detect a precision from: only a bound given by hand applies.
        let allowance = match options.max_gap {
            MaxGap::Absolute(g) if g.is_finite() && g >= 0.0 => Allowance::Absolute(g, "given"),
            MaxGap::Absolute(g) => return Err(AssemblyError::BadMaxGap(g)),
            MaxGap::Detect => Allowance::None,
        };
        let mut report = allowance.report();
        let mut seen = HashMap::new();
        let mut contacts = Vec::with_capacity(rows.contacts.len());
        for (i, &row) in rows.contacts.iter().enumerate() {
            contacts.push(check_contact(
                path,
                i as u64,
                row,
                &index,
                &particles,
                &rows.cell,
                options,
                &allowance,
                &mut report,
                &mut seen,
            )?);
        }
        // One (empty) row of extra columns per particle and contact, as the reader gives, so that an
        // assembly from rows equals the one read back from its files.
        let empty = |n: usize| ExtraColumns {
            names: Vec::new(),
            rows: vec![Vec::new(); n],
        };
        Ok(Self {
            particle_extra: empty(particles.len()),
            contact_extra: empty(contacts.len()),
            particles,
            contacts,
            cell: rows.cell,
            meta: Map::new(),
        })
    }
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
        "{path}:{line}: contact {p}-{q}: particles do not touch: gap {gap:.6e} (|l| = {length:?}, R_p + R_q = {reach:?}, tolerance {tolerance:.1e} relative, {allowed:.3e} allowed for the file's precision); if the file was written with fewer digits, accept larger gaps with --max-gap (absolute, in the file's unit)"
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
        allowed: f64,
    },
    #[error(
        "{path}:1: column `{column}` in a 2D assembly (meta.json `\"dimension\": 2`; header is `{header}`): a 2D file has no out-of-plane coordinate or shift; drop the column, or remove `dimension` for a 3D assembly"
    )]
    PlanarColumn {
        path: PathBuf,
        column: &'static str,
        header: String,
    },
    #[error("{path}: `dimension` is {value}: it must be 2 (disks, 2×2 cell) or 3 (the default)")]
    BadDimension { path: PathBuf, value: String },
    #[error("max_gap = {0} is not allowed: it must be a finite number ≥ 0")]
    BadMaxGap(f64),
    #[error("{path}: invalid JSON: {message}")]
    Json { path: PathBuf, message: String },
    #[error("{path}: `cell` {message}")]
    BadCell { path: PathBuf, message: String },
    #[error(
        "{path}: the cell is singular (det H = {det:e}); its columns must be three independent cell vectors"
    )]
    SingularCell { path: PathBuf, det: f64 },
}
