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
use crate::io::assembly::Assembly;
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
}

#[derive(Deserialize)]
struct ProbeOutput {
    engine_version: String,
    paths: Vec<RawPath>,
}

#[derive(Deserialize)]
struct RawPath {
    strain: [f64; 6],
    stress: [[f64; 3]; 3],
    residual: f64,
    steps: u64,
    seconds: f64,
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
            return Err(DemError::BadRequest(format!(
                "--pressure {}: p R̄/kn must be in (0, 0.1)",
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
        let p = json!({
            "n": params.particles, "pressure": params.pressure, "friction": params.friction,
            "kt_kn": params.kt_kn, "seed": params.seed, "kn": params.kn,
            "out": raw, "max_seconds": params.max_seconds,
        });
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
        let dir = work.join("network");
        assembly.write(&dir)?;
        let script = work.join("probe.py");
        fs::write(&script, PROBE_PY).map_err(io_error(&script))?;
        let out = work.join("result.json");
        let mut p = json!({
            "assembly": dir, "kn": 1.0, "kt": request.kt_kn, "strain": request.strain,
            "paths": directions, "tol": request.tolerance,
            "max_steps": request.max_steps, "mode": "frozen", "out": out,
        });
        for (k, v) in request.options.to_map() {
            p[k] = v;
        }
        let params = work.join("params.json");
        fs::write(&params, p.to_string()).map_err(io_error(&params))?;
        let log = work.join("yade.log");
        run_logged("yade", "yade", self.command(&script, &params), &log, |_| {})?;
        let text = fs::read_to_string(&out).map_err(io_error(&out))?;
        let parsed: ProbeOutput = serde_json::from_str(&text).map_err(|e| DemError::BadOutput {
            program: "yade",
            path: out.clone(),
            message: e.to_string(),
        })?;
        if parsed.paths.len() != directions.len() {
            return Err(DemError::BadOutput {
                program: "yade",
                path: out,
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
        let prestress = request.options.prestress();
        Ok(EngineOutput {
            paths,
            version: parsed.engine_version,
            reference: None,
            prestress,
        })
    }
}
