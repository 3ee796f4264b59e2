//! The paper's numbers at the paper's coordination number: each of Kruyt (2014)'s reported deviations
//! beside ours on a packing at its Z = 5.52, beside the values interpolated linearly in Z between the
//! packings that bracket 5.52, and beside the nearest other packing (the comparison made before a
//! packing at 5.52 existed), with the difference in percentage points.
//!
//! The truth is the exact solution of the paper's linear problem (frozen contacts, no Coulomb limit,
//! its contact-point convention): it is what the paper's frozen-contact DEM solves, it exists at every
//! kt/kn of every packing, and so the interpolation and the ranges compare like with like. The paper
//! reports magnitudes ("the relative deviation is 1 %"), so ours are |estimate / truth − 1| in %.

use std::fmt::Write as _;

use crate::estimate::method::{Basis, Method};
use crate::report::scene::{Scene, Truth};

use super::compute::{Results, TruthRecord};
use super::reference::{PAPER_G_3D, PAPER_G_M3, PAPER_K_M3, PAPER_Z, deviation};

/// How far a packing's network Z may be from the paper's to count as "at the paper's Z" (issue 19:
/// 5.52 ± 0.02; 2,000-sphere packings of one protocol and pressure scatter by a few hundredths in Z).
pub const Z_TOLERANCE: f64 = 0.02;
/// The agreement the reproduction aims for, in percentage points (issue 19).
pub const AGREEMENT_POINTS: f64 = 1.5;
/// The kt/kn of the paper's headline numbers (Section 6.1).
pub const PAPER_KT_KN: f64 = 0.8;
/// Fig. 4 (Section 6.2): m = 3 stress-based deviations over Z, K from 1 to 6 %.
pub const PAPER_FIG4_K: (f64, f64) = (1.0, 6.0);
/// Fig. 4: G from 2 to 16 %.
pub const PAPER_FIG4_G: (f64, f64) = (2.0, 16.0);
/// Fig. 5 (Section 6.3): m = 3 stress-based deviations over kt/kn in 0.2–1.0 at Z = 5.52, K 1–2 %.
pub const PAPER_FIG5_K: (f64, f64) = (1.0, 2.0);
/// Fig. 5: G 3–6 %.
pub const PAPER_FIG5_G: (f64, f64) = (3.0, 6.0);
/// The paper's loosest packing (Section 7: "the lowest coordination number (Z = 4)").
pub const PAPER_Z_LOOSEST: f64 = 4.0;

/// A number or a range (lo, hi) of deviation magnitudes, in %.
pub type Span = (f64, f64);

/// One of the paper's numbers and ours three ways.
#[derive(Clone, Debug, PartialEq)]
pub struct Line {
    pub label: String,
    /// The paper's value (lo = hi) or range.
    pub paper: Span,
    /// On the packing at the paper's Z.
    pub equal_z: Option<Span>,
    /// Interpolated linearly in Z to 5.52 between the bracketing packings.
    pub interpolated: Option<Span>,
    /// On the nearest other packing.
    pub nearest: Option<Span>,
}

/// Ours − paper in percentage points: for a range, the end that is further off (signed).
pub fn difference(paper: Span, ours: Option<Span>) -> Option<f64> {
    let (lo, hi) = ours?;
    let (a, b) = (lo - paper.0, hi - paper.1);
    Some(if a.abs() > b.abs() { a } else { b })
}

/// The whole comparison: which packings, and the lines.
#[derive(Clone, Debug, PartialEq)]
pub struct Comparison {
    /// The truth every deviation is measured against.
    pub truth: Truth,
    /// The packing within [`Z_TOLERANCE`] of 5.52, if any.
    pub equal: Option<usize>,
    /// The bracketing packings (highest Z below 5.52, lowest above), the equal-Z one excluded.
    pub below: Option<usize>,
    pub above: Option<usize>,
    /// The packing nearest 5.52 other than the equal-Z one.
    pub nearest: Option<usize>,
    /// The packings the comparison draws on (the paper-like ones), by index.
    pub candidates: Vec<usize>,
    pub lines: Vec<Line>,
}

/// Deviation magnitude in % of the LAF at shell order `m`, `basis`, K or G (`g`), from the exact truth.
pub fn laf_deviation(
    results: &Results,
    a: usize,
    kt: f64,
    m: usize,
    basis: Basis,
    g: bool,
) -> Option<f64> {
    signed_deviation(results, a, kt, Method::Laf, Some(m), basis, g).map(f64::abs)
}

/// Signed deviation in % of an estimator's row from the exact truth (none without either).
pub fn signed_deviation(
    results: &Results,
    a: usize,
    kt: f64,
    method: Method,
    m: Option<usize>,
    basis: Basis,
    g: bool,
) -> Option<f64> {
    let t = results.truth(a, kt, Truth::Exact)?;
    deviation_from(results, a, kt, method, m, basis, g, t).map(|d| 100.0 * d)
}

/// Signed deviation (fraction) of an estimator's K or G (`g`) from `truth`, on the uniform strain's scale.
#[allow(clippy::too_many_arguments)]
pub fn deviation_from(
    results: &Results,
    a: usize,
    kt: f64,
    method: Method,
    m: Option<usize>,
    basis: Basis,
    g: bool,
    truth: &TruthRecord,
) -> Option<f64> {
    let name = &results.assemblies[a].name;
    let r = results.row(name, kt, method, m, basis)?;
    let scale = results
        .row(name, kt, Method::Uniform, None, Basis::Stress)
        .map_or((1.0, 1.0), |u| (u.k, u.g));
    if g {
        deviation(r.g, truth.g, scale.1)
    } else {
        deviation(r.k, truth.k, scale.0)
    }
}

/// The paper-like packings: the coordination figure's assemblies where declared, else all; each must have
/// LAF m = 3 and the exact truth at kt/kn = 0.8.
pub fn candidates(scene: &Scene, results: &Results) -> Vec<usize> {
    let declared: Vec<usize> = match &scene.figures.coordination {
        Some((_, _, c)) if !c.is_empty() => c.clone(),
        _ => (0..results.assemblies.len()).collect(),
    };
    // The paper's numbers are 3D: a 2D packing is compared in section 6 (`two_d`).
    let mut v: Vec<usize> = declared
        .into_iter()
        .filter(|&a| {
            results.assemblies[a].statistics.dimension == crate::io::assembly::Dimension::Three
        })
        .filter(|&a| laf_deviation(results, a, PAPER_KT_KN, 3, Basis::Stress, true).is_some())
        .collect();
    v.sort_by(|&x, &y| z_of(results, x).total_cmp(&z_of(results, y)));
    v
}

/// The network Z of assembly `a`.
pub fn z_of(results: &Results, a: usize) -> f64 {
    results.assemblies[a].statistics.z
}

/// The packing at the paper's Z: the candidate closest to 5.52, if within [`Z_TOLERANCE`].
pub fn equal_z(results: &Results, candidates: &[usize]) -> Option<usize> {
    candidates
        .iter()
        .copied()
        .filter(|&a| (z_of(results, a) - PAPER_Z).abs() <= Z_TOLERANCE)
        .min_by(|&x, &y| {
            (z_of(results, x) - PAPER_Z)
                .abs()
                .total_cmp(&(z_of(results, y) - PAPER_Z).abs())
        })
}

fn range(values: impl IntoIterator<Item = f64>) -> Option<Span> {
    let v: Vec<f64> = values.into_iter().collect();
    if v.is_empty() {
        return None;
    }
    let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    Some((lo, hi))
}

/// Linear interpolation in Z to the paper's Z between (z0, v0) and (z1, v1).
pub fn interpolate(z0: f64, v0: f64, z1: f64, v1: f64) -> f64 {
    v0 + (v1 - v0) * (PAPER_Z - z0) / (z1 - z0)
}

/// Builds the comparison from the results (none without a single paper-like packing).
pub fn compare(scene: &Scene, results: &Results) -> Option<Comparison> {
    let cands = candidates(scene, results);
    if cands.is_empty() {
        return None;
    }
    let equal = equal_z(results, &cands);
    let others: Vec<usize> = cands
        .iter()
        .copied()
        .filter(|&a| Some(a) != equal)
        .collect();
    let below = others
        .iter()
        .copied()
        .filter(|&a| z_of(results, a) < PAPER_Z)
        .max_by(|&x, &y| z_of(results, x).total_cmp(&z_of(results, y)));
    let above = others
        .iter()
        .copied()
        .filter(|&a| z_of(results, a) >= PAPER_Z)
        .min_by(|&x, &y| z_of(results, x).total_cmp(&z_of(results, y)));
    let nearest = others.iter().copied().min_by(|&x, &y| {
        (z_of(results, x) - PAPER_Z)
            .abs()
            .total_cmp(&(z_of(results, y) - PAPER_Z).abs())
    });
    let kt = PAPER_KT_KN;
    // A single number on one packing, the same interpolated, as spans.
    let at = |a: Option<usize>, m: usize, basis: Basis, g: bool| {
        a.and_then(|a| laf_deviation(results, a, kt, m, basis, g))
            .map(|d| (d, d))
    };
    let interp = |m: usize, basis: Basis, g: bool| {
        let (b, c) = (below?, above?);
        let (vb, vc) = (
            laf_deviation(results, b, kt, m, basis, g)?,
            laf_deviation(results, c, kt, m, basis, g)?,
        );
        let v = interpolate(z_of(results, b), vb, z_of(results, c), vc);
        Some((v, v))
    };
    let mut lines = Vec::new();
    let mut single = |label: String, paper: f64, m: usize, basis: Basis, g: bool| {
        lines.push(Line {
            label,
            paper: (paper, paper),
            equal_z: at(equal, m, basis, g),
            interpolated: interp(m, basis, g),
            nearest: at(nearest, m, basis, g),
        });
    };
    single(
        "K, m = 3, stress".into(),
        PAPER_K_M3.0,
        3,
        Basis::Stress,
        false,
    );
    single(
        "K, m = 3, energy".into(),
        PAPER_K_M3.1,
        3,
        Basis::Energy,
        false,
    );
    single(
        "G, m = 3, stress".into(),
        PAPER_G_M3.0,
        3,
        Basis::Stress,
        true,
    );
    single(
        "G, m = 3, energy".into(),
        PAPER_G_M3.1,
        3,
        Basis::Energy,
        true,
    );
    for m in 1..=2 {
        // m = 3 of the paper's m-series is the stress-based G above.
        single(
            format!("G, m = {m}, stress (Section 6.4)"),
            PAPER_G_3D[m - 1],
            m,
            Basis::Stress,
            true,
        );
    }
    // Fig. 4: over Z at kt/kn = 0.8; all paper-like packings, and without the equal-Z one.
    // A range over Z needs two packings at least.
    let over_z = |set: &[usize], g: bool| {
        if set.len() < 2 {
            return None;
        }
        range(
            set.iter()
                .filter_map(|&a| laf_deviation(results, a, kt, 3, Basis::Stress, g)),
        )
    };
    for (g, paper, label) in [
        (false, PAPER_FIG4_K, "K, m = 3, over Z (Fig. 4)"),
        (true, PAPER_FIG4_G, "G, m = 3, over Z (Fig. 4)"),
    ] {
        lines.push(Line {
            label: label.into(),
            paper,
            equal_z: equal.and(over_z(&cands, g)),
            interpolated: None,
            nearest: over_z(&others, g),
        });
    }
    // Fig. 5: over kt/kn on one packing (two ratios at least), or interpolated at each common ratio.
    let over_kt = |a: Option<usize>, g: bool| {
        let a = a?;
        let r = scene.ratios(a);
        if r.len() < 2 {
            return None;
        }
        range(
            r.into_iter()
                .filter_map(|k| laf_deviation(results, a, k, 3, Basis::Stress, g)),
        )
    };
    let over_kt_interp = |g: bool| {
        let (b, c) = (below?, above?);
        let rc = scene.ratios(c);
        let common: Vec<f64> = scene
            .ratios(b)
            .into_iter()
            .filter(|k| rc.contains(k))
            .collect();
        if common.len() < 2 {
            return None;
        }
        range(common.into_iter().filter_map(|k| {
            Some(interpolate(
                z_of(results, b),
                laf_deviation(results, b, k, 3, Basis::Stress, g)?,
                z_of(results, c),
                laf_deviation(results, c, k, 3, Basis::Stress, g)?,
            ))
        }))
    };
    for (g, paper, label) in [
        (false, PAPER_FIG5_K, "K, m = 3, over kt/kn 0.2–1.0 (Fig. 5)"),
        (true, PAPER_FIG5_G, "G, m = 3, over kt/kn 0.2–1.0 (Fig. 5)"),
    ] {
        lines.push(Line {
            label: label.into(),
            paper,
            equal_z: over_kt(equal, g),
            interpolated: over_kt_interp(g),
            nearest: over_kt(nearest, g),
        });
    }
    Some(Comparison {
        truth: Truth::Exact,
        equal,
        below,
        above,
        nearest,
        candidates: cands,
        lines,
    })
}

fn span(s: Option<Span>) -> String {
    match s {
        None => "-".into(),
        Some((lo, hi)) if lo == hi => format!("{lo:.2}"),
        Some((lo, hi)) => format!("{lo:.2}–{hi:.2}"),
    }
}

fn paper_span(s: Span) -> String {
    if s.0 == s.1 {
        format!("{}", s.0)
    } else {
        format!("{}–{}", s.0, s.1)
    }
}

fn points(d: Option<f64>) -> String {
    d.map_or("-".into(), |d| format!("{d:+.2}"))
}

/// The section's heading (the summary links to it).
pub const HEADING: &str = "## 10. The paper's numbers at its coordination number";

/// The Markdown section: the table, which packings, and what lies outside the aimed-for agreement.
pub fn section(scene: &Scene, results: &Results) -> String {
    let Some(c) = compare(scene, results) else {
        return String::new();
    };
    let name = |a: Option<usize>| {
        a.map_or("none".to_string(), |a| {
            format!(
                "`{}` (Z = {:.3})",
                results.assemblies[a].name,
                z_of(results, a)
            )
        })
    };
    let mut out = format!(
        "{HEADING}\n\nKruyt (2014)'s deviations at Z = {PAPER_Z}, kt/kn = {PAPER_KT_KN} (and its ranges of Figs. 4 \
         and 5), against ours from the `{}` truth (the paper's linear problem, which its frozen-contact DEM \
         solves), as magnitudes |estimate/truth − 1| in %, LAF stress- or energy-based as labelled. Three of ours: \
         on the packing at the paper's Z (within ±{Z_TOLERANCE}): {}; interpolated linearly in Z to {PAPER_Z} \
         between the packings that bracket it, {} and {}; and on the nearest other packing, {} (the comparison \
         made before a packing at the paper's Z existed). Δ = ours − paper in percentage points (for a range, the \
         end further off); the aim is |Δ| ≤ {AGREEMENT_POINTS} at equal Z.\n\n\
         | paper's number | paper % | at Z = {PAPER_Z} % | Δ | interpolated % | Δ | nearest % | Δ |\n\
         |---|---|---|---|---|---|---|---|\n",
        c.truth.name(),
        name(c.equal),
        name(c.below),
        name(c.above),
        name(c.nearest),
    );
    for l in &c.lines {
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {} | {} | {} | {} |",
            l.label,
            paper_span(l.paper),
            span(l.equal_z),
            points(difference(l.paper, l.equal_z)),
            span(l.interpolated),
            points(difference(l.paper, l.interpolated)),
            span(l.nearest),
            points(difference(l.paper, l.nearest)),
        );
    }
    let within = c
        .lines
        .iter()
        .filter(|l| difference(l.paper, l.equal_z).is_some_and(|d| d.abs() <= AGREEMENT_POINTS))
        .count();
    let measured = c.lines.iter().filter(|l| l.equal_z.is_some()).count();
    let _ = writeln!(
        out,
        "\nAt equal Z, {within} of the paper's {} numbers are within {AGREEMENT_POINTS} points ({measured} measured).",
        c.lines.len()
    );
    let misses: Vec<&Line> = c
        .lines
        .iter()
        .filter(|l| difference(l.paper, l.equal_z).is_some_and(|d| d.abs() > AGREEMENT_POINTS))
        .collect();
    if !misses.is_empty() {
        out.push_str("\nOutside it, and why:\n\n");
        let zmin = c
            .candidates
            .iter()
            .map(|&a| z_of(results, a))
            .fold(f64::INFINITY, f64::min);
        let zmax = c
            .candidates
            .iter()
            .map(|&a| z_of(results, a))
            .fold(f64::NEG_INFINITY, f64::max);
        for l in misses {
            let d = difference(l.paper, l.equal_z).unwrap_or(0.0);
            let why = if l.label.contains("Fig. 4") {
                format!(
                    "our packings span Z = {zmin:.2}–{zmax:.2}, the paper's about {PAPER_Z_LOOSEST}–6 (its loosest \
                     Z = {PAPER_Z_LOOSEST}, Section 7): the loose end of its range lies below our loosest packing \
                     (the paper gives no Z for its other pressures, so ours at the same pressures need not match)"
                )
            } else {
                explain(results, c.equal, d)
            };
            let _ = writeln!(out, "- {} ({:+.2} points): {why}.", l.label, d);
        }
    }
    out.push('\n');
    out
}

/// Largest |ΔK|, |ΔG| in % between the YADE frozen probe (YADE's own contact convention) and the exact
/// solution of the paper's problem on packing `a`, over its kt/kn: how far a DEM's convention moves the truth.
pub fn convention_shift(results: &Results, a: usize) -> Option<(f64, f64)> {
    let mut out: Option<(f64, f64)> = None;
    for t in results
        .truths
        .iter()
        .filter(|t| t.assembly == a && t.truth == Truth::YadeFrozen)
    {
        let e = results.truth(a, t.kt_kn, Truth::Exact)?;
        let (dk, dg) = (
            100.0 * (t.k / e.k - 1.0).abs(),
            100.0 * (t.g / e.g - 1.0).abs(),
        );
        let o = out.get_or_insert((0.0, 0.0));
        *o = (o.0.max(dk), o.1.max(dg));
    }
    out
}

/// Why a number at equal Z misses the paper's by `d` points, as far as the results tell: not Z; the
/// contact convention if YADE's measured shift of the truth covers the miss; otherwise left open.
fn explain(results: &Results, equal: Option<usize>, d: f64) -> String {
    let Some(a) = equal else {
        return "no packing at the paper's Z".into();
    };
    let n = results.assemblies[a].statistics.particles;
    let sample = if n < 30_000 {
        format!("the sample ({n} spheres against the paper's 30,000) and ")
    } else {
        String::new()
    };
    match convention_shift(results, a) {
        Some((_, g)) if d.abs() <= g + AGREEMENT_POINTS => format!(
            "within what a DEM's own contact convention does to the truth here (YADE's frozen probe differs from the \
             exact solution by up to {g:.2} % in G on this packing) plus the {AGREEMENT_POINTS}-point aim"
        ),
        Some((_, g)) => format!(
            "not Z (the packing is at the paper's Z) and not the contact convention alone (YADE's moves G by up to \
             {g:.2} % on this packing); {sample}the paper's unstated DEM details remain, unexplained here"
        ),
        None => format!(
            "not Z (the packing is at the paper's Z); {sample}the paper's DEM convention (no DEM probe of this \
             packing here to size it) remain open, unexplained here"
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn difference_takes_the_end_further_off_with_its_sign() {
        assert_eq!(difference((4.0, 4.0), Some((5.0, 5.0))), Some(1.0));
        assert_eq!(difference((2.0, 16.0), Some((2.5, 9.0))), Some(-7.0));
        assert_eq!(difference((1.0, 2.0), None), None);
    }

    #[test]
    fn interpolation_is_exact_at_the_ends_and_linear_between() {
        // Independent check: the line through (5.32, 1) and (5.72, 5) passes 5.52 at 3.
        assert!((interpolate(5.32, 1.0, 5.72, 5.0) - 3.0).abs() < 1e-12);
        assert!((interpolate(PAPER_Z, 7.0, 6.0, 1.0) - 7.0).abs() < 1e-12);
    }
}
