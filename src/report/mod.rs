//! The report: a scene's deviation tables, figures and costs, as Markdown, CSV and SVG.
//!
//! `compute` carries out the scene's plan (with a content-keyed cache), `sections` writes the tables,
//! `plots` the figures (drawn by `figures`); `scene` parses the scene file that declares the plan. Everything but the timing (the speed section of the Markdown and `speed.csv`)
//! is a deterministic function of the scene and the assemblies.

use std::fmt::Write as _;
use std::fs;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::model::network::Statistics;
use crate::report::scene::{Scene, Truth};

pub mod bundled;
pub mod claims;
pub mod compute;
pub mod cost;
pub mod figures;
pub mod fluctuations;
pub mod meaningful;
pub mod paper;
pub mod plots;
pub mod reference;
pub mod scale;
pub mod scene;
pub mod sections;
pub mod summary;
pub mod two_d;

pub use compute::{Results, RunOptions};

/// Why a report could not be made.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error(transparent)]
    Assembly(#[from] crate::io::assembly::AssemblyError),
    #[error("{assembly}: {source}")]
    Predict {
        assembly: PathBuf,
        source: crate::estimate::PredictError,
    },
    #[error(transparent)]
    Dem(crate::dem::DemError),
    /// A scene's `synth` assembly could not be made.
    #[error("assembly `{assembly}`: {source}")]
    Synth {
        assembly: String,
        source: crate::model::synth::SynthError,
    },
    #[error(transparent)]
    Figure(#[from] crate::report::figures::FigureError),
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error(transparent)]
    Meaningless(#[from] crate::report::meaningful::Meaningless),
    /// The scene cannot be carried out as declared (found before any work).
    #[error(transparent)]
    Plan(#[from] PlanError),
}

/// Why a scene's plan cannot be carried out, found before any work. The engine's own error is the cause
/// (shared: one failed version check answers every truth that needs the engine).
#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    /// A truth is to be measured live, and its engine cannot run.
    #[error(transparent)]
    Engine(Arc<crate::dem::DemError>),
    /// A declared assembly is to be generated, and YADE cannot run.
    #[error("assembly `{assembly}` does not exist yet and must be generated")]
    MustGenerate {
        assembly: String,
        #[source]
        source: Arc<crate::dem::DemError>,
    },
    /// A truth is not recorded, and the scene forbids measuring it.
    #[error(
        "truth `{}` of `{assembly}` at kt/kn = {kt_kn} is not recorded in {}, and the scene says dem = \"recorded\"",
        truth.name(),
        probes.display()
    )]
    NotRecorded {
        truth: Truth,
        assembly: String,
        kt_kn: f64,
        probes: PathBuf,
    },
    /// A truth is not recorded, and its engine cannot run to measure it.
    #[error(
        "truth `{}` of `{assembly}` at kt/kn = {kt_kn} is not recorded in {} and cannot be measured",
        truth.name(),
        probes.display()
    )]
    CannotMeasure {
        truth: Truth,
        assembly: String,
        kt_kn: f64,
        probes: PathBuf,
        #[source]
        source: Arc<crate::dem::DemError>,
    },
}

/// Marks the start and end of the Markdown section whose numbers are timings (not reproducible).
pub const TIMING_BEGIN: &str = "<!-- timing: measured on this machine, differs between runs -->";
/// See [`TIMING_BEGIN`].
pub const TIMING_END: &str = "<!-- end of timing -->";

/// What a report run wrote and how much it computed.
#[derive(Clone, Debug)]
pub struct Written {
    pub markdown: PathBuf,
    pub files: Vec<PathBuf>,
    pub computed: usize,
    pub cached: usize,
    pub live_probes: usize,
}

/// Runs a scene and writes its report into `out`: `report.md`, `assemblies.csv`, `deviations.csv`,
/// `truths.csv`, `speed.csv`, `fluctuations.csv`, `results.json` and `figures/*.svg`, each through a temporary file and a
/// rename. The cache of job results lives in `out/cache` unless `cache` is false.
pub fn write(
    scene: &Scene,
    out: &Path,
    cache: bool,
    progress: &dyn crate::progress::Progress,
    command: &str,
) -> Result<Written, ReportError> {
    let cache_dir = out.join("cache");
    let options = RunOptions {
        cache: cache.then_some(cache_dir.as_path()),
        progress,
    };
    let results = compute::run(scene, &options)?;
    let (markdown, files) = render(scene, &results, out, command)?;
    let cached = results.jobs.iter().filter(|j| j.cached).count();
    Ok(Written {
        markdown,
        files,
        computed: results.jobs.len() - cached,
        cached,
        live_probes: results.truths.iter().filter(|t| t.source == "live").count(),
    })
}

/// Writes the report files of computed results into `out`; returns the Markdown path and every file.
pub fn render(
    scene: &Scene,
    results: &Results,
    out: &Path,
    command: &str,
) -> Result<(PathBuf, Vec<PathBuf>), ReportError> {
    // The output boundary: no job row that means nothing reaches a CSV, the Markdown or a figure.
    let tolerance = crate::estimate::exact::ExactOptions::default().tolerance;
    for job in &results.jobs {
        crate::report::meaningful::check("report", job.quantities(tolerance))?;
    }
    // Concurrent reports into one OUT write it one after the other; the holder removes the temporaries a
    // killed report left in OUT and OUT/figures (every writer there holds this lock).
    let io = |source| ReportError::Io {
        path: out.to_path_buf(),
        source,
    };
    let lock = crate::io::lock::EntryLock::acquire(&out.join("report.md"), |_| {}).map_err(io)?;
    lock.remove_temporaries_in(out);
    lock.remove_temporaries_in(&out.join("figures"));
    let mut files = Vec::new();
    let mut put = |name: &str, text: &str| -> Result<(), ReportError> {
        let path = out.join(name);
        write_atomic(&path, text)?;
        files.push(path);
        Ok(())
    };
    let figures = plots::all(scene, results)?;
    for (name, svg) in &figures {
        put(&format!("figures/{name}"), svg)?;
    }
    put("assemblies.csv", &sections::assemblies_csv(results))?;
    put("deviations.csv", &sections::deviations_csv(scene, results))?;
    put("truths.csv", &sections::truths_csv(results))?;
    put("speed.csv", &sections::speed_csv(results))?;
    put("fluctuations.csv", &fluctuations::csv(results))?;
    let json = serde_json::to_string_pretty(&serde_json::json!({
        "scene": scene.title,
        "assemblies": results.assemblies,
        "jobs": results.jobs,
        "truths": results.truths,
    }))
    .expect("JSON values serialise")
        + "\n";
    put("results.json", &json)?;
    let names: Vec<&str> = figures.iter().map(|(n, _)| n.as_str()).collect();
    let md = sections::markdown(scene, results, &names, command);
    put("report.md", &md)?;
    Ok((out.join("report.md"), files))
}

/// A human table of an assembly's statistics.
pub fn statistics_table(s: &Statistics) -> String {
    let mut out = String::new();
    // 2D: disks with fewer than 2 contacts are rattlers and RI = Z/3 (docs/METHOD.md, Two dimensions).
    let (rattlers, ri) = match s.dimension {
        crate::io::assembly::Dimension::Two => {
            ("rattlers (< 2 contacts, iterative)", "redundancy index Z/3")
        }
        crate::io::assembly::Dimension::Three => {
            ("rattlers (< 3 contacts, iterative)", "redundancy index Z/4")
        }
    };
    let rows: Vec<(&str, String)> = vec![
        ("particles", s.particles.to_string()),
        ("contacts", s.contacts.to_string()),
        (rattlers, s.rattlers.to_string()),
        ("network contacts", s.network_contacts.to_string()),
        ("Z (network)", format!("{:.4}", s.z)),
        ("Z (all particles)", format!("{:.4}", s.z_all)),
        (ri, format!("{:.4}", s.redundancy_index)),
        (
            "solid fraction (all)",
            format!("{:.4}", s.solid_fraction_all),
        ),
        (
            "solid fraction (no rattlers)",
            format!("{:.4}", s.solid_fraction_network),
        ),
        (
            "<R>, <R^2>, <R^3>",
            format!(
                "{:.5}, {:.5}, {:.5}",
                s.mean_radius, s.mean_radius2, s.mean_radius3
            ),
        ),
        ("radius ratio max/min", format!("{:.4}", s.radius_ratio)),
        ("mean overlap / R", format!("{:.3e}", s.mean_overlap)),
        (
            "fabric eigenvalues",
            format!(
                "{:.4}, {:.4}, {:.4}",
                s.fabric_eigenvalues[0], s.fabric_eigenvalues[1], s.fabric_eigenvalues[2]
            ),
        ),
        ("fabric anisotropy a", format!("{:.4}", s.fabric_anisotropy)),
    ];
    for (k, v) in rows {
        let _ = writeln!(out, "{k:<36} {v}");
    }
    out
}

/// Writes `text` to `path` through a temporary sibling, fsync and rename (`crate::io::atomic`).
pub fn write_atomic(path: &Path, text: &str) -> Result<(), ReportError> {
    let dir = path.parent().unwrap_or(Path::new("."));
    fs::create_dir_all(dir).map_err(|source| ReportError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    crate::io::atomic::write_atomic(path, text.as_bytes()).map_err(|source| ReportError::Io {
        path: path.to_path_buf(),
        source,
    })
}
