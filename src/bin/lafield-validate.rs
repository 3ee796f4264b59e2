//! `lafield-validate`: the command line of the lafield harness. Argument parsing and printing only.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand, ValueEnum};
use serde_json::json;

use lafield::dem::{self, EngineKind, Paths, ProbeMode, ProbeRequest, yade::Yade};
use lafield::estimate::budget;
use lafield::estimate::exact::{ExactOptions, PreconditionerKind, Solver};
use lafield::estimate::method::Method;
use lafield::estimate::predict::{self, AssemblySummary, PredictDocument, PredictOptions};
use lafield::estimate::prestress::{Kinematics, LeverArm, ReferenceForces, Spring};
use lafield::estimate::shell_orders::ShellOrders;
use lafield::io::assembly::{Assembly, GapReport, MaxGap, ReadOptions};
use lafield::model::contact::Convention;
use lafield::model::network::{self, Network};
use lafield::model::synth::{self, JammedParams, Lattice};
use lafield::progress::{Progress, Silent};
use lafield::report;
use lafield::report::meaningful;
use lafield::report::scene::Scene;

/// Transparent huge pages for the solvers' large vectors (`lafield::huge_pages`).
#[global_allocator]
static ALLOCATOR: lafield::huge_pages::HugePages = lafield::huge_pages::HugePages;

#[derive(Parser)]
#[command(
    version,
    about = "Elastic moduli of sphere packings by the local adjustment field, validated"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Counts, coordination, solid fractions, radius moments and fabric of an assembly.
    Stats {
        /// Assembly directory (particles.csv, contacts.csv, meta.json).
        #[arg(long)]
        assembly: PathBuf,
        /// Largest gap a listed contact may show and still touch (absolute, the file's unit of length);
        /// default: the precision the file was written with, detected from its digits.
        #[arg(long)]
        max_gap: Option<f64>,
        /// Print one JSON object instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Moduli by every estimator: uniform strain, exact, local adjustment field.
    Predict(PredictArgs),
    /// Makes a synthetic assembly (lattices, jammed soft-sphere packings) for fixtures and tests.
    Synth(SynthArgs),
    /// Generates a packing with a DEM engine (isotropic frictional compression to a pressure).
    Generate(GenerateArgs),
    /// Measures the true moduli with a DEM engine (frozen-contact probe of the non-rattler network).
    Probe(ProbeArgs),
    /// Measures wall time, CPU time and peak memory of every estimator beside its accuracy.
    Bench {
        /// Assembly directory (particles.csv, contacts.csv, meta.json).
        #[arg(long)]
        assembly: PathBuf,
        /// Stiffness ratio kt/kn.
        #[arg(long, default_value_t = 0.8)]
        kt_kn: f64,
        /// Shell orders of the local adjustment field: `1..4` (inclusive), `2,3`, `3`, or `none`.
        #[arg(long, default_value = "1..4")]
        shells: ShellOrders,
        /// Replicate the cell first (a larger N with the same local structure): `n` for n×n×n, or
        /// `a,b,c`.
        #[arg(long, default_value = "1", value_parser = parse_replicate)]
        replicate: [usize; 3],
        /// Skip the exact global solution (then no deviations are shown).
        #[arg(long)]
        no_exact: bool,
        /// Solver of the exact solution: auto, cg or direct (as for predict).
        #[arg(long, value_enum, default_value = "auto")]
        solver: Solver,
        /// CG's iteration limit (reaching it is an error; auto stops at 5,000 whatever this says).
        #[arg(long, default_value_t = ExactOptions::default().max_iterations)]
        max_iterations: usize,
        /// Also the exact solution with the two-level preconditioner in CG (block-Jacobi plus the rigid
        /// motions of aggregates; same `--solver`), measured after the `--solver` row in the same run.
        #[arg(long)]
        two_level: bool,
        /// Also the exact solution with each of these CG preconditioners (comma-separated: block-jacobi,
        /// two-level, smoothed, v-cycle, ssor, block-cg; same `--solver`), one row each after the `--solver`
        /// one.
        #[arg(long, value_enum, value_delimiter = ',')]
        preconditioner: Vec<PreconditionerKind>,
        /// Also run a live YADE frozen probe of the same network and the exact solution under YADE's
        /// convention, and print their cost ratio.
        #[arg(long)]
        yade: bool,
        /// Print the rows as JSON instead of a table.
        #[arg(long)]
        json: bool,
        /// Run even if the estimated memory exceeds the memory available now.
        #[arg(long)]
        force: bool,
    },
    /// Combines the slices of `predict --partition I/N` into the LAF moduli (identical to one run).
    Merge {
        /// Assembly directory the slices were computed from (checked by its SHA-256).
        #[arg(long)]
        assembly: PathBuf,
        /// The slice files.
        #[arg(required = true)]
        slices: Vec<PathBuf>,
        /// Print one JSON object (the `predict --json` document) instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// The extreme-value table: every estimator at the extremes, each row checked against a bound,
    /// invariance or limit (exit status 1 if any row fails).
    Stability {
        /// Directory holding the bundled fixtures.
        #[arg(long, default_value = "fixtures")]
        fixtures: PathBuf,
        /// Print the table as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Imports a packing from LIGGGHTS/LAMMPS dumps, a LAMMPS data file or a YADE export into an
    /// assembly directory (validated, written atomically, with its provenance).
    Import(ImportArgs),
    /// Runs a scene (default: the bundled one on the bundled fixtures) and writes its report.
    Report {
        /// Scene file (TOML); without it, scenes/default.toml (from disk, else the bundled copy).
        #[arg(long)]
        scene: Option<PathBuf>,
        /// Directory the report (and its cache, OUT/cache) is written to.
        #[arg(long, default_value = "reports/default")]
        out: PathBuf,
        /// Compute every job afresh instead of using OUT/cache.
        #[arg(long)]
        no_cache: bool,
        /// Run even if the estimated memory exceeds the memory available now.
        #[arg(long)]
        force: bool,
    },
}

/// The exact solves of `bench`: none, or the `--solver` one and then one per extra preconditioner.
fn exact_runs(
    no_exact: bool,
    solver: Solver,
    max_iterations: usize,
    two_level: bool,
    preconditioners: &[PreconditionerKind],
) -> Vec<ExactOptions> {
    let base = ExactOptions {
        solver,
        max_iterations,
        ..ExactOptions::default()
    };
    let mut runs = Vec::new();
    if !no_exact {
        runs.push(base);
        let extra = two_level.then_some(PreconditionerKind::TwoLevel);
        for &preconditioner in extra.iter().chain(preconditioners) {
            runs.push(ExactOptions {
                preconditioner,
                ..base
            });
        }
    }
    runs
}

#[derive(Args)]
struct PredictArgs {
    /// Assembly directory (particles.csv, contacts.csv, meta.json).
    #[arg(long)]
    assembly: PathBuf,
    /// Largest gap a listed contact may show and still touch (absolute, the file's unit of length);
    /// default: the precision the file was written with, detected from its digits.
    #[arg(long)]
    max_gap: Option<f64>,
    /// One or more stiffness ratios kt/kn (comma-separated or repeated); the assembly is read once.
    #[arg(long, default_value = "0.8", value_delimiter = ',')]
    kt_kn: Vec<f64>,
    /// Shell orders of the local adjustment field: `1..4` (inclusive), `2,3`, `3`, or `none`.
    #[arg(long, default_value = "1..4")]
    shells: ShellOrders,
    /// Skip the exact global solution.
    #[arg(long)]
    no_exact: bool,
    /// Relative residual of the exact solve.
    #[arg(long, default_value_t = 1e-10)]
    tolerance: f64,
    /// Solver of the exact solution: auto (direct at once below Z = 6 at 0 < kt/kn < 1e-2 when the
    /// factorisation is cheap or kt/kn < 1e-3; else CG, giving way to direct when its Lanczos estimate
    /// predicts it slow), cg (CG only) or direct (sparse Cholesky, any conditioning).
    #[arg(long, value_enum, default_value = "auto")]
    solver: Solver,
    /// CG's preconditioner: auto (two-level on 3D networks of at least 20,000 particles with Z ≥ 5 and
    /// kt/kn ≥ 1e-3, else block-Jacobi), or one of them (or another of bench's) whatever the network.
    #[arg(long, value_enum, default_value = "auto")]
    preconditioner: PreconditionerKind,
    /// CG's iteration limit (reaching it is an error; auto stops at 5,000 whatever this says).
    #[arg(long, default_value_t = ExactOptions::default().max_iterations)]
    max_iterations: usize,
    /// Contact kinematics of the exact solution: paper, mid-overlap (R − δ/2 arms) or yade (AGR).
    #[arg(long, value_enum, default_value = "paper")]
    convention: Convention,
    /// Also the prestressed exact solution, with reference forces from the `fx,fy,fz` columns or from
    /// the overlaps (kn δ, normal only); it needs the `kn` of meta.json.
    #[arg(long, value_enum)]
    prestress: Option<ReferenceForces>,
    /// Lever arm of the prestressed solution.
    #[arg(long, value_enum, default_value = "mid-overlap")]
    lever: LeverArm,
    /// Tangential-spring kinematics of the prestressed solution: `liggghts` (projected spring) or `yade`
    /// (ScGeom: spring turned with the particles' spin; with `--convention yade` also α-scaled
    /// translations, YADE's AGR) [default: yade with --convention yade, else liggghts].
    #[arg(long, value_enum)]
    spring: Option<Spring>,
    /// Compute only the LAF shells of slice I of N of the centres (`I/N`), written to `--out`; combine
    /// the slices with `merge`.
    #[arg(long, requires = "out")]
    partition: Option<String>,
    /// Where `--partition` writes its slice.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Also write the fluctuation fields for ParaView into DIR: `exact.vtu`, `laf-mM.vtu` and the
    /// collection `fields.pvd` (one --kt-kn).
    #[arg(long, value_name = "DIR", conflicts_with = "partition")]
    vtk: Option<PathBuf>,
    /// Print one JSON object instead of tables.
    #[arg(long)]
    json: bool,
    /// Run even if the estimated memory exceeds the memory available now.
    #[arg(long)]
    force: bool,
}

#[derive(Clone, Copy, ValueEnum)]
enum FormatArg {
    /// LAMMPS/LIGGGHTS `dump custom` text (--atoms), optional `dump local` of pair/gran/local (--contacts).
    LiggghtsDump,
    /// LAMMPS `write_data` file of atom_style sphere (--atoms); contacts from geometry.
    LammpsData,
    /// The directory written by yade_scripts/export.py (positional DIR).
    YadeExport,
}

#[derive(Args)]
struct ImportArgs {
    /// Source format.
    #[arg(long, value_enum)]
    format: FormatArg,
    /// yade-export: the directory export.py wrote.
    dir: Option<PathBuf>,
    /// liggghts-dump, lammps-data: the atoms file.
    #[arg(long)]
    atoms: Option<PathBuf>,
    /// liggghts-dump: `dump local` of `compute pair/gran/local` (without it: contacts from geometry).
    #[arg(long)]
    contacts: Option<PathBuf>,
    /// The compute's keywords (e.g. `id,force,delta`; `history:N` for N history values); default: the
    /// compute's own default set.
    #[arg(long, value_delimiter = ',')]
    contact_keywords: Vec<String>,
    /// liggghts-dump: take the box from this `write_data` file (LIGGGHTS writes the dump's box with 6
    /// digits only, which blurs every periodic contact).
    #[arg(long = "box")]
    box_from: Option<PathBuf>,
    /// Timestep of the frame to import (default: the last frame).
    #[arg(long)]
    frame: Option<i64>,
    /// Largest gap (absolute, the file's unit) a contact may show; in geometric mode it decides the
    /// pairs within the file's precision of touching (0: only pairs that overlap as written).
    #[arg(long)]
    max_gap: Option<f64>,
    /// The assembly directory to write.
    #[arg(long)]
    out: PathBuf,
}

#[derive(Args)]
struct GenerateArgs {
    /// The DEM engine that compresses the packing (only YADE generates).
    #[arg(long, value_enum, default_value = "yade")]
    engine: EngineKind,
    #[arg(long, default_value_t = 2000)]
    particles: usize,
    /// Target p R̄/kn (the paper's: 0.9e-3, 3e-3, 7e-3, 14e-3).
    #[arg(long, default_value_t = 7e-3)]
    pressure: f64,
    /// Interparticle friction during compression.
    #[arg(long, default_value_t = 0.3)]
    friction: f64,
    /// Stiffness ratio kt/kn of the compression.
    #[arg(long, default_value_t = 0.8)]
    kt_kn: f64,
    /// Seed of the random initial positions.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Normal contact stiffness (identical at every contact).
    #[arg(long, default_value_t = 1e5)]
    kn: f64,
    /// Wall-time budget of the DEM run.
    #[arg(long, default_value_t = 3600.0)]
    max_seconds: f64,
    /// 3 (spheres) or 2 (bidisperse disks, size ratio 1.4, held in the plane; --pressure is then p/kn).
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u8).range(2..=3))]
    dimension: u8,
    /// Directory the assembly is written to.
    #[arg(long)]
    out: PathBuf,
}

#[derive(Args)]
struct ProbeArgs {
    /// The DEM engine that measures.
    #[arg(long, value_enum, default_value = "yade")]
    engine: EngineKind,
    /// Assembly directory (particles.csv, contacts.csv, meta.json); results are cached in DIR/probes/.
    #[arg(long)]
    assembly: PathBuf,
    /// Stiffness ratio kt/kn.
    #[arg(long, default_value_t = 0.8)]
    kt_kn: f64,
    /// Strain amplitude e, or `auto`: the safety factor times the strain that opens the smallest overlap
    /// or closes the smallest gap of the state the engine probes (at most 1e-6), retried ten times
    /// smaller (up to 3 times) if the contact set changes anyway.
    #[arg(long, default_value = "auto")]
    strain: dem::strain::StrainSpec,
    /// Safety factor of `--strain auto`.
    #[arg(long, default_value_t = 0.1)]
    strain_safety: f64,
    /// The contact stiffness the recorded forces were made with, when meta.json has no `kn` (else kn = 1,
    /// which gives the same dimensionless moduli for linear springs).
    #[arg(long)]
    kn: Option<f64>,
    /// Strain paths: `k,g` (isotropic and pure shear) or `full` (the six Mandel strains).
    #[arg(long, value_enum, default_value = "k,g")]
    paths: Paths,
    /// Residual force (relative to the mean contact force) at which the relaxation is static
    /// [YADE 1e-8; LIGGGHTS 1e-11: its probes are increments on a prestressed state, and its residual
    /// has a floor near 1.5e-12 on loose 2000-sphere packings].
    #[arg(long)]
    tolerance: Option<f64>,
    /// Step budget of each relaxation [YADE 200000, LIGGGHTS 2000000].
    #[arg(long)]
    max_steps: Option<u64>,
    /// One-sided probe (+e only) instead of central differences ±e.
    #[arg(long)]
    one_sided: bool,
    /// YADE: turn off avoidGranularRatcheting (symmetric mid-overlap kinematics).
    #[arg(long)]
    no_agr: bool,
    /// YADE: probe the compressed equilibrium state with its contact forces (what a DEM user at
    /// pressure p measures) instead of the force-free frozen network.
    #[arg(long)]
    prestress: bool,
    /// Engine option NAME=VALUE (repeatable): YADE `damping`; LIGGGHTS `damping`, `visc`, `dtfac`, `nramp`.
    #[arg(long = "set", value_name = "NAME=VALUE")]
    set: Vec<String>,
    /// LIGGGHTS: run under `mpirun -np K` (the Debian build is MPI).
    #[arg(long, default_value_t = 1)]
    mpi: usize,
    /// Largest gap (absolute) a listed contact may show, as for `stats` and `predict`.
    #[arg(long)]
    max_gap: Option<f64>,
    /// Print one JSON object (the result, `cached` and the exact comparisons) instead of text.
    #[arg(long)]
    json: bool,
}

#[derive(Clone, Copy, ValueEnum)]
enum Kind {
    /// Simple cubic lattice.
    Sc,
    /// Face-centred cubic lattice.
    Fcc,
    /// FIRE-relaxed soft-sphere packing.
    Jammed,
    /// 2D: square lattice of disks (`--cells` a side).
    Square,
    /// 2D: hexagonal lattice of disks (`--cells` a side).
    Hexagonal,
    /// 2D: FIRE-relaxed soft-disk packing (`--phi` is the area fraction).
    JammedDisks,
    /// Thins an assembly already made (`--from`) to `--thin-z`, positions unchanged: a network, not a
    /// packing (the same as `--kind jammed --thin-z` without re-running the minimisation).
    Thin,
}

#[derive(Args)]
struct SynthArgs {
    /// What to make: a simple cubic or face-centred cubic lattice, or a jammed packing.
    #[arg(long, value_enum)]
    kind: Kind,
    /// Directory the assembly is written to.
    #[arg(long)]
    out: PathBuf,
    /// Lattices: cubic cells per side.
    #[arg(long, default_value_t = 3)]
    cells: usize,
    /// Lattices: uniform random offset of every coordinate, in units of R (0: perfect lattice).
    #[arg(long, default_value_t = 0.0)]
    perturb: f64,
    /// Lattices: factor on every radius (> 1 makes the perturbed contacts overlap).
    #[arg(long, default_value_t = 1.0)]
    inflate: f64,
    /// Jammed: number of spheres.
    #[arg(long, default_value_t = 500)]
    particles: usize,
    /// Jammed: solid fraction of the cell.
    #[arg(long, default_value_t = 0.66)]
    phi: f64,
    /// Jammed: stop FIRE when the largest net force is below this fraction of the mean overlap force.
    #[arg(long, default_value_t = 1e-9)]
    force_tolerance: f64,
    /// Jammed: largest number of FIRE steps (a benchmark network need not be fully relaxed).
    #[arg(long, default_value_t = 2_000_000)]
    max_steps: usize,
    /// Jammed: polydisperse radii from r to RATIO·r (number mean 1) instead of the bidisperse 1.025/0.975.
    #[arg(long)]
    radius_ratio: Option<f64>,
    /// Jammed, with --radius-ratio: number density in ln R proportional to R^-A (0: log-uniform; 3: equal
    /// solid volume per factor of size).
    #[arg(long, default_value_t = 3.0)]
    size_exponent: f64,
    /// Jammed, thin: thin the contacts at random down to this coordination number.
    #[arg(long)]
    thin_z: Option<f64>,
    /// Thin: the assembly directory to thin.
    #[arg(long)]
    from: Option<PathBuf>,
    /// Seed of every random choice (perturbation, initial positions, thinning).
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

/// A mistake in how the command was called (exit status 2, like clap's own usage errors).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
struct Usage(String);

/// Parses, runs, and reports an error as `error: …` with its causes (no backtrace, whatever
/// RUST_BACKTRACE says: a backtrace is for a panic, a real bug): exit status 2 for usage, 1 for failure.
fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            for cause in e.chain().skip(1) {
                eprintln!("  caused by: {cause}");
            }
            std::process::ExitCode::from(if e.is::<Usage>() { 2 } else { 1 })
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    // Ctrl-C stops at once: every output is atomic, so the guarantee is the one a kill has (io::interrupt).
    lafield::io::interrupt::install().context("installing the Ctrl-C handler")?;
    match cli.command {
        Command::Stats {
            assembly,
            max_gap,
            json,
        } => stats(&assembly, max_gap, json),
        Command::Predict(args) => run_predict(&args),
        Command::Synth(args) => run_synth(&args),
        Command::Generate(args) => run_generate(&args),
        Command::Probe(args) => run_probe(&args),
        Command::Import(args) => run_import(&args),
        Command::Bench {
            assembly,
            kt_kn,
            shells,
            replicate,
            no_exact,
            solver,
            max_iterations,
            two_level,
            preconditioner,
            yade,
            json,
            force,
        } => {
            let mut a = read(&assembly)?;
            let copies = replicate;
            if copies != [1; 3] {
                a = lafield::model::transform::replicate(&a, copies);
            }
            let net = Network::from_assembly(&a);
            let shells = shells.orders().to_vec();
            fits(
                &format!("bench of {}", assembly.display()),
                budget::for_predict(&net, !no_exact, &shells),
                force,
            )?;
            let mut rows = lafield::studies::bench::run(
                &net,
                kt_kn,
                &shells,
                &exact_runs(no_exact, solver, max_iterations, two_level, &preconditioner),
                progress(!json).as_ref(),
            )?;
            if yade {
                if copies != [1; 3] {
                    return Err(Usage(
                        "--yade probes the assembly as stored: drop --replicate".into(),
                    )
                    .into());
                }
                rows.extend(lafield::studies::bench::against_yade(&assembly, kt_kn)?);
            }
            meaningful::check(
                &assembly.display().to_string(),
                meaningful::bench(
                    &rows,
                    lafield::estimate::exact::ExactOptions::default().tolerance,
                    ProbeRequest::defaults(EngineKind::Yade, kt_kn, 1e-6).tolerance,
                ),
            )?;
            if json {
                println!("{}", serde_json::to_string_pretty(&rows)?);
            } else {
                print!("{}", lafield::studies::bench::table(&rows, net.dimension));
                use lafield::studies::bench::{BenchEstimator, DemRow};
                let wall = |name: BenchEstimator| {
                    rows.iter()
                        .find(|r| r.estimator == name)
                        .map(|r| r.wall_seconds)
                };
                if let (Some(e), Some(y)) = (
                    wall(BenchEstimator::Estimate(Method::Exact)),
                    wall(BenchEstimator::Dem(DemRow::YadeProbe)),
                ) {
                    println!(
                        "YADE frozen probe / exact (paper convention): {:.0}× in wall time; / exact (YADE's convention): {:.0}×",
                        y / e,
                        y / wall(BenchEstimator::Dem(DemRow::ExactYade)).unwrap_or(f64::NAN)
                    );
                }
            }
            Ok(())
        }
        Command::Merge {
            assembly,
            slices,
            json,
        } => {
            let a = read(&assembly)?;
            let sha = dem::assembly_hash(&assembly)?;
            let net = Network::from_assembly(&a);
            let slices = slices
                .iter()
                .map(|p| lafield::estimate::partition::read(p))
                .collect::<Result<Vec<_>, _>>()?;
            let (estimates, shells) = lafield::estimate::partition::merge(&net, &sha, &slices)?;
            let kt_kn = slices[0].kt_kn;
            let p = lafield::estimate::predict::Prediction {
                dimension: net.dimension,
                kt_kn,
                estimates,
                shells,
                exact: None,
            };
            meaningful::check(
                &assembly.display().to_string(),
                meaningful::prediction(&p, f64::NAN),
            )?;
            if json {
                let document = PredictDocument::merge(&p);
                println!("{}", serde_json::to_string_pretty(&document)?);
            } else {
                print!("{}", predict::table(&p, true));
            }
            Ok(())
        }
        Command::Stability { fixtures, json } => {
            let t = lafield::studies::stability::run(&fixtures)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&t)?);
            } else {
                print!("{}", lafield::studies::stability::table(&t));
            }
            if !t.pass() {
                bail!(
                    "{} stability rows failed",
                    t.rows.iter().filter(|r| !r.pass).count()
                );
            }
            Ok(())
        }
        Command::Report {
            scene,
            out,
            no_cache,
            force,
        } => {
            let scene = match &scene {
                Some(path) => Scene::read(path)?,
                None => report::bundled::default_scene(
                    Path::new("."),
                    Path::new(report::bundled::BUILT_FROM),
                )?,
            };
            fits(
                &format!("the scene {}", scene.source.display()),
                report::cost::plan(&scene)?,
                force,
            )?;
            let command = std::env::args().collect::<Vec<_>>().join(" ");
            let start = std::time::Instant::now();
            let written = report::write(&scene, &out, !no_cache, &Bars::default(), &command)
                .with_context(|| format!("report of scene {}", scene.source.display()))?;
            println!(
                "report written to {} ({} jobs computed, {} from the cache, {} live DEM probes, {:.1} s)",
                written.markdown.display(),
                written.computed,
                written.cached,
                written.live_probes,
                start.elapsed().as_secs_f64()
            );
            Ok(())
        }
    }
}

/// Progress drawn on stderr with indicatif: a bar for a task of known length, a spinner otherwise.
#[derive(Default)]
struct Bars {
    bar: std::sync::RwLock<Option<indicatif::ProgressBar>>,
}

impl Progress for Bars {
    fn start(&self, label: &str, len: u64) {
        use indicatif::{ProgressBar, ProgressStyle};
        let (bar, template) = if len == 0 {
            (
                ProgressBar::new_spinner(),
                "  {prefix} {spinner} {elapsed} {msg}",
            )
        } else {
            (
                ProgressBar::new(len),
                "  {prefix} [{bar:40}] {pos}/{len}, {elapsed}, eta {eta} {msg}",
            )
        };
        bar.set_style(
            ProgressStyle::with_template(template)
                .expect("valid template")
                .progress_chars("=> "),
        );
        bar.set_prefix(label.to_string());
        bar.enable_steady_tick(std::time::Duration::from_millis(250));
        *self.bar.write().expect("unpoisoned") = Some(bar);
    }
    fn step(&self) {
        if let Some(bar) = &*self.bar.read().expect("unpoisoned") {
            bar.inc(1);
        }
    }
    fn message(&self, text: &str) {
        if let Some(bar) = &*self.bar.read().expect("unpoisoned") {
            bar.set_message(text.to_string());
        }
    }
    fn finish(&self) {
        if let Some(bar) = self.bar.write().expect("unpoisoned").take() {
            bar.finish_and_clear();
        }
    }
    fn note(&self, text: &str) {
        eprintln!("{text}");
    }
}

/// Bars on stderr, or nothing (`--json` keeps the terminal for the output).
fn progress(show: bool) -> Box<dyn Progress> {
    if show {
        Box::new(Bars::default())
    } else {
        Box::new(Silent)
    }
}

/// Shows a job's estimated cost (stderr) and refuses it, unless forced, if it would not fit in memory.
fn fits(what: &str, cost: budget::Budget, force: bool) -> Result<()> {
    let available = budget::available_memory();
    eprintln!(
        "estimate for {what}: {cost}{}",
        available.map_or(String::new(), |a| format!(
            " ({} available)",
            budget::bytes_text(a)
        ))
    );
    budget::check_fits(what, cost, available, force)?;
    Ok(())
}

fn read(dir: &Path) -> Result<Assembly> {
    Assembly::read(dir).with_context(|| format!("reading assembly {}", dir.display()))
}

/// Reads with the limited-precision allowance and says on stderr which gaps it accepted.
fn read_gaps(dir: &Path, max_gap: Option<f64>) -> Result<(Assembly, GapReport)> {
    let options = ReadOptions {
        max_gap: max_gap.map_or(MaxGap::Detect, MaxGap::Absolute),
        ..ReadOptions::default()
    };
    let (a, gaps) = Assembly::read_reporting(dir, options)
        .with_context(|| format!("reading assembly {}", dir.display()))?;
    if gaps.accepted > 0 {
        eprintln!("{}: {}", dir.display(), gap_line(&gaps));
    }
    Ok((a, gaps))
}

fn gap_line(g: &GapReport) -> String {
    let why = match (g.significant_digits, g.max_gap) {
        (Some(d), _) => format!("the file's {d} significant digits"),
        (None, Some(m)) => format!("max_gap {m:e} ({})", g.source),
        _ => "full precision".to_string(),
    };
    format!(
        "{} listed contacts with gaps up to {:.3e} accepted as touching (limited precision: {why}; set --max-gap to change)",
        g.accepted, g.largest_gap
    )
}

fn stats(dir: &Path, max_gap: Option<f64>, as_json: bool) -> Result<()> {
    let (assembly, gaps) = read_gaps(dir, max_gap)?;
    let s = network::statistics(&assembly);
    if as_json {
        let mut v = serde_json::to_value(&s)?;
        // Only when something was accepted, so that the output of full-precision files is unchanged.
        if gaps.accepted > 0 {
            v["accepted_gaps"] = serde_json::to_value(&gaps)?;
        }
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        print!("{}", report::statistics_table(&s));
        if gaps.accepted > 0 {
            println!("{}", gap_line(&gaps));
        }
    }
    Ok(())
}

/// `--replicate`: `n` (n×n×n copies) or `a,b,c`, each at least 1.
fn parse_replicate(text: &str) -> Result<[usize; 3], String> {
    let parts: Vec<usize> = text
        .split(',')
        .map(|t| t.trim().parse::<usize>())
        .collect::<Result<_, _>>()
        .map_err(|e| format!("{text:?}: {e}"))?;
    let copies = match parts[..] {
        [n] => [n; 3],
        [a, b, c] => [a, b, c],
        _ => return Err(format!("{text:?}: give n or a,b,c")),
    };
    if copies.contains(&0) {
        return Err(format!("{text:?}: every count must be at least 1"));
    }
    Ok(copies)
}

fn run_predict(args: &PredictArgs) -> Result<()> {
    let (assembly, _) = read_gaps(&args.assembly, args.max_gap)?;
    let shells = args.shells.orders().to_vec();
    if let (Some(part), Some(out)) = (&args.partition, &args.out) {
        let (i, n) = lafield::estimate::partition::parse(part).map_err(|e| Usage(e.to_string()))?;
        if args.kt_kn.len() != 1 || shells.is_empty() {
            return Err(Usage(
                "--partition computes LAF shells for one --kt-kn: give one value and --shells"
                    .into(),
            )
            .into());
        }
        let sha = dem::assembly_hash(&args.assembly)?;
        let net = Network::from_assembly(&assembly);
        // One slice of the centres: the element table is whole, the time a fraction.
        let mut cost = budget::for_predict(&net, false, &shells);
        cost.seconds /= n as f64;
        fits(
            &format!("slice {i}/{n} of {}", args.assembly.display()),
            cost,
            args.force,
        )?;
        let slice = lafield::estimate::partition::compute(
            &net,
            &sha,
            args.kt_kn[0],
            &shells,
            (i, n),
            progress(!args.json).as_ref(),
        );
        lafield::estimate::partition::write(&slice, out)?;
        println!(
            "slice {i}/{n}: centres {}..{} of {}, shells {:?}, written to {}",
            slice.start,
            slice.end,
            slice.particles,
            shells,
            out.display()
        );
        return Ok(());
    }
    let stats = network::statistics(&assembly);
    let network = Network::from_assembly(&assembly);
    let prestress = args
        .prestress
        .map(|source| predict::prestress_per_unit_kn(&assembly, &network, source, args.lever))
        .transpose()
        .context("--prestress")?;
    let convention = args.convention;
    if args.vtk.is_some() && args.kt_kn.len() != 1 {
        return Err(Usage("--vtk writes the fields of one --kt-kn: give one value".into()).into());
    }
    if args.vtk.is_some() && args.no_exact && shells.is_empty() {
        return Err(Usage("--vtk needs a field: drop --no-exact or give --shells".into()).into());
    }
    if let Some(dir) = &args.vtk {
        lafield::io::vtk::create_dir(dir)?;
    }
    let mut cost = budget::for_predict(&network, !args.no_exact, &shells);
    cost.seconds *= args.kt_kn.len() as f64;
    fits(
        &format!("predict on {}", args.assembly.display()),
        cost,
        args.force,
    )?;
    let mut predictions = Vec::new();
    let bars = progress(!args.json);
    for &kt_kn in &args.kt_kn {
        let mut options = PredictOptions::new(kt_kn, shells.clone());
        options.exact = !args.no_exact;
        options.exact_options.tolerance = args.tolerance;
        options.exact_options.solver = args.solver;
        options.exact_options.preconditioner = args.preconditioner;
        options.exact_options.max_iterations = args.max_iterations;
        options.convention = convention;
        options.prestress = prestress.clone();
        options.prestress_kinematics = Kinematics::of(args.spring, convention);
        let context = || format!("predicting {} at kt/kn = {kt_kn}", args.assembly.display());
        let (p, fields) = if args.vtk.is_some() {
            let (p, f) = predict::predict_with_fields(&network, &options, bars.as_ref())
                .with_context(context)?;
            (p, Some(f))
        } else {
            let p = predict::predict_with_progress(&network, &options, bars.as_ref())
                .with_context(context)?;
            (p, None)
        };
        meaningful::check(
            &args.assembly.display().to_string(),
            meaningful::prediction(&p, args.tolerance),
        )?;
        if let (Some(dir), Some(fields)) = (&args.vtk, &fields) {
            let written = lafield::estimate::field_export::write(dir, &network, fields)?;
            eprintln!(
                "wrote {} VTK files to {} (open {} in ParaView)",
                written.len(),
                dir.display(),
                written.last().expect("the collection").display()
            );
        }
        if !args.json {
            print!("{}", predict::table(&p, true));
            println!();
        }
        predictions.push(p);
    }
    if args.json {
        let document = PredictDocument::predict(AssemblySummary::from(&stats), &predictions);
        println!("{}", serde_json::to_string_pretty(&document)?);
    } else {
        println!(
            "{}: {} particles, {} rattlers, {} contacts in the network, Z = {:.4}",
            args.assembly.display(),
            stats.particles,
            stats.rattlers,
            stats.network_contacts,
            stats.z
        );
    }
    Ok(())
}

fn run_import(args: &ImportArgs) -> Result<()> {
    use lafield::io::import::{self, Format};
    let (format, source) = match args.format {
        FormatArg::YadeExport => (
            Format::YadeExport,
            args.dir.clone().context("--format yade-export needs the export directory: import --format yade-export DIR --out OUT")?,
        ),
        f => (
            if matches!(f, FormatArg::LiggghtsDump) { Format::LiggghtsDump } else { Format::LammpsData },
            args.atoms.clone().context("this format needs --atoms FILE")?,
        ),
    };
    let request = import::Request {
        format,
        source,
        contacts: args.contacts.clone(),
        contact_keywords: args.contact_keywords.clone(),
        box_from: args.box_from.clone(),
        frame: args.frame,
        max_gap: args.max_gap,
        out: args.out.clone(),
        command: std::env::args().collect::<Vec<_>>().join(" "),
    };
    let o =
        import::run(&request).with_context(|| format!("importing into {}", args.out.display()))?;
    let s = &o.summary;
    if s.accepted_gaps > 0 {
        eprintln!(
            "{} contacts with gaps up to {:.3e} accepted as touching (limited precision{}; set --max-gap to change)",
            s.accepted_gaps,
            s.largest_gap,
            s.significant_digits
                .map_or(String::new(), |d| format!(": {d} significant digits"))
        );
    }
    if s.ambiguous > 0 {
        eprintln!(
            "{} pairs within the file's precision of touching, decided by --max-gap",
            s.ambiguous
        );
    }
    let st = network::statistics(&o.assembly);
    println!(
        "{}: {} particles, {} contacts, {} rattlers, Z = {:.4}",
        args.out.display(),
        st.particles,
        st.contacts,
        st.rattlers,
        st.z
    );
    Ok(())
}

fn run_synth(args: &SynthArgs) -> Result<()> {
    let command = std::env::args().collect::<Vec<_>>().join(" ");
    let (mut assembly, details) = match args.kind {
        Kind::Sc | Kind::Fcc => {
            let kind = if matches!(args.kind, Kind::Sc) {
                Lattice::SimpleCubic
            } else {
                Lattice::FaceCentredCubic
            };
            let mut a = synth::lattice(kind, args.cells, 1.0)?;
            if args.perturb > 0.0 || args.inflate != 1.0 {
                a = synth::perturb(&a, args.perturb, args.inflate, args.seed);
            }
            let details =
                synth::lattice_details(kind, args.cells, args.perturb, args.inflate, args.seed);
            (a, details)
        }
        Kind::Square | Kind::Hexagonal => {
            let kind = if matches!(args.kind, Kind::Square) {
                synth::PlanarLattice::Square
            } else {
                synth::PlanarLattice::Hexagonal
            };
            if args.perturb > 0.0 || args.inflate != 1.0 {
                return Err(
                    Usage("--perturb and --inflate are for the 3D lattices only".into()).into(),
                );
            }
            let a = synth::planar_lattice(kind, args.cells, 1.0)?;
            let details = serde_json::json!({"lattice": format!("{kind:?}"), "cells": args.cells,
                                             "radius": 1.0, "dimension": 2});
            (a, details)
        }
        Kind::Jammed | Kind::JammedDisks => {
            let sizes = match args.radius_ratio {
                Some(ratio) => synth::Sizes::PowerLaw {
                    ratio,
                    exponent: args.size_exponent,
                },
                None => synth::Sizes::Bidisperse,
            };
            let params = JammedParams {
                particles: args.particles,
                sizes,
                solid_fraction: args.phi,
                seed: args.seed,
                force_tolerance: args.force_tolerance,
                max_steps: args.max_steps,
            };
            let (a, r, details) = synth::jammed_thinned(
                &params,
                matches!(args.kind, Kind::JammedDisks),
                args.thin_z,
            )?;
            eprintln!(
                "FIRE: {} steps, largest force / mean overlap {:.3e} (tolerance {:.1e}), pair list built {} times",
                r.steps, r.max_force_ratio, args.force_tolerance, r.pair_list_builds
            );
            (a, details)
        }
        Kind::Thin => {
            let (Some(from), Some(z)) = (&args.from, args.thin_z) else {
                return Err(Usage("--kind thin needs --from DIR and --thin-z Z".into()).into());
            };
            let source = read(from)?;
            let z_full = Network::from_assembly(&source).coordination();
            synth::check_thinning(z_full, z)
                .with_context(|| format!("thinning {}", from.display()))?;
            let a = synth::thin(&source, z, args.seed);
            let details = synth::thinned_details(&source, z_full, z, args.seed, from);
            (a, details)
        }
    };
    synth::set_provenance(&mut assembly, &command, details);
    // Read back what is written: the reader's checks are the fixture's acceptance test.
    assembly.write_atomic(&args.out)?;
    let back = read(&args.out)?;
    let s = network::statistics(&back);
    println!(
        "{}: {} particles, {} contacts, {} rattlers, Z = {:.4}, phi = {:.4}",
        args.out.display(),
        s.particles,
        s.contacts,
        s.rattlers,
        s.z,
        s.solid_fraction_all
    );
    Ok(())
}

fn run_generate(args: &GenerateArgs) -> Result<()> {
    if let EngineKind::Liggghts = args.engine {
        return Err(Usage(
            "packings are generated with YADE (--engine yade); LIGGGHTS probes them".into(),
        )
        .into());
    }
    let params = lafield::dem::yade::GenerateParams {
        particles: args.particles,
        pressure: args.pressure,
        friction: args.friction,
        kt_kn: args.kt_kn,
        seed: args.seed,
        kn: args.kn,
        max_seconds: args.max_seconds,
        dimension: if args.dimension == 2 {
            lafield::io::assembly::Dimension::Two
        } else {
            lafield::io::assembly::Dimension::Three
        },
    };
    let start = std::time::Instant::now();
    let assembly = Yade::default()
        .generate(&params, &args.out, &Bars::default())
        .with_context(|| format!("generating {} with YADE", args.out.display()))?;
    let s = network::statistics(&assembly);
    println!(
        "{}: {} particles, {} contacts, {} rattlers, Z = {:.4} (network), phi = {:.4} / {:.4} (all / network), {:.1} s",
        args.out.display(),
        s.particles,
        s.contacts,
        s.rattlers,
        s.z,
        s.solid_fraction_all,
        s.solid_fraction_network,
        start.elapsed().as_secs_f64()
    );
    Ok(())
}

fn run_probe(args: &ProbeArgs) -> Result<()> {
    let engine = args.engine.engine_with_mpi(args.mpi);
    let mut request = match args.strain {
        dem::strain::StrainSpec::Auto => {
            let rule = dem::strain::AutoStrain {
                safety: args.strain_safety,
                ..Default::default()
            };
            if !(rule.safety > 0.0 && rule.safety.is_finite()) {
                return Err(Usage(format!(
                    "--strain-safety {}: must be a positive number",
                    rule.safety
                ))
                .into());
            }
            ProbeRequest::defaults(args.engine, args.kt_kn, rule.cap).with_auto_strain(rule)
        }
        dem::strain::StrainSpec::Fixed(e) => ProbeRequest::defaults(args.engine, args.kt_kn, e),
    };
    if let Some(kn) = args.kn {
        if !(kn > 0.0 && kn.is_finite()) {
            return Err(Usage(format!("--kn {kn}: must be a positive number")).into());
        }
        request.options.variables.insert("kn".into(), json!(kn));
    }
    if let EngineKind::Yade = args.engine {
        request.options.avoid_granular_ratcheting = Some(!args.no_agr);
        if args.prestress {
            request.options.mode = Some(ProbeMode::Prestress);
        }
    } else if args.prestress {
        return Err(Usage(
            "--prestress is YADE's switch: LIGGGHTS probes always start from the prestressed state"
                .into(),
        )
        .into());
    }
    for item in &args.set {
        let (name, value) = item
            .split_once('=')
            .ok_or_else(|| Usage(format!("--set `{item}`: expected NAME=VALUE")))?;
        let value: f64 = value
            .parse()
            .map_err(|_| Usage(format!("--set `{item}`: `{value}` is not a number")))?;
        request
            .options
            .set(name, value)
            .map_err(|e| Usage(format!("--set `{item}`: {e}")))?;
    }
    request.paths = args.paths;
    request.tolerance = args.tolerance.unwrap_or(request.tolerance);
    request.max_steps = args.max_steps.unwrap_or(request.max_steps);
    request.central = !args.one_sided;
    let read = ReadOptions {
        max_gap: args.max_gap.map_or(MaxGap::Detect, MaxGap::Absolute),
        ..Default::default()
    };
    let (mut result, cached) = dem::probe_with(engine.as_ref(), &args.assembly, &request, &read)
        .with_context(|| format!("probing {} with {}", args.assembly.display(), engine.name()))?;
    if cached && dem::record_model(&args.assembly, &mut result, &read)? {
        eprintln!("the engine's own model was added to the cached result");
    }
    meaningful::check(
        &args.assembly.display().to_string(),
        meaningful::probe(&result),
    )?;
    let comparison =
        dem::compare_with_exact_with(&args.assembly, &result, engine.convention(&request), &read)?;
    if args.json {
        let mut v = serde_json::to_value(&result)?;
        v["cached"] = json!(cached);
        v["exact"] = serde_json::to_value(&comparison)?;
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        println!(
            "{} {} probe of {} ({} particles, {} contacts), kt/kn = {}, e = {:e}{}",
            result.engine,
            result.engine_version,
            args.assembly.display(),
            result.particles,
            result.contacts,
            args.kt_kn,
            result.strain,
            if cached { " [cached]" } else { "" }
        );
        if let Some(c) = &result.strain_choice {
            println!(
                "  strain auto: e = {:e} (safety {} × {}; cap {:e}){}",
                c.used,
                c.rule.safety,
                if c.applies.is_empty() {
                    "nothing binds".to_string()
                } else {
                    c.applies.join("; ")
                },
                c.rule.cap,
                if c.retried.is_empty() {
                    String::new()
                } else {
                    format!(", after {} retries", c.retried.len())
                }
            );
        }
        for note in &result.notes {
            println!("  note: {note}");
        }
        // 2D moduli are dimensionless by 1/kn alone (docs/METHOD.md, Two dimensions).
        let planar = Assembly::read_with(&args.assembly, read)
            .is_ok_and(|a| a.dimension() == lafield::io::assembly::Dimension::Two);
        let units = if planar { "/kn" } else { " R/kn" };
        println!(
            "  DEM:   K{units} = {:.7}  G{units} = {:.7}  (residual {:.1e}, {} steps, {:.1} s)",
            result.k, result.g, result.residual, result.steps, result.seconds
        );
        if let (Some(k), Some(g)) = (result.k_iso, result.g_iso) {
            println!("         K_iso = {k:.7}  G_iso = {g:.7}");
        }
        if let Some(m) = &result.model {
            println!(
                "  the engine's own model ({}): K = {:.7} ({:+.2e} rel.), G = {:.7} ({:+.2e} rel.)",
                m.label(),
                m.k,
                result.k / m.k - 1.0,
                m.g,
                result.g / m.g - 1.0
            );
        }
        for c in &comparison {
            println!(
                "  exact ({:?} convention{}{}): K = {:.7} ({:+.2e} rel.), G = {:.7} ({:+.2e} rel.)",
                c.convention,
                match c.spring {
                    lafield::estimate::prestress::Kinematics::Yade { .. } => ", YADE's spring",
                    lafield::estimate::prestress::Kinematics::Projected => "",
                },
                match (c.prestressed, c.engine_network) {
                    (true, true) => ", prestressed, engine's reference network",
                    (true, false) => ", prestressed",
                    (false, true) => ", frozen, engine's reference network",
                    (false, false) => ", frozen",
                },
                c.k,
                result.k / c.k - 1.0,
                c.g,
                result.g / c.g - 1.0
            );
        }
    }
    Ok(())
}
