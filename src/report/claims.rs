//! Every qualitative claim of the paper's Section 6 (with the Section 7 summaries of them and the
//! Section 5 observation the results rest on) as a row: the claim, the rule that decides it, the
//! numbers it is decided on, and the verdict the program computes from those numbers.
//!
//! The truth is the exact solution of the paper's linear problem (see `paper`); the packings are the
//! paper-like ones (`paper::candidates`), at the paper's kt/kn = 0.8 unless the claim is about kt/kn;
//! a claim about "the assembly with Z = 5.52" is decided on the packing at the paper's Z where there is
//! one, else on the nearest.

use std::fmt::Write as _;

use crate::estimate::method::{Basis, Method};
use crate::report::scene::{Scene, Truth};

use super::compute::Results;
use super::paper::{self, PAPER_KT_KN, laf_deviation, signed_deviation, z_of};
use super::reference::{PAPER_G_2D, PAPER_G_3D, PAPER_Z};

/// What the data say about a claim.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Verdict {
    Held,
    Contradicted,
    /// The scene lacks what the claim needs (named in the row).
    NotMeasurable,
}

impl Verdict {
    /// The word the table prints.
    pub fn word(self) -> &'static str {
        match self {
            Verdict::Held => "held",
            Verdict::Contradicted => "contradicted",
            Verdict::NotMeasurable => "not measurable here",
        }
    }

    fn of(held: bool) -> Self {
        if held {
            Verdict::Held
        } else {
            Verdict::Contradicted
        }
    }
}

/// One checked claim.
#[derive(Clone, Debug, PartialEq)]
pub struct Claim {
    /// Where the paper makes it.
    pub section: &'static str,
    /// The claim, in the paper's terms.
    pub claim: &'static str,
    /// How the program decides it.
    pub rule: String,
    /// The numbers it was decided on.
    pub measured: String,
    pub verdict: Verdict,
}

/// An energy-based deviation this far below zero (in %) still counts as "above the truth": the exact
/// solve stops at a relative residual of 1e-10, so the truth carries relative errors ~1e-8 (1e-6 %).
pub const BOUND_SLACK_PERCENT: f64 = 1e-6;
/// "Slightly below the truth": by less than this, in % (the paper's Fig. 3 shows it within its markers).
pub const SLIGHTLY_PERCENT: f64 = 1.0;
/// "Weak" dependence of the true K on kt/kn: its relative change over the sweep is less than this
/// fraction of the true G's relative change over the same sweep.
pub const WEAK_FRACTION: f64 = 0.5;
/// "Captures the dependence": the LAF's relative change of K over the sweep is within this fraction of
/// the truth's (the uniform strain's change is zero, a miss by the whole of it).
pub const CAPTURE_FRACTION: f64 = 0.25;
/// "Quite significant" uniform-strain G deviation: at least this, in % (the paper's m = 3 LAF deviations
/// over kt/kn are 3–6 %).
pub const SIGNIFICANT_PERCENT: f64 = 10.0;
/// Uniform-strain K "independent of kt/kn": its relative range over the sweep is rounding (Eq. 29 has
/// no kt: an isotropic strain moves every contact normally).
pub const ROUNDING: f64 = 1e-12;
/// Section 7: "a relative deviation that is smaller than 7 %, except for the shear modulus of the
/// loosest assembly", at m = 3.
pub const SECTION7_PERCENT: f64 = 7.0;

/// The least-squares slope of y against x (none with fewer than two distinct x).
pub fn slope(points: &[(f64, f64)]) -> Option<f64> {
    let n = points.len() as f64;
    if points.len() < 2 {
        return None;
    }
    let mx = points.iter().map(|p| p.0).sum::<f64>() / n;
    let my = points.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = points.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    (sxx > 0.0).then(|| sxy / sxx)
}

/// Whether `values` strictly decrease.
fn decreasing(values: &[f64]) -> bool {
    values.windows(2).all(|w| w[1] < w[0])
}

fn list(values: &[f64]) -> String {
    values
        .iter()
        .map(|v| format!("{v:.2}"))
        .collect::<Vec<_>>()
        .join(", ")
}

fn modulus(g: bool) -> &'static str {
    if g { "G" } else { "K" }
}

/// The packings and references the claims are decided on.
struct Evidence<'a> {
    scene: &'a Scene,
    results: &'a Results,
    /// The paper-like packings, by Z.
    set: Vec<usize>,
    /// "The assembly with Z = 5.52": the equal-Z packing, else the nearest.
    reference: Option<usize>,
    /// The same among packings with a kt/kn sweep (at least two ratios).
    sweep: Option<usize>,
}

impl<'a> Evidence<'a> {
    fn new(scene: &'a Scene, results: &'a Results) -> Self {
        let set = paper::candidates(scene, results);
        let nearest = |pool: &mut dyn Iterator<Item = usize>| {
            pool.min_by(|&x, &y| {
                (z_of(results, x) - PAPER_Z)
                    .abs()
                    .total_cmp(&(z_of(results, y) - PAPER_Z).abs())
            })
        };
        let reference = nearest(&mut set.iter().copied());
        let sweep = nearest(&mut set.iter().copied().filter(|&a| scene.ratios(a).len() >= 2));
        Evidence {
            scene,
            results,
            set,
            reference,
            sweep,
        }
    }

    fn name(&self, a: usize) -> String {
        format!(
            "`{}` (Z = {:.2})",
            self.results.assemblies[a].name,
            z_of(self.results, a)
        )
    }

    /// The LAF shell orders computed on `a` at kt/kn, ascending.
    fn orders(&self, a: usize, kt: f64) -> Vec<usize> {
        (1..=12)
            .filter(|&m| laf_deviation(self.results, a, kt, m, Basis::Stress, false).is_some())
            .collect()
    }

    /// Every paper-like packing with each of its kt/kn values: `(assembly, kt/kn)`.
    fn ratios(&self) -> impl Iterator<Item = (usize, f64)> + '_ {
        self.set
            .iter()
            .flat_map(move |&a| self.scene.ratios(a).into_iter().map(move |kt| (a, kt)))
    }

    /// Every LAF estimate of the paper-like packings: `(assembly, kt/kn, m)`, each kt/kn of each packing,
    /// each shell order computed there.
    fn laf_estimates(&self) -> impl Iterator<Item = (usize, f64, usize)> + '_ {
        self.ratios()
            .flat_map(move |(a, kt)| self.orders(a, kt).into_iter().map(move |m| (a, kt, m)))
    }

    /// The same at one kt/kn: `(assembly, m)`.
    fn laf_estimates_at(&self, kt: f64) -> impl Iterator<Item = (usize, usize)> + '_ {
        self.set
            .iter()
            .flat_map(move |&a| self.orders(a, kt).into_iter().map(move |m| (a, m)))
    }
}

fn not_measurable(section: &'static str, claim: &'static str, rule: String, why: &str) -> Claim {
    Claim {
        section,
        claim,
        rule,
        measured: why.to_string(),
        verdict: Verdict::NotMeasurable,
    }
}

fn closer_with_m(b: &Evidence) -> Claim {
    let (section, claim) = (
        "6.1, 6.2",
        "The LAF predictions of K and G get closer to the truth with increasing shell order m, for every Z.",
    );
    let rule = "|deviation| strictly decreases from each m to the next, stress- and energy-based, K and G, on \
                every paper-like packing at kt/kn = 0.8"
        .to_string();
    let mut checked = 0;
    let mut failures = Vec::new();
    for &a in &b.set {
        let ms = b.orders(a, PAPER_KT_KN);
        for basis in Basis::BOTH {
            for g in [false, true] {
                let d: Vec<f64> = ms
                    .iter()
                    .filter_map(|&m| laf_deviation(b.results, a, PAPER_KT_KN, m, basis, g))
                    .collect();
                if d.len() < 2 {
                    continue;
                }
                checked += 1;
                if !decreasing(&d) {
                    failures.push(format!(
                        "{} {} {basis}: {}",
                        b.name(a),
                        modulus(g),
                        list(&d)
                    ));
                }
            }
        }
    }
    if checked == 0 {
        return not_measurable(section, claim, rule, "no packing with two shell orders");
    }
    let mut measured = format!("{checked} sequences on {} packings", b.set.len());
    if let Some(r) = b.reference {
        let ms = b.orders(r, PAPER_KT_KN);
        let d: Vec<f64> = ms
            .iter()
            .filter_map(|&m| laf_deviation(b.results, r, PAPER_KT_KN, m, Basis::Stress, true))
            .collect();
        let _ = write!(
            measured,
            "; on {}, G stress m = {}…{}: {} %",
            b.name(r),
            ms.first().unwrap_or(&0),
            ms.last().unwrap_or(&0),
            list(&d)
        );
    }
    if !failures.is_empty() {
        let _ = write!(measured, "; not decreasing: {}", failures.join("; "));
    }
    Claim {
        section,
        claim,
        rule,
        measured,
        verdict: Verdict::of(failures.is_empty()),
    }
}

fn energy_above(b: &Evidence) -> Claim {
    let (section, claim) = (
        "6.1",
        "The energy-based prediction is always larger than the true modulus (a rigorous upper bound).",
    );
    let rule = format!(
        "every energy-based deviation (every m, K and G, every kt/kn, every paper-like packing) ≥ \
         −{BOUND_SLACK_PERCENT:e} % (the exact solve's precision)"
    );
    let mut values = Vec::new();
    for (a, kt, m) in b.laf_estimates() {
        for g in [false, true] {
            if let Some(d) =
                signed_deviation(b.results, a, kt, Method::Laf, Some(m), Basis::Energy, g)
            {
                values.push(d);
            }
        }
    }
    if values.is_empty() {
        return not_measurable(section, claim, rule, "no energy-based estimate");
    }
    let min = values.iter().copied().fold(f64::INFINITY, f64::min);
    Claim {
        section,
        claim,
        rule,
        measured: format!(
            "{} energy-based deviations, smallest {min:+.4} %",
            values.len()
        ),
        verdict: Verdict::of(min >= -BOUND_SLACK_PERCENT),
    }
}

fn stress_slightly_below(b: &Evidence) -> Claim {
    let (section, claim) = (
        "6.1",
        "The stress-based prediction may fall slightly below the true value (Fig. 3, G at m = 4).",
    );
    let rule = format!(
        "on the packing nearest Z = {PAPER_Z} with m = 4: the stress-based G deviation at m = 4 is below 0 and above \
         −{SLIGHTLY_PERCENT} %"
    );
    let with4: Vec<usize> = b
        .set
        .iter()
        .copied()
        .filter(|&a| laf_deviation(b.results, a, PAPER_KT_KN, 4, Basis::Stress, true).is_some())
        .collect();
    let Some(r) = with4.iter().copied().min_by(|&x, &y| {
        (z_of(b.results, x) - PAPER_Z)
            .abs()
            .total_cmp(&(z_of(b.results, y) - PAPER_Z).abs())
    }) else {
        return not_measurable(section, claim, rule, "no paper-like packing with m = 4");
    };
    let d = |a: usize| {
        signed_deviation(
            b.results,
            a,
            PAPER_KT_KN,
            Method::Laf,
            Some(4),
            Basis::Stress,
            true,
        )
    };
    let dr = d(r).unwrap_or(f64::NAN);
    let all: Vec<String> = with4
        .iter()
        .map(|&a| format!("{} {:+.2} %", b.name(a), d(a).unwrap_or(f64::NAN)))
        .collect();
    Claim {
        section,
        claim,
        rule,
        measured: format!("G stress m = 4: {}", all.join("; ")),
        verdict: Verdict::of(dr < 0.0 && dr > -SLIGHTLY_PERCENT),
    }
}

fn gap_smaller_for_k(b: &Evidence) -> Claim {
    let (section, claim) = (
        "6.1",
        "The difference between the stress- and energy-based estimates is smaller for K than for G.",
    );
    let rule = "|energy − stress| (in % of the truth) of K below that of G at every m on every paper-like packing, \
                kt/kn = 0.8"
        .to_string();
    let gap = |a: usize, m: usize, g: bool| {
        let e = signed_deviation(
            b.results,
            a,
            PAPER_KT_KN,
            Method::Laf,
            Some(m),
            Basis::Energy,
            g,
        )?;
        let s = signed_deviation(
            b.results,
            a,
            PAPER_KT_KN,
            Method::Laf,
            Some(m),
            Basis::Stress,
            g,
        )?;
        Some((e - s).abs())
    };
    let mut checked = 0;
    let mut failures = Vec::new();
    for (a, m) in b.laf_estimates_at(PAPER_KT_KN) {
        if let (Some(k), Some(g)) = (gap(a, m, false), gap(a, m, true)) {
            checked += 1;
            if k >= g {
                failures.push(format!("{} m = {m}: K {k:.2}, G {g:.2}", b.name(a)));
            }
        }
    }
    if checked == 0 {
        return not_measurable(section, claim, rule, "no LAF estimate in both bases");
    }
    let mut measured = format!("{checked} (packing, m) pairs");
    if let Some(r) = b.reference
        && let (Some(k), Some(g)) = (gap(r, 3, false), gap(r, 3, true))
    {
        let _ = write!(
            measured,
            "; on {}, m = 3: K {k:.2}, G {g:.2} points",
            b.name(r)
        );
    }
    if !failures.is_empty() {
        let _ = write!(measured, "; not smaller: {}", failures.join("; "));
    }
    Claim {
        section,
        claim,
        rule,
        measured,
        verdict: Verdict::of(failures.is_empty()),
    }
}

fn stress_closer(b: &Evidence) -> Claim {
    let (section, claim) = (
        "6.1, 7",
        "The stress-based estimate is generally closer to the true modulus than the energy-based one.",
    );
    let rule = "|stress-based deviation| < |energy-based deviation| for every m, K and G, kt/kn, paper-like packing"
        .to_string();
    let (mut checked, mut failures) = (0, Vec::new());
    for (a, kt, m) in b.laf_estimates() {
        for g in [false, true] {
            let s = laf_deviation(b.results, a, kt, m, Basis::Stress, g);
            let e = laf_deviation(b.results, a, kt, m, Basis::Energy, g);
            if let (Some(s), Some(e)) = (s, e) {
                checked += 1;
                if s >= e {
                    failures.push(format!(
                        "{} kt/kn {kt} m = {m} {}: {s:.2} vs {e:.2}",
                        b.name(a),
                        modulus(g)
                    ));
                }
            }
        }
    }
    if checked == 0 {
        return not_measurable(section, claim, rule, "no LAF estimate in both bases");
    }
    let mut measured = format!("closer in {} of {checked} cases", checked - failures.len());
    if !failures.is_empty() {
        let shown: Vec<String> = failures.iter().take(4).cloned().collect();
        let _ = write!(
            measured,
            "; not: {}{}",
            shown.join("; "),
            if failures.len() > 4 { "; …" } else { "" }
        );
    }
    Claim {
        section,
        claim,
        rule,
        measured,
        verdict: Verdict::of(failures.is_empty()),
    }
}

fn denser_more_accurate(b: &Evidence) -> Claim {
    let (section, claim) = (
        "6.2, 7",
        "Predictions are more accurate for denser assemblies, with higher Z.",
    );
    let rule = "least-squares slope of the m = 3 stress-based |deviation| against Z over the paper-like packings \
                (kt/kn = 0.8) is negative, for K and for G"
        .to_string();
    if b.set.len() < 2 {
        return not_measurable(section, claim, rule, "fewer than two paper-like packings");
    }
    let mut held = true;
    let mut parts = Vec::new();
    for g in [false, true] {
        let pts: Vec<(f64, f64)> = b
            .set
            .iter()
            .filter_map(|&a| {
                Some((
                    z_of(b.results, a),
                    laf_deviation(b.results, a, PAPER_KT_KN, 3, Basis::Stress, g)?,
                ))
            })
            .collect();
        let s = slope(&pts);
        held &= s.is_some_and(|s| s < 0.0);
        let ys: Vec<f64> = pts.iter().map(|p| p.1).collect();
        parts.push(format!(
            "{} at Z = {}: {} % (slope {} points per unit Z{})",
            modulus(g),
            pts.iter()
                .map(|p| format!("{:.2}", p.0))
                .collect::<Vec<_>>()
                .join(", "),
            list(&ys),
            s.map_or("-".into(), |s| format!("{s:+.2}")),
            if decreasing(&ys) {
                ", monotone"
            } else {
                ", not monotone"
            }
        ));
    }
    Claim {
        section,
        claim,
        rule,
        measured: parts.join("; "),
        verdict: Verdict::of(held),
    }
}

/// Relative change max/min − 1 of a quantity over the sweep, with the values.
fn relative_range(values: &[f64]) -> f64 {
    let lo = values.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    hi / lo - 1.0
}

fn truth_values(b: &Evidence, a: usize, g: bool) -> Vec<(f64, f64)> {
    b.scene
        .ratios(a)
        .into_iter()
        .filter_map(|k| {
            b.results
                .truth(a, k, Truth::Exact)
                .map(|t| (k, if g { t.g } else { t.k }))
        })
        .collect()
}

fn true_k_weak(b: &Evidence) -> Claim {
    let (section, claim) = ("6.3", "The true bulk modulus depends weakly on kt/kn.");
    let rule = format!(
        "on the packing nearest Z = {PAPER_Z} with a kt/kn sweep: the true K's relative change over the sweep is \
         above rounding ({ROUNDING:e}) and below {WEAK_FRACTION} of the true G's"
    );
    let Some(r) = b.sweep else {
        return not_measurable(section, claim, rule, "no kt/kn sweep");
    };
    let k: Vec<f64> = truth_values(b, r, false).iter().map(|p| p.1).collect();
    let g: Vec<f64> = truth_values(b, r, true).iter().map(|p| p.1).collect();
    if k.len() < 2 {
        return not_measurable(section, claim, rule, "no exact truth over the sweep");
    }
    let (ck, cg) = (relative_range(&k), relative_range(&g));
    Claim {
        section,
        claim,
        rule,
        measured: format!(
            "{}, kt/kn {}: true K changes by {:.1} %, true G by {:.1} %",
            b.name(r),
            sweep_label(b, r),
            100.0 * ck,
            100.0 * cg
        ),
        verdict: Verdict::of(ck > ROUNDING && ck < WEAK_FRACTION * cg),
    }
}

fn sweep_label(b: &Evidence, a: usize) -> String {
    let r = b.scene.ratios(a);
    format!(
        "{}–{}",
        r.first().copied().unwrap_or(f64::NAN),
        r.last().copied().unwrap_or(f64::NAN)
    )
}

fn uniform_k_constant(b: &Evidence) -> Claim {
    let (section, claim) = (
        "6.3",
        "The uniform-strain bulk modulus does not depend on kt/kn (Eq. 29).",
    );
    let rule = format!(
        "the uniform-strain K's relative range over every packing's kt/kn sweep is below {ROUNDING:e}"
    );
    let mut worst: Option<(usize, f64)> = None;
    for &a in &b.set {
        let k: Vec<f64> = b
            .scene
            .ratios(a)
            .into_iter()
            .filter_map(|kt| {
                b.results
                    .row(
                        &b.results.assemblies[a].name,
                        kt,
                        Method::Uniform,
                        None,
                        Basis::Stress,
                    )
                    .map(|r| r.k)
            })
            .collect();
        if k.len() < 2 {
            continue;
        }
        let c = relative_range(&k);
        if worst.is_none_or(|w| c > w.1) {
            worst = Some((a, c));
        }
    }
    let Some((a, c)) = worst else {
        return not_measurable(section, claim, rule, "no kt/kn sweep with uniform strain");
    };
    Claim {
        section,
        claim,
        rule,
        measured: format!("largest relative range {c:.1e} ({})", b.name(a)),
        verdict: Verdict::of(c < ROUNDING),
    }
}

fn laf_captures_k(b: &Evidence) -> Claim {
    let (section, claim) = (
        "6.3",
        "The LAF captures the weak dependence of the bulk modulus on kt/kn.",
    );
    let rule = format!(
        "on the packing nearest Z = {PAPER_Z} with a sweep: the m = 3 LAF K's relative change from the lowest to \
         the highest kt/kn is within {CAPTURE_FRACTION} of the true K's change, stress- and energy-based"
    );
    let Some(r) = b.sweep else {
        return not_measurable(section, claim, rule, "no kt/kn sweep");
    };
    let ratios = b.scene.ratios(r);
    let (lo, hi) = (ratios[0], ratios[ratios.len() - 1]);
    let name = &b.results.assemblies[r].name;
    let change = |f: &dyn Fn(f64) -> Option<f64>| Some(f(hi)? / f(lo)? - 1.0);
    let truth = change(&|k| b.results.truth(r, k, Truth::Exact).map(|t| t.k));
    let est = |basis: Basis| {
        change(&|k| {
            b.results
                .row(name, k, Method::Laf, Some(3), basis)
                .map(|x| x.k)
        })
    };
    let (Some(t), Some(s), Some(e)) = (truth, est(Basis::Stress), est(Basis::Energy)) else {
        return not_measurable(
            section,
            claim,
            rule,
            "no m = 3 LAF or truth at the sweep's ends",
        );
    };
    let ok = |x: f64| (x / t - 1.0).abs() <= CAPTURE_FRACTION;
    Claim {
        section,
        claim,
        rule,
        measured: format!(
            "{}, kt/kn {lo}→{hi}: K changes by {:+.1} % (truth), {:+.1} % (LAF stress), {:+.1} % (LAF energy), 0 (uniform)",
            b.name(r),
            100.0 * t,
            100.0 * s,
            100.0 * e
        ),
        verdict: Verdict::of(t != 0.0 && ok(s) && ok(e)),
    }
}

fn uniform_g_significant(b: &Evidence) -> Claim {
    let (section, claim) = (
        "6.3",
        "The difference between the true shear modulus and the uniform-strain one is quite significant.",
    );
    let rule = format!(
        "on the packing nearest Z = {PAPER_Z} with a sweep: the uniform-strain G deviation is at least \
         {SIGNIFICANT_PERCENT} % at every kt/kn"
    );
    let Some(r) = b.sweep else {
        return not_measurable(section, claim, rule, "no kt/kn sweep");
    };
    let d: Vec<f64> = b
        .scene
        .ratios(r)
        .into_iter()
        .filter_map(|k| {
            signed_deviation(b.results, r, k, Method::Uniform, None, Basis::Stress, true)
        })
        .collect();
    if d.is_empty() {
        return not_measurable(section, claim, rule, "no uniform-strain estimate");
    }
    Claim {
        section,
        claim,
        rule,
        measured: format!(
            "{}, kt/kn {}: uniform G deviates {} %",
            b.name(r),
            sweep_label(b, r),
            list(&d)
        ),
        verdict: Verdict::of(d.iter().all(|&x| x.abs() >= SIGNIFICANT_PERCENT)),
    }
}

fn lower_kt_more_accurate(b: &Evidence) -> Claim {
    let (section, claim) = (
        "6.3",
        "Slightly more accurate predictions at lower kt/kn (Z = 5.52).",
    );
    let rule = format!(
        "on the packing nearest Z = {PAPER_Z} with a sweep: least-squares slope of the m = 3 stress-based \
         |deviation| against kt/kn is positive, for K and for G"
    );
    let Some(r) = b.sweep else {
        return not_measurable(section, claim, rule, "no kt/kn sweep");
    };
    let mut held = true;
    let mut parts = Vec::new();
    for g in [false, true] {
        let pts: Vec<(f64, f64)> = b
            .scene
            .ratios(r)
            .into_iter()
            .filter_map(|k| Some((k, laf_deviation(b.results, r, k, 3, Basis::Stress, g)?)))
            .collect();
        let s = slope(&pts);
        held &= s.is_some_and(|s| s > 0.0);
        let ys: Vec<f64> = pts.iter().map(|p| p.1).collect();
        let increasing = ys.windows(2).all(|w| w[1] > w[0]);
        parts.push(format!(
            "{}: {} % (slope {}{})",
            modulus(g),
            list(&ys),
            s.map_or("-".into(), |s| format!("{s:+.2}")),
            if increasing {
                ", monotone"
            } else {
                ", not monotone"
            }
        ));
    }
    Claim {
        section,
        claim,
        rule,
        measured: format!(
            "{}, kt/kn {}: {}",
            b.name(r),
            sweep_label(b, r),
            parts.join("; ")
        ),
        verdict: Verdict::of(held),
    }
}

fn insensitive_to_kt(b: &Evidence) -> Claim {
    let (section, claim) = (
        "7",
        "The accuracy is not very sensitive to kt/kn (less than to Z).",
    );
    let rule = format!(
        "the spread (max − min) of the m = 3 stress-based |deviation| over kt/kn on the packing nearest Z = {PAPER_Z} \
         with a sweep is smaller than its spread over Z at kt/kn = 0.8, for K and for G"
    );
    let Some(r) = b.sweep else {
        return not_measurable(section, claim, rule, "no kt/kn sweep");
    };
    if b.set.len() < 2 {
        return not_measurable(section, claim, rule, "fewer than two paper-like packings");
    }
    let spread = |v: Vec<f64>| {
        let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        hi - lo
    };
    let mut held = true;
    let mut parts = Vec::new();
    for g in [false, true] {
        let kt = spread(
            b.scene
                .ratios(r)
                .into_iter()
                .filter_map(|k| laf_deviation(b.results, r, k, 3, Basis::Stress, g))
                .collect(),
        );
        let z = spread(
            b.set
                .iter()
                .filter_map(|&a| laf_deviation(b.results, a, PAPER_KT_KN, 3, Basis::Stress, g))
                .collect(),
        );
        held &= kt < z;
        parts.push(format!(
            "{}: {kt:.2} points over kt/kn, {z:.2} over Z",
            modulus(g)
        ));
    }
    Claim {
        section,
        claim,
        rule,
        measured: format!("{}: {}", b.name(r), parts.join("; ")),
        verdict: Verdict::of(held),
    }
}

fn below_seven(b: &Evidence) -> Claim {
    let (section, claim) = (
        "7",
        "At m = 3, K and G are predicted within 7 %, except the shear modulus of the loosest assembly.",
    );
    let rule = format!(
        "every m = 3 stress-based |deviation| (every kt/kn, every paper-like packing) below {SECTION7_PERCENT} %, G of \
         the lowest-Z packing excepted"
    );
    // The exception names the loosest of several packings.
    if b.set.len() < 2 {
        return not_measurable(section, claim, rule, "fewer than two paper-like packings");
    }
    let loosest = b.set[0];
    let mut worst: Option<(f64, String)> = None;
    for (a, kt) in b.ratios() {
        for g in [false, true] {
            if g && a == loosest {
                continue;
            }
            if let Some(d) = laf_deviation(b.results, a, kt, 3, Basis::Stress, g)
                && worst.as_ref().is_none_or(|w| d > w.0)
            {
                worst = Some((d, format!("{} {} kt/kn {kt}", b.name(a), modulus(g))));
            }
        }
    }
    let Some((d, at)) = worst else {
        return not_measurable(section, claim, rule, "no m = 3 estimate");
    };
    let loose_g = b
        .scene
        .ratios(loosest)
        .into_iter()
        .filter_map(|k| laf_deviation(b.results, loosest, k, 3, Basis::Stress, true))
        .fold(f64::NEG_INFINITY, f64::max);
    Claim {
        section,
        claim,
        rule,
        measured: format!("largest {d:.2} % ({at}); the loosest packing's G: up to {loose_g:.2} %"),
        verdict: Verdict::of(d < SECTION7_PERCENT),
    }
}

fn three_d_faster(b: &Evidence) -> Claim {
    let (section, claim) = (
        "6.4",
        "The 3D field converges faster in m than the 2D one (G: 29, 12, 4 % in 3D against 23, 16, 11 % in 2D).",
    );
    if let Some(c) = three_d_faster_computed(b, section, claim) {
        return c;
    }
    let two_d = PAPER_G_2D[2] / PAPER_G_2D[0];
    let rule = format!(
        "our 3D stress-based G deviation ratio m = 3 / m = 1 on the packing nearest Z = {PAPER_Z} is below the 2D ratio \
         {}/{} = {two_d:.2} (the 2D numbers are Kruyt et al. 2010's as the paper quotes them; no 2D packing here)",
        PAPER_G_2D[2], PAPER_G_2D[0]
    );
    let Some(r) = b.reference else {
        return not_measurable(section, claim, rule, "no paper-like packing");
    };
    let d = |m| laf_deviation(b.results, r, PAPER_KT_KN, m, Basis::Stress, true);
    let (Some(d1), Some(d3)) = (d(1), d(3)) else {
        return not_measurable(section, claim, rule, "no LAF m = 1 and 3");
    };
    let ours = d3 / d1;
    Claim {
        section,
        claim,
        rule,
        measured: format!(
            "{}: {d1:.2} → {d3:.2} %, ratio {ours:.2} (paper's 3D {:.2}, 2D {two_d:.2})",
            b.name(r),
            PAPER_G_3D[2] / PAPER_G_3D[0]
        ),
        verdict: Verdict::of(ours < two_d),
    }
}

/// The claim on our own 2D packing (section 6's pair: the 2D packing nearest Z = 4.08 at kt/kn 0.75, the
/// 3D one nearest its RI at 0.8), when the results have both.
fn three_d_faster_computed(
    b: &Evidence,
    section: &'static str,
    claim: &'static str,
) -> Option<Claim> {
    use super::two_d;
    let pair = two_d::pair(b.results)?;
    let three = pair.three?;
    let d2 = two_d::g_deviations(b.results, pair.two)?;
    let d3 = two_d::g_deviations(b.results, three)?;
    let rule = format!(
        "at equal redundancy index (RI = Z/3 in 2D, Z/4 in 3D), the stress-based G deviation ratio |m = 3| / |m = 1| \
         of our 3D packing nearest the RI of our 2D packing nearest Z = {} (kt/kn 0.8 and 0.75, each against its \
         YADE frozen probe where recorded, else the exact solution) is below the 2D one",
        two_d::PAPER_Z_2D
    );
    let ratio = |d: [f64; 3]| d[2].abs() / d[0].abs();
    let (r2, r3) = (ratio(d2), ratio(d3));
    let line = |a: usize, d: [f64; 3], r: f64| {
        let s = &b.results.assemblies[a].statistics;
        format!(
            "{} (RI {:.3}): {:.2}, {:.2}, {:.2} %, ratio {r:.2}",
            b.name(a),
            two_d::redundancy_index(s.dimension, s.z),
            d[0],
            d[1],
            d[2]
        )
    };
    Some(Claim {
        section,
        claim,
        rule,
        measured: format!(
            "2D {}; 3D {} (the paper's ratios: 2D {:.2}, 3D {:.2})",
            line(pair.two, d2, r2),
            line(three, d3, r3),
            PAPER_G_2D[2] / PAPER_G_2D[0],
            PAPER_G_3D[2] / PAPER_G_3D[0]
        ),
        verdict: Verdict::of(r3 < r2),
    })
}

fn three_d_as_effective(b: &Evidence) -> Claim {
    let (section, claim) = (
        "6.4",
        "The LAF is at least as effective in 3D as in 2D (m = 3: 4 % against 11 %).",
    );
    let rule = format!(
        "our 3D stress-based G deviation at m = 2 and m = 3 on the packing nearest Z = {PAPER_Z} is at most the 2D \
         one quoted ({} and {} %; at m = 1 the paper's own 3D number exceeds the 2D one)",
        PAPER_G_2D[1], PAPER_G_2D[2]
    );
    let Some(r) = b.reference else {
        return not_measurable(section, claim, rule, "no paper-like packing");
    };
    let d = |m| laf_deviation(b.results, r, PAPER_KT_KN, m, Basis::Stress, true);
    let (Some(d2), Some(d3)) = (d(2), d(3)) else {
        return not_measurable(section, claim, rule, "no LAF m = 2 and 3");
    };
    Claim {
        section,
        claim,
        rule,
        measured: format!("{}: m = 2 {d2:.2} %, m = 3 {d3:.2} %", b.name(r)),
        verdict: Verdict::of(d2 <= PAPER_G_2D[1] && d3 <= PAPER_G_2D[2]),
    }
}

fn pressure_densifies(b: &Evidence) -> Claim {
    let (section, claim) = (
        "5 (Fig. 2)",
        "A higher pressure gives a denser packing: higher Z and higher solid fraction.",
    );
    let rule = "among the generated packings of one size, sorted by their measured pressure, Z and both solid \
                fractions strictly increase"
        .to_string();
    // One series per dimension and size: 2D pressures (p/kn) and solid fractions are other quantities.
    let mut sizes: Vec<(crate::io::assembly::Dimension, usize)> = b
        .results
        .assemblies
        .iter()
        .filter(|a| a.pressure.is_some())
        .map(|a| (a.statistics.dimension, a.statistics.particles))
        .collect();
    sizes.sort_unstable_by_key(|&(d, n)| (d == crate::io::assembly::Dimension::Two, n));
    sizes.dedup();
    let mut held = true;
    let mut parts = Vec::new();
    for (dimension, n) in sizes {
        let mut v: Vec<_> = b
            .results
            .assemblies
            .iter()
            .filter(|a| a.statistics.particles == n && a.statistics.dimension == dimension)
            .filter_map(|a| a.pressure.map(|p| (p, &a.statistics)))
            .collect();
        if v.len() < 2 {
            continue;
        }
        v.sort_by(|x, y| x.0.total_cmp(&y.0));
        let up = |f: &dyn Fn(&crate::model::network::Statistics) -> f64| {
            v.windows(2).all(|w| f(w[1].1) > f(w[0].1))
        };
        held &= up(&|s| s.z) && up(&|s| s.solid_fraction_all) && up(&|s| s.solid_fraction_network);
        let (p_name, dim) = match dimension {
            crate::io::assembly::Dimension::Two => ("p/kn", " (2D)"),
            crate::io::assembly::Dimension::Three => ("p R̄/kn", ""),
        };
        parts.push(format!(
            "N = {n}{dim}: {p_name} {} → Z {}",
            v.iter()
                .map(|x| format!("{:.1e}", x.0))
                .collect::<Vec<_>>()
                .join(", "),
            v.iter()
                .map(|x| format!("{:.2}", x.1.z))
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    if parts.is_empty() {
        return not_measurable(
            section,
            claim,
            rule,
            "fewer than two generated packings of one size",
        );
    }
    Claim {
        section,
        claim,
        rule,
        measured: parts.join("; "),
        verdict: Verdict::of(held),
    }
}

/// Every claim, in the paper's order.
pub fn evaluate(scene: &Scene, results: &Results) -> Vec<Claim> {
    let b = Evidence::new(scene, results);
    vec![
        pressure_densifies(&b),
        closer_with_m(&b),
        energy_above(&b),
        stress_slightly_below(&b),
        gap_smaller_for_k(&b),
        stress_closer(&b),
        denser_more_accurate(&b),
        true_k_weak(&b),
        uniform_k_constant(&b),
        laf_captures_k(&b),
        uniform_g_significant(&b),
        lower_kt_more_accurate(&b),
        three_d_faster(&b),
        three_d_as_effective(&b),
        insensitive_to_kt(&b),
        below_seven(&b),
    ]
}

/// How many claims got each verdict: (held, contradicted, not measurable).
pub fn counts(claims: &[Claim]) -> (usize, usize, usize) {
    let n = |v| claims.iter().filter(|c| c.verdict == v).count();
    (
        n(Verdict::Held),
        n(Verdict::Contradicted),
        n(Verdict::NotMeasurable),
    )
}

/// The section's heading (the summary links to it).
pub const HEADING: &str = "## 11. The claims of the paper's Section 6, checked";

/// The Markdown section: one row per claim.
pub fn section(scene: &Scene, results: &Results) -> String {
    let claims = evaluate(scene, results);
    let (h, c, n) = counts(&claims);
    let mut out = format!(
        "{HEADING}\n\nEach qualitative claim of Kruyt (2014)'s Section 6 (with Section 7's summary of them and the \
         Section 5 observation they rest on), the rule by which the program decides it, the numbers it decided on \
         and its verdict. Deviations are from the `exact` truth, in %; \"paper-like packings\" are those of the \
         coordination figure. {h} held, {c} contradicted, {n} not measurable here.\n\n\
         | § | claim | rule | measured | verdict |\n|---|---|---|---|---|\n"
    );
    // A "|" inside a cell (as in |deviation|) would split it: escape it.
    let cell = |s: &str| s.replace('|', "\\|");
    for cl in &claims {
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | **{}** |",
            cl.section,
            cell(cl.claim),
            cell(&cl.rule),
            cell(&cl.measured),
            cl.verdict.word()
        );
    }
    out.push('\n');
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slope_of_a_line_and_of_too_few_points() {
        let pts = [(0.2, 1.0), (0.6, 2.0), (1.0, 3.0)];
        assert!((slope(&pts).unwrap() - 2.5).abs() < 1e-12);
        assert_eq!(slope(&[(1.0, 2.0)]), None);
        assert_eq!(slope(&[(1.0, 2.0), (1.0, 3.0)]), None);
    }

    #[test]
    fn strictly_decreasing_means_strictly() {
        assert!(decreasing(&[3.0, 2.0, 1.0]));
        assert!(!decreasing(&[3.0, 3.0, 1.0]));
        assert!(decreasing(&[1.0]));
    }
}
