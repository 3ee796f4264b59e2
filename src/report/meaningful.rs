//! Nothing meaningless leaves the program: every number bound for JSON, CSV, a table or the report passes
//! one check at the output boundary. A NaN or infinite modulus, a solver residual above the tolerance the
//! user asked for, or a DEM relaxation that stopped before its tolerance is an error naming what and why,
//! never a number.
//!
//! `check` is the one checking function; the functions below it list the quantities of each kind of output
//! (prediction, DEM probe, benchmark row) for it; a report job lists its own (`JobRecord::quantities`).

use crate::dem::ProbeResult;
use crate::estimate::method::Method;
use crate::estimate::predict::Prediction;
use crate::studies::bench::{BenchEstimator, BenchRow, DemRow};

/// A number about to leave the program, with what it is.
#[derive(Clone, Debug, PartialEq)]
pub enum Quantity {
    /// A modulus (or deviation) that must be finite.
    Value { what: String, value: f64 },
    /// A linear solve's relative residual against the requested tolerance.
    Residual {
        what: String,
        residual: f64,
        tolerance: f64,
    },
    /// A DEM relaxation's residual force against the tolerance at which it counts as static.
    Relaxation {
        what: String,
        residual: f64,
        tolerance: f64,
    },
}

/// Why one quantity must not be output.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum Flaw {
    #[error("{what} = {value} is not a finite number")]
    NonFinite { what: String, value: f64 },
    #[error(
        "{what}: relative residual {residual:e} is above the requested tolerance {tolerance:e}"
    )]
    Residual {
        what: String,
        residual: f64,
        tolerance: f64,
    },
    #[error(
        "{what}: the DEM relaxation did not converge (residual {residual:e}, tolerance {tolerance:e})"
    )]
    NotRelaxed {
        what: String,
        residual: f64,
        tolerance: f64,
    },
}

/// Every flaw of one output, with the output named.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{place}: refused to output meaningless numbers: {}", .flaws.iter().map(ToString::to_string).collect::<Vec<_>>().join("; "))]
pub struct Meaningless {
    pub place: String,
    pub flaws: Vec<Flaw>,
}

/// The output-boundary check: `Ok` if every quantity is meaningful, else all the flaws of `place`.
pub fn check(
    place: &str,
    quantities: impl IntoIterator<Item = Quantity>,
) -> Result<(), Meaningless> {
    let flaws: Vec<Flaw> = quantities
        .into_iter()
        .filter_map(|q| match q {
            Quantity::Value { what, value } if !value.is_finite() => {
                Some(Flaw::NonFinite { what, value })
            }
            // A NaN residual is refused too.
            Quantity::Residual {
                what,
                residual,
                tolerance,
            } if residual.is_nan() || residual > tolerance => Some(Flaw::Residual {
                what,
                residual,
                tolerance,
            }),
            Quantity::Relaxation {
                what,
                residual,
                tolerance,
            } if residual.is_nan() || residual > tolerance => Some(Flaw::NotRelaxed {
                what,
                residual,
                tolerance,
            }),
            _ => None,
        })
        .collect();
    if flaws.is_empty() {
        Ok(())
    } else {
        Err(Meaningless {
            place: place.to_string(),
            flaws,
        })
    }
}

fn value(what: String, value: f64) -> Quantity {
    Quantity::Value { what, value }
}

/// The moduli and deviations of every estimate, and the exact solve's residual against `tolerance`.
pub fn prediction(p: &Prediction, tolerance: f64) -> Vec<Quantity> {
    let mut out = Vec::new();
    for e in &p.estimates {
        let name = match e.m {
            Some(m) => format!("kt/kn = {}: {} m = {m} ({})", p.kt_kn, e.method, e.basis),
            None => format!("kt/kn = {}: {} ({})", p.kt_kn, e.method, e.basis),
        };
        for (field, x) in [
            ("K", e.k),
            ("G", e.g),
            ("K_iso", e.k_iso),
            ("G_iso", e.g_iso),
        ] {
            out.push(value(format!("{name} {field}"), x));
        }
        for (field, d) in [("dK", e.dev_k), ("dG", e.dev_g)] {
            if let Some(d) = d {
                out.push(value(format!("{name} {field}"), d));
            }
        }
    }
    if let Some(x) = &p.exact {
        out.push(Quantity::Residual {
            what: format!("kt/kn = {}: exact", p.kt_kn),
            residual: x.residual,
            tolerance,
        });
    }
    out
}

/// A DEM probe's moduli and its relaxation against the request's tolerance.
pub fn probe(r: &ProbeResult) -> Vec<Quantity> {
    let name = format!("{} probe at kt/kn = {}", r.engine, r.request.kt_kn);
    let mut out = vec![
        value(format!("{name}: K"), r.k),
        value(format!("{name}: G"), r.g),
    ];
    for (field, x) in [("K_iso", r.k_iso), ("G_iso", r.g_iso)] {
        if let Some(x) = x {
            out.push(value(format!("{name}: {field}"), x));
        }
    }
    out.push(Quantity::Relaxation {
        what: name,
        residual: r.residual,
        tolerance: r.request.tolerance,
    });
    out
}

/// A benchmark's moduli and deviations, its exact residuals against `tolerance` and a DEM probe row's
/// relaxation against `dem_tolerance` (the timings are measurements, not results: a NaN there means
/// "not measurable here").
pub fn bench(rows: &[BenchRow], tolerance: f64, dem_tolerance: f64) -> Vec<Quantity> {
    let mut out = Vec::new();
    for r in rows {
        let name = match r.m {
            Some(m) => format!("{} m = {m} (N = {})", r.estimator, r.particles),
            None => format!("{} (N = {})", r.estimator, r.particles),
        };
        out.push(value(format!("{name} K"), r.k));
        out.push(value(format!("{name} G"), r.g));
        for (field, d) in [("dK", r.dev_k), ("dG", r.dev_g)] {
            if let Some(d) = d {
                out.push(value(format!("{name} {field}"), d));
            }
        }
        if let Some(residual) = r.residual {
            let exact = matches!(
                r.estimator,
                BenchEstimator::Estimate(Method::Exact) | BenchEstimator::Dem(DemRow::ExactYade)
            );
            let tolerance = if exact { tolerance } else { dem_tolerance };
            out.push(if exact {
                Quantity::Residual {
                    what: name,
                    residual,
                    tolerance,
                }
            } else {
                Quantity::Relaxation {
                    what: name,
                    residual,
                    tolerance,
                }
            });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimate::method::Basis;
    use crate::estimate::predict::{Estimate, ExactReport};

    fn estimate(method: Method, k: f64) -> Estimate {
        Estimate {
            method,
            m: None,
            basis: Basis::Stress,
            k,
            g: 0.2,
            k_iso: k,
            g_iso: 0.2,
            dev_k: Some(0.01),
            dev_g: Some(0.02),
            seconds: 0.0,
            stiffness: None,
            warning: None,
        }
    }

    fn prediction_with(k: f64, residual: f64) -> Prediction {
        Prediction {
            dimension: Default::default(),
            kt_kn: 0.8,
            estimates: vec![estimate(Method::Uniform, 0.5), estimate(Method::Exact, k)],
            shells: Vec::new(),
            exact: Some(ExactReport {
                residual,
                iterations: 10,
                zero_block_modes: 0,
                condition_estimate: None,
                seconds: 0.0,
                solver: crate::estimate::exact::Solver::Cg,
                preconditioner: None,
            }),
        }
    }

    #[test]
    fn a_meaningful_prediction_passes() {
        assert_eq!(
            check("p", prediction(&prediction_with(0.4, 5e-11), 1e-10)),
            Ok(())
        );
    }

    #[test]
    fn each_injected_failure_of_a_prediction_is_refused_with_its_reason() {
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let e = check("p", prediction(&prediction_with(bad, 5e-11), 1e-10)).unwrap_err();
            // K and K_iso of the exact row, nothing else.
            assert_eq!(e.flaws.len(), 2, "{e}");
            assert!(e.to_string().contains("exact (stress) K"), "{e}");
        }
        let e = check("p", prediction(&prediction_with(0.4, 3e-9), 1e-10)).unwrap_err();
        assert!(matches!(e.flaws[..], [Flaw::Residual { residual, .. }] if residual == 3e-9));
        assert!(
            e.to_string().contains("above the requested tolerance"),
            "{e}"
        );
        let e = check("p", prediction(&prediction_with(0.4, f64::NAN), 1e-10)).unwrap_err();
        assert_eq!(e.flaws.len(), 1);
    }

    fn probe_result(k: f64, residual: f64) -> ProbeResult {
        let request = crate::dem::ProbeRequest::defaults(crate::dem::EngineKind::Yade, 0.5, 1e-6);
        ProbeResult {
            engine: crate::dem::EngineKind::Yade,
            engine_version: "test".into(),
            k,
            g: 0.1,
            k_iso: None,
            g_iso: Some(f64::NAN),
            stiffness: None,
            prestress: false,
            strain: 1e-6,
            residual,
            steps: 10,
            seconds: 1.0,
            particles: 10,
            contacts: 20,
            request,
            paths: Vec::new(),
            reference: None,
            strain_choice: None,
            notes: Vec::new(),
            model: None,
        }
    }

    #[test]
    fn an_unrelaxed_or_non_finite_probe_is_refused() {
        // G_iso NaN is the one flaw of a converged probe.
        let e = check("probe", probe(&probe_result(0.3, 1e-9))).unwrap_err();
        assert_eq!(e.flaws.len(), 1);
        let mut ok = probe_result(0.3, 1e-9);
        ok.g_iso = None;
        assert_eq!(check("probe", probe(&ok)), Ok(()));
        let mut slow = ok.clone();
        slow.residual = 2e-8; // the default YADE tolerance is 1e-8
        let e = check("probe", probe(&slow)).unwrap_err();
        assert!(matches!(e.flaws[..], [Flaw::NotRelaxed { .. }]), "{e}");
        let mut inf = ok;
        inf.k = f64::INFINITY;
        assert!(matches!(
            check("probe", probe(&inf)).unwrap_err().flaws[..],
            [Flaw::NonFinite { .. }]
        ));
    }

    #[test]
    fn bench_rows_are_checked_but_not_their_timings() {
        let row = |estimator: BenchEstimator, k: f64, residual: Option<f64>| BenchRow {
            estimator,
            particles: 10,
            m: None,
            wall_seconds: f64::NAN,
            cpu_seconds: f64::NAN,
            peak_rss_mib: f64::NAN,
            work: "-".into(),
            residual,
            k,
            g: 0.1,
            dev_k: None,
            dev_g: None,
        };
        let good = [
            row(BenchEstimator::Estimate(Method::Exact), 0.3, Some(1e-11)),
            row(BenchEstimator::Dem(DemRow::YadeProbe), 0.3, Some(5e-9)),
        ];
        assert_eq!(check("b", bench(&good, 1e-10, 1e-8)), Ok(()));
        let bad = [
            row(BenchEstimator::Estimate(Method::Exact), 0.3, Some(1e-9)),
            row(BenchEstimator::Dem(DemRow::YadeProbe), f64::NAN, Some(5e-8)),
        ];
        let e = check("b", bench(&bad, 1e-10, 1e-8)).unwrap_err();
        assert!(
            matches!(
                e.flaws[..],
                [
                    Flaw::Residual { .. },
                    Flaw::NonFinite { .. },
                    Flaw::NotRelaxed { .. }
                ]
            ),
            "{e}"
        );
    }
}
