//! Carrying out a scene's plan: assemblies made or read, each job computed or taken from the
//! content-keyed cache, each DEM truth taken from the recorded probes or measured live.

use std::collections::HashMap;
use std::fs;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::dem::yade::Yade;
use crate::dem::{self, EngineKind, Paths, ProbeMode, ProbeRequest, ProbeResult};
use crate::estimate::exact::Solver;
use crate::estimate::method::{Basis, Method};
use crate::estimate::predict::{self, PredictOptions};
use crate::io::assembly::Assembly;
use crate::model::network::{self, Network, Statistics};
use crate::report::scene::{DemPolicy, Job, JobKind, Scene, Truth, TruthJob};

use super::meaningful::Quantity;
use super::{PlanError, ReportError};
use crate::progress::Progress;

/// One estimate row of a job: method, shell order, basis and the dimensionless moduli.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Row {
    pub method: Method,
    pub m: Option<usize>,
    pub basis: Basis,
    pub k: f64,
    pub g: f64,
    pub k_iso: f64,
    pub g_iso: f64,
    /// Why the numbers mean nothing, when they do not (floppy network, above the uniform bound).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub warning: Option<String>,
}

/// What one job gave and what it cost; also the cache entry's content.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JobRecord {
    pub assembly: String,
    pub kt_kn: f64,
    pub kind: JobKind,
    pub rows: Vec<Row>,
    pub wall_seconds: f64,
    pub cpu_seconds: f64,
    pub peak_rss_mib: f64,
    /// Solver details: CG iterations, residual and condition (exact), shell statistics (laf).
    pub detail: Value,
    /// Whether this run took it from the cache.
    #[serde(skip)]
    pub cached: bool,
}

impl JobRecord {
    /// Its stress-based estimate (exact or LAF; the uniform-strain row left out), the row the report
    /// compares across jobs.
    pub fn stress_row(&self) -> Option<&Row> {
        self.rows
            .iter()
            .find(|r| r.method != Method::UniformAnalytical && r.basis == Basis::Stress)
    }

    /// Its rows' moduli, and its exact residual (`detail.residual`) against `tolerance`, for the output
    /// boundary (`meaningful::check`).
    pub fn quantities(&self, tolerance: f64) -> Vec<Quantity> {
        let name = format!("{} kt/kn = {} {}", self.assembly, self.kt_kn, self.kind);
        let mut out = Vec::new();
        for r in &self.rows {
            for (field, x) in [
                ("K", r.k),
                ("G", r.g),
                ("K_iso", r.k_iso),
                ("G_iso", r.g_iso),
            ] {
                out.push(Quantity::Value {
                    what: format!("{name} {} {field}", r.basis),
                    value: x,
                });
            }
        }
        if let Some(residual) = self.detail.get("residual") {
            out.push(Quantity::Residual {
                what: name,
                // A residual stored as null (NaN in JSON) is refused like a NaN.
                residual: residual.as_f64().unwrap_or(f64::NAN),
                tolerance,
            });
        }
        out
    }
}

/// A truth's moduli at one assembly and kt/kn, and where they come from.
#[derive(Clone, Debug, Serialize)]
pub struct TruthRecord {
    pub assembly: usize,
    pub kt_kn: f64,
    pub truth: Truth,
    pub k: f64,
    pub g: f64,
    /// `computed`, `recorded` (a probe cache entry made earlier) or `live` (run now).
    pub source: &'static str,
    /// The program that produced it, with its version.
    pub producer: String,
    pub seconds: f64,
    pub strain: Option<f64>,
    pub residual: Option<f64>,
    /// For LIGGGHTS: it probed its own relaxed reference network, not exactly the assembly's.
    pub note: Option<String>,
    /// Beside a DEM truth, the exact solution of the engine's own linear model (`dem::engine_model`):
    /// what the truth must equal to the probe's accuracy.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub model: Option<TruthModel>,
}

/// The engine's own model beside a DEM truth, and where its numbers come from.
#[derive(Clone, Debug, Serialize)]
pub struct TruthModel {
    pub solution: dem::ExactComparison,
    /// `solved` (for this report, from the assembly or the saved reference state) or `recorded` (solved
    /// when the probe ran, on the reference state the engine probed, which is not committed).
    pub origin: &'static str,
}

/// The engine's own model beside a probe result: solved now when its input is here (a frozen probe's
/// network, or a saved reference state), else the one recorded with the probe, else, for a prestressed
/// probe recorded before models were, solved on the listed state (which misses the engine's own
/// relaxation; LIGGGHTS restarts its tangential springs, so for it there is no such fallback).
fn truth_model(
    dir: &Path,
    assembly: &Assembly,
    result: &ProbeResult,
) -> Result<Option<TruthModel>, ReportError> {
    let convention = result.engine.engine().convention(&result.request);
    let solved = |reference: Option<&Assembly>| -> Result<Option<TruthModel>, ReportError> {
        let solution =
            dem::engine_model(assembly, reference, result, convention).map_err(ReportError::Dem)?;
        Ok(Some(TruthModel {
            solution,
            origin: "solved",
        }))
    };
    if let Some(r) = dem::reference_dir(dir, result) {
        let reference = dem::read_reference(&r).map_err(ReportError::Dem)?;
        return solved(Some(&reference));
    }
    if let Some(m) = &result.model {
        return Ok(Some(TruthModel {
            solution: m.clone(),
            origin: "recorded",
        }));
    }
    match (result.prestress, result.engine) {
        (false, _) | (true, EngineKind::Yade) => solved(None),
        (true, EngineKind::Liggghts) => Ok(None),
    }
}

/// An assembly as the report sees it.
#[derive(Clone, Debug, Serialize)]
pub struct AssemblyInfo {
    pub name: String,
    pub path: PathBuf,
    pub sha256: String,
    pub statistics: Statistics,
    /// `p R̄ / kn` measured by the generating engine, when the provenance records it.
    pub pressure: Option<f64>,
    /// How the assembly was made (the provenance's command), if recorded.
    pub command: Option<String>,
}

/// Everything the sections are written from.
#[derive(Clone, Debug)]
pub struct Results {
    pub assemblies: Vec<AssemblyInfo>,
    /// Parallel to the scene's jobs.
    pub jobs: Vec<JobRecord>,
    /// The fluctuations section's measurements (`report::fluctuations`).
    pub fluctuations: Vec<super::fluctuations::Record>,
    pub truths: Vec<TruthRecord>,
    /// Versions of the DEM programs whose results were used.
    pub engines: Vec<String>,
}

impl Results {
    /// The row of an estimator on an assembly at kt/kn.
    pub fn row(
        &self,
        a: &str,
        kt_kn: f64,
        method: Method,
        m: Option<usize>,
        basis: Basis,
    ) -> Option<&Row> {
        self.jobs
            .iter()
            .filter(|j| j.assembly == a && j.kt_kn == kt_kn)
            .flat_map(|j| j.rows.iter())
            .find(|r| r.method == method && r.m == m && r.basis == basis)
    }

    /// The job that computed an estimator.
    pub fn job(&self, a: &str, kt_kn: f64, kind: JobKind) -> Option<&JobRecord> {
        self.jobs
            .iter()
            .find(|j| j.assembly == a && j.kt_kn == kt_kn && j.kind == kind)
    }

    /// A truth at an assembly (index) and kt/kn.
    pub fn truth(&self, a: usize, kt_kn: f64, truth: Truth) -> Option<&TruthRecord> {
        self.truths
            .iter()
            .find(|t| t.assembly == a && t.kt_kn == kt_kn && t.truth == truth)
    }
}

/// The probe request a live run of `truth` makes, with the scene's settings.
fn live_request(scene: &Scene, truth: Truth, kt_kn: f64) -> ProbeRequest {
    let engine = truth.engine().expect("a DEM truth");
    let yade = engine == EngineKind::Yade;
    let (strain, tolerance) = if yade {
        (scene.probe.yade_strain, scene.probe.yade_tolerance)
    } else {
        (scene.probe.liggghts_strain, scene.probe.liggghts_tolerance)
    };
    let mut request = ProbeRequest::defaults(engine, kt_kn, strain);
    request.tolerance = tolerance;
    if yade {
        request.options.avoid_granular_ratcheting = Some(!matches!(
            truth,
            Truth::YadeNoAgr | Truth::YadePrestressedNoAgr
        ));
        if matches!(truth, Truth::YadePrestressed | Truth::YadePrestressedNoAgr) {
            request.options.mode = Some(ProbeMode::Prestress);
        }
    }
    request
}

/// Whether a recorded probe measured `truth` at `kt_kn` (the strain and tolerance may differ: the
/// probes are central differences, independent of the strain to their tolerance).
fn measures(r: &ProbeResult, truth: Truth, kt_kn: f64) -> bool {
    let agr = r.request.options.avoid_granular_ratcheting();
    let kind = match (r.engine, r.prestress, agr) {
        (EngineKind::Yade, false, true) => Truth::YadeFrozen,
        (EngineKind::Yade, false, false) => Truth::YadeNoAgr,
        (EngineKind::Yade, true, true) => Truth::YadePrestressed,
        (EngineKind::Yade, true, false) => Truth::YadePrestressedNoAgr,
        (EngineKind::Liggghts, _, _) => Truth::Liggghts,
    };
    kind == truth && r.request.kt_kn == kt_kn && r.request.paths == Paths::KG
}

fn sha_hex(text: &str) -> String {
    crate::io::digest::sha256_hex(text.as_bytes())
}

/// The cache key of a job: lafield's version, the assembly's content hash and the job's parameters. An
/// exact job under a solver other than the default `auto` names it (so the keys of every existing cache
/// entry are unchanged).
pub fn job_key(assembly_sha: &str, job: &Job, solver: Solver) -> String {
    let solver = match (job.kind, solver) {
        (JobKind::Exact, Solver::Cg | Solver::Direct) => format!("solver {solver}\n"),
        _ => String::new(),
    };
    sha_hex(&format!(
        "lafield {}\nassembly {assembly_sha}\nkt_kn {:?}\njob {}\n{solver}",
        env!("CARGO_PKG_VERSION"),
        job.kt_kn,
        job.kind.label()
    ))
}

#[derive(Serialize, Deserialize)]
struct CacheEntry {
    key: String,
    record: JobRecord,
    checksum: String,
}

fn record_checksum(key: &str, record: &JobRecord) -> String {
    sha_hex(&serde_json::to_string(&(key, record)).expect("JSON values serialise"))
}

fn read_cached(path: &Path, key: &str) -> Option<JobRecord> {
    let text = fs::read_to_string(path).ok()?;
    match serde_json::from_str::<CacheEntry>(&text) {
        Ok(e) if e.key == key && e.checksum == record_checksum(key, &e.record) => Some(e.record),
        _ => {
            eprintln!(
                "warning: {}: corrupt or stale cache entry, recomputed",
                path.display()
            );
            None
        }
    }
}

fn write_cached(path: &Path, key: &str, record: &JobRecord) -> Result<(), ReportError> {
    let entry = CacheEntry {
        key: key.to_string(),
        record: record.clone(),
        checksum: record_checksum(key, record),
    };
    let text = serde_json::to_string_pretty(&entry).expect("JSON values serialise") + "\n";
    super::write_atomic(path, &text)
}

/// A job's record, and its field (exact or LAF) when `keep` asks for it (the fluctuations section).
fn compute_job(
    net: &Network,
    job: &Job,
    name: &str,
    keep: bool,
    solver: Solver,
) -> Result<(JobRecord, Option<crate::model::field::Field>), crate::estimate::PredictError> {
    let mut options = PredictOptions::new(job.kt_kn, Vec::new());
    options.exact = job.kind == JobKind::Exact;
    options.exact_options.solver = solver;
    if let JobKind::Laf(m) = job.kind {
        options.shells = vec![m];
    }
    let silent = crate::progress::Silent;
    let (prediction, wall, cpu, peak) = crate::studies::bench::measure(|| {
        if keep {
            predict::predict_with_fields(net, &options, &silent).map(|(p, f)| {
                let field = f.exact.or_else(|| f.laf.into_iter().next().map(|(_, f)| f));
                (p, field)
            })
        } else {
            predict::predict(net, &options).map(|p| (p, None))
        }
    });
    let (p, field) = prediction?;
    let keep = |method: Method| match job.kind {
        JobKind::Uniform => method.is_uniform(),
        JobKind::Exact => method == Method::Exact,
        JobKind::Laf(_) => method == Method::Laf,
    };
    let rows = p
        .estimates
        .iter()
        .filter(|e| keep(e.method))
        .map(|e| Row {
            method: e.method,
            m: e.m,
            basis: e.basis,
            k: e.k,
            g: e.g,
            k_iso: e.k_iso,
            g_iso: e.g_iso,
            warning: e.warning.clone(),
        })
        .collect();
    let detail = match job.kind {
        JobKind::Uniform => Value::Null,
        JobKind::Exact => serde_json::to_value(&p.exact).expect("serialisable"),
        JobKind::Laf(_) => serde_json::to_value(&p.shells).expect("serialisable"),
    };
    let record = JobRecord {
        assembly: name.to_string(),
        kt_kn: job.kt_kn,
        kind: job.kind,
        rows,
        wall_seconds: wall,
        cpu_seconds: cpu,
        peak_rss_mib: peak,
        detail,
        cached: false,
    };
    Ok((record, field))
}

/// Options of a report run.
#[derive(Clone, Copy)]
pub struct RunOptions<'a> {
    /// Where the cache of job results lives (`None`: compute everything afresh).
    pub cache: Option<&'a Path>,
    /// Where the jobs, generations and live probes are reported.
    pub progress: &'a dyn Progress,
}

/// Checks, before any work, that every declared truth can be had: recorded, or measurable live.
fn preflight(scene: &Scene) -> Result<HashMap<(usize, u64, Truth), ProbeResult>, ReportError> {
    let mut recorded = HashMap::new();
    let mut installed: HashMap<EngineKind, Result<String, Arc<dem::DemError>>> = HashMap::new();
    let mut check = |engine: EngineKind| -> Result<(), Arc<dem::DemError>> {
        let state = installed
            .entry(engine)
            .or_insert_with(|| engine.engine().version().map_err(Arc::new));
        state.clone().map(|_| ())
    };
    for (a, spec) in scene.assemblies.iter().enumerate() {
        let exists = spec.path.join("meta.json").is_file();
        if !exists && spec.generate.is_some() {
            // Declared with `generate` (the scene checks that): YADE must be there to make it.
            check(EngineKind::Yade).map_err(|source| PlanError::MustGenerate {
                assembly: spec.name.clone(),
                source,
            })?;
        }
        let probes = if exists {
            dem::recorded(&spec.path).map_err(ReportError::Dem)?
        } else {
            Vec::new()
        };
        for t in scene.truths.iter().filter(|t| t.assembly == a) {
            let Some(engine) = t.truth.engine() else {
                continue;
            };
            let want = live_request(scene, t.truth, t.kt_kn);
            let mut found: Vec<&ProbeResult> = probes
                .iter()
                .filter(|r| measures(r, t.truth, t.kt_kn))
                .collect();
            // Prefer the scene's own request, then the smallest strain; the order is the cache's.
            found.sort_by(|x, y| {
                (x.request != want)
                    .cmp(&(y.request != want))
                    .then(x.strain.total_cmp(&y.strain))
            });
            if scene.dem == DemPolicy::Live {
                check(engine).map_err(PlanError::Engine)?;
                continue;
            }
            if let Some(r) = found.first() {
                recorded.insert((a, t.kt_kn.to_bits(), t.truth), (*r).clone());
                continue;
            }
            let (truth, assembly, kt_kn) = (t.truth, spec.name.clone(), t.kt_kn);
            let probes = spec.path.join("probes");
            if scene.dem == DemPolicy::Recorded {
                return Err(PlanError::NotRecorded {
                    truth,
                    assembly,
                    kt_kn,
                    probes,
                }
                .into());
            }
            check(engine).map_err(|source| PlanError::CannotMeasure {
                truth,
                assembly,
                kt_kn,
                probes,
                source,
            })?;
        }
    }
    Ok(recorded)
}

/// How an assembly of the scene is read: its `max_gap`, if it gives one.
fn read_options(spec: &crate::report::scene::SceneAssembly) -> crate::io::assembly::ReadOptions {
    crate::io::assembly::ReadOptions {
        max_gap: spec.max_gap.map_or(
            crate::io::assembly::MaxGap::Detect,
            crate::io::assembly::MaxGap::Absolute,
        ),
        ..Default::default()
    }
}

/// Carries out the scene's plan: the missing assemblies generated, every assembly read, the jobs
/// computed or taken from the cache, the fluctuation records, then every truth.
pub fn run(scene: &Scene, options: &RunOptions) -> Result<Results, ReportError> {
    let recorded = preflight(scene)?;
    generate_missing(scene, options.progress)?;
    let read = read_assemblies(scene)?;
    let targets = super::fluctuations::targets(scene);
    let (jobs, kept) = run_jobs(scene, options, &read, &targets)?;
    let fluctuations = super::fluctuations::compute(
        &targets,
        &read.infos,
        &read.networks,
        kept,
        options.cache,
        options.progress,
    )?;
    let mut truths = Vec::new();
    let mut engines = std::collections::BTreeSet::new();
    for t in &scene.truths {
        let record = if t.truth == Truth::Exact {
            exact_truth(t, &read.infos[t.assembly], &jobs)
        } else {
            let record = dem_truth(scene, t, &read, &recorded, options.progress)?;
            engines.insert(record.producer.clone());
            record
        };
        truths.push(record);
    }
    Ok(Results {
        assemblies: read.infos,
        jobs,
        fluctuations,
        truths,
        engines: engines.into_iter().collect(),
    })
}

/// Generates with YADE every assembly of the scene whose directory does not exist yet.
fn generate_missing(scene: &Scene, progress: &dyn Progress) -> Result<(), ReportError> {
    for spec in &scene.assemblies {
        if spec.path.join("meta.json").is_file() {
            continue;
        }
        if let Some(g) = &spec.synth {
            progress.note(&format!(
                "generating `{}` with synth: {} particles at phi = {}",
                spec.name, g.particles, g.phi
            ));
            let synth_error = |source| ReportError::Synth {
                assembly: spec.name.clone(),
                source,
            };
            let (mut a, _, details) =
                crate::model::synth::jammed_thinned(&g.params(), false, g.thin_z)
                    .map_err(synth_error)?;
            crate::model::synth::set_provenance(&mut a, &g.command(&spec.path), details);
            a.write_atomic(&spec.path)?;
            continue;
        }
        let g = spec.generate.as_ref().expect("the scene requires generate");
        progress.note(&format!(
            "generating `{}` with YADE: {} particles at p R/kn = {}",
            spec.name, g.particles, g.pressure
        ));
        let params = dem::yade::GenerateParams {
            particles: g.particles,
            pressure: g.pressure,
            friction: g.friction,
            kt_kn: g.kt_kn,
            seed: g.seed,
            kn: g.kn,
            max_seconds: g.max_seconds,
            dimension: crate::io::assembly::Dimension::Three,
        };
        Yade::default()
            .generate(&params, &spec.path, progress)
            .map_err(ReportError::Dem)?;
    }
    Ok(())
}

/// The scene's assemblies as read: their report information, networks and the assemblies themselves
/// (index = the scene's assembly index).
struct ReadAssemblies {
    infos: Vec<AssemblyInfo>,
    networks: Vec<Network>,
    assemblies: Vec<Assembly>,
}

fn read_assemblies(scene: &Scene) -> Result<ReadAssemblies, ReportError> {
    let mut read = ReadAssemblies {
        infos: Vec::new(),
        networks: Vec::new(),
        assemblies: Vec::new(),
    };
    for spec in &scene.assemblies {
        let assembly = Assembly::read_with(&spec.path, read_options(spec))?;
        let provenance = assembly.meta.get("provenance");
        let pressure = provenance
            .and_then(|p| p.get("pressure_measured"))
            .and_then(Value::as_f64);
        let command = provenance
            .and_then(|p| p.get("command"))
            .and_then(Value::as_str)
            .map(str::to_string);
        read.infos.push(AssemblyInfo {
            name: spec.name.clone(),
            path: spec.path.clone(),
            sha256: dem::assembly_hash(&spec.path).map_err(ReportError::Dem)?,
            statistics: network::statistics(&assembly),
            pressure,
            command,
        });
        read.networks.push(Network::from_assembly(&assembly));
        read.assemblies.push(assembly);
    }
    Ok(read)
}

/// Every job of the plan, computed or taken from `OUT/cache/` (locked per entry, so concurrent reports
/// on one cache compute each job once), with the fields the fluctuation section needs kept.
fn run_jobs(
    scene: &Scene,
    options: &RunOptions,
    read: &ReadAssemblies,
    targets: &[super::fluctuations::Target],
) -> Result<(Vec<JobRecord>, super::fluctuations::Kept), ReportError> {
    let progress = options.progress;
    // The estimate against the elapsed time: cached jobs cost nothing, so it is an upper bound.
    let estimate: f64 = scene
        .jobs
        .iter()
        .map(|j| super::cost::job(&read.networks[j.assembly], j).seconds)
        .sum();
    progress.start(
        &format!(
            "jobs (≈ {} estimated)",
            crate::estimate::budget::seconds_text(estimate)
        ),
        scene.jobs.len() as u64,
    );
    let mut kept = super::fluctuations::Kept::new();
    let mut jobs = Vec::with_capacity(scene.jobs.len());
    for job in &scene.jobs {
        let info = &read.infos[job.assembly];
        progress.message(&format!(
            "{} kt/kn = {} {}",
            info.name,
            job.kt_kn,
            job.kind.label()
        ));
        let key = job_key(&info.sha256, job, scene.solver);
        let path = options.cache.map(|c| c.join(format!("{key}.json")));
        let keep = super::fluctuations::needed(targets, job.assembly, job.kt_kn, job.kind);
        let mut field = None;
        let mut compute = || {
            compute_job(
                &read.networks[job.assembly],
                job,
                &info.name,
                keep,
                scene.solver,
            )
            .map(|(record, f)| {
                field = f;
                record
            })
            .map_err(|source| ReportError::Predict {
                assembly: info.path.clone(),
                source,
            })
        };
        let record = match &path {
            Some(p) => {
                let (mut r, cached) = crate::io::lock::cached_or_compute(
                    p,
                    || p.is_file().then(|| read_cached(p, &key)).flatten(),
                    compute,
                    |r| write_cached(p, &key, r),
                    |source| ReportError::Io {
                        path: p.clone(),
                        source,
                    },
                )?;
                r.cached = cached;
                r
            }
            None => compute()?,
        };
        if let Some(f) = field {
            kept.insert((job.assembly, job.kt_kn.to_bits(), job.kind), f);
        }
        jobs.push(record);
        progress.step();
    }
    progress.finish();
    Ok((jobs, kept))
}

/// The exact truth of an assembly at kt/kn: its exact job's stress-based moduli.
fn exact_truth(t: &TruthJob, info: &AssemblyInfo, jobs: &[JobRecord]) -> TruthRecord {
    let job = jobs
        .iter()
        .find(|j| j.assembly == info.name && j.kt_kn == t.kt_kn && j.kind == JobKind::Exact)
        .expect("the plan computes the exact job of an exact truth");
    let row = job
        .rows
        .iter()
        .find(|r| r.basis == Basis::Stress)
        .expect("exact rows");
    TruthRecord {
        assembly: t.assembly,
        kt_kn: t.kt_kn,
        truth: t.truth,
        k: row.k,
        g: row.g,
        source: "computed",
        producer: format!("lafield {} exact", env!("CARGO_PKG_VERSION")),
        seconds: job.wall_seconds,
        strain: None,
        residual: job.detail.get("residual").and_then(Value::as_f64),
        note: None,
        model: None,
    }
}

/// A DEM truth: the recorded probe, or a live one as the scene's `dem` policy allows, checked at the
/// output boundary and set beside its engine's own model.
fn dem_truth(
    scene: &Scene,
    t: &TruthJob,
    read: &ReadAssemblies,
    recorded: &HashMap<(usize, u64, Truth), ProbeResult>,
    progress: &dyn Progress,
) -> Result<TruthRecord, ReportError> {
    let info = &read.infos[t.assembly];
    let (result, source) = match recorded.get(&(t.assembly, t.kt_kn.to_bits(), t.truth)) {
        Some(r) => (r.clone(), "recorded"),
        None => {
            let engine = t.truth.engine().expect("DEM truth").engine();
            progress.note(&format!(
                "probing `{}` at kt/kn = {} with {} (live)",
                info.name,
                t.kt_kn,
                engine.name()
            ));
            let request = live_request(scene, t.truth, t.kt_kn);
            // The engine sees the contacts the estimators see: the same gap bound.
            let options = read_options(&scene.assemblies[t.assembly]);
            if scene.dem == DemPolicy::Live {
                let copy = dem::private_copy(&info.path).map_err(ReportError::Dem)?;
                let (r, _) = dem::probe_with(engine.as_ref(), copy.path(), &request, &options)
                    .map_err(ReportError::Dem)?;
                (r, "live")
            } else {
                let (r, cached) = dem::probe_with(engine.as_ref(), &info.path, &request, &options)
                    .map_err(ReportError::Dem)?;
                (r, if cached { "recorded" } else { "live" })
            }
        }
    };
    crate::report::meaningful::check(
        &info.path.display().to_string(),
        crate::report::meaningful::probe(&result),
    )?;
    let model = truth_model(&info.path, &read.assemblies[t.assembly], &result)?;
    Ok(TruthRecord {
        assembly: t.assembly,
        kt_kn: t.kt_kn,
        truth: t.truth,
        k: result.k,
        g: result.g,
        source,
        producer: format!("{} {}", result.engine, result.engine_version),
        seconds: result.seconds,
        strain: Some(result.strain),
        residual: Some(result.residual),
        note: result.reference.as_ref().map(|_| {
            format!(
                "probed its own relaxed reference network ({} particles, {} contacts)",
                result.particles, result.contacts
            )
        }),
        model,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::meaningful::check;

    fn job_record(k: f64, residual: serde_json::Value) -> JobRecord {
        JobRecord {
            assembly: "a".into(),
            kt_kn: 0.2,
            kind: JobKind::Exact,
            rows: vec![Row {
                method: Method::Exact,
                m: None,
                basis: Basis::Stress,
                k,
                g: 0.1,
                k_iso: k,
                g_iso: 0.1,
                warning: None,
            }],
            wall_seconds: 1.0,
            cpu_seconds: 1.0,
            peak_rss_mib: 1.0,
            detail: serde_json::json!({ "residual": residual }),
            cached: false,
        }
    }

    #[test]
    fn a_report_job_is_checked_like_a_prediction() {
        assert_eq!(
            check("j", job_record(0.3, 5e-11.into()).quantities(1e-10)),
            Ok(())
        );
        assert_eq!(
            check("j", job_record(f64::NAN, 5e-11.into()).quantities(1e-10))
                .unwrap_err()
                .flaws
                .len(),
            2
        );
        assert!(check("j", job_record(0.3, 2e-10.into()).quantities(1e-10)).is_err());
        assert!(
            check(
                "j",
                job_record(0.3, serde_json::Value::Null).quantities(1e-10)
            )
            .is_err()
        );
    }
}
