//! The report's tables: Markdown sections and CSV files written from a scene's results.

use std::fmt::Write as _;

use crate::estimate::method::{Basis, Method};
use crate::report::scene::{JobKind, Scene, Truth};

use super::compute::{Results, Row, TruthRecord};
use super::reference::{
    PAPER_G_2D, PAPER_G_3D, PAPER_G_M3, PAPER_K_M3, PAPER_Z, deviation, truths_of,
};
use super::{TIMING_BEGIN, TIMING_END, plots};

/// The deviation of a row's G (`g`) or K from a truth's, relative to the uniform scale `(K, G)`.
fn row_deviation(r: &Row, t: &TruthRecord, scale: (f64, f64), g: bool) -> Option<f64> {
    if g {
        deviation(r.g, t.g, scale.1)
    } else {
        deviation(r.k, t.k, scale.0)
    }
}

fn pct(d: Option<f64>) -> String {
    // Below the printed precision the sign is rounding noise: print it unsigned, the same everywhere.
    d.map_or("-".into(), |d| {
        if (100.0 * d).abs() < 0.005 {
            "0.00".into()
        } else {
            format!("{:+.2}", 100.0 * d)
        }
    })
}

fn m_label(m: Option<usize>) -> String {
    m.map_or("-".into(), |m| m.to_string())
}

/// The estimate rows of one assembly at kt/kn, in table order (uniform, exact, laf by m; stress, energy).
pub fn rows_at<'a>(results: &'a Results, assembly: &str, kt_kn: f64) -> Vec<&'a Row> {
    let mut rows: Vec<&Row> = results
        .jobs
        .iter()
        .filter(|j| j.assembly == assembly && j.kt_kn == kt_kn)
        .flat_map(|j| j.rows.iter())
        .collect();
    let order = |r: &Row| {
        let method = match r.method {
            Method::UniformAnalytical => 0,
            Method::Uniform => 1,
            Method::Exact => 2,
            _ => 3,
        };
        (method, r.m, r.basis != Basis::Stress)
    };
    rows.sort_by_key(|r| order(r));
    // Uniform strain gives one value in both bases (ε is the field): show it once.
    rows.dedup_by(|b, a| a.method.is_uniform() && a.method == b.method);
    rows
}

fn uniform_scale(results: &Results, assembly: &str, kt_kn: f64) -> (f64, f64) {
    results
        .row(assembly, kt_kn, Method::Uniform, None, Basis::Stress)
        .or_else(|| {
            results.row(
                assembly,
                kt_kn,
                Method::UniformAnalytical,
                None,
                Basis::Stress,
            )
        })
        .map_or((1.0, 1.0), |r| (r.k, r.g))
}

/// `assemblies.csv`: one line of statistics per assembly.
pub fn assemblies_csv(results: &Results) -> String {
    let mut out = String::from(
        "assembly,particles,network_particles,rattlers,network_contacts,z,z_all,phi_all,phi_network,redundancy_index,fabric_anisotropy,radius_ratio,mean_overlap,pressure\n",
    );
    for a in &results.assemblies {
        let s = &a.statistics;
        let _ = writeln!(
            out,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            a.name,
            s.particles,
            s.particles - s.rattlers,
            s.rattlers,
            s.network_contacts,
            s.z,
            s.z_all,
            s.solid_fraction_all,
            s.solid_fraction_network,
            s.redundancy_index,
            s.fabric_anisotropy,
            s.radius_ratio,
            s.mean_overlap,
            a.pressure.map_or(String::new(), |p| p.to_string())
        );
    }
    out
}

/// `deviations.csv`: every estimate against every truth declared for it.
pub fn deviations_csv(scene: &Scene, results: &Results) -> String {
    let mut out =
        String::from("assembly,z,kt_kn,estimator,m,basis,k,g,truth,truth_k,truth_g,dev_k,dev_g\n");
    for (a, info) in results.assemblies.iter().enumerate() {
        for kt in scene.ratios(a) {
            let scale = uniform_scale(results, &info.name, kt);
            for r in rows_at(results, &info.name, kt) {
                for t in truths_of(results, a, kt) {
                    let f = |d: Option<f64>| d.map_or(String::new(), |d| d.to_string());
                    let _ = writeln!(
                        out,
                        "{},{},{},{},{},{},{},{},{},{},{},{},{}",
                        info.name,
                        info.statistics.z,
                        kt,
                        r.method,
                        r.m.map_or(String::new(), |m| m.to_string()),
                        r.basis,
                        r.k,
                        r.g,
                        t.truth.name(),
                        t.k,
                        t.g,
                        f(deviation(r.k, t.k, scale.0)),
                        f(deviation(r.g, t.g, scale.1)),
                    );
                }
            }
        }
    }
    out
}

/// `truths.csv`: every truth with its source.
pub fn truths_csv(results: &Results) -> String {
    let mut out = String::from("assembly,kt_kn,truth,k,g,source,producer,strain,residual\n");
    for t in &results.truths {
        let _ = writeln!(
            out,
            "{},{},{},{},{},{},{},{},{}",
            results.assemblies[t.assembly].name,
            t.kt_kn,
            t.truth.name(),
            t.k,
            t.g,
            t.source,
            t.producer,
            t.strain.map_or(String::new(), |x| x.to_string()),
            t.residual.map_or(String::new(), |x| x.to_string()),
        );
    }
    out
}

/// `speed.csv`: the cost of every job (timings: differs between runs).
pub fn speed_csv(results: &Results) -> String {
    let mut out = String::from(
        "assembly,network_particles,kt_kn,job,wall_seconds,cpu_seconds,peak_rss_mib,cached\n",
    );
    for j in &results.jobs {
        let n = results
            .assemblies
            .iter()
            .find(|a| a.name == j.assembly)
            .map_or(0, |a| a.statistics.particles - a.statistics.rattlers);
        let _ = writeln!(
            out,
            "{},{},{},{},{:.4},{:.4},{:.1},{}",
            j.assembly, n, j.kt_kn, j.kind, j.wall_seconds, j.cpu_seconds, j.peak_rss_mib, j.cached
        );
    }
    out
}

/// The deviation table of one assembly at one kt/kn, in Markdown (values rounded to 0.01 %).
pub fn deviation_table(results: &Results, a: usize, kt_kn: f64) -> String {
    let info = &results.assemblies[a];
    let truths = truths_of(results, a, kt_kn);
    let scale = uniform_scale(results, &info.name, kt_kn);
    let mut out = String::new();
    // 2D moduli and kn are both forces per length (docs/METHOD.md, Two dimensions).
    let units = match info.statistics.dimension {
        crate::io::assembly::Dimension::Two => "/kn",
        crate::io::assembly::Dimension::Three => " R/kn",
    };
    let _ = write!(out, "| estimator | m | basis | K{units} | G{units} |");
    for t in &truths {
        let _ = write!(out, " dK vs {0} | dG vs {0} |", t.truth.name());
    }
    let _ = write!(out, "\n|---|---|---|---|---|");
    for _ in &truths {
        out.push_str("---|---|");
    }
    out.push('\n');
    let rows = rows_at(results, &info.name, kt_kn);
    for r in &rows {
        let basis = if r.method.is_uniform() {
            "-".to_string()
        } else if r.warning.is_some() {
            format!("{} !", r.basis)
        } else {
            r.basis.to_string()
        };
        let _ = write!(
            out,
            "| {} | {} | {} | {:.6} | {:.6} |",
            r.method,
            m_label(r.m),
            basis,
            r.k,
            r.g
        );
        for t in &truths {
            let _ = write!(
                out,
                " {} | {} |",
                pct(deviation(r.k, t.k, scale.0)),
                pct(deviation(r.g, t.g, scale.1))
            );
        }
        out.push('\n');
    }
    let mut warnings: Vec<&str> = rows.iter().filter_map(|r| r.warning.as_deref()).collect();
    warnings.dedup();
    for w in warnings {
        let _ = writeln!(out, "\n! {w}");
    }
    out
}

fn assemblies_section(results: &Results) -> String {
    let mut out = String::from(
        "## 1. Assemblies\n\nRattlers (fewer than 3 contacts, removed iteratively) are excluded from Z, RI and \
         the network solid fraction, as in the paper. Pressure is the generating engine's measured \
         p R̄/kn.\n\n| assembly | N | network N | rattlers | network contacts | Z | Z (all) | φ (all) | φ (network) | RI = Z/4 | fabric anisotropy | radius ratio | p R̄/kn |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for a in &results.assemblies {
        let s = &a.statistics;
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {} | {:.3} | {:.3} | {:.4} | {:.4} | {:.3} | {:.4} | {:.3} | {} |",
            a.name,
            s.particles,
            s.particles - s.rattlers,
            s.rattlers,
            s.network_contacts,
            s.z,
            s.z_all,
            s.solid_fraction_all,
            s.solid_fraction_network,
            s.redundancy_index,
            s.fabric_anisotropy,
            s.radius_ratio,
            a.pressure.map_or("-".into(), |p| format!("{p:.2e}"))
        );
    }
    out.push('\n');
    out
}

fn shell_section(scene: &Scene, results: &Results, figure: Option<&str>) -> String {
    let Some((a, kt)) = scene.figures.shell_size else {
        return String::new();
    };
    let info = &results.assemblies[a];
    let mut out = format!(
        "## 2. Effect of shell size (the paper's Fig. 3)\n\n`{}` (Z = {:.2}), kt/kn = {kt}: K and G against the \
         shell order m, stress- and energy-based, with the uniform-strain value and each truth. The crosses are the \
         paper's deviations (Z = 5.52) applied to this assembly's YADE frozen truth (else its first truth).\n\n",
        info.name, info.statistics.z
    );
    if let Some(f) = figure {
        let _ = writeln!(out, "![Fig. 3](figures/{f})\n");
    }
    out.push_str(&deviation_table(results, a, kt));
    out.push('\n');
    out
}

fn coordination_section(scene: &Scene, results: &Results, figure: Option<&str>) -> String {
    let Some((kt, truth, chosen)) = &scene.figures.coordination else {
        return String::new();
    };
    let mut out = format!(
        "## 3. Effect of coordination number (the paper's Fig. 4)\n\nDeviation of the LAF moduli from `{}` at \
         kt/kn = {kt} against Z, for each m (stress / energy, %). The paper reports, for m = 3, K within 1–6 % and \
         G within 2–16 %, worse for looser assemblies.\n\n",
        truth.name()
    );
    if let Some(f) = figure {
        let _ = writeln!(out, "![Fig. 4](figures/{f})\n");
    }
    let _ = writeln!(
        out,
        "| assembly | Z | m | dK stress | dK energy | dG stress | dG energy |\n|---|---|---|---|---|---|---|"
    );
    let (kt, truth) = (*kt, *truth);
    for (a, info) in plots::by_z(results)
        .into_iter()
        .filter(|(a, _)| chosen.contains(a))
    {
        let Some(t) = results.truth(a, kt, truth) else {
            continue;
        };
        let scale = uniform_scale(results, &info.name, kt);
        for r in rows_at(results, &info.name, kt)
            .into_iter()
            .filter(|r| r.method == Method::Laf && r.basis == Basis::Stress)
        {
            let e = results.row(&info.name, kt, Method::Laf, r.m, Basis::Energy);
            let _ = writeln!(
                out,
                "| {} | {:.3} | {} | {} | {} | {} | {} |",
                info.name,
                info.statistics.z,
                m_label(r.m),
                pct(deviation(r.k, t.k, scale.0)),
                pct(e.and_then(|e| deviation(e.k, t.k, scale.0))),
                pct(deviation(r.g, t.g, scale.1)),
                pct(e.and_then(|e| deviation(e.g, t.g, scale.1))),
            );
        }
    }
    out.push('\n');
    out
}

fn stiffness_section(scene: &Scene, results: &Results, figure: Option<&str>) -> String {
    let Some(a) = scene.figures.stiffness_ratio else {
        return String::new();
    };
    let info = &results.assemblies[a];
    let m = plots::common_order(scene, results, a);
    let mut out = format!(
        "## 4. Effect of stiffness ratio (the paper's Fig. 5)\n\n`{}` (Z = {:.2}): K and G against kt/kn, LAF m = {} \
         (stress, energy), uniform strain and each truth. The paper reports, at Z = 5.52 and m = 3, K within 1–2 % \
         and G within 3–6 % over kt/kn in 0.2–1.0, and a uniform-strain K independent of kt/kn.\n\n",
        info.name,
        info.statistics.z,
        m_label(m)
    );
    if let Some(f) = figure {
        let _ = writeln!(out, "![Fig. 5](figures/{f})\n");
    }
    let ratios = scene.ratios(a);
    let truth_names: Vec<Truth> = {
        let mut t: Vec<Truth> = results
            .truths
            .iter()
            .filter(|t| t.assembly == a)
            .map(|t| t.truth)
            .collect();
        t.sort();
        t.dedup();
        t
    };
    let _ = write!(
        out,
        "| kt/kn | K uniform | K laf stress | K laf energy | G uniform | G laf stress | G laf energy |"
    );
    for t in &truth_names {
        let _ = write!(out, " K {0} | G {0} |", t.name());
    }
    let _ = write!(out, "\n|---|---|---|---|---|---|---|");
    for _ in &truth_names {
        out.push_str("---|---|");
    }
    out.push('\n');
    let v = |r: Option<&Row>, f: fn(&Row) -> f64| r.map_or("-".into(), |r| format!("{:.6}", f(r)));
    for kt in ratios {
        let u = results.row(&info.name, kt, Method::Uniform, None, Basis::Stress);
        let s = results.row(&info.name, kt, Method::Laf, m, Basis::Stress);
        let e = results.row(&info.name, kt, Method::Laf, m, Basis::Energy);
        let _ = write!(
            out,
            "| {kt} | {} | {} | {} | {} | {} | {} |",
            v(u, |r| r.k),
            v(s, |r| r.k),
            v(e, |r| r.k),
            v(u, |r| r.g),
            v(s, |r| r.g),
            v(e, |r| r.g)
        );
        for t in &truth_names {
            match results.truth(a, kt, *t) {
                Some(t) => {
                    let _ = write!(out, " {:.6} | {:.6} |", t.k, t.g);
                }
                None => out.push_str(" - | - |"),
            }
        }
        out.push('\n');
    }
    out.push('\n');
    out
}

fn deviations_section(scene: &Scene, results: &Results) -> String {
    let mut out = String::from(
        "## 5. Relative deviations from each truth\n\nFor every assembly, kt/kn and estimator: (estimate − truth) / \
         truth in %, K and G, stress- and energy-based. A \"-\" marks a truth that is zero to the solver's accuracy \
         (a floppy network), where a relative deviation means nothing; a \"!\" marks an estimate whose numbers \
         mean nothing (reason below the table). All values in `deviations.csv`.\n\n",
    );
    for (a, info) in results.assemblies.iter().enumerate() {
        for kt in scene.ratios(a) {
            let _ = writeln!(
                out,
                "### {} (Z = {:.3}), kt/kn = {kt}\n\n{}",
                info.name,
                info.statistics.z,
                deviation_table(results, a, kt)
            );
        }
    }
    out.push_str(&paper_section(scene, results));
    out
}

/// The assembly the paper comparison uses: Fig. 3's, else the one closest to Z = 5.52 with LAF at 0.8.
fn reference(scene: &Scene, results: &Results) -> Option<(usize, f64)> {
    if let Some(r) = scene.figures.shell_size {
        return Some(r);
    }
    results
        .assemblies
        .iter()
        .enumerate()
        .filter(|(_, i)| {
            results
                .row(&i.name, 0.8, Method::Laf, Some(3), Basis::Stress)
                .is_some()
        })
        .min_by(|x, y| {
            (x.1.statistics.z - PAPER_Z)
                .abs()
                .total_cmp(&(y.1.statistics.z - PAPER_Z).abs())
        })
        .map(|(a, _)| (a, 0.8))
}

/// The truth the paper comparison uses: a frozen YADE probe where declared, else the exact solution.
fn reference_truth(results: &Results, a: usize, kt: f64) -> Option<&TruthRecord> {
    results
        .truth(a, kt, Truth::YadeFrozen)
        .or_else(|| results.truth(a, kt, Truth::Exact))
}

fn paper_section(scene: &Scene, results: &Results) -> String {
    let Some((a, kt)) = reference(scene, results) else {
        return String::new();
    };
    let info = &results.assemblies[a];
    let Some(t) = reference_truth(results, a, kt) else {
        return String::new();
    };
    let scale = uniform_scale(results, &info.name, kt);
    let d = |m: usize, basis: Basis, g: bool| {
        results
            .row(&info.name, kt, Method::Laf, Some(m), basis)
            .and_then(|r| row_deviation(r, t, scale, g))
            .map(|x| 100.0 * x)
    };
    let mut out = format!(
        "### Against the paper\n\nKruyt (2014) at Z = {PAPER_Z}, kt/kn = 0.8, against frozen-contact DEM; ours on `{}` \
         (Z = {:.2}), kt/kn = {kt}, against `{}` ({}). Differences are in percentage points.\n\n\
         | quantity | paper % | ours % | ours − paper |\n|---|---|---|---|\n",
        info.name,
        info.statistics.z,
        t.truth.name(),
        t.producer
    );
    let mut line = |label: &str, paper: f64, ours: Option<f64>| {
        let _ = writeln!(
            out,
            "| {label} | {paper} | {} | {} |",
            ours.map_or("-".into(), |o| format!("{o:+.2}")),
            ours.map_or("-".into(), |o| format!("{:+.2}", o - paper))
        );
    };
    line("K, m = 3, stress", PAPER_K_M3.0, d(3, Basis::Stress, false));
    line("K, m = 3, energy", PAPER_K_M3.1, d(3, Basis::Energy, false));
    line("G, m = 3, stress", PAPER_G_M3.0, d(3, Basis::Stress, true));
    line("G, m = 3, energy", PAPER_G_M3.1, d(3, Basis::Energy, true));
    for m in 1..=3 {
        line(
            &format!("G, m = {m} (paper's m-series; ours stress-based)"),
            PAPER_G_3D[m - 1],
            d(m, Basis::Stress, true),
        );
    }
    // The paper's ranges, against ours over the same sweeps.
    let range = |values: Vec<f64>| {
        let lo = values.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        if lo.is_finite() {
            format!("{lo:+.2} … {hi:+.2}")
        } else {
            "-".into()
        }
    };
    // m = 3 deviations from the reference truth over (assembly, kt/kn) pairs, as a range.
    let m3_range = |pairs: &[(usize, f64)], basis: Basis, g: bool| {
        let vals: Vec<f64> = pairs
            .iter()
            .filter_map(|&(b, k)| {
                let name = &results.assemblies[b].name;
                let t = reference_truth(results, b, k)?;
                let r = results.row(name, k, Method::Laf, Some(3), basis)?;
                row_deviation(r, t, uniform_scale(results, name, k), g)
            })
            .map(|x| 100.0 * x)
            .collect();
        range(vals)
    };
    let along_kt: Vec<(usize, f64)> = scene.ratios(a).into_iter().map(|k| (a, k)).collect();
    // The coordination figure's assemblies (the paper-like packings), else every one.
    let along_z: Vec<(usize, f64)> = match &scene.figures.coordination {
        Some((_, _, c)) => c.iter().map(|&b| (b, kt)).collect(),
        None => (0..results.assemblies.len()).map(|b| (b, kt)).collect(),
    };
    let over_kt = |basis: Basis, g: bool| m3_range(&along_kt, basis, g);
    let over_z = |basis: Basis, g: bool| m3_range(&along_z, basis, g);
    let _ = writeln!(
        out,
        "\nRanges, m = 3 (paper: over Z, K 1–6 % and G 2–16 %; over kt/kn at Z = 5.52, K 1–2 % and G 3–6 %):\n\n\
         | sweep | K stress | K energy | G stress | G energy |\n|---|---|---|---|---|\n\
         | over the assemblies of Fig. 4 at kt/kn = {kt} | {} | {} | {} | {} |\n\
         | over kt/kn on `{}` | {} | {} | {} | {} |\n",
        over_z(Basis::Stress, false),
        over_z(Basis::Energy, false),
        over_z(Basis::Stress, true),
        over_z(Basis::Energy, true),
        info.name,
        over_kt(Basis::Stress, false),
        over_kt(Basis::Energy, false),
        over_kt(Basis::Stress, true),
        over_kt(Basis::Energy, true),
    );
    out
}

/// Section 6: computed in 2D when the scene has 2D packings (`two_d`), else the paper's quoted 2D column
/// beside our 3D.
fn two_d_section(scene: &Scene, results: &Results, figure: Option<&str>) -> String {
    super::two_d::section(results, figure, quoted_two_d_section(scene, results))
}

fn quoted_two_d_section(scene: &Scene, results: &Results) -> String {
    let Some((a, kt)) = reference(scene, results) else {
        return String::new();
    };
    let info = &results.assemblies[a];
    let Some(t) = reference_truth(results, a, kt) else {
        return String::new();
    };
    let scale = uniform_scale(results, &info.name, kt);
    let mut out = format!(
        "## 6. Two and three dimensions (the paper's Section 6.4)\n\nShear-modulus deviation of the LAF against \
         m. The 2D numbers are the paper's quotation of Kruyt et al. (2010); the paper's 3D numbers and ours (`{}`, \
         Z = {:.2}, against `{}`) are 3D. The paper finds the 3D field converging faster with m than the 2D one.\n\n\
         | m | paper 2D % | paper 3D % | ours 3D stress % | ours 3D energy % |\n|---|---|---|---|---|\n",
        info.name,
        info.statistics.z,
        t.truth.name()
    );
    for m in 1..=3 {
        let d = |basis: Basis| {
            pct(results
                .row(&info.name, kt, Method::Laf, Some(m), basis)
                .and_then(|r| deviation(r.g, t.g, scale.1)))
        };
        let _ = writeln!(
            out,
            "| {m} | {} | {} | {} | {} |",
            PAPER_G_2D[m - 1],
            PAPER_G_3D[m - 1],
            d(Basis::Stress),
            d(Basis::Energy)
        );
    }
    out.push('\n');
    out
}

fn speed_section(scene: &Scene, results: &Results, figure: Option<&str>) -> String {
    let Some((a, kt, truth)) = scene.figures.speed_accuracy else {
        return String::new();
    };
    let info = &results.assemblies[a];
    let Some(t) = results.truth(a, kt, truth) else {
        return String::new();
    };
    let scale = uniform_scale(results, &info.name, kt);
    let mut out = format!(
        "## 7. Speed and accuracy\n\n{TIMING_BEGIN}\n\nCost of each estimator on `{}` ({} network particles), \
         kt/kn = {kt}, on this machine ({} logical CPUs), against its deviation from `{}`. Wall and CPU seconds and \
         peak resident memory (the process's, reset before each job) are from the job's own run; a cached job \
         shows the numbers of the run that computed it. DEM rows: the probe's wall time as recorded.\n\n",
        info.name,
        info.statistics.particles - info.statistics.rattlers,
        std::thread::available_parallelism().map_or(0, |n| n.get()),
        t.truth.name()
    );
    if let Some(f) = figure {
        let _ = writeln!(out, "![speed and accuracy](figures/{f})\n");
    }
    out.push_str(
        "| estimator | m | wall s | CPU s | peak MiB | dK stress | dG stress | dK energy | dG energy |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    let mut exact_wall = None;
    for j in results
        .jobs
        .iter()
        .filter(|j| j.assembly == info.name && j.kt_kn == kt)
    {
        let find = |basis: Basis| j.rows.iter().find(|r| r.basis == basis);
        let (s, e) = (find(Basis::Stress), find(Basis::Energy));
        let d = |r: Option<&Row>, g: bool| pct(r.and_then(|r| row_deviation(r, t, scale, g)));
        if j.kind == JobKind::Exact {
            exact_wall = Some(j.wall_seconds);
        }
        let m = j
            .rows
            .first()
            .and_then(|r| r.m)
            .map_or("-".into(), |m| m.to_string());
        let _ = writeln!(
            out,
            "| {} | {m} | {:.3} | {:.3} | {:.0} | {} | {} | {} | {} |",
            j.rows
                .iter()
                .find(|r| r.method != Method::UniformAnalytical)
                .map_or(j.kind.to_string(), |r| r.method.to_string()),
            j.wall_seconds,
            j.cpu_seconds,
            j.peak_rss_mib,
            d(s, false),
            d(s, true),
            d(e, false),
            d(e, true)
        );
    }
    for d in truths_of(results, a, kt)
        .into_iter()
        .filter(|d| d.truth.engine().is_some())
    {
        let _ = writeln!(
            out,
            "| {} probe ({}, {}) | - | {:.1} | - | - | {} | {} | - | - |",
            d.truth.name(),
            d.producer,
            d.source,
            d.seconds,
            pct(deviation(d.k, t.k, scale.0)),
            pct(deviation(d.g, t.g, scale.1)),
        );
        if let Some(x) = exact_wall {
            let _ = writeln!(
                out,
                "| (exact is {:.0}× faster than this probe) | | | | | | | | |",
                d.seconds / x
            );
        }
    }
    out.push_str(&growth(results, kt));
    let _ = writeln!(out, "\n{TIMING_END}\n");
    out
}

/// How the LAF cost grows with m and with N, measured, against the paper's `Np m⁹`.
fn growth(results: &Results, kt: f64) -> String {
    let mut out = String::from(
        "\nCost growth of the LAF with m (wall seconds per job; ratio to the previous order, and the ratio the \
         paper's dense-solve estimate Np m⁹ predicts):\n\n| assembly | network N | m | wall s | ratio | Np m⁹ ratio | µs per particle |\n|---|---|---|---|---|---|---|\n",
    );
    for info in &results.assemblies {
        let n = (info.statistics.particles - info.statistics.rattlers) as f64;
        let mut prev: Option<(usize, f64)> = None;
        let mut laf: Vec<(usize, f64)> = results
            .jobs
            .iter()
            .filter(|j| j.assembly == info.name && j.kt_kn == kt)
            .filter_map(|j| {
                j.rows
                    .first()
                    .and_then(|r| r.m)
                    .map(|m| (m, j.wall_seconds))
            })
            .collect();
        laf.sort_by_key(|x| x.0);
        laf.dedup_by_key(|x| x.0);
        if laf.len() < 2 {
            continue;
        }
        for (m, w) in laf {
            let (ratio, model) = match prev {
                Some((pm, pw)) => (
                    format!("{:.1}", w / pw),
                    format!("{:.1}", (m as f64 / pm as f64).powi(9)),
                ),
                None => ("-".into(), "-".into()),
            };
            let _ = writeln!(
                out,
                "| {} | {n} | {m} | {w:.3} | {ratio} | {model} | {:.1} |",
                info.name,
                1e6 * w / n
            );
            prev = Some((m, w));
        }
    }
    out.push_str(
        "\nWith N, the cost per particle at fixed m should stay constant (shells do not grow with N): compare the \
         last column across assemblies of different size.\n",
    );
    out
}

fn truth_section(scene: &Scene, results: &Results) -> String {
    let mut out = String::from(
        "## 8. Truth agreement\n\nEvery truth of every assembly and kt/kn, and its difference from the exact solution \
         of the paper's linear problem. The engines solve slightly different linear problems (docs/METHOD.md, \
         yade_scripts/CONVENTION.md): YADE's `avoidGranularRatcheting` (frozen) and LIGGGHTS's prestressed probe \
         of its own relaxed network differ from the paper's by O(δ/R); the second table puts each DEM truth beside \
         the exact solution of its engine's own model.\n\n\
         | assembly | kt/kn | truth | source | producer | K R/kn | G R/kn | K vs exact | G vs exact | e | residual |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    let mut notes = Vec::new();
    for (a, info) in results.assemblies.iter().enumerate() {
        for kt in scene.ratios(a) {
            let ts = truths_of(results, a, kt);
            if ts.len() < 2 {
                continue;
            }
            let exact = results.truth(a, kt, Truth::Exact);
            for t in ts {
                let vs = |v: f64, e: Option<f64>| pct(e.and_then(|e| deviation(v, e, e)));
                let _ = writeln!(
                    out,
                    "| {} | {kt} | {} | {} | {} | {:.6} | {:.6} | {} | {} | {} | {} |",
                    info.name,
                    t.truth.name(),
                    t.source,
                    t.producer,
                    t.k,
                    t.g,
                    vs(t.k, exact.map(|e| e.k)),
                    vs(t.g, exact.map(|e| e.g)),
                    t.strain.map_or("-".into(), |e| format!("{e:e}")),
                    t.residual.map_or("-".into(), |r| format!("{r:.1e}")),
                );
                if let Some(n) = &t.note
                    && !notes.iter().any(|(_, x): &(String, String)| x == n)
                {
                    notes.push((format!("{} {}", info.name, t.truth.name()), n.clone()));
                }
            }
        }
    }
    if !notes.is_empty() {
        out.push('\n');
        for (who, n) in notes {
            let _ = writeln!(out, "- {who}: {n}");
        }
    }
    out.push('\n');
    out.push_str(&model_table(scene, results));
    out
}

/// The agreement a DEM truth must show with its engine's own model, relative, in K and in G: the probes
/// relax to a residual force of 1e-8 (YADE) or 1e-11 (LIGGGHTS) of the mean contact force and take
/// central differences, which leaves ~1e-8 (measured ≤ 5e-9 where the model is complete); 1e-5 is
/// issue 16's target, three orders above that and far below the conventions' own O(δ/R) differences.
pub const MODEL_AGREEMENT: f64 = 1e-5;

/// `truth / model − 1` in K and G, the agreement of a DEM truth with its engine's own model.
pub fn model_differences(t: &TruthRecord) -> Option<(f64, f64)> {
    t.model
        .as_ref()
        .map(|m| (t.k / m.solution.k - 1.0, t.g / m.solution.g - 1.0))
}

/// Each DEM truth beside the exact solution of its engine's own model, and their difference; a
/// difference above `MODEL_AGREEMENT`, or a model that cannot be had, is said in words.
fn model_table(scene: &Scene, results: &Results) -> String {
    let mut out = format!(
        "Each DEM truth beside the exact solution of its engine's own linear model (`dem::engine_model`): \
         frozen probes, the frozen network under the engine's contact convention (YADE: `yade`, or \
         `mid-overlap` without `avoidGranularRatcheting`); prestressed probes, the prestressed solution with \
         the engine's spring kinematics and forces, on the reference network the engine relaxed to and \
         probed (yade_scripts/CONVENTION.md). \"solved\": for this report; \"recorded\": solved when the \
         probe ran, on its reference state (not committed). Every difference must be within \
         {MODEL_AGREEMENT:e} in K and G.\n\n\
         | assembly | kt/kn | truth | engine's model | origin | K R/kn | model K | ΔK | G R/kn | model G | ΔG | agreement |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|\n"
    );
    let (mut within, mut over, mut missing) = (0, 0, 0);
    for (a, info) in results.assemblies.iter().enumerate() {
        for kt in scene.ratios(a) {
            for t in truths_of(results, a, kt)
                .into_iter()
                .filter(|t| t.truth.engine().is_some())
            {
                let Some(m) = &t.model else {
                    missing += 1;
                    let _ = writeln!(
                        out,
                        "| {} | {kt} | {} | - | - | {:.8} | - | - | {:.8} | - | - | **no model: the probe was recorded without its reference network** |",
                        info.name,
                        t.truth.name(),
                        t.k,
                        t.g
                    );
                    continue;
                };
                let (dk, dg) = model_differences(t).expect("a model");
                let ok = dk.abs() <= MODEL_AGREEMENT && dg.abs() <= MODEL_AGREEMENT;
                if ok {
                    within += 1;
                } else {
                    over += 1;
                }
                let _ = writeln!(
                    out,
                    "| {} | {kt} | {} | {} | {} | {:.8} | {:.8} | {dk:+.1e} | {:.8} | {:.8} | {dg:+.1e} | {} |",
                    info.name,
                    t.truth.name(),
                    m.solution.label(),
                    m.origin,
                    t.k,
                    m.solution.k,
                    t.g,
                    m.solution.g,
                    if ok {
                        "within".to_string()
                    } else {
                        format!("**exceeds {MODEL_AGREEMENT:e}**")
                    }
                );
            }
        }
    }
    let _ = writeln!(
        out,
        "\n{within} DEM truths agree with their engine's model within {MODEL_AGREEMENT:e}; {over} exceed it{}; \
         {missing} have no model (LIGGGHTS probes recorded before the model was kept with them: probing them \
         again records it).\n",
        if over > 0 {
            " (YADE prestressed probes recorded before their reference network was kept: their model is \
             solved on the listed state, which misses YADE's own relaxation)"
        } else {
            ""
        }
    );
    out
}

fn reproduce_section(scene: &Scene, results: &Results, command: &str) -> String {
    let mut out = format!(
        "## 9. How to reproduce\n\n```\n{command}\n```\n\nlafield {}; scene `{}`; DEM programs whose results are used: \
         {}. \"recorded\" truths are probe results cached beside the assembly (`probes/`), made earlier by the \
         program and version named; \"live\" ones were run for this report.\n\nAssemblies:\n\n",
        env!("CARGO_PKG_VERSION"),
        scene.source.display(),
        if results.engines.is_empty() {
            "none".to_string()
        } else {
            results.engines.join(", ")
        }
    );
    for a in &results.assemblies {
        let _ = writeln!(
            out,
            "- `{}` (sha256 {}…): {}",
            a.name,
            &a.sha256[..12],
            a.command
                .as_deref()
                .map_or("-".into(), |c| format!("`{c}`"))
        );
    }
    let _ = writeln!(out, "\nThe scene:\n\n```toml\n{}```", scene.text);
    out
}

/// The whole Markdown report.
pub fn markdown(scene: &Scene, results: &Results, figures: &[&str], command: &str) -> String {
    let fig = |prefix: &str| figures.iter().copied().find(|f| f.starts_with(prefix));
    let planar = results
        .assemblies
        .iter()
        .any(|a| a.statistics.dimension == crate::io::assembly::Dimension::Two);
    let mut out = format!(
        "# {}\n\nModuli are dimensionless, K R̄/kn and G R̄/kn (R̄ the mean radius of the network's particles, kn \
         the normal contact stiffness{}); K and G are the two-probe moduli of docs/METHOD.md. Deviations are (estimate − \
         truth)/truth in %. LAF = local adjustment field with shells of order m (Kruyt 2014); stress-based and \
         energy-based estimates (Eq. 4 and Eq. 15); the energy-based one bounds the exact modulus from above.\n\n",
        scene.title,
        if planar {
            "; for the 2D packings K/kn and G/kn, both forces per length, and RI = Z/3"
        } else {
            ""
        }
    );
    out.push_str(&super::summary::section(scene, results));
    out.push_str(&assemblies_section(results));
    out.push_str(&shell_section(scene, results, fig("fig3")));
    out.push_str(&coordination_section(scene, results, fig("fig4")));
    out.push_str(&stiffness_section(scene, results, fig("fig5")));
    out.push_str(&deviations_section(scene, results));
    out.push_str(&two_d_section(scene, results, fig("fig6")));
    out.push_str(&speed_section(scene, results, fig("speed")));
    out.push_str(&super::scale::section(scene, results, fig("scale-cost")));
    out.push_str(&truth_section(scene, results));
    out.push_str(&reproduce_section(scene, results, command));
    out.push_str(&super::paper::section(scene, results));
    out.push_str(&super::claims::section(scene, results));
    out.push_str(&super::fluctuations::section(
        scene,
        &results.assemblies,
        &results.fluctuations,
    ));
    out
}

/// The Markdown without its timing sections: what two runs of one scene must agree on byte for byte.
pub fn without_timing(markdown: &str) -> String {
    let mut out = String::new();
    let mut rest = markdown;
    // Every block (the summary has one, the speed section another), each cut to its end marker.
    while let (Some(b), Some(e)) = (rest.find(TIMING_BEGIN), rest.find(TIMING_END)) {
        if e < b {
            break;
        }
        out.push_str(&rest[..b]);
        rest = &rest[e + TIMING_END.len()..];
    }
    out.push_str(rest);
    out
}
