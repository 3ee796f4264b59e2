//! The report's fluctuations section (the paper's Section 6.2): how large the exact fluctuation field is on
//! each assembly against Z (looser packings fluctuate more), and how well the LAF field of each shell order
//! correlates with it.
//!
//! The numbers come from the exact and LAF fields of the report's own jobs: kept in memory when this run
//! computed them, recomputed when the jobs came from the cache, and cached themselves under
//! `OUT/cache/fluctuations/` (keyed like the jobs: lafield's version, the assembly's hash, kt/kn, the
//! shell orders), so a warm report computes nothing.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::estimate::predict::{self, PredictOptions};
use crate::model::field::Field;
use crate::model::fluctuation::{self, Part, Probe};
use crate::model::network::Network;
use crate::report::compute::{AssemblyInfo, Results};
use crate::report::scene::{JobKind, Scene};

use super::ReportError;

/// The heading of the section.
pub const HEADING: &str = "## 12. Fluctuations (the paper's Section 6.2)";

/// One assembly at one kt/kn: where the fluctuations are measured, with the LAF orders the scene computes.
#[derive(Clone, Debug, PartialEq)]
pub struct Target {
    pub assembly: usize,
    pub kt_kn: f64,
    pub orders: Vec<usize>,
}

/// The correlation of one LAF field with the exact one under a probe.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Correlation {
    pub m: usize,
    /// Of `u′` (`model::fluctuation::correlation`); `None` when either field is zero ([`ZERO_FIELD`]).
    pub displacement: Option<f64>,
    /// Of `R ω′`.
    pub rotation: Option<f64>,
}

/// The exact field's size and the LAF correlations under one probe.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ProbeRecord {
    pub probe: Probe,
    /// `rms |u′| / R̄` per unit probe strain, exact field (gauge: zero mean translation).
    pub rms_displacement: f64,
    /// `rms |R ω′| / R̄` per unit probe strain, exact field.
    pub rms_rotation: f64,
    pub laf: Vec<Correlation>,
}

/// The fluctuations of one assembly at one kt/kn.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Record {
    pub assembly: String,
    pub kt_kn: f64,
    pub probes: Vec<ProbeRecord>,
}

/// Where the scene measures fluctuations: every assembly with an exact job and at least one LAF job, at the
/// coordination figure's kt/kn when the scene declares one (the section is read against Z), else at each
/// of its kt/kn; in the scene's assembly order, then kt/kn ascending.
pub fn targets(scene: &Scene) -> Vec<Target> {
    let only = scene.figures.coordination.as_ref().map(|c| c.0);
    let mut out = Vec::new();
    for a in 0..scene.assemblies.len() {
        for kt in scene.ratios(a) {
            if only.is_some_and(|k| k != kt) {
                continue;
            }
            let kinds: Vec<JobKind> = scene
                .jobs
                .iter()
                .filter(|j| j.assembly == a && j.kt_kn == kt)
                .map(|j| j.kind)
                .collect();
            let mut orders: Vec<usize> = kinds
                .iter()
                .filter_map(|k| match k {
                    JobKind::Laf(m) => Some(*m),
                    _ => None,
                })
                .collect();
            orders.sort_unstable();
            orders.dedup();
            if kinds.contains(&JobKind::Exact) && !orders.is_empty() {
                out.push(Target {
                    assembly: a,
                    kt_kn: kt,
                    orders,
                });
            }
        }
    }
    out
}

/// Below this rms / R̄ a field is zero to the exact solve's accuracy (relative residual 1e-10 on a mean field
/// of order R̄ per unit strain): a lattice's, whose correlation would only measure rounding noise.
pub const ZERO_FIELD: f64 = 1e-9;

/// The record of one assembly from its exact field and its LAF fields (by m), on the network of radius
/// scale `mean_radius`; a correlation is `None` where either field is below [`ZERO_FIELD`].
pub fn record(
    assembly: &str,
    kt_kn: f64,
    mean_radius: f64,
    exact: &Field,
    laf: &[(usize, &Field)],
) -> Record {
    let probes = Probe::BOTH
        .iter()
        .map(|&probe| {
            let gauge =
                |f: &Field| fluctuation::without_mean_translation(&fluctuation::response(f, probe));
            let e = gauge(exact);
            ProbeRecord {
                probe,
                rms_displacement: fluctuation::rms(&e, Part::Displacement) / mean_radius,
                rms_rotation: fluctuation::rms(&e, Part::Rotation) / mean_radius,
                laf: laf
                    .iter()
                    .map(|&(m, f)| {
                        let l = gauge(f);
                        let of = |part: Part| {
                            let zero = |v: &[nalgebra::Vector6<f64>]| {
                                fluctuation::rms(v, part) < ZERO_FIELD * mean_radius
                            };
                            if zero(&e) || zero(&l) {
                                None
                            } else {
                                fluctuation::correlation(&l, &e, part)
                            }
                        };
                        Correlation {
                            m,
                            displacement: of(Part::Displacement),
                            rotation: of(Part::Rotation),
                        }
                    })
                    .collect(),
            }
        })
        .collect();
    Record {
        assembly: assembly.to_string(),
        kt_kn,
        probes,
    }
}

/// The fields a report run computed, by (assembly, kt/kn bits, job kind): what [`compute`] needs first.
pub type Kept = HashMap<(usize, u64, JobKind), Field>;

/// Whether a job's field is one [`compute`] will need (so that the job's run keeps it).
pub fn needed(targets: &[Target], assembly: usize, kt_kn: f64, kind: JobKind) -> bool {
    targets.iter().any(|t| {
        t.assembly == assembly
            && t.kt_kn == kt_kn
            && match kind {
                JobKind::Exact => true,
                JobKind::Laf(m) => t.orders.contains(&m),
                JobKind::Uniform => false,
            }
    })
}

fn key(info: &AssemblyInfo, t: &Target) -> String {
    crate::io::digest::sha256_hex(
        format!(
            "lafield {}\nassembly {}\nkt_kn {:?}\nfluctuations m {:?}\n",
            env!("CARGO_PKG_VERSION"),
            info.sha256,
            t.kt_kn,
            t.orders
        )
        .as_bytes(),
    )
}

#[derive(Serialize, Deserialize)]
struct Entry {
    key: String,
    record: Record,
    checksum: String,
}

fn checksum(key: &str, record: &Record) -> String {
    crate::io::digest::sha256_hex(
        serde_json::to_string(&(key, record))
            .expect("JSON values serialise")
            .as_bytes(),
    )
}

fn read_cached(path: &Path, key: &str) -> Option<Record> {
    let text = std::fs::read_to_string(path).ok()?;
    match serde_json::from_str::<Entry>(&text) {
        Ok(e) if e.key == key && e.checksum == checksum(key, &e.record) => Some(e.record),
        _ => {
            eprintln!(
                "warning: {}: corrupt or stale cache entry, recomputed",
                path.display()
            );
            None
        }
    }
}

fn write_cached(path: &Path, key: &str, record: &Record) -> Result<(), ReportError> {
    let entry = Entry {
        key: key.to_string(),
        checksum: checksum(key, record),
        record: record.clone(),
    };
    let text = serde_json::to_string_pretty(&entry).expect("JSON values serialise") + "\n";
    super::write_atomic(path, &text)
}

/// The record of every target: from the cache, else from the fields this run kept, else recomputed (the
/// jobs came from the cache but this record did not); `cache` is the report's job cache directory.
pub fn compute(
    targets: &[Target],
    assemblies: &[AssemblyInfo],
    networks: &[Network],
    mut kept: Kept,
    cache: Option<&Path>,
    progress: &dyn crate::progress::Progress,
) -> Result<Vec<Record>, ReportError> {
    let mut out = Vec::with_capacity(targets.len());
    for t in targets {
        let info = &assemblies[t.assembly];
        let net = &networks[t.assembly];
        let mut make = || -> Result<Record, ReportError> {
            let bits = t.kt_kn.to_bits();
            let exact = kept.remove(&(t.assembly, bits, JobKind::Exact));
            let laf: Option<Vec<(usize, Field)>> = t
                .orders
                .iter()
                .map(|&m| {
                    kept.remove(&(t.assembly, bits, JobKind::Laf(m)))
                        .map(|f| (m, f))
                })
                .collect();
            let (exact, laf) = match (exact, laf) {
                (Some(e), Some(l)) => (e, l),
                _ => {
                    progress.note(&format!(
                        "computing the fields of `{}` at kt/kn = {} again for the fluctuations section \
                         (its jobs came from the cache, their fields are not kept there)",
                        info.name, t.kt_kn
                    ));
                    let options = PredictOptions::new(t.kt_kn, t.orders.clone());
                    let (_, fields) =
                        predict::predict_with_fields(net, &options, &crate::progress::Silent)
                            .map_err(|source| ReportError::Predict {
                                assembly: info.path.clone(),
                                source,
                            })?;
                    (
                        fields.exact.expect("the exact solve was asked for"),
                        fields.laf,
                    )
                }
            };
            let laf: Vec<(usize, &Field)> = laf.iter().map(|(m, f)| (*m, f)).collect();
            Ok(record(&info.name, t.kt_kn, net.mean_radius(), &exact, &laf))
        };
        let record = match cache {
            None => make()?,
            Some(dir) => {
                let key = key(info, t);
                let path = dir.join("fluctuations").join(format!("{key}.json"));
                crate::io::lock::cached_or_compute(
                    &path,
                    || path.is_file().then(|| read_cached(&path, &key)).flatten(),
                    make,
                    |r| write_cached(&path, &key, r),
                    |source| ReportError::Io {
                        path: path.clone(),
                        source,
                    },
                )?
                .0
            }
        };
        out.push(record);
    }
    Ok(out)
}

fn number(x: Option<f64>) -> String {
    x.map_or("-".into(), |x| format!("{x:.3}"))
}

fn list(c: &[Correlation], part: Part) -> String {
    c.iter()
        .map(|c| {
            number(match part {
                Part::Displacement => c.displacement,
                Part::Rotation => c.rotation,
            })
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// Least-squares slope of `y` against `x`; `None` with fewer than two distinct `x`.
fn slope(points: &[(f64, f64)]) -> Option<f64> {
    let n = points.len() as f64;
    let mx = points.iter().map(|p| p.0).sum::<f64>() / n;
    let my = points.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = points.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    (points.len() >= 2 && sxx > 0.0).then(|| sxy / sxx)
}

/// The trend of one rms against Z over assemblies sorted by Z: whether it strictly decreases from each to
/// the next, the pairs where it does not, and the least-squares slope.
#[derive(Clone, Debug, PartialEq)]
pub struct Trend {
    pub decreasing: bool,
    pub exceptions: Vec<String>,
    pub slope: Option<f64>,
}

/// The trend of `value` over `(name, Z, value)` points sorted by Z.
pub fn trend(points: &[(String, f64, f64)]) -> Trend {
    let exceptions: Vec<String> = points
        .windows(2)
        .filter(|w| w[1].2 >= w[0].2)
        .map(|w| {
            format!(
                "{} (Z {:.3}, {:.4}) → {} (Z {:.3}, {:.4})",
                w[0].0, w[0].1, w[0].2, w[1].0, w[1].1, w[1].2
            )
        })
        .collect();
    Trend {
        decreasing: exceptions.is_empty() && points.len() >= 2,
        exceptions,
        slope: slope(&points.iter().map(|p| (p.1, p.2)).collect::<Vec<_>>()),
    }
}

/// Whether every correlation of a record (both parts) strictly rises with m, with the exceptions.
pub fn rising_with_m(record: &Record) -> Vec<String> {
    let mut out = Vec::new();
    for p in &record.probes {
        for part in [Part::Displacement, Part::Rotation] {
            let values: Vec<Option<f64>> = p
                .laf
                .iter()
                .map(|c| match part {
                    Part::Displacement => c.displacement,
                    Part::Rotation => c.rotation,
                })
                .collect();
            if values.windows(2).any(|w| match (w[0], w[1]) {
                (Some(a), Some(b)) => b <= a,
                _ => false,
            }) {
                out.push(format!(
                    "{} {} {}: {}",
                    record.assembly,
                    p.probe.name(),
                    if part == Part::Displacement {
                        "u′"
                    } else {
                        "R ω′"
                    },
                    list(&p.laf, part)
                ));
            }
        }
    }
    out
}

/// The rms points `(name, Z, rms)` of one probe and part over the chosen assemblies, sorted by Z.
pub fn rms_points(
    records: &[Record],
    assemblies: &[AssemblyInfo],
    chosen: &[usize],
    probe: Probe,
    part: Part,
) -> Vec<(String, f64, f64)> {
    let mut points: Vec<(String, f64, f64)> = records
        .iter()
        .filter_map(|r| {
            let a = assemblies.iter().position(|i| i.name == r.assembly)?;
            let p = r.probes.iter().find(|p| p.probe == probe)?;
            chosen.contains(&a).then(|| {
                (
                    r.assembly.clone(),
                    assemblies[a].statistics.z,
                    match part {
                        Part::Displacement => p.rms_displacement,
                        Part::Rotation => p.rms_rotation,
                    },
                )
            })
        })
        .collect();
    points.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
    points
}

/// The Markdown section; empty when the scene measures no fluctuations.
pub fn section(scene: &Scene, assemblies: &[AssemblyInfo], records: &[Record]) -> String {
    if records.is_empty() {
        return String::new();
    }
    let mut out = format!(
        "{HEADING}\n\nThe exact fluctuation field of each assembly under the two unit probes: rms |u′| / R̄ and \
         rms |R ω′| / R̄ over the network particles (u′ less its mean translation, a zero mode of the periodic \
         problem), and the correlation Σ a·b / √(Σ|a|² Σ|b|²) of the LAF field of each shell order m with it \
         (1: the same field up to a positive factor). The paper (Section 6.2) explains the lower accuracy of \
         looser packings by their larger fluctuations. `predict --vtk DIR` writes these fields for ParaView.\n\n\
         | assembly | Z | kt/kn | probe | rms u′/R̄ | rms Rω′/R̄ | m | corr u′ | corr Rω′ |\n\
         |---|---|---|---|---|---|---|---|---|\n"
    );
    let mut order: Vec<&Record> = records.iter().collect();
    let z_of = |r: &Record| {
        assemblies
            .iter()
            .find(|a| a.name == r.assembly)
            .map_or(f64::NAN, |a| a.statistics.z)
    };
    order.sort_by(|a, b| {
        z_of(a)
            .total_cmp(&z_of(b))
            .then(a.assembly.cmp(&b.assembly))
            .then(a.kt_kn.total_cmp(&b.kt_kn))
    });
    for r in &order {
        for p in &r.probes {
            let _ = writeln!(
                out,
                "| {} | {:.3} | {} | {} | {:.4} | {:.4} | {} | {} | {} |",
                r.assembly,
                z_of(r),
                r.kt_kn,
                p.probe.name(),
                p.rms_displacement,
                p.rms_rotation,
                p.laf
                    .iter()
                    .map(|c| c.m.to_string())
                    .collect::<Vec<_>>()
                    .join(", "),
                list(&p.laf, Part::Displacement),
                list(&p.laf, Part::Rotation),
            );
        }
    }
    out.push('\n');

    // The paper's statement, computed: over the coordination figure's packings (those made like the
    // paper's), does the exact field's rms fall as Z rises?
    let (set, which): (Vec<usize>, &str) = match &scene.figures.coordination {
        Some((_, _, chosen)) => (chosen.clone(), "the coordination figure's packings"),
        None => ((0..assemblies.len()).collect(), "every assembly"),
    };
    for probe in Probe::BOTH {
        for (part, label) in [(Part::Displacement, "u′"), (Part::Rotation, "R ω′")] {
            let points = rms_points(records, assemblies, &set, probe, part);
            if points.len() < 2 {
                continue;
            }
            let t = trend(&points);
            let _ = writeln!(
                out,
                "- rms |{label}| / R̄, {}, over {which} (Z {:.3} … {:.3}): {}; least-squares slope {} per unit Z.",
                probe.name(),
                points[0].1,
                points[points.len() - 1].1,
                if t.decreasing {
                    "strictly decreasing with Z (looser packings fluctuate more)".to_string()
                } else {
                    format!(
                        "not strictly decreasing with Z: {}",
                        t.exceptions.join("; ")
                    )
                },
                t.slope.map_or("-".into(), |s| format!("{s:+.4}"))
            );
        }
    }
    let exceptions: Vec<String> = order.iter().flat_map(|r| rising_with_m(r)).collect();
    let _ = writeln!(
        out,
        "- Correlation with the exact field rising with m: {}.\n",
        if exceptions.is_empty() {
            "on every assembly, probe and part".to_string()
        } else {
            format!("except {}", exceptions.join("; "))
        }
    );
    out
}

/// `fluctuations.csv`: one line per assembly, kt/kn, probe and shell order (full precision).
pub fn csv(results: &Results) -> String {
    let mut out = String::from(
        "assembly,z,kt_kn,probe,rms_displacement,rms_rotation,m,corr_displacement,corr_rotation\n",
    );
    let cell = |x: Option<f64>| x.map_or(String::new(), |x| format!("{x:e}"));
    for r in &results.fluctuations {
        let z = results
            .assemblies
            .iter()
            .find(|a| a.name == r.assembly)
            .map_or(f64::NAN, |a| a.statistics.z);
        for p in &r.probes {
            for c in &p.laf {
                let _ = writeln!(
                    out,
                    "{},{z:e},{},{},{:e},{:e},{},{},{}",
                    r.assembly,
                    r.kt_kn,
                    p.probe.name(),
                    p.rms_displacement,
                    p.rms_rotation,
                    c.m,
                    cell(c.displacement),
                    cell(c.rotation)
                );
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix6;

    #[test]
    fn a_record_of_identical_fields_correlates_perfectly() {
        let f: Field = (0..5)
            .map(|i| Matrix6::from_fn(|r, c| ((i * 7 + r * 3 + c) % 5) as f64 - 2.0))
            .collect();
        let half: Field = f.iter().map(|u| u * 0.5).collect();
        let r = record("a", 0.8, 2.0, &f, &[(1, &half), (2, &f)]);
        for p in &r.probes {
            assert!(p.rms_displacement > 0.0 && p.rms_rotation > 0.0);
            for c in &p.laf {
                assert!((c.displacement.unwrap() - 1.0).abs() < 1e-15);
                assert!((c.rotation.unwrap() - 1.0).abs() < 1e-15);
            }
        }
        // rms is divided by R̄: doubling the radius scale halves it.
        let r2 = record("a", 0.8, 4.0, &f, &[]);
        assert!((r2.probes[0].rms_displacement * 2.0 - r.probes[0].rms_displacement).abs() < 1e-15);
    }

    #[test]
    fn the_trend_names_every_pair_out_of_order() {
        let p = |n: &str, z: f64, y: f64| (n.to_string(), z, y);
        let t = trend(&[p("a", 4.9, 0.3), p("b", 5.5, 0.2), p("c", 6.0, 0.1)]);
        assert!(t.decreasing && t.exceptions.is_empty());
        // By hand: Sxy = −0.11, Sxx = 0.91/1.5 about the means (5.4667, 0.2).
        assert!((t.slope.unwrap() - (-0.11 / (0.91 / 1.5))).abs() < 1e-12);
        let t = trend(&[p("a", 4.9, 0.3), p("b", 5.5, 0.35), p("c", 6.0, 0.1)]);
        assert!(!t.decreasing);
        assert_eq!(t.exceptions.len(), 1);
        assert!(
            t.exceptions[0].starts_with("a (Z 4.900"),
            "{:?}",
            t.exceptions
        );
    }

    #[test]
    fn the_default_scene_measures_at_the_coordination_ratio_with_every_order() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
        let scene = Scene::bundled_default(root).unwrap();
        let t = targets(&scene);
        assert!(t.iter().all(|t| t.kt_kn == 0.8));
        // Every assembly with jobs at 0.8: all but the 2D packings (run at the paper's 2D 0.75).
        let at_08 = (0..scene.assemblies.len())
            .filter(|&a| scene.ratios(a).contains(&0.8))
            .count();
        assert_eq!(t.len(), at_08);
        assert_eq!(
            at_08,
            scene.assemblies.len() - 5,
            "all but the five 2D packings"
        );
        let p51 = scene
            .assemblies
            .iter()
            .position(|a| a.name == "yade-p5.1e-3-2000")
            .unwrap();
        let of = t.iter().find(|t| t.assembly == p51).unwrap();
        assert_eq!(of.orders, vec![1, 2, 3, 4]);
        assert!(needed(&t, p51, 0.8, JobKind::Laf(4)));
        assert!(!needed(&t, p51, 0.2, JobKind::Exact));
        assert!(!needed(&t, p51, 0.8, JobKind::Uniform));
    }
}
