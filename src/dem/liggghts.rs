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
use crate::assembly::{Assembly, Contact, ExtraColumns, Particle};
use crate::contact::Convention;

const SCRIPTS: [(&str, &str); 4] = [
    ("relax.in", include_str!("../../liggghts_inputs/relax.in")),
    ("probe.in", include_str!("../../liggghts_inputs/probe.in")),
    (
        "common_model.in",
        include_str!("../../liggghts_inputs/common_model.in"),
    ),
    ("mref.in", include_str!("../../liggghts_inputs/mref.in")),
];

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

/// The numbers of a one-line `.summary` file after its tag.
fn summary(path: &Path, tag: &str) -> Result<Vec<f64>, DemError> {
    let text = fs::read_to_string(path).map_err(io_error(path))?;
    let rest = text
        .trim()
        .strip_prefix(tag)
        .ok_or_else(|| bad_output(path, format!("expected a line starting with {tag}")))?;
    rest.split_whitespace()
        .map(|v| {
            v.parse::<f64>()
                .map_err(|_| bad_output(path, format!("`{v}` is not a number")))
        })
        .collect()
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

/// The data file of `read_data` (layout in liggghts_inputs/README.md): atom-ID = index + 1.
fn data_file(a: &Assembly) -> Result<String, DemError> {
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

/// The reference state after `relax.in` as an assembly, with the contact forces as `fx,fy,fz` columns.
fn reference_assembly(
    work: &Path,
    source: &Assembly,
    box_lengths: [f64; 3],
) -> Result<Assembly, DemError> {
    let atoms_path = work.join("ref.atoms");
    let atoms = dump_rows(&atoms_path)?;
    let mut particles = vec![None; source.particles.len()];
    for row in &atoms {
        if row.len() < 8 {
            return Err(bad_output(&atoms_path, "short atom row"));
        }
        let index = row[0] as usize - 1;
        let slot = particles
            .get_mut(index)
            .ok_or_else(|| bad_output(&atoms_path, format!("unknown atom id {}", row[0])))?;
        *slot = Some(Particle {
            id: source.particles[index].id,
            position: Vector3::new(row[1], row[2], row[3]),
            radius: source.particles[index].radius,
        });
    }
    let particles: Vec<Particle> = particles
        .into_iter()
        .collect::<Option<_>>()
        .ok_or_else(|| bad_output(&atoms_path, "an atom is missing"))?;
    let cell = Matrix3::from_diagonal(&Vector3::from(box_lengths));
    let contacts_path = work.join("ref.contacts");
    let mut contacts = Vec::new();
    let mut extra = ExtraColumns {
        names: ["fx", "fy", "fz", "overlap"].map(String::from).to_vec(),
        rows: Vec::new(),
    };
    for row in dump_rows(&contacts_path)? {
        if row.len() < 7 {
            return Err(bad_output(&contacts_path, "short contact row"));
        }
        let (p, q) = (row[0] as usize - 1, row[1] as usize - 1);
        if p >= particles.len() || q >= particles.len() {
            return Err(bad_output(&contacts_path, "contact to an unknown atom"));
        }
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
    Ok(Assembly {
        particles,
        contacts,
        cell,
        meta,
        particle_extra: ExtraColumns::default(),
        contact_extra: extra,
    })
}

impl Engine for Liggghts {
    fn name(&self) -> &'static str {
        "liggghts"
    }

    fn convention(&self, _request: &ProbeRequest) -> Convention {
        Convention::MidOverlap
    }

    fn version(&self) -> Result<String, DemError> {
        Ok("LIGGGHTS-PUBLIC 3.8.0".into())
    }

    fn probe_paths(
        &self,
        assembly: &Assembly,
        request: &ProbeRequest,
        directions: &[[f64; 6]],
        work: &Path,
    ) -> Result<EngineOutput, DemError> {
        let kn = assembly.meta.get("kn").and_then(Value::as_f64).ok_or_else(|| {
            DemError::BadRequest(
                "LIGGGHTS probes start from the compressed state: meta.json needs the `kn` the packing was made with".into(),
            )
        })?;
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
        let mut model = vec![
            ("kn", format!("{kn:e}")),
            ("kt", format!("{:e}", kn * request.kt_kn)),
            ("tol", format!("{:e}", request.tolerance)),
            ("maxsteps", request.max_steps.to_string()),
        ];
        // Engine options are the scripts' own variables (damping, visc, dtfac, chunk, nramp).
        for (k, v) in &request.options {
            let name = ["damping", "visc", "dtfac", "chunk", "nramp"]
                .into_iter()
                .find(|n| n == k)
                .ok_or_else(|| {
                    DemError::BadRequest(format!(
                        "LIGGGHTS has no option `{k}` (damping, visc, dtfac, chunk, nramp)"
                    ))
                })?;
            let value = match v {
                Value::String(s) => s.clone(),
                other => other.to_string(),
            };
            model.push((name, value));
        }
        let indir = work.display().to_string();
        // LIGGGHTS re-detects contacts from the overlaps and restarts the tangential springs at zero, so a
        // few contacts open on the first relaxation and a particle can become a rattler. Its zero modes
        // would drift during the probe and it is not in the paper's network: remove it and relax again.
        let mut current = assembly.clone();
        let mut s = Vec::new();
        let mut reference = None;
        for _round in 0..12 {
            let data = work.join("ref.lmpdata");
            fs::write(&data, data_file(&current)?).map_err(io_error(&data))?;
            let mut vars = vec![
                ("indir", indir.clone()),
                ("data", data.display().to_string()),
                ("out", work.join("ref").display().to_string()),
            ];
            vars.extend(model.iter().cloned());
            self.run(work, "relax.in", "relax", &vars)?;
            s = summary(&work.join("ref.summary"), "RELAX_DONE")?;
            if s.len() < 15 {
                return Err(bad_output(&work.join("ref.summary"), "too few fields"));
            }
            let state = reference_assembly(work, &current, [s[5], s[6], s[7]])?;
            let is_rattler = crate::network::rattlers(&state);
            if !is_rattler.contains(&true) {
                reference = Some(state);
                break;
            }
            current = Assembly {
                particles: state
                    .particles
                    .iter()
                    .zip(&is_rattler)
                    .filter(|(_, r)| !**r)
                    .map(|(p, _)| p.clone())
                    .collect(),
                contacts: Vec::new(),
                cell: state.cell,
                meta: state.meta.clone(),
                particle_extra: ExtraColumns::default(),
                contact_extra: ExtraColumns::default(),
            };
        }
        let reference = reference.ok_or_else(|| {
            DemError::BadRequest(
                "LIGGGHTS's reference network kept producing rattlers after 12 relaxations".into(),
            )
        })?;
        let ref_pairs = pair_set(&dump_rows(&work.join("ref.contacts"))?);
        let reference_contacts = ref_pairs.len();
        // A probe must stay below the strain that opens or closes a contact; the smallest overlap bounds it.
        let delta_min = s[3];
        let rmean = assembly.particles.iter().map(|p| p.radius).sum::<f64>()
            / assembly.particles.len() as f64;
        let bound = delta_min / (2.0 * rmean);
        if request.strain > 0.1 * bound {
            return Err(DemError::BadRequest(format!(
                "strain {:e} is too large for this network: its smallest overlap {delta_min:e} opens at a strain of about {bound:e}; use --strain below {:e}",
                request.strain,
                0.1 * bound
            )));
        }
        let mut paths = Vec::new();
        for (k, d) in directions.iter().enumerate() {
            let name = format!("path{k}");
            let mut vars = vec![
                ("indir", indir.clone()),
                ("ref", work.join("ref").display().to_string()),
                ("out", work.join(&name).display().to_string()),
                ("e11", format!("{:e}", d[0] * request.strain)),
                ("e22", format!("{:e}", d[1] * request.strain)),
                ("e33", format!("{:e}", d[2] * request.strain)),
            ];
            vars.extend(model.iter().cloned());
            let start = std::time::Instant::now();
            self.run(work, "probe.in", &name, &vars)?;
            let sp = work.join(format!("{name}.summary"));
            let f = summary(&sp, "PROBE_DONE")?;
            if f.len() < 20 {
                return Err(bad_output(&sp, "too few fields"));
            }
            let (nc, nc_min, nc_max) = (f[5] as usize, f[6] as usize, f[7] as usize);
            let pairs = pair_set(&dump_rows(&work.join(format!("{name}.contacts")))?);
            if nc != reference_contacts || nc_min != nc || nc_max != nc || pairs != ref_pairs {
                return Err(DemError::BadRequest(format!(
                    "the contact set changed during probe {k} ({reference_contacts} contacts in the reference, {nc_min}..{nc_max} during the probe): result refused; use a smaller --strain"
                )));
            }
            let sig = [f[14], f[15], f[16], f[17], f[18], f[19]].map(|x| x / kn);
            paths.push(PathResult {
                strain: d.map(|x| x * request.strain),
                stress: [
                    [sig[0], sig[3], sig[4]],
                    [sig[3], sig[1], sig[5]],
                    [sig[4], sig[5], sig[2]],
                ],
                residual: f[4],
                steps: f[3] as u64,
                seconds: start.elapsed().as_secs_f64(),
            });
        }
        Ok(EngineOutput {
            paths,
            version: self.version()?,
            reference: Some(reference),
            prestress: true,
        })
    }
}
