//! Where the trade turns (issue 15, item 5): the cost of the exact solve against the LAF orders over the
//! network size N of a scale scene's assemblies, each LAF estimate beside its deviation from exact, so
//! that a reader sees at which N and accuracy the local field is cheaper than the exact answer.

use std::fmt::Write as _;

use crate::report::figures::{self, FigureError, Legend, Panel, Series, Style};
use crate::report::scene::{JobKind, Scene, Truth};

use super::compute::Results;
use super::reference::deviation;
use super::{TIMING_BEGIN, TIMING_END};

/// The heading of the section.
pub const HEADING: &str = "## 7b. Cost over the number of particles";

/// One estimator's cost on one assembly of the scale figure.
#[derive(Clone, Debug, PartialEq)]
pub struct ScaleRow {
    pub assembly: String,
    /// Network particles (rattlers out).
    pub particles: usize,
    pub z: f64,
    /// `exact` or `laf-mM`.
    pub job: JobKind,
    pub wall_seconds: f64,
    pub cpu_seconds: f64,
    pub peak_rss_mib: f64,
    /// CG iterations of the exact solve, when it records them.
    pub iterations: Option<u64>,
    /// Stress-based deviations of K and G from the exact solution, (estimate − exact)/exact.
    pub dk: Option<f64>,
    pub dg: Option<f64>,
}

/// The rows of the scale figure: for each chosen assembly (ascending N), exact then LAF m ascending.
pub fn rows(results: &Results, kt: f64, chosen: &[usize]) -> Vec<ScaleRow> {
    let mut out = Vec::new();
    let mut order: Vec<usize> = chosen.to_vec();
    let size = |a: usize| {
        let s = &results.assemblies[a].statistics;
        s.particles - s.rattlers
    };
    order.sort_by_key(|&a| (size(a), a));
    for a in order {
        let info = &results.assemblies[a];
        let Some(t) = results.truth(a, kt, Truth::Exact) else {
            continue;
        };
        let mut jobs: Vec<_> = results
            .jobs
            .iter()
            .filter(|j| {
                j.assembly == info.name
                    && j.kt_kn == kt
                    && matches!(j.kind, JobKind::Exact | JobKind::Laf(_))
            })
            .collect();
        jobs.sort_by_key(|j| j.kind);
        for j in jobs {
            let Some(r) = j.stress_row() else {
                continue;
            };
            out.push(ScaleRow {
                assembly: info.name.clone(),
                particles: size(a),
                z: info.statistics.z,
                job: j.kind,
                wall_seconds: j.wall_seconds,
                cpu_seconds: j.cpu_seconds,
                peak_rss_mib: j.peak_rss_mib,
                iterations: j.detail.get("iterations").and_then(|v| v.as_u64()),
                dk: deviation(r.k, t.k, t.k),
                dg: deviation(r.g, t.g, t.g),
            });
        }
    }
    out
}

fn label(job: JobKind) -> String {
    match job {
        JobKind::Laf(m) => format!("LAF m = {m}"),
        other => other.to_string(),
    }
}

fn percent(d: Option<f64>) -> String {
    d.map_or("-".into(), |d| format!("{:.2}", 100.0 * d.abs()))
}

/// The estimators of the rows, in order (exact first).
fn estimators(rows: &[ScaleRow]) -> Vec<JobKind> {
    let mut kinds: Vec<JobKind> = rows.iter().map(|r| r.job).collect();
    kinds.sort();
    kinds.dedup();
    kinds
}

/// `scale-cost.svg`: wall time against N, one line per estimator (each LAF line's name gives its |dG| from
/// exact at the smallest and largest N), and beside it the LAF |dG| against N.
pub fn figure(results: &Results, kt: f64, chosen: &[usize]) -> Result<String, FigureError> {
    let rows = rows(results, kt, chosen);
    if rows.is_empty() {
        return Err(FigureError {
            title: "cost over N".into(),
            message: format!("no exact or laf rows at kt/kn = {kt}"),
        });
    }
    let mut time = Vec::new();
    let mut accuracy = Vec::new();
    for (colour, kind) in estimators(&rows).into_iter().enumerate() {
        let mine: Vec<&ScaleRow> = rows.iter().filter(|r| r.job == kind).collect();
        let name = match kind {
            JobKind::Laf(_) => format!(
                "{} (|dG| {} % → {} %)",
                label(kind),
                percent(mine.first().and_then(|r| r.dg)),
                percent(mine.last().and_then(|r| r.dg))
            ),
            _ => label(kind),
        };
        time.push(Series {
            name: name.clone(),
            points: mine
                .iter()
                .map(|r| (r.particles as f64, r.wall_seconds.max(1e-6)))
                .collect(),
            style: Style::LineMarkers,
            colour,
        });
        if let JobKind::Laf(_) = kind {
            accuracy.push(Series {
                name: label(kind),
                points: mine
                    .iter()
                    .filter_map(|r| Some((r.particles as f64, 100.0 * r.dg?.abs().max(1e-6))))
                    .collect(),
                style: Style::LineMarkers,
                colour,
            });
        }
    }
    let panels = [
        Panel {
            title: format!("wall time against N, kt/kn = {kt}"),
            x_label: "network particles N".into(),
            y_label: "wall time (s, this machine)".into(),
            x_log: true,
            y_log: true,
            series: time,
            legend: Legend::UpperLeft,
            headroom: 0.75,
            x_integer: false,
        },
        Panel {
            title: "|deviation| of G (stress-based) from exact".into(),
            x_label: "network particles N".into(),
            y_label: "|dG| (%)".into(),
            x_log: true,
            y_log: true,
            series: accuracy,
            legend: Legend::UpperRight,
            headroom: 0.8,
            x_integer: false,
        },
    ];
    figures::svg(&panels, 1100, 440)
}

/// The section: the table of every row, with each LAF order's wall time as a fraction of exact's.
pub fn section(scene: &Scene, results: &Results, figure: Option<&str>) -> String {
    let Some((kt, chosen)) = &scene.figures.speed_scale else {
        return String::new();
    };
    let rows = rows(results, *kt, chosen);
    let mut out = format!(
        "{HEADING}\n\n{TIMING_BEGIN}\n\nThe exact solve against the LAF orders on assemblies of growing size, \
         kt/kn = {kt}, on this machine ({} logical CPUs): wall and CPU seconds and peak resident memory of \
         each job, its CG iterations (exact), and the stress-based deviations of the LAF moduli from the \
         exact ones (|dK|, |dG| in %). \"/ exact\" is the job's wall time over the exact solve's on the same \
         assembly: below 1 the local field is the cheaper answer at that accuracy.\n\n",
        std::thread::available_parallelism().map_or(0, |n| n.get()),
    );
    if let Some(f) = figure {
        let _ = writeln!(out, "![cost over N](figures/{f})\n");
    }
    out.push_str(
        "| assembly | N | Z | estimator | wall s | / exact | CPU s | peak MiB | CG it. | abs dK % | abs dG % |\n\
         |---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in &rows {
        let exact = rows
            .iter()
            .find(|e| e.assembly == r.assembly && e.job == JobKind::Exact)
            .map(|e| e.wall_seconds);
        let _ = writeln!(
            out,
            "| {} | {} | {:.2} | {} | {:.3} | {} | {:.3} | {:.0} | {} | {} | {} |",
            r.assembly,
            r.particles,
            r.z,
            label(r.job),
            r.wall_seconds,
            exact
                .filter(|e| *e > 0.0)
                .map_or("-".into(), |e| format!("{:.2}", r.wall_seconds / e)),
            r.cpu_seconds,
            r.peak_rss_mib,
            r.iterations.map_or("-".into(), |i| i.to_string()),
            percent(r.dk),
            percent(r.dg),
        );
    }
    let _ = writeln!(out, "\n{TIMING_END}\n");
    out
}
