//! Scenes: what a report computes, declared in a TOML file and checked before any work.
//!
//! A scene names its assemblies, the runs (assemblies × kt/kn × estimators × shell orders × truths) and
//! the figures. The plan is exactly the union of the runs: nothing else is computed, and every name a
//! run or a figure uses must be declared, or the scene is refused with the line that names it.

use std::collections::BTreeSet;
use std::ops::Range;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use toml::Spanned;

/// The scene bundled into the binary (`scenes/default.toml`), whose paths are relative to `scenes/`.
pub const DEFAULT_SCENE: &str = include_str!("../../scenes/default.toml");

/// Why a scene was refused: the file, the line, what is wrong.
#[derive(Debug, thiserror::Error)]
#[error("{path}:{line}: {message}")]
pub struct SceneError {
    pub path: PathBuf,
    pub line: usize,
    pub message: String,
}

/// An estimator a run can ask for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Deserialize, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Estimator {
    /// Uniform strain, discrete and analytical (Eq. 29).
    Uniform,
    /// The exact global solution (paper's convention).
    Exact,
    /// The local adjustment field, for each of the run's shell orders.
    Laf,
}

/// A truth the estimators are measured against.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Deserialize, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Truth {
    /// The exact global solution of the paper's linear problem.
    Exact,
    /// A YADE probe with frozen contacts (its default `avoidGranularRatcheting`).
    YadeFrozen,
    /// A YADE frozen probe without `avoidGranularRatcheting` (mid-overlap arms).
    YadeNoAgr,
    /// A YADE probe from the prestressed state.
    YadePrestressed,
    /// A YADE probe from the prestressed state without `avoidGranularRatcheting`.
    YadePrestressedNoAgr,
    /// A LIGGGHTS probe (always prestressed, on its own relaxed reference network).
    Liggghts,
}

impl Truth {
    /// The name used in scenes and tables.
    pub fn name(self) -> &'static str {
        match self {
            Truth::Exact => "exact",
            Truth::YadeFrozen => "yade-frozen",
            Truth::YadeNoAgr => "yade-no-agr",
            Truth::YadePrestressed => "yade-prestressed",
            Truth::YadePrestressedNoAgr => "yade-prestressed-no-agr",
            Truth::Liggghts => "liggghts",
        }
    }

    /// The DEM engine that measures this truth, if any.
    pub fn engine(self) -> Option<crate::dem::EngineKind> {
        use crate::dem::EngineKind;
        match self {
            Truth::Exact => None,
            Truth::YadeFrozen
            | Truth::YadeNoAgr
            | Truth::YadePrestressed
            | Truth::YadePrestressedNoAgr => Some(EngineKind::Yade),
            Truth::Liggghts => Some(EngineKind::Liggghts),
        }
    }
}

/// Where DEM truths come from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum DemPolicy {
    /// Only recorded results (the probe cache beside each assembly); a missing one refuses the scene.
    Recorded,
    /// Recorded where present, a live run where not (the engine must then be installed).
    #[default]
    Auto,
    /// Every DEM truth measured afresh now, on a private copy of the assembly (the recorded results
    /// beside it are left as they are); the engines must be installed.
    Live,
}

/// How an assembly that does not exist yet is made.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct GenerateSpec {
    /// Only `yade` generates packings.
    pub engine: GenerateEngine,
    pub particles: usize,
    /// `p R̄ / kn`.
    pub pressure: f64,
    #[serde(default = "default_friction")]
    pub friction: f64,
    #[serde(default = "default_kt_kn")]
    pub kt_kn: f64,
    #[serde(default = "default_seed")]
    pub seed: u64,
    #[serde(default = "default_kn")]
    pub kn: f64,
    #[serde(default = "default_max_seconds")]
    pub max_seconds: f64,
}

/// How the report makes a missing assembly with `synth --kind jammed` (FIRE, deterministic in these
/// fields): the genuine packings of a scale scene.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SynthSpec {
    pub particles: usize,
    /// Solid fraction of the cell.
    pub phi: f64,
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// Stop when the largest net force is below this fraction of the mean overlap force.
    pub force_tolerance: f64,
    pub max_steps: usize,
    /// Thin the contacts at random to this coordination (a network, not a packing).
    #[serde(default)]
    pub thin_z: Option<f64>,
}

impl SynthSpec {
    /// The library's parameters (bidisperse radii, as `synth --kind jammed` without `--radius-ratio`).
    pub fn params(&self) -> crate::model::synth::JammedParams {
        crate::model::synth::JammedParams {
            particles: self.particles,
            sizes: crate::model::synth::Sizes::Bidisperse,
            solid_fraction: self.phi,
            seed: self.seed,
            force_tolerance: self.force_tolerance,
            max_steps: self.max_steps,
        }
    }

    /// The `synth` command that writes the same assembly into `out`.
    pub fn command(&self, out: &Path) -> String {
        let mut c = format!(
            "lafield-validate synth --kind jammed --particles {} --phi {} --seed {} --force-tolerance {:e} \
             --max-steps {}",
            self.particles, self.phi, self.seed, self.force_tolerance, self.max_steps
        );
        if let Some(z) = self.thin_z {
            c.push_str(&format!(" --thin-z {z}"));
        }
        c + &format!(" --out {}", out.display())
    }
}

/// The engine that can generate packings.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum GenerateEngine {
    Yade,
}

fn default_friction() -> f64 {
    0.3
}
fn default_kt_kn() -> f64 {
    0.8
}
fn default_seed() -> u64 {
    1
}
fn default_kn() -> f64 {
    1e5
}
fn default_max_seconds() -> f64 {
    7200.0
}

/// Probe parameters for live DEM runs (the recorded ones carry their own).
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ProbeSettings {
    #[serde(default = "default_yade_strain")]
    pub yade_strain: f64,
    #[serde(default = "default_liggghts_strain")]
    pub liggghts_strain: f64,
    #[serde(default = "default_yade_tolerance")]
    pub yade_tolerance: f64,
    #[serde(default = "default_liggghts_tolerance")]
    pub liggghts_tolerance: f64,
}

impl Default for ProbeSettings {
    fn default() -> Self {
        Self {
            yade_strain: default_yade_strain(),
            liggghts_strain: default_liggghts_strain(),
            yade_tolerance: default_yade_tolerance(),
            liggghts_tolerance: default_liggghts_tolerance(),
        }
    }
}

fn default_yade_strain() -> f64 {
    1e-6
}
fn default_liggghts_strain() -> f64 {
    2e-8
}
fn default_yade_tolerance() -> f64 {
    1e-8
}
fn default_liggghts_tolerance() -> f64 {
    1e-11
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawScene {
    title: Option<String>,
    #[serde(default)]
    dem: DemPolicy,
    #[serde(rename = "assembly", default)]
    assemblies: Vec<RawAssembly>,
    #[serde(rename = "run", default)]
    runs: Vec<Spanned<RawRun>>,
    #[serde(default)]
    probe: ProbeSettings,
    #[serde(default)]
    figures: RawFigures,
    /// Solver of the exact jobs (`--solver` of predict).
    #[serde(default)]
    solver: crate::estimate::exact::Solver,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawAssembly {
    name: Spanned<String>,
    path: Spanned<String>,
    generate: Option<GenerateSpec>,
    /// Made by `synth` when missing (instead of YADE's `generate`).
    synth: Option<SynthSpec>,
    /// Largest gap a listed contact may show (`--max-gap`); default: detected from the file's digits.
    max_gap: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRun {
    assemblies: Vec<Spanned<String>>,
    kt_kn: Spanned<Vec<f64>>,
    shells: Option<Spanned<Vec<usize>>>,
    estimators: Spanned<Vec<Estimator>>,
    #[serde(default)]
    truths: Vec<Truth>,
}

#[derive(Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFigures {
    shell_size: Option<Spanned<AtAssembly>>,
    coordination: Option<Spanned<AtRatio>>,
    stiffness_ratio: Option<Spanned<OfAssembly>>,
    speed_accuracy: Option<Spanned<SpeedFigure>>,
    speed_scale: Option<Spanned<ScaleFigure>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct AtAssembly {
    assembly: Spanned<String>,
    kt_kn: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct AtRatio {
    kt_kn: f64,
    /// Which assemblies to draw (default: every one with the truth at kt/kn).
    #[serde(default)]
    assemblies: Vec<Spanned<String>>,
    #[serde(default = "default_truth")]
    truth: Truth,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct OfAssembly {
    assembly: Spanned<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SpeedFigure {
    assembly: Spanned<String>,
    kt_kn: f64,
    #[serde(default = "default_truth")]
    truth: Truth,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ScaleFigure {
    /// The assemblies over N (drawn in order of their network size).
    assemblies: Vec<Spanned<String>>,
    kt_kn: f64,
}

fn default_truth() -> Truth {
    Truth::Exact
}

/// One declared assembly.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneAssembly {
    pub name: String,
    /// Resolved against the scene file's directory.
    pub path: PathBuf,
    pub generate: Option<GenerateSpec>,
    /// Made by `synth` when missing.
    pub synth: Option<SynthSpec>,
    /// `--max-gap` of this assembly's reader (`io::assembly::MaxGap`); `None`: detected.
    pub max_gap: Option<f64>,
}

/// One computation: an estimator (a shell order for LAF) on an assembly at one stiffness ratio.
/// Serialised (results, cache entries and keys) as its label: `uniform`, `exact`, `laf-m3`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum JobKind {
    Uniform,
    Exact,
    Laf(usize),
}

impl JobKind {
    /// Short name: `uniform`, `exact`, `laf-m3`.
    pub fn label(self) -> String {
        self.to_string()
    }
}

impl std::fmt::Display for JobKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        use crate::estimate::method::Method;
        match self {
            JobKind::Uniform => f.pad(Method::Uniform.name()),
            JobKind::Exact => f.pad(Method::Exact.name()),
            JobKind::Laf(m) => f.pad(&format!("{}-m{m}", Method::Laf)),
        }
    }
}

impl std::str::FromStr for JobKind {
    type Err = String;
    fn from_str(text: &str) -> Result<Self, String> {
        match text {
            "uniform" => Ok(JobKind::Uniform),
            "exact" => Ok(JobKind::Exact),
            _ => text
                .strip_prefix("laf-m")
                .and_then(|m| m.parse().ok())
                .map(JobKind::Laf)
                .ok_or_else(|| format!("`{text}` is not a job (uniform, exact, laf-mM)")),
        }
    }
}

impl Serialize for JobKind {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.collect_str(self)
    }
}

impl<'de> Deserialize<'de> for JobKind {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let text = String::deserialize(deserializer)?;
        text.parse().map_err(serde::de::Error::custom)
    }
}

/// A computation of the plan, keyed by assembly index and kt/kn.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Job {
    pub assembly: usize,
    pub kt_kn: f64,
    pub kind: JobKind,
}

/// A truth the plan needs at one assembly and kt/kn.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct TruthJob {
    pub assembly: usize,
    pub kt_kn: f64,
    pub truth: Truth,
}

/// The figures a scene declares, with the names resolved.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Figures {
    /// Fig. 3: moduli against m, for (assembly, kt/kn).
    pub shell_size: Option<(usize, f64)>,
    /// Fig. 4: deviations against Z at kt/kn, from a truth, over these assemblies.
    pub coordination: Option<(f64, Truth, Vec<usize>)>,
    /// Fig. 5: moduli against kt/kn, for an assembly.
    pub stiffness_ratio: Option<usize>,
    /// Speed–accuracy: deviation against wall time, for (assembly, kt/kn), from a truth.
    pub speed_accuracy: Option<(usize, f64, Truth)>,
    /// Cost over N: wall time of exact and LAF against the network size, at kt/kn, over these assemblies.
    pub speed_scale: Option<(f64, Vec<usize>)>,
}

/// A checked scene and its plan.
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    pub title: String,
    /// The file it was read from (`<bundled default>` for the built-in one).
    pub source: PathBuf,
    /// The scene's text, for the report's reproduction section.
    pub text: String,
    pub dem: DemPolicy,
    pub assemblies: Vec<SceneAssembly>,
    pub probe: ProbeSettings,
    /// Every computation, deduplicated and in a fixed order (assembly, kt/kn, estimator).
    pub jobs: Vec<Job>,
    /// Every truth a run declares (the exact truth is also a job).
    pub truths: Vec<TruthJob>,
    pub figures: Figures,
    /// Solver of the exact jobs.
    pub solver: crate::estimate::exact::Solver,
}

fn line_of(text: &str, offset: usize) -> usize {
    1 + text.as_bytes()[..offset.min(text.len())]
        .iter()
        .filter(|&&b| b == b'\n')
        .count()
}

impl Scene {
    /// Reads and checks a scene file; relative paths are resolved against its directory.
    pub fn read(path: &Path) -> Result<Self, SceneError> {
        let text = std::fs::read_to_string(path).map_err(|e| SceneError {
            path: path.to_path_buf(),
            line: 0,
            message: format!("cannot read the scene: {e}"),
        })?;
        let base = path.parent().unwrap_or(Path::new("."));
        Self::parse(&text, path, base)
    }

    /// The bundled default scene, with its paths resolved against `scenes/` under `root`.
    pub fn bundled_default(root: &Path) -> Result<Self, SceneError> {
        Self::parse(
            DEFAULT_SCENE,
            Path::new("<bundled scenes/default.toml>"),
            &root.join("scenes"),
        )
    }

    /// Parses and checks a scene's text; `source` names it in errors, `base` resolves its paths.
    ///
    /// The steps, in the order their errors are reported: the TOML, the assemblies, the runs into the plan
    /// (jobs and truths), the figures against the plan, the probe settings.
    pub fn parse(text: &str, source: &Path, base: &Path) -> Result<Self, SceneError> {
        let p = Parser { text, source };
        let raw: RawScene =
            toml::from_str(text).map_err(|e| p.err(e.span(), e.message().trim().to_string()))?;
        let assemblies = p.assemblies(&raw.assemblies, base)?;
        let (jobs, truths) = p.plan(&raw.runs, &assemblies)?;
        let figures = p.figures(&raw.figures, &assemblies, &jobs, &truths)?;
        if raw.probe.yade_strain <= 0.0 || raw.probe.liggghts_strain <= 0.0 {
            return Err(p.err(None, "[probe] strains must be positive".into()));
        }
        Ok(Scene {
            title: raw.title.unwrap_or_else(|| "lafield report".into()),
            source: source.to_path_buf(),
            text: text.to_string(),
            dem: raw.dem,
            assemblies,
            probe: raw.probe,
            jobs,
            truths,
            figures,
            solver: raw.solver,
        })
    }

    /// The distinct kt/kn values the plan uses on an assembly, ascending.
    pub fn ratios(&self, assembly: usize) -> Vec<f64> {
        let mut k: Vec<f64> = self
            .jobs
            .iter()
            .filter(|j| j.assembly == assembly)
            .map(|j| j.kt_kn)
            .collect();
        k.sort_by(f64::total_cmp);
        k.dedup();
        k
    }

    /// The truths declared for an assembly at kt/kn, in a fixed order.
    pub fn truths_at(&self, assembly: usize, kt_kn: f64) -> Vec<Truth> {
        self.truths
            .iter()
            .filter(|t| t.assembly == assembly && t.kt_kn == kt_kn)
            .map(|t| t.truth)
            .collect()
    }
}

/// The steps of [`Scene::parse`], each refusing what it checks with the line of the scene's text.
struct Parser<'a> {
    text: &'a str,
    source: &'a Path,
}

impl Parser<'_> {
    /// An error at the line of `span` (line 0: the whole scene).
    fn err(&self, span: Option<Range<usize>>, message: String) -> SceneError {
        SceneError {
            path: self.source.to_path_buf(),
            line: span.map_or(0, |s| line_of(self.text, s.start)),
            message,
        }
    }

    /// The declared assemblies: unique names, each an assembly directory or generated.
    fn assemblies(
        &self,
        raw: &[RawAssembly],
        base: &Path,
    ) -> Result<Vec<SceneAssembly>, SceneError> {
        if raw.is_empty() {
            return Err(self.err(None, "the scene declares no [[assembly]]".into()));
        }
        let mut assemblies: Vec<SceneAssembly> = Vec::new();
        for a in raw {
            if assemblies.iter().any(|b| b.name == *a.name.get_ref()) {
                return Err(self.err(
                    Some(a.name.span()),
                    format!("assembly `{}` is declared twice", a.name.get_ref()),
                ));
            }
            let path = base.join(a.path.get_ref());
            let exists = path.join("meta.json").is_file();
            if !exists && a.generate.is_none() && a.synth.is_none() {
                return Err(self.err(
                    Some(a.path.span()),
                    format!(
                        "assembly `{}`: {} is not an assembly directory (no meta.json) and no \
                         `generate` or `synth` is given",
                        a.name.get_ref(),
                        path.display()
                    ),
                ));
            }
            if a.generate.is_some() && a.synth.is_some() {
                return Err(self.err(
                    Some(a.path.span()),
                    format!(
                        "assembly `{}`: give `generate` (YADE) or `synth`, not both",
                        a.name.get_ref()
                    ),
                ));
            }
            if let Some(g) = &a.synth
                && !(g.particles >= 2
                    && g.phi > 0.0
                    && g.phi < 1.0
                    && g.force_tolerance > 0.0
                    && g.thin_z.is_none_or(|z| z > 0.0))
            {
                return Err(self.err(
                    Some(a.path.span()),
                    format!(
                        "assembly `{}`: synth needs particles ≥ 2, 0 < phi < 1, force_tolerance > 0 \
                         and thin_z > 0",
                        a.name.get_ref()
                    ),
                ));
            }
            if let Some(g) = &a.generate
                && !(g.pressure > 0.0 && g.pressure < 0.1 && g.particles >= 4)
            {
                return Err(self.err(
                    Some(a.path.span()),
                    format!(
                        "assembly `{}`: generate needs particles ≥ 4 and 0 < pressure < 0.1",
                        a.name.get_ref()
                    ),
                ));
            }
            assemblies.push(SceneAssembly {
                name: a.name.get_ref().clone(),
                path,
                generate: a.generate.clone(),
                synth: a.synth.clone(),
                max_gap: a.max_gap,
            });
        }
        Ok(assemblies)
    }

    /// The index of a declared assembly, or the error naming the declared ones.
    fn index(
        &self,
        assemblies: &[SceneAssembly],
        name: &Spanned<String>,
    ) -> Result<usize, SceneError> {
        assemblies
            .iter()
            .position(|a| a.name == *name.get_ref())
            .ok_or_else(|| {
                self.err(
                    Some(name.span()),
                    format!(
                        "unknown assembly `{}` (declared: {})",
                        name.get_ref(),
                        assemblies
                            .iter()
                            .map(|a| a.name.as_str())
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                )
            })
    }

    /// The plan: the union of the runs' jobs and truths, deduplicated, ordered by (assembly, kt/kn, kind).
    fn plan(
        &self,
        runs: &[Spanned<RawRun>],
        assemblies: &[SceneAssembly],
    ) -> Result<(Vec<Job>, Vec<TruthJob>), SceneError> {
        let mut jobs: BTreeSet<(usize, u64, JobKind)> = BTreeSet::new();
        let mut truths: BTreeSet<(usize, u64, Truth)> = BTreeSet::new();
        if runs.is_empty() {
            return Err(self.err(None, "the scene declares no [[run]]".into()));
        }
        for run in runs {
            let shells = self.check_run(run)?;
            let run = run.get_ref();
            for name in &run.assemblies {
                let a = self.index(assemblies, name)?;
                for &k in run.kt_kn.get_ref() {
                    let key = k.to_bits();
                    for e in run.estimators.get_ref() {
                        match e {
                            Estimator::Uniform => {
                                jobs.insert((a, key, JobKind::Uniform));
                            }
                            Estimator::Exact => {
                                jobs.insert((a, key, JobKind::Exact));
                            }
                            Estimator::Laf => {
                                for &m in shells {
                                    jobs.insert((a, key, JobKind::Laf(m)));
                                }
                            }
                        }
                    }
                    for &t in &run.truths {
                        self.check_planar_truth(&assemblies[a], t, &name.span())?;
                        truths.insert((a, key, t));
                        if t == Truth::Exact {
                            jobs.insert((a, key, JobKind::Exact));
                        }
                    }
                }
            }
        }
        // Sort by the value of kt/kn, not its bits (identical for the non-negative values allowed).
        let jobs: Vec<Job> = jobs
            .into_iter()
            .map(|(assembly, k, kind)| Job {
                assembly,
                kt_kn: f64::from_bits(k),
                kind,
            })
            .collect();
        let truths: Vec<TruthJob> = truths
            .into_iter()
            .map(|(assembly, k, truth)| TruthJob {
                assembly,
                kt_kn: f64::from_bits(k),
                truth,
            })
            .collect();
        Ok((jobs, truths))
    }

    /// A 2D assembly's truths are the exact solution and YADE's frozen probes: the prestressed probe and
    /// LIGGGHTS are 3D only (`dem::planar_supported`), refused here rather than after hours of other jobs.
    fn check_planar_truth(
        &self,
        assembly: &SceneAssembly,
        truth: Truth,
        span: &Range<usize>,
    ) -> Result<(), SceneError> {
        if !matches!(truth, Truth::YadePrestressed | Truth::Liggghts) {
            return Ok(());
        }
        let meta = std::fs::read_to_string(assembly.path.join("meta.json")).ok();
        let dimension = meta
            .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
            .and_then(|v| v.get("dimension").and_then(serde_json::Value::as_u64));
        if dimension != Some(2) {
            return Ok(());
        }
        Err(self.err(
            Some(span.clone()),
            format!(
                "assembly `{}` is 2D (\"dimension\": 2): truth `{}` is 3D only (2D truths: exact, yade-frozen, yade-no-agr)",
                assembly.name,
                truth.name()
            ),
        ))
    }

    /// One run's own checks (assemblies, kt/kn, shells against the estimators); its shell orders.
    fn check_run<'r>(&self, run: &'r Spanned<RawRun>) -> Result<&'r [usize], SceneError> {
        let span = run.span();
        let run = run.get_ref();
        if run.assemblies.is_empty() {
            return Err(self.err(Some(span), "a run with no assemblies".into()));
        }
        if let Some(&k) = run
            .kt_kn
            .get_ref()
            .iter()
            .find(|k| !(k.is_finite() && **k >= 0.0))
        {
            return Err(self.err(
                Some(run.kt_kn.span()),
                format!("kt_kn = {k}: must be finite and ≥ 0"),
            ));
        }
        if run.kt_kn.get_ref().is_empty() {
            return Err(self.err(Some(run.kt_kn.span()), "kt_kn is empty".into()));
        }
        let laf = run.estimators.get_ref().contains(&Estimator::Laf);
        let (shells, shells_span): (&[usize], _) = match &run.shells {
            Some(s) => (s.get_ref(), s.span()),
            None => (&[], span.clone()),
        };
        if laf && shells.is_empty() {
            return Err(self.err(
                Some(run.estimators.span()),
                "estimator `laf` needs `shells = [...]`".into(),
            ));
        }
        if !laf && !shells.is_empty() {
            return Err(self.err(
                Some(shells_span.clone()),
                "`shells` given but the run has no `laf` estimator".into(),
            ));
        }
        // The command line's rule (`--shells`), one definition for both.
        crate::estimate::shell_orders::ShellOrders::new(shells.to_vec())
            .map_err(|e| self.err(Some(shells_span), e.to_string()))?;
        Ok(shells)
    }

    /// The declared figures, each checked against the plan it draws from.
    fn figures(
        &self,
        raw: &RawFigures,
        assemblies: &[SceneAssembly],
        jobs: &[Job],
        truths: &[TruthJob],
    ) -> Result<Figures, SceneError> {
        let index = |name: &Spanned<String>| self.index(assemblies, name);
        let has_job = |a: usize, k: f64, f: &dyn Fn(JobKind) -> bool| {
            jobs.iter()
                .any(|j| j.assembly == a && j.kt_kn == k && f(j.kind))
        };
        let has_truth = |a: usize, k: f64, t: Truth| {
            truths
                .iter()
                .any(|j| j.assembly == a && j.kt_kn == k && j.truth == t)
        };
        let is_laf = |k: JobKind| matches!(k, JobKind::Laf(_));
        let mut figures = Figures::default();
        if let Some(f) = &raw.shell_size {
            let a = index(&f.get_ref().assembly)?;
            let k = f.get_ref().kt_kn;
            if !has_job(a, k, &is_laf) {
                return Err(self.err(
                    Some(f.span()),
                    format!(
                        "figure shell_size: no run computes laf on `{}` at kt/kn = {k}",
                        assemblies[a].name
                    ),
                ));
            }
            figures.shell_size = Some((a, k));
        }
        if let Some(f) = &raw.coordination {
            let (k, t) = (f.get_ref().kt_kn, f.get_ref().truth);
            let chosen: Vec<usize> = if f.get_ref().assemblies.is_empty() {
                (0..assemblies.len()).collect()
            } else {
                f.get_ref()
                    .assemblies
                    .iter()
                    .map(&index)
                    .collect::<Result<_, _>>()?
            };
            let chosen: Vec<usize> = chosen
                .into_iter()
                .filter(|&a| has_job(a, k, &is_laf) && has_truth(a, k, t))
                .collect();
            let n = chosen.len();
            if n < 2 {
                return Err(self.err(
                    Some(f.span()),
                    format!(
                        "figure coordination: needs laf and truth `{}` on at least two assemblies at \
                         kt/kn = {k}; the runs give {n}",
                        t.name()
                    ),
                ));
            }
            figures.coordination = Some((k, t, chosen));
        }
        if let Some(f) = &raw.stiffness_ratio {
            let a = index(&f.get_ref().assembly)?;
            let ratios: BTreeSet<u64> = jobs
                .iter()
                .filter(|j| j.assembly == a && is_laf(j.kind))
                .map(|j| j.kt_kn.to_bits())
                .collect();
            if ratios.len() < 2 {
                return Err(self.err(
                    Some(f.span()),
                    format!(
                        "figure stiffness_ratio: needs laf on `{}` at two kt/kn values or more",
                        assemblies[a].name
                    ),
                ));
            }
            figures.stiffness_ratio = Some(a);
        }
        if let Some(f) = &raw.speed_accuracy {
            let s = f.get_ref();
            let a = index(&s.assembly)?;
            if !has_job(a, s.kt_kn, &|_| true) || !has_truth(a, s.kt_kn, s.truth) {
                return Err(self.err(
                    Some(f.span()),
                    format!(
                        "figure speed_accuracy: no run computes `{}` at kt/kn = {} with truth `{}`",
                        assemblies[a].name,
                        s.kt_kn,
                        s.truth.name()
                    ),
                ));
            }
            figures.speed_accuracy = Some((a, s.kt_kn, s.truth));
        }
        if let Some(f) = &raw.speed_scale {
            let s = f.get_ref();
            let mut chosen = Vec::new();
            for name in &s.assemblies {
                let a = index(name)?;
                if !has_job(a, s.kt_kn, &|k| k == JobKind::Exact)
                    || !has_job(a, s.kt_kn, &is_laf)
                    || !has_truth(a, s.kt_kn, Truth::Exact)
                {
                    return Err(self.err(
                        Some(name.span()),
                        format!(
                            "figure speed_scale: no run computes exact and laf with truth `exact` on `{}` at kt/kn = {}",
                            assemblies[a].name, s.kt_kn
                        ),
                    ));
                }
                if !chosen.contains(&a) {
                    chosen.push(a);
                }
            }
            if chosen.len() < 2 {
                return Err(self.err(
                    Some(f.span()),
                    "figure speed_scale: needs two assemblies or more".into(),
                ));
            }
            figures.speed_scale = Some((s.kt_kn, chosen));
        }
        Ok(figures)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fixture_scene(body: &str) -> Result<Scene, SceneError> {
        let text = format!(
            "[[assembly]]\nname = \"fcc\"\npath = \"fcc-2\"\n\n[[assembly]]\nname = \"sc\"\npath = \"sc-3\"\n\n{body}"
        );
        let base = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures");
        Scene::parse(&text, Path::new("t.toml"), &base)
    }

    #[test]
    fn plan_is_the_union_of_the_runs() {
        let s = fixture_scene(
            "[[run]]\nassemblies = [\"fcc\", \"sc\"]\nkt_kn = [0.8]\nshells = [1, 2]\nestimators = [\"laf\"]\ntruths = [\"exact\"]\n\n\
             [[run]]\nassemblies = [\"fcc\"]\nkt_kn = [0.2, 0.8]\nestimators = [\"uniform\"]\n",
        )
        .unwrap();
        let labels: Vec<String> = s
            .jobs
            .iter()
            .map(|j| {
                format!(
                    "{}@{}:{}",
                    s.assemblies[j.assembly].name,
                    j.kt_kn,
                    j.kind.label()
                )
            })
            .collect();
        assert_eq!(
            labels,
            [
                "fcc@0.2:uniform",
                "fcc@0.8:uniform",
                "fcc@0.8:exact",
                "fcc@0.8:laf-m1",
                "fcc@0.8:laf-m2",
                "sc@0.8:exact",
                "sc@0.8:laf-m1",
                "sc@0.8:laf-m2"
            ]
        );
        assert_eq!(s.truths.len(), 2);
    }

    #[test]
    fn unknown_names_are_refused_with_their_line() {
        let e = fixture_scene(
            "[[run]]\nassemblies = [\"fcc\",\n  \"nope\"]\nkt_kn = [0.8]\nestimators = [\"uniform\"]\n",
        )
        .unwrap_err();
        assert_eq!(e.line, 11, "{e}");
        assert!(e.to_string().contains("unknown assembly `nope`"), "{e}");

        let e = fixture_scene(
            "[[run]]\nassemblies = [\"fcc\"]\nkt_kn = [0.8]\nestimators = [\"uniform\",\n \"magic\"]\n",
        )
        .unwrap_err();
        assert_eq!(e.line, 13, "{e}");
        assert!(e.to_string().contains("magic"), "{e}");

        let e = fixture_scene(
            "[[run]]\nassemblies = [\"fcc\"]\nkt_kn = [0.8]\nestimators = [\"uniform\"]\ntruths = [\"abaqus\"]\n",
        )
        .unwrap_err();
        assert_eq!(e.line, 13, "{e}");

        let e = fixture_scene("[[run]]\nassemblies = [\"fcc\"]\nkt_kn = [0.8]\nestimators = [\"uniform\"]\ncolour = 1\n")
            .unwrap_err();
        assert_eq!(e.line, 13, "{e}");
        assert!(e.to_string().contains("colour"), "{e}");
    }

    #[test]
    fn figures_must_be_computed_by_a_run() {
        let e = fixture_scene(
            "[[run]]\nassemblies = [\"fcc\"]\nkt_kn = [0.8]\nestimators = [\"uniform\"]\n\n[figures]\nstiffness_ratio = { assembly = \"fcc\" }\n",
        )
        .unwrap_err();
        assert_eq!(e.line, 15, "{e}");
        assert!(e.to_string().contains("stiffness_ratio"), "{e}");
    }

    #[test]
    fn bad_paths_and_values_are_refused() {
        let text = "[[assembly]]\nname = \"x\"\npath = \"no-such-dir\"\n[[run]]\nassemblies = [\"x\"]\nkt_kn = [0.8]\nestimators = [\"exact\"]\n";
        let e = Scene::parse(text, Path::new("t.toml"), Path::new("/nonexistent")).unwrap_err();
        assert_eq!(e.line, 3, "{e}");
        let e = fixture_scene(
            "[[run]]\nassemblies = [\"fcc\"]\nkt_kn = [-1.0]\nestimators = [\"uniform\"]\n",
        )
        .unwrap_err();
        assert_eq!(e.line, 11, "{e}");
        let e = fixture_scene(
            "[[run]]\nassemblies = [\"fcc\"]\nkt_kn = [0.8]\nestimators = [\"laf\"]\n",
        )
        .unwrap_err();
        assert!(e.to_string().contains("shells"), "{e}");
    }

    /// A 2D assembly takes the exact and YADE frozen truths; the 3D-only truths are refused at parse with
    /// the line of the assembly's name in the run.
    #[test]
    fn a_planar_assembly_refuses_the_3d_only_truths() {
        let dir = tempfile::tempdir().unwrap();
        let lattice =
            crate::model::synth::planar_lattice(crate::model::synth::PlanarLattice::Square, 3, 1.0)
                .unwrap();
        lattice.write(&dir.path().join("sq")).unwrap();
        let scene = |truths: &str| {
            let text = format!(
                "[[assembly]]\nname = \"sq\"\npath = \"sq\"\n[[run]]\nassemblies = [\"sq\"]\nkt_kn = [0.75]\nestimators = [\"exact\"]\ntruths = [{truths}]\n"
            );
            Scene::parse(&text, Path::new("t.toml"), dir.path())
        };
        assert!(scene("\"exact\", \"yade-frozen\", \"yade-no-agr\"").is_ok());
        for truth in ["yade-prestressed", "liggghts"] {
            let e = scene(&format!("\"exact\", \"{truth}\"")).unwrap_err();
            assert_eq!(e.line, 5, "{e}");
            let text = e.to_string();
            assert!(text.contains("2D") && text.contains(truth), "{text}");
        }
    }

    #[test]
    fn the_bundled_default_scene_is_valid() {
        let s = Scene::bundled_default(Path::new(env!("CARGO_MANIFEST_DIR"))).unwrap();
        assert!(!s.jobs.is_empty());
        assert!(s.figures.shell_size.is_some());
        assert!(s.figures.coordination.is_some());
        assert!(s.figures.stiffness_ratio.is_some());
        assert!(s.figures.speed_accuracy.is_some());
    }

    #[test]
    fn the_scale_figure_needs_exact_and_laf_on_two_assemblies() {
        let run = "[[run]]\nassemblies = [\"fcc\", \"sc\"]\nkt_kn = [0.8]\nshells = [1]\n";
        let ok = fixture_scene(&format!(
            "{run}estimators = [\"exact\", \"laf\"]\ntruths = [\"exact\"]\n\
             [figures.speed_scale]\nassemblies = [\"sc\", \"fcc\"]\nkt_kn = 0.8\n"
        ))
        .unwrap();
        assert_eq!(ok.figures.speed_scale, Some((0.8, vec![1, 0])));
        // One assembly: no line over N.
        let e = fixture_scene(&format!(
            "{run}estimators = [\"exact\", \"laf\"]\ntruths = [\"exact\"]\n\
             [figures.speed_scale]\nassemblies = [\"sc\"]\nkt_kn = 0.8\n"
        ))
        .unwrap_err();
        assert!(e.to_string().contains("two assemblies"), "{e}");
        // No exact at that kt/kn: refused at the assembly's line.
        let e = fixture_scene(&format!(
            "{run}estimators = [\"laf\"]\n\
             [figures.speed_scale]\nassemblies = [\"sc\",\n  \"fcc\"]\nkt_kn = 0.8\n"
        ))
        .unwrap_err();
        assert_eq!(e.line, 15, "{e}");
        assert!(e.to_string().contains("exact and laf"), "{e}");
    }

    #[test]
    fn a_synth_assembly_may_be_missing_and_states_its_command() {
        let dir = tempfile::tempdir().unwrap();
        let text = "[[assembly]]\nname = \"j\"\npath = \"j\"\n\
                    synth = { particles = 300, phi = 0.645, seed = 11, force_tolerance = 1e-3, max_steps = 4000, thin_z = 5.5 }\n\
                    [[run]]\nassemblies = [\"j\"]\nkt_kn = [0.8]\nestimators = [\"exact\"]\n";
        let s = Scene::parse(text, Path::new("t.toml"), dir.path()).unwrap();
        let spec = s.assemblies[0].synth.as_ref().unwrap();
        assert_eq!(
            spec.command(Path::new("out")),
            "lafield-validate synth --kind jammed --particles 300 --phi 0.645 --seed 11 \
             --force-tolerance 1e-3 --max-steps 4000 --thin-z 5.5 --out out"
        );
        let bad = text.replace("phi = 0.645", "phi = 1.5");
        let e = Scene::parse(&bad, Path::new("t.toml"), dir.path()).unwrap_err();
        assert!(e.to_string().contains("0 < phi < 1"), "{e}");
    }
}
