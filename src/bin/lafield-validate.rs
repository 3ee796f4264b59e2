//! `lafield-validate`: the command line of the lafield harness. Argument parsing and printing only.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand, ValueEnum};
use serde_json::json;

use lafield::io::assembly::Assembly;
use lafield::estimate::budget;
use lafield::io::meaningful;
use lafield::dem::{self, Engine, Paths, ProbeRequest, liggghts::Liggghts, yade::Yade};
use lafield::model::network::{self, Network};
use lafield::estimate::predict::{self, AssemblySummary, PredictOptions};
use lafield::report;
use lafield::report::scene::Scene;
use lafield::io::synth::{self, JammedParams, Lattice};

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
        #[arg(long)]
        assembly: PathBuf,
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
        #[arg(long)]
        assembly: PathBuf,
        #[arg(long, default_value_t = 0.8)]
        kt_kn: f64,
        #[arg(long, default_value = "1..4")]
        shells: String,
        /// Replicate the cell first (a larger N with the same local structure): `n` for n×n×n, or
        /// `a,b,c`.
        #[arg(long, default_value = "1")]
        replicate: String,
        /// Skip the exact global solution (then no deviations are shown).
        #[arg(long)]
        no_exact: bool,
        /// Also run a live YADE frozen probe of the same network and the exact solution under YADE's
        /// convention, and print their cost ratio.
        #[arg(long)]
        yade: bool,
        #[arg(long)]
        json: bool,
        /// Run even if the estimated memory exceeds the memory available now.
        #[arg(long)]
        force: bool,
    },
    /// Combines the slices of `predict --partition I/N` into the LAF moduli (identical to one run).
    Merge {
        #[arg(long)]
        assembly: PathBuf,
        /// The slice files.
        #[arg(required = true)]
        slices: Vec<PathBuf>,
        #[arg(long)]
        json: bool,
    },
    /// The extreme-value table: every estimator at the extremes, each row checked against a bound,
    /// invariance or limit (exit status 1 if any row fails).
    Stability {
        /// Directory holding the bundled fixtures.
        #[arg(long, default_value = "fixtures")]
        fixtures: PathBuf,
        #[arg(long)]
        json: bool,
    },
    /// Runs a scene (default: the bundled one on the bundled fixtures) and writes its report.
    Report {
        /// Scene file (TOML); without it, scenes/default.toml (from disk, else the bundled copy).
        #[arg(long)]
        scene: Option<PathBuf>,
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

#[derive(Args)]
struct PredictArgs {
    #[arg(long)]
    assembly: PathBuf,
    /// One or more stiffness ratios kt/kn (comma-separated or repeated); the assembly is read once.
    #[arg(long, default_value = "0.8", value_delimiter = ',')]
    kt_kn: Vec<f64>,
    /// Shell orders of the local adjustment field: `1..4` (inclusive), `2,3`, `3`, or `none`.
    #[arg(long, default_value = "1..4")]
    shells: String,
    /// Skip the exact global solution.
    #[arg(long)]
    no_exact: bool,
    /// Relative residual of the exact solve.
    #[arg(long, default_value_t = 1e-10)]
    tolerance: f64,
    /// Contact kinematics of the exact solution: paper, mid-overlap (R − δ/2 arms) or yade (AGR).
    #[arg(long, value_enum, default_value = "paper")]
    convention: ConventionArg,
    /// Also the prestressed exact solution, with reference forces from the `fx,fy,fz` columns or from
    /// the overlaps (kn δ, normal only); it needs the `kn` of meta.json.
    #[arg(long, value_enum)]
    prestress: Option<PrestressArg>,
    /// Lever arm of the prestressed solution.
    #[arg(long, value_enum, default_value = "mid-overlap")]
    lever: LeverArg,
    /// Compute only the LAF shells of slice I of N of the centres (`I/N`), written to `--out`; combine
    /// the slices with `merge`.
    #[arg(long, requires = "out")]
    partition: Option<String>,
    /// Where `--partition` writes its slice.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print one JSON object instead of tables.
    #[arg(long)]
    json: bool,
    /// Run even if the estimated memory exceeds the memory available now.
    #[arg(long)]
    force: bool,
}

#[derive(Clone, Copy, ValueEnum)]
enum ConventionArg {
    Paper,
    MidOverlap,
    Yade,
}

#[derive(Clone, Copy, ValueEnum)]
enum PrestressArg {
    Columns,
    Overlaps,
}

#[derive(Clone, Copy, ValueEnum)]
enum LeverArg {
    Radius,
    MidOverlap,
}

#[derive(Clone, Copy, ValueEnum)]
enum EngineName {
    Yade,
    Liggghts,
}

#[derive(Args)]
struct GenerateArgs {
    #[arg(long, value_enum, default_value = "yade")]
    engine: EngineName,
    #[arg(long, default_value_t = 2000)]
    particles: usize,
    /// Target p R̄/kn (the paper's: 0.9e-3, 3e-3, 7e-3, 14e-3).
    #[arg(long, default_value_t = 7e-3)]
    pressure: f64,
    /// Interparticle friction during compression.
    #[arg(long, default_value_t = 0.3)]
    friction: f64,
    #[arg(long, default_value_t = 0.8)]
    kt_kn: f64,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Normal contact stiffness (identical at every contact).
    #[arg(long, default_value_t = 1e5)]
    kn: f64,
    /// Wall-time budget of the DEM run.
    #[arg(long, default_value_t = 3600.0)]
    max_seconds: f64,
    #[arg(long)]
    out: PathBuf,
}

#[derive(Clone, Copy, ValueEnum)]
enum PathsArg {
    /// Isotropic (K) and pure shear (G).
    #[value(name = "k,g")]
    Kg,
    /// All six Mandel strains: the full tensor.
    Full,
}

#[derive(Args)]
struct ProbeArgs {
    #[arg(long, value_enum, default_value = "yade")]
    engine: EngineName,
    #[arg(long)]
    assembly: PathBuf,
    #[arg(long, default_value_t = 0.8)]
    kt_kn: f64,
    #[arg(long, default_value_t = 1e-6)]
    strain: f64,
    #[arg(long, value_enum, default_value = "k,g")]
    paths: PathsArg,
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
    #[arg(long)]
    json: bool,
}

#[derive(Clone, Copy, ValueEnum)]
enum Kind {
    Sc,
    Fcc,
    Jammed,
}

#[derive(Args)]
struct SynthArgs {
    #[arg(long, value_enum)]
    kind: Kind,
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
    /// Jammed: thin the contacts at random down to this coordination number.
    #[arg(long)]
    thin_z: Option<f64>,
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    // Ctrl-C stops at once: every output is atomic, so the guarantee is the one a kill has (io::interrupt).
    lafield::io::interrupt::install().context("installing the Ctrl-C handler")?;
    match cli.command {
        Command::Stats { assembly, json } => stats(&assembly, json),
        Command::Predict(args) => run_predict(&args),
        Command::Synth(args) => run_synth(&args),
        Command::Generate(args) => run_generate(&args),
        Command::Probe(args) => run_probe(&args),
        Command::Bench {
            assembly,
            kt_kn,
            shells,
            replicate,
            no_exact,
            yade,
            json,
            force,
        } => {
            let mut a = read(&assembly)?;
            let copies = parse_replicate(&replicate)?;
            if copies != [1; 3] {
                a = lafield::model::transform::replicate(&a, copies);
            }
            let net = Network::from_assembly(&a);
            let shells = parse_shells(&shells)?;
            fits(
                &format!("bench of {}", assembly.display()),
                budget::for_predict(&net, !no_exact, &shells),
                force,
            )?;
            let mut rows = lafield::studies::bench::run(&net, kt_kn, &shells, !no_exact, !json)?;
            if yade {
                if copies != [1; 3] {
                    bail!("--yade probes the assembly as stored: drop --replicate");
                }
                rows.extend(lafield::studies::bench::against_yade(&assembly, kt_kn)?);
            }
            meaningful::check(
                &assembly.display().to_string(),
                meaningful::bench(
                    &rows,
                    lafield::estimate::exact::ExactOptions::default().tolerance,
                    ProbeRequest::defaults("yade", kt_kn, 1e-6).tolerance,
                ),
            )?;
            if json {
                println!("{}", serde_json::to_string_pretty(&rows)?);
            } else {
                print!("{}", lafield::studies::bench::table(&rows));
                let wall = |name: &str| {
                    rows.iter()
                        .find(|r| r.estimator == name)
                        .map(|r| r.wall_seconds)
                };
                if let (Some(e), Some(y)) = (wall("exact"), wall("yade-probe")) {
                    println!(
                        "YADE frozen probe / exact (paper convention): {:.0}× in wall time; / exact (YADE's convention): {:.0}×",
                        y / e,
                        y / wall("exact-yade").unwrap_or(f64::NAN)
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
            let merged = lafield::estimate::predict::Prediction {
                kt_kn,
                estimates: estimates.clone(),
                shells: Vec::new(),
                exact: None,
            };
            meaningful::check(
                &assembly.display().to_string(),
                meaningful::prediction(&merged, f64::NAN),
            )?;
            if json {
                println!(
                    "{}",
                    serde_json::to_string_pretty(
                        &json!({"kt_kn": kt_kn, "estimates": estimates, "shells": shells})
                    )?
                );
            } else {
                let p = lafield::estimate::predict::Prediction {
                    kt_kn,
                    estimates,
                    shells,
                    exact: None,
                };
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
            let written = report::write(&scene, &out, !no_cache, true, &command)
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

fn stats(dir: &Path, as_json: bool) -> Result<()> {
    let assembly = read(dir)?;
    let s = network::statistics(&assembly);
    if as_json {
        println!("{}", serde_json::to_string_pretty(&s)?);
    } else {
        print!("{}", report::statistics_table(&s));
    }
    Ok(())
}

/// `n` (n×n×n copies) or `a,b,c`, each at least 1.
fn parse_replicate(text: &str) -> Result<[usize; 3]> {
    let parts: Vec<usize> = text
        .split(',')
        .map(|t| t.trim().parse::<usize>())
        .collect::<Result<_, _>>()
        .map_err(|e| anyhow::anyhow!("--replicate {text:?}: {e}"))?;
    let copies = match parts[..] {
        [n] => [n; 3],
        [a, b, c] => [a, b, c],
        _ => anyhow::bail!("--replicate {text:?}: give n or a,b,c"),
    };
    if copies.contains(&0) {
        anyhow::bail!("--replicate {text:?}: every count must be at least 1");
    }
    Ok(copies)
}

fn parse_shells(text: &str) -> Result<Vec<usize>> {
    let text = text.trim();
    if text == "none" || text.is_empty() {
        return Ok(Vec::new());
    }
    let bad = || format!("--shells `{text}`: expected `1..4`, `2,3`, `3` or `none`");
    if let Some((a, b)) = text.split_once("..") {
        let a: usize = a.trim().parse().with_context(bad)?;
        let b: usize = b.trim().trim_start_matches('=').parse().with_context(bad)?;
        if a == 0 || b < a {
            bail!(
                "{}: shell orders start at 1 and the range must not be empty",
                bad()
            );
        }
        return Ok((a..=b).collect());
    }
    let list: Vec<usize> = text
        .split(',')
        .map(|s| s.trim().parse::<usize>())
        .collect::<Result<_, _>>()
        .with_context(bad)?;
    if list.contains(&0) {
        bail!("{}: shell orders start at 1", bad());
    }
    Ok(list)
}

fn run_predict(args: &PredictArgs) -> Result<()> {
    let assembly = read(&args.assembly)?;
    let shells = parse_shells(&args.shells)?;
    if let (Some(part), Some(out)) = (&args.partition, &args.out) {
        let (i, n) = lafield::estimate::partition::parse(part)?;
        if args.kt_kn.len() != 1 || shells.is_empty() {
            bail!("--partition computes LAF shells for one --kt-kn: give one value and --shells");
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
        let slice =
            lafield::estimate::partition::compute(&net, &sha, args.kt_kn[0], &shells, (i, n), !args.json);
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
    let prestress = match args.prestress {
        None => None,
        Some(source) => {
            use lafield::estimate::prestress::{LeverArm, ReferenceForces};
            let kn = assembly
                .meta
                .get("kn")
                .and_then(serde_json::Value::as_f64)
                .context("--prestress needs the `kn` of meta.json (the stiffness the forces were made with)")?;
            let source = match source {
                PrestressArg::Columns => ReferenceForces::Columns,
                PrestressArg::Overlaps => ReferenceForces::Overlaps,
            };
            let forces = lafield::estimate::prestress::reference_forces(&assembly, &network, source, kn)
                .map_err(anyhow::Error::msg)?;
            let lever = match args.lever {
                LeverArg::Radius => LeverArm::Radius,
                LeverArg::MidOverlap => LeverArm::MidOverlap,
            };
            Some((
                forces.into_iter().map(|f| f / kn).collect::<Vec<_>>(),
                lever,
            ))
        }
    };
    let convention = match args.convention {
        ConventionArg::Paper => lafield::model::contact::Convention::Paper,
        ConventionArg::MidOverlap => lafield::model::contact::Convention::MidOverlap,
        ConventionArg::Yade => lafield::model::contact::Convention::Yade,
    };
    let mut cost = budget::for_predict(&network, !args.no_exact, &shells);
    cost.seconds *= args.kt_kn.len() as f64;
    fits(
        &format!("predict on {}", args.assembly.display()),
        cost,
        args.force,
    )?;
    let mut predictions = Vec::new();
    for &kt_kn in &args.kt_kn {
        let mut options = PredictOptions::new(kt_kn, shells.clone());
        options.exact = !args.no_exact;
        options.exact_options.tolerance = args.tolerance;
        options.progress = !args.json;
        options.convention = convention;
        options.prestress = prestress.clone();
        let p = predict::predict(&network, &options).with_context(|| {
            format!("predicting {} at kt/kn = {kt_kn}", args.assembly.display())
        })?;
        meaningful::check(
            &args.assembly.display().to_string(),
            meaningful::prediction(&p, args.tolerance),
        )?;
        if !args.json {
            print!("{}", predict::table(&p, true));
            println!();
        }
        predictions.push(p);
    }
    if args.json {
        let summary = AssemblySummary::from(&stats);
        let value = if predictions.len() == 1 {
            let p = &predictions[0];
            json!({"assembly": summary, "kt_kn": p.kt_kn, "estimates": p.estimates,
                   "shells": p.shells, "exact": p.exact})
        } else {
            json!({"assembly": summary, "predictions": predictions})
        };
        println!("{}", serde_json::to_string_pretty(&value)?);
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
            (
                a,
                json!({"lattice": format!("{kind:?}"), "cells": args.cells, "radius": 1.0,
                       "perturb": args.perturb, "inflate": args.inflate, "seed": args.seed}),
            )
        }
        Kind::Jammed => {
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
            let (mut a, r) = synth::jammed(&params)?;
            let z_full = Network::from_assembly(&a).coordination();
            if let Some(z) = args.thin_z {
                a = synth::thin(&a, z, args.seed);
            }
            (
                a,
                json!({"method": match sizes {
                           synth::Sizes::Bidisperse =>
                               "FIRE minimisation of harmonic soft spheres, radii 1.025/0.975".to_string(),
                           synth::Sizes::PowerLaw { ratio, exponent } => format!(
                               "FIRE minimisation of harmonic soft spheres, radii from r to {ratio} r, number density in ln R ∝ R^-{exponent}, number mean 1"),
                       },
                       "particles": args.particles, "solid_fraction": args.phi, "seed": args.seed,
                       "steps": r.steps, "max_force_over_mean_overlap": r.max_force_ratio,
                       "z_before_thinning": z_full, "thinned_to_z": args.thin_z}),
            )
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
    if let EngineName::Liggghts = args.engine {
        bail!("packings are generated with YADE (--engine yade); LIGGGHTS probes them");
    }
    let params = lafield::dem::yade::GenerateParams {
        particles: args.particles,
        pressure: args.pressure,
        friction: args.friction,
        kt_kn: args.kt_kn,
        seed: args.seed,
        kn: args.kn,
        max_seconds: args.max_seconds,
    };
    let start = std::time::Instant::now();
    let assembly = Yade::default()
        .generate(&params, &args.out, true)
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
    let engine: Box<dyn Engine> = match args.engine {
        EngineName::Yade => Box::new(Yade::default()),
        EngineName::Liggghts => Box::new(Liggghts {
            mpi: args.mpi,
            ..Liggghts::default()
        }),
    };
    let mut request = ProbeRequest::defaults(engine.name(), args.kt_kn, args.strain);
    if let EngineName::Yade = args.engine {
        request
            .options
            .insert("avoid_granular_ratcheting".into(), json!(!args.no_agr));
        if args.prestress {
            request.options.insert("mode".into(), json!("prestress"));
        }
    } else if args.prestress {
        bail!(
            "--prestress is YADE's switch: LIGGGHTS probes always start from the prestressed state"
        );
    }
    for item in &args.set {
        let (name, value) = item
            .split_once('=')
            .with_context(|| format!("--set `{item}`: expected NAME=VALUE"))?;
        let value: f64 = value
            .parse()
            .with_context(|| format!("--set `{item}`: `{value}` is not a number"))?;
        request.options.insert(name.to_string(), json!(value));
    }
    request.paths = match args.paths {
        PathsArg::Kg => Paths::KG,
        PathsArg::Full => Paths::Full,
    };
    request.tolerance = args.tolerance.unwrap_or(request.tolerance);
    request.max_steps = args.max_steps.unwrap_or(request.max_steps);
    request.central = !args.one_sided;
    let (result, cached) = dem::probe(engine.as_ref(), &args.assembly, &request)
        .with_context(|| format!("probing {} with {}", args.assembly.display(), engine.name()))?;
    meaningful::check(
        &args.assembly.display().to_string(),
        meaningful::probe(&result),
    )?;
    let comparison = dem::compare_with_exact(&args.assembly, &result, engine.convention(&request))?;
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
        println!(
            "  DEM:   K R/kn = {:.7}  G R/kn = {:.7}  (residual {:.1e}, {} steps, {:.1} s)",
            result.k, result.g, result.residual, result.steps, result.seconds
        );
        if let (Some(k), Some(g)) = (result.k_iso, result.g_iso) {
            println!("         K_iso = {k:.7}  G_iso = {g:.7}");
        }
        for c in &comparison {
            println!(
                "  exact ({:?} convention{}): K = {:.7} ({:+.2e} rel.), G = {:.7} ({:+.2e} rel.)",
                c.convention,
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
