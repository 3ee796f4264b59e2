//! Every estimator of the paper on one network and one stiffness ratio, as rows of moduli.

use std::fmt::Write as _;
use std::time::Instant;

use nalgebra::{Matrix6, Vector3};
use serde::Serialize;

use crate::estimate::PredictError;
use crate::estimate::exact::{self, ExactOptions, PreconditionerKind, Solver};
use crate::estimate::laf::{self, ShellStats};
use crate::estimate::method::{Basis, Method};
use crate::estimate::prestress::{self, LeverArm, ReferenceForces, ReferenceForcesError};
use crate::estimate::uniform;
use crate::io::assembly::{Assembly, Dimension};
use crate::model::contact::{self, ContactElement, ContactLaw, Convention};
use crate::model::field::{self, Field, StiffnessPair};
use crate::model::mandel::Moduli;
use crate::model::network::{Network, Statistics};
use crate::progress::{Progress, Silent};

/// What to compute.
#[derive(Clone, Debug)]
pub struct PredictOptions {
    pub kt_kn: f64,
    /// Normal stiffness; the reported moduli are `· R̄ / kn`, so it only matters for scaling checks.
    pub kn: f64,
    /// Shell orders of the local adjustment field.
    pub shells: Vec<usize>,
    pub exact: bool,
    pub exact_options: ExactOptions,
    /// Contact kinematics: the paper's, or a DEM engine's for like-with-like comparisons.
    pub convention: Convention,
    /// Also solve the prestressed problem (row `exact-prestressed`): reference forces `f⁰` of the
    /// network's contacts in units of kn (force / kn), and the lever arm.
    pub prestress: Option<Prestress>,
    /// The tangential spring's kinematics of the prestressed solve (LIGGGHTS's or YADE's).
    pub prestress_kinematics: crate::estimate::prestress::Kinematics,
    /// Parallelism of the LAF shells (`Par::Seq` or `Par::rayon(n)`, 0: every thread of rayon's pool).
    pub par: faer::Par,
    /// Checked before the exact solve and before each shell order: once set, `predict` stops with
    /// `PredictError::Cancelled` (the Python bindings set it on Ctrl-C).
    pub cancel: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>,
}

impl PredictOptions {
    /// Uniform, exact and the given shell orders at `kt/kn`, `kn = 1`, shells on every thread.
    pub fn new(kt_kn: f64, shells: Vec<usize>) -> Self {
        Self {
            kt_kn,
            kn: 1.0,
            shells,
            exact: true,
            exact_options: ExactOptions::default(),
            convention: Convention::Paper,
            prestress: None,
            prestress_kinematics: crate::estimate::prestress::Kinematics::Projected,
            par: faer::Par::rayon(0),
            cancel: None,
        }
    }
}

/// The reference forces `f⁰ / kn` of the network's contacts and the lever arm of a prestressed solve.
pub type Prestress = (Vec<Vector3<f64>>, LeverArm);

/// Why the prestressed problem of a request cannot be set up.
#[derive(Debug, thiserror::Error)]
pub enum PrestressSetupError {
    #[error("prestress needs the `kn` of meta.json (the stiffness the forces were made with)")]
    MissingKn,
    #[error("reading the reference forces")]
    Forces(#[source] ReferenceForcesError),
}

/// The `prestress` of [`PredictOptions`]: the reference forces of `source` on the network's contacts,
/// divided by the `kn` of the assembly's meta.json (the stiffness they were made with), and the lever arm.
pub fn prestress_per_unit_kn(
    assembly: &Assembly,
    network: &Network,
    source: ReferenceForces,
    lever: LeverArm,
) -> Result<Prestress, PrestressSetupError> {
    let kn = assembly
        .meta
        .get("kn")
        .and_then(serde_json::Value::as_f64)
        .ok_or(PrestressSetupError::MissingKn)?;
    let forces = prestress::reference_forces(assembly, network, source, kn)
        .map_err(PrestressSetupError::Forces)?;
    Ok((forces.into_iter().map(|f| f / kn).collect(), lever))
}

/// One row: an estimator, its shell order, its basis, and the dimensionless moduli `· R̄ / kn`.
#[derive(Clone, Debug, Serialize)]
pub struct Estimate {
    /// `uniform-analytical`, `uniform`, `exact`, `exact-prestressed` or `laf`.
    pub method: Method,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub m: Option<usize>,
    /// `stress` (Eq. 4) or `energy` (Eq. 15).
    pub basis: Basis,
    pub k: f64,
    pub g: f64,
    pub k_iso: f64,
    pub g_iso: f64,
    /// Relative deviation of `k` and `g` from the exact values (absent without the exact solve).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dev_k: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dev_g: Option<f64>,
    pub seconds: f64,
    /// Dimensionless Mandel stiffness `M · R̄ / kn` (absent for the analytical form).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stiffness: Option<[[f64; 6]; 6]>,
    /// Why this row's numbers mean nothing, if they do not (`laf_warning`); tables mark such rows `!`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub warning: Option<String>,
}

/// Coordination below which a frozen network of a law is generically floppy (Maxwell count, periodic):
/// frictionless (kt = 0) spheres have 3 free dofs each and 1 constraint per contact, so `Z_iso = 6`;
/// with tangential stiffness, 6 dofs and 3 constraints, so `Z_iso = 4`. Disks: 2 dofs and 1 constraint
/// (`Z_iso = 4`) at kt = 0, else 3 dofs and 2 constraints (`Z_iso = 3`).
pub fn isostatic_coordination(dimension: Dimension, kt_kn: f64) -> f64 {
    match (dimension, kt_kn == 0.0) {
        (Dimension::Three, true) => 6.0,
        (Dimension::Three, false) => 4.0,
        (Dimension::Two, true) => 4.0,
        (Dimension::Two, false) => 3.0,
    }
}

/// A warning for the LAF rows of a floppy network (Z below `isostatic_coordination`): the exact moduli
/// vanish, but the shells, each pinned by its outer particles, are rigid with nearly singular matrices,
/// and their moduli are meaningless (measured: thousands of times the uniform ones at kt = 0, Z = 4.5).
pub fn laf_warning(network: &Network, kt_kn: f64) -> Option<String> {
    let z = network.coordination();
    let z_iso = isostatic_coordination(network.dimension, kt_kn);
    (z < z_iso).then(|| {
        format!(
            "meaningless: Z = {z:.3} < {z_iso} (isostatic at kt/kn = {kt_kn}): the network is floppy, its exact moduli vanish, and its LAF shells are nearly singular"
        )
    })
}

/// How the exact solve went.
#[derive(Clone, Debug, Serialize)]
pub struct ExactReport {
    pub residual: f64,
    pub iterations: usize,
    pub zero_block_modes: usize,
    /// Lanczos estimate of the preconditioned condition number (CG solves only).
    pub condition_estimate: Option<f64>,
    pub seconds: f64,
    /// The solver used; absent for block-Jacobi CG (the only solver before `--solver`), so that the JSON
    /// of a CG solve is what it always was.
    #[serde(skip_serializing_if = "is_cg")]
    pub solver: Solver,
    /// CG's preconditioner; absent for block-Jacobi (and the direct solve), so that the JSON of a
    /// block-Jacobi CG solve is what it always was.
    #[serde(skip_serializing_if = "is_block_jacobi")]
    pub preconditioner: Option<PreconditionerKind>,
}

fn is_block_jacobi(kind: &Option<PreconditionerKind>) -> bool {
    matches!(kind, None | Some(PreconditionerKind::BlockJacobi))
}

fn is_cg(solver: &Solver) -> bool {
    *solver == Solver::Cg
}

/// All estimates at one stiffness ratio.
#[derive(Clone, Debug, Serialize)]
pub struct Prediction {
    /// Given only for 2D (3D outputs predate it); 2D moduli are `· 1/kn`, not `· R̄/kn`.
    #[serde(skip_serializing_if = "Dimension::is_three")]
    pub dimension: Dimension,
    pub kt_kn: f64,
    pub estimates: Vec<Estimate>,
    pub shells: Vec<ShellStats>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub exact: Option<ExactReport>,
}

impl Prediction {
    /// The row of a method, shell order and basis.
    pub fn get(&self, method: Method, m: Option<usize>, basis: Basis) -> Option<&Estimate> {
        self.estimates
            .iter()
            .find(|e| e.method == method && e.m == m && e.basis == basis)
    }
}

/// The stress- and energy-based rows of one estimator's stiffness pair (dimensionless by `factor`), with
/// the moduli of `dimension` (`Moduli::from_stiffness_in`).
pub fn rows(
    method: Method,
    m: Option<usize>,
    pair: &StiffnessPair,
    (factor, dimension): (f64, Dimension),
    seconds: f64,
) -> [Estimate; 2] {
    let scale = (factor, dimension);
    [
        row(method, m, Basis::Stress, &pair.stress, scale, seconds),
        row(method, m, Basis::Energy, &pair.energy, scale, seconds),
    ]
}

/// One row from one Mandel stiffness, made dimensionless by `factor`.
fn row(
    method: Method,
    m: Option<usize>,
    basis: Basis,
    stiffness: &Matrix6<f64>,
    (factor, dimension): (f64, Dimension),
    seconds: f64,
) -> Estimate {
    let scaled = stiffness * factor;
    let moduli = Moduli::from_stiffness_in(&scaled, dimension);
    Estimate {
        method,
        m,
        basis,
        k: moduli.k,
        g: moduli.g,
        k_iso: moduli.k_iso,
        g_iso: moduli.g_iso,
        dev_k: None,
        dev_g: None,
        seconds,
        stiffness: Some(std::array::from_fn(|i| {
            std::array::from_fn(|j| scaled[(i, j)])
        })),
        warning: None,
    }
}

/// Runs the estimators that `options` asks for on a network.
pub fn predict(network: &Network, options: &PredictOptions) -> Result<Prediction, PredictError> {
    predict_with_progress(network, options, &Silent)
}

/// [`predict`], reporting the progress of the LAF shells to `progress`.
pub fn predict_with_progress(
    network: &Network,
    options: &PredictOptions,
    progress: &dyn Progress,
) -> Result<Prediction, PredictError> {
    run(network, options, progress, false).map(|(p, _)| p)
}

/// The fluctuation fields behind a prediction's rows, with the contact elements they were computed on.
#[derive(Clone, Debug)]
pub struct EstimatedFields {
    pub elements: Vec<ContactElement>,
    /// The exact field (Eq. 22), when it was solved.
    pub exact: Option<Field>,
    /// The local adjustment field of each shell order, in the order of `PredictOptions::shells`.
    pub laf: Vec<(usize, Field)>,
}

/// [`predict_with_progress`], also returning the fields (for export and the report's fluctuations).
pub fn predict_with_fields(
    network: &Network,
    options: &PredictOptions,
    progress: &dyn Progress,
) -> Result<(Prediction, EstimatedFields), PredictError> {
    run(network, options, progress, true)
        .map(|(p, fields)| (p, fields.expect("fields are kept when asked")))
}

fn run(
    network: &Network,
    options: &PredictOptions,
    progress: &dyn Progress,
    keep: bool,
) -> Result<(Prediction, Option<EstimatedFields>), PredictError> {
    if network.is_empty() {
        return Err(PredictError::EmptyNetwork);
    }
    if !(options.kt_kn.is_finite() && options.kt_kn >= 0.0) {
        return Err(PredictError::BadStiffnessRatio(options.kt_kn));
    }
    if !(options.kn.is_finite() && options.kn > 0.0) {
        return Err(PredictError::BadNormalStiffness(options.kn));
    }
    if let Some(&m) = options.shells.iter().find(|&&m| m == 0) {
        return Err(PredictError::BadShellOrder(m));
    }
    if !options.convention.is_symmetric() && !options.shells.is_empty() {
        return Err(PredictError::AsymmetricShells(options.convention));
    }
    let law = ContactLaw {
        kn: options.kn,
        kt: options.kt_kn * options.kn,
    };
    let factor = (network.dimensionless(options.kn), network.dimension);
    let elements = contact::elements_with(network, &law, options.convention);
    let mut estimates = Vec::new();

    let start = Instant::now();
    let analytical = uniform::analytical(network, options.kt_kn);
    let seconds = start.elapsed().as_secs_f64();
    for basis in Basis::BOTH {
        estimates.push(Estimate {
            method: Method::UniformAnalytical,
            m: None,
            basis,
            k: analytical.k,
            g: analytical.g,
            k_iso: analytical.k_iso,
            g_iso: analytical.g_iso,
            dev_k: None,
            dev_g: None,
            seconds,
            stiffness: None,
            warning: None,
        });
    }

    let start = Instant::now();
    let pair = field::evaluate(&elements, None, network.volume);
    estimates.extend(rows(
        Method::Uniform,
        None,
        &pair,
        factor,
        start.elapsed().as_secs_f64(),
    ));

    let cancelled = || {
        options
            .cancel
            .as_ref()
            .is_some_and(|c| c.load(std::sync::atomic::Ordering::Relaxed))
    };
    let mut exact_report = None;
    let mut exact_field = None;
    let mut laf_fields = Vec::new();
    if options.exact {
        if cancelled() {
            return Err(PredictError::Cancelled);
        }
        let start = Instant::now();
        let solution = exact::solve(network, &elements, &options.exact_options)?;
        let pair = field::evaluate(&elements, Some(&solution.field), network.volume);
        let seconds = start.elapsed().as_secs_f64();
        estimates.extend(rows(Method::Exact, None, &pair, factor, seconds));
        if keep {
            exact_field = Some(solution.field);
        }
        exact_report = Some(ExactReport {
            residual: solution.residual,
            iterations: solution.iterations,
            zero_block_modes: solution.zero_block_modes,
            condition_estimate: solution.condition_estimate,
            seconds,
            solver: solution.solver,
            preconditioner: solution.preconditioner,
        });
    }

    if let Some((forces, lever)) = &options.prestress {
        if network.dimension == Dimension::Two {
            return Err(PredictError::PlanarUnsupported(
                "the prestressed solve (--prestress)",
            ));
        }
        let start = Instant::now();
        // Forces are given per unit kn; the solve takes them in the units of `law`.
        let scaled: Vec<_> = forces.iter().map(|f| f * law.kn).collect();
        let s = crate::estimate::prestress::solve_with(
            network,
            &scaled,
            &law,
            *lever,
            options.prestress_kinematics,
            &options.exact_options,
        )?;
        let seconds = start.elapsed().as_secs_f64();
        estimates.push(row(
            Method::ExactPrestressed,
            None,
            Basis::Stress,
            &s.stiffness,
            factor,
            seconds,
        ));
    }

    let mut shells = Vec::new();
    let warning = laf_warning(network, options.kt_kn);
    for &m in &options.shells {
        if cancelled() {
            return Err(PredictError::Cancelled);
        }
        let start = Instant::now();
        let solution = match &options.cancel {
            Some(cancel) => {
                laf::solve_cancellable(network, &elements, &law, m, options.par, progress, cancel)
                    .ok_or(PredictError::Cancelled)?
            }
            None => laf::solve(network, &elements, &law, m, options.par, progress),
        };
        let pair = field::evaluate(&elements, Some(&solution.field), network.volume);
        let mut laf = rows(
            Method::Laf,
            Some(m),
            &pair,
            factor,
            start.elapsed().as_secs_f64(),
        );
        let above = above_uniform(&estimates, &laf[1]);
        for e in &mut laf {
            e.warning.clone_from(&warning);
        }
        // Only the energy row: its field may still give a fair stress-based estimate (measured: m = 3
        // stress-based G within 2 % of exact on jammed-z4.5-500 at kt/kn = 0.8, energy-based above Voigt).
        if laf[1].warning.is_none() {
            laf[1].warning = above;
        }
        estimates.extend(laf);
        shells.push(solution.stats);
        if keep {
            laf_fields.push((m, solution.field));
        }
    }

    let find = |method: Method| {
        estimates
            .iter()
            .find(|e| e.method == method && e.basis == Basis::Stress)
            .map(|e| (e.k, e.g))
    };
    if let (Some(exact), Some(uniform)) = (find(Method::Exact), find(Method::Uniform)) {
        // A floppy network (below isostaticity at small kt) has exact moduli that are zero up to the
        // solve's error: a deviation relative to them means nothing, so none is given.
        let relative = |value: f64, reference: f64, scale: f64| {
            (reference.abs() > 1e-9 * scale.abs()).then(|| value / reference - 1.0)
        };
        for e in &mut estimates {
            e.dev_k = relative(e.k, exact.0, uniform.0);
            e.dev_g = relative(e.g, exact.1, uniform.1);
        }
    }
    let prediction = Prediction {
        dimension: network.dimension,
        kt_kn: options.kt_kn,
        estimates,
        shells,
        exact: exact_report,
    };
    let fields = keep.then_some(EstimatedFields {
        elements,
        exact: exact_field,
        laf: laf_fields,
    });
    Ok((prediction, fields))
}

/// A warning if an energy-based LAF row exceeds the uniform-strain (Voigt) bound on K or G: the exact
/// modulus never does (U' = 0 is admissible), so the LAF field is then worse than no fluctuation at all,
/// the mark of nearly singular shells (measured: 2,600 × exact at kt/kn = 1e-3 on jammed-z4.5-500).
fn above_uniform(estimates: &[Estimate], energy: &Estimate) -> Option<String> {
    let uniform = estimates
        .iter()
        .find(|e| e.method == Method::Uniform && e.basis == Basis::Energy)?;
    // 1e-9 relative: rounding of two sums over the same contacts, far below any genuine excess.
    let above = |laf: f64, bound: f64| laf > bound * (1.0 + 1e-9);
    (above(energy.k, uniform.k) || above(energy.g, uniform.g)).then(|| {
        format!(
            "the energy-based LAF (K {:.4e}, G {:.4e}) exceeds the uniform-strain bound (K {:.4e}, G {:.4e}): no better than no fluctuation (nearly singular shells)",
            energy.k, energy.g, uniform.k, uniform.g
        )
    })
}

/// A relative deviation in percent to 0.001 with its sign, `-` when absent. A deviation below the printed
/// precision is rounding noise: it prints as `+0.000`, since its sign would only flicker with the kernels.
pub fn deviation_percent(d: Option<f64>) -> String {
    d.map_or("-".to_string(), |d| {
        let percent = 100.0 * d;
        format!("{:+.3}", if percent.abs() < 5e-4 { 0.0 } else { percent })
    })
}

/// The human table of a prediction; `with_time` off gives a reproducible table (for snapshots).
pub fn table(prediction: &Prediction, with_time: bool) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "kt/kn = {}", prediction.kt_kn);
    let (k, g) = prediction.dimension.moduli_labels();
    let _ = write!(
        out,
        "{:<20} {:>2} {:<6} {:>10} {:>10} {:>10} {:>10} {:>9} {:>9}",
        "estimator", "m", "basis", k, g, "K_iso", "G_iso", "dK %", "dG %"
    );
    if with_time {
        let _ = write!(out, " {:>9}", "seconds");
    }
    out.push('\n');
    let pct = deviation_percent;
    for e in &prediction.estimates {
        let _ = write!(
            out,
            // A flagged row keeps its numbers (they are data), marked `!` and explained below the table.
            "{:<20} {:>2} {:<6}{}{:>10.6} {:>10.6} {:>10.6} {:>10.6} {:>9} {:>9}",
            e.method,
            e.m.map_or("-".to_string(), |m| m.to_string()),
            e.basis,
            if e.warning.is_some() { '!' } else { ' ' },
            e.k,
            e.g,
            e.k_iso,
            e.g_iso,
            pct(e.dev_k),
            pct(e.dev_g)
        );
        if with_time {
            let _ = write!(out, " {:>9.3}", e.seconds);
        }
        out.push('\n');
    }
    let mut warned = std::collections::BTreeSet::new();
    for e in &prediction.estimates {
        if let Some(w) = &e.warning
            && warned.insert((e.method, w))
        {
            let _ = writeln!(out, "! {}: {w}", e.method);
        }
    }
    // Iterations and residual digits are solver details, not results: only the timed table shows them.
    if let Some(x) = prediction.exact.as_ref().filter(|_| with_time) {
        let _ = writeln!(
            out,
            "exact: relative residual {:.2e} after {} {} iterations, {} zero block modes, condition ≈ {}",
            x.residual,
            x.iterations,
            match (x.solver, x.preconditioner) {
                (Solver::Direct, _) => "direct (Cholesky refinement)",
                (_, Some(PreconditionerKind::TwoLevel)) => "two-level CG",
                _ => "CG",
            },
            x.zero_block_modes,
            x.condition_estimate.map_or("-".to_string(), |c| format!(
                "{c:.2e} (preconditioned, Lanczos)"
            ))
        );
    }
    if !prediction.shells.is_empty() {
        let _ = write!(
            out,
            "{:>2} {:>10} {:>6} {:>6} {:>9} {:>10} {:>9}",
            "m", "inner mean", "min", "max", "singular", "zero modes", "cond ≥"
        );
        if with_time {
            let _ = write!(out, " {:>9}", "seconds");
        }
        out.push('\n');
        for s in &prediction.shells {
            let _ = write!(
                out,
                "{:>2} {:>10.2} {:>6} {:>6} {:>9} {:>10} {:>9.1e}",
                s.m,
                s.inner_mean,
                s.inner_min,
                s.inner_max,
                s.singular_shells,
                s.zero_modes,
                s.condition_max
            );
            if with_time {
                let _ = write!(out, " {:>9.3}", s.seconds);
            }
            out.push('\n');
        }
    }
    out
}

/// The `assembly` part of the JSON output.
#[derive(Clone, Debug, Serialize)]
pub struct AssemblySummary {
    pub particles: usize,
    pub rattlers: usize,
    pub contacts: usize,
    pub network_contacts: usize,
    pub z: f64,
    pub solid_fraction_all: f64,
    pub solid_fraction_network: f64,
}

impl From<&Statistics> for AssemblySummary {
    fn from(s: &Statistics) -> Self {
        Self {
            particles: s.particles,
            rattlers: s.rattlers,
            contacts: s.contacts,
            network_contacts: s.network_contacts,
            z: s.z,
            solid_fraction_all: s.solid_fraction_all,
            solid_fraction_network: s.solid_fraction_network,
        }
    }
}

/// The document `predict --json` prints (README, "predict --json"), and `merge --json` too: the
/// assembly summary (not for `merge`), then one prediction's fields at the top level, or with several
/// stiffness ratios a `predictions` array.
#[derive(Clone, Debug, Serialize)]
pub struct PredictDocument<'a> {
    #[serde(skip_serializing_if = "Option::is_none")]
    pub assembly: Option<AssemblySummary>,
    #[serde(flatten)]
    pub body: PredictBody<'a>,
}

/// The predictions of a [`PredictDocument`].
#[derive(Clone, Debug, Serialize)]
#[serde(untagged)]
pub enum PredictBody<'a> {
    /// One stiffness ratio; `exact` is `null` without the exact solve, and absent from `merge`.
    One {
        kt_kn: f64,
        estimates: &'a [Estimate],
        shells: &'a [ShellStats],
        #[serde(skip_serializing_if = "Option::is_none")]
        exact: Option<Option<&'a ExactReport>>,
    },
    /// Several stiffness ratios, each a whole [`Prediction`].
    Many { predictions: &'a [Prediction] },
}

impl<'a> PredictDocument<'a> {
    /// What `predict --json` prints for the predictions of one assembly.
    pub fn predict(assembly: AssemblySummary, predictions: &'a [Prediction]) -> Self {
        let body = match predictions {
            [p] => PredictBody::One {
                kt_kn: p.kt_kn,
                estimates: &p.estimates,
                shells: &p.shells,
                exact: Some(p.exact.as_ref()),
            },
            _ => PredictBody::Many { predictions },
        };
        Self {
            assembly: Some(assembly),
            body,
        }
    }

    /// What `merge --json` prints: the merged LAF rows and shells (no assembly summary, no exact solve).
    pub fn merge(prediction: &'a Prediction) -> Self {
        Self {
            assembly: None,
            body: PredictBody::One {
                kt_kn: prediction.kt_kn,
                estimates: &prediction.estimates,
                shells: &prediction.shells,
                exact: None,
            },
        }
    }
}
