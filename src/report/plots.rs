//! The report's figures: the paper's Figs. 3–5 and the speed–accuracy chart, from a scene's results.

use crate::estimate::method::{Basis, Method};
use crate::report::figures::{self, FigureError, Legend, Panel, Series, Style};
use crate::report::scene::{Scene, Truth};

use super::compute::{AssemblyInfo, Results, TruthRecord};
use super::reference::{PAPER_G_3D, PAPER_G_M3, PAPER_K_M3, PAPER_Z, deviation, truths_of};

const WIDTH: u32 = 1100;
const HEIGHT: u32 = 440;

/// Assemblies in order of increasing Z (ties by name), with their indices.
pub fn by_z(results: &Results) -> Vec<(usize, &AssemblyInfo)> {
    let mut v: Vec<(usize, &AssemblyInfo)> = results.assemblies.iter().enumerate().collect();
    v.sort_by(|a, b| {
        a.1.statistics
            .z
            .total_cmp(&b.1.statistics.z)
            .then(a.1.name.cmp(&b.1.name))
    });
    v
}

/// The largest shell order up to 3 computed at every kt/kn of an assembly (Fig. 5's m).
pub fn common_order(scene: &Scene, results: &Results, a: usize) -> Option<usize> {
    let name = &results.assemblies[a].name;
    let ratios = scene.ratios(a);
    (1..=3).rev().find(|&m| {
        ratios.iter().all(|&k| {
            results
                .row(name, k, Method::Laf, Some(m), Basis::Stress)
                .is_some()
        })
    })
}

/// The LAF shell orders computed at kt/kn (on one assembly, or on any), ascending.
fn laf_orders(results: &Results, assembly: Option<&str>, kt: f64) -> Vec<usize> {
    let mut orders: Vec<usize> = results
        .jobs
        .iter()
        .filter(|j| j.kt_kn == kt && assembly.is_none_or(|a| j.assembly == a))
        .filter_map(|j| j.rows.first().and_then(|r| r.m))
        .collect();
    orders.sort_unstable();
    orders.dedup();
    orders
}

fn modulus(g: bool) -> (&'static str, fn(f64, f64) -> f64) {
    if g {
        ("G R/kn", |_, g| g)
    } else {
        ("K R/kn", |k, _| k)
    }
}

fn fig3(results: &Results, a: usize, kt: f64) -> Result<String, FigureError> {
    let info = &results.assemblies[a];
    let orders = laf_orders(results, Some(&info.name), kt);
    let span = |v: f64| {
        vec![
            (*orders.first().unwrap_or(&1) as f64, v),
            (*orders.last().unwrap_or(&1) as f64, v),
        ]
    };
    let truths = truths_of(results, a, kt);
    let panels = [false, true].map(|g| {
        let (label, pick) = modulus(g);
        let mut series = Vec::new();
        for (i, basis) in Basis::BOTH.into_iter().enumerate() {
            series.push(Series {
                name: format!("LAF {basis}-based"),
                points: orders
                    .iter()
                    .filter_map(|&m| {
                        results
                            .row(&info.name, kt, Method::Laf, Some(m), basis)
                            .map(|r| (m as f64, pick(r.k, r.g)))
                    })
                    .collect(),
                style: Style::LineMarkers,
                colour: i,
            });
        }
        if let Some(u) = results.row(&info.name, kt, Method::Uniform, None, Basis::Stress) {
            series.push(Series {
                name: "uniform strain".into(),
                points: span(pick(u.k, u.g)),
                style: Style::Dashed,
                colour: 3,
            });
        }
        for (i, t) in truths.iter().enumerate() {
            series.push(Series {
                name: format!("truth: {}", t.truth.name()),
                points: span(pick(t.k, t.g)),
                style: Style::Dashed,
                colour: 4 + i,
            });
        }
        // The paper measured against frozen-contact DEM: its deviations go on YADE's frozen truth when
        // there is one.
        let base = truths
            .iter()
            .find(|t| t.truth == Truth::YadeFrozen)
            .or(truths.first());
        if let Some(t) = base {
            let paper: Vec<(f64, f64)> = if g {
                (1..=3)
                    .map(|m| (m as f64, t.g * (1.0 + PAPER_G_3D[m - 1] / 100.0)))
                    .chain([(3.0, t.g * (1.0 + PAPER_G_M3.1 / 100.0))])
                    .collect()
            } else {
                vec![
                    (3.0, t.k * (1.0 + PAPER_K_M3.0 / 100.0)),
                    (3.0, t.k * (1.0 + PAPER_K_M3.1 / 100.0)),
                ]
            };
            series.push(Series {
                name: format!("paper (Z = {PAPER_Z}), on {}", t.truth.name()),
                points: paper,
                style: Style::Paper,
                colour: 0,
            });
        }
        Panel {
            title: format!(
                "{} against m: {} (Z = {:.2}), kt/kn = {kt}",
                &label[..1],
                info.name,
                info.statistics.z
            ),
            x_label: "shell order m".into(),
            y_label: format!("{label} (dimensionless)"),
            x_log: false,
            y_log: false,
            series,
            legend: Legend::UpperRight,
            headroom: 0.75,
            x_integer: true,
        }
    });
    figures::svg(&panels, WIDTH, HEIGHT)
}

fn fig4(results: &Results, kt: f64, truth: Truth, chosen: &[usize]) -> Result<String, FigureError> {
    let assemblies: Vec<(usize, &AssemblyInfo, &TruthRecord)> = by_z(results)
        .into_iter()
        .filter(|(a, _)| chosen.contains(a))
        .filter_map(|(a, i)| results.truth(a, kt, truth).map(|t| (a, i, t)))
        .collect();
    let orders = laf_orders(results, None, kt);
    let panels = [false, true].map(|g| {
        let (label, pick) = modulus(g);
        let mut series = Vec::new();
        for (i, &m) in orders.iter().enumerate() {
            for basis in Basis::BOTH {
                let points: Vec<(f64, f64)> = assemblies
                    .iter()
                    .filter_map(|(_, info, t)| {
                        let r = results.row(&info.name, kt, Method::Laf, Some(m), basis)?;
                        let u =
                            results.row(&info.name, kt, Method::Uniform, None, Basis::Stress)?;
                        let d = deviation(pick(r.k, r.g), pick(t.k, t.g), pick(u.k, u.g))?;
                        Some((info.statistics.z, 100.0 * d))
                    })
                    .collect();
                if points.len() >= 2 {
                    series.push(Series {
                        name: format!("m = {m}, {basis}"),
                        points,
                        style: if basis == Basis::Stress {
                            Style::LineMarkers
                        } else {
                            Style::Markers
                        },
                        colour: i,
                    });
                }
            }
        }
        let paper = if g { PAPER_G_M3 } else { PAPER_K_M3 };
        series.push(Series {
            name: "paper, m = 3 (stress, energy)".into(),
            points: vec![(PAPER_Z, paper.0), (PAPER_Z, paper.1)],
            style: Style::Paper,
            colour: 0,
        });
        Panel {
            title: format!(
                "deviation of {} from {}, kt/kn = {kt}",
                &label[..1],
                truth.name()
            ),
            x_label: "coordination number Z (no rattlers)".into(),
            y_label: format!("({}_LAF − {0}_truth)/{0}_truth  (%)", &label[..1]),
            x_log: false,
            y_log: false,
            series,
            legend: Legend::UpperRight,
            headroom: 0.6,
            x_integer: false,
        }
    });
    figures::svg(&panels, WIDTH, HEIGHT)
}

fn fig5(scene: &Scene, results: &Results, a: usize) -> Result<String, FigureError> {
    let info = &results.assemblies[a];
    let ratios = scene.ratios(a);
    let m = common_order(scene, results, a);
    let mut truth_kinds: Vec<Truth> = results
        .truths
        .iter()
        .filter(|t| t.assembly == a)
        .map(|t| t.truth)
        .collect();
    truth_kinds.sort();
    truth_kinds.dedup();
    let panels = [false, true].map(|g| {
        let (label, pick) = modulus(g);
        let mut series = Vec::new();
        if let Some(m) = m {
            for (i, basis) in Basis::BOTH.into_iter().enumerate() {
                series.push(Series {
                    name: format!("LAF m = {m}, {basis}-based"),
                    points: ratios
                        .iter()
                        .filter_map(|&k| {
                            results
                                .row(&info.name, k, Method::Laf, Some(m), basis)
                                .map(|r| (k, pick(r.k, r.g)))
                        })
                        .collect(),
                    style: Style::LineMarkers,
                    colour: i,
                });
            }
        }
        series.push(Series {
            name: "uniform strain".into(),
            points: ratios
                .iter()
                .filter_map(|&k| {
                    results
                        .row(&info.name, k, Method::Uniform, None, Basis::Stress)
                        .map(|r| (k, pick(r.k, r.g)))
                })
                .collect(),
            style: Style::Dashed,
            colour: 3,
        });
        for (i, t) in truth_kinds.iter().enumerate() {
            series.push(Series {
                name: format!("truth: {}", t.name()),
                points: ratios
                    .iter()
                    .filter_map(|&k| results.truth(a, k, *t).map(|t| (k, pick(t.k, t.g))))
                    .collect(),
                style: if *t == Truth::Exact {
                    Style::Dashed
                } else {
                    Style::Markers
                },
                colour: 4 + i,
            });
        }
        Panel {
            title: format!(
                "{} against kt/kn: {} (Z = {:.2})",
                &label[..1],
                info.name,
                info.statistics.z
            ),
            x_label: "stiffness ratio kt/kn".into(),
            y_label: format!("{label} (dimensionless)"),
            x_log: false,
            y_log: false,
            series,
            legend: Legend::UpperLeft,
            headroom: 0.75,
            x_integer: false,
        }
    });
    figures::svg(&panels, WIDTH, HEIGHT)
}

fn speed(results: &Results, a: usize, kt: f64, truth: Truth) -> Result<String, FigureError> {
    let info = &results.assemblies[a];
    let Some(t) = results.truth(a, kt, truth) else {
        return Err(FigureError {
            title: "speed and accuracy".into(),
            message: format!("no truth `{}` on `{}`", truth.name(), info.name),
        });
    };
    let u = results.row(&info.name, kt, Method::Uniform, None, Basis::Stress);
    let panels = [false, true].map(|g| {
        let (label, pick) = modulus(g);
        let scale = u.map_or(1.0, |u| pick(u.k, u.g));
        let mut series = Vec::new();
        let jobs: Vec<_> = results
            .jobs
            .iter()
            .filter(|j| j.assembly == info.name && j.kt_kn == kt)
            .collect();
        let point = |method: Method, basis: Basis| -> Vec<(f64, f64)> {
            jobs.iter()
                .filter_map(|j| {
                    let r = j
                        .rows
                        .iter()
                        .find(|r| r.method == method && r.basis == basis)?;
                    let d = deviation(pick(r.k, r.g), pick(t.k, t.g), scale)?;
                    Some((j.wall_seconds, 100.0 * d.abs()))
                })
                .collect()
        };
        for (name, method, basis, style, colour) in [
            (
                "uniform strain",
                Method::Uniform,
                Basis::Stress,
                Style::Markers,
                3,
            ),
            (
                "LAF stress-based, m = 1, 2, …",
                Method::Laf,
                Basis::Stress,
                Style::LineMarkers,
                0,
            ),
            (
                "LAF energy-based, m = 1, 2, …",
                Method::Laf,
                Basis::Energy,
                Style::LineMarkers,
                1,
            ),
            ("exact", Method::Exact, Basis::Stress, Style::Markers, 2),
        ] {
            let points = point(method, basis);
            if !points.is_empty() {
                series.push(Series {
                    name: name.into(),
                    points,
                    style,
                    colour,
                });
            }
        }
        let mut colour = 4;
        for d in truths_of(results, a, kt)
            .into_iter()
            .filter(|d| d.truth.engine().is_some() && d.truth != truth)
        {
            if let Some(x) = deviation(pick(d.k, d.g), pick(t.k, t.g), scale) {
                series.push(Series {
                    name: format!("{} probe ({})", d.truth.name(), d.source),
                    points: vec![(d.seconds, 100.0 * x.abs())],
                    style: Style::Markers,
                    colour,
                });
                colour += 1;
            }
        }
        Panel {
            title: format!(
                "|deviation| of {} from {}: {}",
                &label[..1],
                truth.name(),
                info.name
            ),
            x_label: "wall time (s, this machine)".into(),
            y_label: "|deviation| (%)".into(),
            x_log: true,
            y_log: true,
            series,
            legend: Legend::UpperRight,
            headroom: 0.8,
            x_integer: false,
        }
    });
    figures::svg(&panels, WIDTH, HEIGHT)
}

/// Every figure the scene declares, as (file name, SVG).
pub fn all(scene: &Scene, results: &Results) -> Result<Vec<(String, String)>, FigureError> {
    let mut out = Vec::new();
    if let Some((a, kt)) = scene.figures.shell_size {
        out.push(("fig3-shell-size.svg".into(), fig3(results, a, kt)?));
    }
    if let Some((kt, truth, chosen)) = &scene.figures.coordination {
        out.push((
            "fig4-coordination.svg".into(),
            fig4(results, *kt, *truth, chosen)?,
        ));
    }
    if let Some(a) = scene.figures.stiffness_ratio {
        out.push(("fig5-stiffness-ratio.svg".into(), fig5(scene, results, a)?));
    }
    if let Some((a, kt, truth)) = scene.figures.speed_accuracy {
        out.push(("speed-accuracy.svg".into(), speed(results, a, kt, truth)?));
    }
    if let Some((kt, chosen)) = &scene.figures.speed_scale {
        out.push((
            "scale-cost.svg".into(),
            super::scale::figure(results, *kt, chosen)?,
        ));
    }
    // Drawn whenever the results hold packings of both dimensions (section 6).
    if let Some(svg) = super::two_d::figure(results) {
        out.push(("fig6-dimensions.svg".into(), svg?));
    }
    Ok(out)
}
