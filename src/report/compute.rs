//! Carrying out a scene's plan: assemblies made or read, each job computed or taken from the
//! content-keyed cache, each DEM truth taken from the recorded probes or measured live.

use std::collections::HashMap;
use std::fs;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::dem::yade::Yade;
use crate::dem::{self, EngineKind, Paths, ProbeMode, ProbeRequest, ProbeResult};
use crate::estimate::exact::Solver;
use crate::estimate::method::{Basis, Method};
use crate::estimate::predict::{self, PredictOptions};
use crate::io::assembly::Assembly;
use crate::model::network::{self, Network, Statistics};
use crate::report::scene::{DemPolicy, Job, JobKind, Scene, Truth};

use super::ReportError;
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
        request.options.avoid_granular_ratcheting = Some(truth != Truth::YadeNoAgr);
        if truth == Truth::YadePrestressed {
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
        (EngineKind::Yade, true, _) => Truth::YadePrestressed,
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

fn compute_job(
    net: &Network,
    job: &Job,
    name: &str,
    solver: Solver,
) -> Result<JobRecord, crate::estimate::PredictError> {
    let mut options = PredictOptions::new(job.kt_kn, Vec::new());
    options.exact = job.kind == JobKind::Exact;
    options.exact_options.solver = solver;
    if let JobKind::Laf(m) = job.kind {
        options.shells = vec![m];
    }
    let (prediction, wall, cpu, peak) =
        crate::studies::bench::measure(|| predict::predict(net, &options));
    let p = prediction?;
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
    Ok(JobRecord {
        assembly: name.to_string(),
        kt_kn: job.kt_kn,
        kind: job.kind,
        rows,
        wall_seconds: wall,
        cpu_seconds: cpu,
        peak_rss_mib: peak,
        detail,
        cached: false,
    })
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
    let mut installed: HashMap<EngineKind, Result<String, String>> = HashMap::new();
    let mut check = |engine: EngineKind| -> Result<(), ReportError> {
        let state = installed
            .entry(engine)
            .or_insert_with(|| engine.engine().version().map_err(|e| e.to_string()));
        state.clone().map(|_| ()).map_err(ReportError::Plan)
    };
    for (a, spec) in scene.assemblies.iter().enumerate() {
        let exists = spec.path.join("meta.json").is_file();
        if !exists {
            // Declared with `generate` (the scene checks that): YADE must be there to make it.
            check(EngineKind::Yade).map_err(|e| {
                ReportError::Plan(format!(
                    "assembly `{}` does not exist yet and must be generated: {e}",
                    spec.name
                ))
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
                check(engine)?;
                continue;
            }
            if let Some(r) = found.first() {
                recorded.insert((a, t.kt_kn.to_bits(), t.truth), (*r).clone());
                continue;
            }
            let missing = format!(
                "truth `{}` of `{}` at kt/kn = {} is not recorded in {}",
                t.truth.name(),
                spec.name,
                t.kt_kn,
                spec.path.join("probes").display()
            );
            if scene.dem == DemPolicy::Recorded {
                return Err(ReportError::Plan(format!(
                    "{missing}, and the scene says dem = \"recorded\""
                )));
            }
            check(engine)
                .map_err(|e| ReportError::Plan(format!("{missing} and cannot be measured: {e}")))?;
        }
    }
    Ok(recorded)
}

/// Carries out the scene's plan.
pub fn run(scene: &Scene, options: &RunOptions) -> Result<Results, ReportError> {
    let recorded = preflight(scene)?;

    for spec in &scene.assemblies {
        if spec.path.join("meta.json").is_file() {
            continue;
        }
        let g = spec.generate.as_ref().expect("the scene requires generate");
        options.progress.note(&format!(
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
        };
        Yade::default()
            .generate(&params, &spec.path, options.progress)
            .map_err(ReportError::Dem)?;
    }

    let mut assemblies = Vec::new();
    let mut networks = Vec::new();
    for spec in &scene.assemblies {
        let options = crate::io::assembly::ReadOptions {
            max_gap: spec.max_gap.map_or(
                crate::io::assembly::MaxGap::Detect,
                crate::io::assembly::MaxGap::Absolute,
            ),
            ..Default::default()
        };
        let assembly = Assembly::read_with(&spec.path, options)?;
        let provenance = assembly.meta.get("provenance");
        let pressure = provenance
            .and_then(|p| p.get("pressure_measured"))
            .and_then(Value::as_f64);
        let command = provenance
            .and_then(|p| p.get("command"))
            .and_then(Value::as_str)
            .map(str::to_string);
        assemblies.push(AssemblyInfo {
            name: spec.name.clone(),
            path: spec.path.clone(),
            sha256: dem::assembly_hash(&spec.path).map_err(ReportError::Dem)?,
            statistics: network::statistics(&assembly),
            pressure,
            command,
        });
        networks.push(Network::from_assembly(&assembly));
    }

    let progress = options.progress;
    // The estimate against the elapsed time: cached jobs cost nothing, so it is an upper bound.
    let estimate: f64 = scene
        .jobs
        .iter()
        .map(|j| super::cost::job(&networks[j.assembly], j).seconds)
        .sum();
    progress.start(
        &format!(
            "jobs (≈ {} estimated)",
            crate::estimate::budget::seconds_text(estimate)
        ),
        scene.jobs.len() as u64,
    );
    let mut jobs = Vec::with_capacity(scene.jobs.len());
    for job in &scene.jobs {
        let info = &assemblies[job.assembly];
        progress.message(&format!(
            "{} kt/kn = {} {}",
            info.name,
            job.kt_kn,
            job.kind.label()
        ));
        let key = job_key(&info.sha256, job, scene.solver);
        let path = options.cache.map(|c| c.join(format!("{key}.json")));
        let compute = || {
            compute_job(&networks[job.assembly], job, &info.name, scene.solver).map_err(|source| {
                ReportError::Predict {
                    assembly: info.path.clone(),
                    source,
                }
            })
        };
        let record = match &path {
            // Locked per entry: concurrent reports on one cache compute each job once.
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
        jobs.push(record);
        progress.step();
    }
    progress.finish();

    let mut truths = Vec::new();
    let mut engines = std::collections::BTreeSet::new();
    for t in &scene.truths {
        let info = &assemblies[t.assembly];
        if t.truth == Truth::Exact {
            let job = jobs
                .iter()
                .find(|j| j.assembly == info.name && j.kt_kn == t.kt_kn && j.kind == JobKind::Exact)
                .expect("the plan computes the exact job of an exact truth");
            let row = job
                .rows
                .iter()
                .find(|r| r.basis == Basis::Stress)
                .expect("exact rows");
            truths.push(TruthRecord {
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
            });
            continue;
        }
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
                if scene.dem == DemPolicy::Live {
                    let copy = dem::private_copy(&info.path).map_err(ReportError::Dem)?;
                    let (r, _) = dem::probe(engine.as_ref(), copy.path(), &request)
                        .map_err(ReportError::Dem)?;
                    (r, "live")
                } else {
                    let (r, cached) = dem::probe(engine.as_ref(), &info.path, &request)
                        .map_err(ReportError::Dem)?;
                    (r, if cached { "recorded" } else { "live" })
                }
            }
        };
        crate::report::meaningful::check(
            &info.path.display().to_string(),
            crate::report::meaningful::probe(&result),
        )?;
        let producer = format!("{} {}", result.engine, result.engine_version);
        engines.insert(producer.clone());
        truths.push(TruthRecord {
            assembly: t.assembly,
            kt_kn: t.kt_kn,
            truth: t.truth,
            k: result.k,
            g: result.g,
            source,
            producer,
            seconds: result.seconds,
            strain: Some(result.strain),
            residual: Some(result.residual),
            note: result.reference.as_ref().map(|_| {
                format!(
                    "probed its own relaxed reference network ({} particles, {} contacts)",
                    result.particles, result.contacts
                )
            }),
        });
    }
    Ok(Results {
        assemblies,
        jobs,
        truths,
        engines: engines.into_iter().collect(),
    })
}
