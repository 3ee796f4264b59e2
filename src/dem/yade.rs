//! YADE (Debian `yade`, 2023.02a): packing generation and frozen-contact probes, by the scripts in
//! `yade_scripts/` run headless as `yade -n -j1 -x script.py params.json`.
//!
//! The scripts are compiled into the binary and written next to their parameter file at run time, so the
//! harness runs from any directory and always runs the scripts it was built with.

use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;

use serde::Deserialize;
use serde_json::{Value, json};

use super::{DemError, Engine, EngineOutput, PathResult, ProbeRequest, io_error, run_logged};
use crate::io::assembly::{Assembly, Dimension};
use crate::model::contact::Convention;

const GENERATE_PY: &str = include_str!("../../yade_scripts/generate.py");
const PROBE_PY: &str = include_str!("../../yade_scripts/probe.py");

/// The YADE engine.
#[derive(Clone, Debug)]
pub struct Yade {
    pub program: PathBuf,
}

impl Default for Yade {
    fn default() -> Self {
        Self {
            program: PathBuf::from("yade"),
        }
    }
}

/// Parameters of a packing generation (isotropic frictional compression).
#[derive(Clone, Debug)]
pub struct GenerateParams {
    pub particles: usize,
    /// Target `p R̄ / kn`.
    pub pressure: f64,
    pub friction: f64,
    pub kt_kn: f64,
    pub seed: u64,
    pub kn: f64,
    pub max_seconds: f64,
    /// Spheres, or disks (YADE spheres held in the plane: yade_scripts/generate.py, *Two dimensions*).
    pub dimension: Dimension,
}

#[derive(Deserialize)]
struct ProbeOutput {
    engine_version: String,
    paths: Vec<RawPath>,
    /// The strain probe.py used (its own choice with `auto_safety`).
    #[serde(default)]
    strain_used: Option<f64>,
    #[serde(default)]
    reference_min_overlap_ratio: Option<f64>,
    /// Prestress mode: the relaxed reference state every path probed.
    #[serde(default)]
    reference_state: Option<ReferenceState>,
}

#[derive(Deserialize)]
struct ReferenceState {
    positions: Vec<[f64; 3]>,
    forces: Vec<[f64; 3]>,
}

/// The state YADE probed as an assembly: `network` with the relaxed positions and forces (units of the
/// probe's kn = 1), so the prestressed solution can be evaluated on exactly it.
fn reference_assembly(
    network: &Assembly,
    state: &ReferenceState,
    out: &Path,
) -> Result<Assembly, DemError> {
    if state.positions.len() != network.particles.len()
        || state.forces.len() != network.contacts.len()
    {
        return Err(DemError::BadOutput {
            program: "yade",
            path: out.to_path_buf(),
            message: format!(
                "reference state of {} particles and {} contacts for a network of {} and {}",
                state.positions.len(),
                state.forces.len(),
                network.particles.len(),
                network.contacts.len()
            ),
        });
    }
    let mut a = network.clone();
    for (p, x) in a.particles.iter_mut().zip(&state.positions) {
        p.position = nalgebra::Vector3::from(*x);
    }
    let mut rows = Vec::with_capacity(a.contacts.len());
    for (c, f) in a.contacts.iter().zip(&state.forces) {
        let overlap = a.particles[c.p].radius + a.particles[c.q].radius - a.branch(c).norm();
        rows.push(
            [f[0], f[1], f[2], overlap]
                .map(|v| format!("{v:?}"))
                .to_vec(),
        );
    }
    a.contact_extra = crate::io::assembly::ExtraColumns {
        names: ["fx", "fy", "fz", "overlap"].map(String::from).to_vec(),
        rows,
    };
    a.meta.insert("kn".into(), json!(1.0));
    a.meta.insert(
        "provenance_reference".into(),
        json!("YADE probe.py reference state (positions and forces after its reference relaxation, kn = 1)"),
    );
    Ok(a)
}

#[derive(Deserialize)]
struct RawPath {
    strain: [f64; 6],
    stress: [[f64; 3]; 3],
    residual: f64,
    steps: u64,
    seconds: f64,
    /// Contacts in compression in the reference and in tension at the end (prestress mode).
    #[serde(default)]
    opened_contacts: u64,
}

impl Yade {
    fn command(&self, script: &Path, params: &Path) -> Command {
        let mut c = Command::new(&self.program);
        // Headless, one thread: on 2 cores -j2 was 10–30× slower (docs/METHOD.md, DEM engines and their conventions).
        c.arg("-n").arg("-j1").arg("-x").arg(script).arg(params);
        c
    }

    /// Generates a packing into `out`, written to a temporary sibling first and renamed when complete.
    pub fn generate(
        &self,
        params: &GenerateParams,
        out: &Path,
        progress: &dyn crate::progress::Progress,
    ) -> Result<Assembly, DemError> {
        if params.particles < 4 || !params.particles.is_multiple_of(2) {
            return Err(DemError::BadRequest(format!(
                "--particles {}: an even number ≥ 4 is needed (equal numbers of the two radii)",
                params.particles
            )));
        }
        if !(params.pressure > 0.0 && params.pressure < 0.1) {
            let what = match params.dimension {
                Dimension::Two => "p/kn (2D)",
                Dimension::Three => "p R̄/kn",
            };
            return Err(DemError::BadRequest(format!(
                "--pressure {}: {what} must be in (0, 0.1)",
                params.pressure
            )));
        }
        // One generation per output at a time; a killed one's half-written directory goes first.
        let lock = crate::io::lock::EntryLock::acquire(out, |_| {
            eprintln!("waiting for another run generating {}", out.display())
        })
        .map_err(io_error(out))?;
        lock.remove_stale_temporaries(out);
        let work = crate::io::workdir::WorkDir::new().map_err(io_error(&std::env::temp_dir()))?;
        let script = work.path().join("generate.py");
        fs::write(&script, GENERATE_PY).map_err(io_error(&script))?;
        let raw = work.path().join("assembly");
        let json_path = work.path().join("params.json");
        let mut p = json!({
            "n": params.particles, "pressure": params.pressure, "friction": params.friction,
            "kt_kn": params.kt_kn, "seed": params.seed, "kn": params.kn,
            "out": raw, "max_seconds": params.max_seconds,
        });
        // Only in 2D: a 3D run keeps the parameter file (and the provenance) it always had.
        if params.dimension == Dimension::Two {
            p["dimension"] = json!(2);
        }
        fs::write(&json_path, p.to_string()).map_err(io_error(&json_path))?;
        progress.start("yade", 0);
        let target = params.pressure;
        let log = work.path().join("yade.log");
        let result = run_logged(
            "yade",
            "yade",
            self.command(&script, &json_path),
            &log,
            |line| {
                if let Some(rest) = line.strip_prefix("PROGRESS ") {
                    let f: Vec<&str> = rest.split_whitespace().collect();
                    if f.len() == 3 {
                        progress.message(&format!(
                            "step {}, p R/kn = {} (target {target:e}), unbalanced {}",
                            f[0], f[1], f[2]
                        ));
                    }
                }
            },
        );
        progress.finish();
        result?;
        // Read back through the validating reader before anything is published.
        let mut assembly = Assembly::read(&raw)?;
        if let Some(Value::Object(prov)) = assembly.meta.get_mut("provenance") {
            prov.insert("lafield".into(), json!(env!("CARGO_PKG_VERSION")));
            prov.insert(
                "command".into(),
                json!(std::env::args().collect::<Vec<_>>().join(" ")),
            );
        }
        assembly.write_atomic(out)?;
        Ok(assembly)
    }
}

impl Engine for Yade {
    fn kind(&self) -> super::EngineKind {
        super::EngineKind::Yade
    }

    fn convention(&self, request: &ProbeRequest) -> Convention {
        if request.options.avoid_granular_ratcheting() {
            Convention::Yade
        } else {
            Convention::MidOverlap
        }
    }

    fn version(&self) -> Result<String, DemError> {
        let out = Command::new(&self.program)
            .arg("--version")
            .output()
            .map_err(|e| super::spawn_error("yade", "yade", e))?;
        Ok(String::from_utf8_lossy(&out.stdout).trim().to_string())
    }

    fn probe_paths(
        &self,
        assembly: &Assembly,
        request: &ProbeRequest,
        directions: &[[f64; 6]],
        work: &Path,
    ) -> Result<EngineOutput, DemError> {
        let prestress = request.options.prestress();
        let mut notes = Vec::new();
        let dir = work.join("network");
        let mut choice = None;
        let network = if prestress {
            // The reference forces in the units of the kn they were made with (probe.py rescales them).
            let (kn, note) = request.contact_kn(assembly);
            notes.extend(note);
            let (network, note) = super::forces::with_reference_forces(assembly, kn)?;
            notes.extend(note);
            network
        } else {
            assembly.clone()
        };
        network.write(&dir)?;
        if let Some(rule) = &request.auto_strain {
            // Frozen: no collider and unbreakable force-free contacts, nothing can change (the cap
            // applies). Prestressed: probe.py takes min δ/|l| after its own reference relaxation; the
            // listed state's margins are recorded here for comparison.
            let binding = if prestress {
                super::strain::Binding::Overlap
            } else {
                super::strain::Binding::Nothing
            };
            let c = super::strain::choose(rule, &super::strain::margins(assembly), binding)
                .map_err(|m| DemError::BadRequest(format!("--strain auto: {m}")))?;
            choice = Some(c);
        }
        let script = work.join("probe.py");
        fs::write(&script, PROBE_PY).map_err(io_error(&script))?;
        let out = work.join("result.json");
        // Prestressed: probe.py lowers the cap on the state it probes, after its own relaxation.
        let mut e = match (&choice, prestress) {
            (Some(c), true) => c.rule.cap,
            (Some(c), false) => c.chosen,
            (None, _) => request.strain,
        };
        let mut auto_safety = match (&choice, prestress) {
            (Some(c), true) => c.rule.safety,
            _ => 0.0,
        };
        let mut attempt = 0;
        loop {
            let parsed = self.run_probe_py(
                work,
                &script,
                &dir,
                &out,
                request,
                directions,
                e,
                auto_safety,
            )?;
            let used = parsed.strain_used.unwrap_or(e);
            let opened: u64 = parsed.paths.iter().map(|p| p.opened_contacts).sum();
            if let Some(c) = choice.as_mut() {
                if attempt == 0 {
                    c.chosen = used;
                    if let Some(r) = parsed.reference_min_overlap_ratio {
                        c.applies = vec![format!(
                            "smallest overlap δ/|l| = {r:e} after YADE's reference relaxation"
                        )];
                    }
                }
                c.used = used;
            }
            if opened > 0 {
                let auto = choice.is_some();
                let why = format!(
                    "{opened} contact(s) went from compression to tension during the probe at strain {used:e}"
                );
                match choice.as_mut().filter(|c| attempt < c.rule.retries) {
                    Some(c) => {
                        attempt += 1;
                        let why = format!("{why}: retry {attempt} at {:e}", used / 10.0);
                        eprintln!("yade probe: {why}");
                        c.retried.push(why);
                        e = used / 10.0;
                        auto_safety = 0.0;
                        continue;
                    }
                    None if auto => {
                        return Err(DemError::BadRequest(format!(
                            "{why}: result refused (the retries of --strain auto are used up); use a smaller --strain"
                        )));
                    }
                    None => notes.push(format!(
                        "{why} (their springs carried tension, which a real contact could not)"
                    )),
                }
            }
            if let Some(c) = &choice {
                notes.extend(c.retried.iter().cloned());
            }
            let reference = match (&parsed.reference_state, prestress) {
                (Some(state), true) => Some(reference_assembly(&network, state, &out)?),
                _ => None,
            };
            let mut output =
                self.output(parsed, &out, directions, prestress, used, choice, notes)?;
            output.reference = reference;
            return Ok(output);
        }
    }
}

impl Yade {
    /// One run of probe.py at strain `e` (`auto_safety` > 0: probe.py lowers it after the reference
    /// relaxation to that factor times the smallest δ/|l|).
    #[allow(clippy::too_many_arguments)]
    fn run_probe_py(
        &self,
        work: &Path,
        script: &Path,
        dir: &Path,
        out: &Path,
        request: &ProbeRequest,
        directions: &[[f64; 6]],
        e: f64,
        auto_safety: f64,
    ) -> Result<ProbeOutput, DemError> {
        let mut p = json!({
            "assembly": dir, "kn": 1.0, "kt": request.kt_kn, "strain": e,
            "paths": directions, "tol": request.tolerance,
            "max_steps": request.max_steps, "mode": "frozen", "out": out,
        });
        if auto_safety > 0.0 {
            p["auto_safety"] = json!(auto_safety);
        }
        // `kn` is the recorded forces' scale, written into the network's meta.json, not the probe's.
        for (k, v) in request.options.script_map() {
            p[k] = v;
        }
        let params = work.join("params.json");
        fs::write(&params, p.to_string()).map_err(io_error(&params))?;
        let log = work.join("yade.log");
        run_logged("yade", "yade", self.command(script, &params), &log, |_| {})?;
        let text = fs::read_to_string(out).map_err(io_error(out))?;
        serde_json::from_str(&text).map_err(|e| DemError::BadOutput {
            program: "yade",
            path: out.to_path_buf(),
            message: e.to_string(),
        })
    }

    /// The engine output of a parsed probe.py result.
    #[allow(clippy::too_many_arguments)]
    fn output(
        &self,
        parsed: ProbeOutput,
        out: &Path,
        directions: &[[f64; 6]],
        prestress: bool,
        strain: f64,
        strain_choice: Option<super::strain::StrainChoice>,
        notes: Vec<String>,
    ) -> Result<EngineOutput, DemError> {
        if parsed.paths.len() != directions.len() {
            return Err(DemError::BadOutput {
                program: "yade",
                path: out.to_path_buf(),
                message: format!("{} paths in the output", parsed.paths.len()),
            });
        }
        let paths = parsed
            .paths
            .into_iter()
            .map(|r| PathResult {
                strain: r.strain,
                stress: r.stress,
                residual: r.residual,
                steps: r.steps,
                seconds: r.seconds,
            })
            .collect();
        Ok(EngineOutput {
            paths,
            version: parsed.engine_version,
            reference: None,
            prestress,
            strain,
            strain_choice,
            notes,
        })
    }
}
