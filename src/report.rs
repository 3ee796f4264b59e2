//! The report: statistics and predictions of a set of assemblies, as Markdown and JSON.

use std::fmt::Write as _;
use std::fs;
use std::path::{Path, PathBuf};

use serde_json::json;

use crate::assembly::Assembly;
use crate::dem::ProbeResult;
use crate::network::{self, Network, Statistics};
use crate::predict::{self, PredictOptions, Prediction};

/// Why a report could not be made.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error(transparent)]
    Assembly(#[from] crate::error::AssemblyError),
    #[error("{assembly}: {source}")]
    Predict {
        assembly: PathBuf,
        source: crate::error::PredictError,
    },
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{0}: no assembly directories (with a meta.json) found")]
    NoAssemblies(PathBuf),
}

/// A human table of an assembly's statistics.
pub fn statistics_table(s: &Statistics) -> String {
    let mut out = String::new();
    let rows: Vec<(&str, String)> = vec![
        ("particles", s.particles.to_string()),
        ("contacts", s.contacts.to_string()),
        ("rattlers (< 3 contacts, iterative)", s.rattlers.to_string()),
        ("network contacts", s.network_contacts.to_string()),
        ("Z (network)", format!("{:.4}", s.z)),
        ("Z (all particles)", format!("{:.4}", s.z_all)),
        ("redundancy index Z/4", format!("{:.4}", s.redundancy_index)),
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

/// Assembly directories (those with a `meta.json`) directly under `dir`, sorted by name.
pub fn assemblies_in(dir: &Path) -> Result<Vec<PathBuf>, ReportError> {
    let io = |source| ReportError::Io {
        path: dir.to_path_buf(),
        source,
    };
    let mut dirs: Vec<PathBuf> = fs::read_dir(dir)
        .map_err(io)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.join("meta.json").is_file())
        .collect();
    dirs.sort();
    if dirs.is_empty() {
        return Err(ReportError::NoAssemblies(dir.to_path_buf()));
    }
    Ok(dirs)
}

/// Runs the predictor on every assembly under `fixtures` and writes `report.md` and `predictions.json`
/// into `out` (each written to a temporary file and renamed). Returns the Markdown path.
pub fn write_default(
    fixtures: &Path,
    out: &Path,
    kt_kn: &[f64],
    shells: &[usize],
    progress: bool,
) -> Result<PathBuf, ReportError> {
    let mut md = String::new();
    let mut all = Vec::new();
    let mut paper_rows = Vec::new();
    let _ = writeln!(md, "# lafield report\n");
    let _ = writeln!(
        md,
        "Predictions of every estimator on the assemblies under `{}`; moduli are K R/kn, G R/kn; \
         deviations are from the exact global solution.\n",
        fixtures.display()
    );
    for dir in assemblies_in(fixtures)? {
        let assembly = Assembly::read(&dir)?;
        let stats = network::statistics(&assembly);
        let net = Network::from_assembly(&assembly);
        let name = dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        if progress {
            eprintln!("{name}: {} particles, Z = {:.3}", stats.particles, stats.z);
        }
        let _ = writeln!(md, "## {name}\n\n```\n{}```\n", statistics_table(&stats));
        let mut predictions: Vec<Prediction> = Vec::new();
        let recorded = crate::dem::recorded(&dir).unwrap_or_default();
        for &k in kt_kn {
            let mut options = PredictOptions::new(k, shells.to_vec());
            options.progress = progress;
            let p = predict::predict(&net, &options).map_err(|source| ReportError::Predict {
                assembly: dir.clone(),
                source,
            })?;
            let _ = writeln!(md, "```\n{}```\n", predict::table(&p, true));
            let _ = write!(md, "{}", truth_table(&p, &recorded, k));
            if (k - 0.8).abs() < 1e-12 {
                paper_rows.push(paper_row(&name, stats.z, &p, &recorded));
            }
            predictions.push(p);
        }
        all.push(json!({"assembly": name, "statistics": stats, "predictions": predictions}));
    }
    let _ = write!(md, "{}", paper_comparison(&paper_rows));
    let md_path = out.join("report.md");
    write_atomic(&md_path, &md)?;
    let text = serde_json::to_string_pretty(&all).expect("JSON values serialise") + "\n";
    write_atomic(&out.join("predictions.json"), &text)?;
    Ok(md_path)
}

/// One assembly's LAF shear and bulk deviations at kt/kn = 0.8 for m = 1..3, from the YADE frozen truth
/// when one is recorded, else from the exact solution.
struct PaperRow {
    name: String,
    z: f64,
    truth: String,
    /// (m, K stress, K energy, G stress, G energy) relative deviations.
    rows: Vec<(usize, f64, f64, f64, f64)>,
}

fn paper_row(name: &str, z: f64, p: &Prediction, recorded: &[ProbeResult]) -> PaperRow {
    let yade = recorded.iter().find(|r| {
        r.engine == "yade"
            && !r.prestress
            && (r.request.kt_kn - 0.8).abs() < 1e-12
            && r.request.paths == crate::dem::Paths::KG
            && r.request.options.get("avoid_granular_ratcheting")
                != Some(&serde_json::Value::Bool(false))
    });
    let (truth, k, g) = match (yade, p.get("exact", None, "stress")) {
        (Some(t), _) => (format!("YADE frozen ({})", t.engine_version), t.k, t.g),
        (None, Some(e)) => ("exact".to_string(), e.k, e.g),
        (None, None) => ("-".to_string(), f64::NAN, f64::NAN),
    };
    let rows = (1..=3)
        .filter_map(|m| {
            let s = p.get("laf", Some(m), "stress")?;
            let e = p.get("laf", Some(m), "energy")?;
            Some((
                m,
                s.k / k - 1.0,
                e.k / k - 1.0,
                s.g / g - 1.0,
                e.g / g - 1.0,
            ))
        })
        .collect();
    PaperRow {
        name: name.to_string(),
        z,
        truth,
        rows,
    }
}

/// The paper's reported deviations (METHOD.md) beside ours, for the assembly closest to its Z = 5.52.
fn paper_comparison(rows: &[PaperRow]) -> String {
    let Some(best) = rows
        .iter()
        .filter(|r| !r.rows.is_empty())
        .min_by(|a, b| (a.z - 5.52).abs().total_cmp(&(b.z - 5.52).abs()))
    else {
        return String::new();
    };
    let mut out = String::new();
    let _ = writeln!(
        out,
        "## Against the paper (kt/kn = 0.8)\n\nKruyt (2014) reports, for Z = 5.52 and m = 3, K within 1 % (stress) and \
         4 % (energy) and G within 4 % and 14 % of the DEM moduli, and shear deviations of 29, 12, 4 % for m = 1, 2, 3 \
         (23, 16, 11 % in 2D, Kruyt et al. 2010). Ours, on `{}` (Z = {:.2}), against {}:\n",
        best.name, best.z, best.truth
    );
    let _ = writeln!(
        out,
        "| m | K stress | K energy | G stress | G energy | paper G (3D) | paper G (2D) |"
    );
    let _ = writeln!(out, "|---|---|---|---|---|---|---|");
    let paper_g = [(29.0, 23.0), (12.0, 16.0), (4.0, 11.0)];
    for &(m, ks, ke, gs, ge) in &best.rows {
        let (p3, p2) = paper_g[m - 1];
        let _ = writeln!(
            out,
            "| {m} | {:+.2} % | {:+.2} % | {:+.2} % | {:+.2} % | {p3} % | {p2} % |",
            100.0 * ks,
            100.0 * ke,
            100.0 * gs,
            100.0 * ge
        );
    }
    let _ = writeln!(
        out,
        "\nThe paper's m = 3 values at Z = 5.52: K 1 % / 4 %, G 4 % / 14 % (stress / energy).\n"
    );
    out
}

/// The label of a recorded DEM truth: engine, mode and convention switches.
fn truth_label(r: &ProbeResult) -> String {
    let mut label = r.engine.clone();
    if r.prestress {
        label.push_str(" prestressed");
    } else {
        label.push_str(" frozen");
    }
    if r.request.options.get("avoid_granular_ratcheting") == Some(&serde_json::Value::Bool(false)) {
        label.push_str(" no-AGR");
    }
    if r.request.paths == crate::dem::Paths::Full {
        label.push_str(" (6 paths)");
    }
    label
}

/// Deviations of every estimator from each recorded DEM truth at `kt_kn` (Markdown), or nothing.
fn truth_table(p: &Prediction, recorded: &[ProbeResult], kt_kn: f64) -> String {
    let truths: Vec<&ProbeResult> = recorded
        .iter()
        .filter(|r| (r.request.kt_kn - kt_kn).abs() < 1e-12)
        .collect();
    if truths.is_empty() {
        return String::new();
    }
    let mut out = String::new();
    let _ = writeln!(
        out,
        "DEM truths recorded at kt/kn = {kt_kn} (engine version, moduli K R/kn, G R/kn):\n"
    );
    for t in &truths {
        let _ = writeln!(
            out,
            "- {} ({}): K = {:.6}, G = {:.6}{}, e = {:e}, residual {:.1e}",
            truth_label(t),
            t.engine_version,
            t.k,
            t.g,
            match (t.k_iso, t.g_iso) {
                (Some(k), Some(g)) => format!(", K_iso = {k:.6}, G_iso = {g:.6}"),
                _ => String::new(),
            },
            t.strain,
            t.residual
        );
    }
    let _ = writeln!(
        out,
        "\nRelative deviation (%) of each estimator's K / G from each truth:\n"
    );
    let _ = write!(out, "| estimator | m | basis |");
    for t in &truths {
        let _ = write!(out, " {} |", truth_label(t));
    }
    let _ = write!(out, "\n|---|---|---|");
    for _ in &truths {
        let _ = write!(out, "---|");
    }
    out.push('\n');
    for e in p
        .estimates
        .iter()
        .filter(|e| e.method != "uniform-analytical")
    {
        let _ = write!(
            out,
            "| {} | {} | {} |",
            e.method,
            e.m.map_or("-".into(), |m| m.to_string()),
            e.basis
        );
        for t in &truths {
            let _ = write!(
                out,
                " {:+.3} / {:+.3} |",
                100.0 * (e.k / t.k - 1.0),
                100.0 * (e.g / t.g - 1.0)
            );
        }
        out.push('\n');
    }
    out.push('\n');
    out
}

/// Writes `text` to `path` through a temporary file in the same directory and a rename.
pub fn write_atomic(path: &Path, text: &str) -> Result<(), ReportError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| ReportError::Io { path, source }
    };
    let dir = path.parent().unwrap_or(Path::new("."));
    fs::create_dir_all(dir).map_err(io(dir))?;
    let tmp = dir.join(format!(
        ".{}.tmp-{}",
        path.file_name()
            .map(|n| n.to_string_lossy())
            .unwrap_or_default(),
        std::process::id()
    ));
    fs::write(&tmp, text).map_err(io(&tmp))?;
    fs::rename(&tmp, path).map_err(io(path))
}
