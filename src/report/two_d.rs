//! Two and three dimensions (the paper's Section 6.4): our 2D packing nearest the paper's Z = 4.08 against
//! our 3D packing at the same redundancy index, and the deviations of every packing of either dimension
//! against RI (RI = Z/3 in 2D, Z/4 in 3D: docs/METHOD.md, *Two dimensions*).

use std::fmt::Write as _;

use crate::estimate::method::{Basis, Method};
use crate::io::assembly::Dimension;
use crate::report::figures::{self, FigureError, Legend, Panel, Series, Style};
use crate::report::scene::Truth;

use super::compute::{Results, TruthRecord};
use super::paper;
use super::reference::{PAPER_G_2D, PAPER_G_3D};

/// Kruyt et al. (2010)'s 2D assembly, as the paper quotes it: Z = 4.08 at kt/kn = 0.75.
pub const PAPER_Z_2D: f64 = 4.08;
/// The stiffness ratio of the paper's 2D numbers.
pub const PAPER_KT_KN_2D: f64 = 0.75;
/// The stiffness ratio of the paper's 3D numbers.
pub const PAPER_KT_KN_3D: f64 = 0.8;
/// Shell orders of the figure (the m = 1..4).
const FIGURE_ORDERS: [usize; 4] = [1, 2, 3, 4];
/// The uniform strain's G must miss the truth by at least this fraction for a packing to enter the
/// comparison: on a lattice the affine field is (nearly) exact, every LAF deviation is ~0 and the
/// convergence ratio m = 3 / m = 1 is 0/0; 1 % is far below any disordered packing's (≥ 10 % here).
const MIN_UNIFORM_G_DEVIATION: f64 = 0.01;

/// The redundancy index of a network of coordination `z`: 2 force components per contact against 3
/// equations per disk, 3 per contact against 6 per sphere.
pub fn redundancy_index(dimension: Dimension, z: f64) -> f64 {
    match dimension {
        Dimension::Two => z / 3.0,
        Dimension::Three => z / 4.0,
    }
}

/// The paper's kt/kn in a dimension.
pub fn paper_kt_kn(dimension: Dimension) -> f64 {
    match dimension {
        Dimension::Two => PAPER_KT_KN_2D,
        Dimension::Three => PAPER_KT_KN_3D,
    }
}

fn dimension_of(results: &Results, a: usize) -> Dimension {
    results.assemblies[a].statistics.dimension
}

fn ri_of(results: &Results, a: usize) -> f64 {
    let s = &results.assemblies[a].statistics;
    redundancy_index(s.dimension, s.z)
}

/// An assembly's truth for this section: YADE's frozen probe where recorded (the paper measured against
/// frozen-contact DEM), else the exact solution.
pub fn truth_of(results: &Results, a: usize, kt: f64) -> Option<&TruthRecord> {
    results
        .truth(a, kt, Truth::YadeFrozen)
        .or_else(|| results.truth(a, kt, Truth::Exact))
}

/// Signed deviation (fraction) of LAF order m in `basis` from `truth`, for G or K.
fn laf_dev(
    results: &Results,
    a: usize,
    kt: f64,
    m: usize,
    basis: Basis,
    g: bool,
    truth: &TruthRecord,
) -> Option<f64> {
    paper::deviation_from(results, a, kt, Method::Laf, Some(m), basis, g, truth)
}

/// The disordered assemblies of a dimension (see [`MIN_UNIFORM_G_DEVIATION`]) with LAF m = 1..3 at its
/// paper kt/kn and a truth there.
fn candidates(results: &Results, dimension: Dimension) -> Vec<usize> {
    let kt = paper_kt_kn(dimension);
    (0..results.assemblies.len())
        .filter(|&a| dimension_of(results, a) == dimension)
        .filter(|&a| {
            let name = &results.assemblies[a].name;
            let has_laf = (1..=3).all(|m| {
                results
                    .row(name, kt, Method::Laf, Some(m), Basis::Stress)
                    .is_some()
            });
            let fluctuates = truth_of(results, a, kt).is_some_and(|t| {
                results
                    .row(name, kt, Method::Uniform, None, Basis::Stress)
                    .is_some_and(|u| (u.g / t.g - 1.0).abs() >= MIN_UNIFORM_G_DEVIATION)
            });
            has_laf && fluctuates
        })
        .collect()
}

fn nearest(pool: &[usize], target: f64, of: impl Fn(usize) -> f64) -> Option<usize> {
    pool.iter()
        .copied()
        .min_by(|&x, &y| (of(x) - target).abs().total_cmp(&(of(y) - target).abs()))
}

/// The comparison of Section 6.4: our 2D packing nearest Z = 4.08 and our 3D packing nearest its RI.
#[derive(Clone, Copy, Debug)]
pub struct Pair {
    pub two: usize,
    pub three: Option<usize>,
}

/// The pair of the section, if the results hold a 2D packing with LAF m = 1..3 at kt/kn = 0.75.
pub fn pair(results: &Results) -> Option<Pair> {
    let z_of = |a: usize| results.assemblies[a].statistics.z;
    let two = nearest(&candidates(results, Dimension::Two), PAPER_Z_2D, z_of)?;
    let ri = ri_of(results, two);
    let three = nearest(&candidates(results, Dimension::Three), ri, |a| {
        ri_of(results, a)
    });
    Some(Pair { two, three })
}

/// The stress-based G deviations (%) of LAF m = 1..3 on an assembly at its dimension's paper kt/kn,
/// against its section truth.
pub fn g_deviations(results: &Results, a: usize) -> Option<[f64; 3]> {
    let kt = paper_kt_kn(dimension_of(results, a));
    let t = truth_of(results, a, kt)?;
    let d = |m| laf_dev(results, a, kt, m, Basis::Stress, true, t).map(|d| 100.0 * d);
    Some([d(1)?, d(2)?, d(3)?])
}

fn pct(d: Option<f64>) -> String {
    d.map_or("-".into(), |d| format!("{:+.2}", 100.0 * d))
}

/// Section 6 of the report: the paper's 2D and 3D numbers beside ours, then every packing against RI.
pub fn section(results: &Results, figure: Option<&str>, fallback: String) -> String {
    let Some(p) = pair(results) else {
        return fallback;
    };
    let two = &results.assemblies[p.two];
    let t2 = truth_of(results, p.two, PAPER_KT_KN_2D).expect("a candidate has a truth");
    let mut out = format!(
        "## 6. Two and three dimensions (the paper's Section 6.4)\n\nLAF deviations against m in 2D and 3D at equal \
         redundancy index (RI = Z/3 for disks, Z/4 for spheres). The paper quotes Kruyt et al. (2010) for 2D (Z = 4.08, \
         kt/kn = 0.75) and its own 3D assemblies (Z = 5.52, kt/kn = 0.8). Ours: the 2D packing `{}` (Z = {:.3}, RI = {:.3}, \
         kt/kn = {PAPER_KT_KN_2D}, against `{}`)",
        two.name,
        two.statistics.z,
        ri_of(results, p.two),
        t2.truth.name()
    );
    let t3 = p
        .three
        .and_then(|a| truth_of(results, a, PAPER_KT_KN_3D).map(|t| (a, t)));
    match t3 {
        Some((a, t)) => {
            let _ = write!(
                out,
                " and the 3D packing nearest its RI, `{}` (Z = {:.3}, RI = {:.3}, kt/kn = {PAPER_KT_KN_3D}, against `{}`).",
                results.assemblies[a].name,
                results.assemblies[a].statistics.z,
                ri_of(results, a),
                t.truth.name()
            );
        }
        None => out.push_str("; no 3D packing with LAF m = 1..3 at kt/kn = 0.8."),
    }
    out.push_str(
        " Deviations in %, (LAF − truth)/truth.\n\n| m | G: paper 2D | G: ours 2D stress | G: ours 2D energy | G: paper 3D | \
         G: ours 3D stress | G: ours 3D energy | K: ours 2D stress | K: ours 2D energy | K: ours 3D stress | K: ours 3D energy |\n\
         |---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for m in 1..=3 {
        let d2 = |basis, g| pct(laf_dev(results, p.two, PAPER_KT_KN_2D, m, basis, g, t2));
        let d3 = |basis, g| {
            pct(t3.and_then(|(a, t)| laf_dev(results, a, PAPER_KT_KN_3D, m, basis, g, t)))
        };
        let _ = writeln!(
            out,
            "| {m} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            PAPER_G_2D[m - 1],
            d2(Basis::Stress, true),
            d2(Basis::Energy, true),
            PAPER_G_3D[m - 1],
            d3(Basis::Stress, true),
            d3(Basis::Energy, true),
            d2(Basis::Stress, false),
            d2(Basis::Energy, false),
            d3(Basis::Stress, false),
            d3(Basis::Energy, false),
        );
    }
    out.push_str(
        "\nEvery disordered packing (the uniform strain's G off its truth by ≥ 1 %: lattices, where the ratio is 0/0, \
         are left out) with LAF m = 1..3 at its dimension's kt/kn (2D 0.75, 3D 0.8), by RI: stress-based G deviation \
         (%) from its truth (YADE frozen where recorded, else exact) and the ratio m = 3 / m = 1, the paper's measure of \
         convergence in m (smaller: faster).\n\n| dimension | assembly | Z | RI | truth | m = 1 | m = 2 | m = 3 | m = 3 / m = 1 |\n\
         |---|---|---|---|---|---|---|---|---|\n",
    );
    let mut all: Vec<usize> = candidates(results, Dimension::Two);
    all.extend(candidates(results, Dimension::Three));
    all.sort_by(|&x, &y| ri_of(results, x).total_cmp(&ri_of(results, y)));
    for a in all {
        let kt = paper_kt_kn(dimension_of(results, a));
        let (Some(d), Some(t)) = (g_deviations(results, a), truth_of(results, a, kt)) else {
            continue;
        };
        let _ = writeln!(
            out,
            "| {}D | `{}` | {:.3} | {:.3} | {} | {:+.2} | {:+.2} | {:+.2} | {:.2} |",
            match dimension_of(results, a) {
                Dimension::Two => 2,
                Dimension::Three => 3,
            },
            results.assemblies[a].name,
            results.assemblies[a].statistics.z,
            ri_of(results, a),
            t.truth.name(),
            d[0],
            d[1],
            d[2],
            d[2] / d[0]
        );
    }
    let _ = writeln!(
        out,
        "\nThe paper's ratios: 2D {:.2}, 3D {:.2}.\n",
        PAPER_G_2D[2] / PAPER_G_2D[0],
        PAPER_G_3D[2] / PAPER_G_3D[0]
    );
    if let Some(f) = figure {
        let _ = writeln!(out, "![2D and 3D against RI](figures/{f})\n");
    }
    out
}

/// The figure: stress-based K and G deviations of LAF m = 1..4 from each packing's truth against RI, 2D
/// (kt/kn 0.75) and 3D (kt/kn 0.8) together; none unless each dimension has two packings.
pub fn figure(results: &Results) -> Option<Result<String, FigureError>> {
    let two = candidates(results, Dimension::Two);
    let three = candidates(results, Dimension::Three);
    if two.len() < 2 || three.len() < 2 {
        return None;
    }
    let panels = [false, true].map(|g| {
        let letter = if g { "G" } else { "K" };
        let mut series = Vec::new();
        for (i, &m) in FIGURE_ORDERS.iter().enumerate() {
            for (dim, pool) in [(2, &two), (3, &three)] {
                let mut points: Vec<(f64, f64)> = pool
                    .iter()
                    .filter_map(|&a| {
                        let kt = paper_kt_kn(dimension_of(results, a));
                        let t = truth_of(results, a, kt)?;
                        let d = laf_dev(results, a, kt, m, Basis::Stress, g, t)?;
                        Some((ri_of(results, a), 100.0 * d))
                    })
                    .collect();
                points.sort_by(|x, y| x.0.total_cmp(&y.0));
                if points.len() >= 2 {
                    series.push(Series {
                        name: format!("{dim}D, m = {m}"),
                        points,
                        style: if dim == 2 { Style::LineMarkers } else { Style::Markers },
                        colour: i,
                    });
                }
            }
        }
        Panel {
            title: format!("stress-based LAF deviation of {letter}: 2D (kt/kn 0.75, lines) and 3D (kt/kn 0.8, markers)"),
            x_label: "redundancy index RI (Z/3 in 2D, Z/4 in 3D)".into(),
            y_label: format!("({letter}_LAF − {letter}_truth)/{letter}_truth  (%)"),
            x_log: false,
            y_log: false,
            series,
            legend: Legend::UpperRight,
            headroom: 0.6,
            x_integer: false,
        }
    });
    Some(figures::svg(&panels, 1100, 440))
}
