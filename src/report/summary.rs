//! The report's opening: its answer in a few lines, each linking to the section it summarises — the
//! paper's headline numbers beside ours at equal Z, the claims' verdicts counted, how far every DEM
//! truth lies from the exact solution, and what each estimator costs against its accuracy.

use std::fmt::Write as _;

use crate::report::scene::{Scene, Truth};

use super::compute::Results;
use super::paper::{self, AGREEMENT_POINTS, difference};
use super::reference::{PAPER_Z, deviation};
use super::{TIMING_BEGIN, TIMING_END, claims};

/// The heading of the truth-agreement section (section 8), for its link.
const TRUTH_HEADING: &str = "## 8. Truth agreement";
/// The heading of the speed section (section 7), for its link.
const SPEED_HEADING: &str = "## 7. Speed and accuracy";

/// The anchor GitHub gives a Markdown heading: lower case, punctuation other than `-` and `_` dropped,
/// spaces turned into `-`.
pub fn anchor(heading: &str) -> String {
    heading
        .trim_start_matches('#')
        .trim()
        .to_lowercase()
        .chars()
        .filter_map(|c| match c {
            ' ' => Some('-'),
            c if c.is_alphanumeric() || c == '-' || c == '_' => Some(c),
            _ => None,
        })
        .collect()
}

fn link(label: &str, heading: &str) -> String {
    format!("[{label}](#{})", anchor(heading))
}

fn one(v: Option<paper::Span>) -> String {
    v.map_or("-".into(), |(lo, hi)| {
        if lo == hi {
            format!("{lo:.1}")
        } else {
            format!("{lo:.1}–{hi:.1}")
        }
    })
}

fn paper_line(scene: &Scene, results: &Results) -> String {
    let Some(c) = paper::compare(scene, results) else {
        return format!(
            "- **The paper's numbers**: no paper-like packing in this scene — {}.\n",
            link("section 10", paper::HEADING)
        );
    };
    // Ours at equal Z where there is a packing there, else the interpolation in Z.
    let (which, pick): (String, fn(&paper::Line) -> Option<paper::Span>) = match c.equal {
        Some(a) => (
            format!(
                "at Z = {PAPER_Z} (`{}`, Z = {:.3})",
                results.assemblies[a].name,
                paper::z_of(results, a)
            ),
            |l| l.equal_z,
        ),
        None => (
            format!(
                "interpolated in Z to {PAPER_Z} (no packing within ±{})",
                paper::Z_TOLERANCE
            ),
            |l| l.interpolated,
        ),
    };
    // The single numbers here; the ranges of Figs. 4 and 5 are in the section.
    let parts: Vec<String> = c
        .lines
        .iter()
        .filter(|l| l.paper.0 == l.paper.1)
        .map(|l| {
            let p = if l.paper.0 == l.paper.1 {
                format!("{}", l.paper.0)
            } else {
                format!("{}–{}", l.paper.0, l.paper.1)
            };
            format!("{} {} ({p})", l.label, one(pick(l)))
        })
        .collect();
    let within = c
        .lines
        .iter()
        .filter(|l| difference(l.paper, pick(l)).is_some_and(|d| d.abs() <= AGREEMENT_POINTS))
        .count();
    let measured = c.lines.iter().filter(|l| pick(l).is_some()).count();
    format!(
        "- **The paper's numbers, ours {which}** (% deviation from the exact truth; the paper's in brackets): {}. \
         {within} of the paper's {} numbers (with the ranges of Figs. 4 and 5; {measured} measured here) within \
         {AGREEMENT_POINTS} points — {}.\n",
        parts.join("; "),
        c.lines.len(),
        link("section 10", paper::HEADING)
    )
}

fn claims_line(scene: &Scene, results: &Results) -> String {
    let all = claims::evaluate(scene, results);
    let (h, c, n) = claims::counts(&all);
    let contradicted: Vec<&str> = all
        .iter()
        .filter(|x| x.verdict == claims::Verdict::Contradicted)
        .map(|x| x.claim)
        .collect();
    let mut out = format!(
        "- **The paper's claims** (Sections 5–7, {} in all): {h} held, {c} contradicted, {n} not measurable here",
        all.len()
    );
    if !contradicted.is_empty() {
        let _ = write!(out, " (contradicted: {})", contradicted.join(" / "));
    }
    let _ = writeln!(out, " — {}.", link("section 11", claims::HEADING));
    out
}

fn truths_line(results: &Results) -> String {
    let mut kinds: Vec<Truth> = results
        .truths
        .iter()
        .map(|t| t.truth)
        .filter(|t| *t != Truth::Exact)
        .collect();
    kinds.sort();
    kinds.dedup();
    if kinds.is_empty() {
        return format!(
            "- **Truths**: the exact solution only — {}.\n",
            link("section 8", TRUTH_HEADING)
        );
    }
    let parts: Vec<String> = kinds
        .iter()
        .map(|&kind| {
            let (mut n, mut dk, mut dg) = (0, 0.0f64, 0.0f64);
            for t in results.truths.iter().filter(|t| t.truth == kind) {
                if let Some(e) = results.truth(t.assembly, t.kt_kn, Truth::Exact) {
                    n += 1;
                    dk = dk.max(deviation(t.k, e.k, e.k).map_or(0.0, f64::abs));
                    dg = dg.max(deviation(t.g, e.g, e.g).map_or(0.0, f64::abs));
                }
            }
            format!(
                "{} {n}×, |ΔK| ≤ {:.2} %, |ΔG| ≤ {:.2} %",
                kind.name(),
                100.0 * dk,
                100.0 * dg
            )
        })
        .collect();
    format!(
        "- **Truths against the exact solution of the paper's model**: {}. The differences are the engines' own \
         contact conventions (YADE's `avoidGranularRatcheting`, prestress, LIGGGHTS's relaxed network); the \
         test suite checks the YADE frozen probes against the exact solution under YADE's own convention, to \
         1e-4 — {}.\n",
        parts.join("; "),
        link("section 8", TRUTH_HEADING)
    )
}

fn cost_line(scene: &Scene, results: &Results) -> String {
    let Some((a, kt, truth)) = scene.figures.speed_accuracy else {
        return String::new();
    };
    let info = &results.assemblies[a];
    let Some(t) = results.truth(a, kt, truth) else {
        return String::new();
    };
    let mut parts = Vec::new();
    for j in results
        .jobs
        .iter()
        .filter(|j| j.assembly == info.name && j.kt_kn == kt)
    {
        let Some(r) = j.stress_row() else {
            continue;
        };
        let label = match r.m {
            Some(m) => format!("{} m = {m}", r.method),
            None => r.method.to_string(),
        };
        let dg = deviation(r.g, t.g, t.g).map_or("-".into(), |d| format!("{:.2}", 100.0 * d.abs()));
        parts.push(format!("{label} {:.3} s ({dg} %)", j.wall_seconds));
    }
    for d in results
        .truths
        .iter()
        .filter(|d| d.assembly == a && d.kt_kn == kt && d.truth.engine().is_some())
    {
        parts.push(format!("{} probe {:.0} s", d.truth.name(), d.seconds));
    }
    format!(
        "{TIMING_BEGIN}\n- **Cost against accuracy** on `{}` (kt/kn = {kt}; wall seconds, |dG| stress-based from `{}`): \
         {} — {}.\n{TIMING_END}\n",
        info.name,
        truth.name(),
        parts.join("; "),
        link("section 7", SPEED_HEADING)
    )
}

/// The summary section that opens the report.
pub fn section(scene: &Scene, results: &Results) -> String {
    let mut out = String::from("## Summary\n\n");
    out.push_str(&paper_line(scene, results));
    out.push_str(&claims_line(scene, results));
    out.push_str(&truths_line(results));
    out.push_str(&cost_line(scene, results));
    out.push('\n');
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn anchors_follow_github() {
        // GitHub's anchor of "## 4. Effect of stiffness ratio (the paper's Fig. 5)".
        assert_eq!(
            anchor("## 4. Effect of stiffness ratio (the paper's Fig. 5)"),
            "4-effect-of-stiffness-ratio-the-papers-fig-5"
        );
        assert_eq!(anchor(TRUTH_HEADING), "8-truth-agreement");
    }
}
