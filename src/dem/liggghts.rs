//! LIGGGHTS-PUBLIC 3.8.0 (Debian `liggghts`): prestressed probes from the compressed equilibrium, by the
//! input scripts in `liggghts_inputs/` (see its README for the model, layouts and pitfalls).
//!
//! This build has no tension-carrying contact, so the probe starts from the overlapping reference state,
//! relaxes it (tangential springs restart at zero on `read_data`), and measures central differences ±e.
//! The reference network LIGGGHTS ends up with is returned as an assembly: the prestressed exact solution
//! must be evaluated on it, with its forces.

use std::collections::HashSet;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;

use nalgebra::{Matrix3, Vector3};
use serde_json::Value;

use super::{DemError, Engine, EngineOutput, PathResult, ProbeRequest, io_error, run_logged};
use crate::io::assembly::{Assembly, Contact, ExtraColumns, Particle};
use crate::model::contact::Convention;

const SCRIPTS: [(&str, &str); 4] = [
    ("relax.in", include_str!("../../liggghts_inputs/relax.in")),
    ("probe.in", include_str!("../../liggghts_inputs/probe.in")),
    (
        "common_model.in",
        include_str!("../../liggghts_inputs/common_model.in"),
    ),
    ("mref.in", include_str!("../../liggghts_inputs/mref.in")),
];

/// The release the input scripts in `liggghts_inputs/` were written and validated for (its contact model
/// and periodic boundaries differ between releases).
pub const SUPPORTED_VERSION: &str = "LIGGGHTS-PUBLIC 3.8.0";

/// The version in LIGGGHTS's banner `LIGGGHTS (Version LIGGGHTS-PUBLIC 3.8.0, compiled …)`.
pub fn banner_version(text: &str) -> Option<String> {
    let rest = text.split("LIGGGHTS (Version ").nth(1)?;
    let end = rest.find([',', ')'])?;
    Some(rest[..end].trim().to_string())
}

/// The LIGGGHTS engine; `mpi` > 1 runs it under `mpirun -np mpi`.
#[derive(Clone, Debug)]
pub struct Liggghts {
    pub program: PathBuf,
    pub mpi: usize,
}

impl Default for Liggghts {
    fn default() -> Self {
        Self {
            program: PathBuf::from("liggghts"),
            mpi: 1,
        }
    }
}

fn bad_output(path: &Path, message: impl Into<String>) -> DemError {
    DemError::BadOutput {
        program: "liggghts",
        path: path.to_path_buf(),
        message: message.into(),
    }
}

/// The numbers of a one-line `.summary` file after its tag, at least `fields` of them.
fn summary(path: &Path, tag: &str, fields: usize) -> Result<Vec<f64>, DemError> {
    let text = fs::read_to_string(path).map_err(io_error(path))?;
    let rest = text
        .trim()
        .strip_prefix(tag)
        .ok_or_else(|| bad_output(path, format!("expected a line starting with {tag}")))?;
    let values = rest
        .split_whitespace()
        .map(|v| {
            v.parse::<f64>()
                .map_err(|_| bad_output(path, format!("`{v}` is not a number")))
        })
        .collect::<Result<Vec<f64>, DemError>>()?;
    if values.len() < fields {
        return Err(bad_output(
            path,
            format!("{} fields after {tag}, {fields} expected", values.len()),
        ));
    }
    Ok(values)
}

/// The `RELAX_DONE` line of relax.in (layout in its header):
/// `steps res nc delta_min ekin lx ly lz vol s11 s22 s33 s12 s13 s23`.
struct RelaxSummary {
    /// The smallest overlap of the relaxed state.
    delta_min: f64,
    /// The periodic box's edge lengths after the relaxation.
    box_lengths: [f64; 3],
}

impl RelaxSummary {
    fn read(path: &Path) -> Result<Self, DemError> {
        let f = summary(path, "RELAX_DONE", 15)?;
        Ok(Self {
            delta_min: f[3],
            box_lengths: [f[5], f[6], f[7]],
        })
    }
}

/// The `PROBE_DONE` line of probe.in (layout in its header): `e11 e22 e33 steps res nc nc_ramp_min
/// nc_ramp_max delta_min ekin lx ly lz vol s11 s22 s33 s12 s13 s23`.
struct ProbeSummary {
    steps: u64,
    residual: f64,
    /// Contacts at the end, and the fewest and most during the strain ramp.
    contacts: usize,
    contacts_min: usize,
    contacts_max: usize,
    delta_min: f64,
    box_lengths: [f64; 3],
    /// `[s11, s22, s33, s12, s13, s23]` in the units of the kn LIGGGHTS ran with.
    stress: [f64; 6],
}

impl ProbeSummary {
    fn read(path: &Path) -> Result<Self, DemError> {
        let f = summary(path, "PROBE_DONE", 20)?;
        Ok(Self {
            steps: f[3] as u64,
            residual: f[4],
            contacts: f[5] as usize,
            contacts_min: f[6] as usize,
            contacts_max: f[7] as usize,
            delta_min: f[8],
            box_lengths: [f[10], f[11], f[12]],
            stress: [f[14], f[15], f[16], f[17], f[18], f[19]],
        })
    }

    /// The stress tensor per unit kn.
    fn stress_per_kn(&self, kn: f64) -> [[f64; 3]; 3] {
        let [s11, s22, s33, s12, s13, s23] = self.stress.map(|x| x / kn);
        [[s11, s12, s13], [s12, s22, s23], [s13, s23, s33]]
    }
}

/// Rows of a LIGGGHTS dump file (9 header lines).
fn dump_rows(path: &Path) -> Result<Vec<Vec<f64>>, DemError> {
    let text = fs::read_to_string(path).map_err(io_error(path))?;
    text.lines()
        .skip(9)
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            l.split_whitespace()
                .map(|v| {
                    v.parse::<f64>()
                        .map_err(|_| bad_output(path, format!("`{v}` is not a number")))
                })
                .collect()
        })
        .collect()
}

/// Unordered id pairs of a contacts dump.
fn pair_set(rows: &[Vec<f64>]) -> HashSet<(i64, i64)> {
    rows.iter()
        .map(|r| {
            let (a, b) = (r[0] as i64, r[1] as i64);
            (a.min(b), a.max(b))
        })
        .collect()
}

impl Liggghts {
    fn command(&self, script: &Path, vars: &[(&str, String)], log: &Path) -> Command {
        let mut c = if self.mpi > 1 {
            let mut c = Command::new("mpirun");
            c.arg("--allow-run-as-root")
                .arg("-np")
                .arg(self.mpi.to_string())
                .arg(&self.program);
            c
        } else {
            Command::new(&self.program)
        };
        c.arg("-in").arg(script);
        for (k, v) in vars {
            c.arg("-var").arg(k).arg(v);
        }
        c.arg("-log")
            .arg(log)
            .arg("-echo")
            .arg("none")
            .arg("-screen")
            .arg("none");
        c
    }

    fn run(
        &self,
        work: &Path,
        script: &str,
        name: &str,
        vars: &[(&str, String)],
    ) -> Result<(), DemError> {
        let log = work.join(format!("{name}.log"));
        let out = work.join(format!("{name}.stdout"));
        let result = run_logged(
            "liggghts",
            "liggghts",
            self.command(&work.join(script), vars, &log),
            &out,
            |_| {},
        );
        if let Err(DemError::Failed { status, .. }) = &result {
            // LIGGGHTS writes its errors to the -log file, not to stdout: show that tail.
            let text = fs::read_to_string(&log).unwrap_or_default();
            let lines: Vec<&str> = text.lines().collect();
            return Err(DemError::Failed {
                program: "liggghts",
                status: status.clone(),
                log,
                tail: lines[lines.len().saturating_sub(25)..].join("\n"),
            });
        }
        result
    }
}

/// The data file of `read_data` (layout in liggghts_inputs/README.md): atom-ID = index + 1 (public for the
/// import tests, which let LIGGGHTS dump a fixture).
pub fn data_file(a: &Assembly) -> Result<String, DemError> {
    let h = a.cell;
    if (0..3).any(|i| (0..3).any(|j| i != j && h[(i, j)] != 0.0)) {
        return Err(DemError::BadRequest(
            "LIGGGHTS probes need an orthogonal cell (H diagonal): tilted periodic boxes lose their periodic contacts in this build".into(),
        ));
    }
    let mut out = format!(
        "LIGGGHTS data file from a lafield assembly\n\n{} atoms\n1 atom types\n\n0 {:.17e} xlo xhi\n0 {:.17e} ylo yhi\n0 {:.17e} zlo zhi\n\nAtoms\n\n",
        a.particles.len(),
        h[(0, 0)],
        h[(1, 1)],
        h[(2, 2)]
    );
    for (i, p) in a.particles.iter().enumerate() {
        let x = [0, 1, 2].map(|k| p.position[k].rem_euclid(h[(k, k)]));
        out.push_str(&format!(
            "{} 1 {:.17e} 1.0 {:.17e} {:.17e} {:.17e}\n",
            i + 1,
            2.0 * p.radius,
            x[0],
            x[1],
            x[2]
        ));
    }
    Ok(out)
}

/// A relaxed state written by relax.in or probe.in (prefix `name`) as an assembly, with the contact forces
/// as `fx,fy,fz` columns, and the LIGGGHTS atom id of each particle. Atom id k + 1 is particle k of
/// `source` (the data file's numbering; deleted atoms keep their ids).
fn reference_assembly(
    work: &Path,
    name: &str,
    source: &Assembly,
    box_lengths: [f64; 3],
) -> Result<(Assembly, Vec<usize>), DemError> {
    let atoms_path = work.join(format!("{name}.atoms"));
    let atoms = dump_rows(&atoms_path)?;
    let mut present: Vec<(usize, Vector3<f64>)> = Vec::with_capacity(atoms.len());
    for row in &atoms {
        if row.len() < 8 || row[0] < 1.0 || row[0] as usize > source.particles.len() {
            return Err(bad_output(
                &atoms_path,
                format!("bad atom row (id {})", row[0]),
            ));
        }
        present.push((row[0] as usize, Vector3::new(row[1], row[2], row[3])));
    }
    present.sort_by_key(|(id, _)| *id);
    let mut local = vec![usize::MAX; source.particles.len() + 1];
    let particles: Vec<Particle> = present
        .iter()
        .enumerate()
        .map(|(k, (id, x))| {
            local[*id] = k;
            Particle {
                id: source.particles[id - 1].id,
                position: *x,
                radius: source.particles[id - 1].radius,
            }
        })
        .collect();
    let atom_ids: Vec<usize> = present.iter().map(|(id, _)| *id).collect();
    let cell = Matrix3::from_diagonal(&Vector3::from(box_lengths));
    let contacts_path = work.join(format!("{name}.contacts"));
    let mut contacts = Vec::new();
    let mut extra = ExtraColumns {
        names: ["fx", "fy", "fz", "overlap"].map(String::from).to_vec(),
        rows: Vec::new(),
    };
    for row in dump_rows(&contacts_path)? {
        if row.len() < 7 {
            return Err(bad_output(&contacts_path, "short contact row"));
        }
        let lookup = |v: f64| local.get(v as usize).copied().filter(|&k| k != usize::MAX);
        let (Some(p), Some(q)) = (lookup(row[0]), lookup(row[1])) else {
            return Err(bad_output(&contacts_path, "contact to an unknown atom"));
        };
        // Minimum image: the cell is many diameters wide, so the touching image is the nearest one.
        let raw = particles[q].position - particles[p].position;
        let shift = [0, 1, 2].map(|k| -(raw[k] / box_lengths[k]).round() as i32);
        contacts.push(Contact { p, q, shift });
        extra.rows.push(
            [row[3], row[4], row[5], row[6]]
                .map(|v| format!("{v:?}"))
                .to_vec(),
        );
    }
    let mut meta = source.meta.clone();
    meta.insert(
        "provenance_reference".into(),
        Value::from(
            "LIGGGHTS relax.in reference state (positions, contacts and forces after relaxation)",
        ),
    );
    Ok((
        Assembly {
            particles,
            contacts,
            cell,
            meta,
            particle_extra: ExtraColumns::default(),
            contact_extra: extra,
        },
        atom_ids,
    ))
}

impl Engine for Liggghts {
    fn kind(&self) -> super::EngineKind {
        super::EngineKind::Liggghts
    }

    fn convention(&self, _request: &ProbeRequest) -> Convention {
        Convention::MidOverlap
    }

    fn version(&self) -> Result<String, DemError> {
        // `-h` prints the banner and exits without reading an input; stdin closed in case it would. It
        // still opens `log.liggghts` in its working directory: run it in a scratch one, not the user's.
        let tmp = std::env::temp_dir();
        let scratch = tempfile::tempdir().map_err(io_error(&tmp))?;
        let out = Command::new(&self.program)
            .arg("-h")
            .current_dir(scratch.path())
            .stdin(std::process::Stdio::null())
            .output()
            .map_err(|e| super::spawn_error("liggghts", "liggghts", e))?;
        let text = String::from_utf8_lossy(&out.stdout);
        let found = banner_version(&text).ok_or_else(|| {
            bad_output(
                &self.program,
                format!(
                    "no `LIGGGHTS (Version …)` banner in the output of `-h`: {}",
                    text.lines().next().unwrap_or("(nothing)")
                ),
            )
        })?;
        if found != SUPPORTED_VERSION {
            return Err(DemError::Unsupported {
                program: "liggghts",
                found,
                expected: SUPPORTED_VERSION,
            });
        }
        Ok(found)
    }

    fn probe_paths(
        &self,
        assembly: &Assembly,
        request: &ProbeRequest,
        directions: &[[f64; 6]],
        work: &Path,
    ) -> Result<EngineOutput, DemError> {
        // LIGGGHTS re-detects the contacts from the overlaps and restarts the tangential springs, so it
        // needs no recorded forces; without a recorded kn it runs with kn = 1 (moduli are dimensionless).
        let (kn, kn_note) = request.contact_kn(assembly);
        let mut notes: Vec<String> = kn_note.into_iter().collect();
        if directions
            .iter()
            .any(|d| d[3] != 0.0 || d[4] != 0.0 || d[5] != 0.0)
        {
            return Err(DemError::BadRequest(
                "LIGGGHTS: only diagonal strain paths (--paths k,g); shear paths need a tilted box, which loses periodic contacts in this build".into(),
            ));
        }
        for (name, text) in SCRIPTS {
            let path = work.join(name);
            fs::write(&path, text).map_err(io_error(&path))?;
        }
        let model = model_variables(request, kn)?;
        let mut reference = self.relaxed_reference(work, assembly, &model)?;
        // Its forces are in units of the kn LIGGGHTS ran with: record it beside them.
        reference.assembly.meta.insert("kn".into(), Value::from(kn));
        let mut choice = strain_choice(request, assembly, &reference)?;
        let mut e = choice.as_ref().map_or(request.strain, |c| c.chosen);
        let mut attempt = 0;
        let paths = loop {
            match self.paths_at(work, &reference, &model, directions, e, kn)? {
                Ok(paths) => break paths,
                Err(change) => {
                    let Some(c) = choice.as_mut().filter(|c| attempt < c.rule.retries) else {
                        return Err(DemError::BadRequest(format!(
                            "{change} at strain {e:e}: result refused; use a smaller --strain{}",
                            if choice.is_some() {
                                " (the retries of --strain auto are used up)"
                            } else {
                                " or --strain auto"
                            }
                        )));
                    };
                    attempt += 1;
                    let why = format!(
                        "{change} at strain {e:e}: retry {attempt} at {:e}",
                        e / 10.0
                    );
                    eprintln!("liggghts probe: {why}");
                    c.retried.push(why);
                    e /= 10.0;
                    c.used = e;
                }
            }
        };
        if let Some(c) = &choice {
            notes.extend(c.retried.iter().cloned());
        }
        Ok(EngineOutput {
            paths,
            version: self.version()?,
            reference: Some(reference.assembly),
            prestress: true,
            strain: e,
            strain_choice: choice,
            notes,
        })
    }
}

/// The relaxed, rattler-free state LIGGGHTS probes: its files' prefix in the work directory, as an
/// assembly with its forces, its contact pairs (atom ids) and its smallest overlap.
struct Reference {
    prefix: String,
    assembly: Assembly,
    pairs: HashSet<(i64, i64)>,
    delta_min: f64,
}

/// The scripts' model variables: the springs (kn, kt = kt/kn · kn), the relaxation's tolerance and step
/// budget, and the request's engine options (the scripts' own variables damping, visc, dtfac, chunk,
/// nramp).
fn model_variables(
    request: &ProbeRequest,
    kn: f64,
) -> Result<Vec<(&'static str, String)>, DemError> {
    let mut model = vec![
        ("kn", format!("{kn:e}")),
        ("kt", format!("{:e}", kn * request.kt_kn)),
        ("tol", format!("{:e}", request.tolerance)),
        ("maxsteps", request.max_steps.to_string()),
    ];
    for (k, v) in request.options.script_map() {
        let name = ["damping", "visc", "dtfac", "chunk", "nramp"]
            .into_iter()
            .find(|n| *n == k)
            .ok_or_else(|| {
                DemError::BadRequest(format!(
                    "LIGGGHTS has no option `{k}` (damping, visc, dtfac, chunk, nramp)"
                ))
            })?;
        let value = match v {
            Value::String(s) => s,
            other => other.to_string(),
        };
        model.push((name, value));
    }
    Ok(model)
}

/// `--strain auto`'s choice on LIGGGHTS's own relaxed reference (its overlaps and gaps both bind); for
/// an explicit strain, `None` after checking it stays below the one that opens the smallest overlap.
fn strain_choice(
    request: &ProbeRequest,
    assembly: &Assembly,
    reference: &Reference,
) -> Result<Option<super::strain::StrainChoice>, DemError> {
    if let Some(rule) = &request.auto_strain {
        let m = super::strain::margins(&reference.assembly);
        let c = super::strain::choose(rule, &m, super::strain::Binding::OverlapAndGap).map_err(
            |msg| {
                DemError::BadRequest(format!(
                    "--strain auto on LIGGGHTS's relaxed reference: {msg}"
                ))
            },
        )?;
        return Ok(Some(c));
    }
    let rmean =
        assembly.particles.iter().map(|p| p.radius).sum::<f64>() / assembly.particles.len() as f64;
    let delta_min = reference.delta_min;
    let bound = delta_min / (2.0 * rmean);
    if request.strain > 0.1 * bound {
        return Err(DemError::BadRequest(format!(
            "strain {:e} is too large for this network: its smallest overlap {delta_min:e} opens at a strain of about {bound:e}; use --strain below {:e} (or --strain auto)",
            request.strain,
            0.1 * bound
        )));
    }
    Ok(None)
}

impl Liggghts {
    /// Relaxes the given state (relax.in), then prunes its rattlers until there are none.
    ///
    /// LIGGGHTS re-detects contacts from the overlaps and restarts the tangential springs at zero, so a
    /// few contacts open on the first relaxation and a particle can become a rattler. Its zero modes
    /// would drift during the probe and it is not in the paper's network: delete it inside LIGGGHTS
    /// (probe.in with zero strain and a `rattlers` group), which keeps the other springs, and relax
    /// again, until the network is rattler-free.
    fn relaxed_reference(
        &self,
        work: &Path,
        assembly: &Assembly,
        model: &[(&'static str, String)],
    ) -> Result<Reference, DemError> {
        let indir = work.display().to_string();
        let data = work.join("ref.lmpdata");
        fs::write(&data, data_file(assembly)?).map_err(io_error(&data))?;
        let mut vars = vec![
            ("indir", indir.clone()),
            ("data", data.display().to_string()),
            ("out", work.join("ref").display().to_string()),
        ];
        vars.extend(model.iter().cloned());
        self.run(work, "relax.in", "relax", &vars)?;
        let relaxed = RelaxSummary::read(&work.join("ref.summary"))?;
        let mut delta_min = relaxed.delta_min;
        let mut prefix = "ref".to_string();
        let (mut state, mut atom_ids) =
            reference_assembly(work, &prefix, assembly, relaxed.box_lengths)?;
        let mut round = 0;
        loop {
            let is_rattler = crate::model::network::rattlers(&state);
            if !is_rattler.contains(&true) {
                break;
            }
            round += 1;
            if round > 20 {
                return Err(DemError::BadRequest(
                    "LIGGGHTS's reference network kept producing rattlers after 20 prunings".into(),
                ));
            }
            let ids: Vec<String> = atom_ids
                .iter()
                .zip(&is_rattler)
                .filter(|(_, r)| **r)
                .map(|(id, _)| id.to_string())
                .collect();
            let group = work.join(format!("prune{round}.in"));
            fs::write(&group, format!("group rattlers id {}\n", ids.join(" ")))
                .map_err(io_error(&group))?;
            let next = format!("prune{round}");
            let mut vars = vec![
                ("indir", indir.clone()),
                ("ref", work.join(&prefix).display().to_string()),
                ("out", work.join(&next).display().to_string()),
                ("prune", group.display().to_string()),
                ("doprune", "1".to_string()),
            ];
            vars.extend(model.iter().cloned());
            self.run(work, "probe.in", &next, &vars)?;
            let pruned = ProbeSummary::read(&work.join(format!("{next}.summary")))?;
            delta_min = pruned.delta_min;
            prefix = next;
            (state, atom_ids) = reference_assembly(work, &prefix, assembly, pruned.box_lengths)?;
        }
        let pairs = pair_set(&dump_rows(&work.join(format!("{prefix}.contacts")))?);
        Ok(Reference {
            prefix,
            assembly: state,
            pairs,
            delta_min,
        })
    }
}

impl Liggghts {
    /// Runs every path at strain `e` from the reference; `Ok(Err(why))` when the contact set changed
    /// (the caller may retry smaller).
    fn paths_at(
        &self,
        work: &Path,
        reference: &Reference,
        model: &[(&'static str, String)],
        directions: &[[f64; 6]],
        e: f64,
        kn: f64,
    ) -> Result<Result<Vec<PathResult>, String>, DemError> {
        let reference_contacts = reference.pairs.len();
        let mut paths = Vec::new();
        for (k, d) in directions.iter().enumerate() {
            let name = format!("path{k}");
            let mut vars = vec![
                ("indir", work.display().to_string()),
                ("ref", work.join(&reference.prefix).display().to_string()),
                ("out", work.join(&name).display().to_string()),
                ("e11", format!("{:e}", d[0] * e)),
                ("e22", format!("{:e}", d[1] * e)),
                ("e33", format!("{:e}", d[2] * e)),
            ];
            vars.extend(model.iter().cloned());
            let start = std::time::Instant::now();
            self.run(work, "probe.in", &name, &vars)?;
            let f = ProbeSummary::read(&work.join(format!("{name}.summary")))?;
            let pairs = pair_set(&dump_rows(&work.join(format!("{name}.contacts")))?);
            let steady = f.contacts_min == f.contacts && f.contacts_max == f.contacts;
            if f.contacts != reference_contacts || !steady || pairs != reference.pairs {
                return Ok(Err(format!(
                    "the contact set changed during probe {k} ({reference_contacts} contacts in the reference, {}..{} during the probe)",
                    f.contacts_min, f.contacts_max
                )));
            }
            paths.push(PathResult {
                strain: d.map(|x| x * e),
                stress: f.stress_per_kn(kn),
                residual: f.residual,
                steps: f.steps,
                seconds: start.elapsed().as_secs_f64(),
            });
        }
        Ok(Ok(paths))
    }
}

#[cfg(test)]
mod version_tests {
    use super::*;

    /// A stand-in program that prints `banner` for `-h`, like LIGGGHTS does.
    fn fake(dir: &Path, banner: &str) -> PathBuf {
        use std::os::unix::fs::PermissionsExt;
        let path = dir.join("liggghts");
        fs::write(&path, format!("#!/bin/sh\necho '{banner}'\n")).unwrap();
        fs::set_permissions(&path, fs::Permissions::from_mode(0o755)).unwrap();
        path
    }

    #[test]
    fn the_banner_gives_the_version() {
        let text =
            "LIGGGHTS (Version LIGGGHTS-PUBLIC 3.8.0, compiled 2022-01-26-19:42:32 by buildd)\n";
        assert_eq!(
            banner_version(text).as_deref(),
            Some("LIGGGHTS-PUBLIC 3.8.0")
        );
        assert_eq!(banner_version("LAMMPS (29 Oct 2020)"), None);
    }

    #[test]
    fn a_missing_or_different_liggghts_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let missing = Liggghts {
            program: dir.path().join("nowhere"),
            mpi: 1,
        };
        assert!(matches!(
            missing.version(),
            Err(DemError::NotInstalled { .. })
        ));
        let other = Liggghts {
            program: fake(
                dir.path(),
                "LIGGGHTS (Version LIGGGHTS-PUBLIC 3.7.0, compiled x)",
            ),
            mpi: 1,
        };
        match other.version() {
            Err(DemError::Unsupported { found, .. }) => assert_eq!(found, "LIGGGHTS-PUBLIC 3.7.0"),
            r => panic!("expected Unsupported, got {r:?}"),
        }
        let right = Liggghts {
            program: fake(
                dir.path(),
                "LIGGGHTS (Version LIGGGHTS-PUBLIC 3.8.0, compiled x)",
            ),
            mpi: 1,
        };
        assert_eq!(right.version().unwrap(), SUPPORTED_VERSION);
    }

    #[cfg(feature = "external-dem")]
    #[test]
    fn the_installed_liggghts_is_the_supported_one() {
        assert_eq!(Liggghts::default().version().unwrap(), SUPPORTED_VERSION);
    }
}
