//! The DEM engines that measure the true moduli (YADE, LIGGGHTS): one probe interface, a result cache next
//! to the assembly, and the subprocess plumbing they share.

pub mod forces;
pub mod liggghts;
pub mod options;
pub mod strain;
pub mod yade;

pub use options::{EngineKind, EngineOptions, ProbeMode};

use std::fs;
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::io::assembly::{Assembly, Contact, Dimension, ExtraColumns, Particle, ReadOptions};
use crate::model::mandel::{self, Moduli};
use crate::model::network::Network;

/// Why a DEM run gave no result.
#[derive(Debug, thiserror::Error)]
pub enum DemError {
    #[error(
        "`{program}` is not installed or not on PATH: install the Debian package `{package}` (apt-get install -y {package})"
    )]
    NotInstalled {
        program: &'static str,
        package: &'static str,
    },
    #[error(
        "`{program}` is version `{found}`, but lafield's inputs are written for `{expected}` (install that release, e.g. the Debian package)"
    )]
    Unsupported {
        program: &'static str,
        found: String,
        expected: &'static str,
    },
    #[error("{program} failed ({status}); last lines of its log {log}:\n{tail}")]
    Failed {
        program: &'static str,
        status: String,
        log: PathBuf,
        tail: String,
    },
    #[error("{path}: unreadable {program} output: {message}")]
    BadOutput {
        program: &'static str,
        path: PathBuf,
        message: String,
    },
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error(transparent)]
    Assembly(#[from] crate::io::assembly::AssemblyError),
    #[error("{0}")]
    BadRequest(String),
    #[error("reference forces of the probed network")]
    ReferenceForces(#[from] crate::estimate::prestress::ReferenceForcesError),
    #[error("the exact solution to compare with")]
    Exact(#[from] crate::estimate::PredictError),
}

fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> DemError + '_ {
    move |source| DemError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Which strain paths a probe imposes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Paths {
    /// Isotropic (K) and pure shear e1e1 − e2e2 (G): the two probes of docs/METHOD.md, Stress, energy and moduli.
    #[value(name = "k,g")]
    KG,
    /// The six Mandel unit strains: the full tensor and its isotropic projection.
    Full,
}

impl Paths {
    /// The strain tensors of the paths, amplitude `e`, as `[e11, e22, e33, e23, e13, e12]`.
    pub fn strains(self, e: f64) -> Vec<[f64; 6]> {
        self.strains_in(e, Dimension::Three)
    }

    /// The paths in `dimension`: in 2D the in-plane probes only (K: `e1e1 + e2e2`, G: `e1e1 − e2e2`;
    /// full: the three in-plane Mandel unit strains `IN_PLANE`), docs/METHOD.md, *Two dimensions*.
    pub fn strains_in(self, e: f64, dimension: Dimension) -> Vec<[f64; 6]> {
        let tensor = |m: nalgebra::Matrix3<f64>| {
            [
                m[(0, 0)],
                m[(1, 1)],
                m[(2, 2)],
                m[(1, 2)],
                m[(0, 2)],
                m[(0, 1)],
            ]
            .map(|x| x * e)
        };
        let isotropic = match dimension {
            Dimension::Two => mandel::planar_isotropic_probe(),
            Dimension::Three => mandel::isotropic_probe(),
        };
        match (self, dimension) {
            (Paths::KG, _) => vec![
                tensor(mandel::from_mandel(&isotropic)),
                tensor(mandel::from_mandel(&mandel::shear_probe())),
            ],
            (Paths::Full, Dimension::Three) => (0..6).map(|a| tensor(mandel::basis(a))).collect(),
            (Paths::Full, Dimension::Two) => mandel::IN_PLANE
                .iter()
                .map(|&a| tensor(mandel::basis(a)))
                .collect(),
        }
    }
}

/// What to measure.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ProbeRequest {
    pub kt_kn: f64,
    /// Strain amplitude e of every path.
    pub strain: f64,
    pub paths: Paths,
    /// Relative residual force at which the relaxation counts as static.
    pub tolerance: f64,
    pub max_steps: u64,
    /// Central differences `(σ(+e) − σ(−e)) / 2`: removes the O(e) geometric nonlinearity of a finite probe
    /// (≈ 1.8 e relative on K), so results do not depend on e.
    pub central: bool,
    /// Engine-specific switches (YADE: `avoid_granular_ratcheting`), part of the cache key.
    pub options: EngineOptions,
    /// `--strain auto`: the engine chooses the amplitude on its reference state (`strain` is then the
    /// cap). Absent from the serialised request when `None`, so explicit strains keep their cache keys.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub auto_strain: Option<strain::AutoStrain>,
}

impl ProbeRequest {
    /// An engine's default probe of the two diagonal paths (central differences): YADE relaxes to a
    /// residual of 1e-8 within 200,000 steps with its default `avoidGranularRatcheting`; LIGGGHTS to 1e-11
    /// within 2,000,000 (docs/METHOD.md, DEM engines and their conventions).
    pub fn defaults(engine: EngineKind, kt_kn: f64, strain: f64) -> Self {
        let yade = engine == EngineKind::Yade;
        Self {
            kt_kn,
            strain,
            paths: Paths::KG,
            tolerance: if yade { 1e-8 } else { 1e-11 },
            max_steps: if yade { 200_000 } else { 2_000_000 },
            central: true,
            options: EngineOptions::defaults(engine),
            auto_strain: None,
        }
    }

    /// The same request with `--strain auto` under `rule` (the cap becomes `strain`).
    pub fn with_auto_strain(mut self, rule: strain::AutoStrain) -> Self {
        self.strain = rule.cap;
        self.auto_strain = Some(rule);
        self
    }

    /// The stiffness the engine is given (`--kn`, else meta.json's `kn`, else 1), and a note when it
    /// is the last: for linear springs the dimensionless moduli depend only on overlaps and kt/kn.
    pub fn contact_kn(&self, assembly: &Assembly) -> (f64, Option<String>) {
        if let Some(kn) = self.options.kn() {
            return (kn, None);
        }
        match assembly.meta.get("kn").and_then(serde_json::Value::as_f64) {
            Some(kn) => (kn, None),
            None => (
                1.0,
                Some("meta.json records no `kn`: probed with kn = 1 (the dimensionless moduli depend only on the overlaps and kt/kn; give --kn for the recorded forces' scale)".into()),
            ),
        }
    }
}

/// A measured stress for one imposed strain.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PathResult {
    /// `[e11, e22, e33, e23, e13, e12]`.
    pub strain: [f64; 6],
    /// `σ = (1/V) Σ f ⊗ l`, tension positive, for `kn = 1`.
    pub stress: [[f64; 3]; 3],
    pub residual: f64,
    pub steps: u64,
    pub seconds: f64,
}

/// The moduli a DEM probe measured, dimensionless as in `predict`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ProbeResult {
    pub engine: EngineKind,
    pub engine_version: String,
    pub k: f64,
    pub g: f64,
    pub k_iso: Option<f64>,
    pub g_iso: Option<f64>,
    /// Dimensionless Mandel stiffness `M R̄/kn` from the stresses (with `--paths full`).
    pub stiffness: Option<[[f64; 6]; 6]>,
    pub prestress: bool,
    pub strain: f64,
    /// Largest residual over the paths.
    pub residual: f64,
    pub steps: u64,
    pub seconds: f64,
    pub particles: usize,
    pub contacts: usize,
    pub request: ProbeRequest,
    pub paths: Vec<PathResult>,
    /// Directory (beside the cache entry) of the reference state the engine probed, if it differs.
    #[serde(default)]
    pub reference: Option<String>,
    /// How `--strain auto` chose the strain (margins, rule, retries); absent for an explicit strain.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub strain_choice: Option<strain::StrainChoice>,
    /// What the user should know about how the probe was set up (e.g. kn = 1 assumed).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub notes: Vec<String>,
    /// The exact solution of the engine's own linear model on the network it probed ([`engine_model`]),
    /// solved when the probe ran: what the result should equal, kept because the reference states are
    /// not committed beside the fixtures.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model: Option<ExactComparison>,
}

/// One DEM program that can probe a network.
pub trait Engine {
    /// Which engine it is.
    fn kind(&self) -> EngineKind;
    /// Short name (`yade`, `liggghts`), used in cache file names.
    fn name(&self) -> &'static str {
        self.kind().name()
    }
    /// The program's version string.
    fn version(&self) -> Result<String, DemError>;
    /// The contact kinematics the engine's linearised problem has for this request (CONVENTION.md).
    fn convention(&self, request: &ProbeRequest) -> crate::model::contact::Convention;
    /// Probes the network of `assembly` (already reduced to non-rattlers) along unit strain `directions`
    /// (scaled by `request.strain`).
    fn probe_paths(
        &self,
        assembly: &Assembly,
        request: &ProbeRequest,
        directions: &[[f64; 6]],
        work: &Path,
    ) -> Result<EngineOutput, DemError>;
}

/// What an engine's probe returns.
pub struct EngineOutput {
    /// The stress of each imposed direction, in order.
    pub paths: Vec<PathResult>,
    pub version: String,
    /// The reference state the engine probed, when it is not the given one (LIGGGHTS relaxes first).
    pub reference: Option<Assembly>,
    /// Whether the probe started from the prestressed (compressed) state.
    pub prestress: bool,
    /// The strain actually used (differs from the request's under `--strain auto`).
    pub strain: f64,
    /// How the strain was chosen, under `--strain auto`.
    pub strain_choice: Option<strain::StrainChoice>,
    /// Notes for the output (kn assumed, forces from overlaps, retries).
    pub notes: Vec<String>,
}

/// The network's particles and contacts as an assembly: what a frozen probe must see, since a particle
/// with 2 contacts carries force in a frozen network but is a rattler to the paper.
pub fn network_assembly(assembly: &Assembly) -> Assembly {
    let net = Network::from_assembly(assembly);
    let mut local = vec![usize::MAX; assembly.particles.len()];
    for (k, &i) in net.members.iter().enumerate() {
        local[i] = k;
    }
    let particles: Vec<Particle> = net
        .members
        .iter()
        .map(|&i| assembly.particles[i].clone())
        .collect();
    let mut contact_extra = ExtraColumns {
        names: assembly.contact_extra.names.clone(),
        rows: Vec::new(),
    };
    let mut contacts = Vec::new();
    for (k, c) in assembly.contacts.iter().enumerate() {
        if local[c.p] == usize::MAX || local[c.q] == usize::MAX {
            continue;
        }
        contacts.push(Contact {
            p: local[c.p],
            q: local[c.q],
            shift: c.shift,
        });
        // The reference forces travel with their contacts (a prestressed probe needs them).
        if let Some(row) = assembly.contact_extra.rows.get(k) {
            contact_extra.rows.push(row.clone());
        }
    }
    Assembly {
        particles,
        contacts,
        cell: assembly.cell,
        meta: assembly.meta.clone(),
        particle_extra: ExtraColumns::default(),
        contact_extra,
    }
}

/// Moduli from path stresses (the paths of `Paths::strains_in(dimension)`): `M` column by column for
/// the full tensor, else the two probes (3D `K = tr σ / 9e` under `e I`, 2D `K = tr σ / 4e` under
/// `e (e1e1 + e2e2)`; `G = (σ11 − σ22) / 4e` in both).
pub fn moduli_from_paths(
    paths: &[PathResult],
    kind: Paths,
    e: f64,
    factor: f64,
    dimension: Dimension,
) -> (Moduli, Option<[[f64; 6]; 6]>) {
    let sigma = |p: &PathResult| nalgebra::Matrix3::from_fn(|i, j| p.stress[i][j]);
    match kind {
        Paths::KG => {
            let iso = sigma(&paths[0]);
            let shear = sigma(&paths[1]);
            let k = match dimension {
                Dimension::Two => iso.trace() / (4.0 * e) * factor,
                Dimension::Three => iso.trace() / (9.0 * e) * factor,
            };
            let g = (shear[(0, 0)] - shear[(1, 1)]) / (4.0 * e) * factor;
            (
                Moduli {
                    k,
                    g,
                    k_iso: f64::NAN,
                    g_iso: f64::NAN,
                },
                None,
            )
        }
        Paths::Full => {
            let mut m = nalgebra::Matrix6::zeros();
            let columns: Vec<usize> = match dimension {
                Dimension::Two => mandel::IN_PLANE.to_vec(),
                Dimension::Three => (0..6).collect(),
            };
            for (&a, p) in columns.iter().zip(paths) {
                m.set_column(a, &(mandel::to_mandel(&sigma(p)) / e * factor));
            }
            let moduli = Moduli::from_stiffness_in(&m, dimension);
            (
                moduli,
                Some(std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)]))),
            )
        }
    }
}

/// SHA-256 of the assembly's three files, the identity of its network for the cache.
pub fn assembly_hash(dir: &Path) -> Result<String, DemError> {
    let mut h = Sha256::new();
    for name in ["particles.csv", "contacts.csv", "meta.json"] {
        let path = dir.join(name);
        h.update(fs::read(&path).map_err(io_error(&path))?);
    }
    Ok(hex(&h.finalize()))
}

use crate::io::digest::{hex, sha256_hex};

/// A cache entry: the result, what it was computed from, and a checksum over both. The result is kept
/// as the JSON value that was written, so the checksum covers exactly the stored text's content, whatever
/// fields `ProbeResult` has gained since (a field added with a default must not make old entries "corrupt").
#[derive(Serialize, Deserialize)]
struct CacheEntry {
    assembly_sha256: String,
    result: serde_json::Value,
    checksum: String,
}

fn checksum(assembly: &str, result: &serde_json::Value) -> String {
    let text = serde_json::to_string(&(assembly, result)).expect("JSON values serialise");
    sha256_hex(text.as_bytes())
}

/// Where the cached result of a request lives: `DIR/probes/<engine>-<key>.json`.
pub fn cache_path(dir: &Path, engine: &str, assembly_sha: &str, request: &ProbeRequest) -> PathBuf {
    let key = serde_json::to_string(&(assembly_sha, request)).expect("JSON values serialise");
    let digest = sha256_hex(key.as_bytes());
    dir.join("probes")
        .join(format!("{engine}-{}.json", &digest[..16]))
}

/// A cached result, if present and intact (a corrupt entry is reported and ignored).
pub fn read_cache(path: &Path, assembly_sha: &str) -> Option<ProbeResult> {
    let text = fs::read_to_string(path).ok()?;
    let intact = serde_json::from_str::<CacheEntry>(&text).ok().filter(|e| {
        e.assembly_sha256 == assembly_sha && e.checksum == checksum(&e.assembly_sha256, &e.result)
    });
    match intact.and_then(|e| serde_json::from_value::<ProbeResult>(e.result).ok()) {
        Some(result) => Some(result),
        None => {
            eprintln!(
                "warning: {}: corrupt or stale cache entry, ignored",
                path.display()
            );
            None
        }
    }
}

/// Every intact probe result recorded for the assembly directory `dir` (its current content).
pub fn recorded(dir: &Path) -> Result<Vec<ProbeResult>, DemError> {
    let probes = dir.join("probes");
    if !probes.is_dir() {
        return Ok(Vec::new());
    }
    let sha = assembly_hash(dir)?;
    let mut paths: Vec<PathBuf> = fs::read_dir(&probes)
        .map_err(io_error(&probes))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    paths.sort();
    Ok(paths.iter().filter_map(|p| read_cache(p, &sha)).collect())
}

/// Writes a cache entry atomically (`atomic::write_atomic`).
pub fn write_cache(path: &Path, assembly_sha: &str, result: &ProbeResult) -> Result<(), DemError> {
    let result = serde_json::to_value(result).expect("JSON values serialise");
    let entry = CacheEntry {
        assembly_sha256: assembly_sha.to_string(),
        checksum: checksum(assembly_sha, &result),
        result,
    };
    let text = serde_json::to_string_pretty(&entry).expect("JSON values serialise") + "\n";
    let dir = path.parent().unwrap_or(Path::new("."));
    fs::create_dir_all(dir).map_err(io_error(dir))?;
    // Atomic: a killed probe leaves no entry or a complete one, and the checksum catches anything else.
    crate::io::atomic::write_atomic(path, text.as_bytes()).map_err(io_error(path))?;
    Ok(())
}

/// A private copy of an assembly's three files in a temporary directory: probing it runs the engine for
/// real (its cache is empty) and leaves the results recorded beside the original untouched.
pub fn private_copy(dir: &Path) -> Result<crate::io::workdir::WorkDir, DemError> {
    let copy = crate::io::workdir::WorkDir::new().map_err(io_error(&std::env::temp_dir()))?;
    for f in ["particles.csv", "contacts.csv", "meta.json"] {
        fs::copy(dir.join(f), copy.path().join(f)).map_err(io_error(&dir.join(f)))?;
    }
    Ok(copy)
}

/// Probes an assembly directory's network with an engine, through the cache.
pub fn probe(
    engine: &dyn Engine,
    dir: &Path,
    request: &ProbeRequest,
) -> Result<(ProbeResult, bool), DemError> {
    probe_with(engine, dir, request, &ReadOptions::default())
}

/// `probe`, reading the assembly with `read` (e.g. the `max_gap` of a scene's assembly or `--max-gap`):
/// the engine must see the contacts every other command sees.
pub fn probe_with(
    engine: &dyn Engine,
    dir: &Path,
    request: &ProbeRequest,
    read: &ReadOptions,
) -> Result<(ProbeResult, bool), DemError> {
    if !(request.strain > 0.0 && request.strain < 1e-2) {
        return Err(DemError::BadRequest(format!(
            "strain {} is not a small positive amplitude (0 < e < 1e-2)",
            request.strain
        )));
    }
    if !(request.kt_kn.is_finite() && request.kt_kn >= 0.0) {
        return Err(DemError::BadRequest(format!(
            "kt/kn = {} must be finite and >= 0",
            request.kt_kn
        )));
    }
    let sha = assembly_hash(dir)?;
    let path = cache_path(dir, engine.name(), &sha, request);
    if let Some(hit) = read_cache(&path, &sha) {
        return Ok((hit, true));
    }
    // One run at a time measures an entry: a second waits here, then reads the first's result.
    let lock = crate::io::lock::EntryLock::acquire(&path, |pid| {
        eprintln!(
            "waiting for {} probing the same request ({})",
            pid.map_or("another run".into(), |p| format!("process {p}")),
            path.display()
        )
    })
    .map_err(io_error(&path))?;
    if let Some(hit) = path.is_file().then(|| read_cache(&path, &sha)).flatten() {
        return Ok((hit, true));
    }
    let reference_name = path
        .file_stem()
        .map(|s| format!("{}.reference", s.to_string_lossy()))
        .expect("cache file has a name");
    lock.remove_stale_temporaries(&path);
    lock.remove_stale_temporaries(&path.with_file_name(&reference_name));
    // A missing or different program is found before any work, not after the first relaxation.
    engine.version()?;
    let assembly = Assembly::read_with(dir, *read)?;
    let dimension = assembly.dimension();
    planar_supported(engine.kind(), request, dimension)?;
    let reduced = network_assembly(&assembly);
    let net = Network::from_assembly(&reduced);
    let work = crate::io::workdir::WorkDir::new().map_err(io_error(&std::env::temp_dir()))?;
    let start = std::time::Instant::now();
    let unit = request.paths.strains_in(1.0, dimension);
    let directions: Vec<[f64; 6]> = if request.central {
        unit.iter().flat_map(|d| [*d, d.map(|x| -x)]).collect()
    } else {
        unit.clone()
    };
    let output = engine.probe_paths(&reduced, request, &directions, work.path())?;
    let raw = output.paths.clone();
    if raw.len() != directions.len() {
        return Err(DemError::BadOutput {
            program: engine.name(),
            path: work.path().to_path_buf(),
            message: format!(
                "{} paths returned for {} imposed",
                raw.len(),
                directions.len()
            ),
        });
    }
    let paths: Vec<PathResult> = if request.central {
        raw.chunks(2)
            .map(|pm| PathResult {
                strain: pm[0].strain,
                stress: std::array::from_fn(|i| {
                    std::array::from_fn(|j| 0.5 * (pm[0].stress[i][j] - pm[1].stress[i][j]))
                }),
                residual: pm[0].residual.max(pm[1].residual),
                steps: pm[0].steps + pm[1].steps,
                seconds: pm[0].seconds + pm[1].seconds,
            })
            .collect()
    } else {
        raw
    };
    let seconds = start.elapsed().as_secs_f64();
    // Dimensionless (kn = 1) with the R̄ of the network the engine actually probed; in 2D by 1/kn.
    let factor = match &output.reference {
        Some(r) => Network::from_assembly(r).dimensionless(1.0),
        None => net.dimensionless(1.0),
    };
    // The strain the engine used (under `--strain auto` its own choice, after any retries).
    let e = output.strain;
    let (moduli, stiffness) = moduli_from_paths(&paths, request.paths, e, factor, dimension);
    let reference = match &output.reference {
        Some(r) => {
            r.write_atomic(&path.with_file_name(&reference_name))?;
            Some(reference_name)
        }
        None => None,
    };
    let iso = |x: f64| if x.is_nan() { None } else { Some(x) };
    let mut result = ProbeResult {
        engine: engine.kind(),
        engine_version: output.version,
        k: moduli.k,
        g: moduli.g,
        k_iso: iso(moduli.k_iso),
        g_iso: iso(moduli.g_iso),
        stiffness,
        prestress: output.prestress,
        strain: e,
        residual: paths.iter().map(|p| p.residual).fold(0.0, f64::max),
        steps: paths.iter().map(|p| p.steps).sum(),
        seconds,
        particles: reduced.particles.len(),
        contacts: reduced.contacts.len(),
        request: request.clone(),
        paths,
        reference,
        strain_choice: output.strain_choice,
        notes: output.notes,
        model: None,
    };
    // Solved now, on the state in memory: the reference is not kept where the probes are committed. A
    // failed solve must not throw away the measurement: it is noted instead.
    let convention = engine.convention(request);
    match engine_model(&assembly, output.reference.as_ref(), &result, convention) {
        Ok(m) => result.model = Some(m),
        Err(e) => result
            .notes
            .push(format!("the engine's own model could not be solved: {e}")),
    }
    write_cache(&path, &sha, &result)?;
    Ok((result, false))
}

/// What a DEM probe can do with a 2D assembly: a frozen YADE probe (disks as spheres with blocked
/// out-of-plane dofs, yade_scripts/probe.py). The prestressed probes and LIGGGHTS are 3D only here, and
/// refused by name rather than answered with the 3D formulas.
pub fn planar_supported(
    engine: EngineKind,
    request: &ProbeRequest,
    dimension: Dimension,
) -> Result<(), DemError> {
    if dimension == Dimension::Three {
        return Ok(());
    }
    if engine != EngineKind::Yade {
        return Err(DemError::BadRequest(format!(
            "this assembly is 2D (\"dimension\": 2 in meta.json): only YADE probes disks (frozen); {} is 3D only here",
            engine.name()
        )));
    }
    if request.options.prestress() {
        return Err(DemError::BadRequest(
            "this assembly is 2D (\"dimension\": 2 in meta.json): the prestressed probe is 3D only; probe it frozen (without --prestress)".into(),
        ));
    }
    Ok(())
}

/// A program that could not be started: not installed (naming the package), or another I/O error.
fn spawn_error(program: &'static str, package: &'static str, e: std::io::Error) -> DemError {
    if e.kind() == std::io::ErrorKind::NotFound {
        DemError::NotInstalled { program, package }
    } else {
        DemError::Io {
            path: PathBuf::from(program),
            source: e,
        }
    }
}

/// Runs a program, logging stdout and stderr to `log`, calling `on_line` on each stdout line; on a
/// non-zero exit returns the log's tail.
pub fn run_logged(
    program: &'static str,
    package: &'static str,
    mut command: Command,
    log: &Path,
    mut on_line: impl FnMut(&str),
) -> Result<(), DemError> {
    let log_file = fs::File::create(log).map_err(io_error(log))?;
    let stderr_file = log_file.try_clone().map_err(io_error(log))?;
    crate::io::workdir::die_with_parent(&mut command);
    let mut child = command
        .stdout(Stdio::piped())
        .stderr(Stdio::from(stderr_file))
        .stdin(Stdio::null())
        .spawn()
        .map_err(|e| spawn_error(program, package, e))?;
    // Killed by the Ctrl-C handler; with the parent by PR_SET_PDEATHSIG.
    let _guard = crate::io::interrupt::ChildGuard::new(child.id());
    let stdout = child.stdout.take().expect("piped stdout");
    let mut writer = std::io::LineWriter::new(log_file);
    for line in BufReader::new(stdout).lines() {
        let line = line.map_err(io_error(log))?;
        let _ = writeln!(writer, "{line}");
        on_line(&line);
    }
    drop(writer);
    let status = child.wait().map_err(io_error(log))?;
    if status.success() {
        return Ok(());
    }
    let text = fs::read_to_string(log).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    let tail = lines[lines.len().saturating_sub(25)..].join("\n");
    Err(DemError::Failed {
        program,
        status: status.to_string(),
        log: log.to_path_buf(),
        tail,
    })
}

/// The exact solution on the probe's network under a convention, for comparison with a DEM result.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ExactComparison {
    pub convention: crate::model::contact::Convention,
    /// Whether the reference forces (prestress terms) are included.
    pub prestressed: bool,
    /// The tangential spring's kinematics of a prestressed solution (LIGGGHTS's projected, YADE's).
    pub spring: crate::estimate::prestress::Kinematics,
    /// Whether it was solved on the engine's own reference network (else on the assembly's).
    pub engine_network: bool,
    pub k: f64,
    pub g: f64,
    pub k_iso: f64,
    pub g_iso: f64,
    pub residual: f64,
}

impl ExactComparison {
    /// What was solved, in words: `frozen, yade convention` or `prestressed, YADE's spring, mid-overlap
    /// convention, engine's reference network`.
    pub fn label(&self) -> String {
        use crate::estimate::prestress::Kinematics;
        let convention = match self.convention {
            crate::model::contact::Convention::Paper => "paper",
            crate::model::contact::Convention::MidOverlap => "mid-overlap",
            crate::model::contact::Convention::Yade => "yade",
        };
        let mut out = if self.prestressed {
            let spring = match self.spring {
                Kinematics::Yade { .. } => "YADE's spring",
                Kinematics::Projected => "projected spring",
            };
            format!("prestressed, {spring}, {convention} convention")
        } else {
            format!("frozen, {convention} convention")
        };
        out.push_str(if self.engine_network {
            ", engine's reference network"
        } else {
            ", listed network"
        });
        out
    }
}

/// The mid-overlap solution on an assembly's network, with its `fx,fy,fz` reference forces (in units of
/// its meta.json `kn`) or without them.
fn prestressed_comparison(
    assembly: &Assembly,
    kt_kn: f64,
    prestressed: bool,
    engine_network: bool,
    kinematics: crate::estimate::prestress::Kinematics,
) -> Result<ExactComparison, DemError> {
    use crate::estimate::prestress::{self, Kinematics, LeverArm, ReferenceForces};
    use crate::model::contact::Convention;
    let net = Network::from_assembly(assembly);
    let kn = assembly
        .meta
        .get("kn")
        .and_then(serde_json::Value::as_f64)
        .unwrap_or(1.0);
    let law = crate::model::contact::ContactLaw { kn, kt: kn * kt_kn };
    let source = if prestressed {
        ReferenceForces::Columns
    } else {
        ReferenceForces::Zero
    };
    let forces = prestress::reference_forces(assembly, &net, source, kn)?;
    let s = prestress::solve_with(
        &net,
        &forces,
        &law,
        LeverArm::MidOverlap,
        kinematics,
        &Default::default(),
    )?;
    Ok(ExactComparison {
        convention: match kinematics {
            Kinematics::Yade { agr: true } => Convention::Yade,
            _ => Convention::MidOverlap,
        },
        spring: kinematics,
        prestressed,
        engine_network,
        k: s.moduli.k,
        g: s.moduli.g,
        k_iso: s.moduli.k_iso,
        g_iso: s.moduli.g_iso,
        residual: s.residual,
    })
}

/// The spring kinematics of an engine's prestressed probe: YADE's `ScGeom` (with its AGR switch), or
/// LIGGGHTS's projected spring.
pub fn engine_spring(result: &ProbeResult) -> crate::estimate::prestress::Kinematics {
    use crate::estimate::prestress::Kinematics;
    match result.engine {
        EngineKind::Yade => Kinematics::Yade {
            agr: result.request.options.avoid_granular_ratcheting(),
        },
        EngineKind::Liggghts => Kinematics::Projected,
    }
}

/// The exact solution of the linear problem the engine's probe measures (the "truth table" of the
/// report): frozen probes, the frozen network under the engine's contact convention; prestressed ones,
/// the prestressed solution with the engine's spring kinematics and the forces it was given, on the
/// engine's own relaxed `reference` when it has one (else on the listed state: an old recorded probe,
/// whose relaxation the model then misses).
pub fn engine_model(
    assembly: &Assembly,
    reference: Option<&Assembly>,
    result: &ProbeResult,
    convention: crate::model::contact::Convention,
) -> Result<ExactComparison, DemError> {
    let kt_kn = result.request.kt_kn;
    if !result.prestress {
        return frozen_comparison(&Network::from_assembly(assembly), kt_kn, convention);
    }
    let spring = engine_spring(result);
    match reference {
        Some(r) => prestressed_comparison(r, kt_kn, true, true, spring),
        None => {
            let (kn, _) = result.request.contact_kn(assembly);
            let (with_forces, _) = forces::with_reference_forces(assembly, kn)?;
            prestressed_comparison(&with_forces, kt_kn, true, false, spring)
        }
    }
}

/// Adds the engine's own model to a cached result recorded without one, where it can be solved without
/// the engine (a frozen probe, or a prestressed one whose reference state is saved), and rewrites its
/// cache entry (the same key: the request is unchanged). Returns whether it did.
pub fn record_model(
    dir: &Path,
    result: &mut ProbeResult,
    read: &ReadOptions,
) -> Result<bool, DemError> {
    if result.model.is_some() {
        return Ok(false);
    }
    let reference = match reference_dir(dir, result) {
        Some(d) => Some(read_reference(&d)?),
        None if result.prestress => return Ok(false),
        None => None,
    };
    let assembly = Assembly::read_with(dir, *read)?;
    let convention = result.engine.engine().convention(&result.request);
    result.model = Some(engine_model(
        &assembly,
        reference.as_ref(),
        result,
        convention,
    )?);
    let sha = assembly_hash(dir)?;
    let path = cache_path(dir, result.engine.name(), &sha, &result.request);
    let _lock = crate::io::lock::EntryLock::acquire(&path, |_| {}).map_err(io_error(&path))?;
    write_cache(&path, &sha, result)?;
    Ok(true)
}

/// The frozen exact solution (stress-based) of a network under a convention.
fn frozen_comparison(
    net: &Network,
    kt_kn: f64,
    convention: crate::model::contact::Convention,
) -> Result<ExactComparison, DemError> {
    use crate::estimate::method::{Basis, Method};
    let mut options = crate::estimate::predict::PredictOptions::new(kt_kn, Vec::new());
    options.convention = convention;
    let p = crate::estimate::predict::predict(net, &options)?;
    let e = p
        .get(Method::Exact, None, Basis::Stress)
        .expect("exact ran");
    Ok(ExactComparison {
        convention,
        spring: crate::estimate::prestress::Kinematics::Projected,
        prestressed: false,
        engine_network: false,
        k: e.k,
        g: e.g,
        k_iso: e.k_iso,
        g_iso: e.g_iso,
        residual: p.exact.as_ref().map_or(f64::NAN, |x| x.residual),
    })
}

/// The directory of a result's saved reference state, when it is there (recorded results are committed
/// without it).
pub fn reference_dir(dir: &Path, result: &ProbeResult) -> Option<PathBuf> {
    result
        .reference
        .as_ref()
        .map(|name| dir.join("probes").join(name))
        .filter(|d| d.is_dir())
}

/// Reads a saved reference state. A relaxed YADE reference may hold contacts pulled slightly open (its
/// springs carry tension): 1e-2 of R_p + R_q is accepted.
pub fn read_reference(dir: &Path) -> Result<Assembly, DemError> {
    Ok(Assembly::read_with(
        dir,
        ReadOptions {
            touch_tolerance: 1e-2,
            ..Default::default()
        },
    )?)
}

/// Exact stress-based moduli of the assembly's network under the paper's and the engine's conventions.
pub fn compare_with_exact(
    dir: &Path,
    result: &ProbeResult,
    engine_convention: crate::model::contact::Convention,
) -> Result<Vec<ExactComparison>, DemError> {
    compare_with_exact_with(dir, result, engine_convention, &ReadOptions::default())
}

/// `compare_with_exact`, reading the assembly with `read`.
pub fn compare_with_exact_with(
    dir: &Path,
    result: &ProbeResult,
    engine_convention: crate::model::contact::Convention,
    read: &ReadOptions,
) -> Result<Vec<ExactComparison>, DemError> {
    use crate::model::contact::Convention;
    let assembly = Assembly::read_with(dir, *read)?;
    let net = Network::from_assembly(&assembly);
    let mut out = Vec::new();
    let mut conventions = vec![Convention::Paper];
    if engine_convention != Convention::Paper {
        conventions.push(engine_convention);
    }
    for convention in conventions {
        out.push(frozen_comparison(&net, result.request.kt_kn, convention)?);
    }
    use crate::estimate::prestress::Kinematics;
    let yade_spring =
        (result.engine == EngineKind::Yade && result.prestress).then(|| engine_spring(result));
    if result.prestress && (result.reference.is_none() || result.engine == EngineKind::Yade) {
        // The engine probed the assembly's own compressed state: the prestressed solution with the
        // forces the engine was given (the recorded ones, or kn δ where none are recorded), with
        // LIGGGHTS's projected spring and, for YADE, with its own kinematics (CONVENTION.md).
        let (kn, _) = result.request.contact_kn(&assembly);
        let (with_forces, _) = forces::with_reference_forces(&assembly, kn)?;
        for spring in std::iter::once(Kinematics::Projected).chain(yade_spring) {
            out.push(prestressed_comparison(
                &with_forces,
                result.request.kt_kn,
                true,
                false,
                spring,
            )?);
        }
    }
    // Recorded results are committed without their (large) reference states: compare what is there.
    if let Some(reference_dir) = reference_dir(dir, result) {
        // The engine probed its own reference state: the solution on it, with and without its forces.
        let reference = read_reference(&reference_dir)?;
        for prestressed in [true, false] {
            out.push(prestressed_comparison(
                &reference,
                result.request.kt_kn,
                prestressed,
                true,
                Kinematics::Projected,
            )?);
        }
        if let Some(yade) = yade_spring {
            out.push(prestressed_comparison(
                &reference,
                result.request.kt_kn,
                true,
                true,
                yade,
            )?);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The stresses of an isotropic 2D medium `σ = K tr(ε) I₂ + 2G dev(ε)` (dev in the plane) along the
    /// paths of `strains_in(Two)` give back K and G, from the two probes and from the full tensor.
    #[test]
    fn planar_paths_give_back_the_2d_moduli() {
        let (k, g, e) = (0.41, 0.29, 1e-6);
        for kind in [Paths::KG, Paths::Full] {
            let paths: Vec<PathResult> = kind
                .strains_in(e, Dimension::Two)
                .iter()
                .map(|s| {
                    let eps = nalgebra::Matrix2::new(s[0], s[5], s[5], s[1]);
                    let dev = eps - nalgebra::Matrix2::identity() * (eps.trace() / 2.0);
                    let sig = nalgebra::Matrix2::identity() * (k * eps.trace()) + dev * (2.0 * g);
                    assert_eq!((s[2], s[3], s[4]), (0.0, 0.0, 0.0), "out-of-plane strain");
                    PathResult {
                        strain: *s,
                        stress: std::array::from_fn(|i| {
                            std::array::from_fn(|j| if i < 2 && j < 2 { sig[(i, j)] } else { 0.0 })
                        }),
                        residual: 0.0,
                        steps: 0,
                        seconds: 0.0,
                    }
                })
                .collect();
            assert_eq!(paths.len(), if kind == Paths::KG { 2 } else { 3 });
            let (m, _) = moduli_from_paths(&paths, kind, e, 1.0, Dimension::Two);
            // linear in e: only rounding separates the result from K and G
            assert!((m.k / k - 1.0).abs() < 1e-12, "{kind:?} K {}", m.k);
            assert!((m.g / g - 1.0).abs() < 1e-12, "{kind:?} G {}", m.g);
            if kind == Paths::Full {
                assert!((m.g_iso / g - 1.0).abs() < 1e-12, "G_iso {}", m.g_iso);
            }
        }
    }
}
