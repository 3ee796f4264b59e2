//! Benchmarks: wall time, CPU time and peak memory of each estimator on one network, beside its accuracy.
//!
//! CPU time and peak RSS come from `/proc/self` (Linux); the peak is reset before each estimator through
//! `/proc/self/clear_refs`, so each row's peak is its own (plus what the process already held).

use std::fmt::Write as _;
use std::fs;
use std::time::Instant;

use serde::Serialize;

use crate::estimate::exact::{self, ExactOptions, PreconditionerKind, Solver};
use crate::estimate::laf;
use crate::estimate::method::Method;
use crate::model::contact::{self, ContactLaw};
use crate::model::field;
use crate::model::mandel::Moduli;
use crate::model::network::Network;

/// What a benchmark row measured: an estimator, or one of the DEM comparison rows of `--yade`.
/// Serialised as its name (`uniform`, `exact`, `laf`, `exact-yade`, `yade-probe`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(untagged)]
pub enum BenchEstimator {
    Estimate(Method),
    Dem(DemRow),
}

/// The rows of `bench --yade`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum DemRow {
    /// The exact solution under YADE's own contact convention.
    ExactYade,
    /// A live YADE frozen probe of the same network.
    YadeProbe,
}

impl std::fmt::Display for BenchEstimator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            BenchEstimator::Estimate(m) => m.fmt(f),
            BenchEstimator::Dem(DemRow::ExactYade) => f.pad("exact-yade"),
            BenchEstimator::Dem(DemRow::YadeProbe) => f.pad("yade-probe"),
        }
    }
}

/// One benchmark row.
#[derive(Clone, Debug, Serialize)]
pub struct BenchRow {
    pub estimator: BenchEstimator,
    pub particles: usize,
    pub m: Option<usize>,
    pub wall_seconds: f64,
    pub cpu_seconds: f64,
    pub peak_rss_mib: f64,
    /// CG iterations (exact) or mean inner particles per shell (laf).
    pub work: String,
    pub residual: Option<f64>,
    /// Stress-based K and G, dimensionless, and their deviation from exact.
    pub k: f64,
    pub g: f64,
    pub dev_k: Option<f64>,
    pub dev_g: Option<f64>,
}

fn cpu_seconds() -> f64 {
    // Fields 14 and 15 of /proc/self/stat: user and system time in clock ticks (100 per second on Linux).
    let Ok(stat) = fs::read_to_string("/proc/self/stat") else {
        return f64::NAN;
    };
    let after = stat.rsplit_once(')').map(|(_, rest)| rest).unwrap_or("");
    let fields: Vec<&str> = after.split_whitespace().collect();
    let tick = |i: usize| {
        fields
            .get(i)
            .and_then(|v| v.parse::<f64>().ok())
            .unwrap_or(f64::NAN)
    };
    (tick(11) + tick(12)) / 100.0
}

fn reset_peak() {
    let _ = fs::write("/proc/self/clear_refs", "5");
}

fn peak_rss_mib() -> f64 {
    fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines().find(|l| l.starts_with("VmHWM:")).and_then(|l| {
                l.split_whitespace()
                    .nth(1)
                    .and_then(|v| v.parse::<f64>().ok())
            })
        })
        .map_or(f64::NAN, |kib| kib / 1024.0)
}

/// Runs `f` and returns its value, wall seconds, CPU seconds and peak RSS (MiB) since the reset.
pub fn measure<T>(f: impl FnOnce() -> T) -> (T, f64, f64, f64) {
    reset_peak();
    let cpu = cpu_seconds();
    let start = Instant::now();
    let out = f();
    (
        out,
        start.elapsed().as_secs_f64(),
        cpu_seconds() - cpu,
        peak_rss_mib(),
    )
}

/// Runs uniform, the exact solve under each of `exact` (the first is the reference of the deviations)
/// and LAF for each shell order on a network and measures each.
pub fn run(
    network: &Network,
    kt_kn: f64,
    shells: &[usize],
    exact: &[ExactOptions],
    progress: &dyn crate::progress::Progress,
) -> Result<Vec<BenchRow>, crate::estimate::PredictError> {
    let law = ContactLaw::with_ratio(kt_kn);
    // R̄/kn in 3D, 1/kn in 2D; the moduli of the network's dimension (docs/METHOD.md, Two dimensions).
    let factor = network.dimensionless(law.kn);
    let n = network.len();
    let mut rows = Vec::new();
    let moduli =
        |m: &nalgebra::Matrix6<f64>| Moduli::from_stiffness_in(&(m * factor), network.dimension);

    let (pair, wall, cpu, rss) = measure(|| {
        let elements = contact::elements(network, &law);
        field::evaluate(&elements, None, network.volume)
    });
    let u = moduli(&pair.stress);
    rows.push(BenchRow {
        estimator: BenchEstimator::Estimate(Method::Uniform),
        particles: n,
        m: None,
        wall_seconds: wall,
        cpu_seconds: cpu,
        peak_rss_mib: rss,
        work: "-".into(),
        residual: None,
        k: u.k,
        g: u.g,
        dev_k: None,
        dev_g: None,
    });

    // Deviations are relative to the exact moduli (the first exact row's) when they were computed.
    let mut exact_moduli: Option<Moduli> = None;
    for options in exact {
        let (solution, wall, cpu, rss) = measure(|| {
            let elements = contact::elements(network, &law);
            exact::solve(network, &elements, options).map(|s| {
                let pair = field::evaluate(&elements, Some(&s.field), network.volume);
                (s.iterations, s.solver, s.preconditioner, s.residual, pair)
            })
        });
        let (iterations, used, preconditioner, residual, pair) = solution?;
        let x = moduli(&pair.stress);
        let reference = *exact_moduli.get_or_insert(x);
        rows.push(BenchRow {
            estimator: BenchEstimator::Estimate(Method::Exact),
            particles: n,
            m: None,
            wall_seconds: wall,
            cpu_seconds: cpu,
            peak_rss_mib: rss,
            work: match (used, preconditioner.unwrap_or(options.preconditioner)) {
                (Solver::Direct, _) => format!("{iterations} chol it."),
                (_, PreconditionerKind::BlockJacobi | PreconditionerKind::Auto) => {
                    format!("{iterations} CG it.")
                }
                (_, PreconditionerKind::TwoLevel) => format!("{iterations} 2L it."),
                (_, PreconditionerKind::Smoothed) => format!("{iterations} SA it."),
                (_, PreconditionerKind::VCycle) => format!("{iterations} MG it."),
                (_, PreconditionerKind::Ssor) => format!("{iterations} SSOR it."),
                (_, PreconditionerKind::BlockCg) => format!("{iterations} BCG it."),
            },
            residual: Some(residual),
            k: x.k,
            g: x.g,
            dev_k: Some(x.k / reference.k - 1.0),
            dev_g: Some(x.g / reference.g - 1.0),
        });
    }
    if let Some(x) = exact_moduli {
        rows[0].dev_k = Some(u.k / x.k - 1.0);
        rows[0].dev_g = Some(u.g / x.g - 1.0);
    }

    for &m in shells {
        let ((stats, pair), wall, cpu, rss) = measure(|| {
            let elements = contact::elements(network, &law);
            let s = laf::solve(network, &elements, &law, m, faer::Par::rayon(0), progress);
            let pair = field::evaluate(&elements, Some(&s.field), network.volume);
            (s.stats, pair)
        });
        let l = moduli(&pair.stress);
        rows.push(BenchRow {
            estimator: BenchEstimator::Estimate(Method::Laf),
            particles: n,
            m: Some(m),
            wall_seconds: wall,
            cpu_seconds: cpu,
            peak_rss_mib: rss,
            work: format!("{:.1} inner", stats.inner_mean),
            residual: None,
            k: l.k,
            g: l.g,
            dev_k: exact_moduli.as_ref().map(|x| l.k / x.k - 1.0),
            dev_g: exact_moduli.as_ref().map(|x| l.g / x.g - 1.0),
        });
    }
    Ok(rows)
}

/// The benchmark table of one assembly of the given dimension.
pub fn table(rows: &[BenchRow], dimension: crate::io::assembly::Dimension) -> String {
    let (k, g) = dimension.moduli_labels();
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{:<9} {:>8} {:>2} {:>9} {:>9} {:>9} {:>14} {:>9} {:>9} {:>9} {:>8} {:>8}",
        "estimator",
        "N",
        "m",
        "wall s",
        "CPU s",
        "peak MiB",
        "work",
        "residual",
        k,
        g,
        "dK %",
        "dG %"
    );
    for r in rows {
        let pct = crate::estimate::predict::deviation_percent;
        let _ = writeln!(
            out,
            "{:<9} {:>8} {:>2} {:>9.3} {:>9.3} {:>9.1} {:>14} {:>9} {:>9.6} {:>9.6} {:>8} {:>8}",
            r.estimator,
            r.particles,
            r.m.map_or("-".into(), |m| m.to_string()),
            r.wall_seconds,
            r.cpu_seconds,
            r.peak_rss_mib,
            r.work,
            r.residual.map_or("-".into(), |x| format!("{x:.1e}")),
            r.k,
            r.g,
            pct(r.dev_k),
            pct(r.dev_g)
        );
    }
    out
}

fn children_cpu_seconds() -> f64 {
    // SAFETY: `rusage` is plain integers, for which all-zero bytes are a valid value.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: getrusage writes one `rusage` into the struct we own and pass by exclusive reference.
    let status = unsafe { libc::getrusage(libc::RUSAGE_CHILDREN, &mut usage) };
    if status != 0 {
        return f64::NAN;
    }
    let t = |v: libc::timeval| v.tv_sec as f64 + v.tv_usec as f64 * 1e-6;
    t(usage.ru_utime) + t(usage.ru_stime)
}

/// Exact against a live YADE frozen probe of the same network, in one run: the exact solution under
/// YADE's own contact convention (so both answer the same linear problem), then the probe on a private
/// copy of the assembly (an empty cache, so YADE really runs). The probe's row carries its deviation
/// from that exact solution; its CPU time is YADE's (a child process).
pub fn against_yade(
    dir: &std::path::Path,
    kt_kn: f64,
) -> Result<Vec<BenchRow>, crate::dem::DemError> {
    use crate::dem::{self, Engine, ProbeRequest};
    let copy = dem::private_copy(dir)?;
    let assembly = crate::io::assembly::Assembly::read(copy.path())?;
    let network = Network::from_assembly(&assembly);
    let yade = crate::dem::yade::Yade::default();
    let request = ProbeRequest::defaults(dem::EngineKind::Yade, kt_kn, 1e-6);
    let law = ContactLaw::with_ratio(kt_kn);
    let factor = network.dimensionless(law.kn);
    let ((solution, pair), wall, cpu, rss) = measure(|| {
        let elements = contact::elements_with(&network, &law, yade.convention(&request));
        let s = exact::solve(&network, &elements, &ExactOptions::default());
        let pair = s
            .as_ref()
            .ok()
            .map(|s| field::evaluate(&elements, Some(&s.field), network.volume));
        (s, pair)
    });
    let solution = solution?;
    let x = Moduli::from_stiffness_in(&(pair.expect("solved").stress * factor), network.dimension);
    let mut rows = vec![BenchRow {
        estimator: BenchEstimator::Dem(DemRow::ExactYade),
        particles: network.len(),
        m: None,
        wall_seconds: wall,
        cpu_seconds: cpu,
        peak_rss_mib: rss,
        work: "sparse LU".into(),
        residual: Some(solution.residual),
        k: x.k,
        g: x.g,
        dev_k: Some(0.0),
        dev_g: Some(0.0),
    }];
    let child = children_cpu_seconds();
    let start = Instant::now();
    let (probe, _) = dem::probe(&yade, copy.path(), &request)?;
    rows.push(BenchRow {
        estimator: BenchEstimator::Dem(DemRow::YadeProbe),
        particles: probe.particles,
        m: None,
        wall_seconds: start.elapsed().as_secs_f64(),
        cpu_seconds: children_cpu_seconds() - child,
        peak_rss_mib: f64::NAN,
        work: format!("{} steps", probe.steps),
        residual: Some(probe.residual),
        k: probe.k,
        g: probe.g,
        dev_k: Some(probe.k / x.k - 1.0),
        dev_g: Some(probe.g / x.g - 1.0),
    });
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::assembly::Dimension;

    #[test]
    fn the_header_names_the_moduli_of_the_dimension() {
        let header = |d| table(&[], d).lines().next().unwrap_or("").to_string();
        assert!(header(Dimension::Three).contains("K R/kn"));
        // 2D moduli are forces per length: no R̄ in their scale.
        assert!(header(Dimension::Two).contains("K/kn"));
        assert!(!header(Dimension::Two).contains("R/kn"));
    }
}
